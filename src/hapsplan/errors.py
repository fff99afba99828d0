"""Pseudorange error models and their Fisher information.

Each link contributes ``psi * h^T h`` to the Fisher information matrix, where ``psi`` is the
Fisher information of the pseudorange error density with respect to a shift of its
location (paper eq. (5)). For a Gaussian ``psi = 1/sigma^2``; for a Gaussian mixture it has
no closed form and is integrated numerically, as the paper does (``docs/theory.md`` §3-§4).

References
----------
.. [1] S. M. Kay, *Fundamentals of Statistical Signal Processing: Estimation Theory*,
       Prentice Hall, 1993, Sec. 3.
.. [2] H. Zheng, M. Atia, H. Yanikomeroglu, "Optimized Deployment of HAPS Systems for GNSS
       Localization Enhancement in Urban Environments", arXiv:2602.07876v1, Table I.
.. [3] P. Blanchard, D. J. Higham, N. J. Higham, "Accurately computing the log-sum-exp and
       softmax functions," *IMA J. Numer. Anal.*, vol. 41, no. 4, pp. 2311-2330, 2021.
.. [4] K. V. Cartwright, "Simpson's rule cumulative integration with MS Excel and
       irregularly-spaced data," *J. Math. Sci. Math. Educ.*, vol. 12, no. 2, pp. 1-9, 2017.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Gaussian",
    "GaussianMixture",
    "ErrorModel",
    "LinkErrorModels",
    "fisher_information",
    "PAPER_TABLE_I",
]

#: Half-width of the quadrature domain around each component, in standard deviations.
#: The truncated mass beyond 12 sigma is below 1e-32, far below double precision.
QUADRATURE_HALF_WIDTH_SIGMA = 12.0
#: Quadrature nodes per unit of the narrowest component's standard deviation.
QUADRATURE_NODES_PER_SIGMA = 40


@dataclass(frozen=True)
class Gaussian:
    """Zero-mean (or biased) Gaussian pseudorange error.

    Parameters
    ----------
    sigma_m : float
        Standard deviation [m], > 0.
    mean_m : float
        Mean (bias) [m]; it does not change the Fisher information.
    """

    sigma_m: float
    mean_m: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.sigma_m) and self.sigma_m > 0):
            raise ValueError(f"a Gaussian error model needs sigma_m > 0, got {self.sigma_m!r}")
        if not np.isfinite(self.mean_m):
            raise ValueError(f"a Gaussian error model needs a finite mean_m, got {self.mean_m!r}")

    def as_mixture(self) -> GaussianMixture:
        """The same density as a one-component mixture."""
        return GaussianMixture((self.mean_m,), (self.sigma_m,), (1.0,))


@dataclass(frozen=True)
class GaussianMixture:
    """Gaussian-mixture pseudorange error, ``p(x) = sum_k w_k N(x; mu_k, sigma_k^2)``.

    Parameters
    ----------
    means_m : sequence of float
        Component means [m].
    sigmas_m : sequence of float
        Component standard deviations [m], each > 0.
    weights : sequence of float
        Component weights, each >= 0, summing to 1 (within 1e-9).
    """

    means_m: tuple[float, ...]
    sigmas_m: tuple[float, ...]
    weights: tuple[float, ...]
    _arrays: tuple[np.ndarray, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        means = np.asarray(self.means_m, dtype=float).ravel()
        sigmas = np.asarray(self.sigmas_m, dtype=float).ravel()
        weights = np.asarray(self.weights, dtype=float).ravel()
        if not (means.size == sigmas.size == weights.size) or means.size == 0:
            raise ValueError(
                "a Gaussian mixture needs the same non-zero number of means, sigmas and weights, "
                f"got {means.size}, {sigmas.size} and {weights.size}"
            )
        if not (np.all(np.isfinite(means)) and np.all(np.isfinite(sigmas))):
            raise ValueError("a Gaussian mixture needs finite means and sigmas")
        if np.any(sigmas <= 0):
            raise ValueError(
                f"a Gaussian mixture needs every sigma > 0, got {tuple(sigmas.tolist())}"
            )
        if np.any(weights < 0) or abs(weights.sum() - 1.0) > 1e-9:  # pragma: no mutate (§2.3-2)
            raise ValueError(
                f"Gaussian-mixture weights must be >= 0 and sum to 1, got {tuple(weights.tolist())}"
            )
        object.__setattr__(self, "means_m", tuple(means.tolist()))
        object.__setattr__(self, "sigmas_m", tuple(sigmas.tolist()))
        object.__setattr__(self, "weights", tuple(weights.tolist()))
        object.__setattr__(self, "_arrays", (means, sigmas, weights))

    def log_pdf(self, x_m: np.ndarray) -> np.ndarray:
        """Log density at ``x_m`` [log 1/m], computed with log-sum-exp."""
        means, sigmas, weights = self._arrays
        x = np.asarray(x_m, dtype=float)[..., None]  # pragma: no mutate (§2.3-1)
        with np.errstate(divide="ignore"):
            log_w = np.log(weights)
        log_c = log_w - 0.5 * np.log(2 * np.pi) - np.log(sigmas) - 0.5 * ((x - means) / sigmas) ** 2
        return _log_sum_exp(log_c)

    def score(self, x_m: np.ndarray) -> np.ndarray:
        """Score ``d/dx log p(x)`` [1/m], from the component responsibilities."""
        means, sigmas, weights = self._arrays
        x = np.asarray(x_m, dtype=float)[..., None]  # pragma: no mutate (§2.3-1)
        with np.errstate(divide="ignore"):
            log_w = np.log(weights)
        log_c = log_w - 0.5 * np.log(2 * np.pi) - np.log(sigmas) - 0.5 * ((x - means) / sigmas) ** 2
        resp = np.exp(log_c - _log_sum_exp(log_c)[..., None])
        return np.sum(resp * (-(x - means) / sigmas**2), axis=-1)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw ``n`` errors [m]."""
        means, sigmas, weights = self._arrays
        k = rng.choice(means.size, size=n, p=weights)
        return rng.normal(means[k], sigmas[k])

    @cached_property
    def variance_m2(self) -> float:
        """Variance of the mixture [m^2]."""
        means, sigmas, weights = self._arrays
        mean = np.sum(weights * means)
        return float(np.sum(weights * (sigmas**2 + (means - mean) ** 2)))


