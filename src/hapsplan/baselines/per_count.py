"""Per-count runs of a single-objective search, sharing one budget (``docs/search.md`` Sec. 8.2).

A single-objective method (particle swarm, differential evolution, CMA-ES) cannot minimise
the pair ``(f1, N)`` of paper eq. (1) directly. It is run once per HAPS count
``N = N_min .. N_max`` on the ``3 N`` box-normalised coordinates of ``N`` HAPS, with the budget
split evenly over the counts (the remainder to the lowest counts, one each, as in
:func:`hapsplan.baselines.random_search`); the elite of eqs. (1)-(2), the fewest HAPS meeting
``tau`` and then the lowest ``f1``, is taken by the archive over everything evaluated.

A search vector ``x in [0, 1]^{3N}`` is mapped to the operator box
(:attr:`hapsplan.region.HapsRegion.box_enu_m`) and then onto the feasible set by the exact
projection (:meth:`~hapsplan.region.HapsRegion.project`); its value is the objective of the
projected deployment, which is what the archive records. The vector itself is left to the
algorithm (a Baldwinian repair), so each algorithm's own update rule runs unchanged.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hapsplan.baselines.archive import EvaluationArchive
from hapsplan.baselines.base import BaselineResult, BudgetedMethod, resolve_run, split_budget
from hapsplan.optimize import Objective, OptimizerSettings
from hapsplan.region import HapsRegion

__all__ = [
    "count_seed",
    "decode_box",
    "encode_box",
    "per_count_method",
    "pymoo_count_run",
    "run_per_count",
    "split_budget",
]

#: What a pymoo or cma run is told for a non-finite objective (they need finite numbers).
INF_STANDIN = 1e30


def count_seed(seed: int, count: int, method: str = "") -> int:
    """The seed of ``method``'s run for ``count`` HAPS, derived from the method's ``seed``.

    A nonzero 31-bit integer from :class:`numpy.random.SeedSequence` of ``(seed, count,
    crc32(method))``, so the per-count runs, and two methods with the same seed, draw
    independent streams, and the same ``seed`` repeats every run.
    """
    entropy = [int(seed), int(count), zlib.crc32(method.encode())]
    state = np.random.SeedSequence(entropy).generate_state(1, dtype=np.uint32)
    return int(state[0] >> 1) or 1


def decode_box(x: NDArray[np.float64], region: HapsRegion) -> NDArray[np.float64]:
    """Feasible ENU positions of box-normalised search vectors.

    Parameters
    ----------
    x : (P, 3 N) float
        Search vectors in ``[0, 1]`` (HAPS-major: ``e, n, u`` of the first HAPS, then the
        second, ...); values outside are clipped.
    region : HapsRegion

    Returns
    -------
    (P, N, 3) float
        Positions in the region ENU frame [m], projected onto the feasible set.
    """
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    lo, hi = region.box_enu_m
    pts = lo + x.reshape(x.shape[0], -1, 3) * (hi - lo)
    return region.project(pts)


def encode_box(enu_m: NDArray[np.float64], region: HapsRegion) -> NDArray[np.float64]:
    """Inverse map of :func:`decode_box` for feasible positions ``(P, N, 3)`` -> ``(P, 3 N)``."""
    lo, hi = region.box_enu_m
    enu = np.asarray(enu_m, dtype=float)
    return ((enu - lo) / (hi - lo)).reshape(enu.shape[0], -1)


class CountEvaluator:
    """Evaluates search vectors of one count through the shared archive.

    Parameters
    ----------
    archive : EvaluationArchive
    region : HapsRegion
    count : int
        HAPS per candidate.
    """

    def __init__(self, archive: EvaluationArchive, region: HapsRegion, count: int) -> None:
        self.archive = archive
        self.region = region
        self.count = int(count)

    def __call__(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Objective of each row of ``x (P, 3 N)`` [m] (``inf`` recorded as such)."""
        pos = decode_box(np.atleast_2d(x), self.region)
        return self.archive(pos, np.ones(pos.shape[:2], dtype=bool))

    def standin(self, f1: NDArray[np.float64]) -> NDArray[np.float64]:
        """``f1`` with non-finite values replaced by :data:`INF_STANDIN`, for the algorithms."""
        return np.where(np.isfinite(f1), f1, INF_STANDIN)


#: ``run_count(evaluate, n_var, evaluations, seed, settings) -> None``: one per-count search
#: that spends exactly ``evaluations`` calls' worth of rows through ``evaluate``.
CountRun = Callable[[CountEvaluator, int, int, int, OptimizerSettings], Any]


def run_per_count(
    name: str,
    run_count: CountRun,
    objective: Objective,
    region: HapsRegion,
    settings: OptimizerSettings | None,
    seed: int,
    budget: int | None,
) -> BaselineResult:
    """Run ``run_count`` once per HAPS count on its share of the budget; the archive's elite.

    Parameters
    ----------
    name : str
        Method key of the result.
    run_count : callable
        ``run_count(evaluator, n_var, evaluations, seed, settings)``: spends exactly
        ``evaluations`` rows through ``evaluator`` (a :class:`CountEvaluator`).
    objective, region, settings, seed, budget
        As in :class:`hapsplan.baselines.base.BudgetedMethod`.

    Returns
    -------
    BaselineResult
    """
    s, budget = resolve_run(settings, budget)
    t0 = time.perf_counter()
    archive = EvaluationArchive(objective, s.count_max, budget)
    for n, share in split_budget(budget, s.count_min, s.count_max).items():
        if share == 0:
            continue
        before = archive.evaluations
        run_count(CountEvaluator(archive, region, n), 3 * n, share, count_seed(seed, n, name), s)
        if archive.evaluations - before != share:
            raise RuntimeError(
                f"{name} spent {archive.evaluations - before} evaluations on {n} HAPS, "
                f"not its share of {share}"
            )
    return archive.result(name, int(seed), s, time.perf_counter() - t0)


