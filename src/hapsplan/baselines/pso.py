"""pymoo's particle swarm, once per HAPS count on a shared budget."""

from __future__ import annotations

from typing import Any

from hapsplan.baselines.per_count import per_count_method, pymoo_count_run
from hapsplan.optimize import OptimizerSettings

__all__ = ["pso"]


def _pso_algorithm(settings: OptimizerSettings, evaluations: int, sampling: Any) -> Any:
    from pymoo.algorithms.soo.nonconvex.pso import PSO

    return PSO(pop_size=min(settings.population, evaluations), sampling=sampling)


pso = per_count_method(
    "pso",
    "pso",
    pymoo_count_run(_pso_algorithm),
    summary="""
    pymoo 0.6.2's particle swarm, one run per HAPS count (``docs/search.md`` Sec. 8.2).

    ``PSO(pop_size=N_pop)`` with pymoo's defaults (inertia ``w = 0.9``, ``c1 = c2 = 2``,
    adapted during the run from the swarm's evolutionary state as in Zhan et al.'s adaptive
    PSO, IEEE TSMC-B 39(6), 2009; velocity limited to 20 % of the box; the best particle
    perturbed by polynomial mutation) on the ``3 N`` box-normalised coordinates of ``N`` HAPS,
    the swarm drawn uniformly from the feasible set, every particle evaluated at its projection
    onto the feasible set (:mod:`hapsplan.baselines.per_count`). The budget is split evenly
    over the counts; the elite is the fewest HAPS meeting ``tau``, then the lowest ``f1``.""",
    settings_doc="Counts, ``tau`` and ``N_pop`` (the swarm size; default: paper preset).",
)
