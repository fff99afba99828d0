"""Fisher information and the 3D Cramér–Rao lower bound of a pseudorange fix.

The state is ``theta = [x, y, z, c*b]`` (position [m] and receiver clock bias [m]). A link
``k`` with unit line-of-sight vector ``u_k`` (receiver to source) has the design-matrix row
``h_k = [-u_k^T, 1]`` and contributes ``psi_k h_k^T h_k`` to the Fisher information matrix
(paper eq. (5))::

    I = [[ A , b ],      A = sum psi_k u_k u_k^T   (3 x 3)
         [ b^T, c ]]     b = -sum psi_k u_k        (3,)
                         c = sum psi_k

The position block of ``I^-1`` is the inverse of the Schur complement ``S = A - b b^T / c``,
so the 3D CRLB is ``sqrt(tr S^-1) = sqrt((S11 S22 - S12^2 + S00 S22 - S02^2 + S00 S11 - S01^2)
/ det S)``. This closed form works on whole batches (candidates x receivers) without a loop
of matrix inversions, and it never needs ``I`` itself: a link set is summarised by the ten
numbers ``(c, sum psi u, sum psi u u^T)``, which simply add when links are added. That is how
the satellites' share is computed once per receiver and reused for every HAPS candidate.

The sign of ``h`` does not matter (``diag(-1, -1, -1, 1)`` is orthogonal), and neither does
the frame of ``u`` (the trace is rotation invariant). Derivation, bounds and checks:
``docs/theory.md`` §3 and §5.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "fisher_sums",
    "fisher_terms",
    "fisher_matrix",
    "sum_in_numpy_order",
    "crlb_3d_from_sums",
    "crlb_3d_from_planes",
    "crlb_3d_m",
    "MIN_LINKS",
]

#: A position-and-clock fix needs at least four links.
MIN_LINKS = 4
#: ``det S`` below this fraction of ``(tr S / 3)^3`` is treated as singular geometry.
SINGULAR_RELATIVE_DET = 1e-12

# Index of the ten summary numbers on the last axis.
_C, _BX, _BY, _BZ, _AXX, _AYY, _AZZ, _AXY, _AXZ, _AYZ = range(10)


def fisher_sums(unit_vectors: ArrayLike, psi_per_m2: ArrayLike) -> NDArray[np.float64]:
    """Summarise a set of links by the ten independent numbers of its Fisher matrix.

    Parameters
    ----------
    unit_vectors : (..., K, 3) float
        Unit line-of-sight vectors from the receiver to each source (any Cartesian frame).
    psi_per_m2 : (..., K) float
        Information weight of each link [1/m^2]; 0 for links that are not used.

    Returns
    -------
    (..., 10) float
        ``(c, sum psi u_x, sum psi u_y, sum psi u_z, sum psi u_x^2, sum psi u_y^2,
        sum psi u_z^2, sum psi u_x u_y, sum psi u_x u_z, sum psi u_y u_z)``.
    """
    u = np.asarray(unit_vectors, dtype=float)  # pragma: no mutate (§2.3-1)
    w = np.asarray(psi_per_m2, dtype=float)  # pragma: no mutate (§2.3-1)
    terms = fisher_terms(u[..., 0], u[..., 1], u[..., 2], w)
    return np.stack([_sum_last_axis(t) for t in terms], axis=-1)


def fisher_terms(
    ux: NDArray[np.float64],
    uy: NDArray[np.float64],
    uz: NDArray[np.float64],
    w: NDArray[np.float64],
    out: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], ...]:
    """The ten per-link terms that :func:`fisher_sums` adds up, in its order.

    ``(w, w ux, w uy, w uz, (w ux) ux, (w uy) uy, (w uz) uz, (w ux) uy, (w ux) uz, (w uy) uz)``,
    elementwise over any broadcastable shapes, so a caller that adds the terms of its links
    itself (in the order of :func:`sum_in_numpy_order`) gets the same numbers.

    With ``out``, a ``(10, ...)`` float array of the broadcast shape, the terms are written
    into ``out[0] ... out[9]`` (the same numbers) and those are returned.
    """
    if out is None:
        wx, wy, wz = w * ux, w * uy, w * uz
        return (w, wx, wy, wz, wx * ux, wy * uy, wz * uz, wx * uy, wx * uz, wy * uz)
    t = tuple(out[:10])
    t[0][...] = w
    for j, (a, b) in enumerate(((0, ux), (0, uy), (0, uz)), start=1):
        np.multiply(t[a], b, out=t[j])
    for j, (a, b) in enumerate(((1, ux), (2, uy), (3, uz), (1, uy), (1, uz), (2, uz)), start=4):
        np.multiply(t[a], b, out=t[j])
    return t


#: Longest last axis that :func:`_sum_last_axis` adds slice by slice (numpy's per-row
#: overhead is amortised over longer rows), and the rows it adds per block (cache-sized).
_SLICED_SUM_MAX = 16
_SLICED_SUM_BLOCK = 4096


def _sum_last_axis(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a.sum(axis=-1)``, bit for bit, faster when the last axis is short.

    Over many short rows (candidates x receivers x a few links) numpy pays a call per row;
    the same additions done across rows, one slice of the last axis at a time
    (:func:`sum_in_numpy_order`, in cache-sized blocks of rows), give the same bits in a
    handful of vectorised operations (``tests/test_fast_paths.py`` checks this against
    ``a.sum(-1)``, signed zeros included). Arrays that are not C-contiguous, rows longer than
    :data:`_SLICED_SUM_MAX` and small batches go to ``a.sum(-1)``.
    """
    # pragma: no mutate start (§2.3-4: which arrays take the fast path)
    n = a.shape[-1] if a.ndim else 0
    rows = a.size // n if n else 0
    # Rows that numpy would not reduce contiguously, or too few to pay: numpy itself.
    if n == 0 or n > _SLICED_SUM_MAX or rows < 64 * n or not a.flags.c_contiguous:
        return a.sum(axis=-1)
    # pragma: no mutate end
    flat = a.reshape(rows, n)
    out = np.empty(rows)
    for start in range(0, rows, _SLICED_SUM_BLOCK):  # pragma: no mutate (§2.3-4)
        block = flat[start : start + _SLICED_SUM_BLOCK]
        out[start : start + len(block)] = sum_in_numpy_order([block[:, i] for i in range(n)])
    return out.reshape(a.shape[:-1])


