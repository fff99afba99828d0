"""The run outputs: write_all, the history it reads, and regenerate."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np
import pytest

from hapsplan import report
from hapsplan.config import RunConfig, to_commented_toml
from hapsplan.runner import run_experiment


# ----------------------------------------------------------------------------- run outputs
def _copy_run_files(run, folder: Path, names=("config.toml", "history.csv", "summary.json")):
    """The run fixture's files ``names`` copied into ``folder``."""
    for name in names:
        (folder / name).write_bytes((run.dir / name).read_bytes())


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
    _copy_run_files(run, tmp_path)
    written = report.write_all(tmp_path, scenario=run.scenario, summary=run.summary, config=config)
    figures = {p.name for p in written if p.name.startswith("fig_")}
    assert figures == {f"{s}.pdf" for s in report.FIGURES}
    assert all((tmp_path / f).read_bytes()[:5] == b"%PDF-" for f in figures)
    page = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert "as PDF." in page and "fig_skyplot.pdf" in page and "fig_skyplot.png" not in page
    assert "fig_skyplot.png" in (run.dir / "report.html").read_text(encoding="utf-8")


def test_figures_drawn_by_worker_processes_from_the_run_folder(run, tmp_path):
    from hapsplan.report.workers import FigureWorkers

    _copy_run_files(run, tmp_path)
    with FigureWorkers(tmp_path, 2) as workers:
        assert workers.ready(timeout=120)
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


def test_the_worker_draws_the_receivers_map_early_and_writes_it_only_when_asked(run, tmp_path):
    """The receivers map needs no result: the worker draws it while the optimisation would
    run, into memory; its files appear only with the figures, and are those the run's
    process would draw from the same scenario (PNG and PDF, one layout for both)."""
    from hapsplan.report import workers as figure_workers
    from hapsplan.scenario import Scenario

    output = run.scenario_config.output.model_copy(update={"formats": ["png", "pdf"]})
    config = run.scenario_config.model_copy(update={"output": output})
    (tmp_path / "config.toml").write_text(to_commented_toml(config), encoding="utf-8")
    nice = os.nice(0)
    with figure_workers.FigureWorkers(tmp_path, 1) as workers:
        assert os.nice(0) == nice  # this process keeps its priority
        assert workers.early_formats == ("png", "pdf")
        early = workers._early["fig_receivers_map"].result(timeout=120).figure
        assert sorted(early) == ["pdf", "png"]
        # the workers run at the lowest priority, below the optimisation's
        assert workers._pool.submit(os.nice, 0).result(timeout=120) == min(19, os.nice(0) + 19)
        assert not list(tmp_path.glob("fig_*")), "an early figure was written before it was asked"
        _copy_run_files(run, tmp_path, ("history.csv", "summary.json"))
        futures = workers.render(["fig_receivers_map", "fig_crlb_by_count_final"], ("png",), True)
        paths, png = futures["fig_receivers_map"].result(timeout=120)
        assert [Path(p).name for p in paths] == ["fig_receivers_map.png"]
        assert futures["fig_crlb_by_count_final"].result(timeout=120)[0]
        assert not (tmp_path / "fig_receivers_map.pdf").exists()  # only the formats asked for
    # formats that config.toml does not name are drawn on request
    (tmp_path / "config.toml").write_text(to_commented_toml(run.scenario_config), encoding="utf-8")
    with figure_workers.FigureWorkers(tmp_path, 1) as workers:
        assert sorted(workers._early["fig_receivers_map"].result(timeout=120).figure) == ["png"]
        futures = workers.render(["fig_receivers_map"], ("png", "pdf"), True)
        paths, _ = futures["fig_receivers_map"].result(timeout=120)
        assert [Path(p).name for p in paths] == ["fig_receivers_map.png", "fig_receivers_map.pdf"]
        assert (tmp_path / "fig_receivers_map.pdf").read_bytes()[:5] == b"%PDF-"
    scenario = Scenario.from_config(config)
    roi = report.run_roi_lla(scenario, config)
    fig = report.build_figure("fig_receivers_map", scenario, {}, None, roi_lla=roi)
    _, here = report.write_figure(fig, tmp_path / "here", ("png",))
    assert png == here == (tmp_path / "fig_receivers_map.png").read_bytes()
    assert early["pdf"][:5] == b"%PDF-"


