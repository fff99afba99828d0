"""Parameter sweeps on Dask: ``hapsplan sweep SWEEP.toml``.

A sweep file names a base configuration and a grid of values; every point of the grid's
Cartesian product is one ``hapsplan run``::

    base = "wall_street.toml"          # optional; default: the built-in defaults
    [sweep]                            # optional
    out = "runs/threshold-sweep"       # default: runs/sweep-<file stem>
    figures = false                    # figures and report.html for every run (default off)
    workers = 4                        # local worker processes (default: one per core)
    [grid]                             # dotted configuration keys -> lists of values
    "optimizer.threshold_m" = [18, 20, 22]
    "optimizer.seed" = [1, 2, 3]
    "receivers.seed" = [1, 2]
    "optimizer.population" = [20]      # a one-value list sets a key for every run

Relative paths (``base``, ``out``, ``city.source``, ``receivers.csv``, ``orbits.path``) are
relative to the sweep file. Every grid point is validated with
:func:`hapsplan.config.parse_config` before anything runs; a bad key or value ends the
command with the usual one-sentence :class:`~hapsplan.config.ConfigError` (exit status 2).

Each run has a stable id, the first 12 hex digits of the SHA-256 of its fully resolved
configuration (base and grid values; the ``[output]`` section excluded), and its folder
``OUT/runs/<id>/`` is written by :func:`hapsplan.runner.run_experiment`, exactly as
``hapsplan run --out`` writes it (``config.toml``, ``checkpoint.json``, ``history.csv``,
``summary.json``; figures only with ``figures = true``). ``OUT/sweep.csv`` holds one row per
run and is rewritten atomically each time a run finishes; at the end
``OUT/sweep_min_count_vs_threshold.png`` (and ``.pdf``) shows the HAPS count each run needs
against its threshold, with the spread over the other grid values.

Where the runs execute
----------------------
By default a :class:`distributed.LocalCluster` is started in-process with one
single-threaded worker process per core (``--workers N`` for another number;
``--workers 0`` runs everything serially in this process, for debugging). ``--scheduler
tcp://HOST:PORT`` connects to a running Dask scheduler instead, so the same command runs on
any cluster Dask can start, with no change to this code: ``dask scheduler`` and
``dask worker`` by hand, ``dask-jobqueue`` (``SLURMCluster``, ``PBSCluster``, ...) or
``dask-kubernetes`` (``KubeCluster``); start the cluster, then pass its scheduler address.
The workers need the same hapsplan version installed, and ``OUT`` (and any input files)
must be on a filesystem that this process and the workers share: the workers write the run
folders, this process writes ``sweep.csv`` and the figure. Dask starts its worker processes
with ``MALLOC_TRIM_THRESHOLD_=65536``, which makes a run about 30 % slower (page faults on its
many mid-sized temporaries); the local cluster starts them without it, and on a cluster of
your own the Dask setting ``distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_: null``
does the same.

Shared inputs are loaded once per worker process, not once per run: the city (its mesh and
Embree scene) and the orbit file are kept in module-level caches of the worker, keyed by
their configuration and the file's size and modification time, and each run's scenario is
built around them (:meth:`hapsplan.scenario.Scenario.from_config` with ``city=`` and
``constellation=``); the result is the same scenario a fresh load gives.

Failures and resuming
---------------------
A run that raises is retried once (Dask ``retries=1``); if it fails again its row in
``sweep.csv`` has status ``failed`` and the error message (the traceback goes to
``runs/<id>/error.txt``), and the sweep goes on. The command's exit status (set by
:mod:`hapsplan.cli`) is 0 when every run completed, 1 when some failed, 130 on Ctrl-C.
``hapsplan sweep --resume`` skips runs whose folder holds a complete ``summary.json`` and
runs the others; a run interrupted mid-way continues from its checkpoint (``hapsplan run
--resume``) to the result an uninterrupted run gives.
"""

from __future__ import annotations

