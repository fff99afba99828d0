"""Closed-form achievable accuracy: multi-clock CRLB, mean-corrected WLS, naive bias.

Independent values: explicit ``numpy.linalg.inv`` of the full Fisher / normal matrices over
position and one clock per system, hand-built geometries, and Monte-Carlo runs of the linear
estimators solved with ``numpy.linalg.lstsq`` (``docs/achievable.md``).
"""

from __future__ import annotations

import numpy as np
import pytest

from hapsplan import achievable, crlb
from hapsplan.errors import PAPER_TABLE_I

SAT = PAPER_TABLE_I["satellite"]


def _unit(az_deg, el_deg):
    az, el = np.radians(az_deg), np.radians(el_deg)
    return np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=-1)


def _random_links(n, n_links, seed):
    rng = np.random.default_rng(seed)
    az = rng.uniform(0.0, 360.0, (n, n_links))
    el = np.degrees(np.arcsin(rng.uniform(np.sin(np.radians(10.0)), 1.0, (n, n_links))))
    psi = rng.choice([0.0, SAT.psi_los_per_m2, SAT.psi_nlos_per_m2], size=(n, n_links))
    return _unit(az, el), psi, rng


def _design(u, system_index, n_sys):
    onehot = (system_index[..., None] == np.arange(n_sys)).astype(float)
    return np.concatenate([-u, onehot], axis=-1)


def test_single_clock_equals_crlb_3d_m():
    u, psi, _ = _random_links(2000, 9, seed=1)
    ours = achievable.crlb_multi_clock_m(u, psi)
    ref = crlb.crlb_3d_m(u, psi)
    assert np.isinf(ref).any() and np.isfinite(ref).any()
    np.testing.assert_array_equal(ours, ref)
    # the same numbers through the centred form (the WLS path), to rounding
    variance = np.where(psi > 0, 1.0 / np.where(psi > 0, psi, 1.0), np.inf)
    wls = achievable.wls_rms_m(u, variance)
    assert np.array_equal(np.isinf(wls), np.isinf(ref))
    fin = np.isfinite(ref)
    np.testing.assert_allclose(wls[fin], ref[fin], rtol=1e-9)


def test_two_clocks_against_explicit_5x5_inverse():
    # system 0: zenith + three on the horizon 120 deg apart; system 1: two links
    u = _unit([0.0, 0.0, 120.0, 240.0, 45.0, 200.0], [90.0, 10.0, 10.0, 10.0, 30.0, 60.0])
    sys_idx = np.array([0, 0, 0, 0, 1, 1])
    psi = np.array([0.01, 0.01, 0.004, 0.01, 0.0022, 0.02])
    h = _design(u, sys_idx, 2)
    fisher = (psi[:, None, None] * h[:, :, None] * h[:, None, :]).sum(axis=0)
    ref = np.sqrt(np.trace(np.linalg.inv(fisher)[:3, :3]))
    ours = float(achievable.crlb_multi_clock_m(u, psi, sys_idx))
    assert ours == pytest.approx(ref, rel=1e-12)
    # a second clock removes information: one shared clock gives a smaller bound
    assert float(crlb.crlb_3d_m(u, psi)) < ours - 0.1
    # the WLS with V = 1 / psi is the same matrix
    assert float(achievable.wls_rms_m(u, 1.0 / psi, None, sys_idx)) == pytest.approx(ref, 1e-12)


def test_a_lone_link_of_its_own_system_carries_no_information():
    u = _unit([0.0, 0.0, 120.0, 240.0, 45.0], [90.0, 0.0, 0.0, 0.0, 30.0])
    psi = np.array([0.01, 0.01, 0.01, 0.01, 0.02])
    alone = float(crlb.crlb_3d_m(u[:4], psi[:4]))
    assert alone == pytest.approx(np.sqrt(8.0 / 3.0) * 10.0, rel=1e-12)  # sigma * PDOP
    two = float(achievable.crlb_multi_clock_m(u, psi, np.array([0, 0, 0, 0, 1])))
    assert two == pytest.approx(alone, rel=1e-12)
    assert float(crlb.crlb_3d_m(u, psi)) < alone - 0.1  # shared clock: the link helps
    # 3 + 1 links and two clocks: five states, four links
    val = achievable.crlb_multi_clock_m(u[1:], psi[1:], np.array([0, 0, 0, 1]))
    assert np.isinf(val)


