"""A study: cities x search methods x seeds on equal budgets, ``hapsplan study STUDY.toml``.

A study file names the cities, the methods and the seeds; every (city, method, seed) is one
*cell*, a budgeted run of :mod:`hapsplan.baselines` on that city's scenario::

    base = "wall_street.toml"      # optional run configuration every city shares
    [study]
    out = "runs/study"             # default: runs/study-<file stem>
    cities = ["wall-street", "suburban", "urban", "dense-urban", "high-rise-urban"]
    methods = ["asdnsga2", "pso"]  # default: every method of hapsplan.baselines.METHODS
    seeds = [1, 2, 3, 4, 5]        # or a number n: seeds 1..n
    budget = 1000                  # unique evaluations per cell (default N_pop + N_g N_pop)
    workers = 2                    # local worker processes (default: one per core)
    [settings]                     # dotted configuration keys applied to every city
    "receivers.count" = 60
    [cities.my-city]               # a city of one's own: its [city] keys
    source = "itu-p1410:urban"
    seed = 3

A city name is ``wall-street`` (the base configuration's city, the embedded Wall Street
model by default), one of the ITU-R P.1410 environments (``suburban``, ``urban``,
``dense-urban``, ``high-rise-urban``: ``[city] source = "itu-p1410:<name>"`` and the
base's other ``[city]`` keys, so seed 0 and 1 km unless the base's own city is such a city
and sets them), or the name of a ``[cities.<name>]`` table of ``[city]``
keys. Relative paths are relative to the study file.

Every cell writes ``OUT/cells/<city>/<method>-seed<seed>.json`` (atomically) with, for each
HAPS count, the best deployment the method found and its per-receiver statistics
(:func:`hapsplan.statistics.receiver_statistics`), so ``--resume`` skips finished cells.
At the end :func:`write_study` writes ``study.csv`` (one row per city, method, seed and
count), ``study_summary.csv`` (per city and count, count 0 being satellites only, the best
deployment found by any method and seed, its statistics and their reduction against
satellites only), ``study_methods.csv`` (per city, method and count, the spread over
seeds), ``study_pairwise.csv`` (the Mann-Whitney U tests of
:mod:`hapsplan.baselines.pairwise`) and the report page ``study.html`` with its figures
(:mod:`hapsplan.report.study`).

The cells run on the Dask machinery of :mod:`hapsplan.sweep`: a local cluster of
single-threaded worker processes by default, or the scheduler at ``--scheduler``; each
worker keeps the scenario of the city it last worked on.
"""

from __future__ import annotations

import contextlib
import csv
import difflib
import functools
import io
import json
import math
import os
import sys
import time
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from hapsplan._format import csv_cell
from hapsplan.baselines import BUDGETED, DISPLAY_NAMES, METHODS
from hapsplan.baselines.pairwise import PairwiseTest, elite_rank_keys, pairwise_tests
from hapsplan.config import (
    ITU_P1410_ENVIRONMENTS,
    ITU_P1410_PREFIX,
    ConfigError,
    RunConfig,
    load_config,
    parse_config,
    read_toml,
)
from hapsplan.rundir import atomic_write_text
from hapsplan.statistics import receiver_statistics

if TYPE_CHECKING:
    from distributed import Client

    from hapsplan.scenario import Scenario

__all__ = [
    "STUDY_CSV",
    "SUMMARY_CSV",
    "METHODS_CSV",
    "PAIRWISE_CSV",
    "STATISTICS",
    "Study",
    "StudyCell",
    "load_study",
    "run_cell",
    "run_study",
    "execute_study",
    "write_study",
]

STUDY_CSV = "study.csv"
SUMMARY_CSV = "study_summary.csv"
METHODS_CSV = "study_methods.csv"
PAIRWISE_CSV = "study_pairwise.csv"
#: The name of the base configuration's own city.
BASE_CITY = "wall-street"
#: Per-receiver statistics of every row: study.csv column -> receiver_statistics key.
STATISTICS = {
    "mean_crlb_m": "mean_m",
    "rms_crlb_m": "rms_m",
    "std_crlb_m": "std_m",
    "cv_crlb": "cv",
    "median_crlb_m": "median_m",
    "p95_crlb_m": "p95_m",
    "worst_crlb_m": "worst_m",
}
_TOP_KEYS = ("base", "study", "settings", "cities")
_STUDY_KEYS = ("out", "cities", "methods", "seeds", "budget", "workers")
_PATH_KEYS = ("source", "terrain")


