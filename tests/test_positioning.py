"""Monte-Carlo positioning estimators against the closed forms and the bound.

The closed forms of ``hapsplan.achievable`` are independent of the estimators here (no shared
solver code path beyond the geometry); the bound is ``hapsplan.crlb`` (``docs/achievable.md``).
"""

from __future__ import annotations

import numpy as np
import pytest

from hapsplan import achievable, crlb, positioning
from hapsplan.errors import PAPER_TABLE_I, Gaussian

SAT = PAPER_TABLE_I["satellite"]
MODELS = [SAT.los, SAT.nlos]
GNSS_RANGE_M = 2.2e7


def _geometry(n_rx, n_links, seed, nlos_share=0.5, range_m=GNSS_RANGE_M):
    rng = np.random.default_rng(seed)
    az = rng.uniform(0.0, 2 * np.pi, (n_rx, n_links))
    el = np.arcsin(rng.uniform(np.sin(np.radians(10.0)), 1.0, (n_rx, n_links)))
    u = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=-1)
    rx = rng.uniform(-200.0, 200.0, (n_rx, 3))
    src = rx[:, None, :] + range_m * u
    idx = (rng.uniform(size=(n_rx, n_links)) < nlos_share).astype(int)
    return rx, src, u, idx


def _closed_forms(u, idx, system_index=None):
    table = positioning.LinkModelTable.from_models(MODELS)
    variance, mean = table.variance_m2[idx], table.mean_m[idx]
    psi = np.array([SAT.psi_los_per_m2, SAT.psi_nlos_per_m2])[idx]
    return (
        achievable.crlb_multi_clock_m(u, psi, system_index),
        achievable.wls_rms_m(u, variance, None, system_index),
        achievable.naive_bias_m(u, variance, mean, None, system_index),
    )


def _mse_z(stats, closed_rms):
    """z-score of the mean over receivers of the MC mean squared error against the closed form."""
    sq = np.sum(stats.error_m**2, axis=-1)  # (T, R)
    n = sq.shape[0]
    se = np.sqrt(np.sum(sq.var(axis=0) / n)) / sq.shape[1]
    return (sq.mean() - np.mean(closed_rms**2)) / se


def test_draw_errors_is_reproducible_and_follows_the_models():
    idx = np.array([[0, 1, -1, 1]])
    a = positioning.draw_errors(MODELS, idx, np.random.default_rng(7), 20_000)
    b = positioning.draw_errors(MODELS, idx, np.random.default_rng(7), 20_000)
    np.testing.assert_array_equal(a, b)
    assert np.all(a[:, 0, 2] == 0.0)
    nlos = a[:, 0, [1, 3]].ravel()
    mean = float(np.dot(SAT.nlos.weights, SAT.nlos.means_m))
    assert abs(nlos.mean() - mean) < 4 * nlos.std() / np.sqrt(nlos.size)
    assert nlos.var() == pytest.approx(SAT.nlos.variance_m2, rel=0.05)
    assert a[:, 0, 0].std() == pytest.approx(SAT.los.sigma_m, rel=0.03)
    with pytest.raises(ValueError, match="n_trials"):
        positioning.draw_errors(MODELS, idx, np.random.default_rng(7), 0)


def test_noise_free_fix_converges_on_the_non_linear_model():
    # HAPS-like ranges (20 km): the linearisation error of a 300 m start is large
    rx, src, _, _ = _geometry(6, 8, seed=1, range_m=2.0e4)
    rho = np.linalg.norm(src - rx[:, None], axis=-1)[None] + 55.0  # one clock of 55 m
    start = rx + np.array([300.0, -200.0, 150.0])
    pos, clock = positioning.solve_wls(rho, src, np.ones(rho.shape[1:], bool), 1.0, 0.0, start)
    np.testing.assert_allclose(pos[0], rx, atol=1e-6)
    np.testing.assert_allclose(clock[0, :, 0], 55.0, atol=1e-6)


