"""Stratified random search."""

from __future__ import annotations

import time

import numpy as np

from hapsplan.baselines.archive import EvaluationArchive
from hapsplan.baselines.base import (
    DEFAULT_BATCH,
    BaselineResult,
    check_batch_size,
    resolve_run,
    split_budget,
)
from hapsplan.optimize import Objective, OptimizerSettings
from hapsplan.region import HapsRegion


def random_search(
    objective: Objective,
    region: HapsRegion,
    settings: OptimizerSettings | None = None,
    seed: int = 0,
    budget: int | None = None,
    *,
    batch_size: int = DEFAULT_BATCH,
) -> BaselineResult:
    """Stratified random search (``docs/search.md`` Sec. 8).

    The budget is split evenly over the counts ``N_min .. N_max`` (the remainder goes to the
    lowest counts, one each); positions are uniform in ``S`` (:meth:`HapsRegion.sample`).
    Elite and per-count bests over all samples.

    Parameters
    ----------
    objective : Objective
    region : HapsRegion
    settings : OptimizerSettings, optional
        Counts and ``tau`` (default: paper preset).
    seed : int
    budget : int, optional
        Samples (default :func:`default_budget`).
    batch_size : int
        Candidates per objective call.

    Returns
    -------
    BaselineResult
    """
    s, budget = resolve_run(settings, budget)
    batch_size = check_batch_size(batch_size)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    archive = EvaluationArchive(objective, s.count_max, budget)
    for n, total in split_budget(budget, s.count_min, s.count_max).items():
        for start in range(0, total, batch_size):
            m = min(batch_size, total - start)
            pts = region.sample(rng, m * n).reshape(m, n, 3)
            archive(pts, np.ones((m, n), dtype=bool))
    return archive.result("random_search", int(seed), s, time.perf_counter() - t0)
