"""Baselines for the modified ASDNSGA-II, on the same evaluator, projection and budget.

Every method here optimises the same objective (the scenario's average 3D CRLB,
:meth:`hapsplan.scenario.Scenario.mean_crlb_m`) over the same feasible set (every HAPS in
:class:`hapsplan.region.HapsRegion`, reached through the same exact projection where a method
needs one), with the same count range, the same threshold ``tau`` and the same lexicographic
elite rule (:func:`hapsplan.optimize.elite_index`, paper eqs. (1)-(2)). Budgets are counted in
*candidates passed to the objective* (unique objective evaluations: nothing is re-evaluated,
alg. Sec. 6 and pitfall P11) by one wrapper, :class:`EvaluationArchive`, which also records
every evaluated candidate, so a method's elite and its per-count best values are taken over
everything it evaluated. Candidates are always evaluated in vectorised batches.

Methods (``research/algorithm.md`` Sec. 6, cited as "alg. Sec. x"):

* :func:`asdnsga2`: the paper's optimiser (:class:`hapsplan.optimize.ASDNSGA2`) under the same
  accounting, with ``N_g = (budget - N_pop) / N_pop`` generations;
* :func:`pymoo_nsga2`: pymoo's NSGA-II on a fixed-length latent-slot vector (alg. Sec. 2.2
  [R-alt], Sec. 6 item 1);
* :func:`random_search`: stratified counts, positions uniform in ``S`` (Sec. 6 item 2);
* :func:`greedy_add_one`: sequential placement on a coarse (azimuth, elevation, altitude) grid
  (Sec. 6 item 3, the follow-up paper's baseline type);
* :func:`exhaustive_single`: the single-HAPS reference optimum from a fine grid over the cone,
  refined locally (Sec. 6 item 3, outside any budget).

:func:`compare` runs them over several seeds with equal budgets and returns a
:class:`ComparisonTable`; :func:`compare_command` is the ``hapsplan compare`` sub-command.

Grids over the cone
-------------------
Grid points are the *centres* of a partition of (azimuth, elevation from ``p_c``, geodetic
altitude) into equal cells: azimuths ``(i + phase) 360/n_az``, elevations
``theta_min + (j + 1/2) (90 - theta_min)/n_el``, altitudes ``h_min + (k + 1/2)
(h_max - h_min)/n_alt``. Every grid point is strictly inside ``S`` (no projection needed), the
zenith is never duplicated, and no point sits exactly on ``theta = theta_min``. The last matters
on the Wall Street scenario: a HAPS at exactly 10 deg from ``p_c`` is below the 10 deg mask of
many receivers (each uses its own up), so the objective jumps there by ~4 m, while the
single-HAPS optimum lies just above that visibility cliff, at ~10.03 deg. A uniform grid can
only approach it to within one elevation step, which is why :func:`exhaustive_single` refines
its best cells (halving every side per level).
"""

from __future__ import annotations

import csv
import io
import math
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.core.duplicate import DefaultDuplicateElimination
from pymoo.core.problem import Problem
from pymoo.core.repair import Repair
from pymoo.core.sampling import Sampling
from pymoo.operators.crossover.sbx import SBX
from pymoo.operators.mutation.pm import PM

from hapsplan import geodesy
from hapsplan.constants import WGS84_A_M, WGS84_E2
from hapsplan.optimize import ASDNSGA2, Objective, OptimizerSettings, elite_index, round_count
from hapsplan.region import HapsRegion

if TYPE_CHECKING:
    from hapsplan.config import RunConfig
    from hapsplan.scenario import Scenario

__all__ = [
    "BaselineResult",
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
    "METHODS",
    "ComparisonTable",
    "compare",
    "compare_command",
]

#: Budgeted methods run by :func:`compare`, in table order.
METHODS = ("asdnsga2", "pymoo_nsga2", "random_search", "greedy_add_one")
#: Human-readable method names for tables.
DISPLAY_NAMES = {
    "asdnsga2": "ASDNSGA-II",
    "pymoo_nsga2": "pymoo NSGA-II",
    "random_search": "random search",
    "greedy_add_one": "greedy add-one",
    "exhaustive_single": "exhaustive grid",
}
#: File names written by :func:`compare_command`.
COMPARE_CSV = "compare.csv"
SUMMARY_CSV = "compare_summary.csv"
#: Candidates per objective call where a method has more to evaluate at once.
DEFAULT_BATCH = 4096
#: Finite stand-in for an infinite CRLB in pymoo's objective matrix (its crowding distance
#: subtracts objective values; the archive keeps ``inf``).
_PYMOO_INF_STANDIN = 1e300
#: Newton tolerance [m] on the geodetic altitude of grid points.
_ALT_TOL_M = 1e-6


# =====================================================================================
# Results and accounting
# =====================================================================================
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
        Whether the elite meets ``tau`` (False: the infeasible fallback of alg. Sec. 2.7).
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


