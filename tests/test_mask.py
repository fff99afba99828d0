"""The elevation mask: one rule (``geodesy.above_elevation_mask``) for every caller.

Checked against independent geometry: sources placed exactly on the mask (on the geometric
horizon of an equator receiver, where the elevation is exactly 0), and receivers kilometres
from the city origin whose own geodetic up (from pyproj) keeps a source that the origin's up
would drop, and the other way round (``docs/theory.md`` §2).
"""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
import pyproj
import pytest
import shapely

from hapsplan import City, Scenario, geodesy, visibility
from hapsplan.orbits import SatelliteSet, visible_mask
from hapsplan.region import HapsRegion

EPOCH = datetime(2026, 3, 9, 18, 0, tzinfo=UTC)
WGS84_A_M = 6_378_137.0  # the equatorial radius: ECEF x of (0 deg, 0 deg, 0 m)
_TO_ECEF = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
_TO_LLA = pyproj.Transformer.from_crs("EPSG:4978", "EPSG:4979", always_xy=True)


def _pyproj_ecef(lla: np.ndarray) -> np.ndarray:
    lla = np.atleast_2d(lla)
    return np.column_stack(_TO_ECEF.transform(lla[:, 1], lla[:, 0], lla[:, 2]))


def _pyproj_frame(ecef: np.ndarray) -> np.ndarray:
    """East, north, up unit vectors (rows) at a point, from pyproj's geodetic lat/lon."""
    lon, lat, _ = _TO_LLA.transform(*ecef)
    la, lo = np.radians(lat), np.radians(lon)
    return np.array(
        [
            [-np.sin(lo), np.cos(lo), 0.0],
            [-np.sin(la) * np.cos(lo), -np.sin(la) * np.sin(lo), np.cos(la)],
            [np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)],
        ]
    )


def _elevation_deg(rx_ecef: np.ndarray, src_ecef: np.ndarray) -> float:
    d = src_ecef - rx_ecef
    return float(np.degrees(np.arcsin(_pyproj_frame(rx_ecef)[2] @ d / np.linalg.norm(d))))


def _open_city(origin_lla) -> City:
    # one small building far from every receiver and source: every link is line of sight
    return City.from_footprints([shapely.box(-5e4, -5e4, -4.999e4, -4.999e4)], [1.0], origin_lla)


def _sats(ecef: np.ndarray) -> SatelliteSet:
    n = len(ecef)
    return SatelliteSet(
        names=tuple(f"S{i}" for i in range(n)),
        systems=("GPS",) * n,
        ecef_m=ecef,
        epoch_utc=EPOCH,
        source="test",
    )


# ------------------------------------------------------------------ a source on the mask
# A receiver at (0 deg, 0 deg, 0 m) has ECEF (a, 0, 0) and up (1, 0, 0), both exact; a source
# displaced from it along ECEF y (due east) is exactly on the horizon: elevation 0 exactly.
ON_HORIZON_ECEF = np.array([[WGS84_A_M, 2.6e7, 0.0], [WGS84_A_M, -2.0e7, 0.0]])
ZENITH_ECEF = np.array([[WGS84_A_M + 2.0e7, 0.0, 0.0], [WGS84_A_M + 2.1e7, 1e6, 0.0]])


def test_a_source_exactly_on_the_mask_is_kept_by_every_mask_function():
    rx = np.array([[WGS84_A_M, 0.0, 0.0]])
    src = np.vstack([ON_HORIZON_ECEF, ZENITH_ECEF, [[WGS84_A_M - 1e5, 2e6, 0.0]]])
    # independent elevations: 0, 0, 90, about 87, and below the horizon
    assert _elevation_deg(rx[0], src[0]) == 0.0 and _elevation_deg(rx[0], src[1]) == 0.0
    expected = np.array([[True, True, True, True, False]])
    for fn in (geodesy.elevation_mask, visibility.elevation_mask, visible_mask):
        np.testing.assert_array_equal(fn(rx, src, 0.0), expected)
        # a mask a nanodegree above 0 drops the two horizon sources
        above = fn(rx, src, 1e-9)
        np.testing.assert_array_equal(above, [[False, False, True, True, False]])