def _closest(word: str, options: Sequence[str]) -> str:
    near = difflib.get_close_matches(word, options, n=1)
    return f" (did you mean {near[0]!r}?)" if near else ""


@dataclass(frozen=True)
class StudyCell:
    """One (city, method, seed) of a study.

    Attributes
    ----------
    city : str
    method : str
        Key of :data:`hapsplan.baselines.BUDGETED`.
    seed : int
    budget : int
        Unique evaluations.
    config : RunConfig
        The city's run configuration.
    path : Path
        The cell's result file.
    """

    city: str
    method: str
    seed: int
    budget: int
    config: RunConfig
    path: Path


@dataclass(frozen=True)
class Study:
    """A study file, read and validated.

    Attributes
    ----------
    path : Path or None
    out : Path
    cities : dict[str, RunConfig]
        City name -> run configuration, in file order.
    methods : tuple of str
    seeds : tuple of int
    budget : int
    workers : int or None
    """

    path: Path | None
    out: Path
    cities: dict[str, RunConfig]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    budget: int
    workers: int | None

    @property
    def cells(self) -> list[StudyCell]:
        """Every cell, city-major, then method, then seed."""
        return [
            StudyCell(
                city,
                method,
                seed,
                self.budget,
                config,
                self.out / "cells" / city / f"{method}-seed{seed}.json",
            )
            for city, config in self.cities.items()
            for method in self.methods
            for seed in self.seeds
        ]

    def settings(self, city: str) -> Any:
        """The optimiser settings of a city's configuration."""
        from hapsplan.optimize import OptimizerSettings

        return OptimizerSettings.from_config(self.cities[city])