def _resolve_budget(budget: int | None, settings: OptimizerSettings) -> int:
    value = default_budget(settings) if budget is None else int(budget)
    if value < 1:
        raise ValueError(f"the evaluation budget must be at least 1, got {value}")
    return value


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
        """Elite over every record with a count in ``[N_min, N_max]`` (alg. Sec. 2.7).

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


def _evaluate_batched(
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


def _check_batch(batch_size: int) -> int:
    if int(batch_size) < 1:
        raise ValueError("batch_size must be at least 1")
    return int(batch_size)


# =====================================================================================
# Grids over the cone
# =====================================================================================
def cone_point_enu_m(
    region: HapsRegion, azimuth_deg: ArrayLike, elevation_deg: ArrayLike, alt_m: ArrayLike
) -> NDArray[np.float64]:
    """ENU point [m] seen from ``p_c`` at an azimuth and elevation, at a geodetic altitude.

    The slant range starts from the spherical formula of alg. Sec. 2.6 (prime-vertical radius
    at ``p_c``) and is refined by Newton steps on the true geodetic altitude along the ray (the
    gradient of the height is the ellipsoid normal) to ``1e-6`` m.

    Parameters
    ----------
    region : HapsRegion
        Defines the frame (ENU about ``p_c``).
    azimuth_deg, elevation_deg : (...) float
        Direction from ``p_c`` [deg] (azimuth clockwise from north; elevation in (0, 90]).
    alt_m : (...) float
        Geodetic altitude [m] above the WGS-84 ellipsoid, broadcast with the angles.

    Returns
    -------
    (..., 3) float
        Positions in the region ENU frame [m].
    """
    az, el, alt = np.broadcast_arrays(
        np.radians(np.asarray(azimuth_deg, dtype=float)),
        np.radians(np.asarray(elevation_deg, dtype=float)),
        np.asarray(alt_m, dtype=float),
    )
    if np.any(el <= 0.0):
        raise ValueError("elevations must be positive")
    d = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=-1)
    lat, lon, h_c = (float(v) for v in region.center_lla)
    s2 = np.sin(np.radians(lat)) ** 2
    r_c = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s2) + h_c
    sin_el = np.sin(el)
    r_top = r_c - h_c + alt
    t = -r_c * sin_el + np.sqrt((r_c * sin_el) ** 2 + r_top**2 - r_c**2)
    rot = geodesy.enu_rotation(lat, lon)
    for _ in range(30):
        lla = region.to_lla(t[..., None] * d)
        err = lla[..., 2] - alt
        if np.all(np.abs(err) < _ALT_TOL_M):
            break
        up = geodesy.enu_rotation(lla[..., 0], lla[..., 1])[..., 2, :] @ rot.T
        t = t - err / np.sum(up * d, axis=-1)
    return t[..., None] * d


def cone_grid_cell(region: HapsRegion, n_az: int, n_el: int, n_alt: int) -> NDArray[np.float64]:
    """Cell size of :func:`cone_grid`: azimuth [deg], elevation [deg], altitude [m]."""
    return np.array(
        [
            360.0 / n_az,
            (90.0 - region.min_elevation_deg) / n_el,
            (region.alt_max_m - region.alt_min_m) / n_alt,
        ]
    )


def cone_grid(
    region: HapsRegion, n_az: int, n_el: int, n_alt: int, az_phase: float = 0.5
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Cell-centred grid over (azimuth, elevation from ``p_c``, geodetic altitude) of ``S``.

    Parameters
    ----------
    region : HapsRegion
    n_az, n_el, n_alt : int
        Cells along azimuth (360 deg), elevation (``theta_min`` to 90 deg) and altitude
        (``h_min`` to ``h_max``).
    az_phase : float
        Azimuths are ``(i + az_phase) 360 / n_az`` for ``i = 0 .. n_az - 1``; 0.5 gives cell
        centres, other values in ``[0, 1)`` rotate the grid.

    Returns
    -------
    points : (n_az n_el n_alt, 3) float
        ENU positions [m], all inside ``S``.
    angles : (n_az n_el n_alt, 3) float
        Azimuth [deg], elevation [deg], altitude [m] of each point.
    cell : (3,) float
        Cell size: azimuth [deg], elevation [deg], altitude [m].
    """
    n_az, n_el, n_alt = int(n_az), int(n_el), int(n_alt)
    if min(n_az, n_el, n_alt) < 1:
        raise ValueError("grid sizes must be at least 1")
    if not 0.0 <= az_phase < 1.0:
        raise ValueError("az_phase must lie in [0, 1)")
    cell = cone_grid_cell(region, n_az, n_el, n_alt)
    az = (np.arange(n_az) + az_phase) * cell[0]
    el = region.min_elevation_deg + (np.arange(n_el) + 0.5) * cell[1]
    alt = region.alt_min_m + (np.arange(n_alt) + 0.5) * cell[2]
    grid = np.stack(np.meshgrid(az, el, alt, indexing="ij"), axis=-1).reshape(-1, 3)
    return cone_point_enu_m(region, grid[:, 0], grid[:, 1], grid[:, 2]), grid, cell


# =====================================================================================
# pymoo NSGA-II on latent slots
# =====================================================================================
def _box(region: HapsRegion) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    lo, hi = (np.array(v, dtype=float) for v in region.box_enu_m)
    return lo, hi - lo


def encode_latent(
    counts: ArrayLike,
    positions_enu_m: ArrayLike,
    region: HapsRegion,
) -> NDArray[np.float64]:
    """Latent-slot vectors ``x = (N, z_1, ..., z_Nmax)`` of counts and slot positions.

    ``z_k`` are the slot positions in box-normalised coordinates (``(p - lo) / (hi - lo)``
    with :attr:`HapsRegion.box_enu_m`); the count is stored as the real ``N`` (the centre of its
    rounding cell).

    Parameters
    ----------
    counts : (P,) int
    positions_enu_m : (P, N_max, 3) float
        All latent slots (active or not) in the region ENU frame [m].
    region : HapsRegion

    Returns
    -------
    (P, 1 + 3 N_max) float
    """
    c = np.asarray(counts, dtype=float).reshape(-1)
    pos = np.asarray(positions_enu_m, dtype=float)
    if pos.ndim != 3 or pos.shape[0] != c.size or pos.shape[2] != 3:
        raise ValueError(f"positions must be (P, N_max, 3) with P = {c.size}, got {pos.shape}")
    lo, width = _box(region)
    z = (pos - lo) / width
    return np.concatenate([c[:, None], z.reshape(len(c), -1)], axis=1)


