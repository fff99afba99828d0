"""Tests of hapsplan.orbits against independent references and physical properties."""

from __future__ import annotations

import gzip
import math
import re
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from conftest import shared_data
from hapsplan.geodesy import ecef_to_lla, lla_to_ecef, look_angles
from hapsplan.orbits import (
    DEFAULT_EPOCH_UTC,
    AlmanacConstellation,
    Constellation,
    NominalConstellation,
    RinexNavConstellation,
    SatelliteSet,
    TleConstellation,
    default_constellation,
    leap_seconds,
    load_constellation,
    visible_mask,
)

WALL_ST_LLA = (40.7060, -74.0090, 0.0)
WALL_ST_ECEF = lla_to_ecef(WALL_ST_LLA)
#: Earth rotation rate relative to the mean equinox per UT1 second [rad/s] (GMST rate).
GMST_RATE_RAD_S = 7.2921158553e-5

YUMA = "orbits/almanac/almanac.yuma.week0149.405504.txt"
TLE_2022_GPS = "orbits/tle_2022-02-04/gps-ops.txt"
BRDC_2015 = "orbits/rinex/brdc2800.15n"
ELKO_2018 = "orbits/rinex/ELKO00USA_R_20182100000_01D_MN.rnx.gz"


def _prn_ids(sats: SatelliteSet) -> dict[str, int]:
    return {sid: k for k, sid in enumerate(sats.ids) if sid}


# =========================================================================== TLE
def test_tle_matches_skyfield_itrs_at_default_epoch():
    """SGP4 + GMST82 rotation equals Skyfield's ITRS position of the same TLE.

    Skyfield computes TEME -> GCRS with GMST82 - GAST and the IAU 2000/2006 matrix, and
    GCRS -> ITRS with the inverse, so with the same UT1 both give R3(GMST82(UT1)) r_TEME and
    differ only by rounding: assert < 1 cm. With DUT1 = 0 (the default) the difference must be
    exactly a rotation by GMST_rate * DUT1 about the pole: |d| = rho * rate * |DUT1|.
    """
    skyfield_api = pytest.importorskip("skyfield.api")
    framelib = pytest.importorskip("skyfield.framelib")
    ts = skyfield_api.load.timescale(builtin=True)
    t = ts.from_datetime(DEFAULT_EPOCH_UTC)
    dut1_s = float(t.dut1)
    shipped = default_constellation()
    ref = np.array(
        [
            skyfield_api.EarthSatellite(l1, l2, name, ts).at(t).frame_xyz(framelib.itrs).m
            for (l1, l2), name in zip(shipped.lines, shipped.names, strict=True)
        ]
    )
    with_dut1 = TleConstellation(
        shipped.names, shipped.systems, shipped.lines, "test", dut1_s=dut1_s
    ).at(DEFAULT_EPOCH_UTC)
    err_m = np.linalg.norm(with_dut1.ecef_m - ref, axis=1)
    print(f"\nTLE vs Skyfield ITRS, same DUT1 ({dut1_s:.4f} s): max {err_m.max():.2e} m")
    assert len(with_dut1) == 32
    assert err_m.max() < 0.01

    plain = shipped.at(DEFAULT_EPOCH_UTC)
    err0_m = np.linalg.norm(plain.ecef_m - ref, axis=1)
    rho_m = np.hypot(ref[:, 0], ref[:, 1])
    expected_m = rho_m * GMST_RATE_RAD_S * abs(dut1_s)
    print(f"TLE (DUT1 = 0) vs Skyfield: max {err0_m.max():.1f} m (rotation by DUT1)")
    np.testing.assert_allclose(err0_m, expected_m, atol=1e-3)
    assert err0_m.max() < 200.0  # |DUT1| < 0.11 s in 2026; far below TLE accuracy (~1 km)


