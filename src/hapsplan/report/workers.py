"""Figures drawn in parallel processes, each from the run folder's files.

A run's figures are independent of each other, and drawing one is single-threaded Python
(matplotlib), so they are spread over worker processes: each worker renders one figure at
a time from what the run folder holds (``summary.json``, ``history.csv``,
``simulate.json``) and the run's configuration, writes its files atomically and returns
the PNG for the report.

The workers are started first, before the run builds its scenario
(:func:`start_figure_workers`, given the configuration itself; the command line starts
them before it imports the run's modules), at the lowest CPU priority (nice 19), so that
their start-up (matplotlib's imports, their own scenario built from the configuration)
runs on what the scenario build and the optimisation leave idle and never slows them. A
process that has not yet imported numpy and runs one thread (the command line's, at that
point) is forked on Linux: a copy of a small interpreter in milliseconds, where ``spawn``
takes about 0.3 s to start a fresh one and import the command line again. Any other is
never forked (its BLAS or Embree threads do not survive a fork): its workers are spawned.
The one figure that does not depend on the result, the receivers map, is drawn then too
(:data:`EARLY_FIGURES`), with the font lookups of a first figure; its files are written
only when the run asks for its figures, after ``summary.json``.

The figures are then shared (:class:`FigureShare`): a ready worker takes them one at a time
from the front of the list, while the run's process writes the 3D view and the plan files
and then takes them from the back, so that they are drawn on two CPUs. Workers not ready
(a busy machine leaves them no idle CPU) take nothing until they are; the run's process
draws what they do not take, as it does without workers, and ends them once every figure is
drawn (``benchmarks/bench_full_run.py`` measures both).

With fewer than :data:`MANY_CPUS` CPUs the one worker has a helper, on Linux: once its early
figure is drawn, the worker forks a copy of itself, with its imports, scenario and fonts, in
about a millisecond (a second worker started by the run would spend its own 0.5 s of imports
on the CPU the first one needs). The fork is safe because the worker then runs one thread:
its BLAS is limited to one (:data:`_ONE_THREAD`), and the ray casting, whose engine starts
threads of its own, begins only after the fork, in the worker. Once ready, the worker takes
every figure left in one task and shares it with its helper: the worker draws those that
cast rays (:data:`RAY_CASTING_FIGURES`), the helper the others, so that the figures are
drawn on two CPUs while the run's process writes the 3D view and the plan files, and needs
no matplotlib (it waits, up to :data:`HELPER_WAIT_S`, for a worker that has its imports).
A worker ends once the process that started it has (:func:`_watch_parent`), its helper
with it.
"""

from __future__ import annotations

import contextlib
import importlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any, NamedTuple

__all__ = [
    "EARLY_FIGURES",
    "RAY_CASTING_FIGURES",
    "MIN_CPUS",
    "FigureShare",
    "FigureWorkers",
    "start_figure_workers",
    "default_figure_workers",
]

#: Modules a worker imports first, at its low priority.
_PRELOAD = [
    "hapsplan.report.outputs",  # the names of hapsplan.report
    "hapsplan.scenario",
    "matplotlib.figure",
    "matplotlib.backends.backend_agg",
]

#: Fewest CPUs for which the figures are drawn in worker processes by default.
MIN_CPUS = 2

#: Fewest CPUs for which one worker per CPU (at most 4) is started rather than one.
MANY_CPUS = 4

#: CPU priority of the workers (``os.nice`` increment): the lowest.
WORKER_NICE = 19

#: How often a worker checks that the process that started it is still there [s].
PARENT_POLL_S = 0.5

#: Longest the run's process waits [s] for a worker with a helper that has its imports to
#: take the figures (its scenario and first figure take about 0.4 s on an idle CPU), before
#: it draws them itself, from the back, as without workers.
HELPER_WAIT_S = 2.0

#: Figures drawn from the scenario alone, so that a worker can draw them while the
#: optimisation runs.
EARLY_FIGURES = ("fig_receivers_map",)

#: Figures that cast rays through the city (the run's HAPS links, the sky mask), drawn by a
#: worker itself, never by its helper (:func:`_fork_helper`).
RAY_CASTING_FIGURES = frozenset({"fig_crlb_maps", "fig_skyplot"})