def _int(value: Any, what: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(f"{what} must be an integer of at least {low}, got {value!r}.")
    return int(value)


def load_study(path: str | Path, out: str | Path | None = None) -> Study:
    """Read and validate a study file (see the module docstring).

    Parameters
    ----------
    path : str or Path
    out : str or Path, optional
        Study folder (default ``[study] out`` or ``runs/study-<file stem>``).

    Returns
    -------
    Study

    Raises
    ------
    ConfigError
        One sentence for an unknown key, method or city, or a bad value.
    """
    path = Path(path)
    data = read_toml(path, "study file")
    here = path.parent
    for key in data:
        if key not in _TOP_KEYS:
            raise ConfigError(
                f"study file {path}: unknown key {key!r}{_closest(key, _TOP_KEYS)}; "
                f"use {', '.join(_TOP_KEYS)}."
            )
    section = data.get("study", {})
    if not isinstance(section, dict):
        raise ConfigError(f"study file {path}: [study] must be a table.")
    for key in section:
        if key not in _STUDY_KEYS:
            raise ConfigError(
                f"study file {path}: unknown key study.{key}{_closest(key, _STUDY_KEYS)}; "
                f"use {', '.join(_STUDY_KEYS)}."
            )
    if "base" in data:
        if not isinstance(data["base"], str):
            raise ConfigError(f"study file {path}: base must be a file name.")
        base_path = Path(data["base"])
        base = load_config(base_path if base_path.is_absolute() else here / base_path)
    else:
        base = RunConfig()
    base_data = base.model_dump(mode="json", exclude_none=True)
    base_data.pop("output", None)
    settings = data.get("settings", {})
    if not isinstance(settings, dict):
        raise ConfigError(f"study file {path}: [settings] must be a table of dotted keys.")
    for dotted, value in settings.items():
        parts = dotted.split(".")
        if len(parts) != 2:
            raise ConfigError(
                f"study file {path}: settings key {dotted!r} must be SECTION.KEY, e.g. "
                "'receivers.count'."
            )
        if parts[0] == "city":
            raise ConfigError(
                f"study file {path}: settings key {dotted!r} would apply to every city; "
                "set city keys in the base file or a [cities.<name>] table."
            )
        base_data.setdefault(parts[0], {})[parts[1]] = value
    tables = data.get("cities", {})
    if not isinstance(tables, dict) or not all(isinstance(v, dict) for v in tables.values()):
        raise ConfigError(f"study file {path}: [cities.<name>] must be tables of [city] keys.")
    names = section.get("cities", [BASE_CITY, *ITU_P1410_ENVIRONMENTS])
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ConfigError(f"study file {path}: study.cities must be a list of city names.")
    if len(set(names)) != len(names):
        raise ConfigError(f"study file {path}: study.cities names a city twice.")
    known = [BASE_CITY, *ITU_P1410_ENVIRONMENTS, *tables]
    cities: dict[str, RunConfig] = {}
    for name in names:
        city = dict(base_data.get("city", {}))
        if name in tables:
            city = {
                k: (str(here / v) if k in _PATH_KEYS and _is_relative_file(v) else v)
                for k, v in tables[name].items()
            }
        elif name in ITU_P1410_ENVIRONMENTS:
            city = {k: v for k, v in city.items() if k not in ("source", "format")}
            city["source"] = f"{ITU_P1410_PREFIX}{name}"
        elif name != BASE_CITY:
            raise ConfigError(
                f"study file {path}: unknown city {name!r}{_closest(name, known)}; use "
                f"{', '.join(known)} or add a [cities.{name}] table."
            )
        if not all(c.isalnum() or c in "-_" for c in name):
            raise ConfigError(
                f"study file {path}: city name {name!r} may hold only letters, digits, - and _."
            )
        cities[name] = parse_config({**base_data, "city": city}, where=f"study city {name!r}")
    methods = section.get("methods", list(METHODS))
    if not isinstance(methods, list) or not methods:
        raise ConfigError(f"study file {path}: study.methods must be a list of method names.")
    for m in methods:
        if m not in BUDGETED:
            raise ConfigError(
                f"study file {path}: unknown method {m!r}{_closest(str(m), list(BUDGETED))}; "
                f"use {', '.join(BUDGETED)}."
            )
    seeds_value = section.get("seeds", 5)
    if isinstance(seeds_value, list):
        seeds = tuple(_int(s, "each of study.seeds", 0) for s in seeds_value)
        if not seeds or len(set(seeds)) != len(seeds):
            raise ConfigError(f"study file {path}: study.seeds must be distinct and not empty.")
    else:
        seeds = tuple(range(1, _int(seeds_value, "study.seeds", 1) + 1))
    first = next(iter(cities.values()))
    pop = first.optimizer.population
    budget = _int(
        section.get("budget", pop * (1 + first.optimizer.generations)), "study.budget", pop
    )
    if budget % pop:
        raise ConfigError(
            f"study file {path}: study.budget ({budget}) must be a multiple of the population "
            f"({pop}), which the generational ASDNSGA-II spends exactly, so that every method "
            "gets the same number of evaluations."
        )
    workers = section.get("workers")
    if workers is not None:
        workers = _int(workers, "study.workers", 0)
    out_value = out if out is not None else section.get("out")
    if out_value is None:
        out_path = Path("runs") / f"study-{path.stem}"
    else:
        out_path = Path(out_value)
        if out is None and not out_path.is_absolute():
            out_path = here / out_path
    return Study(path, out_path, cities, tuple(methods), seeds, budget, workers)


def _is_relative_file(value: Any) -> bool:
    return (
        isinstance(value, str)
        and not value.startswith(ITU_P1410_PREFIX)
        and not (Path(value).is_absolute())
    )


# ---------------------------------------------------------------------------- the cell
@functools.lru_cache(maxsize=1)
def _scenario(config_json: str) -> Scenario:
    from hapsplan.sweep.worker import _shared_scenario

    return _shared_scenario(RunConfig.model_validate_json(config_json))


class _BestByCount:
    """Objective wrapper that keeps, per HAPS count, the lowest value and its deployment."""

    def __init__(self, objective: Any) -> None:
        self.objective = objective
        self.best: dict[int, tuple[float, np.ndarray]] = {}

    def __call__(self, haps_enu_m: np.ndarray, active: np.ndarray) -> np.ndarray:
        f1 = np.asarray(self.objective(haps_enu_m, active), dtype=float)
        counts = np.asarray(active).sum(axis=1)
        for n in np.unique(counts):
            idx = np.flatnonzero(counts == n)
            i = int(idx[np.argmin(np.where(np.isnan(f1[idx]), np.inf, f1[idx]))])
            if int(n) not in self.best or f1[i] < self.best[int(n)][0]:
                self.best[int(n)] = (float(f1[i]), haps_enu_m[i][active[i]].copy())
        return f1


def _stats(scenario: Scenario, haps_enu_m: np.ndarray) -> dict[str, float]:
    per_rx = scenario.aggregate_over_epochs(scenario.crlb_batch_m(haps_enu_m[None])[:, 0])
    stats = receiver_statistics(per_rx)
    return {col: stats[key] for col, key in STATISTICS.items()}


def run_cell(cell: StudyCell) -> dict[str, Any]:
    """Run one cell (the Dask task) and write its result file atomically.

    Parameters
    ----------
    cell : StudyCell

    Returns
    -------
    dict
        ``city``, ``method``, ``seed``, ``budget``, ``evaluations``, ``elapsed_s``,
        ``best_count``, ``best_f1_m``, ``best_feasible``, ``threshold_m``,
        ``satellite_only`` (statistics) and ``counts`` (count -> statistics and
        ``haps_lla``), JSON-ready.
    """
    from hapsplan.optimize import OptimizerSettings

    config = cell.config
    scenario = _scenario(config.model_dump_json())
    settings = OptimizerSettings.from_config(config)
    recorder = _BestByCount(scenario.objective(config.optimizer.metric))
    res = BUDGETED[cell.method](recorder, scenario.region, settings, cell.seed, cell.budget)
    counts = {}
    for n in range(settings.count_min, settings.count_max + 1):
        if n not in recorder.best:
            continue
        f1, pos = recorder.best[n]
        stats = _stats(scenario, pos)
        counts[str(n)] = {
            **stats,
            "objective_m": f1,
            "haps_lla": scenario.region.to_lla(pos).tolist(),
        }
    out = {
        "city": cell.city,
        "method": cell.method,
        "seed": cell.seed,
        "budget": cell.budget,
        "evaluations": res.evaluations,
        "elapsed_s": res.elapsed_s,
        "best_count": res.best_count,
        "best_f1_m": res.best_f1,
        "best_feasible": res.best_feasible,
        "threshold_m": settings.threshold_m,
        "receivers": scenario.n_receivers,
        "satellite_only": _stats(scenario, np.zeros((0, 3))),
        "counts": counts,
    }
    atomic_write_text(cell.path, json.dumps(_jsonable(out), indent=1) + "\n")
    return out


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_jsonable(v) for v in value]
    return value


