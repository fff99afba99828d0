"""The worker side of a sweep: one run (the Dask task), and the inputs a worker keeps.

The city and the orbits are loaded once per worker process and kept in module-level caches
keyed by their configuration and the file's size and modification time; each run's scenario
is built around them (:meth:`hapsplan.scenario.Scenario.from_config` with ``city=`` and
``constellation=``), the same scenario a fresh load gives.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hapsplan.build import load_city, load_orbits
from hapsplan.city import City
from hapsplan.config import CityConfig, OrbitsConfig, RunConfig
from hapsplan.rundir import CHECKPOINT, SUMMARY, read_summary, summary_float
from hapsplan.runner import run_experiment
from hapsplan.scenario import Scenario
from hapsplan.sweep.plan import SweepRun

__all__ = ["completed_summary", "run_one", "summary_row", "worker_cache_info"]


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
        "default_height_m",
        "default_height_by_type",
        "crs",
        "terrain",
        "seed",
        "extent_m",
    }
)
_ORBITS_LOAD_FIELDS = frozenset({"source", "path", "systems"})


def _file_token(path: Path | str | None) -> str | None:
    """Identity of an input file's contents for the caches: path, size, modification time."""
    if path is None or isinstance(path, str):  # no file, or an ITU-R P.1410 city (no file)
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


def completed_summary(run_dir: Path) -> dict[str, Any] | None:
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


def summary_row(summary: Mapping[str, Any]) -> dict[str, Any]:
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
    done = completed_summary(run.run_dir)
    if done is not None:
        return {**summary_row(done), "resumed": False}
    resume = (run.run_dir / CHECKPOINT).exists()
    summary = run_experiment(
        None if resume else run.config,
        run.run_dir,
        resume=resume,
        overrides=run.params,
        scenario_factory=_shared_scenario,
    )
    return {**summary_row(summary), "resumed": resume}
