"""The step-wise engine of the modified ASDNSGA-II (paper Alg. 1; ``docs/search.md`` Sec. 6)."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hapsplan.optimize.operators import crossover_pairs, mutate_population, normalise_to_box
from hapsplan.optimize.selection import (
    crossover_assignment,
    duplicate_mask,
    elite_index,
    fast_non_dominated_sort,
    ibts,
    nan_to_inf,
    population_crowding,
    survivors_and_fronts,
)
from hapsplan.optimize.settings import OptimizerSettings
from hapsplan.optimize.state import GenerationRecord, OptimizationResult, OptimizerState
from hapsplan.region import HapsRegion

#: ``objective(haps_enu_m (C, N_max, 3), active (C, N_max) bool) -> (C,) f1 [m]`` (may be inf).
Objective = Callable[[NDArray[np.float64], NDArray[np.bool_]], NDArray[np.float64]]


class _FreshPositions:
    """Uniform feasible positions, drawn from the region in batches to amortise the rejection."""

    def __init__(self, region: HapsRegion, rng: np.random.Generator, batch: int = 32) -> None:
        self._region = region
        self._rng = rng
        self._batch = batch
        self._buffer = np.zeros((0, 3))

    def __call__(self, k: int) -> NDArray[np.float64]:
        if len(self._buffer) < k:
            extra = self._region.sample(self._rng, max(self._batch, k - len(self._buffer)))
            self._buffer = np.concatenate([self._buffer, extra], axis=0)
        out, self._buffer = self._buffer[:k], self._buffer[k:]
        return out


#: Seeds the bit generator that :func:`_rng_from_state` then sets to a saved state: without
#: a seed it would draw entropy from the operating system first, which costs more than a
#: generation's tournament.
_PLACEHOLDER_SEED = np.random.SeedSequence(0)


def _rng_from_state(state: dict[str, Any]) -> np.random.Generator:
    """A generator that continues from ``state`` (``bit_generator.state``).

    The state setter copies the values, so ``state`` stays as it is.
    """
    bit_gen = getattr(np.random, state["bit_generator"])(_PLACEHOLDER_SEED)
    bit_gen.state = state
    return np.random.Generator(bit_gen)


def _by_count(
    f1: NDArray[np.float64], counts: NDArray[np.int64]
) -> tuple[dict[int, float], dict[int, int]]:
    """Lowest ``f1`` and number of individuals per count, in ascending count order."""
    values, which = np.unique(counts, return_inverse=True)
    lowest = np.full(len(values), np.inf)
    with np.errstate(invalid="ignore"):  # a NaN stays NaN, as under np.min
        np.minimum.at(lowest, which.reshape(-1), np.asarray(f1, dtype=float).reshape(-1))
    number = np.bincount(which.reshape(-1), minlength=len(values))
    keys = values.tolist()
    return dict(zip(keys, lowest.tolist(), strict=True)), dict(
        zip(keys, number.tolist(), strict=True)
    )


def _lowest_by_count(f1: NDArray[np.float64], counts: NDArray[np.int64]) -> dict[int, float]:
    return _by_count(f1, counts)[0]


class ASDNSGA2:
    """Step-wise modified ASDNSGA-II (paper Alg. 1; docs/search.md Sec. 6).

    Parameters
    ----------
    objective : Objective
        ``objective(haps_enu_m (C, N_max, 3), active (C, N_max)) -> (C,)`` average 3D CRLB [m]
        (``+inf`` allowed, NaN is treated as ``+inf``). Called once per generation on the whole
        offspring batch (and once on the initial population).
    region : HapsRegion
        Feasible set of every HAPS; its ENU frame is the frame of the positions.
    settings : OptimizerSettings, optional
        Defaults to ``OptimizerSettings.preset("paper")``.
    seed : int
        Seed of the single ``numpy.random.Generator`` used throughout.

    Notes
    -----
    One generation (:meth:`step`) is: fast non-dominated sort of the cached ``(f1, N)``;
    ``d_dec``, ``d_obj``, SCD per front; IBTS of ``N_pop`` parents; per consecutive pair,
    crossover with probability ``p_c`` using the heuristic assignment (else copies), projection,
    mutation, projection; optional duplicate replacement; one objective call for the offspring;
    environmental selection of ``N_pop`` out of ``2 N_pop``; a :class:`GenerationRecord` with
    the elite of the new population.
    """

    def __init__(
        self,
        objective: Objective,
        region: HapsRegion,
        settings: OptimizerSettings | None = None,
        seed: int = 0,
    ) -> None:
        self.objective = objective
        self.region = region
        self.settings = settings if settings is not None else OptimizerSettings.preset("paper")
        self.seed = int(seed)
        self._box = np.array(region.box_enu_m, dtype=float)
        self._settings_dict: tuple[OptimizerSettings, dict[str, Any]] | None = None
        # (f1, counts, ranks) of the last population a step selected: ranks are a function of
        # (f1, counts) alone, so the next step reuses them when it starts from that population
        self._known_ranks: tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]
        self._known_ranks = (np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0, np.int64))

    # ------------------------------------------------------------------ helpers
    def _dist_coords(self, pos: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.settings.normalize_distances:
            return normalise_to_box(pos, self._box)
        return pos

    def _active(self, counts: NDArray[np.int64]) -> NDArray[np.bool_]:
        return np.arange(self.settings.count_max)[None, :] < counts[:, None]

    def _evaluate(self, counts: NDArray[np.int64], pos: NDArray[np.float64]) -> NDArray[np.float64]:
        active = self._active(counts)
        clean = np.where(active[..., None], pos, 0.0)
        values = np.asarray(self.objective(clean, active), dtype=float)
        if values.shape != (len(counts),):
            raise ValueError(f"objective returned shape {values.shape}, expected ({len(counts)},)")
        return nan_to_inf(values)

    def _project(
        self,
        counts: NDArray[np.int64],
        pos: NDArray[np.float64],
        rows: NDArray[np.bool_] | None = None,
    ) -> tuple[NDArray[np.float64], int]:
        active = self._active(counts)
        out = np.where(active[..., None], pos, 0.0)
        if rows is not None:
            # Rows left unchanged since their last projection are fixed points of the
            # (idempotent) projection: only the other rows need it; same result.
            active = active & rows[:, None]
            if not active.any():
                return out, 0
        before = out[active]
        after = self.region.project(before)
        out[active] = after
        moved = int(np.count_nonzero(np.any(after != before, axis=1)))
        return out, moved

    def _record(
        self,
        generation: int,
        counts: NDArray[np.int64],
        f1: NDArray[np.float64],
        evaluations: int,
        stats: dict[str, Any],
    ) -> GenerationRecord:
        e, feasible = elite_index(f1, counts, self.settings.threshold_m)
        crossed = int(stats.get("crossover_children", 0))
        sbx = int(stats.get("sbx_children", 0))
        lowest, hist = _by_count(f1, counts)
        return GenerationRecord(
            generation=generation,
            best_count=int(counts[e]),
            best_f1=float(f1[e]),
            best_feasible=bool(feasible),
            lowest_f1_by_count=lowest,
            sbx_fraction=sbx / crossed if crossed else float("nan"),
            evaluations=int(evaluations),
            crossover_children=crossed,
            sbx_children=sbx,
            mutated_children=int(stats.get("mutated_children", 0)),
            projected_positions=int(stats.get("projected_positions", 0)),
            duplicates_replaced=int(stats.get("duplicates_replaced", 0)),
            duplicates_kept=int(stats.get("duplicates_kept", 0)),
            elite_rescued=bool(stats.get("elite_rescued", False)),
            count_histogram=hist,
        )

    def _settings(self) -> dict[str, Any]:
        """``settings.to_dict()``, computed once per settings object (a fresh copy each call)."""
        if self._settings_dict is None or self._settings_dict[0] is not self.settings:
            self._settings_dict = (self.settings, self.settings.to_dict())
        return dict(self._settings_dict[1])

    def _ranks(self, f1: NDArray[np.float64], counts: NDArray[np.int64]) -> NDArray[np.int64]:
        """Front indices of ``(f1, N)``: those the last selection found, if of this population."""
        known_f1, known_counts, ranks = self._known_ranks
        if np.array_equal(known_f1, f1) and np.array_equal(known_counts, counts):
            return ranks.copy()
        return fast_non_dominated_sort(np.column_stack([f1, counts.astype(float)]))

    def _check_state(self, state: OptimizerState) -> None:
        # The budget may be extended on resume; everything else must match.
        ours = self._settings()
        if state.settings != ours:
            theirs = {k: v for k, v in state.settings.items() if k != "generations"}
            ours.pop("generations", None)
            if theirs != ours:
                raise ValueError("state was produced with different optimizer settings")
        p, n_max = self.settings.population, self.settings.count_max
        if state.counts.shape != (p,) or state.positions.shape != (p, n_max, 3):
            raise ValueError("state population does not match the settings' shapes")
        if state.f1.shape != (p,):
            raise ValueError("state f1 does not match the population size")

    # ------------------------------------------------------------------ public API
    def initialize(self) -> OptimizerState:
        """Initial population ``P_0`` (docs/search.md Sec. 6), evaluated in one objective call.

        Counts are stratified (each count ``~N_pop / (N_max - N_min + 1)`` times, shuffled) or
        i.i.d. uniform (``settings.init_counts``); positions are uniform in ``S``.
        """
        s = self.settings
        rng = np.random.default_rng(self.seed)
        n_counts = s.count_max - s.count_min + 1
        if s.init_counts == "stratified":
            counts = rng.permutation(s.count_min + np.arange(s.population) % n_counts)
        else:
            counts = rng.integers(s.count_min, s.count_max + 1, size=s.population)
        counts = counts.astype(np.int64)
        pos = np.zeros((s.population, s.count_max, 3))
        pts = self.region.sample(rng, int(counts.sum()))
        pos[self._active(counts)] = pts
        f1 = self._evaluate(counts, pos)
        evaluations = s.population
        record = self._record(0, counts, f1, evaluations, {})
        return OptimizerState(
            generation=0,
            counts=counts,
            positions=pos,
            f1=f1,
            rng_state=copy.deepcopy(rng.bit_generator.state),
            evaluations=evaluations,
            history=[record],
            seed=self.seed,
            settings=s.to_dict(),
        )

    def _make_offspring(
        self,
        n_children: int,
        counts: NDArray[np.int64],
        pos: NDArray[np.float64],
        ranks: NDArray[np.int64],
        d_dec: NDArray[np.float64],
        d_obj: NDArray[np.float64],
        scd: NDArray[np.float64],
        rng: np.random.Generator,
        fresh: Callable[[int], NDArray[np.float64]],
        stats: dict[str, Any],
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """IBTS, crossover with the heuristic assignment, mutation and projections (Alg. 1)."""
        s = self.settings
        n_pairs = math.ceil(n_children / 2)
        parents = ibts(ranks, scd, 2 * n_pairs, rng)
        pa, pb = parents[0::2], parents[1::2]
        if s.crossover == "heuristic":
            qualifies = crossover_assignment(
                ranks, d_dec, d_obj, s.d_dec_threshold, s.d_obj_threshold
            )
            sbx_a, sbx_b = qualifies[pa], qualifies[pb]
        elif s.crossover == "sbx":
            sbx_a = sbx_b = np.ones(n_pairs, dtype=bool)
        elif s.crossover == "blx":
            sbx_a = sbx_b = np.zeros(n_pairs, dtype=bool)
        else:
            coin = rng.random(2 * n_pairs) < 0.5
            sbx_a, sbx_b = coin[0::2], coin[1::2]
        if s.pair_semantics == "both":
            sbx_a = sbx_b = sbx_a & sbx_b
        elif s.pair_semantics == "either":
            sbx_a = sbx_b = sbx_a | sbx_b
        crossed = rng.random(n_pairs) < s.crossover_probability

        c1, x1 = counts[pa].copy(), pos[pa].copy()
        c2, x2 = counts[pb].copy(), pos[pb].copy()
        if np.any(crossed):
            k1, y1, k2, y2 = crossover_pairs(
                counts[pa[crossed]],
                pos[pa[crossed]],
                counts[pb[crossed]],
                pos[pb[crossed]],
                sbx_a[crossed],
                sbx_b[crossed],
                s,
                self._box,
                rng,
                fresh,
            )
            c1[crossed], x1[crossed], c2[crossed], x2[crossed] = k1, y1, k2, y2
        child_counts = np.empty(2 * n_pairs, dtype=np.int64)
        child_pos = np.empty((2 * n_pairs, s.count_max, 3))
        child_counts[0::2], child_counts[1::2] = c1, c2
        child_pos[0::2], child_pos[1::2] = x1, x2
        stats["crossover_children"] += 2 * int(np.count_nonzero(crossed))
        stats["sbx_children"] += int(np.count_nonzero(sbx_a[crossed])) + int(
            np.count_nonzero(sbx_b[crossed])
        )
        # Children of pairs that were not crossed are copies of (projected) parents.
        child_pos, moved = self._project(child_counts, child_pos, np.repeat(crossed, 2))
        stats["projected_positions"] += moved

        if s.mutation == "per_pair":
            eligible = np.repeat(rng.random(n_pairs) < s.mutation_probability, 2)
        else:
            eligible = np.ones(2 * n_pairs, dtype=bool)
        child_counts, child_pos, mutated = mutate_population(
            child_counts, child_pos, eligible, s, self._box, rng, fresh
        )
        stats["mutated_children"] += int(np.count_nonzero(mutated))
        child_pos, moved = self._project(child_counts, child_pos, mutated)
        stats["projected_positions"] += moved
        return child_counts[:n_children], child_pos[:n_children]

    def step(self, state: OptimizerState) -> OptimizerState:
        """Run one generation (Alg. 1 body and environmental selection) from ``state``.

        ``state`` is not modified; a new state for ``generation + 1`` is returned.
        """
        self._check_state(state)
        s = self.settings
        rng = _rng_from_state(state.rng_state)
        counts = state.counts.astype(np.int64)
        pos = np.array(state.positions, dtype=float)
        f1 = np.array(state.f1, dtype=float)
        z = self._dist_coords(pos)
        ranks = self._ranks(f1, counts)
        d_dec, d_obj, scd = population_crowding(ranks, z, counts, f1, s, rng)
        stats: dict[str, Any] = {
            "crossover_children": 0,
            "sbx_children": 0,
            "mutated_children": 0,
            "projected_positions": 0,
            "duplicates_replaced": 0,
            "duplicates_kept": 0,
        }
        n_off = s.population
        fresh = _FreshPositions(self.region, rng)
        off_counts, off_pos = self._make_offspring(
            n_off, counts, pos, ranks, d_dec, d_obj, scd, rng, fresh, stats
        )
        if s.eliminate_duplicates:
            for attempt in range(s.duplicate_retries + 1):
                dup = duplicate_mask(
                    off_counts,
                    self._dist_coords(off_pos),
                    counts,
                    z,
                    s.duplicate_tol,
                )
                n_dup = int(np.count_nonzero(dup))
                if n_dup == 0:
                    break
                if attempt == s.duplicate_retries:
                    stats["duplicates_kept"] = n_dup
                    break
                stats["duplicates_replaced"] += n_dup
                new_c, new_p = self._make_offspring(
                    n_dup, counts, pos, ranks, d_dec, d_obj, scd, rng, fresh, stats
                )
                idx = np.flatnonzero(dup)
                off_counts[idx], off_pos[idx] = new_c, new_p
        off_f1 = self._evaluate(off_counts, off_pos)
        evaluations = state.evaluations + n_off

        pool_counts = np.concatenate([counts, off_counts])
        pool_pos = np.concatenate([pos, off_pos])
        pool_f1 = np.concatenate([f1, off_f1])
        pool_z = np.concatenate([z, self._dist_coords(off_pos)])  # parents' z is known
        keep, rescued, new_ranks = survivors_and_fronts(
            pool_f1, pool_counts, pool_z, s.population, s, rng
        )
        stats["elite_rescued"] = rescued
        new_counts, new_pos, new_f1 = pool_counts[keep], pool_pos[keep], pool_f1[keep]
        self._known_ranks = (new_f1.copy(), new_counts.copy(), new_ranks)
        generation = state.generation + 1
        record = self._record(generation, new_counts, new_f1, evaluations, stats)
        return OptimizerState(
            generation=generation,
            counts=new_counts,
            positions=new_pos,
            f1=new_f1,
            rng_state=rng.bit_generator.state,  # a new dict on every access
            evaluations=evaluations,
            history=[*state.history, record],
            seed=state.seed,
            settings=self._settings(),
        )

    def finalize(self, state: OptimizerState) -> OptimizationResult:
        """Result for ``state``: the elite of its population (the final elite step).

        See docs/search.md Sec. 6.
        """
        e, feasible = elite_index(state.f1, state.counts, self.settings.threshold_m)
        n = int(state.counts[e])
        return OptimizationResult(
            best_count=n,
            best_f1=float(state.f1[e]),
            best_feasible=bool(feasible),
            best_positions_enu_m=np.array(state.positions[e, :n], dtype=float),
            lowest_f1_by_count=_lowest_by_count(state.f1, state.counts),
            history=list(state.history),
            evaluations=int(state.evaluations),
            state=state,
            settings=self.settings,
        )

    def run(
        self,
        state: OptimizerState | None = None,
        callback: Callable[[OptimizerState], Any] | None = None,
    ) -> OptimizationResult:
        """Run (or resume) until ``settings.generations`` generations are complete.

        Parameters
        ----------
        state : OptimizerState, optional
            State to resume from (e.g. ``OptimizerState.from_dict(json.load(f))``); a fresh
            :meth:`initialize` when omitted.
        callback : callable, optional
            ``callback(state)`` after initialisation and after every generation (progress
            bars, checkpoints). A truthy return value stops the run early.

        Returns
        -------
        OptimizationResult
        """
        if state is None:
            state = self.initialize()
            if callback is not None and callback(state):
                return self.finalize(state)
        while state.generation < self.settings.generations:
            state = self.step(state)
            if callback is not None and callback(state):
                break
        return self.finalize(state)