def test_tle_epochs_names_ids_and_radius():
    shipped = default_constellation()
    first, last = shipped.validity_utc
    assert first == min(shipped.epochs_utc) and last == max(shipped.epochs_utc)
    assert (
        datetime(2026, 3, 3, 9, 25, tzinfo=UTC) <= first < datetime(2026, 3, 3, 9, 26, tzinfo=UTC)
    )
    assert (
        datetime(2026, 3, 9, 21, 58, tzinfo=UTC) <= last < datetime(2026, 3, 9, 21, 59, tzinfo=UTC)
    )
    assert first < DEFAULT_EPOCH_UTC < last
    assert set(shipped.systems) == {"GPS"}
    assert shipped.ids[shipped.names.index("GPS BIIF-7  (PRN 09)")] == "G09"
    assert isinstance(shipped, Constellation)
    sats = shipped.at(DEFAULT_EPOCH_UTC)
    r_km = np.linalg.norm(sats.ecef_m, axis=1) / 1e3
    # GPS a = 26 560 km, e < 0.02: r within a (1 +- e) ~ +-530 km.
    assert np.all(np.abs(r_km - 26_560.0) < 600.0)


def test_tle_two_line_file_and_system_inference(tmp_path: Path):
    shipped = default_constellation()
    bare = tmp_path / "bare.tle"
    bare.write_text("\n".join(f"{a}\n{b}" for a, b in shipped.lines) + "\n")
    with pytest.raises(ValueError, match="cannot infer the GNSS system"):
        TleConstellation.from_file(bare)
    two = TleConstellation.from_file(bare, system="GPS")
    assert two.names[0].startswith("NORAD ")
    np.testing.assert_array_equal(
        two.at(DEFAULT_EPOCH_UTC).ecef_m, shipped.at(DEFAULT_EPOCH_UTC).ecef_m
    )
    for rel, system, sample in (
        ("orbits/tle_2022-02-04/galileo.txt", "GAL", "E11"),
        ("orbits/tle_2022-02-04/beidou.txt", "BDS", "C19"),
        ("orbits/tle_2022-02-04/glo-ops.txt", "GLO", None),
    ):
        cons = TleConstellation.from_file(shared_data(rel))
        assert set(cons.systems) == {system}
        if sample:
            assert sample in cons.ids


def test_tle_bad_checksum_names_file_and_line(tmp_path: Path):
    lines = default_constellation().lines
    bad_l2 = lines[1][1][:68] + str((int(lines[1][1][68]) + 1) % 10)
    text = f"GPS A\n{lines[0][0]}\n{lines[0][1]}\nGPS B\n{lines[1][0]}\n{bad_l2}\n"
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(ValueError, match=r"bad\.txt: line 6: TLE checksum mismatch"):
        TleConstellation.from_file(path)


def test_naive_epoch_is_rejected():
    with pytest.raises(ValueError, match="naive"):
        default_constellation().at(datetime(2026, 3, 9, 18))


def test_visible_gps_count_from_wall_street_at_default_epoch():
    sats = default_constellation().at(DEFAULT_EPOCH_UTC)
    mask = visible_mask(WALL_ST_ECEF, sats.ecef_m, 10.0)
    count = int(mask.sum())
    print(f"\nvisible GPS from Wall St at {DEFAULT_EPOCH_UTC:%Y-%m-%d %H:%M}Z, 10 deg: {count}")
    assert mask.shape == (1, 32)
    assert 8 <= count <= 12  # ~31 operational GPS: 8-12 in view (gnss.md section 4)


def test_visible_mask_shapes_and_threshold():
    sats = default_constellation().at(DEFAULT_EPOCH_UTC)
    rx = np.stack([WALL_ST_ECEF, lla_to_ecef((-33.9, 151.2, 30.0))])
    mask = visible_mask(rx, sats.ecef_m, 10.0)
    el = look_angles(rx, sats.ecef_m)[..., 1]
    assert mask.shape == (2, 32)
    np.testing.assert_array_equal(mask, el >= 10.0)
    assert visible_mask(rx, np.zeros((0, 3)), 10.0).shape == (2, 0)
    assert visible_mask(WALL_ST_ECEF, sats.ecef_m, -90.0).all()


# =========================================================================== almanac
@pytest.fixture(scope="module")
def almanac() -> AlmanacConstellation:
    return AlmanacConstellation.from_yuma(shared_data(YUMA), week_rollover=2)


