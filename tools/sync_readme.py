"""Regenerate the generated sections of README.md.

Run: python tools/sync_readme.py
The configuration reference comes from hapsplan.config; the performance table from
benchmarks/results/summary.md (written by benchmarks/run_all.py) when it exists.
"""

from __future__ import annotations

import re
from pathlib import Path

from hapsplan.config import config_reference_markdown

ROOT = Path(__file__).resolve().parents[1]


def replace_block(text: str, name: str, body: str) -> str:
    pattern = re.compile(rf"(<!-- {name} -->\n).*?(<!-- /{name} -->)", re.S)
    if not pattern.search(text):
        raise SystemExit(f"README.md has no <!-- {name} --> block")
    return pattern.sub(lambda m: m.group(1) + body + m.group(2), text)


def main() -> None:
    readme = ROOT / "README.md"
    text = replace_block(readme.read_text(), "config-reference", config_reference_markdown())
    bench = ROOT / "benchmarks" / "results" / "summary.md"
    if bench.exists():
        body = bench.read_text().split("\n", 1)[1].lstrip("\n")  # without its own title
        text = replace_block(text, "benchmarks", body)
    readme.write_text(text)


if __name__ == "__main__":
    main()