#: A worker's BLAS threads: one. Its linear algebra (the satellite-only bound, one plan's
#: links) is small and runs at the lowest priority anyway, and a process of one thread can
#: fork its helper. Its figures are those one process draws with BLAS's own threads
#: (``tests/report/test_workers.py``).
_ONE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

#: Per worker process: the run folder and its scenario, rebuilt on first need.
_STATE: dict[str, Any] = {}


def default_figure_workers() -> int:
    """Worker processes for a run's figures: one per CPU this process may use, at most 4.

    One with fewer than :data:`MANY_CPUS` CPUs: its start-up and the early figure run on
    the core the optimisation leaves idle, while a second worker's start-up would compete
    with the optimisation. 0 (draw in this process) with fewer than :data:`MIN_CPUS` CPUs,
    and where processes cannot be started: inside a daemonic process (a worker of a
    process pool, for example a sweep's).
    """
    if multiprocessing.current_process().daemon:
        return 0
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    if cpus < MIN_CPUS:
        return 0
    return 1 if cpus < MANY_CPUS else min(cpus, 4)


def start_method() -> str:
    """How worker processes are started here: ``"fork"`` on Linux from a process with one
    thread (native threads counted, ``/proc/self/task``) that has not imported numpy
    (nothing in it that a fork would break), else ``"spawn"``."""
    if sys.platform.startswith("linux") and "numpy" not in sys.modules:
        try:
            threads = len(os.listdir("/proc/self/task"))
        except OSError:
            threads = threading.active_count()
        if threads == 1:
            return "fork"
    return "spawn"


def _warm_up(
    run_dir: str | None, nice: int, warm: Any, config: Any = None, helper: bool = False
) -> None:
    """Worker start-up: nice value raised to ``nice`` (if lower), BLAS limited to one thread
    (:data:`_ONE_THREAD`) and the imports, after which the event ``warm`` is set (the worker
    now draws sooner than the run's process could, which would start with these imports);
    then the scenario rebuilt from ``config`` (the run's :class:`~hapsplan.config.RunConfig`;
    ``None``: the run folder's ``config.toml``) with its satellite-only bound. The fonts are
    looked up by the first figure, the early one (:data:`EARLY_FIGURES`) for the first
    worker to be ready. With ``helper``, the bound casts rays, so it waits for the helper's
    fork after that first figure (:func:`_render_early`).

    Workers ignore Ctrl-C (SIGINT reaches the whole process group): the run stops them and
    reports the interruption in one line, as it does without workers.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _STATE["parent_pid"] = os.getppid()
    if not helper:  # else once the helper is forked (a fork needs this process's one thread)
        _watch_parent()
    if hasattr(os, "nice") and os.nice(0) < nice:  # on Linux it was started at that priority
        os.nice(nice - os.nice(0))
    if "numpy" not in sys.modules:  # read by BLAS when numpy loads it
        os.environ.update(_ONE_THREAD)
    for module in _PRELOAD:
        importlib.import_module(module)
    warm.set()
    if run_dir is not None:
        _STATE["run_dir"] = run_dir
    if config is not None:
        _STATE["config"] = config
    _STATE["helper_wanted"] = bool(helper)
    scenario = _scenario()
    if not helper:
        _ = scenario.satellite_only_crlb_m  # the maps' first need, computed once here


def _scenario():
    prepare = _STATE.pop("prepare", None)
    if prepare is not None:  # computing the satellite-only bound: used once it has
        prepare.join()
    if "scenario" not in _STATE:
        from hapsplan import rundir
        from hapsplan.config import load_config
        from hapsplan.scenario import Scenario

        if "config" not in _STATE:
            _STATE["config"] = load_config(Path(_STATE["run_dir"]) / rundir.CONFIG)
        _STATE["scenario"] = Scenario.from_config(_STATE["config"])
    return _STATE["scenario"]


def _figure(stem: str, run_dir: str | None = None):
    """One figure of the run in ``run_dir`` (:func:`hapsplan.report.build_figure`); the
    early figures (:data:`EARLY_FIGURES`) need no run folder."""
    from hapsplan import report, rundir

    scenario = None if stem in report.SCENARIO_FREE_FIGURES else _scenario()
    roi = None
    if scenario is not None:
        roi = report.run_roi_lla(scenario, _STATE.get("config"))
    if stem in EARLY_FIGURES:  # drawn from the scenario alone
        return report.build_figure(stem, scenario, {}, None, roi_lla=roi)
    run_dir = Path(run_dir)
    summary = rundir.read_summary(run_dir / rundir.SUMMARY)
    history_path = run_dir / rundir.HISTORY
    history = rundir.read_history(history_path) if history_path.exists() else None
    simulate_path = run_dir / rundir.SIMULATE
    simulation = rundir.read_summary(simulate_path) if simulate_path.is_file() else None
    return report.build_figure(stem, scenario, summary, history, roi_lla=roi, simulation=simulation)


class Early(NamedTuple):
    """What a worker's early task gives: the figure, and the worker's helper if it has one."""

    #: the figure's bytes by format (``"png"`` always)
    figure: dict[str, bytes]
    #: the process id of the worker's helper (:func:`_fork_helper`), ``None`` without one
    helper_pid: int | None

    @property
    def lanes(self) -> int:
        """Processes that draw this worker's figures: 2 with its helper, else 1."""
        return 1 if self.helper_pid is None else 2


