"""hapsplan against the published test vectors of gnss_lib_py.

Provenance: gnss_lib_py, the Python GNSS library of the Stanford NAV Lab (MIT licence), files
``tests/utils/test_coordinates.py`` (fixtures ``local_lla`` / ``local_ecef``,
``test_geodetic_to_ned``, and ``fixture_expected_elaz`` with ``set_sv_pos`` / ``set_rx_pos``)
and ``tests/utils/test_dop.py`` (``fixture_simple_sat_scenario`` and
``fixture_simple_sat_expected_dop``, 2024). The numbers below are copied from those fixtures;
gnss_lib_py itself is not needed. gnss_lib_py writes the design-matrix row as ``[+u, 1]``,
hapsplan as ``[-u, 1]`` (``docs/theory.md`` §3): the covariances agree up to the sign of the
position-clock terms.

Tolerances: 1 um in ECEF (the vector is given to 10 nm), 1 mm in the local frame (given to
0.1 um by gnss_lib_py, which checks its own code to 1 cm), 1e-9 deg in look angles and 1e-12 in
the dimensionless DOP values (closed forms).
"""

import numpy as np
import pytest

from hapsplan import crlb_3d_m, geodesy
from hapsplan.constants import WGS84_A_M
from hapsplan.crlb import fisher_matrix

# test_coordinates.py: local_lla [deg, deg, m] and local_ecef [m].
LOCAL_LLA = np.array([37.427112, -122.1764146, 16.0])
LOCAL_ECEF_M = np.array([-2700628.97971166, -4292443.61165747, 3855152.80233124])


def test_geodetic_to_ecef_vector():
    np.testing.assert_allclose(geodesy.lla_to_ecef(LOCAL_LLA), LOCAL_ECEF_M, rtol=0, atol=1e-6)
    np.testing.assert_allclose(geodesy.ecef_to_lla(LOCAL_ECEF_M), LOCAL_LLA, rtol=0, atol=1e-9)


def test_geodetic_to_local_frame_vector():
    # test_geodetic_to_ned: (38 deg, -122 deg, 0 m) in the NED frame of local_lla.
    ned_m = np.array([63598.8877483255, 15494.9039975858, 352.834573334931])
    enu = geodesy.lla_to_enu([38.0, -122.0, 0.0], LOCAL_LLA)
    np.testing.assert_allclose(enu, [ned_m[1], ned_m[0], -ned_m[2]], rtol=0, atol=1e-3)


@pytest.mark.parametrize(
    ("sat_over_a", "el_deg", "az_deg"),
    [
        ((1.25, 0, 0), 90.0, 0.0),
        ((0.75, 0, 0), -90.0, 0.0),
        ((1, 1, 0), 0.0, 90.0),
        ((1, -1, 0), 0.0, 270.0),
        ((1, 0, 1), 0.0, 0.0),
        ((1, 0, -1), 0.0, 180.0),
    ],
)
def test_look_angle_vectors(sat_over_a, el_deg, az_deg):
    # fixture_expected_elaz: receiver at (a, 0, 0), satellites at multiples of a.
    a = WGS84_A_M
    az, el, _ = geodesy.look_angles([[a, 0, 0]], [np.array(sat_over_a) * a])[0, 0]
    assert el == pytest.approx(el_deg, abs=1e-9)
    # gnss_lib_py lists az 0 at the zenith and the nadir, where azimuth is undefined.
    assert az == pytest.approx(az_deg, abs=1e-9)


# test_dop.py: five satellites and their expected DOP matrix (east, north, up, clock).
DOP_EL_DEG = np.array([0, 0, 45, 45, 90.0])
DOP_AZ_DEG = np.array([0, 90, 180, 270, 360.0])
_R2 = np.sqrt(2.0)
DOP_MATRIX = 0.25 * np.array(
    [
        [25 / 3 - 2 * _R2, 17 / 3 - 2 * _R2, 5 + _R2, -5 + _R2],
        [17 / 3 - 2 * _R2, 25 / 3 - 2 * _R2, 5 + _R2, -5 + _R2],
        [5 + _R2, 5 + _R2, 9 + 4 * _R2, -5 - 2 * _R2],
        [-5 + _R2, -5 + _R2, -5 - 2 * _R2, 5.0],
    ]
)
PDOP = 0.5 * np.sqrt(77 / 3)


def _enu_units(az_deg, el_deg):
    az, el = np.radians(az_deg), np.radians(el_deg)
    return np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], -1)


def test_dop_vector_pdop():
    u = _enu_units(DOP_AZ_DEG, DOP_EL_DEG)
    assert crlb_3d_m(u, np.ones(5)) == pytest.approx(PDOP, rel=0, abs=1e-12)
    # With sigma = 10 m on every link the bound is sigma * PDOP [m].
    assert crlb_3d_m(u, np.full(5, 0.01)) == pytest.approx(10.0 * PDOP, rel=0, abs=1e-9)


def test_dop_vector_full_matrix():
    u = _enu_units(DOP_AZ_DEG, DOP_EL_DEG)
    q = np.linalg.inv(fisher_matrix(u, np.ones(5)))
    flip = np.diag([-1.0, -1.0, -1.0, 1.0])  # [-u, 1] -> [+u, 1]
    np.testing.assert_allclose(flip @ q @ flip, DOP_MATRIX, rtol=0, atol=1e-12)
    assert np.sqrt(np.trace(q)) == pytest.approx(np.sqrt(23 / 3), abs=1e-12)  # GDOP
    assert np.sqrt(q[0, 0] + q[1, 1]) == pytest.approx(np.sqrt(25 / 6 - _R2), abs=1e-12)  # HDOP
    assert np.sqrt(q[2, 2]) == pytest.approx(np.sqrt(9 / 4 + _R2), abs=1e-12)  # VDOP
    assert np.sqrt(q[3, 3]) == pytest.approx(0.5 * np.sqrt(5), abs=1e-12)  # TDOP
