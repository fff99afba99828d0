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

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "fisher_sums",
    "fisher_matrix",
    "crlb_3d_from_sums",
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
    u = np.asarray(unit_vectors, dtype=float)
    w = np.asarray(psi_per_m2, dtype=float)
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    wx, wy, wz = w * ux, w * uy, w * uz
    return np.stack(
        [
            _sum_last_axis(w),
            _sum_last_axis(wx),
            _sum_last_axis(wy),
            _sum_last_axis(wz),
            _sum_last_axis(wx * ux),
            _sum_last_axis(wy * uy),
            _sum_last_axis(wz * uz),
            _sum_last_axis(wx * uy),
            _sum_last_axis(wx * uz),
            _sum_last_axis(wy * uz),
        ],
        axis=-1,
    )


#: Longest last axis that :func:`_sum_last_axis` adds slice by slice (numpy's per-row
#: overhead is amortised over longer rows), and the rows it adds per block (cache-sized).
_SLICED_SUM_MAX = 16
_SLICED_SUM_BLOCK = 4096


def _sum_last_axis(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a.sum(axis=-1)``, bit for bit, faster when the last axis is short.

    numpy reduces each row of a contiguous last axis with its pairwise summation: for ``n < 8``
    terms a left-to-right sum, for ``8 <= n <= 128`` eight interleaved partial sums combined as
    ``((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))`` and then the ``n % 8`` leftover
    terms, all added to the identity ``0.0``. Over many short rows (candidates x receivers x a
    few links) numpy pays a call per row; the same additions done across rows, one slice of
    the last axis at a time (in cache-sized blocks of rows), give the same bits in a handful of
    vectorised operations (``tests/test_fast_paths.py`` checks this against ``a.sum(-1)``,
    signed zeros included). Arrays that are not C-contiguous, rows longer than
    :data:`_SLICED_SUM_MAX` and small batches go to ``a.sum(-1)``.
    """
    n = a.shape[-1] if a.ndim else 0
    rows = a.size // n if n else 0
    # Rows that numpy would not reduce contiguously, or too few to pay: numpy itself.
    if n == 0 or n > _SLICED_SUM_MAX or rows < 64 * n or not a.flags.c_contiguous:
        return a.sum(axis=-1)
    flat = a.reshape(rows, n)
    out = np.empty(rows)
    for start in range(0, rows, _SLICED_SUM_BLOCK):
        block = flat[start : start + _SLICED_SUM_BLOCK]
        if n < 8:
            res = -0.0 + block[:, 0]
            for i in range(1, n):
                res += block[:, i]
        else:
            r = [block[:, j].copy() for j in range(8)]
            top = n - n % 8
            for i in range(8, top, 8):
                for j in range(8):
                    r[j] += block[:, i + j]
            res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
            for i in range(top, n):
                res += block[:, i]
        np.add(0.0, res, out=out[start : start + len(block)])
    return out.reshape(a.shape[:-1])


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
    u = np.asarray(unit_vectors, dtype=float)
    h = np.concatenate([-u, np.ones(u.shape[:-1] + (1,))], axis=-1)
    return np.einsum("...k,...ki,...kj->...ij", np.asarray(psi_per_m2, dtype=float), h, h)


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
    s = np.asarray(sums, dtype=float)
    c = s[..., _C]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_c = np.where(c > 0, 1.0 / c, 0.0)
        bx, by, bz = s[..., _BX], s[..., _BY], s[..., _BZ]
        s00 = s[..., _AXX] - bx * bx * inv_c
        s11 = s[..., _AYY] - by * by * inv_c
        s22 = s[..., _AZZ] - bz * bz * inv_c
        s01 = s[..., _AXY] - bx * by * inv_c
        s02 = s[..., _AXZ] - bx * bz * inv_c
        s12 = s[..., _AYZ] - by * bz * inv_c
        m00 = s11 * s22 - s12 * s12
        m11 = s00 * s22 - s02 * s02
        m22 = s00 * s11 - s01 * s01
        det = s00 * m00 - s01 * (s01 * s22 - s12 * s02) + s02 * (s01 * s12 - s11 * s02)
        trace = s00 + s11 + s22
        observable = (
            (np.asarray(n_links) >= MIN_LINKS)
            & (c > 0)
            & (det > SINGULAR_RELATIVE_DET * (trace / 3.0) ** 3)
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
    w = np.asarray(psi_per_m2, dtype=float)
    return crlb_3d_from_sums(fisher_sums(unit_vectors, w), np.count_nonzero(w > 0, axis=-1))
