"""Geodesy against textbook vectors (gnss.md §1) and pyproj."""

import numpy as np
import pytest

from hapsplan import geodesy

pyproj = pytest.importorskip("pyproj")


def test_lla_to_ecef_gnss_lib_py_vector():
    ecef = geodesy.lla_to_ecef([37.427112, -122.1764146, 16.0])
    np.testing.assert_allclose(
        ecef, [-2700628.97971166, -4292443.61165747, 3855152.80233124], atol=1e-6
    )


def test_lla_to_ecef_equator_and_pole():
    np.testing.assert_allclose(geodesy.lla_to_ecef([0, 0, 0]), [6378137.0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(geodesy.lla_to_ecef([90, 0, 0])[2], 6356752.314245, atol=1e-6)


def test_wall_street_vector_and_round_trip():
    lla = np.array([40.7060, -74.0090, 0.0])
    ecef = geodesy.lla_to_ecef(lla)
    np.testing.assert_allclose(ecef, [1333890.449, -4654588.139, 4137727.831], atol=1e-3)
    np.testing.assert_allclose(geodesy.ecef_to_lla(ecef), lla, atol=1e-9)


def test_against_pyproj_random_points():
    rng = np.random.default_rng(1)
    lla = np.column_stack(
        [rng.uniform(-89.9, 89.9, 500), rng.uniform(-180, 180, 500), rng.uniform(-1e3, 2.5e7, 500)]
    )
    tr = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    x, y, z = tr.transform(lla[:, 1], lla[:, 0], lla[:, 2])
    ecef = geodesy.lla_to_ecef(lla)
    np.testing.assert_allclose(ecef, np.column_stack([x, y, z]), atol=1e-4)
    back = geodesy.ecef_to_lla(ecef)
    np.testing.assert_allclose(back[:, :2], lla[:, :2], atol=1e-10)
    np.testing.assert_allclose(back[:, 2], lla[:, 2], atol=1e-5)


def test_enu_against_pyproj_topocentric():
    origin = np.array([40.7060, -74.0090, 5.0])
    rng = np.random.default_rng(2)
    lla = origin + np.column_stack(
        [rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50), rng.uniform(0, 22e3, 50)]
    )
    pipeline = (
        "+proj=pipeline +step +proj=cart +ellps=WGS84 "
        "+step +proj=topocentric +ellps=WGS84 "
        f"+lat_0={origin[0]} +lon_0={origin[1]} +h_0={origin[2]}"
    )
    tr = pyproj.Transformer.from_pipeline(pipeline)
    e, n, u = tr.transform(np.radians(lla[:, 1]), np.radians(lla[:, 0]), lla[:, 2], radians=True)
    enu = geodesy.lla_to_enu(lla, origin)
    np.testing.assert_allclose(enu, np.column_stack([e, n, u]), atol=1e-4)
    np.testing.assert_allclose(geodesy.enu_to_lla(enu, origin), lla, atol=1e-8)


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
def test_look_angles_gnss_lib_py_vectors(sat_over_a, el_deg, az_deg):
    a = 6378137.0
    angles = geodesy.look_angles([[a, 0, 0]], [np.array(sat_over_a) * a])[0, 0]
    assert angles[1] == pytest.approx(el_deg, abs=1e-9)
    if abs(el_deg) < 90:
        assert angles[0] == pytest.approx(az_deg, abs=1e-9)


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
