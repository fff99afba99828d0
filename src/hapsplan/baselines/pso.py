"""pymoo's particle swarm, once per HAPS count on a shared budget."""

from __future__ import annotations

from hapsplan.baselines.per_count import (
    CountEvaluator,
    feasible_sampling,
    per_count_method,
    run_pymoo_count,
)
from hapsplan.optimize import OptimizerSettings

__all__ = ["pso"]


def _pso_count(
    evaluator: CountEvaluator,
    n_var: int,
    evaluations: int,
    seed: int,
    settings: OptimizerSettings,
) -> None:
    from pymoo.algorithms.soo.nonconvex.pso import PSO

    algorithm = PSO(
        pop_size=min(settings.population, evaluations),
        sampling=feasible_sampling(evaluator.region, evaluator.count),
    )
    run_pymoo_count(algorithm, evaluator, n_var, evaluations, seed)


pso = per_count_method(
    "pso",
    "pso",
    _pso_count,
    summary="""
    pymoo 0.6.2's particle swarm, one run per HAPS count (``docs/algorithm.md`` Sec. 8.2).

    ``PSO(pop_size=N_pop)`` with pymoo's defaults (inertia ``w = 0.9``, ``c1 = c2 = 2``,
    adapted during the run from the swarm's evolutionary state as in Zhan et al.'s adaptive
    PSO, IEEE TSMC-B 39(6), 2009; velocity limited to 20 % of the box; the best particle
    perturbed by polynomial mutation) on the ``3 N`` box-normalised coordinates of ``N`` HAPS,
    the swarm drawn uniformly from the feasible set, every particle evaluated at its projection
    onto the feasible set (:mod:`hapsplan.baselines.per_count`). The budget is split evenly
    over the counts; the elite is the fewest HAPS meeting ``tau``, then the lowest ``f1``.""",
    settings_doc="Counts, ``tau`` and ``N_pop`` (the swarm size; default: paper preset).",
)
