"""The 3D CRLB against closed-form DOP geometries of the GNSS textbooks.

With equal ``psi = 1/sigma^2`` on every link the CRLB is ``sigma * PDOP`` (E. D. Kaplan and
C. J. Hegarty, *Understanding GPS/GNSS*, 3rd ed., 2017; P. Misra and P. Enge, *Global
Positioning System*, 2nd ed., 2006). ``docs/theory.md`` §5 derives the bound
``CRLB_3D >= 3 / sqrt(sum psi)`` (``PDOP >= 3 / sqrt(n)``), which geometries with
``sum u = 0`` and ``sum u u^T`` proportional to the identity reach. Tolerances are lengths
[m] (1e-9 m) or dimensionless DOP values (1e-12).
"""

import numpy as np
import pytest

from hapsplan import crlb_3d_m


def unit(az_deg, el_deg):
    az, el = np.radians(az_deg), np.radians(el_deg)
    return np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], -1)


def test_zenith_and_three_on_the_horizon():
    # A = diag(3/2, 3/2, 1), b = -(0, 0, 1), c = 4, so S = diag(3/2, 3/2, 3/4) and
    # PDOP^2 = tr S^-1 = 2/3 + 2/3 + 4/3 = 8/3.
    u = unit(np.array([0.0, 0.0, 120.0, 240.0]), np.array([90.0, 0.0, 0.0, 0.0]))
    assert crlb_3d_m(u, np.ones(4)) == pytest.approx(np.sqrt(8 / 3), rel=0, abs=1e-12)
    assert crlb_3d_m(u, np.full(4, 0.01)) == pytest.approx(10 * np.sqrt(8 / 3), rel=0, abs=1e-9)


def test_octahedron_reaches_the_lower_bound():
    u = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])
    assert crlb_3d_m(u, np.ones(6)) == pytest.approx(3 / np.sqrt(6), rel=0, abs=1e-12)


def test_regular_tetrahedron_reaches_the_lower_bound():
    u = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1.0]]) / np.sqrt(3)
    assert crlb_3d_m(u, np.ones(4)) == pytest.approx(1.5, rel=0, abs=1e-12)
    # Rotated and with sigma = 7 m (a LOS HAPS): 7 * 3 / 2 m.
    q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))
    assert crlb_3d_m(u @ q.T, np.full(4, 1 / 49)) == pytest.approx(10.5, rel=0, abs=1e-9)


def test_no_geometry_beats_three_over_sqrt_sum_psi():
    rng = np.random.default_rng(5)
    u = unit(rng.uniform(0, 360, (2000, 9)), rng.uniform(10, 90, (2000, 9)))
    psi = rng.uniform(0.001, 0.03, (2000, 9))
    bound_m = 3 / np.sqrt(psi.sum(-1))
    crlb_m = crlb_3d_m(u, psi)
    assert np.all(crlb_m >= bound_m - 1e-9)
    # Sources above a 10 deg mask stay well above it: the bound is loose but not vacuous.
    assert np.median(crlb_m / bound_m) > 1.2
