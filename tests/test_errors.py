"""Fisher information of the pseudorange error models (``docs/theory.md`` §4).

The values for the paper's Table I are pinned in ``tests/validation/test_paper_table_i.py``.
"""

import numpy as np
import pytest
from scipy.integrate import quad

from hapsplan import Gaussian, GaussianMixture, fisher_information
from hapsplan.errors import PAPER_TABLE_I

SAT_NLOS = PAPER_TABLE_I["satellite"].nlos
HAPS_NLOS = PAPER_TABLE_I["haps"].nlos


@pytest.mark.parametrize("sigma_m", [0.3, 7.0, 10.0, 250.0])
def test_gaussian_is_inverse_variance(sigma_m):
    assert fisher_information(Gaussian(sigma_m)) == pytest.approx(1 / sigma_m**2, rel=1e-15)
    # the quadrature path on the same density agrees with the closed form
    assert fisher_information(Gaussian(sigma_m).as_mixture()) == pytest.approx(
        1 / sigma_m**2, rel=1e-10
    )


@pytest.mark.parametrize("model", [SAT_NLOS, HAPS_NLOS], ids=["satellite", "haps"])
def test_mixture_matches_monte_carlo_score_variance(model):
    rng = np.random.default_rng(7)
    x = model.sample(rng, 2_000_000)
    s2 = model.score(x) ** 2
    mc = s2.mean()
    stderr = s2.std() / np.sqrt(s2.size)
    assert abs(fisher_information(model) - mc) < 4 * stderr


@pytest.mark.parametrize("model", [SAT_NLOS, HAPS_NLOS], ids=["satellite", "haps"])
def test_mixture_matches_adaptive_quadrature(model):
    def integrand(x):
        return np.exp(model.log_pdf(np.array(x))) * model.score(np.array(x)) ** 2

    ref, _ = quad(integrand, -np.inf, np.inf, points=None, limit=500)
    assert fisher_information(model) == pytest.approx(ref, rel=1e-9)


def test_mixture_lies_between_the_wrong_readings():
    # 1/Var <= psi <= sum w/sigma^2; the code must implement neither bound
    for model in (SAT_NLOS, HAPS_NLOS):
        psi = fisher_information(model)
        upper = sum(w / s**2 for w, s in zip(model.weights, model.sigmas_m, strict=True))
        lower = 1 / model.variance_m2
        assert lower * 1.5 < psi < upper / 1.2


@pytest.mark.parametrize("shift_m", [-1000.0, -20.0, 0.0, 35.5, 1e4])
def test_common_shift_of_means_leaves_psi_unchanged(shift_m):
    shifted = GaussianMixture(
        tuple(m + shift_m for m in SAT_NLOS.means_m), SAT_NLOS.sigmas_m, SAT_NLOS.weights
    )
    assert fisher_information(shifted) == pytest.approx(fisher_information(SAT_NLOS), rel=1e-10)


def test_scaling_divides_by_square():
    scaled = GaussianMixture(
        tuple(0.7 * m for m in SAT_NLOS.means_m),
        tuple(0.7 * s for s in SAT_NLOS.sigmas_m),
        SAT_NLOS.weights,
    )
    assert fisher_information(scaled) == pytest.approx(
        fisher_information(SAT_NLOS) / 0.49, rel=1e-10
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (((0.0,), (0.0,), (1.0,)), "sigma > 0"),
        (((0.0, 1.0), (1.0,), (1.0,)), "same non-zero number"),
        (((0.0, 1.0), (1.0, 2.0), (0.7, 0.7)), "sum to 1"),
        (((np.nan,), (1.0,), (1.0,)), "finite"),
    ],
)
def test_invalid_mixtures_are_rejected(args, message):
    with pytest.raises(ValueError, match=message):
        GaussianMixture(*args)


def test_invalid_gaussian_is_rejected():
    with pytest.raises(ValueError, match="sigma_m > 0"):
        Gaussian(-1.0)


