"""The client side of a sweep: where the runs execute, ``sweep.csv`` and the progress lines.

See :mod:`hapsplan.sweep` for where the runs execute, failures and resuming.
"""

from __future__ import annotations

import contextlib
import csv
import io
import logging
import os
import signal
import sys
import threading
import time
import traceback
import uuid
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from hapsplan._format import csv_cell, metres_text
from hapsplan.rundir import CHECKPOINT, atomic_write_text, remove_stale_temporaries
from hapsplan.runner import RunInterrupted
from hapsplan.sweep.figure import write_summary_figure
from hapsplan.sweep.plan import Sweep, SweepRun, load_sweep
from hapsplan.sweep.worker import completed_summary, run_one, summary_row

if TYPE_CHECKING:
    from distributed import Client

__all__ = ["CSV_NAME", "RESULT_COLUMNS", "RETRIES", "execute_sweep", "run_sweep", "write_sweep_csv"]

CSV_NAME = "sweep.csv"
#: Dask retries of a failed run (one retry, then the failure is recorded).
RETRIES = 1
#: Result columns of ``sweep.csv``, after ``run_id`` and the grid keys.
RESULT_COLUMNS = (
    "count",
    "mean_crlb_m",
    "feasible",
    "satellite_only_mean_crlb_m",
    "evaluations",
    "wall_s",
    "status",
    "attempts",
    "error",
)
_EVENT_TOPIC = "hapsplan-sweep-"
_TRIM_KEY = "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"


def write_sweep_csv(path: Path, sweep: Sweep, rows: Mapping[str, Mapping[str, Any]]) -> None:
    """Write ``sweep.csv`` atomically: one row per run, in grid order.

    Parameters
    ----------
    path : Path
        Target file.
    sweep : Sweep
        The sweep (its runs and grid keys give the rows and parameter columns).
    rows : mapping of run id to dict
        The known results (:data:`RESULT_COLUMNS`); runs without an entry are ``pending``.
    """
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["run_id", *sweep.keys, *RESULT_COLUMNS])
    for run in sweep.runs:
        row = rows.get(run.run_id, {"status": "pending"})
        writer.writerow(
            [run.run_id]
            + [csv_cell(run.params[k]) for k in sweep.keys]
            + [csv_cell(row.get(c)) for c in RESULT_COLUMNS]
        )
    atomic_write_text(path, buf.getvalue())


def _describe(run: SweepRun) -> str:
    return ", ".join(f"{k}={csv_cell(v)}" for k, v in run.params.items()) or "base"