def test_almanac_week_rollover_health_and_toa(almanac):
    # Week 149 + 2 x 1024 = 2197; toa 405 504 s = Thu 16:38:24 GPST = 16:38:06 UTC (18 s).
    assert set(almanac.full_weeks) == {2197}
    assert almanac.toa_utc == datetime(2022, 2, 17, 16, 38, 6, tzinfo=UTC)
    assert almanac.unhealthy_prns == (11,)
    assert 11 not in almanac.prns and len(almanac.prns) == 30
    assert "unhealthy PRNs left out: 11" in almanac.source
    path = shared_data(YUMA)
    inferred = AlmanacConstellation.from_yuma(path, reference_utc=datetime(2022, 3, 1, tzinfo=UTC))
    assert set(inferred.full_weeks) == {2197}
    older = AlmanacConstellation.from_yuma(path, reference_utc=datetime(2001, 1, 1, tzinfo=UTC))
    assert set(older.full_weeks) == {149 + 1024}
    assert len(AlmanacConstellation.from_yuma(path, 2, include_unhealthy=True).prns) == 31
    with pytest.raises(ValueError, match="week_rollover"):
        AlmanacConstellation.from_yuma(path, week_rollover=-1)


def test_almanac_agrees_with_13_day_old_tle(almanac):
    """Almanac (km-level at toa) vs the 2022-02-04 TLEs propagated 13 days.

    TLEs degrade by ~1-3 km/day, so 13 days allow up to ~40 km for the worst satellite and
    ~13 km typically; an 18 s leap-second error alone would put every satellite ~70 km off.
    """
    tle = TleConstellation.from_file(shared_data(TLE_2022_GPS))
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


# =========================================================================== RINEX
_V3_START = re.compile(r"^[A-Z][ 0-9]\d ")
_V2_START = re.compile(r"^[ \d]\d ")


def _split_rinex(text: str) -> tuple[list[str], list[list[str]], bool]:
    """Header lines and record blocks, independently of the module's parser."""
    lines = text.splitlines()
    v3 = float(lines[0][:9]) >= 3
    end = next(k for k, ln in enumerate(lines) if "END OF HEADER" in ln)
    start = _V3_START if v3 else _V2_START
    blocks: list[list[str]] = []
    for ln in lines[end + 1 :]:
        if start.match(ln):
            blocks.append([ln])
        elif ln.strip():
            blocks[-1].append(ln)
    return lines[: end + 1], blocks, v3


def _block_values(block: list[str], v3: bool) -> list[float]:
    c0, c1 = (23, 4) if v3 else (22, 3)
    fields = [block[0][c0 + 19 * k : c0 + 19 * (k + 1)] for k in range(3)]
    for ln in block[1:]:
        fields += [ln[c1 + 19 * k : c1 + 19 * (k + 1)] for k in range(4)]
    return [float(f.replace("D", "E")) if f.strip() else math.nan for f in fields]


def _block_id(block: list[str], v3: bool) -> str:
    return block[0][:3] if v3 else f"G{int(block[0][:2]):02d}"


def _read(path: Path) -> str:
    raw = path.read_bytes()
    return (gzip.decompress(raw) if raw[:2] == b"\x1f\x8b" else raw).decode()


def _write_records(path: Path, header: list[str], blocks: list[list[str]]) -> Path:
    path.write_text("\n".join(header + [ln for b in blocks for ln in b]) + "\n")
    return path


@pytest.fixture(scope="module")
def elko() -> RinexNavConstellation:
    return RinexNavConstellation.from_file(shared_data(ELKO_2018))


@pytest.fixture(scope="module")
def brdc() -> RinexNavConstellation:
    return RinexNavConstellation.from_file(shared_data(BRDC_2015))


