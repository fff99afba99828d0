"""The evaluation archive: one wrapper that counts, limits and records every evaluation."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan.baselines.base import BaselineResult
from hapsplan.optimize import Objective, OptimizerSettings, elite_index


class EvaluationArchive:
    """Objective wrapper that counts, limits and records every evaluated candidate.

    Calling the archive evaluates a batch with the wrapped objective exactly once. The number
    of candidates passed is the evaluation count that budgets refer to; a call that would
    exceed the budget raises before the objective is called.

    Parameters
    ----------
    objective : Objective
        ``objective(haps_enu_m (C, K, 3), active (C, K)) -> (C,)`` average 3D CRLB [m]; must
        accept any slot count ``K`` (the scenario's does). NaN is recorded as ``+inf``.
    n_slots : int
        Largest slot count ``K`` of a call (``N_max``); records are padded to it.
    budget : int, optional
        Largest total number of candidates (None: unlimited).
    """

    def __init__(self, objective: Objective, n_slots: int, budget: int | None = None) -> None:
        self._objective = objective
        self.n_slots = int(n_slots)
        self.budget = None if budget is None else int(budget)
        self.calls = 0
        self._evaluations = 0
        self._chunks: list[tuple[NDArray, NDArray, NDArray, NDArray]] = []
        self._joined: tuple[NDArray, NDArray, NDArray, NDArray] | None = None

    @property
    def evaluations(self) -> int:
        """Candidates evaluated so far."""
        return self._evaluations

    @property
    def remaining(self) -> int | None:
        """Candidates left in the budget (None when unlimited)."""
        return None if self.budget is None else self.budget - self._evaluations

    def __call__(self, haps_enu_m: ArrayLike, active: ArrayLike) -> NDArray[np.float64]:
        """Evaluate a batch of candidates (see the class docstring)."""
        haps = np.asarray(haps_enu_m, dtype=float)
        act = np.asarray(active, dtype=bool)
        if haps.ndim != 3 or haps.shape[-1] != 3 or act.shape != haps.shape[:2]:
            raise ValueError(
                f"need haps_enu_m (C, K, 3) and active (C, K), got {haps.shape} and {act.shape}"
            )
        n_cand, n_slots = haps.shape[:2]
        if n_slots > self.n_slots:
            raise ValueError(f"{n_slots} slots exceed the archive's {self.n_slots}")
        if n_cand == 0:
            return np.zeros(0)
        if self.budget is not None and self._evaluations + n_cand > self.budget:
            raise RuntimeError(
                f"evaluating {n_cand} candidates would exceed the budget of {self.budget} "
                f"({self._evaluations} used)"
            )
        clean = np.where(act[..., None], haps, 0.0)
        f1 = np.asarray(self._objective(clean, act), dtype=float)
        if f1.shape != (n_cand,):
            raise ValueError(f"objective returned shape {f1.shape}, expected ({n_cand},)")
        f1 = np.where(np.isnan(f1), np.inf, f1)
        pos = np.zeros((n_cand, self.n_slots, 3))
        pos[:, :n_slots] = clean
        mask = np.zeros((n_cand, self.n_slots), dtype=bool)
        mask[:, :n_slots] = act
        self._chunks.append((mask.sum(axis=1).astype(np.int64), f1.copy(), pos, mask))
        self._joined = None
        self._evaluations += n_cand
        self.calls += 1
        return f1

    def records(
        self,
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Every evaluated candidate, in evaluation order.

        Returns
        -------
        counts : (E,) int
        f1 : (E,) float
        positions_enu_m : (E, n_slots, 3) float
            Inactive slots are zero.
        active : (E, n_slots) bool
        """
        if self._joined is None:
            k = self.n_slots
            chunks = self._chunks
            self._joined = (
                np.concatenate([c[0] for c in chunks]) if chunks else np.zeros(0, np.int64),
                np.concatenate([c[1] for c in chunks]) if chunks else np.zeros(0),
                np.concatenate([c[2] for c in chunks]) if chunks else np.zeros((0, k, 3)),
                np.concatenate([c[3] for c in chunks]) if chunks else np.zeros((0, k), bool),
            )
        return self._joined

    def lowest_f1_by_count(self, count_min: int, count_max: int) -> dict[int, float]:
        """Lowest ``f1`` per count in ``[count_min, count_max]`` over every record."""
        counts, f1, _, _ = self.records()
        return {
            int(n): float(np.min(f1[counts == n]))
            for n in np.unique(counts)
            if count_min <= n <= count_max
        }

    def result(
        self,
        method: str,
        seed: int | None,
        settings: OptimizerSettings,
        elapsed_s: float,
    ) -> BaselineResult:
        """Elite over every record with a count in ``[N_min, N_max]`` (docs/search.md Sec. 5.1).

        Records with fewer than ``N_min`` HAPS (intermediate greedy steps) are not eligible.
        """
        counts, f1, pos, act = self.records()
        eligible = np.flatnonzero((counts >= settings.count_min) & (counts <= settings.count_max))
        if eligible.size == 0:
            raise RuntimeError(f"{method} evaluated no candidate with an eligible count")
        local, feasible = elite_index(f1[eligible], counts[eligible], settings.threshold_m)
        e = int(eligible[local])
        return BaselineResult(
            method=method,
            seed=seed,
            best_count=int(counts[e]),
            best_f1=float(f1[e]),
            best_feasible=bool(feasible),
            best_positions_enu_m=np.array(pos[e][act[e]], dtype=float),
            lowest_f1_by_count=self.lowest_f1_by_count(settings.count_min, settings.count_max),
            evaluations=self.evaluations,
            elapsed_s=float(elapsed_s),
            budget=self.budget,
        )


def evaluate_in_batches(
    archive: EvaluationArchive,
    haps_enu_m: NDArray[np.float64],
    active: NDArray[np.bool_],
    batch_size: int,
) -> NDArray[np.float64]:
    out = np.empty(len(haps_enu_m))
    for start in range(0, len(haps_enu_m), batch_size):
        sl = slice(start, start + batch_size)
        out[sl] = archive(haps_enu_m[sl], active[sl])
    return out