import contextlib
import csv
import difflib
import functools
import hashlib
import io
import itertools
import json
import logging
import os
import sys
import time
import traceback
import uuid
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import date, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from hapsplan._format import csv_cell, metres_text
from hapsplan.build import load_city, load_orbits
from hapsplan.config import (
    CityConfig,
    ConfigError,
    OrbitsConfig,
    RunConfig,
    load_config,
    parse_config,
    read_toml,
)
from hapsplan.report import style as report_style
from hapsplan.rundir import CHECKPOINT, SUMMARY, atomic_write_text, read_summary, summary_float
from hapsplan.runner import RunInterrupted, run_experiment
from hapsplan.scenario import Scenario

if TYPE_CHECKING:
    from distributed import Client
    from matplotlib.figure import Figure

    from hapsplan.city import City

__all__ = [
    "SweepRun",
    "Sweep",
    "load_sweep",
    "run_id",
    "run_one",
    "run_sweep",
    "execute_sweep",
    "write_sweep_csv",
    "fig_min_count_vs_threshold",
    "worker_cache_info",
    "CSV_NAME",
    "FIGURE_STEM",
]

CSV_NAME = "sweep.csv"
FIGURE_STEM = "sweep_min_count_vs_threshold"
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
_TOP_KEYS = ("base", "grid", "sweep")
_SWEEP_KEYS = ("out", "figures", "workers")
_PATH_KEYS = ("city.source", "receivers.csv", "orbits.path")
_EVENT_TOPIC = "hapsplan-sweep-"
_THRESHOLD_KEY = "optimizer.threshold_m"
_TRIM_KEY = "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"


# =========================================================================== the plan
@dataclass(frozen=True)
class SweepRun:
    """One point of a sweep's grid.

    Attributes
    ----------
    run_id : str
        Stable id: 12 hex digits of the SHA-256 of the resolved configuration.
    params : dict
        The grid values of this run, dotted key -> JSON-ready value, in grid order.
    config : RunConfig
        The validated configuration of the run (its ``output.dir`` is ``run_dir``).
    run_dir : Path
        ``OUT/runs/<run_id>``.
    """

    run_id: str
    params: dict[str, Any]
    config: RunConfig
    run_dir: Path


@dataclass(frozen=True)
class Sweep:
    """A sweep file, expanded and validated.

    Attributes
    ----------
    path : Path or None
        The sweep file (``None`` for a sweep built in Python).
    out : Path
        The sweep folder.
    keys : tuple of str
        The grid keys, in file order (the ``sweep.csv`` parameter columns).
    runs : tuple of SweepRun
        One per grid point, in row-major order of the grid.
    figures : bool
        Whether every run writes its figures and ``report.html``.
    workers : int or None
        Local worker processes asked for by the file (``None``: one per core).
    """

    path: Path | None
    out: Path
    keys: tuple[str, ...]
    runs: tuple[SweepRun, ...]
    figures: bool = False
    workers: int | None = None


def _plain(value: Any) -> Any:
    """A grid value as JSON-ready data (TOML datetimes become ISO 8601 strings)."""
    if isinstance(value, datetime):
        text = value.isoformat()
        return text[:-6] + "Z" if text.endswith("+00:00") else text
    if isinstance(value, date):
        return value.isoformat()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    return value


def run_id(config: RunConfig) -> str:
    """The stable id of a run: 12 hex digits of the SHA-256 of its resolved configuration.

    The ``[output]`` section (folder and figure switches) does not enter the hash.
    """
    data = config.model_dump(mode="json", exclude={"output"})
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]