def decode_latent(
    x: ArrayLike, region: HapsRegion, settings: OptimizerSettings
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.bool_]]:
    """Counts, slot positions and active mask of latent-slot vectors.

    The count is ``floor(x_0 + 0.5)`` clipped to ``[N_min, N_max]``
    (:func:`hapsplan.optimize.round_count`); the first ``N`` of the ``N_max`` slots are active.

    Parameters
    ----------
    x : (P, 1 + 3 N_max) float
    region : HapsRegion
    settings : OptimizerSettings
        Count bounds.

    Returns
    -------
    counts : (P,) int
    positions_enu_m : (P, N_max, 3) float
        Every slot, in the region ENU frame [m].
    active : (P, N_max) bool
    """
    arr = np.atleast_2d(np.asarray(x, dtype=float))
    n_max = settings.count_max
    if arr.shape[1] != 1 + 3 * n_max:
        raise ValueError(f"latent vectors need {1 + 3 * n_max} entries, got {arr.shape[1]}")
    counts = round_count(arr[:, 0], settings.count_min, n_max)
    lo, width = _box(region)
    pos = lo + arr[:, 1:].reshape(len(arr), n_max, 3) * width
    active = np.arange(n_max)[None, :] < counts[:, None]
    return counts, pos, active


def canonical_latent(x: ArrayLike, settings: OptimizerSettings) -> NDArray[np.float64]:
    """Phenotype key of latent-slot vectors, for duplicate elimination.

    Two vectors with the same key describe the same HAPS deployment: the decoded count, then
    the active slots sorted lexicographically (the objective is permutation-invariant),
    inactive slots replaced by -1 (outside the normalised box ``[0, 1]``).

    Parameters
    ----------
    x : (P, 1 + 3 N_max) float
    settings : OptimizerSettings

    Returns
    -------
    (P, 1 + 3 N_max) float
    """
    arr = np.atleast_2d(np.asarray(x, dtype=float))
    n_max = settings.count_max
    counts = round_count(arr[:, 0], settings.count_min, n_max)
    z = arr[:, 1:].reshape(len(arr), n_max, 3).copy()
    active = np.arange(n_max)[None, :] < counts[:, None]
    keys = np.where(active[..., None], z, np.inf)
    order = np.lexsort((keys[..., 2], keys[..., 1], keys[..., 0]), axis=-1)
    z = np.take_along_axis(z, order[..., None], axis=1)
    active = np.take_along_axis(active, order, axis=1)
    z[~active] = -1.0
    return np.concatenate([counts[:, None].astype(float), z.reshape(len(arr), -1)], axis=1)


class LatentSlotRepair(Repair):
    """pymoo repair: project every latent slot onto ``S`` (:meth:`HapsRegion.project`).

    Slots already feasible are left bit-identical; the count gene is clipped to
    ``[N_min - 0.5, N_max + 0.5]``.

    Parameters
    ----------
    region : HapsRegion
    settings : OptimizerSettings
    """

    def __init__(self, region: HapsRegion, settings: OptimizerSettings) -> None:
        super().__init__()
        self.region = region
        self.settings = settings

    def _do(self, problem: Any, X: NDArray[np.float64], **kwargs: Any) -> NDArray[np.float64]:
        x = np.array(X, dtype=float, copy=True)
        n_max = self.settings.count_max
        lo, width = _box(self.region)
        z = x[:, 1:].reshape(len(x), n_max, 3)
        enu = (lo + z * width).reshape(-1, 3)
        proj = self.region.project(enu)
        moved = np.any(proj != enu, axis=1).reshape(len(x), n_max)
        z_new = (proj.reshape(len(x), n_max, 3) - lo) / width
        z = np.where(moved[..., None], z_new, z)
        x[:, 1:] = z.reshape(len(x), -1)
        x[:, 0] = np.clip(x[:, 0], *self.settings.count_bounds)
        return x


class LatentSlotSampling(Sampling):
    """pymoo sampling mirroring the ASDNSGA-II's initialisation (alg. Sec. 2.9 step 1).

    Counts are stratified (each count ``~n / (N_max - N_min + 1)`` times, shuffled), the count
    gene uniform in the count's rounding cell, and every latent slot uniform in ``S``
    (:meth:`HapsRegion.sample`), so no initial point needs the projection.

    Parameters
    ----------
    region : HapsRegion
    settings : OptimizerSettings
    """

    def __init__(self, region: HapsRegion, settings: OptimizerSettings) -> None:
        super().__init__()
        self.region = region
        self.settings = settings

    def _do(
        self,
        problem: Any,
        n_samples: int,
        *args: Any,
        random_state: np.random.Generator | None = None,
        **kwargs: Any,
    ) -> NDArray[np.float64]:
        rng = random_state if random_state is not None else np.random.default_rng()
        s = self.settings
        n_counts = s.count_max - s.count_min + 1
        counts = rng.permutation(s.count_min + np.arange(n_samples) % n_counts)
        x0 = counts - 0.5 + rng.random(n_samples)
        pos = self.region.sample(rng, n_samples * s.count_max).reshape(n_samples, s.count_max, 3)
        x = encode_latent(counts, pos, self.region)
        x[:, 0] = x0
        return x


