"""Monte-Carlo positioning: what receivers achieve with the configured pseudorange errors.

Pseudoranges ``rho_k = |s_k - p| + c b_{s(k)} + eps_k`` are drawn with the error model of each
link (:mod:`hapsplan.errors`; the receiver knows which links are LOS and NLOS) and solved on the
full non-linear model by three estimators (``docs/achievable.md`` Sec. 4):

* ``"ml"``: maximum likelihood on the exact Gaussian-mixture likelihood, by expectation-
  maximisation with one Gauss-Newton step per M-step (iteratively reweighted least squares),
  from several starts, keeping the start with the largest likelihood;
* ``"wls"``: the mean-corrected WLS, each link's error mean subtracted and weights ``1 / V``
  (:func:`hapsplan.achievable.wls_rms_m` is its linearised RMS error);
* ``"naive"``: a least squares that ignores the error means, weights ``1 / V`` by default
  (``"inverse_variance"``) or ``1`` (``"unweighted"``)
  (:func:`hapsplan.achievable.naive_bias_m` is its linearised bias and RMS).

The state is the position and one clock per system (``system_index``); the true clocks are 0,
which no estimator can tell from any other value. Everything is vectorised over trials x
receivers x links; the only Python loops run over iterations, starts, error models and systems.
Memory is about ``trials x receivers x links x (mixture components + 12)`` doubles.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan.achievable import reduced_geometry
from hapsplan.errors import ErrorModel, Gaussian, GaussianMixture

__all__ = [
    "EstimatorStats",
    "LinkModelTable",
    "draw_errors",
    "solve_wls",
    "solve_ml",
    "solve_ml_multistart",
    "simulate_positioning",
    "ESTIMATORS",
]

#: The estimators of :func:`simulate_positioning`, in order.
ESTIMATORS = ("ml", "wls", "naive")
#: Gauss-Newton iterations of the least-squares estimators (from the true position the
#: non-linear fix converges to double precision in three; see tests/test_positioning.py).
GN_ITERATIONS = 5
#: Most EM iterations of the maximum-likelihood estimator, per start.
ML_ITERATIONS = 60
#: An EM solution has converged when its position step stays below this for
#: ``_CHECK_EVERY`` iterations [m]; converged solutions leave the iterations.
ML_TOLERANCE_M = 1e-4
_CHECK_EVERY = 5
#: Over-relaxation of the EM steps after the first ``_RELAX_AFTER`` iterations.
ML_RELAXATION = 1.5
_RELAX_AFTER = 3


@dataclass(frozen=True)
class LinkModelTable:
    """Error models as padded arrays, one row per model (Gaussians as one-component mixtures).

    Attributes
    ----------
    means_m, sigmas_m : (M, J) float
        Component means and standard deviations [m] (padding: mean 0, sigma 1).
    log_weights : (M, J) float
        Log component weights (padding: ``-inf``).
    mean_m, variance_m2 : (M,) float
        Mean [m] and variance [m^2] of each model.
    """

    means_m: NDArray[np.float64]
    sigmas_m: NDArray[np.float64]
    log_weights: NDArray[np.float64]
    mean_m: NDArray[np.float64]
    variance_m2: NDArray[np.float64]

    @classmethod
    def from_models(cls, models: Sequence[ErrorModel]) -> LinkModelTable:
        """Tabulate ``models`` (:class:`~hapsplan.errors.Gaussian` or ``GaussianMixture``)."""
        mixtures = []
        for m in models:
            if isinstance(m, Gaussian):
                mixtures.append(m.as_mixture())
            elif isinstance(m, GaussianMixture):
                mixtures.append(m)
            else:
                raise TypeError(f"an error model must be a Gaussian or GaussianMixture, got {m!r}")
        if not mixtures:
            raise ValueError("at least one error model is needed")
        n_comp = max(len(m.means_m) for m in mixtures)
        means = np.zeros((len(mixtures), n_comp))
        sigmas = np.ones((len(mixtures), n_comp))
        logw = np.full((len(mixtures), n_comp), -np.inf)
        for i, m in enumerate(mixtures):
            j = len(m.means_m)
            means[i, :j], sigmas[i, :j] = m.means_m, m.sigmas_m
            with np.errstate(divide="ignore"):
                logw[i, :j] = np.log(np.asarray(m.weights))
        w = np.exp(logw)
        mean = np.sum(w * means, axis=1)
        var = np.sum(w * (sigmas**2 + (means - mean[:, None]) ** 2), axis=1)
        return cls(means, sigmas, logw, mean, var)


@dataclass(frozen=True)
class EstimatorStats:
    """Per-receiver Monte-Carlo statistics of one estimator.

    Attributes
    ----------
    error_m : (T, R, 3) float
        Position error of every trial, in the frame of the inputs [m].
    rmse_m : (R,) float
        ``sqrt(mean |e|^2)`` [m]; ``inf`` for unobservable receivers.
    bias_m : (R, 3) float
        Mean error vector [m]; ``nan`` for unobservable receivers.
    bias_norm_m, median_m, p95_m : (R,) float
        Norm of the bias, median and 95th percentile of ``|e|`` [m].
    """

    error_m: NDArray[np.float64]
    rmse_m: NDArray[np.float64]
    bias_m: NDArray[np.float64]
    bias_norm_m: NDArray[np.float64]
    median_m: NDArray[np.float64]
    p95_m: NDArray[np.float64]

    @classmethod
    def from_errors(
        cls, error_m: NDArray[np.float64], observable: NDArray[np.bool_]
    ) -> EstimatorStats:
        """Statistics over trials (axis 0) of errors ``(T, R, 3)``."""
        e = np.where(observable[None, :, None], error_m, np.nan)
        norm = np.sqrt(np.sum(e * e, axis=-1))
        bias = e.mean(axis=0)
        return cls(
            error_m=e,
            rmse_m=np.where(observable, np.sqrt(np.mean(norm * norm, axis=0)), np.inf),
            bias_m=bias,
            bias_norm_m=np.where(observable, np.sqrt(np.sum(bias * bias, axis=-1)), np.inf),
            median_m=np.where(observable, np.median(norm, axis=0), np.inf),
            p95_m=np.where(observable, np.percentile(norm, 95, axis=0), np.inf),
        )


def draw_errors(
    models: Sequence[ErrorModel],
    model_index: ArrayLike,
    rng: np.random.Generator,
    n_trials: int,
) -> NDArray[np.float64]:
    """Draw pseudorange errors for ``n_trials`` independent epochs.

    Parameters
    ----------
    models : sequence of ErrorModel
        The error models.
    model_index : (R, L) int
        Model of each link, ``-1`` for unused links (which get 0).
    rng : numpy.random.Generator
        The random source; draws are made model by model, in order.
    n_trials : int
        Number of trials ``T`` >= 1.

    Returns
    -------
    (T, R, L) float
        Errors [m].
    """
    idx = np.asarray(model_index)
    if n_trials < 1:
        raise ValueError(f"n_trials must be >= 1, got {n_trials}")
    eps = np.zeros((n_trials,) + idx.shape)
    for m, model in enumerate(models):
        mask = idx == m
        count = int(mask.sum())
        if count == 0:
            continue
        mix = model.as_mixture() if isinstance(model, Gaussian) else model
        eps[:, mask] = mix.sample(rng, n_trials * count).reshape(n_trials, count)
    return eps


# Internally every per-link array is laid out links first, (L, T, R), so that the sums over
# a receiver's few links are additions of whole contiguous (T, R) slices instead of numpy's
# per-row reductions of short rows; positions and clocks are (T, R) per component.


def _system_index(system_index: ArrayLike | None, shape: tuple[int, ...]) -> NDArray[np.int64]:
    if system_index is None:
        return np.zeros(shape, dtype=np.int64)
    sys_idx = np.broadcast_to(np.asarray(system_index), shape).astype(np.int64)
    if sys_idx.size and sys_idx.min() < 0:
        raise ValueError("system_index must be >= 0")
    return sys_idx


class _Links:
    """Per-link geometry and clock assignment of R receivers, links first."""

    def __init__(
        self,
        sources_m: NDArray,
        valid: NDArray,
        system_index: NDArray,
        n_systems: int | None = None,
    ) -> None:
        src = np.moveaxis(np.asarray(sources_m, dtype=float), 1, 0)[:, None]  # (L, 1, R, 3)
        self.sx, self.sy, self.sz = src[..., 0], src[..., 1], src[..., 2]
        ok = np.asarray(valid, dtype=bool).T[:, None]  # (L, 1, R)
        sys_idx = np.asarray(system_index).T[:, None]
        n_sys = int(sys_idx[ok].max()) + 1 if ok.any() else 1
        n_sys = n_sys if n_systems is None else n_systems
        self.ok = ok
        self.sys = np.where(ok, sys_idx, 0)
        self.n_sys = n_sys
        self.masks = None if n_sys == 1 else [ok & (self.sys == k) for k in range(n_sys)]

    def residuals(self, rho: NDArray, pos: tuple, clock: NDArray) -> tuple:
        """``rho - |s - p| - c_{s(k)}`` and the unit vectors (components), all (L, T, R)."""
        dx, dy, dz = self.sx - pos[0], self.sy - pos[1], self.sz - pos[2]
        rng = np.sqrt((dx * dx + dy * dy) + dz * dz)
        inv = 1.0 / np.where(rng > 0, rng, 1.0)
        if self.masks is None:
            clk = clock[0]
        else:
            clk = np.take_along_axis(clock, np.broadcast_to(self.sys, rho.shape), axis=0)
        return rho - rng - clk, (dx * inv, dy * inv, dz * inv)

    def increment(self, u: tuple, w: NDArray, y: NDArray) -> tuple:
        """Minimiser of ``sum_k w_k (y_k + u_k . dp - dc_{s(k)})^2`` over ``dp`` and clocks.

        Clocks are eliminated per system (``docs/achievable.md`` eq. (1)) and the 3 x 3 system
        is solved by its adjugate. Returns ``dp`` (3 arrays (T, R)) and ``dc`` (S, T, R);
        ``nan`` where singular.
        """
        w = np.where(self.ok, w, 0.0)
        masks = [None] if self.masks is None else self.masks
        d = [np.zeros(np.broadcast_shapes(w.shape, y.shape)) for _ in range(3)]
        ubars, ybars = [], []
        for m in masks:
            wm = w if m is None else np.where(m, w, 0.0)
            c = wm.sum(axis=0)
            with np.errstate(divide="ignore", invalid="ignore"):
                inv_c = np.where(c > 0, 1.0 / np.where(c > 0, c, 1.0), 0.0)
            ubar = [(wm * ui).sum(axis=0) * inv_c for ui in u]
            ubars.append(ubar)
            ybars.append((wm * y).sum(axis=0) * inv_c)
            for i in range(3):
                d[i] = u[i] - ubar[i] if m is None else np.where(m, u[i] - ubar[i], d[i])
        wd = [w * di for di in d]
        s00 = (wd[0] * d[0]).sum(axis=0)
        s11 = (wd[1] * d[1]).sum(axis=0)
        s22 = (wd[2] * d[2]).sum(axis=0)
        s01 = (wd[0] * d[1]).sum(axis=0)
        s02 = (wd[0] * d[2]).sum(axis=0)
        s12 = (wd[1] * d[2]).sum(axis=0)
        g0, g1, g2 = ((wdi * y).sum(axis=0) for wdi in wd)  # sum_k w_k d_k = 0 per system
        m00 = s11 * s22 - s12 * s12
        m11 = s00 * s22 - s02 * s02
        m22 = s00 * s11 - s01 * s01
        m01 = s02 * s12 - s01 * s22
        m02 = s01 * s12 - s02 * s11
        m12 = s01 * s02 - s00 * s12
        det = s00 * m00 + s01 * m01 + s02 * m02
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_det = np.where(det > 0, -1.0 / det, np.nan)
        dp = (
            (m00 * g0 + m01 * g1 + m02 * g2) * inv_det,
            (m01 * g0 + m11 * g1 + m12 * g2) * inv_det,
            (m02 * g0 + m12 * g1 + m22 * g2) * inv_det,
        )
        dc = np.stack(
            [
                yb + ub[0] * dp[0] + ub[1] * dp[1] + ub[2] * dp[2]
                for ub, yb in zip(ubars, ybars, strict=True)
            ]
        )
        return dp, dc


def _gauss_newton(
    links: _Links,
    rho: NDArray,
    w: NDArray,
    off: NDArray,
    pos: tuple,
    clock: NDArray,
    iterations: int,
) -> tuple[tuple, NDArray]:
    pos = tuple(p.copy() for p in pos)
    clock = clock.copy()
    with np.errstate(invalid="ignore"):
        for _ in range(iterations):
            r, u = links.residuals(rho, pos, clock)
            dp, dc = links.increment(u, w, r - off)
            pos = (pos[0] + dp[0], pos[1] + dp[1], pos[2] + dp[2])
            clock = clock + dc
    return pos, clock


def _links_first(a: ArrayLike, shape: tuple[int, int]) -> NDArray:
    """(R, L) or (T, R, L) per-link values as (L, 1, R) or (L, T, R)."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 0:
        return arr
    if arr.ndim == 2:
        return np.broadcast_to(arr, shape).T[:, None]
    return np.moveaxis(arr, -1, 0)


