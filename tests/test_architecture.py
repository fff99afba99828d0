"""The layers of ``docs/design.md`` ("Layers"): the import-linter contracts in pyproject.toml.

The contracts are checked on the installed package, and each kind is shown to break on a
copy of the package with one new import: a cycle between two physics modules, an upward
import from physics into the data model, and a plotting library in physics.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import hapsplan

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = ROOT / "pyproject.toml"
PACKAGE = Path(hapsplan.__file__).resolve().parent

LAYERS = "edges -> search -> data model -> physics, never upwards"
ACYCLIC = "no import cycles between the modules of any package"
LIGHT = "physics and the data model import no optimiser, plotting or cluster library"


def lint(cwd: Path, pythonpath: Path | None = None) -> tuple[int, str, dict[str, str]]:
    """Run import-linter on ``cwd/pyproject.toml``: exit code, output, contract -> verdict."""
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    code = (
        "import sys; from importlinter.cli import lint_imports; "
        "sys.exit(lint_imports(config_filename='pyproject.toml', no_cache=True, no_logo=True))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    out = proc.stdout + proc.stderr
    verdicts = dict(re.findall(r"^(.+?) (KEPT|BROKEN)$", out, flags=re.MULTILINE))
    return proc.returncode, out, verdicts


@pytest.fixture(scope="module")
def package_copy(tmp_path_factory):
    """A function that copies the package (code only) with one line added to one module."""

    def make(module: str, line: str) -> Path:
        base = tmp_path_factory.mktemp("arch")
        shutil.copytree(
            PACKAGE, base / "hapsplan", ignore=shutil.ignore_patterns("data", "__pycache__")
        )
        shutil.copy(PYPROJECT, base / "pyproject.toml")
        target = base / "hapsplan" / module
        text = target.read_text(encoding="utf-8")
        # after the module's docstring and __future__ import, so the file stays valid
        anchor = "from __future__ import annotations\n"
        assert anchor in text, f"{module} has no __future__ import to anchor the new line"
        target.write_text(text.replace(anchor, anchor + line + "\n", 1), encoding="utf-8")
        return base

    return make


@pytest.fixture(scope="module")
def verdicts_of_the_package():
    code, out, verdicts = lint(ROOT)
    assert set(verdicts) == {LAYERS, ACYCLIC, LIGHT}, out
    return code, out, verdicts


def test_the_import_contracts_hold(verdicts_of_the_package):
    code, out, _ = verdicts_of_the_package
    assert code == 0, out


@pytest.mark.parametrize(
    ("module", "line", "contracts", "named"),
    [
        # geodesy <- city already: city -> geodesy -> city
        ("geodesy.py", "import hapsplan.city", {ACYCLIC}, "- .geodesy -> .city"),
        # physics reaching up into the data model
        (
            "geodesy.py",
            "import hapsplan.scenario",
            {LAYERS, ACYCLIC},
            "- hapsplan.geodesy -> hapsplan.scenario (l.",
        ),
        # a plotting library in physics
        ("region.py", "import matplotlib", {LIGHT}, "hapsplan.region -> matplotlib (l."),
    ],
)
def test_a_new_bad_import_breaks_the_contracts(
    package_copy, verdicts_of_the_package, module, line, contracts, named
):
    _, before_out, _ = verdicts_of_the_package
    copy = package_copy(module, line)
    code, out, after = lint(copy, pythonpath=copy)  # the copy, found first on the path
    assert code != 0, out
    assert {name for name in contracts if after[name] != "BROKEN"} == set(), out
    # the new import is what breaks them: named now, and not before it was added
    assert named in out and named not in before_out, out
