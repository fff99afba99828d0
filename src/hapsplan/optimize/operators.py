"""Variation operators of the modified ASDNSGA-II (pure functions, explicit generator).

SBX, BLX-alpha and bounded polynomial mutation on gene arrays, the count gene, the Hungarian
alignment of two parents' HAPS and the assembly of children whose count differs from their
parents' (paper Sec. III-A; ``docs/search.md`` Sec. 1-2). Projection onto the feasible set
is :meth:`hapsplan.region.HapsRegion.project`, applied by the engine after each operator.
"""

from __future__ import annotations

import functools
import importlib.machinery
import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan.optimize.settings import OptimizerSettings


@functools.cache
def _linear_sum_assignment() -> Callable:
    """:func:`scipy.optimize.linear_sum_assignment`, loaded on first use.

    The function is the one of SciPy's compiled module ``scipy.optimize._lsap`` (the public
    name is that very function). Importing ``scipy.optimize`` runs the whole package's
    imports, about a quarter of a second, within the first generation of a run; loading the
    compiled module by itself takes under a millisecond. Where SciPy is laid out otherwise,
    the public import is used.
    """
    if "scipy.optimize" not in sys.modules:
        try:
            scipy_spec = importlib.util.find_spec("scipy")
            folder = Path(scipy_spec.origin).parent / "optimize"  # type: ignore[union-attr]
            for suffix in importlib.machinery.EXTENSION_SUFFIXES:
                if (folder / f"_lsap{suffix}").is_file():
                    spec = importlib.util.spec_from_file_location(
                        "scipy.optimize._lsap", folder / f"_lsap{suffix}"
                    )
                    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
                    spec.loader.exec_module(module)  # type: ignore[union-attr]
                    return module.linear_sum_assignment
        except (ImportError, AttributeError, OSError, TypeError):
            pass
    from scipy.optimize import linear_sum_assignment

    return linear_sum_assignment


def _broadcast_genes(
    y1: ArrayLike, y2: ArrayLike, lower: ArrayLike, upper: ArrayLike
) -> tuple[NDArray[np.float64], ...]:
    a, b, lo, hi = np.broadcast_arrays(
        np.asarray(y1, dtype=float),
        np.asarray(y2, dtype=float),
        np.asarray(lower, dtype=float),
        np.asarray(upper, dtype=float),
    )
    return a, b, lo, hi


