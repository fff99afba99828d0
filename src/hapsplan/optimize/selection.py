"""Sorting, crowding and selection of the modified ASDNSGA-II (pure functions).

Fast non-dominated sorting, ANND decision-space crowding, Yue's objective-space crowding and
the special crowding distance, IBTS, the heuristic crossover-type assignment, environmental
selection, duplicate detection and the elite rule of paper eqs. (1)-(2) (paper Sec. III-B to
III-D; ``docs/search.md`` Sec. 3-5).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan.optimize.settings import OptimizerSettings


def nan_to_inf(f: ArrayLike) -> NDArray[np.float64]:
    arr = np.array(f, dtype=float)
    arr[np.isnan(arr)] = np.inf
    return arr


def fast_non_dominated_sort(objectives: ArrayLike) -> NDArray[np.int64]:
    """Pareto ranks of a population under minimisation (docs/search.md Sec. 3.1).

    Deb et al. 2002, fast non-dominated sorting.

    ``a`` dominates ``b`` iff ``a <= b`` in every objective and ``a < b`` in at least one;
    equal vectors are mutually non-dominated. NaN is treated as ``+inf``.

    Parameters
    ----------
    objectives : (P, M) float
        Objective vectors, here ``(f1, N)``.

    Returns
    -------
    (P,) int
        1-based front index (1 = non-dominated), as used by the paper's "SBX only when r = 1".
    """
    f = nan_to_inf(objectives)
    if f.ndim != 2:
        raise ValueError("objectives must be (P, M)")
    n = f.shape[0]
    # One (P, P) comparison per objective (the same booleans as np.all / np.any over a
    # length-M axis, without numpy's slow short reductions).
    le = np.ones((n, n), dtype=bool)
    lt = np.zeros((n, n), dtype=bool)
    for k in range(f.shape[1]):
        col = f[:, k]
        le &= col[:, None] <= col[None, :]
        lt |= col[:, None] < col[None, :]
    dominates = le & lt
    n_dominators = dominates.sum(axis=0)
    ranks = np.zeros(n, dtype=np.int64)
    current = np.flatnonzero(n_dominators == 0)
    rank = 1
    while current.size:
        ranks[current] = rank
        n_dominators = n_dominators - dominates[current].sum(axis=0)
        n_dominators[ranks > 0] = -1
        current = np.flatnonzero(n_dominators == 0)
        rank += 1
    return ranks


#: Fronts with more active HAPS than this have their repeated points collapsed before the
#: pairwise distances of :func:`annd_matrix` (bounds its memory; below, sorting costs more).
_ANND_UNIQUE_MIN = 512
#: :func:`population_crowding` computes the ANND of consecutive fronts with at most this many
#: active HAPS together in one call (a call costs more than the pairs across fronts it adds).
_ANND_BATCH_POINTS = 128


def annd_matrix(
    positions_norm: ArrayLike, counts: ArrayLike, aggregation: str = "mean"
) -> NDArray[np.float64]:
    """Pairwise ANND distances between individuals (docs/search.md Sec. 3.3, paper Sec. III-B).

    ``ANND(A -> B)`` aggregates, over the HAPS of ``A``, the distance to the nearest HAPS of
    ``B`` (one-sided Chamfer distance): mean (recommended) or sum. The distance of a pair is
    ``ANND(smaller -> larger)`` when the counts differ and the average of both directions when
    they are equal.

    Parameters
    ----------
    positions_norm : (m, N_max, 3) float
        Positions (box-normalised for the recommended setting).
    counts : (m,) int
        Counts (the first ``count`` slots are used).
    aggregation : {"mean", "sum"}

    Returns
    -------
    (m, m) float
        Symmetric distance matrix with zero diagonal.
    """
    z = np.asarray(positions_norm, dtype=float)
    c = np.asarray(counts, dtype=np.int64)
    m, n_max = z.shape[0], z.shape[1]
    active = np.arange(n_max)[None, :] < c[:, None]
    # Fronts are often full of exact clones (same count, same HAPS in the same slots): a
    # clone's row and column are its original's, and clones are 0 apart (each HAPS is its
    # own nearest), as on the diagonal. So the matrix of the distinct individuals, expanded,
    # holds the same floats at a fraction of the work.
    # (a clone shares its first HAPS' east coordinate: only then look for clones at all)
    if m > 2 and len(set(z[:, 0, 0].tolist())) < m:
        key = np.concatenate(
            [c[:, None].astype(float), np.where(active[..., None], z, 0.0).reshape(m, -1)], axis=1
        )
        if np.isfinite(key).all():  # a NaN position is no clone of anything
            rows = np.ascontiguousarray(key).view(np.dtype((np.void, key.shape[1] * 8)))
            _, first, inverse = np.unique(rows.reshape(-1), return_index=True, return_inverse=True)
            if first.size < m:
                distinct = _annd_distinct(z[first], c[first], active[first], aggregation)
                inverse = inverse.reshape(-1)
                return distinct[inverse[:, None], inverse[None, :]]
    return _annd_distinct(z, c, active, aggregation)


def _annd_distinct(
    z: NDArray[np.float64], c: NDArray[np.int64], active: NDArray[np.bool_], aggregation: str
) -> NDArray[np.float64]:
    """:func:`annd_matrix` of ``(m, N_max, 3)`` positions, counts and active slots."""
    m, n_max = z.shape[0], z.shape[1]
    # Distances between the active HAPS only (distinct ones when a front is full of clones),
    # then gathered per individual: the same subtractions and norms as over all (m, m, N, N)
    # slot pairs, so the result is bit-identical, at a fraction of the work and memory.
    points = z[active].reshape(-1, 3)
    if len(points) > _ANND_UNIQUE_MIN:  # many clones: collapse repeated points first
        points, slot = np.unique(points, axis=0, return_inverse=True)
    else:
        slot = np.arange(len(points))
    n_pts = len(points)
    # Coordinate by coordinate (contiguous (n, n) differences, not a slow length-3 inner axis),
    # in place in two buffers (large temporaries cost more than the arithmetic): the same
    # operations in the same order as sqrt((dx * dx + dy * dy) + dz * dz), so the same floats
    # as np.linalg.norm(diff, axis=-1).
    px, py, pz = (np.ascontiguousarray(points[:, k]) for k in range(3))
    sq = np.subtract.outer(px, px)
    sq *= sq
    term = np.subtract.outer(py, py)
    term *= term
    sq += term
    np.subtract.outer(pz, pz, out=term)
    term *= term
    sq += term
    np.sqrt(sq, out=sq)
    dist = np.empty((n_pts + 1, n_pts + 1))  # row/column n_pts: an unused slot
    dist[n_pts], dist[:, n_pts] = np.inf, np.inf
    dist[:n_pts, :n_pts] = sq
    slots = np.full((m, n_max), n_pts)
    slots[active] = slot.reshape(-1)
    to_nearest = dist[:, slots].min(axis=2)  # [point, j]: point to the nearest HAPS of j
    nearest = np.ascontiguousarray(to_nearest[slots].transpose(0, 2, 1))  # [i, j, k]
    nearest = np.where(active[:, None, :], nearest, 0.0)
    total = nearest.sum(axis=2)
    if aggregation not in ("mean", "sum"):
        raise ValueError(f"unknown aggregation {aggregation!r}")
    directed = total / c[:, None] if aggregation == "mean" else total
    ci, cj = c[:, None], c[None, :]
    d = np.where(ci < cj, directed, np.where(ci > cj, directed.T, 0.5 * (directed + directed.T)))
    np.fill_diagonal(d, 0.0)
    return d


def decision_crowding(distances: ArrayLike, rule: str = "two_nearest") -> NDArray[np.float64]:
    """Decision-space crowding of the members of one front from their ANND matrix.

    docs/search.md Sec. 3.3: with ``d_(1) <= d_(2)`` the distances to the nearest and
    second-nearest other members and ``D_max`` the largest pairwise distance of the front:
    one member -> 1; ``D_max = 0`` -> 0 for all; two members -> ``2 d_(1) / D_max`` (Yue's
    boundary rule); otherwise ``(d_(1) + d_(2)) / D_max``. With ``rule="nearest"``:
    ``d_(1) / D_max`` (one member -> 1).

    Parameters
    ----------
    distances : (m, m) float
        Symmetric pairwise distances (:func:`annd_matrix`).
    rule : {"two_nearest", "nearest"}

    Returns
    -------
    (m,) float
    """
    d = np.asarray(distances, dtype=float)
    m = d.shape[0]
    if m == 1:
        return np.ones(1)
    off = d[~np.eye(m, dtype=bool)].reshape(m, m - 1)
    d_max = off.max()
    if d_max <= 0.0:
        return np.zeros(m)
    nearest = np.sort(off, axis=1)
    if rule == "nearest":
        return nearest[:, 0] / d_max
    if rule != "two_nearest":
        raise ValueError(f"unknown rule {rule!r}")
    if m == 2:
        return 2.0 * nearest[:, 0] / d_max
    return (nearest[:, 0] + nearest[:, 1]) / d_max


def objective_crowding(
    objectives: ArrayLike,
    rng: np.random.Generator | None = None,
    aggregation: str = "mean",
) -> NDArray[np.float64]:
    """Yue's objective-space crowding of the members of one front (docs/search.md Sec. 3.2).

    Per objective, sorted ascending: interior members get ``(f_next - f_prev) / range``, the
    minimum gets 1 and the maximum 0 (minimisation; Yue's replacement for Omni-optimizer's
    infinity); a single member gets 1 and a zero-range objective gives 1 to every member
    (docs/search.md Sec. 3.2). Contributions are averaged (Yue's code) or summed (paper
    figure). Ties are ordered at random (``rng``; stable sort after a shuffle).
    ``+inf`` values are replaced by ``max_finite + max(range_finite, 1)`` so that they rank
    last without producing NaN.

    Parameters
    ----------
    objectives : (m, M) float
        Objective vectors of the front.
    rng : numpy.random.Generator, optional
        Tie shuffling; None keeps the input order for ties.
    aggregation : {"mean", "sum"}

    Returns
    -------
    (m,) float
    """
    f = nan_to_inf(objectives)
    m, n_obj = f.shape
    if aggregation not in ("mean", "sum"):
        raise ValueError(f"unknown aggregation {aggregation!r}")
    total = np.zeros(m)
    perm = rng.permutation(m) if rng is not None else np.arange(m)
    for k in range(n_obj):
        v = f[:, k].copy()
        finite = np.isfinite(v)
        if not finite.all():
            if finite.any():
                lo, hi = v[finite].min(), v[finite].max()
                v[~finite] = hi + max(hi - lo, 1.0)
            else:
                v[:] = 0.0
        contrib = np.ones(m)
        if m > 1:
            order = perm[np.argsort(v[perm], kind="stable")]
            span = v[order[-1]] - v[order[0]]
            if span > 0.0:
                contrib = np.empty(m)
                contrib[order[1:-1]] = (v[order[2:]] - v[order[:-2]]) / span
                contrib[order[0]] = 1.0
                contrib[order[-1]] = 0.0
        total += contrib
    return total / n_obj if aggregation == "mean" else total


def special_crowding_distance(d_dec: ArrayLike, d_obj: ArrayLike) -> NDArray[np.float64]:
    """Special crowding distance of one front (Yue et al. eqs. 6-7; docs/search.md Sec. 3.4).

    ``SCD_i = max(d_dec_i, d_obj_i)`` if ``d_dec_i > mean(d_dec)`` or ``d_obj_i > mean(d_obj)``
    (strict), else ``min(d_dec_i, d_obj_i)``; the means are over the front.
    """
    dx = np.asarray(d_dec, dtype=float)
    df = np.asarray(d_obj, dtype=float)
    above = (dx > dx.mean()) | (df > df.mean())
    return np.where(above, np.maximum(dx, df), np.minimum(dx, df))


def _front_crowding(
    positions_dist: NDArray[np.float64],
    counts: NDArray[np.int64],
    f1: NDArray[np.float64],
    settings: OptimizerSettings,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    d_mat = annd_matrix(positions_dist, counts, settings.annd_aggregation)
    d_dec = decision_crowding(d_mat, settings.d_dec_rule)
    f = np.column_stack([f1, counts.astype(float)])
    d_obj = objective_crowding(f, rng, settings.cd_aggregation)
    return d_dec, d_obj, special_crowding_distance(d_dec, d_obj)


def population_crowding(
    ranks: ArrayLike,
    positions_dist: ArrayLike,
    counts: ArrayLike,
    f1: ArrayLike,
    settings: OptimizerSettings,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``d_dec``, ``d_obj`` and SCD of every individual, computed front by front (Alg. 1).

    Parameters
    ----------
    ranks : (P,) int
        Front indices (:func:`fast_non_dominated_sort`).
    positions_dist : (P, N_max, 3) float
        Positions in the coordinates used for distances (box-normalised by default).
    counts : (P,) int
    f1 : (P,) float
    settings : OptimizerSettings
        ``annd_aggregation``, ``d_dec_rule``, ``cd_aggregation``.
    rng : numpy.random.Generator
        Tie shuffling in the objective-space sorts.

    Returns
    -------
    d_dec, d_obj, scd : (P,) float
    """
    r = np.asarray(ranks, dtype=np.int64)
    z = np.asarray(positions_dist, dtype=float)
    c = np.asarray(counts, dtype=np.int64)
    f = nan_to_inf(f1)
    if settings.cd_aggregation not in ("mean", "sum"):
        raise ValueError(f"unknown aggregation {settings.cd_aggregation!r}")
    # What _front_crowding computes front by front, with the objective-space crowding and the
    # SCD of all fronts at once: members front by front (by index within a front), the same
    # random draws in the same order (one tie shuffle per front) and the same floats.
    n = len(r)
    if n == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    order = np.argsort(r, kind="stable")
    r_s, z_s, c_s, f_s = r[order], z[order], c[order], f[order]
    starts = np.flatnonzero(np.concatenate([[True], r_s[1:] != r_s[:-1]]))
    ends = np.append(starts[1:], n)
    sizes = ends - starts
    label = np.repeat(np.arange(len(starts)), sizes)
    d_dec_s = np.empty(n)
    perms = []
    # ANND of consecutive small fronts in one call (a pair's distance does not depend on the
    # others of the call), each front's block cut out of it
    points = np.cumsum(np.concatenate([[0], c_s]))
    batch_start, d_mat = 0, np.zeros((0, 0))
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        if b > batch_start + len(d_mat):
            batch_end = b
            while batch_end < n:
                after = int(ends[np.searchsorted(ends, batch_end, side="right")])
                if points[after] - points[a] > _ANND_BATCH_POINTS:
                    break
                batch_end = after
            batch_start = a
            d_mat = annd_matrix(z_s[a:batch_end], c_s[a:batch_end], settings.annd_aggregation)
        block = d_mat[a - batch_start : b - batch_start, a - batch_start : b - batch_start]
        d_dec_s[a:b] = decision_crowding(block, settings.d_dec_rule)
        perms.append(rng.permutation(b - a))  # objective_crowding's tie shuffle
    offset = np.repeat(starts, sizes)
    place = np.empty(n, dtype=np.int64)  # each member's place in its front's shuffle
    place[np.concatenate(perms) + offset] = np.arange(n) - offset
    d_obj_s = _objective_crowding_fronts(
        np.column_stack([f_s, c_s.astype(float)]), label, starts, ends, place, settings
    )
    # SCD with each front's own means (np.mean of the front, as special_crowding_distance)
    mean_dec = np.array([d_dec_s[a:b].mean() for a, b in zip(starts, ends, strict=True)])
    mean_obj = np.array([d_obj_s[a:b].mean() for a, b in zip(starts, ends, strict=True)])
    above = (d_dec_s > mean_dec[label]) | (d_obj_s > mean_obj[label])
    scd_s = np.where(above, np.maximum(d_dec_s, d_obj_s), np.minimum(d_dec_s, d_obj_s))
    d_dec, d_obj, scd = np.zeros(n), np.zeros(n), np.zeros(n)
    d_dec[order], d_obj[order], scd[order] = d_dec_s, d_obj_s, scd_s
    return d_dec, d_obj, scd