# ------------------------------------------------ psi's two kernels give SciPy's floats
def _random_mixtures(n, seed, max_nodes=60_000):
    """Mixtures of 1-5 components, sigmas 0.05-300 m, means spread up to 2 km; those whose
    quadrature grid would exceed ``max_nodes`` are drawn again (to keep the test short)."""
    from hapsplan.errors import QUADRATURE_HALF_WIDTH_SIGMA, QUADRATURE_NODES_PER_SIGMA

    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        j = int(rng.integers(1, 6))
        weights = rng.dirichlet(np.ones(j))
        weights[-1] = 1.0 - weights[:-1].sum()
        means = rng.normal(scale=rng.choice([1.0, 50.0, 2000.0]), size=j)
        sigmas = np.exp(rng.uniform(np.log(0.05), np.log(300.0), size=j))
        span = np.max(means + QUADRATURE_HALF_WIDTH_SIGMA * sigmas) - np.min(
            means - QUADRATURE_HALF_WIDTH_SIGMA * sigmas
        )
        if span / sigmas.min() * QUADRATURE_NODES_PER_SIGMA > max_nodes:
            continue
        out.append(GaussianMixture(tuple(means), tuple(sigmas), tuple(np.abs(weights))))
    return out


def _shipped_mixtures():
    """Every Gaussian mixture the package ships: Table I and the configuration defaults."""
    from hapsplan.build import link_error_models
    from hapsplan.config import RunConfig

    errors = RunConfig().errors
    models = [m for links in PAPER_TABLE_I.values() for m in (links.los, links.nlos)]
    for lc in (errors.satellite, errors.haps):
        links = link_error_models(lc)
        models += [links.los, links.nlos]
    return [m for m in models if isinstance(m, GaussianMixture)]


def _psi_with_scipy(model):
    """fisher_information's grid and integrand, with SciPy's logsumexp and simpson."""
    from scipy.integrate import simpson
    from scipy.special import logsumexp

    from hapsplan.errors import QUADRATURE_HALF_WIDTH_SIGMA, QUADRATURE_NODES_PER_SIGMA

    means, sigmas, weights = (np.asarray(v) for v in (model.means_m, model.sigmas_m, model.weights))
    lo = float(np.min(means - QUADRATURE_HALF_WIDTH_SIGMA * sigmas))
    hi = float(np.max(means + QUADRATURE_HALF_WIDTH_SIGMA * sigmas))
    n = int(np.ceil((hi - lo) / np.min(sigmas) * QUADRATURE_NODES_PER_SIGMA)) | 1
    x = np.linspace(lo, hi, max(n, 2001))
    with np.errstate(divide="ignore"):
        log_w = np.log(weights)
    xx = x[:, None]
    log_c = log_w - 0.5 * np.log(2 * np.pi) - np.log(sigmas) - 0.5 * ((xx - means) / sigmas) ** 2
    log_p = logsumexp(log_c, axis=-1)
    resp = np.exp(log_c - logsumexp(log_c, axis=-1, keepdims=True))
    score = np.sum(resp * (-(xx - means) / sigmas**2), axis=-1)
    return float(simpson(np.exp(log_p) * score**2, x=x)), x, log_p, score


def test_psi_density_and_score_are_scipys_floats_for_shipped_and_random_mixtures():
    shipped = _shipped_mixtures()
    assert len(shipped) == 4  # satellite and HAPS NLOS, in Table I and in the defaults
    for model in shipped + _random_mixtures(60, seed=11):
        ref, x, log_p, score = _psi_with_scipy(model)
        assert fisher_information(model) == ref, model
        np.testing.assert_array_equal(model.log_pdf(x), log_p)
        np.testing.assert_array_equal(model.score(x), score)


def test_log_sum_exp_is_scipys_float_with_ties_and_distant_terms():
    from scipy.special import logsumexp

    from hapsplan.errors import _log_sum_exp

    rng = np.random.default_rng(7)
    cases = [
        rng.normal(scale=30.0, size=(257, 3)),
        rng.normal(scale=800.0, size=(64, 5)),  # terms far below the largest
        np.array([[0.0, 0.0, -1.0], [2.0, -np.inf, 2.0], [-5.0, -np.inf, -np.inf]]),
        np.array([[1000.0, 999.0], [-1000.0, -2000.0]]),  # exp would overflow / underflow
        rng.normal(size=(4, 6, 3)),
    ]
    for a in cases:
        np.testing.assert_array_equal(_log_sum_exp(a), logsumexp(a, axis=-1))
    # against the definition where it does not overflow
    a = rng.normal(size=(50, 4))
    np.testing.assert_allclose(_log_sum_exp(a), np.log(np.exp(a).sum(-1)), rtol=1e-15)


