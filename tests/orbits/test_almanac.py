"""Tests of hapsplan.orbits.almanac: YUMA parsing, the week rollover and the age guard."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from hapsplan.geodesy import look_angles
from hapsplan.orbits import (
    AlmanacConstellation,
    SatelliteSet,
    TleConstellation,
    load_constellation,
)
from orbits.orbit_data import TLE_2022_GPS, WALL_ST_ECEF, YUMA


def _prn_ids(sats: SatelliteSet) -> dict[str, int]:
    return {sid: k for k, sid in enumerate(sats.ids) if sid}


def test_almanac_week_rollover_health_and_toa(almanac):
    # Week 149 + 2 x 1024 = 2197; toa 405 504 s = Thu 16:38:24 GPST = 16:38:06 UTC (18 s).
    assert set(almanac.full_weeks) == {2197}
    assert almanac.toa_utc == datetime(2022, 2, 17, 16, 38, 6, tzinfo=UTC)
    assert almanac.unhealthy_prns == (11,)
    assert 11 not in almanac.prns and len(almanac.prns) == 30
    assert "unhealthy PRNs left out: 11" in almanac.source
    inferred = AlmanacConstellation.from_yuma(YUMA, reference_utc=datetime(2022, 3, 1, tzinfo=UTC))
    assert set(inferred.full_weeks) == {2197}
    older = AlmanacConstellation.from_yuma(YUMA, reference_utc=datetime(2001, 1, 1, tzinfo=UTC))
    assert set(older.full_weeks) == {1173}
    assert len(AlmanacConstellation.from_yuma(YUMA, 2, include_unhealthy=True).prns) == 31
    with pytest.raises(ValueError, match="week_rollover"):
        AlmanacConstellation.from_yuma(YUMA, week_rollover=-1)


def test_rollover_is_resolved_from_the_configured_epoch(almanac):
    """The pipeline loads ``load_constellation("almanac", path)`` and asks for its epochs.

    Nothing depends on today's date: the week 149 almanac is GPS week 2197 at a 2022 epoch
    and week 1173 at a 2002 epoch (the same orbits one rollover, 19.6 years, earlier).
    """
    lazy = load_constellation("almanac", YUMA)
    assert lazy.rollover_from_epoch
    with pytest.raises(ValueError, match="resolved from the epoch"):
        _ = lazy.full_weeks
    epoch_2022 = datetime(2022, 2, 18, 6, tzinfo=UTC)
    assert set(lazy.resolved_at(epoch_2022).full_weeks) == {2197}
    np.testing.assert_array_equal(lazy.at(epoch_2022).ecef_m, almanac.at(epoch_2022).ecef_m)
    epoch_2002 = datetime(2002, 7, 4, 6, tzinfo=UTC)
    assert set(lazy.resolved_at(epoch_2002).full_weeks) == {1173}
    one_back = AlmanacConstellation.from_yuma(YUMA, week_rollover=1)
    assert one_back.toa_utc == datetime(2002, 7, 4, 16, 38, 11, tzinfo=UTC)  # 13 leap s then
    np.testing.assert_array_equal(lazy.at(epoch_2002).ecef_m, one_back.at(epoch_2002).ecef_m)


def test_almanac_far_from_its_week_is_refused(almanac):
    """An epoch 20 years from the almanac's week is refused with one sentence."""
    far = datetime(2042, 2, 17, 16, tzinfo=UTC)
    for cons in (almanac, load_constellation("almanac", YUMA)):
        with pytest.raises(ValueError, match="days from the time of applicability") as info:
            cons.at(far)
        text = str(info.value)
        assert text.startswith(f"epoch {far.isoformat()} is more than 30 days")
        assert text.endswith(".") and "\n" not in text
    assert "2022-02-17 16:38 UTC" in str(
        pytest.raises(ValueError, almanac.at, far).value
    )  # names the data's epoch
    toa = almanac.toa_utc
    assert len(almanac.at(toa + timedelta(days=29.9))) == 30
    assert len(almanac.at(toa - timedelta(days=29.9))) == 30
    with pytest.raises(ValueError, match="more than 30 days"):
        almanac.at(toa + timedelta(days=30.1))


def test_almanac_agrees_with_13_day_old_tle(almanac):
    """Almanac (km-level at toa) vs the 2022-02-04 TLEs propagated 13 days.

    TLEs degrade by ~1-3 km/day, so 13 days allow up to ~40 km for the worst satellite and
    ~13 km typically; an 18 s leap-second error alone would put every satellite ~70 km off.
    """
    tle = TleConstellation.from_file(TLE_2022_GPS)
    epoch = almanac.toa_utc
    a_sats, t_sats = almanac.at(epoch), tle.at(epoch)
    a_ids, t_ids = _prn_ids(a_sats), _prn_ids(t_sats)
    common = sorted(set(a_ids) & set(t_ids))
    assert len(common) == 30
    a_pos = a_sats.ecef_m[[a_ids[s] for s in common]]
    t_pos = t_sats.ecef_m[[t_ids[s] for s in common]]
    d_km = np.linalg.norm(a_pos - t_pos, axis=1) / 1e3
    print(f"\nalmanac vs 13-day-old TLE: median {np.median(d_km):.1f} km, max {d_km.max():.1f} km")
    assert np.median(d_km) < 13.0
    assert d_km.max() < 40.0

    # Look angles from Wall Street: 40 km at >= 20 000 km range is <= 0.12 deg.
    aa = look_angles(WALL_ST_ECEF, a_pos)[0]
    u = a_pos - WALL_ST_ECEF
    v = t_pos - WALL_ST_ECEF
    cos_sep = np.sum(u * v, axis=1) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
    sep_deg = np.degrees(np.arccos(np.clip(cos_sep, -1.0, 1.0)))
    vis = aa[:, 1] >= 10.0
    el_t = look_angles(WALL_ST_ECEF, t_pos)[0][:, 1]
    print(f"visible {vis.sum()}: max direction difference {sep_deg[vis].max():.3f} deg")
    assert vis.sum() >= 6
    assert sep_deg[vis].max() < 0.15
    assert np.abs(aa[vis, 1] - el_t[vis]).max() < 0.15