def _nearest(key: str, options: Sequence[str]) -> str:
    close = difflib.get_close_matches(key, list(options), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _set_dotted(data: dict[str, Any], key: str, value: Any, where: str) -> None:
    parts = key.split(".")
    if any(not p for p in parts):
        raise ConfigError(f"{where}: '{key}' is not a dotted configuration key.")
    node = data
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{where}: '{key}' does not name a configuration value.")
        node = child
    node[parts[-1]] = value


def _rebase(value: Any, base_dir: Path) -> Any:
    if isinstance(value, str) and value and not Path(value).expanduser().is_absolute():
        return str((base_dir / value).resolve())
    return value


def _expand(
    base: dict[str, Any],
    grid: Mapping[str, Sequence[Any]],
    out: Path,
    figures: bool,
    where: str,
) -> tuple[SweepRun, ...]:
    """Every grid point as a validated :class:`SweepRun` (ConfigError on the first bad one)."""
    keys = list(grid)
    runs: list[SweepRun] = []
    seen: dict[str, dict[str, Any]] = {}
    for values in itertools.product(*(grid[k] for k in keys)):
        data = json.loads(json.dumps(base))  # a deep copy of plain data
        params = {}
        for key, value in zip(keys, values, strict=True):
            _set_dotted(data, key, value, where)
            params[key] = _plain(value)
        config = parse_config(data, where=where)
        rid = run_id(config)
        if rid in seen:
            raise ConfigError(
                f"{where}: the grid points {seen[rid]} and {params} are the same run; "
                "list each value once."
            )
        seen[rid] = params
        run_dir = out / "runs" / rid
        output = config.output.model_copy(
            update={"dir": run_dir, "figures": figures, "report": figures}
        )
        runs.append(SweepRun(rid, params, config.model_copy(update={"output": output}), run_dir))
    return tuple(runs)


def load_sweep(path: str | Path, out: str | Path | None = None) -> Sweep:
    """Read, expand and validate a sweep file.

    Parameters
    ----------
    path : str or Path
        The sweep TOML file.
    out : str or Path, optional
        The sweep folder (overrides ``[sweep] out``; default ``runs/sweep-<stem>``).

    Returns
    -------
    Sweep

    Raises
    ------
    ConfigError
        One sentence naming the first problem: unreadable file, unknown key, a grid value
        that is not a non-empty list, or an invalid configuration at some grid point.
    """
    path = Path(path)
    doc = read_toml(path, "sweep file")
    where = str(path)
    for key in doc:
        if key not in _TOP_KEYS:
            raise ConfigError(
                f"{where}: unknown key '{key}' at the top level{_nearest(key, _TOP_KEYS)}; "
                "a sweep file has base, [sweep] and [grid]."
            )
    base_dir = path.parent
    settings = doc.get("sweep", {})
    if not isinstance(settings, dict):
        raise ConfigError(f"{where}: 'sweep' must be a table ([sweep]).")
    for key in settings:
        if key not in _SWEEP_KEYS:
            raise ConfigError(
                f"{where}: unknown key '{key}' in [sweep]{_nearest(key, _SWEEP_KEYS)}."
            )
    figures = settings.get("figures", False)
    if not isinstance(figures, bool):
        raise ConfigError(f"{where}: sweep.figures must be true or false (got {figures!r}).")
    workers = settings.get("workers")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)):
        raise ConfigError(f"{where}: sweep.workers must be an integer (got {workers!r}).")
    if workers is not None and workers < 0:
        raise ConfigError(f"{where}: sweep.workers must be at least 0 (got {workers!r}).")
    if out is None and "out" in settings:
        if not isinstance(settings["out"], str) or not settings["out"]:
            raise ConfigError(
                f"{where}: sweep.out must be a folder name (got {settings['out']!r})."
            )
        out = Path(_rebase(settings["out"], base_dir))
    out = Path(out) if out is not None else Path("runs") / f"sweep-{path.stem}"

    if "base" in doc:
        if not isinstance(doc["base"], str) or not doc["base"]:
            raise ConfigError(f"{where}: base must be the path of a configuration file.")
        base_config = load_config(_rebase(doc["base"], base_dir))
    else:
        base_config = RunConfig()
    base = base_config.model_dump(mode="json", exclude_none=True, exclude={"output"})

    grid = doc.get("grid", {})
    if not isinstance(grid, dict):
        raise ConfigError(f"{where}: 'grid' must be a table ([grid]).")
    clean: dict[str, list[Any]] = {}
    for key, values in grid.items():
        if isinstance(values, dict):
            raise ConfigError(
                f'{where}: [grid] keys are dotted and quoted, e.g. "optimizer.seed" = [1, 2] '
                f"(got a table '{key}')."
            )
        if key.split(".")[0] == "output":
            raise ConfigError(
                f"{where}: [grid] cannot set '{key}'; the sweep decides each run's output "
                "(use [sweep] out and figures)."
            )
        if not isinstance(values, list) or not values:
            raise ConfigError(
                f"{where}: [grid] '{key}' needs a non-empty list of values (got {values!r})."
            )
        if key in _PATH_KEYS:
            values = [_rebase(v, base_dir) for v in values]
        clean[key] = values
    runs = _expand(base, clean, out, figures, f"{where} [grid]")
    return Sweep(path=path, out=out, keys=tuple(clean), runs=runs, figures=figures, workers=workers)


