"""The paper's modified ASDNSGA-II under the baselines' accounting."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from hapsplan.baselines.archive import EvaluationArchive
from hapsplan.baselines.base import BaselineResult, resolve_run
from hapsplan.optimize import ASDNSGA2, Objective, OptimizerSettings
from hapsplan.region import HapsRegion


def asdnsga2(
    objective: Objective,
    region: HapsRegion,
    settings: OptimizerSettings | None = None,
    seed: int = 0,
    budget: int | None = None,
) -> BaselineResult:
    """The paper's modified ASDNSGA-II under the baselines' accounting.

    Runs :class:`hapsplan.optimize.ASDNSGA2` with ``N_g = floor((budget - N_pop) / N_pop)``
    generations (it spends ``N_pop`` evaluations per generation plus ``N_pop`` initially), so
    it uses the largest multiple of ``N_pop`` not above the budget. The elite is the
    optimiser's own output (the elite of its final population, equal to the elite of its
    archive since it keeps the elite); ``lowest_f1_by_count`` is over everything evaluated.

    Parameters
    ----------
    objective : Objective
    region : HapsRegion
    settings : OptimizerSettings, optional
        Default ``OptimizerSettings.preset("paper")``; ``generations`` is replaced.
    seed : int
    budget : int, optional
        Default :func:`default_budget` of ``settings``; at least ``N_pop``.

    Returns
    -------
    BaselineResult
    """
    s, budget = resolve_run(settings, budget, full_population=True)
    generations = (budget - s.population) // s.population
    s = replace(s, generations=generations)
    t0 = time.perf_counter()
    archive = EvaluationArchive(objective, s.count_max, budget)
    res = ASDNSGA2(archive, region, s, seed).run()
    if archive.evaluations != res.evaluations:
        raise RuntimeError("the optimiser's evaluation count disagrees with the archive's")
    return BaselineResult(
        method="asdnsga2",
        seed=int(seed),
        best_count=int(res.best_count),
        best_f1=float(res.best_f1),
        best_feasible=bool(res.best_feasible),
        best_positions_enu_m=np.array(res.best_positions_enu_m, dtype=float),
        lowest_f1_by_count=archive.lowest_f1_by_count(s.count_min, s.count_max),
        evaluations=archive.evaluations,
        elapsed_s=time.perf_counter() - t0,
        budget=budget,
    )