def test_simpson_is_scipys_float_and_the_textbook_rule():
    from scipy.integrate import simpson

    from hapsplan.errors import _simpson

    rng = np.random.default_rng(3)
    for n in (3, 5, 2001, 4097):
        x = np.linspace(-40.0, 55.0, n)
        y = np.exp(-0.5 * (x / 7.0) ** 2) * (1 + rng.random(n))
        assert _simpson(y, x) == float(simpson(y, x=x))
        x_uneven = np.sort(rng.uniform(-1.0, 1.0, n))
        assert _simpson(y, x_uneven) == float(simpson(y, x=x_uneven))
    x = np.linspace(0.0, 1.0, 11)
    y = x**3
    textbook = (x[1] - x[0]) / 3 * (y[0] + 4 * y[1:-1:2].sum() + 2 * y[2:-1:2].sum() + y[-1])
    assert _simpson(y, x) == pytest.approx(0.25, rel=1e-14)  # exact for cubics
    assert _simpson(y, x) == pytest.approx(textbook, rel=1e-14)
    # a parabola on an uneven grid is integrated exactly: int_0^2 x^2 dx = 8/3
    x = np.array([0.0, 0.3, 1.1, 1.2, 2.0])
    assert _simpson(x**2, x) == pytest.approx(8.0 / 3.0, rel=1e-14)


def test_psi_loads_no_scipy():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from hapsplan.errors import PAPER_TABLE_I\n"
        "[links.psi_nlos_per_m2 for links in PAPER_TABLE_I.values()]\n"
        "print('scipy' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ------------------------------------------------- the score, sampling, the quadrature grid
def _mixture_pdf_and_derivative(model, x):
    """p(x) and p'(x) of a mixture written out from its definition (no log domain)."""
    x = np.asarray(x, dtype=float)[..., None]
    m, s, w = (np.asarray(v) for v in (model.means_m, model.sigmas_m, model.weights))
    g = w * np.exp(-0.5 * ((x - m) / s) ** 2) / (s * np.sqrt(2 * np.pi))
    return g.sum(-1), (g * (-(x - m) / s**2)).sum(-1)


@pytest.mark.parametrize("model", [SAT_NLOS, HAPS_NLOS], ids=["satellite", "haps"])
def test_score_and_log_pdf_match_the_density_written_out(model):
    x = np.linspace(-60.0, 300.0, 721)
    p, dp = _mixture_pdf_and_derivative(model, x)
    np.testing.assert_allclose(model.log_pdf(x), np.log(p), rtol=1e-12)
    np.testing.assert_allclose(model.score(x), dp / p, rtol=1e-9, atol=1e-15)
    # and a central difference of the log density, to its truncation error
    h = 1e-4
    fd = (model.log_pdf(x + h) - model.log_pdf(x - h)) / (2 * h)
    np.testing.assert_allclose(model.score(x), fd, rtol=1e-6, atol=1e-9)


def test_sample_draws_n_errors_with_the_mixture_mean_and_variance():
    rng = np.random.default_rng(3)
    n = 400_000
    x = SAT_NLOS.sample(rng, n)
    assert x.shape == (n,)
    mean = sum(w * m for w, m in zip(SAT_NLOS.weights, SAT_NLOS.means_m, strict=True))  # 40 m
    var = SAT_NLOS.variance_m2
    assert abs(x.mean() - mean) < 4 * np.sqrt(var / n)
    assert x.var() == pytest.approx(var, rel=0.02)
    # the share of draws near the far component's mean tracks its weight (0.1)
    assert np.mean(x > 200.0) == pytest.approx(0.1 * 0.0548, abs=0.002)  # P(N(120,50) > 200)


