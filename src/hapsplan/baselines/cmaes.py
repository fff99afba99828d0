"""CMA-ES (the ``cma`` package), once per HAPS count on a shared budget, with restarts."""

from __future__ import annotations

import math
import warnings

import numpy as np

from hapsplan.baselines.per_count import CountEvaluator, initial_vectors, per_count_method
from hapsplan.optimize import OptimizerSettings

__all__ = ["CMA_SIGMA0", "cma_es"]

#: Initial step size in box-normalised coordinates (a quarter of the box, Hansen's advice of
#: about a quarter to a third of the search range).
CMA_SIGMA0 = 0.25


def _cma_count(
    evaluator: CountEvaluator,
    n_var: int,
    evaluations: int,
    seed: int,
    settings: OptimizerSettings,
) -> None:
    import cma

    rng = np.random.default_rng(seed)
    spent = 0
    while spent < evaluations:  # independent restarts while the share lasts
        x0 = initial_vectors(evaluator.region, rng, 1, evaluator.count)[0]
        options = {
            "bounds": [0.0, 1.0],
            "randn": lambda lam, n: rng.standard_normal((lam, n)),
            "seed": math.nan,  # no global numpy seeding: every draw comes from ``rng``
            "verbose": -9,
            "verb_disp": 0,
            "verb_log": 0,
            "verb_filenameprefix": "",
            "maxfevals": evaluations - spent,
        }
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # cma's notes on bounds and tiny dimensions
            es = cma.CMAEvolutionStrategy(x0, CMA_SIGMA0, options)
            while spent < evaluations and not es.stop():
                x = np.asarray(es.ask(), dtype=float)
                left = evaluations - spent
                if len(x) > left:
                    evaluator(x[:left])
                    return
                f1 = evaluator(x)
                spent += len(x)
                es.tell(list(x), list(evaluator.standin(f1)))


cma_es = per_count_method(
    "cma_es",
    "cma_es",
    _cma_count,
    summary="""
    Hansen's CMA-ES (``cma`` 4), one run per HAPS count (``docs/search.md`` Sec. 8.2).

    ``cma.CMAEvolutionStrategy(x0, 0.25, {"bounds": [0, 1]})`` with the package's default
    population ``4 + floor(3 ln(3 N))`` and its default stopping rules, on the ``3 N``
    box-normalised coordinates of ``N`` HAPS; ``x0`` is a uniformly drawn feasible
    deployment and every sample is evaluated at its projection onto the feasible set
    (:mod:`hapsplan.baselines.per_count`). When a run stops before its count's share of the
    budget is spent it restarts from a new ``x0`` (independent restarts, same population).
    Normal draws come from a :class:`numpy.random.Generator` seeded per count, never from
    numpy's global state. The budget is split evenly over the counts; the elite is the
    fewest HAPS meeting ``tau``, then the lowest ``f1``.""",
    settings_doc="Counts and ``tau`` (default: paper preset); ``N_pop`` is not used.",
)
