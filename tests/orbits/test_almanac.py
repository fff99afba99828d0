"""Tests of hapsplan.orbits.almanac: YUMA parsing, the week rollover and the age guard."""

from __future__ import annotations

import math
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


def _yuma_records(text: str) -> list[dict[str, float]]:
    """The records of a YUMA file as {first word of the label: value}, parsed by hand."""
    records: list[dict[str, float]] = []
    for line in text.splitlines():
        if line.startswith("*"):
            records.append({})
        elif ":" in line:
            label, value = line.split(":", 1)
            records[-1][label.split("(")[0].strip().lower()] = float(value)
    return records


def _table_20_iv_almanac(rec: dict[str, float], tk: float) -> np.ndarray:
    """IS-GPS-200 Table 20-IV with only the almanac's Keplerian terms, as a scalar loop."""
    mu, we = 3.986005e14, 7.2921151467e-5
    a = rec["sqrt"] ** 2
    e = rec["eccentricity"]
    mk = rec["mean anom"] + math.sqrt(mu / a**3) * tk
    ek = mk
    for _ in range(60):  # fixed-point iteration, contraction factor e
        ek = mk + e * math.sin(ek)
    nu = math.atan2(math.sqrt(1 - e * e) * math.sin(ek), math.cos(ek) - e)
    phi = nu + rec["argument of perigee"]
    r = a * (1 - e * math.cos(ek))
    om = (
        rec["right ascen at week"]
        + (rec["rate of right ascen"] - we) * tk
        - we * rec["time of applicability"]
    )
    inc = rec["orbital inclination"]
    xp, yp = r * math.cos(phi), r * math.sin(phi)
    return np.array(
        [
            xp * math.cos(om) - yp * math.cos(inc) * math.sin(om),
            xp * math.sin(om) + yp * math.cos(inc) * math.cos(om),
            yp * math.sin(inc),
        ]
    )


@pytest.mark.parametrize("hours", [0.0, 5.5, -30.0, 24.0 * 12])
def test_almanac_matches_table_20_iv_worked_as_a_scalar_loop(almanac, hours):
    """Every healthy satellite against the almanac algorithm coded here from IS-GPS-200.

    Time by hand: toa = GPS week 149 + 2 x 1024 = 2197, second 405 504, and GPS time is UTC
    + 18 s in 2022, so tk = (t_UTC + 18 s) - (1980-01-06 + 2197 weeks + 405 504 s). Same
    equations, so agreement to rounding (< 1 mm); one leap second would be 3.9 km.
    """
    records = [r for r in _yuma_records(YUMA.read_text()) if r["health"] == 0]
    assert [int(r["id"]) for r in records] == list(almanac.prns)
    toa_gpst = datetime(1980, 1, 6, tzinfo=UTC) + timedelta(weeks=2197, seconds=405504)
    t_utc = toa_gpst - timedelta(seconds=18) + timedelta(hours=hours)
    tk = (t_utc + timedelta(seconds=18) - toa_gpst).total_seconds()
    got = almanac.at(t_utc)
    ref = np.array([_table_20_iv_almanac(r, tk) for r in records])
    assert got.ids == tuple(f"G{int(r['id']):02d}" for r in records)
    assert got.names == tuple(f"GPS PRN {int(r['id']):02d}" for r in records)
    assert np.linalg.norm(got.ecef_m - ref, axis=1).max() < 1e-3


def _records_text(n: int = 2, **changes: dict[int, str]) -> str:
    """The first n records of the fixture, with some lines of some records replaced."""
    blocks = YUMA.read_text().strip().split("\n\n")[:n]
    out = []
    for k, block in enumerate(blocks):
        lines = block.splitlines()
        for label, per_record in changes.items():
            if k in per_record:
                idx = next(j for j, ln in enumerate(lines) if ln.lower().startswith(label))
                lines[idx] = per_record[k]
        out.append("\n".join(lines))
    return "\n\n".join(out) + "\n"