def _float(value: Any) -> float:
    if value is None:
        return float("nan")
    if isinstance(value, str):
        return float(value)
    return float(value)


def read_cell(path: Path) -> dict[str, Any] | None:
    """A finished cell's result, or None when the file is absent or incomplete."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or "counts" not in data or "satellite_only" not in data:
        return None
    return data


# ---------------------------------------------------------------------------- tables
def _rows(results: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for r in results:
        for n, stats in sorted(r["counts"].items(), key=lambda kv: int(kv[0])):
            mean = _float(stats["mean_crlb_m"])
            rows.append(
                {
                    "city": r["city"],
                    "method": r["method"],
                    "seed": r["seed"],
                    "count": int(n),
                    **{c: _float(stats[c]) for c in STATISTICS},
                    "evaluations": r["evaluations"],
                    "meets_threshold": bool(mean <= _float(r["threshold_m"])),
                    "elite": int(n) == int(r["best_count"]),
                    "elapsed_s": _float(r["elapsed_s"]),
                    "haps_lla": "; ".join(
                        " ".join(f"{v:.7f}" for v in p) for p in stats["haps_lla"]
                    ),
                }
            )
    return rows


def _csv(header: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow([_cell(row.get(h)) for h in header])
    return buf.getvalue()


def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        return "inf" if math.isinf(value) else f"{value:.6f}"
    return csv_cell(value) if value is not None else ""


def _pct(new: float, old: float) -> float:
    return 100.0 * (1.0 - new / old) if math.isfinite(old) and old > 0 else float("nan")


def summarise(study: Study, results: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Every table of the study from the cells' results (what :func:`write_study` writes).

    Returns
    -------
    dict
        ``rows`` (study.csv), ``summary`` (study_summary.csv), ``methods``
        (study_methods.csv), ``pairwise`` (list of :class:`PairwiseTest` with a ``city``),
        ``fewest`` (city -> fewest HAPS meeting tau, or None) and ``threshold_m``
        (city -> tau).
    """
    rows = _rows(results)
    by_city: dict[str, list[Mapping[str, Any]]] = {}
    for r in results:
        by_city.setdefault(r["city"], []).append(r)
    summary, method_rows, tests, fewest, taus = [], [], [], {}, {}
    for city in study.cities:
        cell_results = by_city.get(city, [])
        if not cell_results:
            continue
        tau = _float(cell_results[0]["threshold_m"])
        taus[city] = tau
        sat = {c: _float(cell_results[0]["satellite_only"][c]) for c in STATISTICS}
        city_rows = [r for r in rows if r["city"] == city]
        counts = sorted({r["count"] for r in city_rows})
        best_rows = {}
        for n in counts:
            candidates = [r for r in city_rows if r["count"] == n]
            best_rows[n] = min(candidates, key=lambda r: (r["mean_crlb_m"], r["method"]))
        meeting = [n for n in counts if best_rows[n]["meets_threshold"]]
        fewest[city] = min(meeting) if meeting else None
        summary.append(
            {
                "city": city,
                "count": 0,
                "method": "satellites only",
                **sat,
                "meets_threshold": (sat["mean_crlb_m"] <= tau),
                "fewest_haps_meeting_tau": fewest[city],
                "receivers": cell_results[0]["receivers"],
            }
        )
        for n in counts:
            b = best_rows[n]
            summary.append(
                {
                    "city": city,
                    "count": n,
                    "method": b["method"],
                    "seed": b["seed"],
                    **{c: b[c] for c in STATISTICS},
                    **{f"{c}_reduction_pct": _pct(b[c], sat[c]) for c in STATISTICS},
                    "meets_threshold": b["meets_threshold"],
                    "fewest_haps_meeting_tau": fewest[city],
                    "receivers": cell_results[0]["receivers"],
                    "haps_lla": b["haps_lla"],
                }
            )
        for method in study.methods:
            runs = [r for r in cell_results if r["method"] == method]
            if not runs:
                continue
            feasible = [int(r["best_count"]) for r in runs if r["best_feasible"]]
            for n in counts:
                vals = [
                    r["mean_crlb_m"] for r in city_rows if r["method"] == method and r["count"] == n
                ]
                if not vals:
                    continue
                method_rows.append(
                    {
                        "city": city,
                        "method": method,
                        "count": n,
                        "runs": len(vals),
                        "median_mean_crlb_m": float(np.median(vals)),
                        "min_mean_crlb_m": float(np.min(vals)),
                        "max_mean_crlb_m": float(np.max(vals)),
                        "feasible_runs": len(feasible),
                        "elite_count_median": float(np.median(feasible)) if feasible else None,
                    }
                )
        tests += [(city, t) for t in _city_tests(study, city_rows, cell_results, counts)]
    return {
        "rows": rows,
        "summary": summary,
        "methods": method_rows,
        "pairwise": tests,
        "fewest": fewest,
        "threshold_m": taus,
    }