def test_rinex_orbit_radii(elko, brdc):
    # a: GPS 26 560 km (e < 0.02 -> +-530 km), Galileo 29 600 km (healthy e < 0.001 -> +-30 km),
    # BeiDou MEO 27 906 km and IGSO 42 164 km (e < 0.01), GLONASS 25 510 km (e < 0.002).
    bounds = {
        "GPS": [(26_560, 600)],
        "GAL": [(29_600, 40)],
        "GLO": [(25_510, 100)],
        "BDS": [(27_906, 100), (42_164, 450)],
    }
    seen = set()
    for cons, epoch in (
        (brdc, datetime(2015, 10, 7, 12, tzinfo=UTC)),
        (elko, datetime(2018, 7, 29, 12, tzinfo=UTC)),
    ):
        sats = cons.at(epoch)
        r_km = np.linalg.norm(sats.ecef_m, axis=1) / 1e3
        for r, system in zip(r_km, sats.systems, strict=True):
            seen.add(system)
            assert any(abs(r - a) < tol for a, tol in bounds[system]), (system, r)
    assert seen == {"GPS", "GAL", "BDS", "GLO"}


def test_rinex_reports_skipped_and_filters(elko, brdc):
    assert brdc.skipped == {"unhealthy records": 13}
    assert elko.skipped["unhealthy records"] > 0
    assert "skipped" in elko.source
    ids = elko.satellite_ids
    # G04 (health 63), E14/E18 (eccentric, flagged) and the 2018 BDS-3 test satellites are out.
    assert "G04" not in ids and "E14" not in ids and "E18" not in ids and "C20" not in ids
    assert {"G02", "E01", "C11", "R01"} <= set(ids)
    gal = elko.select(["GAL"]).at(datetime(2018, 7, 29, 12, tzinfo=UTC))
    assert set(gal.systems) == {"GAL"} and len(gal) >= 6
    with pytest.raises(ValueError, match="outside the coverage"):
        brdc.at(datetime(2015, 10, 12, tzinfo=UTC))


def _is_gps_200_position(v: list[float], t_sow: float, mu: float, we: float, geo: bool):
    """IS-GPS-200 Table 20-IV in scalar loop form (+ BDS GEO rotation), from record values."""
    crs, dn, m0, cuc, e, cus, sqrt_a, toe, cic, om0, cis, i0, crc, w, omd, idot = (
        v[4],
        v[5],
        v[6],
        v[7],
        v[8],
        v[9],
        v[10],
        v[11],
        v[12],
        v[13],
        v[14],
        v[15],
        v[16],
        v[17],
        v[18],
        v[19],
    )
    a = sqrt_a * sqrt_a
    tk = t_sow - toe
    if tk > 302400:
        tk -= 604800
    elif tk < -302400:
        tk += 604800
    mk = m0 + (math.sqrt(mu / a**3) + dn) * tk
    ek = mk
    for _ in range(60):  # fixed-point iteration, contraction factor e
        ek = mk + e * math.sin(ek)
    nu = math.atan2(math.sqrt(1 - e * e) * math.sin(ek), math.cos(ek) - e)
    phi = nu + w
    uk = phi + cus * math.sin(2 * phi) + cuc * math.cos(2 * phi)
    rk = a * (1 - e * math.cos(ek)) + crs * math.sin(2 * phi) + crc * math.cos(2 * phi)
    ik = i0 + idot * tk + cis * math.sin(2 * phi) + cic * math.cos(2 * phi)
    xp, yp = rk * math.cos(uk), rk * math.sin(uk)
    om = om0 + (omd * tk if geo else (omd - we) * tk) - we * toe
    x = xp * math.cos(om) - yp * math.cos(ik) * math.sin(om)
    y = xp * math.sin(om) + yp * math.cos(ik) * math.cos(om)
    z = yp * math.sin(ik)
    pos = np.array([x, y, z])
    if geo:
        f, p = math.radians(-5.0), we * tk
        rx = np.array([[1, 0, 0], [0, math.cos(f), math.sin(f)], [0, -math.sin(f), math.cos(f)]])
        rz = np.array([[math.cos(p), math.sin(p), 0], [-math.sin(p), math.cos(p), 0], [0, 0, 1]])
        pos = rz @ rx @ pos
    return pos


