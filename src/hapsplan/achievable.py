"""Closed-form achievable accuracy beside the bound, with one receiver clock per GNSS system.

The CRLB of :mod:`hapsplan.crlb` describes an estimator that knows every link's error density
and is efficient; a receiver that fits its pseudoranges with a weighted least squares does not
reach it when NLOS errors are non-Gaussian. This module gives, as cheaply as the CRLB and for
whole batches (candidates x receivers x links), the linearised error of two such receivers
(``docs/achievable.md``):

* :func:`wls_rms_m`, the mean-corrected WLS: each link's NLOS mixture mean ``mu_k`` is
  subtracted and the link is weighted by ``1 / V_k`` (``V_k`` the LOS variance or the NLOS
  mixture variance). It is unbiased and its 3D RMS error is
  ``sqrt(tr [(H^T V^-1 H)^-1]_pos)`` (``docs/achievable.md`` Sec. 2);
* :func:`naive_bias_m` (and :func:`naive_bias_from_sums`), a WLS that ignores the NLOS mean:
  its position bias is ``[(H^T W H)^-1 H^T W mu]_pos`` and its RMS error
  ``sqrt(|bias|^2 + tr [G V G^T])`` (Sec. 3);

and :func:`crlb_multi_clock_m`, the CRLB with one clock per system (Sec. 1).

The state is the position and one clock per GNSS system that has a link
``theta = [x, y, z, c b_1, ..., c b_S]``; link ``k`` of system ``s(k)`` has the design row
``h_k = [-u_k^T, e_{s(k)}^T]``. Each link touches one clock, so the clock block of
``H^T W H`` is diagonal and the clocks are eliminated in closed form: with the weighted mean
``ubar_s = sum_{k in s} w_k u_k / sum_{k in s} w_k`` of each system's unit vectors, the position
block of ``(H^T W H)^-1`` is ``S^-1`` with

    S = sum_k w_k (u_k - ubar_{s(k)}) (u_k - ubar_{s(k)})^T,                     (1)

the sum over systems of each system's own Schur complement ``A_s - b_s b_s^T / c_s``. One
system gives the 4-state matrix of :func:`hapsplan.crlb.crlb_3d_from_sums`. Every receiver is
unobservable (``inf``) with fewer links than states (``3 +`` systems with a link) or when
``det S <= 1e-12 (tr S / 3)^3``, the rule of :mod:`hapsplan.crlb`.

Frames: any Cartesian frame (ECEF, or the city's or each receiver's ENU); traces and norms do
not depend on it, the bias vector is returned in the frame of the unit vectors.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan.crlb import (
    MIN_LINKS,
    SINGULAR_RELATIVE_DET,
    crlb_3d_from_sums,
    fisher_sums,
)
from hapsplan.errors import Gaussian, GaussianMixture

__all__ = [
    "ReducedGeometry",
    "reduced_geometry",
    "system_fisher_sums",
    "crlb_from_system_sums",
    "crlb_multi_clock_m",
    "wls_rms_m",
    "naive_bias_m",
    "NaiveError",
    "system_bias_sums",
    "naive_bias_from_sums",
    "error_moments",
]


class ReducedGeometry(NamedTuple):
    """The clock-eliminated normal equations of a batch of receivers (eq. (1)).

    Attributes
    ----------
    centered_unit : (..., L, 3) float
        ``u_k - ubar_{s(k)}``, zero on invalid links.
    weight : (..., L) float
        Link weights ``w_k`` [1/m^2], zero on invalid links.
    inverse : (..., 3, 3) float
        ``S^-1`` [m^2] (position block of ``(H^T W H)^-1``); ``nan`` where unobservable.
    observable : (...) bool
        Enough links for the states in use and a non-singular ``S``.
    """

    centered_unit: NDArray[np.float64]
    weight: NDArray[np.float64]
    inverse: NDArray[np.float64]
    observable: NDArray[np.bool_]


def _prepare(
    unit_vectors: ArrayLike,
    weight_per_m2: ArrayLike,
    valid: ArrayLike | None,
    system_index: ArrayLike | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    u = np.asarray(unit_vectors, dtype=float)
    if u.ndim < 2 or u.shape[-1] != 3:
        raise ValueError(f"unit_vectors must be (..., L, 3), got shape {u.shape}")
    w = np.broadcast_to(np.asarray(weight_per_m2, dtype=float), u.shape[:-1])
    ok = w > 0
    if valid is not None:
        ok = ok & np.broadcast_to(np.asarray(valid, dtype=bool), u.shape[:-1])
    w = np.where(ok, w, 0.0)
    if system_index is None:
        sys_idx = np.zeros(u.shape[:-1], dtype=np.int64)
    else:
        sys_idx = np.broadcast_to(np.asarray(system_index), u.shape[:-1]).astype(np.int64)
        if sys_idx.size and sys_idx.min() < 0:
            raise ValueError("system_index must be >= 0")
    return u, w, sys_idx


def _inverse_3x3(s: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Adjugate inverse of symmetric 3 x 3 matrices and the singular-geometry test."""
    s00, s11, s22 = s[..., 0, 0], s[..., 1, 1], s[..., 2, 2]
    s01, s02, s12 = s[..., 0, 1], s[..., 0, 2], s[..., 1, 2]
    m00 = s11 * s22 - s12 * s12
    m11 = s00 * s22 - s02 * s02
    m22 = s00 * s11 - s01 * s01
    m01 = s02 * s12 - s01 * s22
    m02 = s01 * s12 - s02 * s11
    m12 = s01 * s02 - s00 * s12
    det = s00 * m00 + s01 * m01 + s02 * m02
    trace = s00 + s11 + s22
    ok = (trace > 0) & (det > SINGULAR_RELATIVE_DET * (trace / 3.0) ** 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_det = np.where(ok, 1.0 / np.where(ok, det, 1.0), np.nan)
    adj = np.stack(
        [
            np.stack([m00, m01, m02], axis=-1),
            np.stack([m01, m11, m12], axis=-1),
            np.stack([m02, m12, m22], axis=-1),
        ],
        axis=-2,
    )
    return adj * inv_det[..., None, None], ok


def reduced_geometry(
    unit_vectors: ArrayLike,
    weight_per_m2: ArrayLike,
    valid: ArrayLike | None = None,
    system_index: ArrayLike | None = None,
) -> ReducedGeometry:
    """Eliminate one clock per system from the weighted normal equations (eq. (1)).

    Parameters
    ----------
    unit_vectors : (..., L, 3) float
        Unit line-of-sight vectors, receiver to source, any Cartesian frame.
    weight_per_m2 : (..., L) float
        Link weights [1/m^2] (``psi`` for the CRLB, ``1 / V`` for the WLS); ``<= 0`` marks an
        unused link.
    valid : (..., L) bool, optional
        Which links are used (default: every link with a positive weight).
    system_index : (..., L) int, optional
        GNSS system of each link, ``>= 0`` (default: one system, one clock). HAPS synchronised
        to a system carry its index; HAPS with their own time carry an index of their own.

    Returns
    -------
    ReducedGeometry
    """
    u, w, sys_idx = _prepare(unit_vectors, weight_per_m2, valid, system_index)
    n_sys = _n_systems(sys_idx, None)
    ubar_link = np.zeros_like(u)
    states = np.full(u.shape[:-2], 3, dtype=np.int64)
    for s in range(n_sys):  # a loop over systems (a handful), not over receivers
        in_s = np.where(sys_idx == s, w, 0.0)
        c_s = in_s.sum(axis=-1)
        has = c_s > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            ubar = np.einsum("...l,...li->...i", in_s, u) / np.where(has, c_s, 1.0)[..., None]
        ubar_link = np.where((in_s > 0)[..., None], ubar[..., None, :], ubar_link)
        states = states + has
    d = np.where((w > 0)[..., None], u - ubar_link, 0.0)
    wd = w[..., None] * d
    s_mat = np.einsum("...li,...lj->...ij", wd, d)
    inverse, ok = _inverse_3x3(s_mat)
    observable = ok & (np.count_nonzero(w > 0, axis=-1) >= states)
    inverse = np.where(observable[..., None, None], inverse, np.nan)
    return ReducedGeometry(d, w, inverse, observable)


def _trace_rms(inverse: NDArray[np.float64], observable: NDArray[np.bool_]) -> NDArray[np.float64]:
    tr = inverse[..., 0, 0] + inverse[..., 1, 1] + inverse[..., 2, 2]
    with np.errstate(invalid="ignore"):
        return np.where(observable, np.sqrt(np.where(observable, tr, 0.0)), np.inf)


def system_fisher_sums(
    unit_vectors: ArrayLike,
    weight_per_m2: ArrayLike,
    system_index: ArrayLike | None = None,
    n_systems: int | None = None,
) -> NDArray[np.float64]:
    """The ten-number link summary of :func:`hapsplan.crlb.fisher_sums`, one per system.

    Sums of link sets add system by system, so the satellites' share can be computed once per
    receiver and each HAPS candidate's share added, as for the single-clock CRLB.

    Parameters
    ----------
    unit_vectors : (..., L, 3) float
        Unit line-of-sight vectors, receiver to source (any Cartesian frame).
    weight_per_m2 : (..., L) float
        Link weights [1/m^2] (``psi`` or ``1 / V``); 0 marks an unused link.
    system_index : (..., L) int, optional
        System (clock) of each link, ``0 .. n_systems - 1`` (default: all 0).
    n_systems : int, optional
        Number of systems ``S`` (default: ``max(system_index) + 1``).

    Returns
    -------
    (..., S, 10) float
        ``fisher_sums`` of the links of each system.
    """
    u, w, sys_idx = _prepare(unit_vectors, weight_per_m2, None, system_index)
    n_sys = _n_systems(sys_idx, n_systems)
    onehot = sys_idx[..., None, :] == np.arange(n_sys)[:, None]  # (..., S, L)
    return fisher_sums(u[..., None, :, :], np.where(onehot, w[..., None, :], 0.0))


def _n_systems(sys_idx: NDArray[np.int64], n_systems: int | None) -> int:
    found = int(sys_idx.max()) + 1 if sys_idx.size else 1
    if n_systems is None:
        return found
    if n_systems < found:
        raise ValueError(f"system_index reaches {found - 1} but n_systems is {n_systems}")
    return int(n_systems)


def crlb_from_system_sums(sums: ArrayLike, n_links: ArrayLike) -> NDArray[np.float64]:
    """3D CRLB over position and one clock per system from per-system summaries (eq. (1)).

    ``S = sum_s (A_s - b_s b_s^T / c_s)`` over the systems with information (``c_s > 0``); the
    fix needs ``3 +`` (systems in use) links. With one system this is exactly
    :func:`hapsplan.crlb.crlb_3d_from_sums` (it is called).

    Parameters
    ----------
    sums : (..., S, 10) float
        Output of :func:`system_fisher_sums` (several link sets may be added first).
    n_links : (...) int
        Number of links with information behind ``sums``, all systems together.

    Returns
    -------
    (...) float
        3D CRLB [m]; ``inf`` where unobservable.
    """
    s = np.asarray(sums, dtype=float)
    n = np.asarray(n_links)
    if s.shape[-2] == 1:
        return crlb_3d_from_sums(s[..., 0, :], n)
    c = s[..., 0]
    used = c > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_c = np.where(used, 1.0 / np.where(used, c, 1.0), 0.0)
    b = s[..., 1:4]
    tot = s.sum(axis=-2)
    corr = np.einsum("...s,...si,...sj->...ij", inv_c, b, b)
    a = np.stack(
        [
            np.stack([tot[..., 4], tot[..., 7], tot[..., 8]], axis=-1),
            np.stack([tot[..., 7], tot[..., 5], tot[..., 9]], axis=-1),
            np.stack([tot[..., 8], tot[..., 9], tot[..., 6]], axis=-1),
        ],
        axis=-2,
    )
    inverse, ok = _inverse_3x3(a - corr)
    observable = ok & (n >= 3 + used.sum(axis=-1)) & (n >= MIN_LINKS)
    return _trace_rms(inverse, observable)


def crlb_multi_clock_m(
    unit_vectors: ArrayLike,
    psi_per_m2: ArrayLike,
    system_index: ArrayLike | None = None,
    valid: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """3D CRLB with one receiver clock per GNSS system (``docs/achievable.md`` Sec. 1).

    Parameters
    ----------
    unit_vectors : (..., L, 3) float
        Unit line-of-sight vectors, receiver to source (any Cartesian frame).
    psi_per_m2 : (..., L) float
        Fisher information of each link's pseudorange error [1/m^2] (paper eq. (5)); ``0``
        marks an unused link.
    system_index : (..., L) int, optional
        System (clock) of each link; default one clock, which gives
        :func:`hapsplan.crlb.crlb_3d_m` (to rounding).
    valid : (..., L) bool, optional
        Which links are used (default: those with ``psi > 0``).

    Returns
    -------
    (...) float
        ``sqrt(tr [I^-1]_pos)`` [m] over position and one clock per system with a link;
        ``inf`` where unobservable.
    """
    u, w, sys_idx = _prepare(unit_vectors, psi_per_m2, valid, system_index)
    sums = system_fisher_sums(u, w, sys_idx)
    return crlb_from_system_sums(sums, np.count_nonzero(w > 0, axis=-1))


def wls_rms_m(
    unit_vectors: ArrayLike,
    variance_m2: ArrayLike,
    valid: ArrayLike | None = None,
    system_index: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """3D RMS error of the mean-corrected WLS (``docs/achievable.md`` Sec. 2).

    The receiver subtracts each link's error mean (the NLOS mixture mean, 0 for LOS) and weights
    the link by ``1 / V_k``; linearised, its error is zero-mean with covariance
    ``(H^T V^-1 H)^-1`` (the best linear unbiased estimator [1]_, Ch. 6), so the RMS 3D error
    is ``sqrt(tr [(H^T V^-1 H)^-1]_pos)``. It equals the CRLB where every link is Gaussian.

    Parameters
    ----------
    unit_vectors : (..., L, 3) float
        Unit line-of-sight vectors, receiver to source (any Cartesian frame).
    variance_m2 : (..., L) float
        Error variance of each link [m^2]: ``sigma^2`` for LOS, the mixture variance
        (:attr:`hapsplan.errors.GaussianMixture.variance_m2`) for NLOS; ``inf`` or ``<= 0``
        marks an unused link.
    valid : (..., L) bool, optional
        Which links are used (default: every link with a finite positive variance).
    system_index : (..., L) int, optional
        System (clock) of each link (default: one clock).

    Returns
    -------
    (...) float
        RMS 3D error [m]; ``inf`` where unobservable.

    References
    ----------
    .. [1] S. M. Kay, *Fundamentals of Statistical Signal Processing: Estimation Theory*,
           Prentice Hall, 1993.
    """
    geo = reduced_geometry(unit_vectors, _inverse_variance(variance_m2), valid, system_index)
    return _trace_rms(geo.inverse, geo.observable)


def _inverse_variance(variance_m2: ArrayLike) -> NDArray[np.float64]:
    v = np.asarray(variance_m2, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((v > 0) & np.isfinite(v), 1.0 / np.where(v > 0, v, 1.0), 0.0)


class NaiveError(NamedTuple):
    """Linearised error of a WLS that ignores the NLOS mean (:func:`naive_bias_m`).

    Attributes
    ----------
    bias_m : (..., 3) float
        Position bias in the frame of the unit vectors [m]; ``nan`` where unobservable.
    bias_norm_m : (...) float
        Its norm [m]; ``inf`` where unobservable.
    rms_m : (...) float
        RMS 3D error ``sqrt(|bias|^2 + tr cov)`` [m]; ``inf`` where unobservable.
    """

    bias_m: NDArray[np.float64]
    bias_norm_m: NDArray[np.float64]
    rms_m: NDArray[np.float64]


def naive_bias_m(
    unit_vectors: ArrayLike,
    variance_m2: ArrayLike,
    mean_m: ArrayLike,
    valid: ArrayLike | None = None,
    system_index: ArrayLike | None = None,
    weight_per_m2: ArrayLike | None = None,
) -> NaiveError:
    """Bias and RMS error of a WLS that does not subtract the NLOS mean (``docs/achievable.md``).

    The estimator weights link ``k`` by ``w_k`` (default ``1 / V_k``, the weights of
    :func:`wls_rms_m`) and fits the raw pseudoranges. Linearised, its position error is
    ``G eps`` with ``G = [(H^T W H)^-1 H^T W]_pos``, whose ``k``-th column is
    ``-w_k S^-1 (u_k - ubar_{s(k)})`` (eq. (1)). So

        bias = G mu,     cov = sum_k V_k G_k G_k^T,     rms = sqrt(|bias|^2 + tr cov),

    and with ``w = 1 / V`` the covariance is that of :func:`wls_rms_m`. The part of ``mu`` common
    to every link of a system is absorbed by its clock (``sum_{k in s} G_k = 0``).

    Parameters
    ----------
    unit_vectors : (..., L, 3) float
        Unit line-of-sight vectors, receiver to source (any Cartesian frame).
    variance_m2 : (..., L) float
        Error variance of each link [m^2] (LOS ``sigma^2``, NLOS mixture variance); ``inf`` or
        ``<= 0`` marks an unused link.
    mean_m : (..., L) float
        Error mean of each link [m] (NLOS mixture mean; 0 for zero-mean LOS).
    valid : (..., L) bool, optional
        Which links are used (default: every link with a finite positive variance).
    system_index : (..., L) int, optional
        System (clock) of each link (default: one clock).
    weight_per_m2 : (..., L) float, optional
        The estimator's weights [1/m^2] (default ``1 / V``; ones give unweighted least squares).

    Returns
    -------
    NaiveError
        ``bias_m`` (..., 3), ``bias_norm_m`` (...), ``rms_m`` (...).
    """
    inv_v = _inverse_variance(variance_m2)
    use = inv_v > 0 if valid is None else (inv_v > 0) & np.asarray(valid, dtype=bool)
    w = inv_v if weight_per_m2 is None else np.asarray(weight_per_m2, dtype=float)
    geo = reduced_geometry(unit_vectors, np.where(use, w, 0.0), None, system_index)
    mu = np.where(use, np.asarray(mean_m, dtype=float), 0.0)
    var = np.where(use, np.asarray(variance_m2, dtype=float), 0.0)
    wd = geo.weight[..., None] * geo.centered_unit  # (..., L, 3)
    bias = -np.einsum("...ij,...j->...i", geo.inverse, np.einsum("...l,...li->...i", mu, wd))
    inner = np.einsum("...l,...li,...lj->...ij", var, wd, wd)
    cov = geo.inverse @ inner @ geo.inverse
    tr = cov[..., 0, 0] + cov[..., 1, 1] + cov[..., 2, 2]
    ok = geo.observable
    norm = np.sqrt(np.sum(bias * bias, axis=-1))
    with np.errstate(invalid="ignore"):
        rms = np.sqrt(np.where(ok, norm * norm + tr, 0.0))
    return NaiveError(
        np.where(ok[..., None], bias, np.nan),
        np.where(ok, norm, np.inf),
        np.where(ok, rms, np.inf),
    )


def system_bias_sums(
    unit_vectors: ArrayLike,
    weight_per_m2: ArrayLike,
    mean_m: ArrayLike,
    system_index: ArrayLike | None = None,
    n_systems: int | None = None,
) -> NDArray[np.float64]:
    """Per-system sums ``(sum w mu, sum w mu u)`` that, with :func:`system_fisher_sums`, give the
    naive bias of eq. (3) of ``docs/achievable.md``; like those, they add over link sets.

    Parameters
    ----------
    unit_vectors : (..., L, 3) float
        Unit line-of-sight vectors, receiver to source.
    weight_per_m2 : (..., L) float
        The estimator's link weights [1/m^2]; 0 marks an unused link.
    mean_m : (..., L) float
        Error mean of each link [m].
    system_index : (..., L) int, optional
        System (clock) of each link (default: all 0).
    n_systems : int, optional
        Number of systems ``S`` (default: ``max(system_index) + 1``).

    Returns
    -------
    (..., S, 4) float
        ``(sum w mu, sum w mu u_x, sum w mu u_y, sum w mu u_z)`` over each system's links.
    """
    u, w, sys_idx = _prepare(unit_vectors, weight_per_m2, None, system_index)
    n_sys = _n_systems(sys_idx, n_systems)
    wm = w * np.broadcast_to(np.asarray(mean_m, dtype=float), w.shape)
    wm_s = np.where(sys_idx[..., None, :] == np.arange(n_sys)[:, None], wm[..., None, :], 0.0)
    return np.concatenate(
        [wm_s.sum(axis=-1)[..., None], np.einsum("...sl,...li->...si", wm_s, u)], axis=-1
    )


def naive_bias_from_sums(
    sums: ArrayLike,
    bias_sums: ArrayLike,
    n_links: ArrayLike,
    variance_sums: ArrayLike | None = None,
) -> NaiveError:
    """:func:`naive_bias_m` from per-system summaries, for batches.

    ``bias = -S^-1 sum_s (sum_{k in s} w mu u - ubar_s sum_{k in s} w mu)`` with ``S`` of eq.
    (1) of the weights ``w``, and ``rms = sqrt(|bias|^2 + tr cov)``. For ``w = 1 / V`` the
    covariance is ``S^-1``; for other weights it is ``S^-1 M S^-1`` with

        M = sum_s (A'_s - ubar_s b'_s^T - b'_s ubar_s^T + c'_s ubar_s ubar_s^T),

    ``(c', b', A')`` the ten-number summaries of the links with weights ``V w^2``
    (``variance_sums``), which add over link sets like the others.

    Parameters
    ----------
    sums : (..., S, 10) float
        :func:`system_fisher_sums` with the estimator's weights ``w`` (``1 / V`` by default).
    bias_sums : (..., S, 4) float
        :func:`system_bias_sums` with the same weights.
    n_links : (...) int
        Number of links used, all systems together.
    variance_sums : (..., S, 10) float, optional
        :func:`system_fisher_sums` with weights ``V w^2``; omitted: ``w = 1 / V``.

    Returns
    -------
    NaiveError
    """
    s = np.asarray(sums, dtype=float)
    q = np.asarray(bias_sums, dtype=float)
    c = s[..., 0]
    used = c > 0
    inv_c = np.where(used, 1.0 / np.where(used, c, 1.0), 0.0)
    b = s[..., 1:4]
    tot = s.sum(axis=-2)
    a = np.stack(
        [
            np.stack([tot[..., 4], tot[..., 7], tot[..., 8]], axis=-1),
            np.stack([tot[..., 7], tot[..., 5], tot[..., 9]], axis=-1),
            np.stack([tot[..., 8], tot[..., 9], tot[..., 6]], axis=-1),
        ],
        axis=-2,
    )
    s_mat = a - np.einsum("...s,...si,...sj->...ij", inv_c, b, b)
    inverse, ok = _inverse_3x3(s_mat)
    ok = ok & (np.asarray(n_links) >= 3 + used.sum(axis=-1))
    g = (q[..., 1:4] - b * (q[..., 0] * inv_c)[..., None]).sum(axis=-2)
    bias = -np.einsum("...ij,...j->...i", np.where(ok[..., None, None], inverse, 0.0), g)
    norm = np.sqrt(np.sum(bias * bias, axis=-1))
    if variance_sums is None:
        tr = _trace_rms(inverse, ok) ** 2
    else:
        tr = _sandwich_trace(np.asarray(variance_sums, dtype=float), b * inv_c[..., None], inverse)
        tr = np.where(ok, tr, np.inf)
    with np.errstate(invalid="ignore"):
        rms = np.sqrt(np.where(ok, norm * norm + np.where(ok, tr, 0.0), 0.0))
    return NaiveError(
        np.where(ok[..., None], bias, np.nan),
        np.where(ok, norm, np.inf),
        np.where(ok, rms, np.inf),
    )


def _sandwich_trace(
    var_sums: NDArray[np.float64], ubar: NDArray[np.float64], inverse: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``tr [S^-1 M S^-1]`` with ``M`` built from the ``V w^2`` summaries and each ``ubar_s``."""
    c2 = var_sums[..., 0]
    b2 = var_sums[..., 1:4]
    a2 = np.stack(
        [
            np.stack([var_sums[..., 4], var_sums[..., 7], var_sums[..., 8]], axis=-1),
            np.stack([var_sums[..., 7], var_sums[..., 5], var_sums[..., 9]], axis=-1),
            np.stack([var_sums[..., 8], var_sums[..., 9], var_sums[..., 6]], axis=-1),
        ],
        axis=-2,
    )
    cross = ubar[..., :, None] * b2[..., None, :]
    m = (
        a2
        - cross
        - np.swapaxes(cross, -1, -2)
        + c2[..., None, None] * (ubar[..., :, None] * ubar[..., None, :])
    )
    inv = np.nan_to_num(inverse)
    cov = inv @ m.sum(axis=-3) @ inv
    return cov[..., 0, 0] + cov[..., 1, 1] + cov[..., 2, 2]


def error_moments(model: Gaussian | GaussianMixture) -> tuple[float, float]:
    """Mean [m] and variance [m^2] of a pseudorange error model (the ``mu`` and ``V`` above)."""
    if isinstance(model, Gaussian):
        return float(model.mean_m), float(model.sigma_m**2)
    if isinstance(model, GaussianMixture):
        return float(np.dot(model.weights, model.means_m)), float(model.variance_m2)
    raise TypeError(f"error_moments needs a Gaussian or GaussianMixture, got {model!r}")