class LatentSlotProblem(Problem):
    """Vectorised pymoo problem: ``F = (f1, N)`` of latent-slot vectors, no constraints.

    One :meth:`_evaluate` call per generation evaluates the whole batch through the archive.

    Parameters
    ----------
    archive : EvaluationArchive
        Counting objective (``n_slots = N_max``).
    region : HapsRegion
    settings : OptimizerSettings
    """

    def __init__(
        self, archive: EvaluationArchive, region: HapsRegion, settings: OptimizerSettings
    ) -> None:
        n_max = settings.count_max
        lo_n, hi_n = settings.count_bounds
        super().__init__(
            n_var=1 + 3 * n_max,
            n_obj=2,
            n_ieq_constr=0,
            xl=np.concatenate([[lo_n], np.zeros(3 * n_max)]),
            xu=np.concatenate([[hi_n], np.ones(3 * n_max)]),
        )
        self.archive = archive
        self.region = region
        self.settings = settings

    def _evaluate(
        self, x: NDArray[np.float64], out: dict[str, Any], *args: Any, **kwargs: Any
    ) -> None:
        counts, pos, active = decode_latent(x, self.region, self.settings)
        f1 = self.archive(pos, active)
        f1 = np.where(np.isfinite(f1), f1, _PYMOO_INF_STANDIN)
        out["F"] = np.column_stack([f1, counts.astype(float)])


# =====================================================================================
# Methods
# =====================================================================================
def asdnsga2(
    objective: Objective,
    region: HapsRegion,
    settings: OptimizerSettings | None = None,
    seed: int = 0,
    budget: int | None = None,
) -> BaselineResult:
    """The paper's modified ASDNSGA-II under the baselines' accounting.

    Runs :class:`hapsplan.optimize.ASDNSGA2` with ``N_g = floor((budget - N_pop) / N_pop)``
    generations (it spends ``N_pop`` evaluations per generation plus ``N_pop`` initially), so
    it uses the largest multiple of ``N_pop`` not above the budget. The elite is the
    optimiser's own output (the elite of its final population, equal to the elite of its
    archive since it keeps the elite); ``lowest_f1_by_count`` is over everything evaluated.

    Parameters
    ----------
    objective : Objective
    region : HapsRegion
    settings : OptimizerSettings, optional
        Default ``OptimizerSettings.preset("paper")``; ``generations`` is replaced.
    seed : int
    budget : int, optional
        Default :func:`default_budget` of ``settings``; at least ``N_pop``.

    Returns
    -------
    BaselineResult
    """
    s = settings if settings is not None else OptimizerSettings.preset("paper")
    budget = _resolve_budget(budget, s)
    if budget < s.population:
        raise ValueError(f"a budget of {budget} is below one population ({s.population})")
    generations = (budget - s.population) // s.population
    s = replace(s, generations=generations)
    t0 = time.perf_counter()
    archive = EvaluationArchive(objective, s.count_max, budget)
    res = ASDNSGA2(archive, region, s, seed).run()
    if archive.evaluations != res.evaluations:
        raise RuntimeError("the optimiser's evaluation count disagrees with the archive's")
    return BaselineResult(
        method="asdnsga2",
        seed=int(seed),
        best_count=int(res.best_count),
        best_f1=float(res.best_f1),
        best_feasible=bool(res.best_feasible),
        best_positions_enu_m=np.array(res.best_positions_enu_m, dtype=float),
        lowest_f1_by_count=archive.lowest_f1_by_count(s.count_min, s.count_max),
        evaluations=archive.evaluations,
        elapsed_s=time.perf_counter() - t0,
        budget=budget,
    )