def test_random_multi_clock_against_numpy_inverse():
    u, psi, rng = _random_links(3000, 12, seed=2)
    sys_idx = rng.integers(0, 3, size=psi.shape)
    ours = achievable.crlb_multi_clock_m(u, psi, sys_idx)
    h = _design(u, sys_idx, 3)
    fisher = np.einsum("nl,nli,nlj->nij", psi, h, h)
    used = np.einsum("nl,nls->ns", psi, (sys_idx[..., None] == np.arange(3))) > 0
    # a clock without links is decoupled from the position: any diagonal makes it invertible
    fisher[:, 3:, 3:] += np.einsum("ns,st->nst", (~used).astype(float), np.eye(3))
    fin = np.isfinite(ours)
    assert fin.sum() > 1000 and (~fin).sum() > 10
    ref = np.sqrt(np.trace(np.linalg.inv(fisher[fin])[:, :3, :3], axis1=1, axis2=2))
    np.testing.assert_allclose(ours[fin], ref, rtol=1e-9)
    # unobservable ones have fewer links than states or a singular geometry
    n_states = 3 + used.sum(axis=1)
    n_links = (psi > 0).sum(axis=1)
    few = n_links < n_states
    assert np.all(np.isinf(ours[few]))
    # the per-system summaries add: satellites once, a second link set on top
    half = 6
    sums = achievable.system_fisher_sums(u[:, :half], psi[:, :half], sys_idx[:, :half], 3)
    sums = sums + achievable.system_fisher_sums(u[:, half:], psi[:, half:], sys_idx[:, half:], 3)
    added = achievable.crlb_from_system_sums(sums, n_links)
    np.testing.assert_allclose(added[fin], ours[fin], rtol=1e-9)
    assert np.array_equal(np.isinf(added), ~fin)