def _render_early(stem: str, formats: Sequence[str]) -> Early:
    """Draw a figure of :data:`EARLY_FIGURES` into memory, as PNG and each of ``formats``
    (nothing is written); then, for a worker started with a helper, fork the helper
    (:func:`_fork_helper`) and start computing the satellite-only bound in a thread
    (:func:`_prepare`), so that the task ends, and the worker counts as ready, at once."""
    from hapsplan.report.style import laid_out, render_figure

    try:
        fig = _figure(stem)
        with laid_out(fig):
            out = {"png": render_figure(fig, "png")}
            for fmt in formats:
                out.setdefault(fmt, render_figure(fig, fmt))
        if _STATE.pop("helper_wanted", False):
            _fork_helper()
            # the ray casting the worker's own figures start with, done while it waits for
            # the result (in a thread: this task ends now, so the run sees the worker ready)
            prepare = threading.Thread(
                target=_prepare, args=(_scenario(),), name="hapsplan-figure-prepare", daemon=True
            )
            prepare.start()
            _STATE["prepare"] = prepare
    finally:
        _watch_parent()
    return Early(out, _STATE.get("helper_pid"))


def _watch_parent() -> None:
    """End this worker once the process that started it has ended (a run killed by
    SIGKILL, say: nothing tells its pool's workers, which would wait for tasks forever).
    A daemon thread checks the parent's process id every :data:`PARENT_POLL_S`; the
    worker's helper then ends as well, its pipe to the worker closed. Started once."""
    if _STATE.get("watching"):
        return
    _STATE["watching"] = True
    parent = _STATE.get("parent_pid", os.getppid())

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(0)

    threading.Thread(target=watch, name="hapsplan-figure-watch", daemon=True).start()


def _prepare(scenario: Any) -> None:
    """Compute the scenario's satellite-only bound (its first use joins this thread; an
    error is left for that use to raise)."""
    with contextlib.suppress(Exception):  # raised again where a figure needs the bound
        _ = scenario.satellite_only_crlb_m


def _native_threads() -> int:
    """Threads of this process, native ones included (Linux; elsewhere Python's own)."""
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return threading.active_count()


def _fork_helper() -> None:
    """Fork this worker's helper (:func:`_helper_loop`), a copy of the worker with its
    imports, scenario and the fonts of its first figure, in about a millisecond: on Linux,
    and only while this process runs one thread (before the ray casting starts Embree's;
    its BLAS has none, :data:`_ONE_THREAD`), so that nothing a fork breaks is copied. The
    helper is kept as ``_STATE["helper"]``, the worker's end of a pipe to it (the helper
    ends when that end closes, that is, when the worker ends, however it ends), and its
    process id as ``_STATE["helper_pid"]``."""
    if not sys.platform.startswith("linux") or _native_threads() != 1:
        return
    from multiprocessing.connection import Pipe

    worker_end, helper_end = Pipe()
    pid = os.fork()
    if pid == 0:  # the helper
        worker_end.close()
        _helper_loop(helper_end)
    helper_end.close()
    _STATE["helper"] = worker_end
    _STATE["helper_pid"] = pid