def sum_in_numpy_order(parts: Sequence[NDArray[np.float64] | None]) -> NDArray[np.float64]:
    """``np.stack(parts, -1).sum(-1)``, bit for bit, without stacking the parts.

    numpy reduces each row of a contiguous last axis with its pairwise summation: for ``n < 8``
    terms a left-to-right sum, for ``8 <= n <= 128`` eight interleaved partial sums combined
    as ``((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))`` and then the ``n % 8`` leftover
    terms, all added to the identity ``0.0``. The same additions on whole arrays, one part at
    a time, give the same numbers elementwise; more than 128 parts go to numpy itself.

    A part may be ``None``: a term that is exactly zero everywhere, whose additions are left
    out. ``x + 0.0`` is ``x`` except that ``-0.0 + 0.0`` is ``0.0``, so leaving them out
    changes a partial sum at most in the sign of a zero, and the final ``0.0 +`` turns every
    zero into ``0.0``: the result is that of the sum with those terms as zeros.

    Parameters
    ----------
    parts : sequence of (...) float or None
        ``n >= 1`` arrays of one shape (the terms of each row, in order), at least one of
        them an array.

    Returns
    -------
    (...) float
        Their sum, a new array.
    """
    n = len(parts)
    if n > 128:  # pragma: no mutate (§2.3-4)
        like = next(p for p in parts if p is not None)
        return np.stack([np.zeros_like(like) if p is None else p for p in parts], -1).sum(-1)

    def add(a, b):
        return b if a is None else a if b is None else a + b

    if n < 8:
        res = None
        for p in parts:
            res = add(res, p)
    else:
        r = list(parts[:8])  # pragma: no mutate (§2.3-6)
        top = n - n % 8
        for i in range(8, top, 8):
            r = [add(r[j], parts[i + j]) for j in range(8)]
        res = add(add(add(r[0], r[1]), add(r[2], r[3])), add(add(r[4], r[5]), add(r[6], r[7])))
        for i in range(top, n):
            res = add(res, parts[i])
    return np.add(0.0, res)


def fisher_matrix(unit_vectors: ArrayLike, psi_per_m2: ArrayLike) -> NDArray[np.float64]:
    """The full 4 x 4 Fisher information matrix ``sum psi_k h_k^T h_k`` [1/m^2].

    Parameters
    ----------
    unit_vectors : (..., K, 3) float
        Unit line-of-sight vectors, receiver to source.
    psi_per_m2 : (..., K) float
        Information weight of each link [1/m^2].

    Returns
    -------
    (..., 4, 4) float
        The Fisher information matrix over ``[x, y, z, c*b]``.
    """
    u = np.asarray(unit_vectors, dtype=float)  # pragma: no mutate (§2.3-1)
    h = np.concatenate([-u, np.ones(u.shape[:-1] + (1,))], axis=-1)
    w = np.asarray(psi_per_m2, dtype=float)  # pragma: no mutate (§2.3-1)
    return np.einsum("...k,...ki,...kj->...ij", w, h, h)  # pragma: no mutate (§2.3-7)