def _city_tests(
    study: Study,
    city_rows: Sequence[Mapping[str, Any]],
    cell_results: Sequence[Mapping[str, Any]],
    counts: Sequence[int],
) -> list[PairwiseTest]:
    runs = {m: [r for r in cell_results if r["method"] == m] for m in study.methods}
    pooled = [r for m in study.methods for r in runs[m]]
    keys = elite_rank_keys(
        [bool(r["best_feasible"]) for r in pooled],
        [int(r["best_count"]) for r in pooled],
        [_float(r["best_f1_m"]) for r in pooled],
    )
    rank = {(r["method"], r["seed"]): k for r, k in zip(pooled, keys, strict=True)}
    out = pairwise_tests(
        {m: [rank[(r["method"], r["seed"])] for r in rs] for m, rs in runs.items()},
        "elite",
        medians={
            m: float(np.median([_float(r["best_f1_m"]) for r in rs]))
            for m, rs in runs.items()
            if rs
        },
    )
    for n in counts:
        out += pairwise_tests(
            {
                m: [r["mean_crlb_m"] for r in city_rows if r["method"] == m and r["count"] == n]
                for m in study.methods
            },
            f"count_{n}",
        )
    return out


_ROW_HEADER = [
    "city",
    "method",
    "seed",
    "count",
    *STATISTICS,
    "evaluations",
    "meets_threshold",
    "elite",
    "haps_lla",
]
_SUMMARY_HEADER = [
    "city",
    "count",
    "method",
    "seed",
    *STATISTICS,
    *(f"{c}_reduction_pct" for c in STATISTICS),
    "meets_threshold",
    "fewest_haps_meeting_tau",
    "receivers",
    "haps_lla",
]
_METHODS_HEADER = [
    "city",
    "method",
    "count",
    "runs",
    "median_mean_crlb_m",
    "min_mean_crlb_m",
    "max_mean_crlb_m",
    "feasible_runs",
    "elite_count_median",
]
_PAIRWISE_HEADER = [
    "city",
    "measure",
    "method_a",
    "method_b",
    "n_a",
    "n_b",
    "median_a",
    "median_b",
    "u",
    "p_value",
    "p_holm",
    "a12",
    "better",
]