def _helper_loop(conn: Any) -> None:
    """The helper's life: draw each figure its worker sends (:func:`_render`'s arguments)
    and send back ``(True, result)`` or ``(False, exception)``, until the worker's end of
    the pipe closes. It leaves by ``os._exit``: the worker's objects it holds a copy of
    (its pool's queues, the scenario) are the worker's to close."""
    code = 0
    try:
        while True:
            try:
                task = conn.recv()
            except EOFError:  # the worker has ended
                break
            try:
                reply = (True, _render(*task))
            except Exception as exc:  # noqa: BLE001 - sent to the worker, which raises it
                reply = (False, exc)
            try:
                conn.send(reply)
            except (OSError, EOFError):  # the worker has ended
                break
            except Exception:  # an exception that does not pickle: its text, then
                conn.send((False, RuntimeError(f"{type(reply[1]).__name__}: {reply[1]}")))
    except BaseException:  # noqa: BLE001 - nothing to report to: the exit code says it
        code = 1
    finally:
        os._exit(code)


def _render_many(
    run_dir: str, stems: Sequence[str], formats: Sequence[str], write: bool
) -> dict[str, tuple[list[str], bytes]]:
    """Draw the figures ``stems`` from the run folder (:func:`_render`), in two lanes when
    this worker has its helper: the worker takes them from the front, the helper (served
    by a thread here) from the back, skipping those that cast rays
    (:data:`RAY_CASTING_FIGURES`: they are the worker's own). A helper that has ended
    leaves its figure to the worker; one that fails stops the batch with its error."""
    left = list(stems)
    done: dict[str, tuple[list[str], bytes]] = {}
    errors: list[BaseException] = []
    lock = threading.Lock()

    def take(helper: bool) -> str | None:
        with lock:
            if errors:
                return None
            picks = [s for s in left if s not in RAY_CASTING_FIGURES] if helper else left
            if not picks:
                return None
            stem = picks[-1] if helper else picks[0]
            left.remove(stem)
            return stem

    def helper_lane(conn: Any) -> None:
        while (stem := take(helper=True)) is not None:
            try:
                conn.send((run_dir, stem, formats, write))
                ok, value = conn.recv()
            except (OSError, EOFError):  # the helper has ended: the worker draws the rest
                _STATE.pop("helper", None)
                _STATE.pop("helper_pid", None)
                with lock:
                    left.append(stem)
                return
            if not ok:
                with lock:
                    errors.append(value)
                return
            done[stem] = value

    conn = _STATE.get("helper")
    lane = None
    if conn is not None and len(left) > 1:
        lane = threading.Thread(target=helper_lane, args=(conn,), name="hapsplan-figure-helper")
        lane.start()
    try:
        while (stem := take(helper=False)) is not None:
            done[stem] = _render(run_dir, stem, formats, write)
    except BaseException as exc:
        with lock:
            errors.append(exc)
        raise
    finally:
        if lane is not None:
            lane.join()
    while (stem := take(helper=False)) is not None:  # left by a helper that ended
        done[stem] = _render(run_dir, stem, formats, write)
    if errors:
        raise errors[0]
    return {stem: done[stem] for stem in stems}


def _render(
    run_dir: str, stem: str, formats: Sequence[str], write: bool
) -> tuple[list[str], bytes]:
    """Draw one figure from the run folder; write it in ``formats`` when ``write``."""
    from hapsplan.report.style import render_figure, write_figure

    fig = _figure(stem, run_dir)
    if write:
        paths, png = write_figure(fig, Path(run_dir) / stem, formats)
        return [str(p) for p in paths], png
    return [], render_figure(fig, "png")


def _write_early(
    early: Future, stem: Path, formats: tuple[str, ...], write: bool, done: Future
) -> None:
    """Write the early figure's bytes as ``stem.<format>`` (when ``write``), atomically, and
    give ``done`` the ``(paths, png_bytes)`` (a done-callback of ``early``: never raises)."""
    from hapsplan.rundir import atomic_write_bytes

    try:
        rendered = early.result().figure
        paths = []
        for fmt in formats if write else ():
            path = stem.with_name(f"{stem.name}.{fmt}")
            atomic_write_bytes(path, rendered[fmt], durable=False)
            paths.append(str(path))
        done.set_result((paths, rendered["png"]))
    except BaseException as exc:  # noqa: BLE001 - handed to the caller waiting on done
        done.set_exception(exc)


