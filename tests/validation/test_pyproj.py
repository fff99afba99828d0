"""hapsplan.geodesy against pyproj (PROJ), an independent WGS-84 implementation.

``docs/theory.md`` §1. Tolerances are distances [m] and angles [deg]: 0.1 mm in ECEF and ENU
anywhere from the ground to GNSS altitudes, 1e-10 deg (about 10 um) in latitude and longitude.
"""

import numpy as np
import pyproj

from hapsplan import geodesy

#: Wall Street, the default scenario's city origin (deg, deg, m).
WALL_STREET_LLA = np.array([40.7060, -74.0090, 5.0])


def test_lla_to_ecef_and_back_match_epsg_4979_to_4978():
    rng = np.random.default_rng(1)
    lla = np.column_stack(
        [rng.uniform(-89.9, 89.9, 500), rng.uniform(-180, 180, 500), rng.uniform(-1e3, 2.5e7, 500)]
    )
    tr = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    x, y, z = tr.transform(lla[:, 1], lla[:, 0], lla[:, 2])
    ecef = geodesy.lla_to_ecef(lla)
    np.testing.assert_allclose(ecef, np.column_stack([x, y, z]), rtol=0, atol=1e-4)
    back = geodesy.ecef_to_lla(ecef)
    np.testing.assert_allclose(back[:, :2], lla[:, :2], rtol=0, atol=1e-10)
    np.testing.assert_allclose(back[:, 2], lla[:, 2], rtol=0, atol=1e-5)


def _pyproj_enu(lla: np.ndarray, origin: np.ndarray) -> np.ndarray:
    pipeline = (
        "+proj=pipeline +step +proj=cart +ellps=WGS84 "
        "+step +proj=topocentric +ellps=WGS84 "
        f"+lat_0={origin[0]} +lon_0={origin[1]} +h_0={origin[2]}"
    )
    tr = pyproj.Transformer.from_pipeline(pipeline)
    e, n, u = tr.transform(np.radians(lla[:, 1]), np.radians(lla[:, 0]), lla[:, 2], radians=True)
    return np.column_stack([e, n, u])


def test_enu_matches_pyproj_topocentric_for_haps_heights():
    rng = np.random.default_rng(2)
    lla = WALL_STREET_LLA + np.column_stack(
        [rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50), rng.uniform(0, 22e3, 50)]
    )
    enu = geodesy.lla_to_enu(lla, WALL_STREET_LLA)
    np.testing.assert_allclose(enu, _pyproj_enu(lla, WALL_STREET_LLA), rtol=0, atol=1e-4)
    np.testing.assert_allclose(geodesy.enu_to_lla(enu, WALL_STREET_LLA), lla, rtol=0, atol=1e-8)


def test_enu_and_elevation_match_pyproj_for_gnss_satellites():
    # Satellites at GPS altitude over the whole visible hemisphere and below the horizon.
    rng = np.random.default_rng(3)
    lla = np.column_stack(
        [rng.uniform(-30, 90, 200), rng.uniform(-150, 0, 200), rng.uniform(1.9e7, 2.1e7, 200)]
    )
    ref = _pyproj_enu(lla, WALL_STREET_LLA)
    enu = geodesy.lla_to_enu(lla, WALL_STREET_LLA)
    np.testing.assert_allclose(enu, ref, rtol=0, atol=1e-4)
    # Look angles from the ENU vector that pyproj gives.
    el_ref = np.degrees(np.arcsin(ref[:, 2] / np.linalg.norm(ref, axis=1)))
    az_ref = np.degrees(np.arctan2(ref[:, 0], ref[:, 1])) % 360.0
    rx = geodesy.lla_to_ecef(WALL_STREET_LLA)
    az, el, rng_m = geodesy.look_angles(rx, geodesy.lla_to_ecef(lla))[0].T
    np.testing.assert_allclose(el, el_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(az, az_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rng_m, np.linalg.norm(ref, axis=1), rtol=0, atol=1e-4)
    assert (el > 10).any() and (el < 0).any()