def write_study(study: Study, results: Sequence[Mapping[str, Any]]) -> dict[str, Path]:
    """Write the study's CSV files, figures and ``study.html`` into ``study.out``.

    Returns
    -------
    dict[str, Path]
        The files written, by name.
    """
    from hapsplan.report.study import write_study_report

    tables = summarise(study, results)
    out = study.out
    paths = {}
    pair_rows = [
        {
            "city": city,
            **{k: getattr(t, k) for k in _PAIRWISE_HEADER if k not in ("city", "better")},
            "better": t.better or "",
        }
        for city, t in tables["pairwise"]
    ]
    for name, header, rows in (
        (STUDY_CSV, _ROW_HEADER, tables["rows"]),
        (SUMMARY_CSV, _SUMMARY_HEADER, tables["summary"]),
        (METHODS_CSV, _METHODS_HEADER, tables["methods"]),
        (PAIRWISE_CSV, _PAIRWISE_HEADER, pair_rows),
    ):
        paths[name] = out / name
        atomic_write_text(paths[name], _csv(header, rows))
    info = {
        "cities": list(study.cities),
        "methods": list(study.methods),
        "display_names": {m: DISPLAY_NAMES.get(m, m) for m in study.methods},
        "seeds": list(study.seeds),
        "budget": study.budget,
        "statistics": list(STATISTICS),
    }
    paths.update(write_study_report(out, tables, info))
    return paths


