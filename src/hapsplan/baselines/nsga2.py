"""pymoo's NSGA-II on the latent-slot encoding."""

from __future__ import annotations

import time
from typing import Literal

from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.core.duplicate import DefaultDuplicateElimination
from pymoo.operators.crossover.sbx import SBX
from pymoo.operators.mutation.pm import PM

from hapsplan.baselines.archive import EvaluationArchive
from hapsplan.baselines.base import BaselineResult, resolve_run
from hapsplan.baselines.latent import (
    LatentSlotProblem,
    LatentSlotRepair,
    LatentSlotSampling,
    canonical_latent,
)
from hapsplan.optimize import Objective, OptimizerSettings
from hapsplan.region import HapsRegion


def pymoo_nsga2(
    objective: Objective,
    region: HapsRegion,
    settings: OptimizerSettings | None = None,
    seed: int = 0,
    budget: int | None = None,
    *,
    duplicates: Literal["decoded", "genotype"] = "decoded",
) -> BaselineResult:
    """pymoo 0.6.2's NSGA-II on the latent-slot encoding (``docs/search.md`` Sec. 8).

    ``x in R^{1 + 3 N_max}``: ``x_0 in [N_min - 0.5, N_max + 0.5]`` decoded by
    ``floor(x_0 + 0.5)``, then ``N_max`` slot positions in the box-normalised operator box of
    which the first ``N`` are active (:func:`decode_latent`). :class:`LatentSlotRepair`
    projects every slot onto ``S`` after sampling and after every mating;
    ``F = (f1, N)``, no constraints; ``NSGA2(pop_size=N_pop, crossover=SBX(prob=p_c,
    eta=eta_c), mutation=PM(eta=eta_m))`` with pymoo's other defaults (binary tournament by
    dominance then crowding, SBX per-variable probability 0.5, PM individual probability 0.9
    times per-variable ``1/n_var``). The initial population is drawn like the ASDNSGA-II's
    (:class:`LatentSlotSampling`).

    The run stops exactly at the budget: before each generation the number of offspring is
    set to ``min(N_pop, remaining)``, with pymoo's ``("n_evals", budget)`` termination. The
    elite (:func:`hapsplan.optimize.elite_index`) and the per-count bests are taken over the
    archive of every evaluated point.

    Parameters
    ----------
    objective : Objective
    region : HapsRegion
    settings : OptimizerSettings, optional
        Population, counts, ``tau``, ``p_c``, ``eta_c``, ``eta_m`` (default: paper preset).
    seed : int
        Seed of pymoo's random generator.
    budget : int, optional
        Unique evaluations (default :func:`default_budget`); at least ``N_pop``.
    duplicates : {"decoded", "genotype"}
        Duplicate elimination (pymoo's ``eliminate_duplicates``): ``"genotype"`` is pymoo's
        default test on ``x`` (``eliminate_duplicates=True``); ``"decoded"`` compares
        :func:`canonical_latent` keys, so offspring that differ only in inactive slots or in
        slot order (the same deployment) are regenerated instead of re-evaluated. With SBX's
        per-variable probability 0.5 and PM's ``1/n_var``, a child of a 1-HAPS parent leaves
        its 4 active genes untouched in roughly one case in eight, so under ``"genotype"``
        the budget partly pays for repeated evaluations of the same deployment (6-10 % of
        5,050 on the Wall Street default). As in pymoo, offspring are checked against the
        current population and offspring batch only, so a deployment evaluated earlier and
        since discarded can recur (0-3 of 5,050 there).

    Returns
    -------
    BaselineResult
    """
    s, budget = resolve_run(settings, budget, full_population=True)
    if duplicates == "decoded":
        elimination = DefaultDuplicateElimination(
            func=lambda pop: canonical_latent(pop.get("X"), s)
        )
    elif duplicates == "genotype":
        elimination = DefaultDuplicateElimination()
    else:
        raise ValueError(f"duplicates must be 'decoded' or 'genotype', got {duplicates!r}")
    t0 = time.perf_counter()
    archive = EvaluationArchive(objective, s.count_max, budget)
    problem = LatentSlotProblem(archive, region, s)
    algorithm = NSGA2(
        pop_size=s.population,
        sampling=LatentSlotSampling(region, s),
        crossover=SBX(prob=s.crossover_probability, eta=s.eta_crossover),
        mutation=PM(eta=s.eta_mutation),
        repair=LatentSlotRepair(region, s),
        eliminate_duplicates=elimination,
    )
    algorithm.setup(problem, termination=("n_evals", budget), seed=int(seed), verbose=False)
    while algorithm.has_next():
        algorithm.n_offsprings = min(s.population, budget - algorithm.evaluator.n_eval)
        infills = algorithm.ask()
        if infills is None or len(infills) == 0:
            break  # pymoo could not create a single new (unique) offspring
        algorithm.evaluator.eval(problem, infills, algorithm=algorithm)
        algorithm.tell(infills=infills)
    if archive.evaluations != algorithm.evaluator.n_eval:
        raise RuntimeError("pymoo's evaluation count disagrees with the archive's")
    return archive.result("pymoo_nsga2", int(seed), s, time.perf_counter() - t0)
