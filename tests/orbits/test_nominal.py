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
