"""The error models against the paper's Table I and their Fisher information.

Table I of the paper (H. Zheng, M. Atia, H. Yanikomeroglu, arXiv:2602.07876v1) gives the
pseudorange error of each link type; ``docs/theory.md`` §4 lists the ``psi`` each gives. The
reference ``psi`` values were computed independently by Simpson quadrature, adaptive quadrature
and a Monte-Carlo estimate, which agree; they are given to 10 decimals, so the tolerance is half
a unit of the last digit, 5e-11 m^-2 (about 0.5 mm in ``sigma_eq``).
"""

import math

import pytest

from hapsplan import Gaussian, GaussianMixture, fisher_information
from hapsplan.errors import PAPER_TABLE_I

#: Table I: (mean(s) [m], std dev(s) [m], weight(s)) per source and condition.
TABLE_I = {
    ("satellite", "los"): ((0.0,), (10.0,), (1.0,)),
    ("satellite", "nlos"): ((20.0, 40.0, 120.0), (15.0, 20.0, 50.0), (0.5, 0.4, 0.1)),
    ("haps", "los"): ((0.0,), (7.0,), (1.0,)),
    ("haps", "nlos"): ((14.0, 28.0, 84.0), (10.0, 15.0, 35.0), (0.5, 0.4, 0.1)),
}

#: psi [1/m^2] and sigma_eq = psi^-1/2 [m] of each model.
PSI_PER_M2 = {
    ("satellite", "los"): (0.0100000000, 10.0000),
    ("satellite", "nlos"): (0.0022286726, 21.1825),
    ("haps", "los"): (0.0204081633, 7.0000),
    ("haps", "nlos"): (0.0046784549, 14.6200),
}


def _parameters(model):
    if isinstance(model, Gaussian):
        return (model.mean_m,), (model.sigma_m,), (1.0,)
    assert isinstance(model, GaussianMixture)
    return model.means_m, model.sigmas_m, model.weights


@pytest.mark.parametrize("key", list(TABLE_I), ids=lambda k: "-".join(k))
def test_models_are_table_i(key):
    source, condition = key
    model = getattr(PAPER_TABLE_I[source], condition)
    assert _parameters(model) == TABLE_I[key]


@pytest.mark.parametrize("key", list(PSI_PER_M2), ids=lambda k: "-".join(k))
def test_psi_of_each_model(key):
    source, condition = key
    psi_ref, sigma_eq_ref_m = PSI_PER_M2[key]
    links = PAPER_TABLE_I[source]
    psi = links.psi_los_per_m2 if condition == "los" else links.psi_nlos_per_m2
    assert psi == pytest.approx(psi_ref, rel=0, abs=5e-11)
    assert psi == fisher_information(getattr(links, condition))
    assert 1 / math.sqrt(psi) == pytest.approx(sigma_eq_ref_m, rel=0, abs=5e-5)
