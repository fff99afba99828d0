"""Tests of hapsplan.orbits.kepler: Kepler's equation and the orbit-plane rotation."""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from hapsplan.orbits.kepler import plane_to_ecef, solve_kepler


def test_solve_kepler_matches_a_bracketing_root_finder():
    """Newton with fixed iterations vs SciPy's Brent root of E - e sin E - M on [-pi, pi]."""
    rng = np.random.default_rng(5)
    m = rng.uniform(-3 * math.pi, 3 * math.pi, 400)
    e = rng.uniform(0.0, 0.95, 400)
    got = solve_kepler(m, e)
    for mk, ek, ecc in zip(m, e, got, strict=True):
        m_wrapped = (mk + math.pi) % (2 * math.pi) - math.pi
        ref = brentq(lambda x, mw=m_wrapped, ee=ek: x - ee * math.sin(x) - mw, -math.pi, math.pi)
        assert abs(ecc - ref) < 1e-12


def test_plane_to_ecef_is_a_rotation():
    """|r| is kept; an equatorial orbit (i = 0) has z = 0 and longitude node + u."""
    r = np.full(5, 26_560e3)
    u = np.linspace(0.0, 6.0, 5)
    pos = plane_to_ecef(r, u, np.full(5, 0.96), np.full(5, 1.3))
    np.testing.assert_allclose(np.linalg.norm(pos, axis=-1), r, rtol=1e-15)
    eq = plane_to_ecef(r, u, np.zeros(5), np.full(5, 1.3))
    np.testing.assert_allclose(eq[:, 2], 0.0, atol=1e-6)
    lon = np.arctan2(eq[:, 1], eq[:, 0])
    np.testing.assert_allclose(np.cos(lon - (u + 1.3)), 1.0, atol=1e-12)


def test_solve_kepler_on_a_dense_grid_of_high_eccentricities():
    """Every M of an 801-point grid over [-pi, pi] (M = 0 and +-pi included) at e = 0.8 ... 0.95,
    where Newton's start matters most, against a bracketing root finder."""
    m = np.linspace(-math.pi, math.pi, 801)
    for e in (0.0, 0.5, 0.8, 0.9, 0.95):
        got = solve_kepler(m, np.full_like(m, e))
        ref = np.array(
            [
                brentq(
                    lambda x, mk=mk, ee=e: x - ee * math.sin(x) - mk, -math.pi, math.pi, xtol=1e-15
                )
                for mk in m
            ]
        )
        # +-pi are the same anomaly: compare on the circle
        np.testing.assert_allclose(np.sin(got - ref), 0.0, atol=1e-12)
        np.testing.assert_allclose(np.cos(got - ref), 1.0, atol=1e-12)
        assert np.all(np.abs(got) <= math.pi + 1e-12)
