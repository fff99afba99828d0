"""The budgeted methods that ``hapsplan compare`` knows, by key (``docs/search.md`` Sec. 8.1).

A new method is one module implementing :class:`hapsplan.baselines.base.BudgetedMethod` plus
one entry in :data:`BUDGETED` and :data:`DISPLAY_NAMES` (and in :data:`METHODS` if it should run
by default).
"""

from __future__ import annotations

from hapsplan.baselines.base import BudgetedMethod
from hapsplan.baselines.cmaes import cma_es
from hapsplan.baselines.de import differential_evolution
from hapsplan.baselines.greedy import greedy_add_one
from hapsplan.baselines.nsga2 import pymoo_nsga2
from hapsplan.baselines.proposed import asdnsga2
from hapsplan.baselines.pso import pso
from hapsplan.baselines.random_sampling import random_search

__all__ = ["BUDGETED", "DISPLAY_NAMES", "METHODS"]

#: Budgeted methods by key.
BUDGETED: dict[str, BudgetedMethod] = {
    "asdnsga2": asdnsga2,
    "pymoo_nsga2": pymoo_nsga2,
    "random_search": random_search,
    "greedy_add_one": greedy_add_one,
    "pso": pso,
    "de": differential_evolution,
    "cma_es": cma_es,
}
#: Budgeted methods run by :func:`hapsplan.baselines.compare` by default, in table order.
METHODS = (
    "asdnsga2",
    "pymoo_nsga2",
    "pso",
    "de",
    "cma_es",
    "random_search",
    "greedy_add_one",
)
#: Human-readable method names for tables.
DISPLAY_NAMES = {
    "asdnsga2": "ASDNSGA-II",
    "pymoo_nsga2": "pymoo NSGA-II",
    "random_search": "random search",
    "greedy_add_one": "greedy add-one",
    "pso": "pymoo PSO",
    "de": "pymoo DE",
    "cma_es": "CMA-ES",
    "exhaustive_single": "exhaustive grid",
}