# =========================================================================== worker side
#: Fields of ``[city]`` and ``[orbits]`` that decide what is loaded (the rest only select).
_CITY_LOAD_FIELDS = frozenset(
    {
        "source",
        "format",
        "origin_lla",
        "height_property",
        "ground_property",
        "height_units",
        "metres_per_level",
    }
)
_ORBITS_LOAD_FIELDS = frozenset({"source", "path", "systems"})


def _file_token(path: Path | None) -> str | None:
    """Identity of an input file's contents for the caches: path, size, modification time."""
    if path is None:
        return None
    st = Path(path).stat()
    return f"{Path(path).resolve()}|{st.st_size}|{st.st_mtime_ns}"


@functools.lru_cache(maxsize=4)
def _cached_city(city_json: str, token: str | None) -> City:
    return load_city(CityConfig.model_validate_json(city_json))


@functools.lru_cache(maxsize=4)
def _cached_orbits(orbits_json: str, token: str | None) -> Any:
    return load_orbits(OrbitsConfig.model_validate_json(orbits_json))


def _in_dask_worker() -> bool:
    try:  # Dask: imported only to ask whether this process is a Dask worker
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):
        return False
    return True


def _shared_scenario(config: RunConfig) -> Scenario:
    """The scenario of ``config``, built around this process's cached city and orbits.

    In a Dask worker the city's ray casting runs on the task's own thread: the workers
    already use every core, one run each, and helper threads would only compete with them
    (the results do not depend on the number of threads).
    """
    cc, oc = config.city, config.orbits
    city = _cached_city(cc.model_dump_json(include=_CITY_LOAD_FIELDS), _file_token(cc.source))
    if _in_dask_worker():
        city.engine.n_threads = 1
    orbits = _cached_orbits(oc.model_dump_json(include=_ORBITS_LOAD_FIELDS), _file_token(oc.path))
    return Scenario.from_config(config, city=city, constellation=orbits)


def worker_cache_info() -> dict[str, dict[str, int]]:
    """Hits and misses of this process's city and orbit caches (``client.run`` it)."""
    out = {}
    for name, cached in (("city", _cached_city), ("orbits", _cached_orbits)):
        info = cached.cache_info()
        out[name] = {"hits": info.hits, "misses": info.misses, "size": info.currsize}
    return out


def _completed_summary(run_dir: Path) -> dict[str, Any] | None:
    """The summary of a finished run folder, or ``None`` when the run is not complete.

    A run is complete once ``summary.json`` holds its result and the timing of its outputs
    (the runner writes that last, after the figures).
    """
    path = Path(run_dir) / SUMMARY
    try:
        summary = read_summary(path)
    except (OSError, ValueError):
        return None
    timing = summary.get("timing_s") if isinstance(summary, dict) else None
    if not isinstance(timing, dict) or "outputs" not in timing or "best" not in summary:
        return None
    return summary