#: A BeiDou GEO broadcast record (C01, 2019-05-09 01:00 BDT). Public BDS navigation data,
#: transcribed from a RINEX 3.04 record quoted in a public RINEX-parser test on GitHub.
C01_RECORD = """\
     3.04           N: GNSS NAV DATA    C: BDS              RINEX VERSION / TYPE
                                                            END OF HEADER
C01 2019 05 09 01 00 00 5.602736491710e-04 4.826539168334e-11 0.000000000000e+00
     1.000000000000e+00-6.211875000000e+02-3.925877814283e-09-2.167503995504e+00
    -2.036709338427e-05 2.164692850783e-04 2.449378371239e-07 6.493401098251e+03
     3.492000000000e+05-2.691522240639e-07-3.043904224429e+00-1.937150955200e-07
     9.950466975175e-02-9.062500000000e-01 1.703501283060e+00 4.950206195958e-09
     6.410981328820e-10 0.000000000000e+00 6.960000000000e+02 0.000000000000e+00
     2.000000000000e+00 0.000000000000e+00 1.420000000000e-08-1.040000000000e-08
     3.492000000000e+05 0.000000000000e+00
"""


def _sow(t: datetime, week0: datetime) -> float:
    return (t - week0).total_seconds() % 604800.0


@pytest.mark.parametrize(
    ("rel", "sat", "leap_s"),
    [
        (BRDC_2015, "G01", 17),
        (ELKO_2018, "G02", 18),
        (ELKO_2018, "E01", 18),
        (ELKO_2018, "C11", 18),
        (ELKO_2018, "C06", 18),
        (None, "C01", 18),
    ],
)
def test_rinex_full_model_matches_independent_loop(tmp_path, rel, sat, leap_s):
    """Module vs IS-GPS-200 in loop form, with the time scales done by hand in the test.

    GPS time = UTC + leap; Galileo week = GPS week; BDT = GPST - 14 s counted from
    2006-01-01. Same equations, so agreement to rounding (< 1 mm); a 14 s slip would be ~50 km.
    """
    text = C01_RECORD if rel is None else _read(shared_data(rel))
    header, blocks, v3 = _split_rinex(text)
    block = next(b for b in blocks if _block_id(b, v3) == sat and _block_values(b, v3)[24] == 0.0)
    path = _write_records(tmp_path / "one.rnx", header, [block])
    cons = RinexNavConstellation.from_file(path)
    values = _block_values(block, v3)
    system = sat[0]
    mu, we, week0 = {
        "G": (3.986005e14, 7.2921151467e-5, datetime(1980, 1, 6, tzinfo=UTC)),
        "E": (3.986004418e14, 7.2921151467e-5, datetime(1980, 1, 6, tzinfo=UTC)),
        "C": (3.986004418e14, 7.2921150e-5, datetime(2006, 1, 1, tzinfo=UTC)),
    }[system]
    sys_minus_utc = leap_s - (14 if system == "C" else 0)
    toe_sys = week0 + timedelta(weeks=values[21], seconds=values[11])  # system time scale
    for offset_s in (0.0, 1234.5, -3000.0):
        t_sys = toe_sys + timedelta(seconds=offset_s)
        t_utc = t_sys - timedelta(seconds=sys_minus_utc)
        got = cons.at(t_utc).ecef_m[0]
        ref = _is_gps_200_position(values, _sow(t_sys, week0), mu, we, sat in ("C01",))
        assert np.linalg.norm(got - ref) < 1e-3, (sat, offset_s)


def test_bds_geo_is_geostationary_at_140e(tmp_path):
    """C01 (GEO, 140 E): with the GEO rotation it stays near the equator for +-6 h.

    Treating the GEO elements like MEO ones would swing it by the ~5.7 deg element
    inclination of the tilted frame.
    """
    path = tmp_path / "c01.rnx"
    path.write_text(C01_RECORD)
    cons = RinexNavConstellation.from_file(path)
    toe = cons.validity_utc[0]
    epochs = [toe + timedelta(hours=h) for h in range(-6, 7)]
    pos = np.array([s.ecef_m[0] for s in cons.at_many(epochs)])
    lla = ecef_to_lla(pos)
    r_km = np.linalg.norm(pos, axis=1) / 1e3
    assert np.all(np.abs(lla[:, 0]) < 2.0)
    assert np.all(np.abs(lla[:, 1] - 140.0) < 0.5)
    assert np.all(np.abs(r_km - 42_164.0) < 50.0)


