"""pymoo's differential evolution, once per HAPS count on a shared budget."""

from __future__ import annotations

from typing import Any

from hapsplan.baselines.per_count import per_count_method, pymoo_count_run
from hapsplan.optimize import OptimizerSettings

__all__ = ["DE_CR", "DE_F", "DE_VARIANT", "differential_evolution"]

#: Storn and Price's classic scheme, with their usual F and CR for non-separable problems.
DE_VARIANT = "DE/rand/1/bin"
DE_F = 0.5
DE_CR = 0.9


def _de_algorithm(settings: OptimizerSettings, evaluations: int, sampling: Any) -> Any:
    from pymoo.algorithms.soo.nonconvex.de import DE

    return DE(
        pop_size=max(4, min(settings.population, evaluations)),
        sampling=sampling,
        variant=DE_VARIANT,
        F=DE_F,
        CR=DE_CR,
    )


differential_evolution = per_count_method(
    "de",
    "differential_evolution",
    pymoo_count_run(_de_algorithm),
    summary="""
    pymoo 0.6.2's differential evolution, one run per HAPS count (``docs/search.md`` 8.2).

    ``DE(pop_size=N_pop, variant="DE/rand/1/bin", F=0.5, CR=0.9)`` (Storn and Price, J.
    Global Optim. 11, 1997; pymoo adds polynomial mutation with probability 0.1 after the
    binomial crossover and keeps a trial vector only if it is not worse than its target) on
    the ``3 N`` box-normalised coordinates of ``N`` HAPS, the population drawn uniformly from
    the feasible set, every vector evaluated at its projection onto the feasible set
    (:mod:`hapsplan.baselines.per_count`). The budget is split evenly over the counts; the
    elite is the fewest HAPS meeting ``tau``, then the lowest ``f1``. The population is at
    least 4 (three distinct partners per target vector); a count whose share is smaller
    spends it on the first vectors of the initial population.""",
    settings_doc="Counts, ``tau`` and ``N_pop`` (default: paper preset).",
)
