"""Tests of hapsplan.orbits.nominal: Walker geometry and the absence of an age limit."""

from __future__ import annotations

import math
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from hapsplan.orbits import DEFAULT_EPOCH_UTC, NominalConstellation


def test_nominal_walkers_geometry():
    for cons, a_km, inc_deg, system in (
        (NominalConstellation.galileo(), 29_600.0, 56.0, "GAL"),
        (NominalConstellation.beidou_meo(), 27_906.0, 55.0, "BDS"),
        (NominalConstellation.glonass(), 25_510.0, 64.8, "GLO"),
    ):
        epochs = [DEFAULT_EPOCH_UTC + timedelta(minutes=20 * k) for k in range(72)]
        pos = np.stack([s.ecef_m for s in cons.at_many(epochs)])  # (T, 24, 3)
        r = np.linalg.norm(pos, axis=-1)
        assert pos.shape == (72, 24, 3)
        np.testing.assert_allclose(r, a_km * 1e3, rtol=1e-12)
        max_lat = np.degrees(np.arcsin(np.abs(pos[..., 2]) / r)).max()
        assert inc_deg - 1.0 < max_lat <= inc_deg + 1e-9
        assert "not the real sky" in cons.source
        assert set(cons.at(DEFAULT_EPOCH_UTC).systems) == {system}
    # Walker 24/3/1: planes 120 deg apart in RAAN; in-plane spacing 45 deg; z repeats each period.
    gal = NominalConstellation.galileo()
    period_s = 2 * math.pi * math.sqrt((29_600e3) ** 3 / 3.986004418e14)
    z0 = gal.at(DEFAULT_EPOCH_UTC).ecef_m[:, 2]
    z1 = gal.at(DEFAULT_EPOCH_UTC + timedelta(seconds=period_s)).ecef_m[:, 2]
    np.testing.assert_allclose(z1, z0, atol=1e-3)
    both = NominalConstellation.of(["GPS", "GAL"])
    assert len(both.at(DEFAULT_EPOCH_UTC)) == 48
    with pytest.raises(ValueError, match="T divisible by P"):
        NominalConstellation.walker("GAL", 25, 3, 1, 29_600e3, 56.0, 3.986004418e14)


def test_nominal_has_no_age_limit():
    """The model has no age (``docs/orbits.md``): decades from its 1993 reference epoch it is
    still the same circular model, with every slot at a = 26 559.7 km and |z| <= a sin 55 deg.
    """
    gps = NominalConstellation.gps24()
    assert gps.epoch_utc == datetime(1993, 7, 1, tzinfo=UTC)
    for epoch in (
        datetime(1980, 1, 6, tzinfo=UTC),
        DEFAULT_EPOCH_UTC,
        datetime(2100, 1, 1, tzinfo=UTC),
    ):
        sats = gps.at(epoch)
        r = np.linalg.norm(sats.ecef_m, axis=1)
        assert len(sats) == 24
        np.testing.assert_allclose(r, 26_559.7e3, rtol=1e-12)
        assert np.all(np.abs(sats.ecef_m[:, 2]) <= 26_559.7e3 * math.sin(math.radians(55.0)) + 1)


#: WGS-84 Earth rotation rate [rad/s] and the SPS PS reference epoch and GHA.
OMEGA_E = 7.2921151467e-5
T0 = datetime(1993, 7, 1, tzinfo=UTC)
GHA0_DEG = 279.060


def _inertial(cons: NominalConstellation, epoch: datetime) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (central difference over +-0.5 s) in the inertial frame whose
    x axis is Greenwich at t0 turned back by GHA(t0): ECEF rotated by GHA(t) about z."""

    def rotated(t: datetime) -> np.ndarray:
        theta = math.radians(GHA0_DEG) + OMEGA_E * (t - T0).total_seconds()
        x, y, z = cons.at(t).ecef_m.T
        c, s = math.cos(theta), math.sin(theta)
        return np.stack([c * x - s * y, s * x + c * y, z], axis=-1)

    half = timedelta(seconds=0.5)
    return rotated(epoch), rotated(epoch + half) - rotated(epoch - half)


def _orbit_elements(r: np.ndarray, v: np.ndarray):
    """Radius, speed, inclination, node right ascension and argument of latitude [deg]."""
    h = np.cross(r, v)
    h_hat = h / np.linalg.norm(h, axis=1, keepdims=True)
    inc = np.degrees(np.arccos(h_hat[:, 2]))
    node = np.degrees(np.arctan2(h_hat[:, 0], -h_hat[:, 1])) % 360.0
    n_hat = np.stack([np.cos(np.radians(node)), np.sin(np.radians(node)), 0 * node], axis=-1)
    m_hat = np.cross(h_hat, n_hat)
    u = np.degrees(np.arctan2(np.sum(r * m_hat, axis=1), np.sum(r * n_hat, axis=1))) % 360.0
    return np.linalg.norm(r, axis=1), np.linalg.norm(v, axis=1), inc, node, u


def _wrap_deg(x):
    return (np.asarray(x) + 180.0) % 360.0 - 180.0


@pytest.mark.parametrize("hours", [0.0, 1.5, 7.0, 26.0])
def test_gps24_slots_move_prograde_on_fixed_inertial_planes(hours):
    """In the inertial frame of the SPS PS epoch (Greenwich at GHA 279.060 deg, turning at
    omega_E), each slot keeps its table plane (RAAN, 55 deg) and runs prograde at the circular
    speed sqrt(mu / a) with mean motion n = sqrt(mu / a^3): u(t) = u0 + n t, Table 3-1's u0."""
    mu, a = 3.986005e14, 26_559_700.0
    n_deg_s = math.degrees(math.sqrt(mu / a**3))
    epoch = T0 + timedelta(hours=hours)
    r, v = _inertial(NominalConstellation.gps24(), epoch)
    radius, speed, inc, node, u = _orbit_elements(r, v)
    table_node = np.repeat([272.847, 332.847, 32.847, 92.847, 152.847, 212.847], 4)
    table_u0 = np.array(
        [268.126, 161.786, 11.676, 41.806, 80.956, 173.336, 309.976, 204.376]
        + [111.876, 11.796, 339.666, 241.556, 135.226, 265.446, 35.156, 167.356]
        + [197.046, 302.596, 66.066, 333.686, 238.886, 345.226, 105.206, 135.346]
    )
    np.testing.assert_allclose(radius, a, rtol=1e-12)
    np.testing.assert_allclose(speed, math.sqrt(mu / a), rtol=1e-6)
    np.testing.assert_allclose(inc, 55.0, atol=1e-6)
    np.testing.assert_allclose(_wrap_deg(node - table_node), 0.0, atol=1e-6)
    expected_u = table_u0 + n_deg_s * hours * 3600.0
    np.testing.assert_allclose(_wrap_deg(u - expected_u), 0.0, atol=1e-6)