def _consecutive_pairs(blocks, v3, system, gap_s, n_max):
    """Per satellite, one pair of healthy records whose reference times are gap_s apart."""
    by_sat: dict[str, list[tuple[float, list[str]]]] = {}
    for b in blocks:
        sid = _block_id(b, v3)
        if sid[0] != system:
            continue
        vals = _block_values(b, v3)
        if system == "R":
            if vals[6] != 0:
                continue
            parts = b[0][3:23].split()
            t = datetime(*map(int, parts[:6]), tzinfo=UTC).timestamp()
        else:
            if vals[24] != 0:
                continue
            t = vals[21] * 604800.0 + vals[11]
        by_sat.setdefault(sid, []).append((t, b))
    pairs = []
    for recs in by_sat.values():
        recs.sort(key=lambda r: r[0])
        for (t1, b1), (t2, b2) in zip(recs, recs[1:], strict=False):
            if abs(t2 - t1 - gap_s) < 1.0:
                pairs.append((b1, b2))
                break
    return pairs[:n_max]


@pytest.mark.parametrize(
    ("rel", "system", "gap_s", "tol_m"),
    [
        (BRDC_2015, "G", 7200.0, 10.0),
        (ELKO_2018, "G", 7200.0, 10.0),
        (ELKO_2018, "E", 3600.0, 5.0),
        (ELKO_2018, "C", 3600.0, 5.0),
        (ELKO_2018, "R", 1800.0, 15.0),
    ],
)
def test_rinex_consecutive_records_agree(tmp_path, rel, system, gap_s, tol_m):
    """A record propagated to the next record's reference time lands where that one says.

    Broadcast orbits are fits good to ~1-2 m; measured worst cases are 4.5 m (GPS, 2 h),
    1.1 m (Galileo), 1 m (BeiDou) and 6.3 m (GLONASS after 30 min of RK4 integration).
    A sign error in IDOT, Omega dot, the harmonics or the GLONASS Coriolis terms gives
    tens of metres to kilometres.
    """
    header, blocks, v3 = _split_rinex(_read(shared_data(rel)))
    pairs = _consecutive_pairs(blocks, v3, system, gap_s, n_max=12)
    assert len(pairs) >= 5
    first = RinexNavConstellation.from_file(
        _write_records(tmp_path / "a.rnx", header, [a for a, _ in pairs]), max_age_s=gap_s + 60
    )
    second = RinexNavConstellation.from_file(
        _write_records(tmp_path / "b.rnx", header, [b for _, b in pairs]), max_age_s=gap_s + 60
    )
    sids = [_block_id(b, v3) for _, b in pairs]
    errors = []
    for sid, (_, b) in zip(sids, pairs, strict=True):
        one = RinexNavConstellation.from_file(
            _write_records(tmp_path / "one.rnx", header, [b]), max_age_s=1e5
        )
        t_ref = one.validity_utc[0]
        pa, pb = first.at(t_ref), second.at(t_ref)
        errors.append(np.linalg.norm(pa.ecef_m[pa.ids.index(sid)] - pb.ecef_m[pb.ids.index(sid)]))
    print(f"\n{system} consecutive records ({gap_s:.0f} s): max {max(errors):.2f} m")
    assert max(errors) < tol_m