def test_per_system_clocks_are_estimated_and_do_not_move_the_fix():
    rx, src, _, _ = _geometry(5, 10, seed=2)
    sys_idx = np.tile(np.arange(10) % 2, (5, 1))
    true_clock = np.where(sys_idx == 0, 120.0, -40.0)
    rho = np.linalg.norm(src - rx[:, None], axis=-1)[None] + true_clock
    ok = np.ones(sys_idx.shape, bool)
    pos, clock = positioning.solve_wls(rho, src, ok, 1.0, 0.0, rx + 50.0, sys_idx)
    np.testing.assert_allclose(pos[0], rx, atol=1e-6)
    np.testing.assert_allclose(clock[0], [[120.0, -40.0]] * 5, atol=1e-6)
    # one shared clock cannot absorb an inter-system bias: the fix moves
    pos1, _ = positioning.solve_wls(rho, src, ok, 1.0, 0.0, rx + 50.0)
    assert np.min(np.linalg.norm(pos1[0] - rx, axis=-1)) > 1.0


def test_wls_and_naive_match_their_closed_forms():
    rx, src, u, idx = _geometry(8, 9, seed=3)
    _, wls_rms, naive = _closed_forms(u, idx)
    res = positioning.simulate_positioning(
        rx, src, idx, MODELS, np.random.default_rng(4), 3000, estimators=("wls", "naive")
    )
    assert abs(_mse_z(res["wls"], wls_rms)) < 4.0
    assert abs(_mse_z(res["naive"], naive.rms_m)) < 4.0
    e = res["naive"].error_m
    se = e.std(axis=0) / np.sqrt(e.shape[0])
    z = (res["naive"].bias_m - naive.bias_m) / se
    assert np.all(np.abs(z) < 4.5)  # 24 components
    assert np.max(naive.bias_norm_m) > 20.0  # the bias check has power
    # the mean-corrected WLS is unbiased
    e = res["wls"].error_m
    z = res["wls"].bias_m / (e.std(axis=0) / np.sqrt(e.shape[0]))
    assert np.all(np.abs(z) < 4.5)


def test_two_clocks_wls_matches_its_closed_form():
    rx, src, u, idx = _geometry(6, 10, seed=5)
    sys_idx = np.tile(np.arange(10) % 2, (6, 1))
    _, wls2, _ = _closed_forms(u, idx, sys_idx)
    _, wls1, _ = _closed_forms(u, idx)
    assert np.all(wls2 > wls1)
    res = positioning.simulate_positioning(
        rx, src, idx, MODELS, np.random.default_rng(6), 3000, sys_idx, estimators=("wls",)
    )
    assert abs(_mse_z(res["wls"], wls2)) < 4.0


def test_all_los_gaussian_ml_equals_wls_equals_the_bound():
    rx, src, u, _ = _geometry(6, 8, seed=7)
    idx = np.zeros((6, 8), int)
    models = [Gaussian(10.0)]
    res = positioning.simulate_positioning(
        rx, src, idx, models, np.random.default_rng(8), 2000, estimators=("ml", "wls")
    )
    np.testing.assert_allclose(res["ml"].error_m, res["wls"].error_m, atol=1e-5)
    bound = crlb.crlb_3d_m(u, np.full((6, 8), 0.01))
    assert abs(_mse_z(res["ml"], bound)) < 4.0