#: The Parameters and Returns of every per-count method's docstring (``{settings}``: what it
#: takes from the settings).
_METHOD_DOC_TAIL = """

    Parameters
    ----------
    objective : Objective
    region : HapsRegion
    settings : OptimizerSettings, optional
        {settings}
    seed : int
        Each count's run gets :func:`~hapsplan.baselines.per_count.count_seed` of it.
    budget : int, optional
        Unique evaluations (default :func:`~hapsplan.baselines.base.default_budget`).

    Returns
    -------
    BaselineResult
    """


def per_count_method(
    name: str, function_name: str, run_count: CountRun, summary: str, settings_doc: str
) -> BudgetedMethod:
    """The :class:`~hapsplan.baselines.base.BudgetedMethod` that is ``run_count`` once per count.

    Parameters
    ----------
    name : str
        Method key of its results (also seeds each count's run, :func:`count_seed`).
    function_name : str
        Its ``__name__`` (the public name in the calling module).
    run_count : callable
        As in :func:`run_per_count`.
    summary : str
        The docstring before its Parameters section (leading and trailing blanks dropped).
    settings_doc : str
        What it takes from ``settings``, one line of its Parameters section.

    Returns
    -------
    BudgetedMethod
    """

    def method(
        objective: Objective,
        region: HapsRegion,
        settings: OptimizerSettings | None = None,
        seed: int = 0,
        budget: int | None = None,
    ) -> BaselineResult:
        return run_per_count(name, run_count, objective, region, settings, seed, budget)

    method.__name__ = method.__qualname__ = function_name
    method.__module__ = run_count.__module__
    method.__doc__ = summary.strip() + _METHOD_DOC_TAIL.format(settings=settings_doc)
    return method


def initial_vectors(
    region: HapsRegion, rng: np.random.Generator, size: int, count: int
) -> NDArray[np.float64]:
    """``size`` search vectors of uniformly drawn feasible positions (as the other methods)."""
    pts = region.sample(rng, size * count).reshape(size, count, 3)
    return np.clip(encode_box(pts, region), 0.0, 1.0)


def run_pymoo_count(
    algorithm: Any, evaluator: CountEvaluator, n_var: int, evaluations: int, seed: int
) -> None:
    """Drive a single-objective pymoo algorithm by ask and tell for exactly ``evaluations`` rows.

    Each full batch the algorithm asks for is evaluated and told; the first batch that does
    not fit the remaining evaluations is evaluated up to them and the run ends there (its
    remaining rows are never evaluated, so nothing is spent on them).

    Parameters
    ----------
    algorithm : pymoo.core.algorithm.Algorithm
        Not yet set up; its sampling should be :class:`FeasibleSampling`.
    evaluator : CountEvaluator
    n_var : int
        ``3 N``.
    evaluations : int
        Rows to evaluate.
    seed : int
        pymoo's seed (its own :class:`numpy.random.Generator`).
    """
    from pymoo.core.problem import Problem

    class _Box(Problem):
        def __init__(self) -> None:
            super().__init__(n_var=n_var, n_obj=1, xl=np.zeros(n_var), xu=np.ones(n_var))

        def _evaluate(self, x: Any, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
            out["F"] = evaluator.standin(evaluator(x))[:, None]

    problem = _Box()
    algorithm.setup(problem, seed=int(seed), verbose=False)
    spent = 0
    while spent < evaluations:
        infills = algorithm.ask()
        if infills is None or len(infills) == 0:
            raise RuntimeError("the pymoo algorithm asked for no candidate")
        if len(infills) > evaluations - spent:
            evaluator(infills.get("X")[: evaluations - spent])
            return
        algorithm.evaluator.eval(problem, infills, algorithm=algorithm)
        spent += len(infills)
        algorithm.tell(infills=infills)


def pymoo_count_run(make_algorithm: Callable[[OptimizerSettings, int, Any], Any]) -> CountRun:
    """The :data:`CountRun` of a single-objective pymoo algorithm.

    Parameters
    ----------
    make_algorithm : callable
        ``make_algorithm(settings, evaluations, sampling)``: the algorithm, not yet set up,
        for a count's share of ``evaluations`` rows, drawing its initial population with
        ``sampling`` (:func:`feasible_sampling` of the count).

    Returns
    -------
    CountRun
        Builds the algorithm and drives it with :func:`run_pymoo_count`.
    """

    def run(
        evaluator: CountEvaluator,
        n_var: int,
        evaluations: int,
        seed: int,
        settings: OptimizerSettings,
    ) -> None:
        sampling = feasible_sampling(evaluator.region, evaluator.count)
        algorithm = make_algorithm(settings, evaluations, sampling)
        run_pymoo_count(algorithm, evaluator, n_var, evaluations, seed)

    run.__module__ = make_algorithm.__module__
    return run


def feasible_sampling(region: HapsRegion, count: int) -> Any:
    """A pymoo sampling of search vectors of uniformly drawn feasible positions."""
    from pymoo.core.sampling import Sampling

    class FeasibleSampling(Sampling):
        def _do(
            self,
            problem: Any,
            n_samples: int,
            *args: Any,
            random_state: np.random.Generator | None = None,
            **kwargs: Any,
        ) -> NDArray[np.float64]:
            rng = random_state if random_state is not None else np.random.default_rng()
            return initial_vectors(region, rng, n_samples, count)

    return FeasibleSampling()