def _result_of(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The ``sweep.csv`` result fields of a run summary."""
    best = summary["best"]

    return {
        "count": int(best["count"]),
        "mean_crlb_m": summary_float(best["mean_crlb_m"]),
        "feasible": bool(best["feasible"]),
        "satellite_only_mean_crlb_m": summary_float(summary["satellite_only_mean_crlb_m"]),
        "evaluations": int(summary["evaluations"]),
        "wall_s": float(summary["elapsed_s"]),
    }


def _log_attempt(topic: str) -> None:
    """Record an attempt as a Dask event under ``topic`` (no-op outside a Dask worker)."""
    try:  # Dask: imported only to ask whether this process is a Dask worker
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return
    worker.log_event(topic, {"worker": worker.address, "time": time.time()})


def run_one(run: SweepRun, event_topic: str | None = None) -> dict[str, Any]:
    """Run one grid point (the Dask task): fresh, resumed from its checkpoint, or read back.

    Parameters
    ----------
    run : SweepRun
        The run.
    event_topic : str, optional
        Dask event topic under which each attempt is logged (the client counts them).

    Returns
    -------
    dict
        ``count``, ``mean_crlb_m``, ``feasible``, ``satellite_only_mean_crlb_m``,
        ``evaluations``, ``wall_s`` (the run's total optimisation time, over all its
        attempts) and ``resumed``.
    """
    if event_topic is not None:
        _log_attempt(event_topic)
    done = _completed_summary(run.run_dir)
    if done is not None:
        return {**_result_of(done), "resumed": False}
    resume = (run.run_dir / CHECKPOINT).exists()
    summary = run_experiment(
        None if resume else run.config,
        run.run_dir,
        resume=resume,
        overrides=run.params,
        scenario_factory=_shared_scenario,
    )
    return {**_result_of(summary), "resumed": resume}


# =========================================================================== client side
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
        summary = _completed_summary(run.run_dir) if resume else None
        if summary is None:
            todo.append(run)
        else:
            ledger.rows[run.run_id] = {**_result_of(summary), "status": "done", "error": ""}
    skipped = len(sweep.runs) - len(todo)
    ledger.finished = skipped
    ledger.flush()
    where = "this process" if serial else _cluster_name(client)
    ledger.say(
        f"sweep: {len(sweep.runs)} runs"
        + (f" ({skipped} already complete)" if skipped else "")
        + f" in {where}; results in {out / CSV_NAME}"
    )
    if serial:
        _serial(todo, ledger)
    else:
        _distributed(todo, ledger, client)
    write_summary_figure(sweep, ledger.rows)
    n_failed = sum(r["status"] == "failed" for r in ledger.rows.values())
    ledger.say(
        f"sweep: {len(sweep.runs) - n_failed} of {len(sweep.runs)} runs complete"
        + (f", {n_failed} failed" if n_failed else "")
        + f", in {time.perf_counter() - ledger.t0:.1f} s"
    )
    return ledger.rows


def _cluster_name(client: Client) -> str:
    n = len(client.scheduler_info().get("workers", {}))
    link = getattr(client, "dashboard_link", None)
    text = f"{client.scheduler.address} ({n} worker{'s' if n != 1 else ''})"
    return text + (f", dashboard {link}" if link else "")


# =========================================================================== figure
def _is_spread_key(key: str) -> bool:
    """Grid keys whose values are repetitions of one design (their spread is plotted)."""
    last = key.rsplit(".", 1)[-1]
    return last == "seed" or "epoch" in last


def fig_min_count_vs_threshold(
    sweep: Sweep, rows: Mapping[str, Mapping[str, Any]], *, width_in: float | None = None
) -> Figure:
    """HAPS count each completed run needs against its CRLB threshold.

    Runs are grouped by threshold and by the grid keys that are not seeds or epochs (one
    colour each); within a group every run is a dot (seeds, epochs), with the median as a
    bar and the min–max range as a line. Runs that meet no threshold up to ``N_max`` are
    hollow dots above ``N_max``.

    Parameters
    ----------
    sweep : Sweep
        The sweep.
    rows : mapping of run id to dict
        The ``sweep.csv`` rows; only ``done`` runs are drawn.
    width_in : float, optional
        Figure width [in] (default: one IEEE column).

    Returns
    -------
    matplotlib.figure.Figure
    """
    # matplotlib is imported when a figure is drawn: the workers import this module too
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    width_in = width_in or report_style.COLUMN_WIDTH_IN
    varied = [k for k in sweep.keys if len({csv_cell(r.params[k]) for r in sweep.runs}) > 1]
    design_keys = [k for k in varied if k != _THRESHOLD_KEY and not _is_spread_key(k)]
    done = [
        (run, rows[run.run_id])
        for run in sweep.runs
        if rows.get(run.run_id, {}).get("status") == "done"
    ]
    n_max = max((run.config.haps.count_max for run in sweep.runs), default=8)
    groups: dict[tuple, list[tuple[float, int, bool]]] = {}
    for run, row in done:
        label = tuple(csv_cell(run.params[k]) for k in design_keys)
        groups.setdefault(label, []).append(
            (run.config.optimizer.threshold_m, int(row["count"]), bool(row["feasible"]))
        )
    thresholds = sorted({t for pts in groups.values() for t, _, _ in pts})
    step = float(np.min(np.diff(thresholds))) if len(thresholds) > 1 else 1.0
    palette = report_style.OKABE_ITO
    colors = [palette[c] for c in ("blue", "orange", "green", "vermillion", "purple", "sky")]
    rng = np.random.default_rng(0)  # jitter only; fixed so the figure is reproducible
    with report_style.figure_style():
        fig = report_style.new_figure(width_in, 0.75 * width_in)
        ax = fig.add_subplot()
        handles = []
        n_groups = max(len(groups), 1)
        width = 0.5 * step / n_groups  # horizontal slot of one group at one threshold
        for g, (label, pts) in enumerate(sorted(groups.items())):
            color = colors[g % len(colors)]
            offset = (g - (n_groups - 1) / 2) * width
            for tau in thresholds:
                here = [(c, ok) for t, c, ok in pts if t == tau]
                if not here:
                    continue
                y = np.array([c if ok else n_max + 1 for c, ok in here], dtype=float)
                ok = np.array([k for _, k in here], dtype=bool)
                x = tau + offset + rng.uniform(-0.2, 0.2, len(y)) * width
                ax.plot(x[ok], y[ok], ls="none", marker="o", ms=3.5, color=color, alpha=0.7)
                ax.plot(x[~ok], y[~ok], ls="none", marker="o", ms=3.5, mfc="none", color=color)
                ax.vlines(tau + offset, y.min(), y.max(), color=color, lw=1.0)
                ax.hlines(
                    np.median(y),
                    tau + offset - 0.3 * width,
                    tau + offset + 0.3 * width,
                    color=color,
                    lw=1.8,
                )
            name = ", ".join(
                f"{k.rsplit('.', 1)[-1]}={v}" for k, v in zip(design_keys, label, strict=True)
            )
            handles.append(
                Line2D(
                    [],
                    [],
                    color=color,
                    marker="o",
                    ms=3.5,
                    lw=1.8,
                    label=f"{name or 'runs'} (n = {len(pts)})",
                )
            )
        if any(not ok for pts in groups.values() for _, _, ok in pts):
            ax.axhline(n_max + 0.5, color="k", lw=0.5, ls=":")
            handles.append(
                Line2D(
                    [],
                    [],
                    ls="none",
                    marker="o",
                    mfc="none",
                    color="k",
                    label=f"none up to {n_max} HAPS",
                )
            )
        ax.set_xlabel(r"CRLB threshold $\tau$ [m]")
        ax.set_ylabel("HAPS needed (median, min–max)")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        if thresholds:
            ax.set_xticks(thresholds)
            ax.set_xlim(thresholds[0] - 0.6 * step, thresholds[-1] + 0.6 * step)
        ax.grid(True, axis="y")
        if handles:
            ax.legend(handles=handles, loc="best", fontsize=6.5)
    return fig


def write_summary_figure(sweep: Sweep, rows: Mapping[str, Mapping[str, Any]]) -> list[Path]:
    """Write ``OUT/sweep_min_count_vs_threshold.png`` and ``.pdf`` (none without results)."""
    if not any(row.get("status") == "done" for row in rows.values()):
        return []
    png, pdf, _ = report_style.save_figure(
        fig_min_count_vs_threshold(sweep, rows), sweep.out / FIGURE_STEM
    )
    return [png, pdf]


# =========================================================================== command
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
    with dask.config.set({_TRIM_KEY: None}):
        # every task failure is reported in sweep.csv and error.txt; the workers' own
        # "Compute Failed" log records would only repeat them on stderr
        cluster = factory(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            silence_logs=logging.CRITICAL,
        )
    with cluster, Client(cluster) as client:
        return run_sweep(sweep, client=client, resume=resume, log=log)
