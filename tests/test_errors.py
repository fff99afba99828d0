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


# ------------------------------------------------------ numpy kernels, SciPy's floats exactly
def test_logsumexp_kernel_gives_scipys_floats_bit_for_bit():
    from scipy.special import logsumexp

    from hapsplan.errors import _logsumexp

    rng = np.random.default_rng(7)
    cases = [
        rng.normal(scale=30.0, size=(257, 3)),
        rng.normal(scale=800.0, size=(64, 5)),  # terms far below the largest
        np.array([[0.0, 0.0, -1.0], [-np.inf, -np.inf, -np.inf], [2.0, -np.inf, 2.0]]),
        np.array([[np.inf, 1.0], [np.nan, 0.0], [-1e308, -1e308]]),
        np.array([1.5, -3.0, 1.5]),  # 1-D, a tie for the largest
    ]
    for a in cases:
        for keepdims in (False, True):
            ours = _logsumexp(a, keepdims=keepdims)
            theirs = logsumexp(a, axis=-1, keepdims=keepdims)
            np.testing.assert_array_equal(ours, theirs)
            assert np.shape(ours) == np.shape(theirs)


def test_simpson_kernel_gives_scipys_floats_bit_for_bit():
    from scipy.integrate import simpson

    from hapsplan.errors import _simpson_odd

    rng = np.random.default_rng(3)
    for n in (3, 5, 2001, 4097):
        x = np.linspace(-40.0, 55.0, n)
        y = np.exp(-0.5 * (x / 7.0) ** 2) * (1 + rng.random(n))
        assert _simpson_odd(y, x) == float(simpson(y, x=x))
        x_uneven = np.sort(rng.uniform(-1.0, 1.0, n))
        assert _simpson_odd(y, x_uneven) == float(simpson(y, x=x_uneven))
    with pytest.raises(ValueError, match="odd number"):
        _simpson_odd(np.ones(4), np.arange(4.0))
