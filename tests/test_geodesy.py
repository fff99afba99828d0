"""Geodesy unit tests: special points, round trips, HAPS look angles and shapes.

The formulas are in ``docs/theory.md`` §1; the checks against pyproj and the gnss_lib_py vectors
are in ``tests/validation/``.
"""

import numpy as np
import pytest

from hapsplan import geodesy


def test_lla_to_ecef_equator_and_pole():
    np.testing.assert_allclose(geodesy.lla_to_ecef([0, 0, 0]), [6378137.0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(geodesy.lla_to_ecef([90, 0, 0])[2], 6356752.314245, atol=1e-6)


def test_wall_street_vector_and_round_trip():
    lla = np.array([40.7060, -74.0090, 0.0])
    ecef = geodesy.lla_to_ecef(lla)
    np.testing.assert_allclose(ecef, [1333890.449, -4654588.139, 4137727.831], atol=1e-3)
    np.testing.assert_allclose(geodesy.ecef_to_lla(ecef), lla, atol=1e-9)


def test_haps_look_angles_vectors():
    rx = geodesy.lla_to_ecef([40.7060, -74.0090, 0.0])
    haps = geodesy.lla_to_ecef([[41.605322, -74.0090, 20000.0], [41.206, -74.009, 20000.0]])
    az, el, rng = geodesy.look_angles(rx, haps)[0].T
    np.testing.assert_allclose(az[0], 0.0, atol=1e-3)
    np.testing.assert_allclose(el, [10.8564, 19.5296], atol=1e-4)
    np.testing.assert_allclose(rng, [102011.5, 59100.5], atol=0.1)


def test_shapes_broadcast():
    lla = np.zeros((4, 5, 3))
    assert geodesy.lla_to_ecef(lla).shape == (4, 5, 3)
    assert geodesy.ecef_to_lla(geodesy.lla_to_ecef(lla)).shape == (4, 5, 3)
    assert geodesy.look_angles(np.ones((2, 3)) * 7e6, np.ones((7, 3)) * 2e7).shape == (2, 7, 3)


def test_enu_rotation_is_proper_and_up_is_the_height_gradient():
    rng = np.random.default_rng(4)
    lat = rng.uniform(-89, 89, 20)
    lon = rng.uniform(-180, 180, 20)
    rot = geodesy.enu_rotation(lat, lon)
    np.testing.assert_allclose(
        rot @ np.swapaxes(rot, -1, -2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-15
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-15)
    # A 1 m step along each ENU axis changes the geodetic height by (0, 0, 1) m to first order.
    p = geodesy.lla_to_ecef(np.column_stack([lat, lon, np.full(20, 500.0)]))
    for axis, dh_m in ((0, 0.0), (1, 0.0), (2, 1.0)):
        h = geodesy.ecef_to_lla(p + rot[:, axis, :])[:, 2]
        np.testing.assert_allclose(h - 500.0, dh_m, atol=1e-6)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_ecef_to_lla_on_the_polar_axis(sign):
    b_m = 6_356_752.314245179  # WGS-84 semi-minor axis a (1 - f)
    lla = geodesy.ecef_to_lla([0.0, 0.0, sign * (b_m + 1234.5)])
    assert lla[0] == pytest.approx(sign * 90.0, abs=1e-12)
    assert lla[2] == pytest.approx(1234.5, abs=1e-6)


def test_zenith_azimuth_is_zero():
    az, el, rng_m = geodesy.enu_look_angles([[0.0, 0.0, 2.0e7], [1e-7, 0.0, 2.0e7]]).T
    np.testing.assert_array_equal(az, [0.0, 0.0])
    np.testing.assert_allclose(el, 90.0, atol=1e-9)
    np.testing.assert_allclose(rng_m, 2.0e7)


def test_a_single_point_converts_like_a_batch_of_one():
    lla = np.array([40.7069, -74.0113, 35.0])
    ecef = geodesy.lla_to_ecef(lla)
    assert ecef.shape == (3,)
    one = geodesy.ecef_to_lla(ecef)
    assert one.shape == (3,)
    np.testing.assert_array_equal(one, geodesy.ecef_to_lla(ecef[None])[0])
    np.testing.assert_allclose(one, lla, rtol=0, atol=1e-9)


def test_azimuth_of_a_sub_metre_horizontal_offset_and_no_warning_at_zero_range():
    import warnings

    # 0.5 m east and 10 m up: azimuth 90 deg, elevation atan(10 / 0.5)
    az, el, rng = geodesy.enu_look_angles([0.5, 0.0, 10.0])
    assert az == pytest.approx(90.0) and el == pytest.approx(np.degrees(np.arctan(20.0)))
    assert geodesy.enu_look_angles([0.0, -0.3, 0.0])[0] == pytest.approx(180.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # 0 / 0 at zero range stays quiet
        az, el, rng = geodesy.enu_look_angles([0.0, 0.0, 0.0])
    assert az == 0.0 and rng == 0.0 and np.isnan(el)