def test_ml_approaches_the_bound_as_links_are_added():
    ratios = {}
    for n_links in (6, 24):
        rx, src, u, _ = _geometry(3, n_links, seed=9)
        idx = np.ones((3, n_links), int)  # every link NLOS: the mixture is far from Gaussian
        bound, wls_rms, _ = _closed_forms(u, idx)
        res = positioning.simulate_positioning(
            rx, src, idx, MODELS, np.random.default_rng(10), 200, estimators=("ml", "wls")
        )
        ratios[n_links] = (
            np.mean(res["ml"].rmse_m / bound),
            np.mean(res["wls"].rmse_m / bound),
            np.mean(wls_rms / bound),
        )
    ml_few, wls_few, closed_few = ratios[6]
    ml_many, wls_many, closed_many = ratios[24]
    # WLS stays at sqrt(psi Var) = 1.74 x the bound whatever the number of links
    assert closed_many == pytest.approx(np.sqrt(SAT.psi_nlos_per_m2 * SAT.nlos.variance_m2))
    assert wls_many == pytest.approx(closed_many, rel=0.08)
    assert wls_few == pytest.approx(closed_few, rel=0.1)
    # ML: close to the bound with many links, clearly better than WLS, and nearer than with few
    # (with 6 links and 4 states it is no better than the WLS)
    assert ml_many < 1.15
    assert ml_many < ml_few - 0.3
    assert ml_many < 0.75 * wls_many


def test_ml_is_the_largest_maximum_of_the_exact_likelihood():
    rx, src, _, idx = _geometry(6, 10, seed=13, nlos_share=0.7)
    table = positioning.LinkModelTable.from_models(MODELS)
    n = 300
    eps = positioning.draw_errors(MODELS, idx, np.random.default_rng(14), n)
    rho = np.linalg.norm(src - rx[:, None], axis=-1)[None] + eps
    pos, clock, loglik = positioning.solve_ml_multistart(rho, src, idx, table, rx)
    # the likelihood and its score from hapsplan.errors, at the solution
    diff = src[None] - pos[..., None, :]
    dist = np.linalg.norm(diff, axis=-1)
    r = rho - dist - clock
    nlos = idx == 1
    log_pdf = np.where(nlos, SAT.nlos.log_pdf(r), SAT.los.as_mixture().log_pdf(r))
    np.testing.assert_allclose(loglik, log_pdf.sum(axis=-1), rtol=1e-12)
    score = np.where(nlos, SAT.nlos.score(r), SAT.los.as_mixture().score(r))
    grad_pos = np.einsum("trl,trli->tri", score, diff / dist[..., None])
    grad = np.sqrt(np.sum(grad_pos**2, axis=-1) + score.sum(axis=-1) ** 2)
    rel = grad / np.sqrt(np.sum(score**2, axis=-1))
    assert np.quantile(rel, 0.99) < 1e-5 and rel.max() < 1e-3  # stationary
    # a maximum no worse than the best of 10 more starts scattered around the WLS fix
    wls = positioning.solve_wls(
        rho, src, idx >= 0, 1 / table.variance_m2[idx], table.mean_m[idx], rx
    )
    rng = np.random.default_rng(15)
    starts = [(wls[0] + rng.normal(0.0, 40.0, wls[0].shape), wls[1]) for _ in range(10)]
    _, _, best = positioning.solve_ml(rho, src, idx, table, [*starts, (pos, clock)])
    assert np.mean(loglik < best - 1e-6) < 0.005
    # one start is not enough: it misses the largest maximum in about 1 % of the fixes
    _, _, single = positioning.solve_ml(rho, src, idx, table, [wls])
    assert np.mean(single < best - 1e-6) > 0.005


def test_unobservable_receivers_and_bad_arguments():
    rx, src, u, idx = _geometry(3, 6, seed=11)
    idx[0, 2:] = -1  # receiver 0 keeps two links
    res = positioning.simulate_positioning(
        rx, src, idx, MODELS, np.random.default_rng(12), 50, estimators=("wls", "naive")
    )
    for stats in res.values():
        assert np.isinf(stats.rmse_m[0]) and np.all(np.isnan(stats.bias_m[0]))
        assert np.all(np.isfinite(stats.rmse_m[1:]))
    with pytest.raises(ValueError, match="unknown estimator"):
        positioning.simulate_positioning(
            rx, src, idx, MODELS, np.random.default_rng(0), 5, None, ("x",)
        )
    with pytest.raises(ValueError, match="model_index"):
        positioning.simulate_positioning(rx, src, idx + 5, MODELS, np.random.default_rng(0), 5)