def pymoo_nsga2(
    objective: Objective,
    region: HapsRegion,
    settings: OptimizerSettings | None = None,
    seed: int = 0,
    budget: int | None = None,
    *,
    duplicates: Literal["decoded", "genotype"] = "decoded",
) -> BaselineResult:
    """pymoo 0.6.2's NSGA-II on the latent-slot encoding (alg. Sec. 6 item 1).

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
    s = settings if settings is not None else OptimizerSettings.preset("paper")
    budget = _resolve_budget(budget, s)
    if budget < s.population:
        raise ValueError(f"a budget of {budget} is below one population ({s.population})")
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


def random_search(
    objective: Objective,
    region: HapsRegion,
    settings: OptimizerSettings | None = None,
    seed: int = 0,
    budget: int | None = None,
    *,
    batch_size: int = DEFAULT_BATCH,
) -> BaselineResult:
    """Stratified random search (alg. Sec. 6 item 2).

    The budget is split evenly over the counts ``N_min .. N_max`` (the remainder goes to the
    lowest counts, one each); positions are uniform in ``S`` (:meth:`HapsRegion.sample`).
    Elite and per-count bests over all samples.

    Parameters
    ----------
    objective : Objective
    region : HapsRegion
    settings : OptimizerSettings, optional
        Counts and ``tau`` (default: paper preset).
    seed : int
    budget : int, optional
        Samples (default :func:`default_budget`).
    batch_size : int
        Candidates per objective call.

    Returns
    -------
    BaselineResult
    """
    s = settings if settings is not None else OptimizerSettings.preset("paper")
    budget = _resolve_budget(budget, s)
    batch_size = _check_batch(batch_size)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    archive = EvaluationArchive(objective, s.count_max, budget)
    counts = np.arange(s.count_min, s.count_max + 1)
    per_count = np.full(counts.size, budget // counts.size)
    per_count[: budget % counts.size] += 1
    for n, total in zip(counts, per_count, strict=True):
        for start in range(0, int(total), batch_size):
            m = min(batch_size, int(total) - start)
            pts = region.sample(rng, m * int(n)).reshape(m, int(n), 3)
            archive(pts, np.ones((m, int(n)), dtype=bool))
    return archive.result("random_search", int(seed), s, time.perf_counter() - t0)


def greedy_add_one(
    objective: Objective,
    region: HapsRegion,
    settings: OptimizerSettings | None = None,
    seed: int = 0,
    budget: int | None = None,
    *,
    n_az: int = 36,
    n_el: int = 6,
    n_alt: int = 2,
    random_phase: bool = True,
    batch_size: int = DEFAULT_BATCH,
) -> BaselineResult:
    """Greedy sequential placement on a coarse grid (alg. Sec. 6 item 3).

    HAPS are added one at a time; each is the best point of a cell-centred
    (azimuth, elevation, altitude) grid (:func:`cone_grid`) given the HAPS already placed. It
    stops as soon as the best configuration meets ``tau`` (with at least ``N_min`` HAPS), at
    ``N_max`` HAPS, or when the budget ends; a step that does not fit in the remaining budget
    evaluates a random subset of its grid of that size.

    Parameters
    ----------
    objective : Objective
    region : HapsRegion
    settings : OptimizerSettings, optional
        Counts and ``tau`` (default: paper preset).
    seed : int
        Seeds the azimuth phase of each step's grid and the subset of a truncated step.
    budget : int, optional
        Evaluations (default :func:`default_budget`).
    n_az, n_el, n_alt : int
        Grid cells per step (default 36 x 6 x 2 = 432 points: 10 deg x 13.3 deg x 2 km).
    random_phase : bool
        Rotate each step's azimuth grid by a uniformly random fraction of a cell (True), or
        use cell centres (False; then the seed only matters for a truncated step).
    batch_size : int
        Candidates per objective call.

    Returns
    -------
    BaselineResult
    """
    s = settings if settings is not None else OptimizerSettings.preset("paper")
    budget = _resolve_budget(budget, s)
    batch_size = _check_batch(batch_size)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    archive = EvaluationArchive(objective, s.count_max, budget)
    placed = np.zeros((0, 3))
    while len(placed) < s.count_max and archive.remaining:
        phase = float(rng.random()) if random_phase else 0.5
        grid, _, _ = cone_grid(region, n_az, n_el, n_alt, az_phase=phase)
        if len(grid) > archive.remaining:
            grid = grid[np.sort(rng.choice(len(grid), size=archive.remaining, replace=False))]
        k = len(placed)
        cand = np.empty((len(grid), k + 1, 3))
        cand[:, :k] = placed
        cand[:, k] = grid
        f1 = _evaluate_batched(archive, cand, np.ones(cand.shape[:2], dtype=bool), batch_size)
        best = int(np.argmin(f1))
        placed = cand[best]
        if k + 1 >= s.count_min and f1[best] <= s.threshold_m:
            break
    return archive.result("greedy_add_one", int(seed), s, time.perf_counter() - t0)


def exhaustive_single(
    objective: Objective,
    region: HapsRegion,
    n_az: int = 180,
    n_el: int = 80,
    n_alt: int = 4,
    *,
    refine_levels: int = 6,
    refine_top: int = 8,
    settings: OptimizerSettings | None = None,
    batch_size: int = DEFAULT_BATCH,
) -> BaselineResult:
    """Reference optimum for a single HAPS: exhaustive cone grid plus local refinement.

    Evaluates the cell-centred grid of :func:`cone_grid` (default 180 x 80 x 4 cells:
    2 deg x 1 deg x 1 km, 57,600 points), then ``refine_levels`` times splits each of the
    ``refine_top`` best cells of the previous level into its 8 half-size sub-cells and
    evaluates their centres (at most ``8 refine_top`` points per level). Refinement matters
    when the optimum sits against a discontinuity (the receivers' visibility cliff just above
    ``theta_min``, see the module notes): the uniform grid's error is about one elevation step
    times the slope, the refined one ``2^-refine_levels`` of that. Outside any budget.

    Parameters
    ----------
    objective : Objective
        Called with one slot, ``(C, 1, 3)``.
    region : HapsRegion
    n_az, n_el, n_alt : int
        Grid cells along azimuth, elevation and altitude.
    refine_levels : int
        Refinement levels (0: the plain grid).
    refine_top : int
        Cells refined per level.
    settings : OptimizerSettings, optional
        ``tau`` for the feasibility flag (default: paper preset); only count 1 is searched.
    batch_size : int
        Candidates per objective call.

    Returns
    -------
    BaselineResult
        ``method="exhaustive_single"``, ``seed=None``, ``best_count=1``.
    """
    s = settings if settings is not None else OptimizerSettings.preset("paper")
    batch_size = _check_batch(batch_size)
    if refine_levels < 0 or refine_top < 1:
        raise ValueError("refine_levels must be >= 0 and refine_top >= 1")
    t0 = time.perf_counter()
    archive = EvaluationArchive(objective, 1, None)
    points, angles, cell = cone_grid(region, n_az, n_el, n_alt)
    f1 = _evaluate_batched(archive, points[:, None], np.ones((len(points), 1), bool), batch_size)
    signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
    for _ in range(int(refine_levels)):
        top = angles[np.argsort(f1, kind="stable")[: int(refine_top)]]
        angles = (top[:, None, :] + 0.25 * signs[None] * cell).reshape(-1, 3)
        angles[:, 0] %= 360.0
        cell = cell / 2.0
        points = cone_point_enu_m(region, angles[:, 0], angles[:, 1], angles[:, 2])
        f1 = _evaluate_batched(
            archive, points[:, None], np.ones((len(points), 1), bool), batch_size
        )
    single = replace(s, count_min=1, count_max=1)
    return archive.result("exhaustive_single", None, single, time.perf_counter() - t0)


# =====================================================================================
# Comparison
# =====================================================================================
_BUDGETED: dict[str, Callable[..., BaselineResult]] = {
    "asdnsga2": asdnsga2,
    "pymoo_nsga2": pymoo_nsga2,
    "random_search": random_search,
    "greedy_add_one": greedy_add_one,
}


def _spread(values: Sequence[float]) -> tuple[float, float, float]:
    return float(statistics.median(values)), float(min(values)), float(max(values))


@dataclass
class ComparisonTable:
    """Runs of every method and seed plus the single-HAPS reference, with summaries.

    Attributes
    ----------
    runs : list of BaselineResult
        One per method and seed, in :data:`METHODS` order within each seed.
    reference : BaselineResult or None
        The single-HAPS exhaustive grid.
    budget : int
        Unique evaluations every budgeted run was given.
    seeds : tuple of int
    settings : OptimizerSettings
        Settings of the comparison (count range, ``tau``, population, ...).
    info : dict
        Context for the printed header (receivers, satellite-only CRLB, grid, ...).
    """

    runs: list[BaselineResult]
    reference: BaselineResult | None
    budget: int
    seeds: tuple[int, ...]
    settings: OptimizerSettings
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def methods(self) -> list[str]:
        """Methods present in :attr:`runs`, in table order."""
        present = {r.method for r in self.runs}
        return [m for m in METHODS if m in present] + sorted(present - set(METHODS))

    @property
    def counts(self) -> list[int]:
        """HAPS counts of the table, ``N_min .. N_max``."""
        return list(range(self.settings.count_min, self.settings.count_max + 1))

    def _gap_pct(self, run: BaselineResult) -> float | None:
        if self.reference is None or 1 not in run.lowest_f1_by_count:
            return None
        ref = self.reference.best_f1
        return 100.0 * (run.lowest_f1_by_count[1] / ref - 1.0) if ref > 0 else None

    def summary(self) -> list[dict[str, Any]]:
        """Per-method statistics over seeds (plus the reference), as dicts.

        Keys: ``method``, ``runs``, ``feasible_runs``, ``best_count_mode`` (mode of the
        feasible runs' elite count, ties to the smaller count; None when no run is feasible),
        ``best_count_min``, ``best_count_max``, ``evaluations_median``, ``elapsed_s_median``,
        ``elapsed_s_total``, ``lowest_f1_by_count`` (count -> (median, min, max, runs)) and
        ``count1_gap_pct`` ((median, min, max) of the count-1 best relative to the reference,
        or None).
        """
        out = []
        for method in self.methods:
            runs = [r for r in self.runs if r.method == method]
            out.append(self._summarise(method, runs))
        if self.reference is not None:
            out.append(self._summarise(self.reference.method, [self.reference]))
        return out

    def _summarise(self, method: str, runs: list[BaselineResult]) -> dict[str, Any]:
        feasible = [r.best_count for r in runs if r.best_feasible]
        mode = min(statistics.multimode(feasible)) if feasible else None
        per_count = {}
        for n in self.counts:
            vals = [r.lowest_f1_by_count[n] for r in runs if n in r.lowest_f1_by_count]
            if vals:
                per_count[n] = (*_spread(vals), len(vals))
        gaps = [g for r in runs if (g := self._gap_pct(r)) is not None]
        return {
            "method": method,
            "runs": len(runs),
            "feasible_runs": len(feasible),
            "best_count_mode": mode,
            "best_count_min": min(feasible) if feasible else None,
            "best_count_max": max(feasible) if feasible else None,
            "evaluations_median": float(statistics.median(r.evaluations for r in runs)),
            "elapsed_s_median": float(statistics.median(r.elapsed_s for r in runs)),
            "elapsed_s_total": float(sum(r.elapsed_s for r in runs)),
            "lowest_f1_by_count": per_count,
            "count1_gap_pct": _spread(gaps) if gaps and method != "exhaustive_single" else None,
        }

    # ------------------------------------------------------------------ CSV
    def to_csv(self, region: HapsRegion | None = None) -> str:
        """``compare.csv``: one row per method and seed, then the reference row.

        Parameters
        ----------
        region : HapsRegion, optional
            When given, the elite positions are written as ``lat lon alt`` triples.
        """
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        header = [
            "method",
            "seed",
            "budget",
            "evaluations",
            "elapsed_s",
            "best_count",
            "best_feasible",
            "best_mean_crlb_m",
            "count1_gap_to_grid_pct",
        ]
        header += [f"lowest_mean_crlb_m_count_{n}" for n in self.counts]
        header += ["best_haps_lla" if region is not None else "best_haps_enu_m"]
        writer.writerow(header)
        rows = list(self.runs) + ([self.reference] if self.reference is not None else [])
        for r in rows:
            gap = self._gap_pct(r) if r.method != "exhaustive_single" else None
            pos = region.to_lla(r.best_positions_enu_m) if region is not None else None
            pts = pos if pos is not None else r.best_positions_enu_m
            writer.writerow(
                [
                    r.method,
                    "" if r.seed is None else r.seed,
                    "" if r.budget is None else r.budget,
                    r.evaluations,
                    f"{r.elapsed_s:.3f}",
                    r.best_count,
                    int(r.best_feasible),
                    _fmt(r.best_f1),
                    "" if gap is None else f"{gap:.4f}",
                ]
                + [_fmt(r.lowest_f1_by_count.get(n)) for n in self.counts]
                + ["; ".join(" ".join(f"{v:.7f}" for v in p) for p in np.atleast_2d(pts))]
            )
        return buf.getvalue()

    def summary_csv(self) -> str:
        """``compare_summary.csv``: one row per method (and the reference)."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        header = [
            "method",
            "runs",
            "feasible_runs",
            "best_count_mode",
            "best_count_min",
            "best_count_max",
            "evaluations_median",
            "elapsed_s_median",
            "elapsed_s_total",
            "count1_gap_to_grid_pct_median",
            "count1_gap_to_grid_pct_min",
            "count1_gap_to_grid_pct_max",
        ]
        for n in self.counts:
            header += [
                f"lowest_mean_crlb_m_count_{n}_{stat}" for stat in ("median", "min", "max", "runs")
            ]
        writer.writerow(header)
        for row in self.summary():
            gap = row["count1_gap_pct"] or (None, None, None)
            line = [
                row["method"],
                row["runs"],
                row["feasible_runs"],
                _blank(row["best_count_mode"]),
                _blank(row["best_count_min"]),
                _blank(row["best_count_max"]),
                f"{row['evaluations_median']:g}",
                f"{row['elapsed_s_median']:.3f}",
                f"{row['elapsed_s_total']:.3f}",
            ] + [("" if g is None else f"{g:.4f}") for g in gap]
            for n in self.counts:
                stats = row["lowest_f1_by_count"].get(n)
                line += (
                    ["", "", "", 0]
                    if stats is None
                    else [_fmt(stats[0]), _fmt(stats[1]), _fmt(stats[2]), stats[3]]
                )
            writer.writerow(line)
        return buf.getvalue()

    # ------------------------------------------------------------------ text
    def format(self) -> str:
        """The readable table ``hapsplan compare`` prints."""
        s = self.settings
        info = self.info
        seeds = (
            f"{self.seeds[0]}-{self.seeds[-1]}"
            if list(self.seeds) == list(range(self.seeds[0], self.seeds[0] + len(self.seeds)))
            else ", ".join(map(str, self.seeds))
        )
        lines = [
            f"budget {self.budget} unique evaluations per run, seeds {seeds} "
            f"({len(self.seeds)} runs per method), tau {s.threshold_m:g} m, "
            f"counts {s.count_min}-{s.count_max}, N_pop {s.population}"
        ]
        if "receivers" in info:
            lines.append(
                f"scenario: {info['receivers']} receivers, satellite-only mean 3D CRLB "
                f"{info['satellite_only_m']:.3f} m; optimiser preset {info.get('preset', '?')}"
            )
        if self.reference is not None:
            grid = info.get("grid")
            lines.append(
                f"single-HAPS reference (exhaustive grid{' ' + grid if grid else ''}): "
                f"{self.reference.best_f1:.3f} m, {self.reference.evaluations} evaluations, "
                f"{self.reference.elapsed_s:.1f} s"
            )
        lines.append("")
        head = (
            f"{'method':<16}  {'feasible':<8}  {'best count: mode [range]':<24}  "
            f"{'evaluations':>11}  {'time/run':>8}  count-1 gap to grid: median [min, max]"
        )
        lines += [head, "-" * len(head)]
        summaries = self.summary()
        for row in summaries:
            if row["method"] == "exhaustive_single":
                continue
            mode = row["best_count_mode"]
            count = (
                "none feasible"
                if mode is None
                else f"{mode} [{row['best_count_min']}-{row['best_count_max']}]"
            )
            gap = row["count1_gap_pct"]
            gap_text = "" if gap is None else f"{gap[0]:+.2f} % [{gap[1]:+.2f}, {gap[2]:+.2f}]"
            feasible = f"{row['feasible_runs']}/{row['runs']}"
            lines.append(
                f"{DISPLAY_NAMES.get(row['method'], row['method']):<16}  {feasible:<8}  "
                f"{count:<24}  {row['evaluations_median']:>11g}  "
                f"{row['elapsed_s_median']:>6.1f} s  {gap_text}"
            )
        lines.append("")
        lines.append("lowest mean 3D CRLB [m] by HAPS count: median [min, max] over seeds")
        names = [DISPLAY_NAMES.get(r["method"], r["method"]) for r in summaries]
        grid_cells = []
        for n in self.counts:
            cells = []
            for row in summaries:
                stats = row["lowest_f1_by_count"].get(n)
                if stats is None:
                    cells.append("-")
                elif row["runs"] == 1:
                    cells.append(f"{stats[0]:.3f}")
                else:
                    cells.append(f"{stats[0]:.3f} [{stats[1]:.3f}, {stats[2]:.3f}]")
            grid_cells.append(cells)
        widths = [max(len(names[k]), *(len(c[k]) for c in grid_cells)) for k in range(len(names))]
        lines.append(
            f"{'count':>5}  " + "  ".join(f"{n:<{w}}" for n, w in zip(names, widths, strict=True))
        )
        for n, cells in zip(self.counts, grid_cells, strict=True):
            lines.append(
                f"{n:>5}  " + "  ".join(f"{c:<{w}}" for c, w in zip(cells, widths, strict=True))
            )
        return "\n".join(line.rstrip() for line in lines) + "\n"