def test_kepler_only_almanac_of_the_same_record_agrees(brdc, tmp_path):
    """The record through the almanac algorithm (no harmonics, no Delta n, no IDOT).

    Harmonic terms are a few hundred metres (Crs ~ 100 m, Cuc * r ~ 300 m), Delta n ~ 5e-9
    rad/s adds ~500 m per hour: the two agree within 1 km at toe and 2 km at +-1 h, and do not
    coincide (so the corrections are really applied).
    """
    header, blocks, v3 = _split_rinex(_read(shared_data(BRDC_2015)))
    chosen = {}
    for b in blocks:
        vals = _block_values(b, v3)
        if vals[24] == 0 and vals[11] == 259200.0:  # toe Wed 00:00 GPST
            chosen.setdefault(_block_id(b, v3), vals)
    vals = list(chosen.values())
    alm = AlmanacConstellation(
        prns=[int(s[1:]) for s in chosen],
        full_week=[int(v[21]) for v in vals],
        toa_s=[v[11] for v in vals],
        e=[v[8] for v in vals],
        i_rad=[v[15] for v in vals],
        omega_dot_rad_s=[v[18] for v in vals],
        sqrt_a=[v[10] for v in vals],
        omega0_rad=[v[13] for v in vals],
        arg_perigee_rad=[v[17] for v in vals],
        m0_rad=[v[6] for v in vals],
        source="test",
    )
    full = RinexNavConstellation.from_file(
        _write_records(
            tmp_path / "toe.rnx",
            header,
            [
                b
                for b in blocks
                if _block_values(b, v3)[11] == 259200.0 and _block_values(b, v3)[24] == 0
            ],
        )
    )
    toe_utc = datetime(2015, 10, 7, tzinfo=UTC) - timedelta(seconds=17)
    for hours, tol_m in ((0.0, 1000.0), (1.0, 2000.0), (-1.0, 2000.0)):
        t = toe_utc + timedelta(hours=hours)
        a_sats, f_sats = alm.at(t), full.at(t)
        d_m = np.array(
            [
                np.linalg.norm(a_sats.ecef_m[k] - f_sats.ecef_m[f_sats.ids.index(sid)])
                for k, sid in enumerate(a_sats.ids)
            ]
        )
        assert len(d_m) >= 25
        assert d_m.max() < tol_m
        assert d_m.min() > 10.0


# =========================================================================== nominal
def test_nominal_gps24_test_vector_and_visible_slots():
    """gnss.md section 2.2 test vector at t0 = 1993-07-01 00:00Z from Wall Street."""
    gps = NominalConstellation.gps24()
    sats = gps.at(datetime(1993, 7, 1, tzinfo=UTC))
    assert len(sats) == 24
    a1 = sats.ecef_m[sats.names.index("GPS slot A1")]
    np.testing.assert_allclose(a1 / 1e3, [-2511.263, -15042.442, -21744.796], atol=1e-3)
    expected = {
        "B2": (250.66, 15.57),
        "C1": (301.24, 46.64),
        "D1": (87.81, 50.99),
        "D4": (101.85, 15.64),
        "E3": (0.30, 79.73),
        "F2": (180.99, 24.66),
    }
    angles = look_angles(WALL_ST_ECEF, sats.ecef_m)[0]
    visible = {sats.names[k][-2:]: angles[k, :2] for k in np.where(angles[:, 1] >= 10.0)[0]}
    assert set(visible) == set(expected)
    for slot, (az, el) in expected.items():
        assert abs(visible[slot][0] - az) < 0.01 and abs(visible[slot][1] - el) < 0.01, slot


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


# =========================================================================== API
def test_at_many_equals_loop_of_at_exactly(almanac, elko):
    epochs = [datetime(2018, 7, 29, tzinfo=UTC) + timedelta(minutes=37 * k) for k in range(20)]
    cases = [
        (
            default_constellation(),
            [DEFAULT_EPOCH_UTC + timedelta(minutes=13 * k) for k in range(25)],
        ),
        (NominalConstellation.of(["GPS", "GAL", "BDS", "GLO"]), epochs),
        (almanac, [almanac.toa_utc + timedelta(hours=k) for k in range(-5, 15)]),
        (elko, epochs),
    ]
    for cons, times in cases:
        many = cons.at_many(times)
        assert len(many) == len(times)
        for got, t in zip(many, times, strict=True):
            one = cons.at(t)
            assert got.epoch_utc == t and got.names == one.names and got.ids == one.ids
            np.testing.assert_array_equal(got.ecef_m, one.ecef_m)
    assert elko.at_many([]) == []