def _objective_crowding_fronts(
    objectives: NDArray[np.float64],
    label: NDArray[np.int64],
    starts: NDArray[np.int64],
    ends: NDArray[np.int64],
    place: NDArray[np.int64],
    settings: OptimizerSettings,
) -> NDArray[np.float64]:
    """:func:`objective_crowding` of every front at once, members sorted front by front.

    ``label`` is each member's front, ``starts``/``ends`` the fronts' slices and ``place``
    each member's position in its front's tie shuffle (``rng.permutation`` there).
    """
    f = nan_to_inf(objectives)
    n, n_obj = f.shape
    n_fronts = len(starts)
    first, last = starts[label], ends[label] - 1
    t = np.arange(n)
    total = np.zeros(n)
    for k in range(n_obj):
        v = f[:, k].copy()
        finite = np.isfinite(v)
        if not finite.all():
            lo, hi = np.full(n_fronts, np.inf), np.full(n_fronts, -np.inf)
            np.minimum.at(lo, label[finite], v[finite])
            np.maximum.at(hi, label[finite], v[finite])
            with np.errstate(invalid="ignore"):  # fronts without a finite value: 0
                fill = np.where(np.isfinite(lo), hi + np.maximum(hi - lo, 1.0), 0.0)
            v[~finite] = fill[label[~finite]]
        # within a front: ascending, ties in shuffle order (the stable sort of the shuffle)
        srt = np.lexsort((place, v, label))
        vs = v[srt]
        span = vs[ends - 1] - vs[starts]
        spread = (ends - starts > 1) & (span > 0.0)
        contrib_s = np.ones(n)
        inner = spread[label] & (t > first) & (t < last)
        ti = t[inner]
        contrib_s[inner] = (vs[ti + 1] - vs[ti - 1]) / span[label[inner]]
        contrib_s[starts[spread]] = 1.0
        contrib_s[ends[spread] - 1] = 0.0
        contrib = np.empty(n)
        contrib[srt] = contrib_s
        total += contrib
    return total / n_obj if settings.cd_aggregation == "mean" else total