def _fmt(value: float | None) -> str:
    if value is None:
        return ""
    return f"{value:.6f}" if np.isfinite(value) else "inf"


def _blank(value: Any) -> Any:
    return "" if value is None else value


def compare(
    scenario: Scenario,
    settings: OptimizerSettings,
    seeds: Sequence[int],
    budget: int | None = None,
    *,
    methods: Sequence[str] = METHODS,
    grid: tuple[int, int, int] = (180, 80, 4),
    refine_levels: int = 6,
    refine_top: int = 8,
    reference: bool = True,
    log: Callable[[str], None] | None = None,
) -> ComparisonTable:
    """Run the ASDNSGA-II and the budgeted baselines over seeds with equal budgets.

    Every method gets the same budget of unique evaluations on ``scenario.mean_crlb_m`` and
    the same settings (count range, ``tau``, population and operator parameters where a
    method has them). The budget is rounded down to a multiple of ``N_pop`` (what the
    generational ASDNSGA-II can spend exactly) so that all budgets are equal. The single-HAPS
    exhaustive grid runs once, outside the budget.

    Parameters
    ----------
    scenario : Scenario
    settings : OptimizerSettings
        The ASDNSGA-II's settings (its preset); also the others' count range, ``tau``,
        population and operator parameters.
    seeds : sequence of int
        Independent seeds; each method runs once per seed.
    budget : int, optional
        Unique evaluations per run (default :func:`default_budget` of ``settings``).
    methods : sequence of str
        Subset of :data:`METHODS`.
    grid : (int, int, int)
        Cells ``(n_az, n_el, n_alt)`` of the exhaustive grid.
    refine_levels, refine_top : int
        Refinement of the exhaustive grid (:func:`exhaustive_single`).
    reference : bool
        Run the single-HAPS exhaustive grid (False: no reference, no count-1 gaps).
    log : callable, optional
        Receives one progress line per run.

    Returns
    -------
    ComparisonTable
    """
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("compare needs at least one seed")
    unknown = [m for m in methods if m not in _BUDGETED]
    if unknown:
        raise ValueError(f"unknown methods {unknown}; choose from {list(_BUDGETED)}")
    requested = _resolve_budget(budget, settings)
    pop = settings.population
    if requested < pop:
        raise ValueError(f"the budget ({requested}) must be at least one population ({pop})")
    effective = pop * (requested // pop)
    say = log if log is not None else (lambda _msg: None)
    if effective != requested:
        say(
            f"budget {requested} rounded down to {effective}, a multiple of N_pop = {pop}, "
            "so that every method gets the same number of evaluations"
        )
    satellite_only = float(np.mean(scenario.satellite_only_crlb_m))  # warms the link cache
    objective = scenario.mean_crlb_m
    region = scenario.region
    runs: list[BaselineResult] = []
    total = len(seeds) * len(methods)
    for i, seed in enumerate(seeds):
        for j, method in enumerate(methods):
            res = _BUDGETED[method](objective, region, settings, seed, effective)
            runs.append(res)
            say(
                f"[{i * len(methods) + j + 1}/{total}] {method} seed {seed}: "
                f"{res.best_count} HAPS, mean 3D CRLB {res.best_f1:.3f} m"
                f"{'' if res.best_feasible else ' (infeasible)'}, "
                f"{res.evaluations} evaluations, {res.elapsed_s:.1f} s"
            )
    ref = None
    if reference:
        ref = exhaustive_single(
            objective,
            region,
            *grid,
            refine_levels=refine_levels,
            refine_top=refine_top,
            settings=settings,
        )
        say(
            f"exhaustive single-HAPS grid: mean 3D CRLB {ref.best_f1:.3f} m, "
            f"{ref.evaluations} evaluations, {ref.elapsed_s:.1f} s"
        )
    n_az, n_el, n_alt = grid
    cell = cone_grid_cell(region, n_az, n_el, n_alt)
    return ComparisonTable(
        runs=runs,
        reference=ref,
        budget=effective,
        seeds=seeds,
        settings=settings,
        info={
            "receivers": scenario.n_receivers,
            "satellite_only_m": satellite_only,
            "grid": (
                f"{n_az} az x {n_el} el x {n_alt} alt cells of {cell[0]:g} deg x "
                f"{cell[1]:g} deg x {cell[2] / 1000:g} km, {refine_levels} refinement levels "
                f"of the best {refine_top}"
            ),
        },
    )


def compare_command(
    config: RunConfig,
    seeds: int = 5,
    budget: int | None = None,
    out: str | Path | None = None,
) -> int:
    """The ``hapsplan compare`` sub-command.

    Builds the scenario and optimiser settings of ``config``, runs :func:`compare` over the
    seeds ``config.optimizer.seed, ..., config.optimizer.seed + seeds - 1``, prints the table
    and writes ``compare.csv`` (one row per method and seed, plus the reference) and
    ``compare_summary.csv`` (one row per method) atomically into ``out``. Progress lines go
    to stderr.

    Parameters
    ----------
    config : RunConfig
    seeds : int
        Independent seeds per method (at least 1).
    budget : int, optional
        Unique evaluations per run (default ``N_pop + N_g N_pop`` of the configuration).
    out : path, optional
        Output folder (default ``runs/compare-<UTC timestamp>``).

    Returns
    -------
    int
        Exit status 0.
    """
    from hapsplan.runner import atomic_write_text, optimizer_settings
    from hapsplan.scenario import Scenario

    if int(seeds) < 1:
        raise ValueError(f"--seeds must be at least 1, got {seeds}")
    if budget is not None and int(budget) < 1:
        raise ValueError(f"--budget must be at least 1, got {budget}")
    out_dir = Path(
        out
        if out is not None
        else Path("runs") / f"compare-{datetime.now(UTC).strftime('%Y%m%dT%H%M%SZ')}"
    )

    def log(msg: str) -> None:
        print(f"compare: {msg}", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    scenario = Scenario.from_config(config)
    settings = optimizer_settings(config)
    first = config.optimizer.seed
    log(
        f"scenario built in {time.perf_counter() - t0:.1f} s "
        f"({scenario.n_receivers} receivers); running {len(METHODS)} methods x {seeds} seeds"
    )
    table = compare(scenario, settings, range(first, first + int(seeds)), budget, log=log)
    table.info["preset"] = config.optimizer.preset
    elapsed = time.perf_counter() - t0
    atomic_write_text(out_dir / COMPARE_CSV, table.to_csv(scenario.region))
    atomic_write_text(out_dir / SUMMARY_CSV, table.summary_csv())
    sys.stdout.write(table.format())
    print(f"total wall time {elapsed:.1f} s; wrote {COMPARE_CSV} and {SUMMARY_CSV} to {out_dir}")
    return 0
