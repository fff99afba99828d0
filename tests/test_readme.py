"""README.md stays true: its generated configuration reference and its two commands."""

import re
from pathlib import Path

from hapsplan.config import config_reference_markdown

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_configuration_reference_is_generated_from_the_model():
    block = re.search(r"<!-- config-reference -->\n(.*?)<!-- /config-reference -->", README, re.S)
    assert block, "README.md lost its configuration-reference block"
    assert block.group(1) == config_reference_markdown(), "run python tools/sync_readme.py"


def test_ci_runs_exactly_the_readme_test_command():
    commands = re.findall(r"```bash\n(.*?)\n```", README, re.S)
    assert commands[:2] == [
        "python -m pip install . && hapsplan run",
        'python -m pip install -e ".[test]" && python -m pytest',
    ]
    assert commands[1] in (ROOT / ".ci" / "run").read_text().splitlines()


def test_public_api_is_exported():
    import hapsplan

    assert set(hapsplan.__all__) == {"__version__", *hapsplan._EXPORTS}
    for name in hapsplan._EXPORTS:
        assert getattr(hapsplan, name).__name__ == name