@pytest.mark.parametrize(
    "model",
    [
        # a 0.1 m component beside a 100 m one, far apart: the grid must follow the narrowest
        GaussianMixture((0.0, 1000.0), (0.1, 100.0), (0.5, 0.5)),
        GaussianMixture((-1000.0, -5.0), (80.0, 0.3), (0.3, 0.7)),
        GaussianMixture((3.0, 4.5, 9.0), (0.7, 1.1, 2.0), (0.2, 0.5, 0.3)),
    ],
    ids=["narrow-right", "narrow-left", "close"],
)
def test_mixture_fisher_information_matches_an_independent_integral(model):
    """psi = integral p'^2 / p, with p and p' written out and integrated adaptively piece by
    piece around each component (scipy.integrate.quad), independent of the log-domain
    score and of the Simpson grid."""

    def integrand(x):
        p, dp = _mixture_pdf_and_derivative(model, x)
        return dp**2 / p if p > 0 else 0.0

    edges = sorted(
        {m + k * s for m, s in zip(model.means_m, model.sigmas_m, strict=True) for k in (-12, 12)}
        | set(model.means_m)
    )
    ref = sum(quad(integrand, a, b, limit=500)[0] for a, b in zip(edges, edges[1:], strict=False))
    assert fisher_information(model) == pytest.approx(ref, rel=1e-8)


def test_fisher_information_refuses_other_types_with_a_sentence():
    with pytest.raises(TypeError) as info:
        fisher_information("gaussian")
    assert str(info.value) == (
        "fisher_information needs a Gaussian or GaussianMixture, got 'gaussian'"
    )


# ------------------------------------------------------------ construction and validation
def test_mixture_stores_float_tuples_whatever_sequence_it_is_given():
    a = GaussianMixture([20, 40], np.array([15, 20]), (1, 0))  # ints, a list, an array
    b = GaussianMixture((20.0, 40.0), (15.0, 20.0), (1.0, 0.0))
    for m in (a, b):
        for values in (m.means_m, m.sigmas_m, m.weights):
            assert isinstance(values, tuple) and all(type(v) is float for v in values)
    assert a == b and hash(a) == hash(b)


def test_a_zero_weight_component_is_allowed_and_changes_nothing():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # log(0) of the zero weight must not warn
        two = GaussianMixture((20.0, 300.0), (15.0, 5.0), (1.0, 0.0))
        x = np.linspace(-50.0, 350.0, 81)
        one = Gaussian(15.0, 20.0).as_mixture()
        np.testing.assert_allclose(two.log_pdf(x), one.log_pdf(x), rtol=1e-13)
        np.testing.assert_allclose(two.score(x), one.score(x), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ((0.0, 1.0), (1.0,), (1.0,)),
            "a Gaussian mixture needs the same non-zero number of means, sigmas and weights, "
            "got 2, 1 and 1",
        ),
        (((np.inf,), (1.0,), (1.0,)), "a Gaussian mixture needs finite means and sigmas"),
        (
            ((0.0, 1.0), (1.0, -2.0), (0.5, 0.5)),
            "a Gaussian mixture needs every sigma > 0, got (1.0, -2.0)",
        ),
        (
            ((0.0, 1.0), (1.0, 2.0), (1.2, -0.2)),  # sums to 1 with a negative weight
            "Gaussian-mixture weights must be >= 0 and sum to 1, got (1.2, -0.2)",
        ),
    ],
)
def test_invalid_mixtures_say_what_is_wrong_in_one_sentence(args, message):
    with pytest.raises(ValueError) as info:
        GaussianMixture(*args)
    assert str(info.value) == message


def test_invalid_gaussians_say_what_is_wrong():
    for sigma in (0.0, np.inf, np.nan):
        with pytest.raises(ValueError, match=r"^a Gaussian error model needs sigma_m > 0, got "):
            Gaussian(sigma)
    with pytest.raises(ValueError) as info:
        Gaussian(1.0, mean_m=np.nan)
    assert str(info.value) == "a Gaussian error model needs a finite mean_m, got nan"