def _positions(start_m: ArrayLike, n_trials: int, n_rx: int) -> tuple:
    p = np.broadcast_to(np.asarray(start_m, dtype=float), (n_trials, n_rx, 3))
    return (p[..., 0].copy(), p[..., 1].copy(), p[..., 2].copy())


def solve_wls(
    rho_m: ArrayLike,
    sources_m: ArrayLike,
    valid: ArrayLike,
    weight_per_m2: ArrayLike,
    offset_m: ArrayLike,
    start_m: ArrayLike,
    system_index: ArrayLike | None = None,
    iterations: int = GN_ITERATIONS,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gauss-Newton weighted least squares on the non-linear pseudorange model.

    Minimises ``sum_k w_k (rho_k - offset_k - |s_k - p| - c_{s(k)})^2`` over the position and
    one clock per system.

    Parameters
    ----------
    rho_m : (T, R, L) float
        Pseudoranges [m].
    sources_m : (R, L, 3) float
        Source positions [m], same Cartesian frame as ``start_m``.
    valid : (R, L) bool
        Which links are used.
    weight_per_m2, offset_m : (R, L) float or scalar
        Link weights [1/m^2] and the error mean each pseudorange is corrected by [m].
    start_m : (R, 3) or (T, R, 3) float
        Starting position [m]; the clocks start at 0 (they enter linearly).
    system_index : (R, L) int, optional
        System (clock) of each link (default: one clock).
    iterations : int
        Gauss-Newton iterations.

    Returns
    -------
    position_m : (T, R, 3) float
    clock_m : (T, R, S) float
        One clock per system index ``0 .. S - 1`` [m].
    """
    rho = np.moveaxis(np.asarray(rho_m, dtype=float), -1, 0)  # (L, T, R)
    n_links, n_trials, n_rx = rho.shape
    ok = np.asarray(valid, dtype=bool)
    links = _Links(sources_m, ok, _system_index(system_index, ok.shape))
    w = _links_first(weight_per_m2, ok.shape)
    off = _links_first(offset_m, ok.shape)
    pos = _positions(start_m, n_trials, n_rx)
    clock = np.zeros((links.n_sys, n_trials, n_rx))
    pos, clock = _gauss_newton(links, rho, w, off, pos, clock, iterations)
    return np.stack(pos, axis=-1), np.moveaxis(clock, 0, -1)


def _mixture_terms(r: NDArray, params: tuple) -> tuple[NDArray, NDArray, NDArray]:
    """EM weights, offsets and log-likelihood terms of residuals ``r`` (L, T, R).

    ``params`` holds per component ``j`` (each (J, L, 1, R)): ``mu_j``, ``1 / sigma_j``,
    ``log w_j - log sigma_j - log sqrt(2 pi)``, ``1 / sigma_j^2`` and ``mu_j / sigma_j^2``.
    """
    means, inv_sigmas, log_norms, inv_vars, mean_inv_vars = params
    logc = []
    for mu, inv_sg, log_norm in zip(means, inv_sigmas, log_norms, strict=True):
        z = (r - mu) * inv_sg
        logc.append(log_norm - 0.5 * (z * z))
    if len(logc) == 1:
        return np.broadcast_to(inv_vars[0], r.shape), np.broadcast_to(means[0], r.shape), logc[0]
    top = np.maximum(logc[0], logc[1])
    for lc in logc[2:]:
        np.maximum(top, lc, out=top)
    tot = np.zeros_like(r)
    w = np.zeros_like(r)
    wm = np.zeros_like(r)
    for lc, inv_var, mean_inv_var in zip(logc, inv_vars, mean_inv_vars, strict=True):
        e = np.exp(lc - top)
        tot += e
        w += e * inv_var
        wm += e * mean_inv_var
    return w / tot, wm / w, top + np.log(tot)


def _mixture_params(table: LinkModelTable, idx: NDArray) -> tuple:
    """Component constants per link, (J, L, 1, R) each, from model indices (R, L)."""

    def per_link(a: NDArray) -> NDArray:
        return np.moveaxis(a[idx], -1, 0).transpose(0, 2, 1)[:, :, None, :]

    mu, sg = table.means_m, table.sigmas_m
    log_norm = table.log_weights - np.log(sg) - 0.5 * np.log(2 * np.pi)
    return tuple(per_link(a) for a in (mu, 1.0 / sg, log_norm, 1.0 / sg**2, mu / sg**2))


def solve_ml(
    rho_m: ArrayLike,
    sources_m: ArrayLike,
    model_index: ArrayLike,
    table: LinkModelTable,
    starts_m: Sequence[tuple[ArrayLike, ArrayLike]],
    system_index: ArrayLike | None = None,
    iterations: int = ML_ITERATIONS,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Maximum likelihood on the exact mixture likelihood by EM, best of several starts.

    Each iteration computes every link's component responsibilities ``gamma_kj`` at the
    current residual (E-step) and takes one Gauss-Newton step of the weighted least squares
    ``sum_kj gamma_kj (r_k - mu_j)^2 / sigma_j^2`` (M-step), a generalised EM
    (``docs/achievable.md`` Sec. 4).

    Parameters
    ----------
    rho_m : (T, R, L) float
        Pseudoranges [m].
    sources_m : (R, L, 3) float
        Source positions [m].
    model_index : (R, L) int
        Row of ``table`` of each link, ``-1`` for unused links.
    table : LinkModelTable
        The error models.
    starts_m : sequence of (position, clock) pairs
        Starting positions (T, R, 3) or (R, 3) [m] and clocks (T, R, S) [m] (e.g. the
        output of :func:`solve_wls`).
    system_index : (R, L) int, optional
        System (clock) of each link (default: one clock).
    iterations : int
        EM iterations per start.

    Returns
    -------
    position_m : (T, R, 3) float
        The solution of largest likelihood.
    clock_m : (T, R, S) float
        Its clocks [m].
    loglik : (T, R) float
        Its log-likelihood ``sum_k log p_k(r_k)`` (``-inf`` where no start converged).
    """
    rho = np.asarray(rho_m, dtype=float)
    n_trials, n_rx, n_links = rho.shape
    n_b = n_trials * n_rx
    idx = np.asarray(model_index)
    ok = idx >= 0
    sys_idx = _system_index(system_index, ok.shape)
    n_sys = int(sys_idx[ok].max()) + 1 if ok.any() else 1
    # Trials and receivers flattened to one batch axis b = t * R + r, so that solutions that
    # have converged can be dropped from the iterations (every CHECK_EVERY iterations).
    rx_of_b = np.tile(np.arange(n_rx), n_trials)
    src_b = np.asarray(sources_m, dtype=float)[rx_of_b]  # (B, L, 3)
    ok_b, sys_b, idx_b = ok[rx_of_b], sys_idx[rx_of_b], np.where(ok, idx, 0)[rx_of_b]
    rho_b = rho.reshape(n_b, n_links).T[:, None, :]  # (L, 1, B)
    best = np.full((n_b, 3), np.nan)
    best_clock = np.full((n_b, n_sys), np.nan)
    best_ll = np.full(n_b, -np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        for start_pos, start_clock in starts_m:
            p0 = np.broadcast_to(np.asarray(start_pos, float), (n_trials, n_rx, 3))
            c0 = np.broadcast_to(np.asarray(start_clock, float), (n_trials, n_rx, n_sys))
            pos_all = p0.reshape(n_b, 3).copy()
            clock_all = c0.reshape(n_b, n_sys).copy()
            active = np.flatnonzero(np.all(np.isfinite(pos_all), axis=-1))
            for it in range(iterations):
                if it % _CHECK_EVERY == 0:
                    links = _Links(src_b[active], ok_b[active], sys_b[active], n_sys)
                    params = _mixture_params(table, idx_b[active])
                    rho_a = rho_b[..., active]
                    pos = tuple(pos_all[active, i][None] for i in range(3))
                    clock = clock_all[active].T[:, None, :]
                    moved = np.zeros(active.size, dtype=bool)
                r, u = links.residuals(rho_a, pos, clock)
                w, off, _ = _mixture_terms(r, params)
                dp, dc = links.increment(u, w, r - off)
                if it >= _RELAX_AFTER:
                    dp = tuple(ML_RELAXATION * d for d in dp)
                    dc = ML_RELAXATION * dc
                pos = (pos[0] + dp[0], pos[1] + dp[1], pos[2] + dp[2])
                clock = clock + dc
                step = np.sqrt(dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2])[0]
                moved |= ~(step <= ML_TOLERANCE_M)  # nan counts as moving
                if it % _CHECK_EVERY == _CHECK_EVERY - 1 or it == iterations - 1:
                    pos_all[active] = np.stack(pos, axis=-1)[0]
                    clock_all[active] = clock[:, 0, :].T
                    active = active[moved & np.isfinite(step)]
                    if active.size == 0:
                        break
            links = _Links(src_b, ok_b, sys_b, n_sys)
            pos = tuple(pos_all[:, i][None] for i in range(3))
            r, _ = links.residuals(rho_b, pos, clock_all.T[:, None, :])
            terms = _mixture_terms(r, _mixture_params(table, idx_b))[2]
            ll = np.where(links.ok, terms, 0.0).sum(axis=0)[0]
            ll = np.where(np.isfinite(ll), ll, -np.inf)
            better = ll > best_ll
            best_ll = np.where(better, ll, best_ll)
            best = np.where(better[:, None], pos_all, best)
            best_clock = np.where(better[:, None], clock_all, best_clock)
    return (
        best.reshape(n_trials, n_rx, 3),
        best_clock.reshape(n_trials, n_rx, n_sys),
        best_ll.reshape(n_trials, n_rx),
    )


def solve_ml_multistart(
    rho_m: ArrayLike,
    sources_m: ArrayLike,
    model_index: ArrayLike,
    table: LinkModelTable,
    start_m: ArrayLike,
    system_index: ArrayLike | None = None,
    iterations: int = ML_ITERATIONS,
    wls_solution: tuple[ArrayLike, ArrayLike] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The ML estimator of :func:`simulate_positioning`: :func:`solve_ml` from its starts.

    The starts are the mean-corrected WLS solution and, for mixtures, one weighted least
    squares per component ``j`` that assumes every link drawn from its ``j``-th component
    (offset ``mu_j``, weight ``1 / sigma_j^2``; a model with fewer components uses its last),
    all from ``start_m``.

    Parameters
    ----------
    rho_m, sources_m, model_index, table
        As in :func:`solve_ml`.
    start_m : (R, 3) or (T, R, 3) float
        Where the least-squares starts begin [m].
    system_index, iterations
        As in :func:`solve_ml`.
    wls_solution : (position, clock), optional
        The mean-corrected WLS solution if already computed (:func:`solve_wls`).

    Returns
    -------
    position_m, clock_m, loglik
        As :func:`solve_ml`.
    """
    idx = np.asarray(model_index)
    ok = idx >= 0
    idx0 = np.where(ok, idx, 0)
    if wls_solution is None:
        wls_solution = solve_wls(
            rho_m,
            sources_m,
            ok,
            1.0 / table.variance_m2[idx0],
            table.mean_m[idx0],
            start_m,
            system_index,
        )
    starts = [wls_solution]
    n_comp = np.sum(np.isfinite(table.log_weights), axis=1)[idx0]  # (R, L)
    for j in range(table.means_m.shape[1] if n_comp.max() > 1 else 0):
        jj = np.minimum(j, n_comp - 1)[..., None]
        sigma = np.take_along_axis(table.sigmas_m[idx0], jj, -1)[..., 0]
        mu = np.take_along_axis(table.means_m[idx0], jj, -1)[..., 0]
        starts.append(solve_wls(rho_m, sources_m, ok, sigma**-2, mu, start_m, system_index))
    return solve_ml(rho_m, sources_m, idx, table, starts, system_index, iterations)


def simulate_positioning(
    receivers_m: ArrayLike,
    sources_m: ArrayLike,
    model_index: ArrayLike,
    models: Sequence[ErrorModel],
    rng: np.random.Generator,
    n_trials: int,
    system_index: ArrayLike | None = None,
    estimators: Sequence[str] = ESTIMATORS,
    naive_weighting: Literal["inverse_variance", "unweighted"] = "inverse_variance",
    ml_iterations: int = ML_ITERATIONS,
    naive_weight_per_m2: ArrayLike | None = None,
) -> dict[str, EstimatorStats]:
    """Draw pseudorange errors and solve them with each estimator (``docs/achievable.md``).

    Parameters
    ----------
    receivers_m : (R, 3) float
        True receiver positions [m] (any Cartesian frame: ECEF or a city ENU frame).
    sources_m : (R, L, 3) float
        Position of each receiver's link sources [m], same frame.
    model_index : (R, L) int
        Index into ``models`` of each link's error model (the receiver knows it, i.e. knows
        which links are NLOS); ``-1`` marks an unused link.
    models : sequence of ErrorModel
        The error models (:class:`~hapsplan.errors.Gaussian` or ``GaussianMixture``).
    rng : numpy.random.Generator
        Random source (errors are drawn first, model by model; nothing else is random).
    n_trials : int
        Independent epochs ``T`` >= 1.
    system_index : (R, L) int, optional
        System (clock) of each link (default: one clock).
    estimators : sequence of {"ml", "wls", "naive"}
        Which estimators to run.
    naive_weighting : {"inverse_variance", "unweighted"}
        Weights of the naive least squares: ``1 / V`` (those of the WLS) or ``1``.
    ml_iterations : int
        EM iterations per start of the ML estimator.
    naive_weight_per_m2 : (R, L) float, optional
        Weights of the naive least squares per link [1/m^2], overriding ``naive_weighting``
        (e.g. each source type's nominal LOS ``1 / sigma^2``, for a receiver that does not
        know which links are NLOS).

    Returns
    -------
    dict of str to EstimatorStats
        Per estimator, per-receiver RMSE, bias, median and p95 error; receivers with fewer
        links than states or singular geometry get ``inf`` (``nan`` bias).

    Notes
    -----
    Every least-squares and EM solution starts at the true position (where a receiver that
    has converged before finds itself; the Gauss-Newton iterations then reach the minimiser of
    the non-linear model). The ML estimator runs from the mean-corrected WLS solution and from
    one start per mixture component (every link assumed drawn from its ``j``-th component) and
    keeps the largest likelihood.
    """
    unknown = [e for e in estimators if e not in ESTIMATORS]
    if unknown:
        raise ValueError(f"unknown estimator(s) {unknown}; choose from {ESTIMATORS}")
    if naive_weighting not in ("inverse_variance", "unweighted"):
        raise ValueError(
            f"naive_weighting must be 'inverse_variance' or 'unweighted', got {naive_weighting!r}"
        )
    rx = np.asarray(receivers_m, dtype=float)
    src = np.asarray(sources_m, dtype=float)
    idx = np.asarray(model_index).astype(np.int64)
    if rx.ndim != 2 or rx.shape[1] != 3:
        raise ValueError(f"receivers_m must be (R, 3), got {rx.shape}")
    if src.shape != idx.shape + (3,) or idx.shape[0] != rx.shape[0]:
        raise ValueError(
            f"sources_m {src.shape} and model_index {idx.shape} must be (R, L, 3) and (R, L)"
        )
    if idx.size and idx.max() >= len(models):
        raise ValueError(f"model_index reaches {idx.max()} but only {len(models)} models given")
    table = LinkModelTable.from_models(models)
    # Pack each receiver's used links to the front and drop slots no receiver uses (satellites
    # below the mask): the iterations cost in proportion to the link axis.
    n_all = idx.shape[1]
    order = np.argsort(idx < 0, axis=1, kind="stable")[:, : max(int((idx >= 0).sum(1).max()), 1)]
    idx = np.take_along_axis(idx, order, axis=1)
    src = np.take_along_axis(src, order[..., None], axis=1)
    if naive_weight_per_m2 is not None:
        w_given = np.broadcast_to(
            np.asarray(naive_weight_per_m2, dtype=float), (rx.shape[0], n_all)
        )
        w_given = np.take_along_axis(w_given, order, axis=1)
    sys_idx = np.take_along_axis(_system_index(system_index, order.shape[:1] + (n_all,)), order, 1)
    ok = idx >= 0
    idx0 = np.where(ok, idx, 0)
    variance = np.where(ok, table.variance_m2[idx0], np.inf)
    mean = np.where(ok, table.mean_m[idx0], 0.0)
    inv_var = np.where(ok, 1.0 / table.variance_m2[idx0], 0.0)

    diff = src - rx[:, None, :]
    dist = np.sqrt(np.sum(diff * diff, axis=-1))
    unit = diff / np.where(dist > 0, dist, 1.0)[..., None]
    observable = reduced_geometry(unit, inv_var, ok, sys_idx).observable
    del variance

    eps = draw_errors(models, np.where(ok, idx, -1), rng, n_trials)
    rho = dist[None] + eps  # true clocks are 0
    start = np.broadcast_to(rx, (n_trials,) + rx.shape)
    out: dict[str, EstimatorStats] = {}
    wls_pos = wls_clock = None
    if "wls" in estimators or "ml" in estimators:
        wls_pos, wls_clock = solve_wls(rho, src, ok, inv_var, mean, start, sys_idx)
    if "ml" in estimators:
        ml_pos, _, _ = solve_ml_multistart(
            rho, src, idx, table, start, sys_idx, ml_iterations, (wls_pos, wls_clock)
        )
        out["ml"] = EstimatorStats.from_errors(ml_pos - rx, observable)
    if "wls" in estimators:
        out["wls"] = EstimatorStats.from_errors(wls_pos - rx, observable)
    if "naive" in estimators:
        if naive_weight_per_m2 is not None:
            w_naive = np.where(ok, w_given, 0.0)
        elif naive_weighting == "inverse_variance":
            w_naive = inv_var
        else:
            w_naive = ok.astype(float)
        naive_pos, _ = solve_wls(rho, src, ok, w_naive, 0.0, start, sys_idx)
        out["naive"] = EstimatorStats.from_errors(naive_pos - rx, observable)
    return {e: out[e] for e in estimators}
