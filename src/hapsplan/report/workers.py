"""Figures drawn in parallel processes, each from the run folder's files.

A run's figures are independent of each other, and drawing one is single-threaded Python
(matplotlib), so they are spread over worker processes: each worker renders one figure at
a time from what the run folder holds (``config.toml``, ``summary.json``, ``history.csv``,
``simulate.json``), writes its files atomically and returns the PNG for the report.

The workers are started with the ``forkserver`` context (``spawn`` where there is none),
never by forking the running process (its Embree scene and threads do not survive a
fork). They can be started before the optimisation ends (:func:`start_figure_workers`
right after ``config.toml`` is written): their start-up (matplotlib's imports, the font
lookups of a first figure, the scenario rebuilt from ``config.toml``) then overlaps the
optimisation instead of following it.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any

__all__ = ["MIN_CPUS", "FigureWorkers", "start_figure_workers", "default_figure_workers"]

#: Modules the fork server imports before it forks the workers.
_PRELOAD = [
    "hapsplan.report",
    "hapsplan.scenario",
    "matplotlib.figure",
    "matplotlib.backends.backend_agg",
]

#: Fewest CPUs for which the figures are drawn in worker processes by default.
MIN_CPUS = 4

#: Per worker process: the run folder and its scenario, rebuilt on first need.
_STATE: dict[str, Any] = {}


def default_figure_workers() -> int:
    """Worker processes for a run's figures: the CPUs this process may use, at most 4.

    0 (draw in this process) with fewer than :data:`MIN_CPUS` CPUs, where the workers'
    start-up would compete with the optimisation for the only other core (measured slower
    on 2 busy cores, ``benchmarks/bench_full_run.py``), and where processes cannot be
    started: inside a daemonic process (a worker of a process pool, for example a sweep's).
    """
    if multiprocessing.current_process().daemon:
        return 0
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    return min(cpus, 4) if cpus >= MIN_CPUS else 0


def _warm_up(run_dir: str) -> None:
    """Worker start-up: imports, fonts resolved once (a small figure drawn and rendered),
    then the scenario rebuilt from the run's ``config.toml``.

    Workers ignore Ctrl-C (SIGINT reaches the whole process group): the run stops them and
    reports the interruption in one line, as it does without workers.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from hapsplan.report.style import figure_style, new_figure, render_figure

    with figure_style():
        fig = new_figure(1.0, 1.0)
        ax = fig.add_subplot()
        ax.plot([0.0, 1.0], [0.0, 1.0], label="τ ≥ 1 m")
        ax.set_xlabel(r"$\sigma$ [m]")
        ax.legend()
        render_figure(fig, "png")
    _STATE["run_dir"] = run_dir
    _scenario()


def _scenario():
    if "scenario" not in _STATE:
        from hapsplan import rundir
        from hapsplan.config import load_config
        from hapsplan.scenario import Scenario

        config = load_config(Path(_STATE["run_dir"]) / rundir.CONFIG)
        _STATE["config"] = config
        _STATE["scenario"] = Scenario.from_config(config)
    return _STATE["scenario"]


def _render(stem: str, formats: Sequence[str], write: bool) -> tuple[list[str], bytes]:
    """Draw one figure from the run folder; write it in ``formats`` when ``write``."""
    from hapsplan import report, rundir
    from hapsplan.report.style import render_figure, write_figure

    run_dir = Path(_STATE["run_dir"])
    summary = rundir.read_summary(run_dir / rundir.SUMMARY)
    history_path = run_dir / rundir.HISTORY
    history = rundir.read_history(history_path) if history_path.exists() else None
    simulate_path = run_dir / rundir.SIMULATE
    simulation = rundir.read_summary(simulate_path) if simulate_path.is_file() else None
    scenario = None if stem in report.SCENARIO_FREE_FIGURES else _scenario()
    roi = None
    if scenario is not None:
        roi = scenario.provenance.get("roi_lla") or report._roi_of(_STATE.get("config"))
    fig = report.build_figure(stem, scenario, summary, history, roi_lla=roi, simulation=simulation)
    if write:
        paths, png = write_figure(fig, run_dir / stem, formats)
        return [str(p) for p in paths], png
    return [], render_figure(fig, "png")


class FigureWorkers:
    """A pool of figure worker processes for one run folder.

    Parameters
    ----------
    run_dir : Path
        The run folder; its ``config.toml`` must exist when the pool starts.
    n_workers : int
        Number of processes (>= 1).
    """

    def __init__(self, run_dir: Path, n_workers: int) -> None:
        methods = multiprocessing.get_all_start_methods()
        context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
        if context.get_start_method() == "forkserver":
            # imported once in the fork server, shared by the workers it forks (a no-op when
            # the fork server already runs)
            context.set_forkserver_preload(_PRELOAD)
        self.run_dir = Path(run_dir)
        self.n_workers = int(n_workers)
        self._pool = ProcessPoolExecutor(
            self.n_workers, mp_context=context, initializer=_warm_up, initargs=(str(run_dir),)
        )
        # start every worker now (an executor starts them lazily, one per submitted task)
        self._ready = [self._pool.submit(os.getpid) for _ in range(self.n_workers)]

    def render(
        self, stems: Sequence[str], formats: Sequence[str], write: bool
    ) -> dict[str, Future]:
        """Submit one task per figure; each future gives ``(paths, png_bytes)``."""
        return {stem: self._pool.submit(_render, stem, tuple(formats), write) for stem in stems}

    def close(self) -> None:
        """Stop the workers (waits for running tasks, cancels the rest)."""
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> FigureWorkers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_figure_workers(run_dir: Path, n_workers: int | None = None) -> FigureWorkers | None:
    """Start figure workers for ``run_dir`` (:func:`default_figure_workers` by default), or
    ``None`` where no processes are to be used."""
    n = default_figure_workers() if n_workers is None else int(n_workers)
    if n < 1:
        return None
    return FigureWorkers(run_dir, n)