def test_naive_bias_and_rms_against_explicit_normal_equations():
    u, psi, rng = _random_links(400, 10, seed=3)
    psi[:, :6] = SAT.psi_los_per_m2
    sys_idx = rng.integers(0, 2, size=psi.shape)
    sys_idx[:, :2] = [0, 1]
    variance = np.where(psi > 0, rng.uniform(50.0, 1500.0, psi.shape), np.inf)
    mean = rng.uniform(0.0, 60.0, psi.shape)
    weight = rng.uniform(0.5, 2.0, psi.shape)
    got = achievable.naive_bias_m(u, variance, mean, None, sys_idx, weight)
    ok = np.isfinite(got.rms_m)
    assert ok.sum() > 300
    h = _design(u, sys_idx, 2)[ok]
    w = np.where(np.isfinite(variance), weight, 0.0)[ok]
    v = np.where(np.isfinite(variance), variance, 0.0)[ok]
    normal = np.einsum("nl,nli,nlj->nij", w, h, h)
    gain = np.linalg.solve(normal, np.swapaxes(h * w[..., None], 1, 2))[:, :3]  # (n, 3, L)
    bias = np.einsum("nil,nl->ni", gain, np.where(v > 0, mean[ok], 0.0))
    cov = np.einsum("nil,nl,njl->nij", gain, v, gain)
    np.testing.assert_allclose(got.bias_m[ok], bias, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(got.bias_norm_m[ok], np.linalg.norm(bias, axis=1), rtol=1e-8)
    rms = np.sqrt(np.sum(bias**2, axis=1) + np.trace(cov, axis1=1, axis2=2))
    np.testing.assert_allclose(got.rms_m[ok], rms, rtol=1e-8)
    assert np.all(np.isnan(got.bias_m[~ok])) and np.all(np.isinf(got.rms_m[~ok]))


def test_a_bias_common_to_a_system_goes_into_its_clock():
    u, psi, rng = _random_links(200, 10, seed=4)
    psi[:] = 0.01
    sys_idx = np.where(np.arange(10) < 5, 0, 1)
    mean = np.where(sys_idx == 0, 37.0, -12.0) * np.ones(psi.shape)
    got = achievable.naive_bias_m(u, 1.0 / psi, mean, None, sys_idx)
    assert np.all(np.isfinite(got.rms_m))
    np.testing.assert_allclose(got.bias_m, 0.0, atol=1e-9)
    # with w = 1 / V the naive covariance is the WLS covariance
    np.testing.assert_allclose(got.rms_m, achievable.wls_rms_m(u, 1.0 / psi, None, sys_idx))


def _linear_monte_carlo(u, variance, mean, n_trials, seed):
    """Linear WLS (mean corrected) and naive WLS errors by lstsq; NLOS links draw the mixture."""
    rng = np.random.default_rng(seed)
    nlos = variance > SAT.los.sigma_m**2 + 1.0
    eps = rng.normal(0.0, SAT.los.sigma_m, (n_trials, u.shape[0]))
    eps[:, nlos] = SAT.nlos.sample(rng, n_trials * int(nlos.sum())).reshape(n_trials, -1)
    h = np.concatenate([-u, np.ones((u.shape[0], 1))], axis=1)
    sw = 1.0 / np.sqrt(variance)
    a = h * sw[:, None]
    corrected = np.linalg.lstsq(a, ((eps - mean) * sw).T, rcond=None)[0][:3].T
    naive = np.linalg.lstsq(a, (eps * sw).T, rcond=None)[0][:3].T
    return corrected, naive


def test_closed_forms_equal_a_monte_carlo_of_the_linear_estimators():
    u = _unit(
        [0.0, 30.0, 100.0, 170.0, 220.0, 290.0, 330.0], [80.0, 20.0, 45.0, 15.0, 35.0, 60.0, 12.0]
    )
    nlos = np.array([False, True, True, False, True, False, True])
    variance = np.where(nlos, SAT.nlos.variance_m2, SAT.los.sigma_m**2)
    mean = np.where(nlos, float(np.dot(SAT.nlos.weights, SAT.nlos.means_m)), 0.0)
    n = 40_000
    corrected, naive = _linear_monte_carlo(u, variance, mean, n, seed=5)
    sq = np.sum(corrected**2, axis=1)
    rms = float(achievable.wls_rms_m(u, variance))
    assert abs(sq.mean() - rms**2) < 4.0 * sq.std() / np.sqrt(n)
    assert rms > 1.2 * float(crlb.crlb_3d_m(u, np.where(nlos, SAT.psi_nlos_per_m2, 0.01)))
    got = achievable.naive_bias_m(u, variance, mean)
    se = naive.std(axis=0) / np.sqrt(n)
    assert np.all(np.abs(naive.mean(axis=0) - got.bias_m) < 4.0 * se)
    assert float(got.bias_norm_m) > 10.0  # the check above has power
    sq = np.sum(naive**2, axis=1)
    assert abs(sq.mean() - float(got.rms_m) ** 2) < 4.0 * sq.std() / np.sqrt(n)


def test_bad_input_is_one_clear_error():
    with pytest.raises(ValueError, match="unit_vectors"):
        achievable.wls_rms_m(np.ones((4, 2)), np.ones(4))
    with pytest.raises(ValueError, match="system_index"):
        achievable.crlb_multi_clock_m(np.ones((4, 3)), np.ones(4), -np.ones(4, int))


def test_naive_bias_from_summaries_that_add_over_link_sets():
    u, psi, rng = _random_links(500, 12, seed=6)
    variance = np.where(psi > 0, rng.choice([100.0, SAT.nlos.variance_m2], psi.shape), np.inf)
    mu_nlos, var_nlos = achievable.error_moments(SAT.nlos)
    assert (mu_nlos, var_nlos) == pytest.approx((38.0, 1358.5))
    assert achievable.error_moments(SAT.los) == (0.0, 100.0)
    mean = np.where(variance > 1000.0, mu_nlos, 0.0)
    sys_idx = rng.integers(0, 2, size=psi.shape)
    w = np.where(np.isfinite(variance), 1.0 / variance, 0.0)
    ref = achievable.naive_bias_m(u, variance, mean, None, sys_idx)
    a, b = slice(0, 5), slice(5, None)
    sums = achievable.system_fisher_sums(u[:, a], w[:, a], sys_idx[:, a], 2)
    sums = sums + achievable.system_fisher_sums(u[:, b], w[:, b], sys_idx[:, b], 2)
    bias = achievable.system_bias_sums(u[:, a], w[:, a], mean[:, a], sys_idx[:, a], 2)
    bias = bias + achievable.system_bias_sums(u[:, b], w[:, b], mean[:, b], sys_idx[:, b], 2)
    got = achievable.naive_bias_from_sums(sums, bias, (w > 0).sum(axis=1))
    ok = np.isfinite(ref.rms_m)
    assert ok.sum() > 400 and np.array_equal(np.isfinite(got.rms_m), ok)
    np.testing.assert_allclose(got.bias_m[ok], ref.bias_m[ok], rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(got.rms_m[ok], ref.rms_m[ok], rtol=1e-9)
