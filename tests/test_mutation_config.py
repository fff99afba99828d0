"""The mutation-testing set-up (docs/testing.md) stays runnable: tools/mutation.py's modules
name files and tests that exist, and setup.cfg is the configuration it generates."""

from __future__ import annotations

import configparser
import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    spec = importlib.util.spec_from_file_location("mutation_tool", ROOT / "tools" / "mutation.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_module_names_existing_files_and_tests():
    tool = _tool()
    for name in ("geodesy", "orbits", "city", "visibility", "errors", "crlb", "region"):
        assert name in tool.MODULES
    assert {"optimize", "statistics"} <= set(tool.MODULES)
    for files, tests in tool.MODULES.values():
        for pattern in files:
            assert list(ROOT.glob(pattern)), pattern
        for test in tests:
            assert (ROOT / test).exists(), test


def test_setup_cfg_is_the_generated_configuration():
    tool = _tool()
    assert (ROOT / "setup.cfg").read_text(encoding="utf-8") == tool.root_setup_cfg(), (
        "run python tools/mutation.py --write-setup-cfg"
    )
    cfg = configparser.ConfigParser()
    cfg.read_string(tool.root_setup_cfg())
    assert cfg.get("mutmut", "source_paths") == "src"
    mutated = [p for p in cfg.get("mutmut", "only_mutate").split("\n") if p]
    assert "src/hapsplan/visibility.py" in mutated and "src/hapsplan/errors.py" in mutated


def test_a_scratch_copy_carries_the_module_configuration(tmp_path):
    tool = _tool()
    scratch = tool._scratch_copy("errors", tmp_path)
    cfg = configparser.ConfigParser()
    cfg.read(scratch / "setup.cfg")
    assert [p for p in cfg.get("mutmut", "only_mutate").split("\n") if p] == [
        "src/hapsplan/errors.py"
    ]
    tests = [p for p in cfg.get("mutmut", "pytest_add_cli_args_test_selection").split("\n") if p]
    assert tests == list(tool.MODULES["errors"][1])
    assert (scratch / "src" / "hapsplan" / "errors.py").exists()
    assert "[tool.mutmut]" not in (scratch / "pyproject.toml").read_text(encoding="utf-8")
