"""Baselines for the modified ASDNSGA-II, on the same evaluator, projection and budget.

Every method optimises the same objective (the scenario's average 3D CRLB,
:meth:`hapsplan.scenario.Scenario.mean_crlb_m`) over the same feasible set (every HAPS in
:class:`hapsplan.region.HapsRegion`, reached through the same exact projection where a method
needs one), with the same count range, the same threshold ``tau`` and the same lexicographic
elite rule (:func:`hapsplan.optimize.elite_index`, paper eqs. (1)-(2)). Budgets are counted in
*candidates passed to the objective* (unique objective evaluations, nothing re-evaluated;
``docs/search.md`` Sec. 6 and 8) by one wrapper,
:class:`~hapsplan.baselines.archive.EvaluationArchive`, which also records every evaluated
candidate, so a method's elite and its per-count best values are taken over everything it
evaluated. Candidates are always evaluated in vectorised batches.

One module per method (``docs/search.md`` Sec. 8), each implementing
:class:`~hapsplan.baselines.base.BudgetedMethod` and listed in
:mod:`hapsplan.baselines.registry`:

* :func:`asdnsga2` (:mod:`~hapsplan.baselines.proposed`): the paper's optimiser
  (:class:`hapsplan.optimize.ASDNSGA2`) under the same accounting, with
  ``N_g = (budget - N_pop) / N_pop`` generations;
* :func:`pymoo_nsga2` (:mod:`~hapsplan.baselines.nsga2`): pymoo's NSGA-II on a fixed-length
  latent-slot vector (:mod:`~hapsplan.baselines.latent`);
* :func:`random_search` (:mod:`~hapsplan.baselines.random_sampling`): stratified counts,
  positions uniform in ``S``;
* :func:`greedy_add_one` (:mod:`~hapsplan.baselines.greedy`): sequential placement on a coarse
  (azimuth, elevation, altitude) grid (:mod:`~hapsplan.baselines.grid`);
* :func:`pso` (:mod:`~hapsplan.baselines.pso`), :func:`differential_evolution`
  (:mod:`~hapsplan.baselines.de`) and :func:`cma_es` (:mod:`~hapsplan.baselines.cmaes`):
  pymoo's particle swarm and differential evolution and the ``cma`` package's CMA-ES, one
  run per HAPS count on a share of the budget (:mod:`~hapsplan.baselines.per_count`);
* :func:`exhaustive_single` (:mod:`~hapsplan.baselines.exhaustive`): the single-HAPS reference
  optimum from a fine grid over the cone, refined locally (outside any budget).

:func:`compare` (:mod:`~hapsplan.baselines.comparison`) runs them over several seeds with
equal budgets and returns a :class:`ComparisonTable`; :func:`compare_command` does the same
for a run configuration, writes the two CSV files and returns what it did
(:class:`ComparisonOutcome`); ``hapsplan compare`` prints it, with the pairwise tests of
:mod:`~hapsplan.baselines.pairwise`.
"""

from hapsplan.baselines.archive import EvaluationArchive
from hapsplan.baselines.base import BaselineResult, BudgetedMethod, default_budget
from hapsplan.baselines.cmaes import cma_es
from hapsplan.baselines.comparison import (
    COMPARE_CSV,
    SUMMARY_CSV,
    ComparisonOutcome,
    ComparisonTable,
    compare,
    compare_command,
)
from hapsplan.baselines.de import differential_evolution
from hapsplan.baselines.exhaustive import exhaustive_single
from hapsplan.baselines.greedy import greedy_add_one
from hapsplan.baselines.grid import cone_grid, cone_grid_cell, cone_point_enu_m
from hapsplan.baselines.latent import (
    LatentSlotProblem,
    LatentSlotRepair,
    LatentSlotSampling,
    canonical_latent,
    decode_latent,
    encode_latent,
)
from hapsplan.baselines.nsga2 import pymoo_nsga2
from hapsplan.baselines.pairwise import PairwiseTest, pairwise_tests
from hapsplan.baselines.proposed import asdnsga2
from hapsplan.baselines.pso import pso
from hapsplan.baselines.random_sampling import random_search
from hapsplan.baselines.registry import BUDGETED, DISPLAY_NAMES, METHODS

__all__ = [
    "BaselineResult",
    "BudgetedMethod",
    "EvaluationArchive",
    "default_budget",
    "cone_point_enu_m",
    "cone_grid",
    "cone_grid_cell",
    "encode_latent",
    "decode_latent",
    "canonical_latent",
    "LatentSlotRepair",
    "LatentSlotSampling",
    "LatentSlotProblem",
    "asdnsga2",
    "pymoo_nsga2",
    "random_search",
    "greedy_add_one",
    "exhaustive_single",
    "pso",
    "differential_evolution",
    "cma_es",
    "PairwiseTest",
    "pairwise_tests",
    "BUDGETED",
    "DISPLAY_NAMES",
    "METHODS",
    "COMPARE_CSV",
    "SUMMARY_CSV",
    "ComparisonOutcome",
    "ComparisonTable",
    "compare",
    "compare_command",
]
