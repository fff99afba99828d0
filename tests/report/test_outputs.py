"""The run outputs: write_all, the history it reads, and regenerate."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from hapsplan import report
from hapsplan.config import RunConfig
from hapsplan.runner import run_experiment


# ----------------------------------------------------------------------------- run outputs
def test_write_all_writes_the_expected_files(run):
    stems = [*report.FIGURES]  # two epochs: fig_crlb_over_time included
    expected = {f"{s}.png" for s in stems}  # [output] formats: PNG by default
    expected |= {"report.html", "view3d.html"}
    assert {p.name for p in run.written} == expected
    assert all(p.parent == run.dir and p.stat().st_size > 0 for p in run.written)
    # readable like any file the user creates (temporary files of mkstemp are 0600)
    umask = os.umask(0)
    os.umask(umask)
    assert {stat.S_IMODE(p.stat().st_mode) for p in run.written} == {0o666 & ~umask}
    assert not list(run.dir.glob(".*.tmp"))


def test_write_all_writes_the_formats_asked_for_and_the_report_names_them(run, tmp_path):
    output = run.scenario_config.output.model_copy(update={"formats": ["pdf"]})
    config = run.scenario_config.model_copy(update={"output": output})
    for name in ("config.toml", "history.csv", "summary.json"):
        (tmp_path / name).write_bytes((run.dir / name).read_bytes())
    written = report.write_all(tmp_path, scenario=run.scenario, summary=run.summary, config=config)
    figures = {p.name for p in written if p.name.startswith("fig_")}
    assert figures == {f"{s}.pdf" for s in report.FIGURES}
    assert all((tmp_path / f).read_bytes()[:5] == b"%PDF-" for f in figures)
    page = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert "as PDF." in page and "fig_skyplot.pdf" in page and "fig_skyplot.png" not in page
    assert "fig_skyplot.png" in (run.dir / "report.html").read_text(encoding="utf-8")


def test_figures_drawn_by_worker_processes_from_the_run_folder(run, tmp_path):
    from hapsplan.report.workers import FigureWorkers

    for name in ("config.toml", "history.csv", "summary.json"):
        (tmp_path / name).write_bytes((run.dir / name).read_bytes())
    with FigureWorkers(tmp_path, 2) as workers:
        written = report.write_all(
            tmp_path,
            scenario=run.scenario,
            summary=run.summary,
            config=run.scenario_config,
            workers=workers,
        )
    assert [p.name for p in written] == [p.name for p in run.written]  # same files, same order
    for path in written:
        assert path.parent == tmp_path and path.stat().st_size > 0
        if path.suffix == ".png":
            assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert page.count("data:image/png;base64,") == len(report.FIGURES)


def test_history_roundtrip(run):
    h = run.history
    assert list(h.generation) == [0, 1, 2, 3]
    assert set(h.lowest_by_count) == {1, 2, 3}
    assert np.isnan(h.lowest_by_count[3][0]) and np.isfinite(h.lowest_by_count[3][1])
    assert h.best_feasible.dtype == bool and not h.best_feasible[0] and h.best_feasible[-1]


def test_regenerate_needs_a_run_folder(tmp_path):
    with pytest.raises(ValueError, match=r"no summary\.json and no config\.toml"):
        report.regenerate(tmp_path)
    (tmp_path / "summary.json").write_text("{}", encoding="utf-8")
    with pytest.raises(ValueError, match=r"is not a finished hapsplan run: it has no config\.toml"):
        report.regenerate(tmp_path)


@pytest.mark.slow
def test_regenerate_wall_street(tmp_path):
    """End to end on the embedded Wall Street model: a tiny run, then ``regenerate``."""
    config = RunConfig.model_validate(
        {"receivers": {"count": 12}, "optimizer": {"population": 8, "generations": 2}}
    )
    summary = run_experiment(config, tmp_path / "run", progress=False)
    first = {p.name for p in (tmp_path / "run").iterdir()}
    written = report.regenerate(tmp_path / "run")
    assert {p.name for p in written} <= first
    assert "report.html" in first and "view3d.html" in first
    assert summary["best"]["count"] >= 1
