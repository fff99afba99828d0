"""Result type, budget rules and the interface every budgeted baseline implements."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from hapsplan.optimize import Objective, OptimizerSettings
from hapsplan.region import HapsRegion

#: Candidates per objective call where a method has more to evaluate at once.
DEFAULT_BATCH = 4096


@dataclass(frozen=True)
class BaselineResult:
    """Outcome of one method run (or of the single-HAPS reference grid).

    Attributes
    ----------
    method : str
        Method key (``"asdnsga2"``, ``"pymoo_nsga2"``, ``"random_search"``,
        ``"greedy_add_one"``, ``"exhaustive_single"``).
    seed : int or None
        Seed of the run (None for the deterministic reference grid).
    best_count : int
        HAPS count of the elite (paper eqs. (1)-(2), :func:`hapsplan.optimize.elite_index`).
    best_f1 : float
        Average 3D CRLB [m] of the elite.
    best_feasible : bool
        Whether the elite meets ``tau`` (False: the infeasible fallback of
        docs/search.md Sec. 5.1).
    best_positions_enu_m : (best_count, 3) float
        Elite HAPS positions in the region-centre ENU frame [m].
    lowest_f1_by_count : dict[int, float]
        Lowest average 3D CRLB [m] per HAPS count over everything the method evaluated.
    evaluations : int
        Candidates passed to the objective.
    elapsed_s : float
        Wall time of the run [s].
    budget : int or None
        Evaluation budget the run was given (None: unbudgeted).
    """

    method: str
    seed: int | None
    best_count: int
    best_f1: float
    best_feasible: bool
    best_positions_enu_m: NDArray[np.float64]
    lowest_f1_by_count: dict[int, float]
    evaluations: int
    elapsed_s: float
    budget: int | None = None


def default_budget(settings: OptimizerSettings) -> int:
    """What the paper's optimiser spends: ``N_pop + N_g N_pop`` unique evaluations (Alg. 1)."""
    return settings.population * (1 + settings.generations)


class BudgetedMethod(Protocol):
    """The interface of a budgeted baseline (``docs/search.md`` Sec. 8.1).

    A method evaluates candidates only through an
    :class:`~hapsplan.baselines.archive.EvaluationArchive` created with ``budget`` (which
    refuses to exceed it), keeps every HAPS feasible through the region's projection or
    sampling, draws all randomness from ``seed`` and returns the archive's
    :meth:`~hapsplan.baselines.archive.EvaluationArchive.result`, the elite of eqs. (1)-(2) over
    everything it evaluated.
    """

    def __call__(
        self,
        objective: Objective,
        region: HapsRegion,
        settings: OptimizerSettings | None = None,
        seed: int = 0,
        budget: int | None = None,
    ) -> BaselineResult:
        """Run once.

        Parameters
        ----------
        objective : Objective
            ``objective(haps_enu_m (C, K, 3), active (C, K)) -> (C,)`` average 3D CRLB [m].
        region : HapsRegion
            Feasible set of every HAPS and its projection.
        settings : OptimizerSettings, optional
            Count range, ``tau``, population and operator parameters (default: paper preset).
        seed : int
            Seed of every random draw of the run.
        budget : int, optional
            Unique objective evaluations (default :func:`default_budget` of ``settings``).

        Returns
        -------
        BaselineResult
        """
        ...


def resolve_budget(budget: int | None, settings: OptimizerSettings) -> int:
    value = default_budget(settings) if budget is None else int(budget)
    if value < 1:
        raise ValueError(f"the evaluation budget must be at least 1, got {value}")
    return value


def resolve_run(
    settings: OptimizerSettings | None, budget: int | None, *, full_population: bool = False
) -> tuple[OptimizerSettings, int]:
    """The settings and the budget of one run of a budgeted method.

    Parameters
    ----------
    settings : OptimizerSettings or None
        None: ``OptimizerSettings.preset("paper")``.
    budget : int or None
        None: :func:`default_budget` of the settings.
    full_population : bool
        Also refuse a budget below one population ``N_pop`` (a method that spends whole
        populations).

    Returns
    -------
    settings : OptimizerSettings
    budget : int

    Raises
    ------
    ValueError
        If the budget is below 1 (or below ``N_pop`` with ``full_population``).
    """
    s = settings if settings is not None else OptimizerSettings.preset("paper")
    value = resolve_budget(budget, s)
    if full_population and value < s.population:
        raise ValueError(f"a budget of {value} is below one population ({s.population})")
    return s, value


def split_budget(budget: int, count_min: int, count_max: int) -> dict[int, int]:
    """Evaluations per HAPS count: ``budget`` split evenly, the remainder to the lowest counts.

    Parameters
    ----------
    budget : int
        Unique evaluations in all.
    count_min, count_max : int
        The count range.

    Returns
    -------
    dict[int, int]
        Count -> evaluations; the values add up to ``budget``.
    """
    counts = list(range(int(count_min), int(count_max) + 1))
    base, extra = divmod(int(budget), len(counts))
    return {n: base + (1 if i < extra else 0) for i, n in enumerate(counts)}


def check_batch_size(batch_size: int) -> int:
    if int(batch_size) < 1:
        raise ValueError("batch_size must be at least 1")
    return int(batch_size)