class FigureWorkers:
    """A pool of figure worker processes for one run folder.

    Parameters
    ----------
    run_dir : Path or None
        The run folder; it may not exist yet when ``config`` is given, and may be set
        later (:attr:`run_dir`, before any figure is asked for) when ``config`` is given.
    n_workers : int
        Number of processes (>= 1).
    config : RunConfig, optional
        The run's configuration, from which the workers build their scenario (so that they
        can start before the run's own scenario is built); default: the run folder's
        ``config.toml``, which must then exist when the pool starts.
    helper : bool, optional
        Whether a single worker forks a helper once warm (:func:`_fork_helper`), so that
        it draws the run's figures in two processes, the run's own drawing none
        (:class:`FigureShare`); default: yes, for one worker. Several workers have none.
    """

    def __init__(
        self,
        run_dir: Path | None,
        n_workers: int,
        config: Any = None,
        helper: bool | None = None,
    ) -> None:
        # chosen first: the imports below must not decide it (rundir imports numpy)
        method = start_method()
        context = multiprocessing.get_context(method)
        #: the run folder the figures are drawn from and written to
        self.run_dir = None if run_dir is None else Path(run_dir)
        self.n_workers = int(n_workers)
        #: whether the worker forks a helper (a single worker only)
        self.helper = self.n_workers == 1 and (helper is None or bool(helper))
        if config is None:
            from hapsplan.config import load_config
            from hapsplan.rundir import CONFIG

            if self.run_dir is None:
                raise ValueError("figure workers need the run folder or the configuration")
            config = load_config(self.run_dir / CONFIG)
        self.config = config
        formats = config.output.formats
        self.early_formats = tuple(dict.fromkeys(("png", *formats)))
        #: the workers' nice value: :data:`WORKER_NICE` above this process's, at most 19
        self.nice = min(19, os.nice(0) + WORKER_NICE) if hasattr(os, "nice") else 0
        self._warm = context.Event()
        self._pool = ProcessPoolExecutor(
            self.n_workers,
            mp_context=context,
            initializer=_warm_up,
            initargs=(
                None if self.run_dir is None else str(self.run_dir),
                self.nice,
                self._warm,
                config,
                self.helper,
            ),
        )
        self._early: dict[str, Future] = {}
        self._started: list[Future] = []
        #: futures of the figures the workers write (render() and share()); close() waits
        #: for these only
        self._claimed: list[Future] = []
        if method == "fork":
            # forked from this (only) thread, all at the first task; each worker lowers
            # its own priority before its imports
            self._start(lower=False)
        else:
            # spawned from a thread of its own whose priority is lowered first, so that a
            # worker runs at that priority from its first instruction (its interpreter
            # start and imports included) and no process is left behind at a lowered
            # priority (a fork server would be, for every later user)
            starter = threading.Thread(target=self._start, name="hapsplan-figure-workers")
            starter.start()
            starter.join()

    def _start(self, lower: bool = True) -> None:
        # an executor spawns a worker process in the thread that submits a task, one per
        # task until all are running: so all of them are started here, at this thread's
        # lowered priority (Linux: per thread; elsewhere each worker lowers its own)
        if lower and sys.platform.startswith("linux"):
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), self.nice)
        # the figures that need no result are drawn by the first worker to be ready
        self._early = {
            stem: self._pool.submit(_render_early, stem, self.early_formats)
            for stem in EARLY_FIGURES
        }
        self._started = [self._pool.submit(os.getpid) for _ in range(self.n_workers - 1)]

    def _folder(self) -> str:
        if self.run_dir is None:
            raise ValueError("figure workers asked for figures before their run folder was set")
        return str(self.run_dir)

    def ready(self, timeout: float | None = 0.0) -> bool:
        """Whether a worker has its imports (waits up to ``timeout`` seconds for one;
        ``None``: until one has)."""
        return self._warm.wait(timeout)

    def render(
        self, stems: Sequence[str], formats: Sequence[str], write: bool
    ) -> dict[str, Future]:
        """Submit one task per figure; each future gives ``(paths, png_bytes)``.

        A figure of :data:`EARLY_FIGURES` drawn in :attr:`early_formats` is written by this
        process from the worker's bytes (when ``write``) once they are there; the others
        are drawn now, from the run folder's files.
        """
        formats = tuple(formats)
        folder = Path(self._folder())
        futures: dict[str, Future] = {}
        for stem in stems:
            early = self._early.get(stem)
            if early is None or not set(formats) <= set(self.early_formats):
                futures[stem] = self._pool.submit(_render, str(folder), stem, formats, write)
            else:
                futures[stem] = done = Future()
                early.add_done_callback(
                    lambda f, stem=stem, done=done: _write_early(
                        f, folder / stem, formats, write, done
                    )
                )
            self._claimed.append(futures[stem])
        return futures

    def share(self, stems: Sequence[str], formats: Sequence[str], write: bool) -> FigureShare:
        """Share the figures ``stems`` between the workers and the calling process
        (:class:`FigureShare`): each ready worker takes the next one from the front, the
        caller the next from the back (:meth:`FigureShare.take`)."""
        return FigureShare(self, stems, formats, write)

    def close(self, *, terminate: bool | None = None) -> None:
        """Stop the workers: wait for running tasks and cancel the rest, or, with
        ``terminate``, end the worker processes at once (their results are not needed).

        By default they are ended at once when no figure they write is still to come
        (:meth:`render`, :meth:`share`): a run interrupted or failed before its figures, or
        one whose process drew them all, waits for no start-up or early figure (drawn into
        memory only).
        """
        if terminate is None:
            terminate = all(f.done() for f in self._claimed)
        if terminate:
            stop = getattr(self._pool, "terminate_workers", None)  # Python >= 3.14
            if stop is not None:
                stop()
            else:
                for process in list((getattr(self._pool, "_processes", None) or {}).values()):
                    process.terminate()
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> FigureWorkers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class FigureShare:
    """A run's figures shared between its figure workers and its own process.

    The figures are taken one at a time from one list (:attr:`order`): ``stems`` with the
    figures drawn from the scenario (maps, sky plot) first, which cost about twice the
    per-generation and per-count ones. A worker takes the next from the front once it is
    ready (its early figure drawn) and each time it has written one; the run's process,
    whose first figure also pays matplotlib's import, takes the next from the back
    (:meth:`take`), the cheap ones, and draws it itself. So the figures are drawn on two
    CPUs when the worker is ready, and by the run's process alone, as without workers,
    while it is not (it joins in when it is). An early figure (:data:`EARLY_FIGURES`) is
    the worker's once drawn, else the run's process's.

    A worker with its helper (:class:`FigureWorkers`' ``helper``) draws in two processes:
    once ready, it takes every figure left in one task (:func:`_render_many`), so that the
    run's process draws none (and needs no matplotlib) unless it started one before.

    Parameters
    ----------
    workers : FigureWorkers
        The run's workers; ``summary.json`` and ``history.csv`` must be written.
    stems : sequence of str
        The figures, in report order.
    formats : sequence of str
        The formats to write.
    write : bool
        Whether figure files are written (else only the PNG bytes are returned).
    """

    def __init__(
        self, workers: FigureWorkers, stems: Sequence[str], formats: Sequence[str], write: bool
    ) -> None:
        self._workers = workers
        self._folder = Path(workers._folder())
        self._formats = tuple(formats)
        self._write = bool(write)
        self._lock = threading.Lock()
        from hapsplan.report import SCENARIO_FREE_FIGURES

        #: the order in which the figures are taken (workers: front; this process: back)
        self.order = [s for s in stems if s not in SCENARIO_FREE_FIGURES]
        self.order += [s for s in stems if s in SCENARIO_FREE_FIGURES]
        self._left = list(self.order)  # taken by no one yet
        self._theirs: dict[str, Future] = {}  # stem -> future of (paths, png), the workers'
        early_ok = set(self._formats) <= set(workers.early_formats)
        self._early = {s: f for s, f in workers._early.items() if s in self._left and early_ok}
        #: set once the first worker has taken its figures, or never will
        self._first_ready = threading.Event()
        self._waited = False  # take() waits for it once at most
        # one chain of figures per worker, each started once a worker is ready: the early
        # figure's future (done after the first worker's start-up) and the others' start-ups
        triggers = list(workers._early.values())[:1] + list(workers._started)
        for trigger in triggers[: workers.n_workers]:
            trigger.add_done_callback(self._ready)

    def _ready(self, trigger: Future) -> None:
        try:
            self._start_chain(trigger)
        finally:
            if trigger is next(iter(self._workers._early.values()), None):
                self._first_ready.set()

    def _start_chain(self, trigger: Future) -> None:
        if trigger.cancelled() or trigger.exception() is not None:
            return  # that worker never became ready (stopped, or broken): no chain
        ready = trigger.result()
        lanes = ready.lanes if isinstance(ready, Early) else 1
        with self._lock:
            for stem, early in self._early.items():
                if early is trigger and stem in self._left:  # the worker's own early figure
                    self._left.remove(stem)
                    done = self._theirs[stem] = Future()
                    self._workers._claimed.append(done)
                    _write_early(early, self._folder / stem, self._formats, self._write, done)
        if lanes > 1:
            self._claim_rest()
        else:
            self._next()

    def _claim_rest(self) -> None:
        """Give a worker with its helper every figure left, in one task (a done-callback:
        never raises)."""
        with self._lock:
            stems = [s for s in self._left if s not in self._early]
            if not stems:
                return
            try:
                batch = self._workers._pool.submit(
                    _render_many, str(self._folder), stems, self._formats, self._write
                )
            except RuntimeError:  # the pool is shut down: the caller draws them
                return
            futures = {stem: Future() for stem in stems}
            for stem, future in futures.items():
                self._left.remove(stem)
                self._theirs[stem] = future
                self._workers._claimed.append(future)
        batch.add_done_callback(lambda batch: _split(batch, futures))

    def _next(self, previous: Future | None = None) -> None:
        """Give the worker that finished ``previous`` the next figure from the front (a
        done-callback: never raises)."""
        if previous is not None and (previous.cancelled() or previous.exception() is not None):
            return  # the error reaches the caller through wait()
        with self._lock:
            stems = [s for s in self._left if s not in self._early]
            if not stems:
                return
            stem = stems[0]
            try:
                future = self._workers._pool.submit(
                    _render, str(self._folder), stem, self._formats, self._write
                )
            except RuntimeError:  # the pool is shut down: the caller draws it
                return
            self._left.remove(stem)
            self._theirs[stem] = future
            self._workers._claimed.append(future)
        future.add_done_callback(self._next)

    def take(self) -> str | None:
        """The next figure for the calling process to draw (from the back), or ``None``
        when every figure is taken.

        With a worker that forks a helper and has its imports, the first call waits (up to
        :data:`HELPER_WAIT_S`, once) for it to take the figures: drawing one here would cost
        this process matplotlib's import, more than the worker needs to be ready.
        """
        if not self._waited and self._workers.helper and self._workers.ready():
            self._waited = True
            self._first_ready.wait(HELPER_WAIT_S)
        with self._lock:
            return self._left.pop() if self._left else None

    def wait(self) -> dict[str, tuple[list[str], bytes]]:
        """Wait for the workers' figures: stem -> ``(paths, png_bytes)``."""
        with self._lock:
            theirs = dict(self._theirs)
        return {stem: future.result() for stem, future in theirs.items()}


def _split(batch: Future, futures: dict[str, Future]) -> None:
    """Hand a batch's results (stem -> result) to each stem's future, or its error to all
    (a done-callback: never raises)."""
    if batch.cancelled():
        for future in futures.values():
            future.cancel()
        return
    error = batch.exception()
    for stem, future in futures.items():
        if error is not None:
            future.set_exception(error)
        else:
            future.set_result(batch.result()[stem])


def start_figure_workers(
    run_dir: Path | None, n_workers: int | None = None, config: Any = None
) -> FigureWorkers | None:
    """Start figure workers for ``run_dir`` (:func:`default_figure_workers` by default), or
    ``None`` where no processes are to be used; ``config``: see :class:`FigureWorkers`."""
    n = default_figure_workers() if n_workers is None else int(n_workers)
    if n < 1:
        return None
    return FigureWorkers(run_dir, n, config)