def _write(tmp_path, text: str, name: str = "alm.txt"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_yuma_refusals_are_one_exact_sentence(tmp_path):
    long_line = "this is a line of some other file, far longer than forty characters"
    cases = [
        (
            "ID:                         01\n",
            ": line 1: not a YUMA almanac line ('ID:                         01').",
        ),
        (long_line + "\n", f": line 1: not a YUMA almanac line ({long_line[:40]!r})."),
        (_records_text(1, week={0: "Weak:  149"}), ": line 14: unknown YUMA field 'Weak'."),
        (
            _records_text(1, week={0: "week:  149: 3"}),
            ": line 14: cannot read '149: 3' as a number.",
        ),
        ("\n   \n", " contains no YUMA almanac records."),
        (
            _records_text(2, week={1: ""}, eccentricity={1: ""}),
            ": line 16: almanac record lacks e, week.",
        ),
        (_records_text(1, health={0: "Health:  063"}), " has no healthy satellites."),
    ]
    for text, message in cases:
        path = _write(tmp_path, text)
        with pytest.raises(ValueError) as info:
            AlmanacConstellation.from_yuma(path)
        assert str(info.value) == f"{path}{message}", text


def test_yuma_week_forms_and_the_source_they_give(tmp_path):
    """A file with full weeks (>= 1024, from week 1024 on) is taken as it is; 10-bit weeks take
    the given rollover, one fixed from a reference epoch, or one resolved per epoch."""
    two = _records_text(2, week={0: "week:  1024", 1: "week:  1025"})
    full = AlmanacConstellation.from_yuma(_write(tmp_path, two, "full.txt"))
    assert full.full_weeks == (1024, 1025) and not full.rollover_from_epoch
    assert (
        full.source
        == "YUMA almanac full.txt (GPS week 1024, full week in file, toa 405504 s; 2 sats)"
    )
    text = _records_text(
        3,
        week={1: "week:  150"},
        **{"time of applicability": {0: "Time of Applicability(s):  61440.0000"}},
        health={2: "Health:  063"},
    )
    path = _write(tmp_path, text, "mixed.txt")
    given = AlmanacConstellation.from_yuma(path, week_rollover=0)
    assert given.full_weeks == (149, 150)
    assert given.source == (
        "YUMA almanac mixed.txt (GPS week 149, week_rollover=0, toa 61440 s; 2 sats; "
        "unhealthy PRNs left out: 03)"
    )
    ref = AlmanacConstellation.from_yuma(path, reference_utc=datetime(2022, 3, 1, tzinfo=UTC))
    assert ref.full_weeks == (2197, 2198)
    assert ref.source == (
        "YUMA almanac mixed.txt (GPS week 2197, rollover 2 from 2022-03-01, toa 61440 s; "
        "2 sats; unhealthy PRNs left out: 03)"
    )
    lazy = AlmanacConstellation.from_yuma(path)
    assert lazy.source == (
        "YUMA almanac mixed.txt (GPS week 149 mod 1024, rollover resolved from the epoch, "
        "toa 61440 s; 2 sats; unhealthy PRNs left out: 03)"
    )
    kept = AlmanacConstellation.from_yuma(path, week_rollover=2, include_unhealthy=True)
    assert kept.prns == (1, 2, 3) and kept.unhealthy_prns == ()
    assert kept.source.endswith("toa 61440 s; 3 sats)")
    healthy = AlmanacConstellation.from_yuma(_write(tmp_path, _records_text(2), "ok.txt"), 2)
    assert healthy.unhealthy_prns == ()
    assert healthy.source.endswith("(GPS week 2197, week_rollover=2, toa 405504 s; 2 sats)")
    sick = _records_text(3, health={0: "Health:  063", 2: "Health:  001"})
    two_bad = AlmanacConstellation.from_yuma(_write(tmp_path, sick, "sick.txt"), 2)
    assert two_bad.unhealthy_prns == (1, 3) and two_bad.source.endswith(
        "1 sats; unhealthy PRNs left out: 01, 03)"
    )


def test_lazy_almanac_keeps_its_source_and_unhealthy_list_when_resolved(almanac):
    lazy = load_constellation("almanac", YUMA)
    with pytest.raises(ValueError) as info:
        _ = lazy.toa_utc
    assert str(info.value) == (
        f"the week rollover of {lazy.source} is resolved from the epoch; "
        "call resolved_at(epoch_utc) first."
    )
    fixed = lazy.resolved_at(datetime(2022, 2, 18, tzinfo=UTC))
    assert fixed.source == lazy.source and fixed.unhealthy_prns == (11,)
    assert (
        not fixed.rollover_from_epoch
        and fixed.resolved_at(datetime(2002, 1, 1, tzinfo=UTC)) is fixed
    )
    sats = almanac.at(almanac.toa_utc)
    assert sats.source == almanac.source
    far = almanac.toa_utc + timedelta(days=31)
    with pytest.raises(ValueError) as info:
        almanac.at(far)
    assert str(info.value) == (
        f"epoch {far.isoformat()} is more than 30 days from the time of applicability of "
        f"{almanac.source} (2022-02-17 16:38 UTC); almanac orbits degrade with age, so use an "
        "almanac near the epoch."
    )


def _elements(m: int = 2, **over) -> dict:
    """Almanac elements of the first m fixture satellites, some replaced."""
    rec = [r for r in _yuma_records(YUMA.read_text())][:m]
    el = {
        "prns": [int(r["id"]) for r in rec],
        "full_week": [2197] * m,
        "toa_s": [r["time of applicability"] for r in rec],
        "e": [r["eccentricity"] for r in rec],
        "i_rad": [r["orbital inclination"] for r in rec],
        "omega_dot_rad_s": [r["rate of right ascen"] for r in rec],
        "sqrt_a": [r["sqrt"] for r in rec],
        "omega0_rad": [r["right ascen at week"] for r in rec],
        "arg_perigee_rad": [r["argument of perigee"] for r in rec],
        "m0_rad": [r["mean anom"] for r in rec],
        "source": "test",
    }
    el.update(over)
    return el


def test_almanac_element_limits_at_their_edges(almanac):
    """e in [0, 0.95] (both ends accepted), sqrt(A) > 0, finite fields, 10-bit lazy weeks."""
    one = AlmanacConstellation(**_elements(1))
    assert one.prns == (1,) and len(one.at(almanac.toa_utc)) == 1
    np.testing.assert_array_equal(
        one.at(almanac.toa_utc).ecef_m[0], almanac.at(almanac.toa_utc).ecef_m[0]
    )
    for e in (0.0, 0.95):
        AlmanacConstellation(**_elements(2, e=[e, 0.01]))
    AlmanacConstellation(**_elements(2, sqrt_a=[1.0, 5153.6]))
    AlmanacConstellation(**_elements(2, full_week=[1023, 0], rollover_from_epoch=True))
    cases = [
        (_elements(0), "an almanac needs at least one satellite."),
        (_elements(2, e=[0.01, -1e-9]), "almanac eccentricities must lie in [0, 0.95]."),
        (_elements(2, e=[0.9500001, 0.01]), "almanac eccentricities must lie in [0, 0.95]."),
        (_elements(2, sqrt_a=[5153.6, 0.0]), "almanac sqrt(A) must be positive."),
        (_elements(2, sqrt_a=[-5153.6, 5153.6]), "almanac sqrt(A) must be positive."),
        (_elements(2, m0_rad=[0.0, float("nan")]), "almanac field m0_rad has non-finite values."),
        (_elements(2, toa_s=[float("inf"), 0.0]), "almanac field toa_s has non-finite values."),
        (
            _elements(2, full_week=[149, 1024], rollover_from_epoch=True),
            "rollover_from_epoch needs 10-bit weeks (0-1023).",
        ),
    ]
    for kwargs, message in cases:
        with pytest.raises(ValueError) as info:
            AlmanacConstellation(**kwargs)
        assert str(info.value) == message


def test_week_rollover_zero_is_the_first_gps_epoch():
    zero = AlmanacConstellation.from_yuma(YUMA, week_rollover=0)
    assert set(zero.full_weeks) == {149}
    # 1980-01-06 + 149 weeks + 405 504 s = Thursday 1982-11-18 16:38:24 GPST; GPS time was
    # then 2 s ahead of UTC (leap seconds of 1981-07-01 and 1982-07-01)
    assert zero.toa_utc == datetime(1982, 11, 18, 16, 38, 22, tzinfo=UTC)
    with pytest.raises(ValueError) as info:
        AlmanacConstellation.from_yuma(YUMA, week_rollover=-1)
    assert str(info.value) == "week_rollover must be >= 0, got -1."


def test_an_almanac_across_the_2019_rollover_names_the_first_records_rollover(tmp_path):
    """Records of week 1023 and week 0 around the rollover of 2019-04-07 (GPS week 2048) are
    GPS weeks 2047 and 2048; the source names the rollover of the file's first record."""
    ref = datetime(2019, 4, 10, tzinfo=UTC)
    for first, second, weeks, k in (("1023", "0", (2047, 2048), 1), ("0", "1023", (2048, 2047), 2)):
        text = _records_text(2, week={0: f"week:  {first}", 1: f"week:  {second}"})
        cons = AlmanacConstellation.from_yuma(_write(tmp_path, text), reference_utc=ref)
        assert cons.full_weeks == weeks
        assert f"(GPS week {weeks[0]}, rollover {k} from 2019-04-10, toa 405504 s;" in cons.source