def test_scenario_keeps_a_satellite_and_a_haps_exactly_on_the_mask():
    origin = np.array([0.0, 0.0, 0.0])
    rx_enu = np.zeros((1, 3))
    sats = _sats(np.vstack([ON_HORIZON_ECEF, ZENITH_ECEF]))
    haps_enu = np.array([[[3.0e4, 0.0, 0.0], [0.0, 0.0, 2.0e4]]])  # due east on the horizon
    for mask, on_mask_kept in ((0.0, True), (1e-9, False)):
        scenario = Scenario(
            city=_open_city(origin),
            receivers_enu_m=rx_enu,
            satellites=(sats,),
            region=HapsRegion(center_lla=origin),
            elevation_mask_deg=mask,
        )
        links = scenario.satellite_links[0]
        np.testing.assert_array_equal(links["visible"][0], [on_mask_kept] * 2 + [True] * 2)
        assert links["n_links"][0] == (4 if on_mask_kept else 2)
        haps = scenario.haps_links(haps_enu)
        np.testing.assert_array_equal(haps["visible"][0, 0], [on_mask_kept, True])
        names = {s["name"] for s in scenario.region_center_satellites()}
        assert names == ({"S0", "S1", "S2", "S3"} if on_mask_kept else {"S2", "S3"})


# ------------------------------------------------------ each receiver's own geodetic up
ORIGIN = np.array([40.7060, -74.0090, 0.0])
MASK_DEG = 10.0


def _far_receivers_and_sources(range_m: float):
    """Receivers 15 km east and 15 km west of the origin and, for each, a source due east in
    its own geodetic frame (pyproj), 0.04 deg above the mask for the east receiver and 0.04 deg
    below it for the west one. The two ups lean 0.135 deg east and west of the origin's, which
    turns both answers round if the origin's up were used."""
    rot = _pyproj_frame(_pyproj_ecef(ORIGIN)[0])
    rx_enu = np.array([[15_000.0, 0.0, 2.0], [-15_000.0, 0.0, 2.0]])
    rx_ecef = _pyproj_ecef(ORIGIN)[0] + rx_enu @ rot
    src = []
    for r, (sign, el) in zip(
        rx_ecef, ((1.0, MASK_DEG + 0.04), (1.0, MASK_DEG - 0.04)), strict=True
    ):
        e, n, u = _pyproj_frame(r)
        el_r = np.radians(el)
        src.append(r + range_m * (np.cos(el_r) * sign * e + np.sin(el_r) * u))
    return rx_enu, rx_ecef, np.array(src)


@pytest.mark.parametrize("kind", ["satellite", "haps"])
def test_the_mask_uses_each_receivers_own_up_kilometres_from_the_origin(kind):
    range_m = 2.2e7 if kind == "satellite" else 1.1e5
    rx_enu, rx_ecef, src_ecef = _far_receivers_and_sources(range_m)
    el = np.array([[_elevation_deg(r, s) for s in src_ecef] for r in rx_ecef])
    assert el[0, 0] == pytest.approx(MASK_DEG + 0.04, abs=1e-9)
    assert el[1, 1] == pytest.approx(MASK_DEG - 0.04, abs=1e-9)
    # from the origin's up, the answers would be the other way round
    up0 = _pyproj_frame(_pyproj_ecef(ORIGIN)[0])[2]
    for i, above in ((0, False), (1, True)):
        d = src_ecef[i] - rx_ecef[i]
        assert (np.degrees(np.arcsin(up0 @ d / np.linalg.norm(d))) >= MASK_DEG) == above
    expected = el >= MASK_DEG
    assert expected[0, 0] and not expected[1, 1]
    np.testing.assert_array_equal(geodesy.elevation_mask(rx_ecef, src_ecef, MASK_DEG), expected)
    sats = _sats(src_ecef if kind == "satellite" else np.zeros((0, 3)))
    scenario = Scenario(
        city=_open_city(ORIGIN),
        receivers_enu_m=rx_enu,
        satellites=(sats,),
        region=HapsRegion(center_lla=ORIGIN),
        elevation_mask_deg=MASK_DEG,
    )
    if kind == "satellite":
        visible = scenario.satellite_links[0]["visible"]
    else:
        haps_enu = scenario.haps_lla_to_region_enu(geodesy.ecef_to_lla(src_ecef))
        visible = scenario.haps_links(haps_enu[None])["visible"][0]
    np.testing.assert_array_equal(visible, expected)


def test_sources_closer_than_a_metre_use_their_true_direction():
    rx = np.array([[WGS84_A_M, 0.0, 0.0]])  # up is ECEF x
    src = rx + np.array([[0.5, 0.0, 0.0], [0.3 * np.sin(np.radians(5.0)), 0.3, 0.0]])
    np.testing.assert_array_equal(geodesy.elevation_mask(rx, src, 10.0), [[True, False]])
    np.testing.assert_array_equal(geodesy.elevation_mask(rx, src, 4.0), [[True, True]])