# ---------------------------------------------------------------------------- running
def run_study(
    study: Study,
    *,
    client: Client | None = None,
    serial: bool = False,
    resume: bool = False,
    log: TextIO | None = None,
) -> dict[str, Any]:
    """Run every unfinished cell and write the study's files.

    Parameters
    ----------
    study : Study
    client : distributed.Client, optional
        Where to run; required unless ``serial``.
    serial : bool
        Run in this process.
    resume : bool
        Skip cells whose result file is complete; without it ``study.out`` must not hold
        a study yet.
    log : file, optional
        Progress lines (default ``sys.stderr``).

    Returns
    -------
    dict
        ``cells`` (total), ``skipped``, ``failed`` (list of (cell name, message)),
        ``elapsed_s``, ``workers``, ``paths`` and ``fewest`` (city -> fewest HAPS meeting
        tau).
    """
    stream = log if log is not None else sys.stderr

    def say(text: str) -> None:
        print(text, file=stream, flush=True)

    if client is None and not serial:
        raise ValueError("run_study needs a Dask client, or serial=True")
    if not resume and (study.out / "cells").exists():
        raise ValueError(
            f"{study.out} already holds a study; continue it with --resume or choose another --out"
        )
    t0 = time.perf_counter()
    cells = study.cells
    results: dict[Path, dict[str, Any]] = {}
    todo = []
    for cell in cells:
        done = read_cell(cell.path) if resume else None
        if done is None:
            todo.append(cell)
        else:
            results[cell.path] = done
    n_workers = 0 if serial else len(client.scheduler_info().get("workers", {}))
    where = "this process" if serial else f"{n_workers} worker{'s' if n_workers != 1 else ''}"
    say(
        f"study: {len(study.cities)} cities x {len(study.methods)} methods x "
        f"{len(study.seeds)} seeds = {len(cells)} cells"
        + (f" ({len(cells) - len(todo)} already complete)" if len(todo) < len(cells) else "")
        + f", budget {study.budget} unique evaluations per cell, in {where}"
    )
    failed: list[tuple[str, str]] = []
    finished = len(cells) - len(todo)

    def done(cell: StudyCell, res: Mapping[str, Any]) -> None:
        nonlocal finished
        finished += 1
        results[cell.path] = dict(res)
        say(
            f"[{finished}/{len(cells)}] {cell.city} {cell.method} seed {cell.seed}: "
            f"{res['best_count']} HAPS, mean 3D CRLB {_float(res['best_f1_m']):.3f} m"
            f"{'' if res['best_feasible'] else ' (misses tau)'}, {_float(res['elapsed_s']):.1f} s"
        )

    def fail(cell: StudyCell, message: str, tb: str) -> None:
        nonlocal finished
        finished += 1
        failed.append((f"{cell.city}/{cell.method}-seed{cell.seed}", message))
        with contextlib.suppress(OSError):
            atomic_write_text(cell.path.with_suffix(".error.txt"), tb or message + "\n")
        say(
            f"[{finished}/{len(cells)}] {cell.city} {cell.method} seed {cell.seed}: failed: "
            f"{message}"
        )

    if serial:
        for cell in todo:
            try:
                res = run_cell(cell)
            except Exception as exc:
                fail(cell, " ".join(f"{type(exc).__name__}: {exc}".split()), traceback.format_exc())
            else:
                done(cell, res)
    else:
        from distributed import as_completed

        futures = {client.submit(run_cell, cell, retries=1, pure=False): cell for cell in todo}
        for future in as_completed(list(futures)):
            cell = futures[future]
            if future.status == "finished":
                done(cell, future.result())
            else:
                exc = future.exception()
                tb = "".join(traceback.format_exception(type(exc), exc, future.traceback()))
                fail(cell, " ".join(f"{type(exc).__name__}: {exc}".split()), tb)
            future.release()
    ordered = [results[c.path] for c in cells if c.path in results]
    paths = write_study(study, ordered) if ordered else {}
    fewest = summarise(study, ordered)["fewest"] if ordered else {}
    elapsed = time.perf_counter() - t0
    say(
        f"study: {len(cells) - len(failed)} of {len(cells)} cells complete"
        + (f", {len(failed)} failed" if failed else "")
        + f", in {elapsed:.1f} s; results in {study.out / STUDY_CSV}"
    )
    return {
        "cells": len(cells),
        "skipped": len(cells) - len(todo),
        "failed": failed,
        "elapsed_s": elapsed,
        "workers": n_workers,
        "paths": paths,
        "fewest": fewest,
    }


def execute_study(
    study_file: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    out: str | Path | None = None,
    resume: bool = False,
    log: TextIO | None = None,
) -> dict[str, Any]:
    """What ``hapsplan study`` does: read, validate and run a study file.

    Parameters
    ----------
    study_file : str or Path
    scheduler : str, optional
        Address of a running Dask scheduler; default: a local cluster started here.
    workers : int, optional
        Local worker processes (default ``[study] workers`` or one per core; 0: serially in
        this process). Not allowed with ``scheduler``.
    out : str or Path, optional
        Study folder.
    resume : bool
        Skip finished cells.
    log : file, optional

    Returns
    -------
    dict
        What :func:`run_study` returns.

    Raises
    ------
    ConfigError
        For a bad study file, before anything runs.
    ValueError
        For ``workers`` with ``scheduler``, or an ``out`` that already holds a study.
    """
    study = load_study(study_file, out)
    if scheduler is not None and workers is not None:
        raise ValueError("--workers sets the size of a local cluster; drop it with --scheduler")
    n_workers = workers if workers is not None else study.workers
    if n_workers is None:
        n_workers = os.cpu_count() or 1
    if not resume and (study.out / "cells").exists():
        raise ValueError(
            f"{study.out} already holds a study; continue it with --resume or choose another --out"
        )
    if scheduler is None and n_workers == 0:
        return run_study(study, serial=True, resume=resume, log=log)
    import logging

    import dask
    from distributed import Client, LocalCluster

    from hapsplan.sweep.execute import _TRIM_KEY, _workers_ignore_ctrl_c

    if scheduler is not None:
        with Client(scheduler) as client:
            return run_study(study, client=client, resume=resume, log=log)
    with dask.config.set({_TRIM_KEY: None}), _workers_ignore_ctrl_c():
        cluster = LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            silence_logs=logging.CRITICAL,
            dashboard_address=None,
        )
    with cluster, Client(cluster) as client:
        client.wait_for_workers(n_workers)
        return run_study(study, client=client, resume=resume, log=log)
