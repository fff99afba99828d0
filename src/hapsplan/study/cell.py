"""One cell of a study: a budgeted run of one method on one city (the Dask task).

:func:`run_cell` writes the cell's result file, which :func:`read_cell` reads back for
``--resume`` and the tables of :mod:`hapsplan.study.tables`.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hapsplan.baselines import BUDGETED
from hapsplan.config import RunConfig
from hapsplan.rundir import atomic_write_text
from hapsplan.statistics import receiver_statistics
from hapsplan.study.plan import StudyCell

if TYPE_CHECKING:
    from hapsplan.scenario import Scenario

__all__ = ["STATISTICS", "read_cell", "run_cell"]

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
