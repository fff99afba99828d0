"""pymoo's differential evolution, once per HAPS count on a shared budget."""

from __future__ import annotations

from hapsplan.baselines.per_count import (
    CountEvaluator,
    feasible_sampling,
    per_count_method,
    run_pymoo_count,
)
from hapsplan.optimize import OptimizerSettings

__all__ = ["DE_CR", "DE_F", "DE_VARIANT", "differential_evolution"]

#: Storn and Price's classic scheme, with their usual F and CR for non-separable problems.
DE_VARIANT = "DE/rand/1/bin"
DE_F = 0.5
DE_CR = 0.9


def _de_count(
    evaluator: CountEvaluator,
    n_var: int,
    evaluations: int,
    seed: int,
    settings: OptimizerSettings,
) -> None:
    from pymoo.algorithms.soo.nonconvex.de import DE

    algorithm = DE(
        pop_size=max(4, min(settings.population, evaluations)),
        sampling=feasible_sampling(evaluator.region, evaluator.count),
        variant=DE_VARIANT,
        F=DE_F,
        CR=DE_CR,
    )
    run_pymoo_count(algorithm, evaluator, n_var, evaluations, seed)


differential_evolution = per_count_method(
    "de",
    "differential_evolution",
    _de_count,
    summary="""
    pymoo 0.6.2's differential evolution, one run per HAPS count (``docs/algorithm.md`` 8.2).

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