ErrorModel = Gaussian | GaussianMixture


# The two numerical steps of psi are written out below (``docs/theory.md`` §4) rather than
# imported from SciPy: importing ``scipy.special`` and ``scipy.integrate`` costs about a fifth
# of a whole default run, for two formulas. They are the forms SciPy 1.17 evaluates, so psi
# is SciPy's float bit for bit (``tests/test_errors.py`` compares them with ``==``).
def _log_sum_exp(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """``log sum_j exp(a_j)`` over the last axis of finite log terms, without overflow.

    The largest term ``a_max`` (``m`` of them where they tie) is taken out of the sum,
    ``a_max + log m + log1p(sum_{a_j < a_max} exp(a_j - a_max) / m)`` [3]_, which keeps the
    small terms' precision. Every term of a mixture's log density is finite (a component of
    weight zero gives ``-inf``, and at least one weight is positive).
    """
    a_max = np.max(a, axis=-1, keepdims=True)
    is_max = a == a_max
    m = np.sum(is_max, axis=-1, keepdims=True)  # an exact count; promoted where used
    rest = np.sum(np.exp(np.where(is_max, -np.inf, a) - a_max), axis=-1, keepdims=True)
    return (np.log1p(rest / m) + np.log(m) + a_max)[..., 0]


def _simpson(y: NDArray[np.float64], x: NDArray[np.float64]) -> float:
    """Composite Simpson integral of samples ``y`` at increasing abscissae ``x`` (odd count).

    Each pair of intervals ``h0, h1`` contributes the integral of the parabola through its
    three samples, ``(h0 + h1)/6 [(2 - h1/h0) y0 + (h0 + h1)^2/(h0 h1) y1 + (2 - h0/h1) y2]``
    [4]_; on a uniform grid this is the textbook ``h/3 (y0 + 4 y1 + y2)``. The rule is written
    for the grid as stored, whose spacings differ from each other by rounding.
    """
    h = np.diff(x)
    h0, h1 = h[0::2], h[1::2]
    hsum = h0 + h1
    h0divh1 = h0 / h1
    terms = (
        hsum
        / 6.0
        * (
            y[0:-2:2] * (2.0 - 1.0 / h0divh1)
            + y[1:-1:2] * (hsum * (hsum / (h0 * h1)))
            + y[2::2] * (2.0 - h0divh1)
        )
    )
    return float(np.sum(terms))


def fisher_information(model: ErrorModel) -> float:
    """Fisher information of a pseudorange error density for its location [1/m^2].

    ``psi = integral p'(x)^2 / p(x) dx = E[s(X)^2]`` with the score ``s = d/dx log p``.
    A Gaussian gives ``1 / sigma^2`` in closed form. A mixture is integrated with
    composite Simpson quadrature on a uniform grid covering every component to
    ``QUADRATURE_HALF_WIDTH_SIGMA`` standard deviations, evaluating the integrand in the log
    domain so that the tails give no 0/0 (``docs/theory.md`` §4).

    Parameters
    ----------
    model : Gaussian or GaussianMixture
        The error density.

    Returns
    -------
    float
        ``psi`` [1/m^2]; it is invariant to a common shift of all means.
    """
    if isinstance(model, Gaussian):
        return 1.0 / model.sigma_m**2
    if not isinstance(model, GaussianMixture):
        raise TypeError(f"fisher_information needs a Gaussian or GaussianMixture, got {model!r}")
    means, sigmas, _ = model._arrays
    lo = float(np.min(means - QUADRATURE_HALF_WIDTH_SIGMA * sigmas))
    hi = float(np.max(means + QUADRATURE_HALF_WIDTH_SIGMA * sigmas))
    n = int(np.ceil((hi - lo) / np.min(sigmas) * QUADRATURE_NODES_PER_SIGMA)) | 1  # odd
    x = np.linspace(lo, hi, max(n, 2001))
    integrand = np.exp(model.log_pdf(x)) * model.score(x) ** 2
    return _simpson(integrand, x)


@dataclass(frozen=True)
class LinkErrorModels:
    """Error models of one source type (satellite or HAPS) for LOS and NLOS links."""

    los: ErrorModel
    nlos: ErrorModel

    @cached_property
    def psi_los_per_m2(self) -> float:
        """Fisher information of a LOS link [1/m^2]."""
        return fisher_information(self.los)

    @cached_property
    def psi_nlos_per_m2(self) -> float:
        """Fisher information of an NLOS link [1/m^2]."""
        return fisher_information(self.nlos)


#: The paper's Table I: satellite and HAPS pseudorange errors for LOS and NLOS links.
#: HAPS means and sigmas are 70 % of the satellite values with the same weights.
PAPER_TABLE_I: dict[str, LinkErrorModels] = {
    "satellite": LinkErrorModels(
        los=Gaussian(10.0),
        nlos=GaussianMixture((20.0, 40.0, 120.0), (15.0, 20.0, 50.0), (0.5, 0.4, 0.1)),
    ),
    "haps": LinkErrorModels(
        los=Gaussian(7.0),
        nlos=GaussianMixture((14.0, 28.0, 84.0), (10.0, 15.0, 35.0), (0.5, 0.4, 0.1)),
    ),
}