@pytest.mark.parametrize(
    ("build", "system", "a_m", "inc_deg", "mu"),
    [
        ("galileo", "GAL", 29_600e3, 56.0, 3.986004418e14),
        ("beidou_meo", "BDS", 27_906e3, 55.0, 3.986004418e14),
        ("glonass", "GLO", 25_510e3, 64.8, 3.9860044e14),
    ],
)
def test_walker_24_3_1_planes_and_phases(build, system, a_m, inc_deg, mu):
    """Walker delta i:24/3/1 (Walker 1984): planes p = 0, 1, 2 at RAAN 120 p deg, 8 slots 45
    deg apart, and plane p phased by 360 F p / T = 15 p deg; at the SPS PS epoch (zero phase)
    and three hours later (phase + n t). Built inside the test, not at collection, so that a
    mutation test (which switches the mutant on per test) checks the mutated builder."""
    cons = getattr(NominalConstellation, build)()
    assert cons.names == tuple(f"{system} nominal {p}{s}" for p in "ABC" for s in range(1, 9))
    assert cons.systems == (system,) * 24
    plane = np.repeat([0, 1, 2], 8)
    slot = np.tile(np.arange(8), 3)
    for hours in (0.0, 3.0):
        r, v = _inertial(cons, T0 + timedelta(hours=hours))
        radius, speed, inc, node, u = _orbit_elements(r, v)
        np.testing.assert_allclose(radius, a_m, rtol=1e-12)
        np.testing.assert_allclose(speed, math.sqrt(mu / a_m), rtol=1e-6)
        np.testing.assert_allclose(inc, inc_deg, atol=1e-6)
        np.testing.assert_allclose(_wrap_deg(node - 120.0 * plane), 0.0, atol=1e-6)
        n_deg = math.degrees(math.sqrt(mu / a_m**3)) * hours * 3600.0
        np.testing.assert_allclose(_wrap_deg(u - 45.0 * slot - 15.0 * plane - n_deg), 0, atol=1e-6)


def test_walker_arguments_are_checked():
    one = NominalConstellation.walker("GAL", 1, 1, 0, 29_600e3, 56.0, 3.986004418e14)
    assert one.names == ("GAL nominal A1",)
    assert one.source == (
        "nominal GAL Walker 56:1/1/0, a 29600 km (statistical geometry, not the real sky)"
    )
    for total, planes in ((0, 3), (-3, 3), (24, 0), (24, -3), (25, 3)):
        with pytest.raises(ValueError) as info:
            NominalConstellation.walker("GAL", total, planes, 1, 29_600e3, 56.0, 3.986004418e14)
        assert str(info.value) == (
            f"a Walker constellation needs T divisible by P, got {total}/{planes}."
        )


def test_nominal_of_joins_parts_and_select_takes_them_apart():
    gps, gal, glo = (
        NominalConstellation.gps24(),
        NominalConstellation.galileo(),
        NominalConstellation.glonass(),
    )
    epoch = DEFAULT_EPOCH_UTC
    both = NominalConstellation.of(["gal", "GPS", "GAL"])  # order kept, repeats dropped
    assert both.source == "nominal GAL + GPS (statistical geometry)"
    assert both.names == gal.names + gps.names
    sats = both.at(epoch)
    assert sats.source == both.source
    np.testing.assert_array_equal(
        sats.ecef_m, np.vstack([gal.at(epoch).ecef_m, gps.at(epoch).ecef_m])
    )
    single = NominalConstellation.of("GLO")
    assert single.names == glo.names and single.source == glo.source
    np.testing.assert_array_equal(single.at(epoch).ecef_m, glo.at(epoch).ecef_m)
    three = NominalConstellation.of(["GPS", "GLO", "GAL"])
    kept = three.select(["GLO"])
    assert kept.names == glo.names and kept.systems == glo.systems and kept.source == three.source
    assert kept.epoch_utc == three.epoch_utc
    np.testing.assert_array_equal(kept.at(epoch).ecef_m, glo.at(epoch).ecef_m)
    assert gps.source == (
        "nominal GPS 24-slot (SPS PS 2001 Table 3-1; statistical geometry, not the real sky)"
    )
    assert gps.at(epoch).source == gps.source
    with pytest.raises(ValueError) as info:
        NominalConstellation.of([])
    assert str(info.value) == "no systems given for a nominal constellation."