def test_workers_not_ready_when_the_figures_are_due_are_stopped_and_the_run_draws_them(
    run, tmp_path
):
    """Workers that get no CPU while the figures are due (stopped here, as on a busy
    machine) take none of them: the run's process draws them all, the same files, and the
    workers are ended at once, not waited for."""
    import signal

    from hapsplan.report.workers import FigureWorkers

    _copy_run_files(run, tmp_path)
    workers = FigureWorkers(tmp_path, 1)
    processes = list(workers._pool._processes.values())
    try:
        assert not workers.ready()  # its imports alone take longer than this
        for process in processes:
            os.kill(process.pid, signal.SIGSTOP)
        written = report.write_all(
            tmp_path,
            scenario=run.scenario,
            summary=run.summary,
            config=run.scenario_config,
            workers=workers,
        )
    finally:
        for process in processes:
            os.kill(process.pid, signal.SIGCONT)
        workers.close()
    assert [p.name for p in written] == [p.name for p in run.written]
    for path in written:  # drawn from the synthetic scenario, as in the run's own folder
        if path.suffix == ".png":
            assert path.read_bytes() == (run.dir / path.name).read_bytes()
    assert processes and not any(p.is_alive() for p in processes)


def test_a_ready_worker_and_the_run_share_the_figures(run, tmp_path):
    """A ready worker without a helper takes the figures from the front of the list (its
    early receivers map first, then the other figures drawn from the scenario, the
    dearest), the run's process from the back (the per-generation and per-count ones),
    each figure once; the worker's files are those the run's process draws from the same
    summary and history (pixel-identical)."""
    from hapsplan.report.workers import FigureWorkers

    _copy_run_files(run, tmp_path)
    stems = report.figure_stems(run.summary, run.history)
    with FigureWorkers(tmp_path, 1, helper=False) as workers:
        assert not workers.helper
        early = workers._early["fig_receivers_map"].result(timeout=120)  # the worker is ready
        assert (early.helper_pid, early.lanes) == (None, 1)
        share = workers.share(stems, ("png",), True)
        mine = []
        while (stem := share.take()) is not None:
            mine.append(stem)
        theirs = share.wait()
    scenario_first = [s for s in stems if s not in report.SCENARIO_FREE_FIGURES]
    scenario_first += [s for s in stems if s in report.SCENARIO_FREE_FIGURES]
    assert share.order == scenario_first
    assert share.order[:4] == ["fig_receivers_map", "fig_crlb_maps", "fig_skyplot", "fig_haps_plan"]
    assert mine and mine == share.order[::-1][: len(mine)]  # from the back
    assert list(theirs) == share.order[: len(theirs)]  # from the front
    assert len(theirs) >= 2 and len(mine) + len(theirs) == len(stems)
    for stem, (paths, png) in theirs.items():
        assert paths == [str(tmp_path / f"{stem}.png")]
        assert png == (tmp_path / f"{stem}.png").read_bytes()
        if stem in report.SCENARIO_FREE_FIGURES:  # the run fixture's scenario is synthetic
            assert png == (run.dir / f"{stem}.png").read_bytes()
    assert not any((tmp_path / f"{stem}.png").exists() for stem in mine)


def test_workers_closed_before_any_figure_is_asked_for_are_ended_at_once(run, tmp_path):
    """A run interrupted (or failed) before its figures does not wait for the workers'
    start-up or early figure: they are ended, not joined."""
    import signal

    from hapsplan.report.workers import FigureWorkers

    _copy_run_files(run, tmp_path, ("config.toml",))
    workers = FigureWorkers(tmp_path, 1)
    processes = list(workers._pool._processes.values())
    workers.close()
    assert processes and [p.exitcode for p in processes] == [-signal.SIGTERM]
    assert not list(tmp_path.glob("fig_*"))