def ibts(ranks: ArrayLike, scd: ArrayLike, n: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """Improved binary tournament selection (paper Sec. III; docs/search.md Sec. 4.1).

    Each of the ``n`` mating slots draws two distinct individuals uniformly at random; the
    lower rank wins, equal ranks go to the larger SCD, equal SCD to a fair coin.

    Returns
    -------
    (n,) int
        Indices of the selected parents.
    """
    r = np.asarray(ranks)
    s = np.asarray(scd, dtype=float)
    p = len(r)
    if p < 2:
        return np.zeros(n, dtype=np.int64)
    a = rng.integers(0, p, size=n)
    b = (a + rng.integers(1, p, size=n)) % p
    coin = rng.random(n) < 0.5
    a_wins = (r[a] < r[b]) | ((r[a] == r[b]) & ((s[a] > s[b]) | ((s[a] == s[b]) & coin)))
    return np.where(a_wins, a, b).astype(np.int64)


def crossover_assignment(
    ranks: ArrayLike,
    d_dec: ArrayLike,
    d_obj: ArrayLike,
    d_dec_threshold: float = 0.5,
    d_obj_threshold: float = 0.5,
) -> NDArray[np.bool_]:
    """Heuristic crossover type per individual (paper Sec. III-C; docs/search.md Sec. 4.2).

    SBX iff ``r = 1`` and ``d_dec > d_dec_threshold`` and ``d_obj > d_obj_threshold``
    (strict), otherwise BLX-alpha.

    Returns
    -------
    (P,) bool
        True where SBX is assigned.
    """
    r = np.asarray(ranks)
    return (
        (r == 1)
        & (np.asarray(d_dec, dtype=float) > d_dec_threshold)
        & (np.asarray(d_obj, dtype=float) > d_obj_threshold)
    )


def elite_index(f1: ArrayLike, counts: ArrayLike, threshold_m: float) -> tuple[int, bool]:
    """Best individual by the lexicographic rule of paper eqs. (1)-(2) (docs/search.md Sec. 5.1).

    Among the individuals with ``f1 <= threshold_m``, take those with the fewest HAPS and of
    them the lowest ``f1`` (ties: lowest index). If none meets the threshold (the fallback of
    docs/search.md Sec. 5.1): the lowest ``f1`` overall (the smallest violation), ties to fewer
    HAPS, then lowest index; flagged infeasible.

    Parameters
    ----------
    f1 : (P,) float
        Average 3D CRLB [m] (NaN treated as ``+inf``).
    counts : (P,) int
        HAPS counts.
    threshold_m : float
        ``tau`` [m].

    Returns
    -------
    index : int
    feasible : bool
        Whether the elite meets the threshold.
    """
    f = nan_to_inf(f1).reshape(-1)
    c = np.asarray(counts, dtype=np.int64).reshape(-1)
    if f.size == 0:
        raise ValueError("empty population")
    feasible = f <= threshold_m
    if feasible.any():
        n_star = c[feasible].min()
        cand = np.flatnonzero(feasible & (c == n_star))
        return int(cand[np.argmin(f[cand])]), True
    order = np.lexsort((np.arange(f.size), c, f))
    return int(order[0]), False


def environmental_selection(
    f1: ArrayLike,
    counts: ArrayLike,
    positions_dist: ArrayLike,
    n_survive: int,
    settings: OptimizerSettings,
    rng: np.random.Generator,
) -> tuple[NDArray[np.int64], bool]:
    """Survivors of the merged parents and offspring (paper Sec. III-D; docs/search.md Sec. 5.2).

    Whole fronts of the fast non-dominated sort on ``(f1, N)`` are copied while they fit; the
    remainder of the last partial front is filled by descending SCD computed on that front
    (ties at random). With ``settings.keep_elite`` the elite of the pool
    (:func:`elite_index`) is guaranteed to survive (see :class:`OptimizerSettings`).

    Parameters
    ----------
    f1 : (Q,) float
    counts : (Q,) int
    positions_dist : (Q, N_max, 3) float
        Positions in distance coordinates.
    n_survive : int
    settings : OptimizerSettings
    rng : numpy.random.Generator

    Returns
    -------
    indices : (n_survive,) int
        Survivors, in front order.
    elite_rescued : bool
        Whether the elite guard had to intervene.
    """
    selected, rescued, _ = survivors_and_fronts(
        f1, counts, positions_dist, n_survive, settings, rng
    )
    return selected, rescued


def survivors_and_fronts(
    f1: ArrayLike,
    counts: ArrayLike,
    positions_dist: ArrayLike,
    n_survive: int,
    settings: OptimizerSettings,
    rng: np.random.Generator,
) -> tuple[NDArray[np.int64], bool, NDArray[np.int64]]:
    """:func:`environmental_selection`, and the survivors' front indices among themselves
    (the engine keeps them for its next step).

    The survivors are whole fronts ``1 .. k-1`` of the pool and part of front ``k`` (or, when
    the elite is rescued, part of front 1, where the elite lies): every dominator of a
    survivor lies in an earlier, whole front, so a survivor's front among the survivors is
    its front in the pool, and the next generation need not sort them again.
    """
    f = nan_to_inf(f1)
    c = np.asarray(counts, dtype=np.int64)
    z = np.asarray(positions_dist, dtype=float)
    ranks = fast_non_dominated_sort(np.column_stack([f, c.astype(float)]))
    # Whole fronts while they fit (front by front, by index within a front), then part of the
    # next front by SCD, as a loop over the fronts would take them.
    by_front = np.argsort(ranks, kind="stable")
    ends = np.cumsum(np.bincount(ranks)[1:])  # fronts are numbered 1, 2, ... without gaps
    whole = int(np.searchsorted(ends, n_survive, side="right"))  # fronts that fit entirely
    n_chosen = int(ends[whole - 1]) if whole else 0
    chosen = [by_front[:n_chosen]]
    partial: NDArray[np.int64] | None = None
    if whole < len(ends) and (whole == 0 or n_chosen < n_survive):
        front = by_front[n_chosen : int(ends[whole])]
        _, _, scd = _front_crowding(z[front], c[front], f[front], settings, rng)
        perm = rng.permutation(front.size)
        order = perm[np.argsort(-scd[perm], kind="stable")]
        partial = front[order[: n_survive - n_chosen]]
        chosen.append(partial)
    selected = np.concatenate(chosen).astype(np.int64)
    rescued = False
    if settings.keep_elite and partial is not None and partial.size:
        e, _ = elite_index(f, c, settings.threshold_m)
        same = (c[selected] == c[e]) & (f[selected] == f[e])
        if not same.any():
            selected[-1] = e
            rescued = True
    return selected, rescued, ranks[selected]


def _canonical(counts: NDArray[np.int64], pos_norm: NDArray[np.float64]) -> NDArray[np.float64]:
    """Positions with each individual's active HAPS sorted lexicographically (unused: zero)."""
    n_max = pos_norm.shape[1]
    active = np.arange(n_max)[None, :] < counts[:, None]
    keys = np.where(active[..., None], pos_norm, np.inf)
    order = np.lexsort((keys[..., 2], keys[..., 1], keys[..., 0]), axis=-1)
    out = np.take_along_axis(np.where(active[..., None], pos_norm, 0.0), order[..., None], axis=1)
    return out.reshape(len(counts), 3 * n_max)


def duplicate_mask(
    counts_new: ArrayLike,
    pos_new_norm: ArrayLike,
    counts_ref: ArrayLike,
    pos_ref_norm: ArrayLike,
    tol: float = 1e-9,
) -> NDArray[np.bool_]:
    """Which new individuals duplicate a reference one or an earlier one.

    See docs/search.md Sec. 5.3.

    Two individuals are duplicates when their counts are equal and their HAPS *sets* coincide
    (order-independent) to within ``tol`` per coordinate.

    Returns
    -------
    (C,) bool
    """
    cn = np.asarray(counts_new, dtype=np.int64)
    cr = np.asarray(counts_ref, dtype=np.int64)
    kn = _canonical(cn, np.asarray(pos_new_norm, dtype=float))
    kr = _canonical(cr, np.asarray(pos_ref_norm, dtype=float))
    vs_ref = (cn[:, None] == cr[None, :]) & (
        np.max(np.abs(kn[:, None, :] - kr[None, :, :]), axis=2, initial=0.0) <= tol
    )
    vs_new = (cn[:, None] == cn[None, :]) & (
        np.max(np.abs(kn[:, None, :] - kn[None, :, :]), axis=2, initial=0.0) <= tol
    )
    earlier = np.tril(np.ones((len(cn), len(cn)), dtype=bool), k=-1)
    return vs_ref.any(axis=1) | (vs_new & earlier).any(axis=1)