def _one_line(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".strip()
    return " ".join(text.split())


class _Ledger:
    """The client's record of the sweep: rows, ``sweep.csv`` and progress lines."""

    def __init__(self, sweep: Sweep, log: TextIO | None) -> None:
        self.sweep = sweep
        self.log = log if log is not None else sys.stderr
        self.rows: dict[str, dict[str, Any]] = {}
        self.finished = 0
        self.t0 = time.perf_counter()

    def say(self, text: str) -> None:
        print(text, file=self.log, flush=True)

    def flush(self) -> None:
        write_sweep_csv(self.sweep.out / CSV_NAME, self.sweep, self.rows)

    def done(self, run: SweepRun, result: Mapping[str, Any], attempts: int | None) -> None:
        self.rows[run.run_id] = {**result, "status": "done", "attempts": attempts, "error": ""}
        (run.run_dir / "error.txt").unlink(missing_ok=True)
        self.finished += 1
        self.flush()
        verdict = "meets" if result["feasible"] else "misses"
        self.say(
            f"[{self.finished}/{len(self.sweep.runs)}] {run.run_id} ({_describe(run)}): "
            f"{result['count']} HAPS, mean 3D CRLB {metres_text(result['mean_crlb_m'])} "
            f"({verdict} tau), {result['wall_s']:.1f} s"
            + (", resumed" if result.get("resumed") else "")
        )

    def failed(self, run: SweepRun, exc: BaseException, tb: str, attempts: int | None) -> None:
        message = _one_line(exc)
        self.rows[run.run_id] = {"status": "failed", "attempts": attempts, "error": message}
        with contextlib.suppress(OSError):  # a folder the workers cannot share with us
            atomic_write_text(run.run_dir / "error.txt", tb or message + "\n")
        self.finished += 1
        self.flush()
        self.say(
            f"[{self.finished}/{len(self.sweep.runs)}] {run.run_id} ({_describe(run)}): "
            f"failed after {attempts or RETRIES + 1} attempts: {message}"
        )


def _serial(runs: Iterable[SweepRun], ledger: _Ledger) -> None:
    for run in runs:
        for attempt in range(1, RETRIES + 2):
            try:
                result = run_one(run)
            except RunInterrupted:
                raise KeyboardInterrupt from None
            except Exception as exc:
                if attempt <= RETRIES:
                    continue
                ledger.failed(run, exc, traceback.format_exc(), attempt)
            else:
                ledger.done(run, result, attempt)
            break


def _attempts(client: Client, topic: str) -> int | None:
    try:
        return len(client.get_events(topic)) or None
    except Exception:  # events are diagnostics; never fail a sweep over them
        return None


def _distributed(runs: Sequence[SweepRun], ledger: _Ledger, client: Client) -> None:
    from distributed import as_completed  # Dask: imported only where a cluster is used

    token = uuid.uuid4().hex[:8]  # this invocation's tasks and events, on a shared scheduler
    futures = {}
    for run in runs:
        topic = f"{_EVENT_TOPIC}{token}-{run.run_id}"
        future = client.submit(
            run_one,
            run,
            topic,
            key=f"hapsplan-run-{run.run_id}-{token}",
            retries=RETRIES,
            pure=False,
        )
        futures[future.key] = (future, run, topic)
    for future in as_completed([f for f, _, _ in futures.values()]):
        _, run, topic = futures[future.key]
        if future.status == "finished":
            ledger.done(run, future.result(), _attempts(client, topic))
        else:
            try:
                exc = future.exception()
                tb = "".join(traceback.format_exception(type(exc), exc, future.traceback()))
            except Exception as lost:  # cancelled: the scheduler or the cluster went away
                exc, tb = lost, ""
            ledger.failed(run, exc, tb, _attempts(client, topic))
        future.release()


def run_sweep(
    sweep: Sweep,
    *,
    client: Client | None = None,
    serial: bool = False,
    resume: bool = False,
    log: TextIO | None = None,
) -> dict[str, dict[str, Any]]:
    """Execute a sweep and write ``sweep.csv`` and the summary figure.

    Parameters
    ----------
    sweep : Sweep
        The expanded sweep (:func:`load_sweep`).
    client : distributed.Client, optional
        Where to run (a client of a ``LocalCluster`` or of any running scheduler).
        Required unless ``serial``.
    serial : bool
        Run in this process, one run after the other (with the same retry rule).
    resume : bool
        Skip runs whose folder holds a complete ``summary.json``; without it, ``sweep.out``
        must not hold a sweep yet.
    log : file, optional
        Where the progress lines go (default: ``sys.stderr`` at the time of the call).

    Returns
    -------
    dict of run id to dict
        Each run's ``sweep.csv`` row (result columns).

    Raises
    ------
    ValueError
        When ``sweep.out`` already holds a sweep and ``resume`` is false.
    KeyboardInterrupt
        On Ctrl-C; ``sweep.csv`` then holds every run finished so far.
    """
    if client is None and not serial:
        raise ValueError("run_sweep needs a Dask client, or serial=True")
    out = sweep.out
    if not resume and ((out / CSV_NAME).exists() or any((out / "runs").glob("*/config.toml"))):
        raise ValueError(
            f"{out} already holds a sweep; continue it with --resume or choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    ledger = _Ledger(sweep, log)
    todo = []
    for run in sweep.runs:
        summary = completed_summary(run.run_dir) if resume else None
        if summary is None:
            todo.append(run)
        else:
            ledger.rows[run.run_id] = {**summary_row(summary), "status": "done", "error": ""}
    skipped = len(sweep.runs) - len(todo)
    ledger.finished = skipped
    ledger.flush()
    where = "this process" if serial else _cluster_name(client)
    ledger.say(
        f"sweep: {len(sweep.runs)} runs"
        + (f" ({skipped} already complete)" if skipped else "")
        + f" in {where}; results in {out / CSV_NAME}"
    )
    try:
        if serial:
            _serial(todo, ledger)
        else:
            _distributed(todo, ledger, client)
    except KeyboardInterrupt:
        _mark_interrupted(sweep, ledger.rows)
        raise
    write_summary_figure(sweep, ledger.rows)
    n_failed = sum(r["status"] == "failed" for r in ledger.rows.values())
    ledger.say(
        f"sweep: {len(sweep.runs) - n_failed} of {len(sweep.runs)} runs complete"
        + (f", {n_failed} failed" if n_failed else "")
        + f", in {time.perf_counter() - ledger.t0:.1f} s"
    )
    return ledger.rows


def _mark_interrupted(sweep: Sweep, rows: dict[str, dict[str, Any]]) -> None:
    """After Ctrl-C: each unfinished run's row in ``sweep.csv`` says what its folder holds.

    A run whose folder holds a complete summary (it finished as the sweep stopped) is
    ``done``; one with a folder but no complete summary is ``interrupted`` (``--resume``
    continues it from its checkpoint, or starts it again without one); a run never started
    stays ``pending``.
    """
    for run in sweep.runs:
        if rows.get(run.run_id, {}).get("status") in ("done", "failed"):
            continue
        if not run.run_dir.is_dir():
            rows.pop(run.run_id, None)
            continue
        summary = completed_summary(run.run_dir)
        if summary is not None:
            rows[run.run_id] = {**summary_row(summary), "status": "done", "error": ""}
        elif (run.run_dir / CHECKPOINT).exists():
            rows[run.run_id] = {
                "status": "interrupted",
                "error": "stopped by Ctrl-C; --resume continues it from its checkpoint",
            }
        else:
            rows[run.run_id] = {
                "status": "interrupted",
                "error": "stopped by Ctrl-C before its first checkpoint; --resume starts it again",
            }
    write_sweep_csv(sweep.out / CSV_NAME, sweep, rows)


def _tidy_after_interrupt(sweep: Sweep) -> None:
    """Once the local workers are gone: delete what their killed writers left, fix the rows.

    A worker stopped by the cluster's shutdown may leave the temporary file of an atomic
    write (never a half-written target) and may have finished its run after
    :func:`_mark_interrupted` looked.
    """
    rows: dict[str, dict[str, Any]] = {}
    path = sweep.out / CSV_NAME
    with contextlib.suppress(OSError):
        rows = {r["run_id"]: dict(r) for r in csv.DictReader(io.StringIO(path.read_text()))}
    for run in sweep.runs:
        if run.run_dir.is_dir():
            remove_stale_temporaries(run.run_dir)
    _mark_interrupted(sweep, rows)


@contextlib.contextmanager
def _workers_ignore_ctrl_c():
    """Start local worker processes that ignore SIGINT; Ctrl-C then reaches this process only.

    A terminal's Ctrl-C goes to every process of the foreground group, so Dask's worker
    processes would each raise ``KeyboardInterrupt`` and print their tracebacks. A signal
    that is ignored (``SIG_IGN``) stays ignored across ``exec``, and Python keeps it so, so
    worker processes spawned while this process ignores SIGINT never see it; this process
    restores its own handler as soon as they have started, then handles Ctrl-C alone and
    shuts the cluster down. A Ctrl-C while the workers start (a few seconds) is ignored.
    """
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        with warnings.catch_warnings():
            # the dashboard moves to a free port when 8787 is taken, and says so (its link is
            # printed with the sweep's first line)
            warnings.filterwarnings("ignore", message="Port .* is already in use")
            yield
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)


def _cluster_name(client: Client) -> str:
    n = len(client.scheduler_info().get("workers", {}))
    link = getattr(client, "dashboard_link", None)
    text = f"{client.scheduler.address} ({n} worker{'s' if n != 1 else ''})"
    return text + (f", dashboard {link}" if link else "")


def execute_sweep(
    sweep_file: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    out: str | Path | None = None,
    resume: bool = False,
    log: TextIO | None = None,
    cluster_factory: Callable[..., Any] | None = None,
) -> dict[str, dict[str, Any]]:
    """What ``hapsplan sweep`` does: expand, validate and run a sweep file.

    Parameters
    ----------
    sweep_file : str or Path
        The sweep TOML file.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://HOST:PORT``); default: a
        ``LocalCluster`` started here.
    workers : int, optional
        Local worker processes (default ``[sweep] workers`` or one per core; 0 runs the
        sweep serially in this process). Not allowed with ``scheduler``.
    out : str or Path, optional
        Sweep folder (default ``[sweep] out`` or ``runs/sweep-<stem>``).
    resume : bool
        Skip completed runs and continue unfinished ones.
    log : file, optional
        Where the progress lines go (default: ``sys.stderr``).
    cluster_factory : callable, optional
        Called like :class:`distributed.LocalCluster` (``n_workers``,
        ``threads_per_worker=1``, ``processes=True``, ``silence_logs``) to make the local
        cluster instead of it.

    Returns
    -------
    dict of run id to dict
        Each run's ``sweep.csv`` row (:func:`run_sweep`); a row's ``status`` is ``done``
        or ``failed``.

    Raises
    ------
    ConfigError
        For a bad sweep file, before anything runs (the CLI prints it, exit status 2).
    ValueError
        For ``--workers`` with ``--scheduler``, or an ``out`` that already holds a sweep.
    KeyboardInterrupt
        On Ctrl-C; ``sweep.csv`` then holds every run finished so far, and the same call
        with ``resume=True`` continues the sweep.
    """
    sweep = load_sweep(sweep_file, out)
    if scheduler is not None and workers is not None:
        raise ValueError("--workers sets the size of a local cluster; drop it with --scheduler")
    n_workers = workers if workers is not None else sweep.workers
    if n_workers is None:
        n_workers = os.cpu_count() or 1
    if n_workers < 0:
        raise ValueError(f"--workers must be at least 0 (got {n_workers})")
    if not resume and (
        (sweep.out / CSV_NAME).exists() or any((sweep.out / "runs").glob("*/config.toml"))
    ):
        raise ValueError(
            f"{sweep.out} already holds a sweep; continue it with --resume or choose another --out"
        )
    if scheduler is None and n_workers == 0:
        return run_sweep(sweep, serial=True, resume=resume, log=log)
    return _with_client(sweep, scheduler, n_workers, resume, log, cluster_factory)


def _with_client(
    sweep: Sweep,
    scheduler: str | None,
    n_workers: int,
    resume: bool,
    log: TextIO | None,
    cluster_factory: Callable[..., Any] | None,
) -> dict[str, dict[str, Any]]:
    # Dask is imported only where a cluster is used (not for --workers 0 or in a worker)
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler) as client:
            return run_sweep(sweep, client=client, resume=resume, log=log)
    factory = cluster_factory or LocalCluster
    # Dask starts worker processes with MALLOC_TRIM_THRESHOLD_=65536, which returns freed
    # memory to the system at once; for the many mid-sized temporaries of a run that costs
    # about 30 % in page faults, so the local workers keep glibc's default (an explicit
    # MALLOC_TRIM_THRESHOLD_ in the environment still wins).
    with dask.config.set({_TRIM_KEY: None}), _workers_ignore_ctrl_c():
        # every task failure is reported in sweep.csv and error.txt; the workers' own
        # "Compute Failed" log records would only repeat them on stderr
        cluster = factory(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            silence_logs=logging.CRITICAL,
        )
    try:
        with cluster, Client(cluster) as client:
            return run_sweep(sweep, client=client, resume=resume, log=log)
    except KeyboardInterrupt:
        _tidy_after_interrupt(sweep)  # the cluster, and with it every worker, has stopped
        raise