def test_the_report_package_and_its_workers_import_neither_numpy_nor_matplotlib():
    """The package's names load on first use, so that the command line can import the
    figure workers, and fork them, before numpy (one thread, nothing a fork would break)."""
    import sys

    code = (
        "import sys, hapsplan.report as r, hapsplan.report.workers as w; "
        "light = not {'numpy', 'matplotlib'} & set(sys.modules); "
        "method = w.start_method(); "
        "fig = r.build_figure; "
        "print(light, method, 'numpy' in sys.modules, callable(fig), "
        "'write_all' in dir(r), w.start_method())"
    )
    fork = "fork" if sys.platform.startswith("linux") else "spawn"
    assert _python(code).split() == ["True", fork, "True", "True", "True", "spawn"]
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        report.no_such_name  # noqa: B018
    # a second thread (here a Python one; native ones count too) rules the fork out
    threaded = (
        "import threading, time, hapsplan.report.workers as w; "
        "threading.Thread(target=time.sleep, args=(1,), daemon=True).start(); "
        "print(w.start_method())"
    )
    assert _python(threaded).strip() == "spawn"


def _python(code: str) -> str:
    """What a fresh interpreter prints running ``code``."""
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout


def test_the_package_exports_the_names_of_its_outputs_module_and_each_resolves():
    """The lazily loaded names of ``hapsplan.report`` are exactly those of
    ``hapsplan.report.outputs`` (the two lists are kept in step here), each the same object."""
    from hapsplan.report import outputs

    assert report.__all__ == outputs.__all__
    for name in report.__all__:
        assert getattr(report, name) is getattr(outputs, name)


def test_a_command_line_run_forks_its_figure_worker_and_draws_what_this_process_draws(
    tmp_path,
):
    """``hapsplan run`` starts its figure worker before it imports numpy, so on Linux it
    is forked; its figures are pixel for pixel those drawn in one process from the same
    run folder (``report.regenerate``)."""
    import shutil
    import subprocess
    import sys

    run_dir = tmp_path / "run"
    code = (
        "import sys, hapsplan.report.workers as w\n"
        "seen = []\n"
        "method = w.start_method\n"
        "w.start_method = lambda: seen.append(method()) or seen[-1]\n"
        "w.default_figure_workers = lambda: 1\n"
        "from hapsplan.cli import main\n"
        "code = main(sys.argv[1:])\n"
        "print(seen)\n"
        "raise SystemExit(code)\n"
    )
    args = ["run", "--quiet", "--seed", "3", "--receivers", "12", "--population", "8"]
    args += ["--generations", "2", "--out", str(run_dir)]
    proc = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr
    fork = "fork" if sys.platform.startswith("linux") else "spawn"
    assert proc.stdout.strip().splitlines()[-1] == repr([fork])
    here = tmp_path / "here"
    here.mkdir()
    for name in ("config.toml", "history.csv", "summary.json"):
        shutil.copy(run_dir / name, here / name)
    report.regenerate(here)
    pngs = sorted(p.name for p in run_dir.glob("fig_*.png"))
    assert len(pngs) == len(
        report.figure_stems(
            report.outputs.rundir.read_summary(run_dir / "summary.json"),
            report.read_history(run_dir / "history.csv"),
        )
    )
    for name in pngs:
        assert (run_dir / name).read_bytes() == (here / name).read_bytes(), name


def test_default_figure_workers_by_cpu_count(monkeypatch):
    from hapsplan.report import workers as figure_workers

    found = {}
    for cpus in (1, 2, 3, 4, 8):
        monkeypatch.setattr(figure_workers.os, "sched_getaffinity", lambda _, n=cpus: set(range(n)))
        found[cpus] = figure_workers.default_figure_workers()
    assert found == {1: 0, 2: 1, 3: 1, 4: 4, 8: 4}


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