def test_satellite_set_select_and_validation():
    sats = NominalConstellation.of(["GPS", "GLO"]).at(DEFAULT_EPOCH_UTC)
    glo = sats.select(["GLO"])
    assert len(glo) == 24 and set(glo.systems) == {"GLO"}
    np.testing.assert_array_equal(glo.ecef_m, sats.ecef_m[24:])
    assert len(sats.select("gps")) == 24
    assert len(sats.select(["GAL"])) == 0 and sats.select(["GAL"]).ecef_m.shape == (0, 3)
    with pytest.raises(ValueError, match="unknown satellite systems"):
        sats.select(["XYZ"])
    with pytest.raises(ValueError):
        sats.ecef_m[0, 0] = 1.0  # read-only
    with pytest.raises(ValueError, match="differ in length"):
        SatelliteSet(("a",), ("GPS", "GPS"), np.zeros((1, 3)), DEFAULT_EPOCH_UTC, "x")


def test_leap_seconds_table():
    assert leap_seconds(datetime(1980, 1, 6, tzinfo=UTC)) == 0
    assert leap_seconds(datetime(2015, 10, 7, tzinfo=UTC)) == 17
    assert leap_seconds(datetime(2016, 12, 31, 23, 59, 59, tzinfo=UTC)) == 17
    assert leap_seconds(datetime(2017, 1, 1, tzinfo=UTC)) == 18
    assert leap_seconds(DEFAULT_EPOCH_UTC) == 18


def test_load_constellation_kinds_and_errors(tmp_path: Path):
    assert isinstance(load_constellation("tle"), TleConstellation)
    nominal = load_constellation("nominal", systems=["GPS", "GAL"])
    assert len(nominal.at(DEFAULT_EPOCH_UTC)) == 48
    assert len(load_constellation("nominal").at(DEFAULT_EPOCH_UTC)) == 24
    rinex = load_constellation("rinex", shared_data(ELKO_2018), systems=["GAL", "GPS"])
    assert set(rinex.at(datetime(2018, 7, 29, 12, tzinfo=UTC)).systems) == {"GAL", "GPS"}
    assert isinstance(load_constellation("almanac", shared_data(YUMA)), AlmanacConstellation)

    garbage = tmp_path / "garbage.txt"
    garbage.write_text("this is not an orbit file\nat all\n")
    binary = tmp_path / "binary.gz"
    binary.write_bytes(gzip.compress(bytes(range(256))))
    cases = [
        (("sp3", None), "Unknown constellation kind"),
        (("tle", tmp_path / "missing.txt"), "does not exist"),
        (("almanac", None), "needs a file path"),
        (("nominal", garbage), "not from"),
        (("tle", garbage), r"garbage\.txt: line 2: not a TLE line"),
        (("almanac", garbage), r"garbage\.txt: line 1: not a YUMA almanac line"),
        (("rinex", garbage), "is not a RINEX file"),
        (("rinex", binary), "binary file"),
        (("tle", shared_data(TLE_2022_GPS)), None),
    ]
    for (kind, path), message in cases:
        if message is None:
            with pytest.raises(ValueError, match="has no satellites of systems"):
                load_constellation(kind, path, systems=["GAL"])
            continue
        with pytest.raises(ValueError, match=message) as info:
            load_constellation(kind, path)
        text = str(info.value)
        assert text.endswith(".") and "\n" not in text, text


def test_tle_refuses_epochs_far_from_its_elements():
    from hapsplan.orbits import TLE_MAX_AGE_DAYS, default_constellation

    tle = default_constellation()
    first, last = tle.validity_utc
    assert len(tle.at(last + timedelta(days=TLE_MAX_AGE_DAYS - 1)).ecef_m) == 32
    with pytest.raises(ValueError, match="days from the element epochs"):
        tle.at(last + timedelta(days=TLE_MAX_AGE_DAYS + 1))
    with pytest.raises(ValueError, match="days from the element epochs"):
        tle.at(first - timedelta(days=TLE_MAX_AGE_DAYS + 1))