def crlb_3d_from_sums(sums: ArrayLike, n_links: ArrayLike) -> NDArray[np.float64]:
    """3D CRLB ``sqrt(tr [I^-1]_{1:3,1:3})`` from summed link information.

    Parameters
    ----------
    sums : (..., 10) float
        Output of :func:`fisher_sums` (sums of several link sets may be added first).
    n_links : (...) int
        Number of links with non-zero information behind ``sums``.

    Returns
    -------
    (...) float
        3D CRLB [m]; ``inf`` with fewer than :data:`MIN_LINKS` links or singular geometry.
    """
    s = np.asarray(sums, dtype=float)  # pragma: no mutate (§2.3-1)
    return crlb_3d_from_planes([s[..., i] for i in range(10)], n_links)


def crlb_3d_from_planes(
    planes: Sequence[NDArray[np.float64]], n_links: ArrayLike
) -> NDArray[np.float64]:
    """:func:`crlb_3d_from_sums` with the ten summary numbers as ten separate arrays.

    The same elementwise formula (it is what :func:`crlb_3d_from_sums` runs), for callers
    that keep each summary number in an array of its own, e.g. ``(10, C, N)`` planes.

    Parameters
    ----------
    planes : sequence of 10 (...) float
        The summary numbers in the order of :func:`fisher_sums` (broadcastable shapes).
    n_links : (...) int
        Number of links with non-zero information behind them.

    Returns
    -------
    (...) float
        3D CRLB [m]; ``inf`` with fewer than :data:`MIN_LINKS` links or singular geometry.
    """
    c, bx, by, bz, axx, ayy, azz, axy, axz, ayz = planes
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_c = np.where(c > 0, 1.0 / c, 0.0)  # pragma: no mutate (§2.3-5)
        s00 = axx - bx * bx * inv_c
        s11 = ayy - by * by * inv_c
        s22 = azz - bz * bz * inv_c
        s01 = axy - bx * by * inv_c
        s02 = axz - bx * bz * inv_c
        s12 = ayz - by * bz * inv_c
        m00 = s11 * s22 - s12 * s12
        m11 = s00 * s22 - s02 * s02
        m22 = s00 * s11 - s01 * s01
        det = s00 * m00 - s01 * (s01 * s22 - s12 * s02) + s02 * (s01 * s12 - s11 * s02)
        trace = s00 + s11 + s22
        observable = (
            (np.asarray(n_links) >= MIN_LINKS)
            & (c > 0)  # pragma: no mutate (§2.3-5)
            & (det > SINGULAR_RELATIVE_DET * (trace / 3.0) ** 3)  # pragma: no mutate (§2.3-2)
        )
        crlb = np.sqrt((m00 + m11 + m22) / det)
    return np.where(observable, crlb, np.inf)


def crlb_3d_m(unit_vectors: ArrayLike, psi_per_m2: ArrayLike) -> NDArray[np.float64]:
    """3D Cramér–Rao lower bound of a pseudorange fix with a receiver clock.

    Parameters
    ----------
    unit_vectors : (..., K, 3) float
        Unit line-of-sight vectors from the receiver to each source.
    psi_per_m2 : (..., K) float
        Fisher information of each link's pseudorange error [1/m^2]; 0 marks an unused link.

    Returns
    -------
    (...) float
        ``sqrt(tr [I^-1]_{1:3,1:3})`` [m]; ``inf`` where fewer than four links carry
        information or the geometry is singular.

    Examples
    --------
    Zenith plus three sources on the horizon 120 deg apart (PDOP = sqrt(8/3)), all with
    sigma = 10 m:

    >>> import numpy as np
    >>> az = np.radians([0.0, 0.0, 120.0, 240.0]); el = np.radians([90.0, 0.0, 0.0, 0.0])
    >>> u = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], -1)
    >>> round(float(crlb_3d_m(u, np.full(4, 0.01))), 6)
    16.329932
    """
    w = np.asarray(psi_per_m2, dtype=float)  # pragma: no mutate (§2.3-1)
    n_links = np.count_nonzero(w > 0, axis=-1)  # pragma: no mutate (§2.3-5)
    return crlb_3d_from_sums(fisher_sums(unit_vectors, w), n_links)
