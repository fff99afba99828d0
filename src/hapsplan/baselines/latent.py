"""The fixed-length latent-slot encoding and its pymoo adapters (sampling, repair, problem)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pymoo.core.problem import Problem
from pymoo.core.repair import Repair
from pymoo.core.sampling import Sampling

from hapsplan.baselines.archive import EvaluationArchive
from hapsplan.optimize import OptimizerSettings, round_count
from hapsplan.region import HapsRegion

#: Finite stand-in for an infinite CRLB in pymoo's objective matrix (its crowding distance
#: subtracts objective values; the archive keeps ``inf``).
_PYMOO_INF_STANDIN = 1e300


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
    """pymoo sampling mirroring the ASDNSGA-II's initialisation (``docs/search.md`` Sec. 6).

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