def sbx_crossover(
    y1: ArrayLike,
    y2: ArrayLike,
    lower: ArrayLike,
    upper: ArrayLike,
    eta: float,
    rng: np.random.Generator,
    prob_var: float = 0.5,
    prob_swap: float = 0.5,
    bounded: bool = True,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Simulated binary crossover of parent gene arrays (docs/search.md Sec. 2.1; Deb & Agrawal).

    Each variable is crossed with probability ``prob_var`` (skipped when the parents are equal
    to within ``1e-14`` of the variable range, or the range is empty). With ``y_lo < y_hi`` and
    one ``u ~ U(0, 1)`` per variable the children are
    ``c_lo = (y_lo + y_hi - beta_q(beta_L) (y_hi - y_lo)) / 2`` and
    ``c_hi = (y_lo + y_hi + beta_q(beta_U) (y_hi - y_lo)) / 2``, where
    ``beta_L = 1 + 2 (y_lo - lower) / (y_hi - y_lo)``, ``beta_U = 1 + 2 (upper - y_hi) /
    (y_hi - y_lo)``, ``alpha = 2 - beta^-(eta + 1)`` and ``beta_q = (u alpha)^(1/(eta+1))`` if
    ``u <= 1/alpha`` else ``(1 / (2 - u alpha))^(1/(eta+1))``. Children are returned in the
    parents' order, exchanged with probability ``prob_swap``, and clipped to the bounds.

    With ``bounded=False`` (or infinite bounds) both children share ``beta_q``, so
    ``c1 + c2 = y1 + y2`` exactly before clipping; the bounded form shrinks the spread towards
    a nearby bound and preserves the sum only when the parents are far from the bounds.

    Parameters
    ----------
    y1, y2 : (..., n) float
        Parent genes.
    lower, upper : array_like
        Variable bounds, broadcast against the genes.
    eta : float
        Distribution index ``eta_c``.
    rng : numpy.random.Generator
        Randomness (three uniform draws per variable).
    prob_var, prob_swap : float
        Per-variable crossover and child-exchange probabilities.
    bounded : bool
        Deb's bounded spread factors (True) or the unbounded ones.

    Returns
    -------
    c1, c2 : (..., n) float
        Children.
    """
    a, b, lo, hi = _broadcast_genes(y1, y2, lower, upper)
    shape = a.shape
    cross = rng.random(shape) < prob_var
    u = rng.random(shape)
    swap = rng.random(shape) < prob_swap
    width = hi - lo
    y_lo = np.minimum(a, b)
    y_hi = np.maximum(a, b)
    gap = y_hi - y_lo
    with np.errstate(invalid="ignore"):
        tol = 1e-14 * np.where(np.isfinite(width), width, 1.0)
    cross &= (gap > tol) & (width > 0.0)
    safe_gap = np.where(cross, gap, 1.0)
    expo = 1.0 / (eta + 1.0)

    def beta_q(beta: NDArray[np.float64]) -> NDArray[np.float64]:
        alpha = 2.0 - beta ** (-(eta + 1.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            left = (u * alpha) ** expo
            right = (1.0 / (2.0 - u * alpha)) ** expo
        return np.where(u <= 1.0 / alpha, left, right)

    if bounded:
        with np.errstate(invalid="ignore"):
            beta_l = 1.0 + 2.0 * (y_lo - lo) / safe_gap
            beta_u = 1.0 + 2.0 * (hi - y_hi) / safe_gap
        bq_l = beta_q(np.where(cross, beta_l, np.inf))
        bq_u = beta_q(np.where(cross, beta_u, np.inf))
    else:
        bq_l = bq_u = beta_q(np.full(shape, np.inf))
    mid = y_lo + y_hi
    c_lo = 0.5 * (mid - bq_l * safe_gap)
    c_hi = 0.5 * (mid + bq_u * safe_gap)
    first_low = a <= b
    c1 = np.where(first_low, c_lo, c_hi)
    c2 = np.where(first_low, c_hi, c_lo)
    c1, c2 = np.where(swap, c2, c1), np.where(swap, c1, c2)
    c1 = np.clip(np.where(cross, c1, a), lo, hi)
    c2 = np.clip(np.where(cross, c2, b), lo, hi)
    return c1, c2


def blx_alpha_crossover(
    y1: ArrayLike,
    y2: ArrayLike,
    lower: ArrayLike,
    upper: ArrayLike,
    alpha: float,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Blend crossover BLX-alpha (docs/search.md Sec. 2.2; Eshelman & Schaffer).

    Every variable of each child is drawn independently and uniformly from
    ``[min(y1, y2) - alpha d, max(y1, y2) + alpha d]`` with ``d = |y1 - y2|``, then clipped to
    the bounds. The children's expected value is the parents' mean (before clipping).

    Parameters
    ----------
    y1, y2 : (..., n) float
        Parent genes.
    lower, upper : array_like
        Variable bounds, broadcast against the genes.
    alpha : float
        Interval extension (0.5 recommended).
    rng : numpy.random.Generator
        Randomness (two uniform draws per variable).

    Returns
    -------
    c1, c2 : (..., n) float
        Children.
    """
    a, b, lo, hi = _broadcast_genes(y1, y2, lower, upper)
    y_lo = np.minimum(a, b)
    d = np.maximum(a, b) - y_lo
    start = y_lo - alpha * d
    span = (1.0 + 2.0 * alpha) * d
    c1 = start + rng.random(a.shape) * span
    c2 = start + rng.random(a.shape) * span
    return np.clip(c1, lo, hi), np.clip(c2, lo, hi)


def polynomial_mutation(
    y: ArrayLike,
    lower: ArrayLike,
    upper: ArrayLike,
    eta: float,
    rng: np.random.Generator,
    mask: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Bounded polynomial mutation (docs/search.md Sec. 2.3; Deb).

    With ``delta_1 = (y - lower) / (upper - lower)``, ``delta_2 = (upper - y) / (upper -
    lower)``, ``u ~ U(0, 1)`` and ``mu = 1 / (eta + 1)``:
    ``delta_q = [2u + (1 - 2u)(1 - delta_1)^(eta+1)]^mu - 1`` for ``u <= 0.5`` and
    ``delta_q = 1 - [2(1 - u) + 2(u - 0.5)(1 - delta_2)^(eta+1)]^mu`` otherwise;
    ``y' = clip(y + delta_q (upper - lower))``.

    Parameters
    ----------
    y : (..., n) float
        Genes.
    lower, upper : array_like
        Bounds, broadcast against ``y``.
    eta : float
        Distribution index ``eta_m``.
    rng : numpy.random.Generator
        Randomness (one uniform draw per gene, drawn for every gene).
    mask : (..., n) bool, optional
        Genes to mutate (default: all); the others are returned unchanged.

    Returns
    -------
    (..., n) float
        Mutated genes.
    """
    yy, lo, hi = np.broadcast_arrays(
        np.asarray(y, dtype=float), np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    )
    u = rng.random(yy.shape)
    width = hi - lo
    ok = width > 0.0
    safe_w = np.where(ok, width, 1.0)
    d1 = np.clip((yy - lo) / safe_w, 0.0, 1.0)
    d2 = np.clip((hi - yy) / safe_w, 0.0, 1.0)
    mu = 1.0 / (eta + 1.0)
    low = u <= 0.5
    val_low = 2.0 * u + (1.0 - 2.0 * u) * (1.0 - d1) ** (eta + 1.0)
    val_high = 2.0 * (1.0 - u) + 2.0 * (u - 0.5) * (1.0 - d2) ** (eta + 1.0)
    dq = np.where(low, val_low**mu - 1.0, 1.0 - val_high**mu)
    out = np.clip(yy + dq * width, lo, hi)
    sel = ok if mask is None else ok & np.broadcast_to(np.asarray(mask, dtype=bool), yy.shape)
    return np.where(sel, out, yy)


def round_count(x: ArrayLike, n_min: int, n_max: int) -> NDArray[np.int64]:
    """Round real count genes with ``floor(x + 0.5)`` and clip to ``[n_min, n_max]``.

    Half-up rounding (not numpy's half-to-even) gives every count, including the two bounds, an
    interval of width 1 in ``[n_min - 0.5, n_max + 0.5]`` (docs/search.md Sec. 1).
    """
    return np.clip(np.floor(np.asarray(x, dtype=float) + 0.5), n_min, n_max).astype(np.int64)


def align_positions(
    a_norm: ArrayLike,
    b_norm: ArrayLike,
    method: str = "hungarian",
    rng: np.random.Generator | None = None,
) -> NDArray[np.int64]:
    """Order of ``b``'s HAPS that pairs them with ``a``'s (docs/search.md Sec. 2.4).

    Parameters
    ----------
    a_norm : (n_a, 3) float
        Positions of the parent with fewer (or equally many) HAPS, box-normalised.
    b_norm : (n_b, 3) float
        Positions of the other parent, ``n_b >= n_a``.
    method : {"hungarian", "index"}
        Minimum total Euclidean distance one-to-one matching
        (:func:`scipy.optimize.linear_sum_assignment`), or index-wise pairing.
    rng : numpy.random.Generator, optional
        Shuffles ``b``'s unmatched HAPS (Hungarian only); required when ``n_b > n_a``.

    Returns
    -------
    (n_b,) int
        Permutation of ``b``'s indices: entry ``k < n_a`` is ``a[k]``'s partner, then ``b``'s
        unmatched HAPS (random order for Hungarian, index order for "index").
    """
    a = np.asarray(a_norm, dtype=float).reshape(-1, 3)
    b = np.asarray(b_norm, dtype=float).reshape(-1, 3)
    n_a, n_b = len(a), len(b)
    if n_a > n_b:
        raise ValueError("a must not have more HAPS than b")
    if method == "index" or n_a == 0:
        order = np.arange(n_b)
        if method != "index" and n_b > 0 and rng is not None:
            order = rng.permutation(n_b)
        return order.astype(np.int64)
    if method != "hungarian":
        raise ValueError(f"unknown alignment {method!r}")
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    rows, cols = _linear_sum_assignment()(cost)
    matched = cols[np.argsort(rows)]
    unmatched = np.ones(n_b, dtype=bool)
    unmatched[matched] = False
    rest = np.flatnonzero(unmatched)
    if rest.size > 1:
        if rng is None:
            raise ValueError("rng is required to shuffle the unmatched HAPS")
        rest = rng.permutation(rest)
    return np.concatenate([matched, rest]).astype(np.int64)


def assemble_child(
    crossed: ArrayLike,
    unmatched: ArrayLike,
    n_child: int,
    rng: np.random.Generator,
    fresh: Callable[[int], NDArray[np.float64]],
) -> NDArray[np.float64]:
    """Positions of a child whose count differs from its parents' (docs/search.md Sec. 2.4).

    The child's pool is its ``n_A`` crossed positions followed by the larger parent's unmatched
    HAPS (``n_B - n_A`` of them):

    * ``n_child < n_A``: a uniformly random subset of its crossed positions;
    * ``n_A <= n_child <= n_B``: all crossed positions and the first ``n_child - n_A``
      unmatched ones;
    * ``n_child > n_B``: the whole pool and ``n_child - n_B`` fresh positions.

    Parameters
    ----------
    crossed : (n_A, 3) float
        The child's crossed positions.
    unmatched : (n_B - n_A, 3) float
        The larger parent's unmatched positions (already in random order).
    n_child : int
        The child's (rounded) count.
    rng : numpy.random.Generator
        Randomness for the subset.
    fresh : callable
        ``fresh(k) -> (k, 3)`` positions drawn uniformly in the feasible set.

    Returns
    -------
    (n_child, 3) float
    """
    crossed = np.asarray(crossed, dtype=float).reshape(-1, 3)
    unmatched = np.asarray(unmatched, dtype=float).reshape(-1, 3)
    n_a = len(crossed)
    n_b = n_a + len(unmatched)
    if n_child < n_a:
        keep = np.sort(rng.permutation(n_a)[:n_child])
        return crossed[keep]
    if n_child <= n_b:
        return np.concatenate([crossed, unmatched[: n_child - n_a]], axis=0)
    return np.concatenate([crossed, unmatched, fresh(n_child - n_b)], axis=0)


def normalise_to_box(x: NDArray[np.float64], box: NDArray[np.float64]) -> NDArray[np.float64]:
    return (x - box[0]) / (box[1] - box[0])


def _gene_bounds(
    settings: OptimizerSettings, box: NDArray[np.float64], n_max: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    c_lo, c_hi = settings.count_bounds
    lower = np.concatenate([[c_lo], np.tile(box[0], n_max)])
    upper = np.concatenate([[c_hi], np.tile(box[1], n_max)])
    return lower, upper


def crossover_pairs(
    counts_a: ArrayLike,
    pos_a: ArrayLike,
    counts_b: ArrayLike,
    pos_b: ArrayLike,
    sbx_a: ArrayLike,
    sbx_b: ArrayLike,
    settings: OptimizerSettings,
    box: ArrayLike,
    rng: np.random.Generator,
    fresh: Callable[[int], NDArray[np.float64]],
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Cross ``K`` parent pairs with aligned HAPS and count genes (docs/search.md Sec. 2.4, 4.2).

    For each pair the parent with fewer HAPS (``A``) is matched to the other (``B``, see
    :func:`align_positions`); the gene vectors ``(N, p_1, ..., p_Nmax)`` are crossed with SBX
    and/or BLX-alpha (the count on ``[N_min - 0.5, N_max + 0.5]``, positions within the
    operator box); the child in each parent's slot is taken from the output of that slot's
    operator (``sbx_a``/``sbx_b``; "per-parent child slots", docs/search.md Sec. 4.2); its count
    is rounded (:func:`round_count`) and its positions assembled by :func:`assemble_child`.
    Positions are *not* projected here.

    Parameters
    ----------
    counts_a, counts_b : (K,) int
        Parent counts.
    pos_a, pos_b : (K, N_max, 3) float
        Parent ENU positions [m] (first ``count`` slots used).
    sbx_a, sbx_b : (K,) bool
        Operator of each child slot: SBX (True) or BLX-alpha (False).
    settings : OptimizerSettings
        Operator parameters (``eta_crossover``, ``blx_alpha``, ``sbx_*``, ``alignment``, bounds).
    box : (2, 3) float
        Operator box [m] (lower and upper corner).
    rng : numpy.random.Generator
        Randomness.
    fresh : callable
        ``fresh(k) -> (k, 3)`` feasible ENU positions drawn uniformly.

    Returns
    -------
    counts_1, pos_1, counts_2, pos_2
        Children in slot ``a`` and slot ``b`` (positions zero beyond the count).
    """
    box = np.asarray(box, dtype=float)
    ca = np.asarray(counts_a, dtype=np.int64)
    cb = np.asarray(counts_b, dtype=np.int64)
    xa = np.asarray(pos_a, dtype=float)
    xb = np.asarray(pos_b, dtype=float)
    k_pairs, n_max = xa.shape[0], xa.shape[1]
    swap = ca > cb
    c_s, c_l = np.where(swap, cb, ca), np.where(swap, ca, cb)
    x_s = np.where(swap[:, None, None], xb, xa)
    x_l = np.where(swap[:, None, None], xa, xb)
    sa, sb = np.asarray(sbx_a, dtype=bool), np.asarray(sbx_b, dtype=bool)
    op_s, op_l = np.where(swap, sb, sa), np.where(swap, sa, sb)

    x_l_al = np.zeros_like(x_l)
    # Distance coordinates of all pairs at once (elementwise, so the same values per pair).
    z_s, z_l = x_s, x_l
    if settings.normalize_distances:
        z_s, z_l = normalise_to_box(x_s, box), normalise_to_box(x_l, box)
    if settings.alignment == "hungarian" and k_pairs:
        # align_positions per pair, with every pair's cost matrix from one norm over all slot
        # pairs (the same elementwise values) and the pairs' random draws in the same order.
        # Coordinate by coordinate ((K, N, N) differences, no length-3 inner axis): the same
        # floats as np.linalg.norm(a[:, None] - b[None], axis=-1) in align_positions.
        dx, dy, dz = (z_s[:, :, None, k] - z_l[:, None, :, k] for k in range(3))
        cost_all = np.sqrt((dx * dx + dy * dy) + dz * dz)
        slot_idx = np.arange(n_max)
        # A one-HAPS parent's assignment is its nearest partner, the first of equal ones, as
        # linear_sum_assignment picks for a single row; without unmatched HAPS to shuffle
        # (n_B <= 2) such a pair needs no call of its own.
        in_b = slot_idx[None, :] < c_l[:, None]
        first_row = np.where(in_b, cost_all[:, 0, :], np.inf)
        nearest = np.argmin(first_row, axis=1)
        single = (c_s == 1) & np.isfinite(np.where(in_b, first_row, 0.0)).all(axis=1)
        order_all = np.broadcast_to(slot_idx, (k_pairs, n_max)).copy()  # unused slots: any
        order_all[:, 0] = np.where(single, nearest, 0)
        order_all[:, 1] = np.where(single & (nearest == 1), 0, 1)
        lsa = _linear_sum_assignment()
        for k in np.flatnonzero(~single | (c_l > 2)).tolist():
            n_a, n_b = int(c_s[k]), int(c_l[k])  # n_a >= count_min >= 1
            # linear_sum_assignment returns the rows sorted: its columns are in row order
            order = nearest[k : k + 1] if single[k] else lsa(cost_all[k, :n_a, :n_b])[1]
            if n_b > n_a:
                unmatched = np.ones(n_b, dtype=bool)
                unmatched[order] = False
                rest = slot_idx[:n_b][unmatched]
                if rest.size > 1:
                    rest = rng.permutation(rest)
                order = np.concatenate([order, rest])
            order_all[k, :n_b] = order
        x_l_al = np.take_along_axis(x_l, order_all[..., None], axis=1)
        x_l_al[slot_idx[None, :] >= c_l[:, None]] = 0.0
    else:
        for k in range(k_pairs):
            order = align_positions(z_s[k, : c_s[k]], z_l[k, : c_l[k]], settings.alignment, rng)
            x_l_al[k, : c_l[k]] = x_l[k, order]

    # Unused slots are crossed too (fixed-shape arrays, their children are discarded); give
    # them the box centre so that every gene lies within its bounds.
    centre = 0.5 * (box[0] + box[1])
    slots = np.arange(n_max)[None, :]
    x_s = np.where((slots < c_s[:, None])[..., None], x_s, centre)
    x_l_al = np.where((slots < c_l[:, None])[..., None], x_l_al, centre)
    g_s = np.concatenate([c_s[:, None].astype(float), x_s.reshape(k_pairs, -1)], axis=1)
    g_l = np.concatenate([c_l[:, None].astype(float), x_l_al.reshape(k_pairs, -1)], axis=1)
    lower, upper = _gene_bounds(settings, box, n_max)
    child_s = np.empty_like(g_s)
    child_l = np.empty_like(g_l)
    use_sbx = op_s | op_l
    if np.any(use_sbx):
        s1, s2 = sbx_crossover(
            g_s[use_sbx],
            g_l[use_sbx],
            lower,
            upper,
            settings.eta_crossover,
            rng,
            settings.sbx_prob_var,
            settings.sbx_prob_swap,
            settings.sbx_bounded,
        )
        sbx_s, sbx_l = np.zeros_like(g_s), np.zeros_like(g_l)
        sbx_s[use_sbx], sbx_l[use_sbx] = s1, s2
        child_s[op_s] = sbx_s[op_s]
        child_l[op_l] = sbx_l[op_l]
    use_blx = ~op_s | ~op_l
    if np.any(use_blx):
        b1, b2 = blx_alpha_crossover(
            g_s[use_blx], g_l[use_blx], lower, upper, settings.blx_alpha, rng
        )
        blx_s, blx_l = np.zeros_like(g_s), np.zeros_like(g_l)
        blx_s[use_blx], blx_l[use_blx] = b1, b2
        child_s[~op_s] = blx_s[~op_s]
        child_l[~op_l] = blx_l[~op_l]

    n_s = round_count(child_s[:, 0], settings.count_min, settings.count_max)
    n_l = round_count(child_l[:, 0], settings.count_min, settings.count_max)
    p_s = child_s[:, 1:].reshape(k_pairs, n_max, 3)
    p_l = child_l[:, 1:].reshape(k_pairs, n_max, 3)
    # assemble_child for every child: the children whose count lies in [n_A, n_B] (no random
    # draw) all at once, the others pair by pair in the order of the draws (a before b).
    slot_k = slots[..., None]
    n_s3, n_l3, c_s3 = n_s[:, None, None], n_l[:, None, None], c_s[:, None, None]
    out_s = np.where(slot_k < c_s3, p_s, np.where(slot_k < n_s3, x_l_al, 0.0))
    out_l = np.where(slot_k < c_s3, p_l, np.where(slot_k < n_l3, x_l_al, 0.0))
    draw_s = (n_s < c_s) | (n_s > c_l)
    draw_l = (n_l < c_s) | (n_l > c_l)
    for k in np.flatnonzero(draw_s | draw_l).tolist():
        unmatched = x_l_al[k, c_s[k] : c_l[k]]
        if draw_s[k]:
            out_s[k] = 0.0
            out_s[k, : n_s[k]] = assemble_child(p_s[k, : c_s[k]], unmatched, n_s[k], rng, fresh)
        if draw_l[k]:
            out_l[k] = 0.0
            out_l[k, : n_l[k]] = assemble_child(p_l[k, : c_s[k]], unmatched, n_l[k], rng, fresh)
    counts_1 = np.where(swap, n_l, n_s)
    counts_2 = np.where(swap, n_s, n_l)
    pos_1 = np.where(swap[:, None, None], out_l, out_s)
    pos_2 = np.where(swap[:, None, None], out_s, out_l)
    return counts_1, pos_1, counts_2, pos_2


def _resize(
    counts_old: NDArray[np.int64],
    counts_new: NDArray[np.int64],
    pos: NDArray[np.float64],
    rng: np.random.Generator,
    fresh: Callable[[int], NDArray[np.float64]],
) -> NDArray[np.float64]:
    """Apply count changes: delete random HAPS or append fresh ones (docs/search.md Sec. 2.5)."""
    out = pos.copy()
    for i in np.flatnonzero(counts_new != counts_old):
        old, new = int(counts_old[i]), int(counts_new[i])
        if new < old:
            keep = np.sort(rng.permutation(old)[:new])
            kept = pos[i, keep]
            out[i] = 0.0
            out[i, :new] = kept
        else:
            out[i, old:new] = fresh(new - old)
    return out


def mutate_population(
    counts: ArrayLike,
    pos: ArrayLike,
    eligible: ArrayLike,
    settings: OptimizerSettings,
    box: ArrayLike,
    rng: np.random.Generator,
    fresh: Callable[[int], NDArray[np.float64]],
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.bool_]]:
    """Polynomial mutation of count and position genes (docs/search.md Sec. 2.5, 2.6).

    Genes of eligible children are selected with the per-gene probability of
    ``settings.mutation`` / ``settings.mutation_gene_prob`` (in ``"per_pair"`` mode at least one
    gene per eligible child). The count gene mutates as a real on ``[N_min - 0.5, N_max + 0.5]``
    and is rounded; an increase appends fresh uniform HAPS, a decrease deletes random HAPS.
    Then, independently, each child takes a +-1 count step with ``settings.count_step_prob``.
    Positions are *not* projected here.

    Parameters
    ----------
    counts : (C,) int
        Children's counts.
    pos : (C, N_max, 3) float
        Children's ENU positions [m].
    eligible : (C,) bool
        Children that may mutate (the pair gate in "per_pair" mode; all in "per_gene").
    settings, box, rng, fresh
        As in :func:`crossover_pairs`.

    Returns
    -------
    counts, pos, mutated
        Mutated population and which children changed genes or count.
    """
    box = np.asarray(box, dtype=float)
    counts = np.asarray(counts, dtype=np.int64)
    pos = np.asarray(pos, dtype=float)
    eligible = np.asarray(eligible, dtype=bool)
    n_children, n_max = pos.shape[0], pos.shape[1]
    n_genes = 1 + 3 * counts
    if settings.mutation_gene_prob is not None:
        prob = np.full(n_children, settings.mutation_gene_prob)
    elif settings.mutation == "per_pair":
        prob = 1.0 / n_genes
    else:
        prob = np.full(n_children, settings.mutation_probability)
    gene_index = np.arange(1 + 3 * n_max)
    active = gene_index[None, :] < n_genes[:, None]
    sel = (rng.random((n_children, 1 + 3 * n_max)) < prob[:, None]) & active & eligible[:, None]
    if settings.mutation == "per_pair":
        forced = rng.integers(0, n_genes)
        none = eligible & ~sel.any(axis=1)
        sel[none, forced[none]] = True
    lower, upper = _gene_bounds(settings, box, n_max)
    genes = np.concatenate([counts[:, None].astype(float), pos.reshape(n_children, -1)], axis=1)
    mutated_genes = polynomial_mutation(genes, lower, upper, settings.eta_mutation, rng, mask=sel)
    new_counts = np.where(
        sel[:, 0], round_count(mutated_genes[:, 0], settings.count_min, settings.count_max), counts
    )
    new_pos = mutated_genes[:, 1:].reshape(pos.shape)
    stepped = np.zeros(n_children, dtype=bool)
    if settings.count_step_prob > 0.0:
        stepped = rng.random(n_children) < settings.count_step_prob
        direction = np.where(rng.random(n_children) < 0.5, -1, 1)
        direction = np.where(new_counts <= settings.count_min, 1, direction)
        direction = np.where(new_counts >= settings.count_max, -1, direction)
        stepped &= settings.count_max > settings.count_min
        new_counts = np.where(stepped, new_counts + direction, new_counts)
    new_pos = _resize(counts, new_counts, new_pos, rng, fresh)
    mutated = sel.any(axis=1) | stepped
    return new_counts.astype(np.int64), new_pos, mutated
