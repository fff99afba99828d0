"""Tests of hapsplan.orbits.rinex: parsing, filtering, BeiDou GEO and record consistency."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from hapsplan.geodesy import ecef_to_lla
from hapsplan.orbits import AlmanacConstellation, RinexNavConstellation
from orbits.orbit_data import (
    BRDC_2015,
    C01_RECORD,
    ELKO_2018,
    block_id,
    block_values,
    read,
    split_rinex,
    write_records,
)

#: An epoch every system of the ELKO extract covers (records 08:00 ... 15:00).
ELKO_EPOCH = datetime(2018, 7, 29, 11, tzinfo=UTC)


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
    for cons, epoch in ((brdc, datetime(2015, 10, 7, 1, tzinfo=UTC)), (elko, ELKO_EPOCH)):
        sats = cons.at(epoch)
        r_km = np.linalg.norm(sats.ecef_m, axis=1) / 1e3
        for r, system in zip(r_km, sats.systems, strict=True):
            seen.add(system)
            assert any(abs(r - a) < tol for a, tol in bounds[system]), (system, r)
    assert seen == {"GPS", "GAL", "BDS", "GLO"}


def test_rinex_reports_skipped_and_filters(elko, brdc):
    assert brdc.skipped == {"unhealthy records": 1}  # G10, health 63
    assert elko.skipped == {"unhealthy records": 4}
    assert "skipped 4 unhealthy records" in elko.source
    ids = elko.satellite_ids
    # G04 (health 63), E14/E18 (eccentric, flagged) and the 2018 BDS-3 test satellite C20 are out.
    assert "G04" not in ids and "E14" not in ids and "E18" not in ids and "C20" not in ids
    assert {"G09", "E01", "C11", "R01"} <= set(ids)
    gal = elko.select(["GAL"]).at(ELKO_EPOCH)
    assert set(gal.systems) == {"GAL"} and len(gal) >= 6


def test_rinex_refuses_epochs_outside_its_records(brdc, elko):
    """The broadcast age guard: no record within its system's age (GPS 2 h) -> one sentence."""
    last = brdc.validity_utc[1]
    assert len(brdc.at(last + timedelta(hours=1.9))) > 0
    for cons, epoch in (
        (brdc, last + timedelta(hours=2.1)),
        (brdc, datetime(2035, 10, 7, tzinfo=UTC)),
        (elko.select("GPS"), ELKO_EPOCH + timedelta(days=3)),
    ):
        with pytest.raises(ValueError, match="is outside the coverage of") as info:
            cons.at(epoch)
        text = str(info.value)
        assert epoch.isoformat() in text and text.endswith(".") and "\n" not in text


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
        sid = block_id(b, v3)
        if sid[0] != system:
            continue
        vals = block_values(b, v3)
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
    ("path", "system", "gap_s", "tol_m"),
    [
        (BRDC_2015, "G", 7200.0, 10.0),
        (ELKO_2018, "G", 7200.0, 10.0),
        (ELKO_2018, "E", 3600.0, 5.0),
        (ELKO_2018, "C", 3600.0, 5.0),
        (ELKO_2018, "R", 1800.0, 15.0),
    ],
)
def test_rinex_consecutive_records_agree(tmp_path, path, system, gap_s, tol_m):
    """A record propagated to the next record's reference time lands where that one says.

    Broadcast orbits are fits good to ~1-2 m; measured worst cases are 4.5 m (GPS, 2 h),
    1.1 m (Galileo), 1 m (BeiDou) and 6.3 m (GLONASS after 30 min of RK4 integration).
    A sign error in IDOT, Omega dot, the harmonics or the GLONASS Coriolis terms gives
    tens of metres to kilometres.
    """
    header, blocks, v3 = split_rinex(read(path))
    pairs = _consecutive_pairs(blocks, v3, system, gap_s, n_max=12)
    assert len(pairs) >= 5
    first = RinexNavConstellation.from_file(
        write_records(tmp_path / "a.rnx", header, [a for a, _ in pairs]), max_age_s=gap_s + 60
    )
    second = RinexNavConstellation.from_file(
        write_records(tmp_path / "b.rnx", header, [b for _, b in pairs]), max_age_s=gap_s + 60
    )
    sids = [block_id(b, v3) for _, b in pairs]
    errors = []
    for sid, (_, b) in zip(sids, pairs, strict=True):
        one = RinexNavConstellation.from_file(
            write_records(tmp_path / "one.rnx", header, [b]), max_age_s=1e5
        )
        t_ref = one.validity_utc[0]
        pa, pb = first.at(t_ref), second.at(t_ref)
        errors.append(np.linalg.norm(pa.ecef_m[pa.ids.index(sid)] - pb.ecef_m[pb.ids.index(sid)]))
    print(f"\n{system} consecutive records ({gap_s:.0f} s): max {max(errors):.2f} m")
    assert max(errors) < tol_m


def test_kepler_only_almanac_of_the_same_record_agrees(tmp_path):
    """The record through the almanac algorithm (no harmonics, no Delta n, no IDOT).

    Harmonic terms are a few hundred metres (Crs ~ 100 m, Cuc * r ~ 300 m), Delta n ~ 5e-9
    rad/s adds ~500 m per hour: the two agree within 1 km at toe and 2 km at +-1 h, and do not
    coincide (so the corrections are really applied).
    """
    header, blocks, v3 = split_rinex(read(BRDC_2015))
    chosen = {}
    for b in blocks:
        vals = block_values(b, v3)
        if vals[24] == 0 and vals[11] == 259200.0:  # toe Wed 00:00 GPST
            chosen.setdefault(block_id(b, v3), vals)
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
        write_records(
            tmp_path / "toe.rnx",
            header,
            [
                b
                for b in blocks
                if block_values(b, v3)[11] == 259200.0 and block_values(b, v3)[24] == 0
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
        assert len(d_m) == 8  # the healthy 00:00 records of the fixture
        assert d_m.max() < tol_m
        assert d_m.min() > 10.0


def _nav(tmp_path, header, blocks, name="nav.rnx"):
    return write_records(tmp_path / name, header, blocks)


def _same_positions(a: RinexNavConstellation, b: RinexNavConstellation, epoch: datetime) -> None:
    sa, sb = a.at(epoch), b.at(epoch)
    assert sa.ids == sb.ids
    np.testing.assert_array_equal(sa.ecef_m, sb.ecef_m)


def test_rinex_reads_lowercase_exponents_blank_lines_and_version_3_00(tmp_path):
    """Spellings the formats allow: 'd' exponents (Fortran D format in either case), blank
    lines between records, and RINEX 3.00 (the first version 3) laid out like 3.03."""
    epoch = datetime(2015, 10, 7, 1, tzinfo=UTC)
    header, blocks, _ = split_rinex(read(BRDC_2015))
    lower = [[ln.replace("D", "d") for ln in b] for b in blocks]
    _same_positions(
        RinexNavConstellation.from_file(_nav(tmp_path, header, lower)), brdc_of(), epoch
    )
    spaced = [b + [""] for b in blocks]
    _same_positions(
        RinexNavConstellation.from_file(_nav(tmp_path, header, spaced)), brdc_of(), epoch
    )
    header3, blocks3, _ = split_rinex(read(ELKO_2018))
    v300 = [header3[0].replace("     3.03", "     3.00", 1)] + header3[1:]
    first = RinexNavConstellation.from_file(_nav(tmp_path, v300, blocks3))
    assert first.source.startswith("RINEX 3 nav nav.rnx (")
    _same_positions(first, RinexNavConstellation.from_file(ELKO_2018), ELKO_EPOCH)


def brdc_of() -> RinexNavConstellation:
    return RinexNavConstellation.from_file(BRDC_2015)


def test_rinex_two_digit_years_pivot_at_1980(tmp_path):
    """RINEX 2 years 80-99 are 1980-1999, 00-79 are 2000-2079 (RINEX 2.11, 6.4)."""
    header, blocks, _ = split_rinex(read(BRDC_2015))
    g1 = blocks[0]
    for yy, year in (("99", 1999), ("80", 1980), ("79", 2079), ("00", 2000)):
        moved = [g1[0][:3] + yy + g1[0][5:]] + g1[1:]
        cons = RinexNavConstellation.from_file(_nav(tmp_path, header, [moved]))
        # the toe's week follows the record's own epoch (toc), so it moves with the year
        assert abs(cons.validity_utc[0] - datetime(year, 10, 7, tzinfo=UTC)) < timedelta(days=4)


def test_rinex_prn_columns(tmp_path):
    """RINEX 2 PRNs take columns 1-2 ("12" is G12); RINEX 3 ids columns 1-3 ("C01")."""
    header, blocks, _ = split_rinex(read(BRDC_2015))
    renamed = ["12" + blocks[0][0][2:]] + blocks[0][1:]
    cons = RinexNavConstellation.from_file(_nav(tmp_path, header, [renamed, blocks[2]]))
    assert cons.satellite_ids == ("G02", "G12")
    epoch = datetime(2015, 10, 7, 0, 30, tzinfo=UTC)
    np.testing.assert_array_equal(
        cons.at(epoch).ecef_m[1], brdc_of().at(epoch).ecef_m[0]
    )  # G12 flies G01's orbit


def test_rinex_skips_qzss_sbas_navic_and_unhealthy_glonass(tmp_path):
    header, blocks, v3 = split_rinex(read(ELKO_2018))
    gps = next(b for b in blocks if b[0].startswith("G09"))
    glo = next(b for b in blocks if b[0].startswith("R01"))
    qzss = ["J01" + gps[0][3:]] + gps[1:]
    sbas = ["S20" + gps[0][3:]] + gps[1:4]
    navic = ["I02" + gps[0][3:]] + gps[1:]
    sick = [glo[0], glo[1][:61] + " 1.000000000000E+00"] + glo[2:]
    assert block_values(sick, v3)[6] == 1.0
    # unhealthy GLONASS records first (all later records still read) and last (counted on top
    # of the unhealthy Kepler records before it)
    extra = [qzss, sbas, qzss, navic, sick]
    cons = RinexNavConstellation.from_file(_nav(tmp_path, header, extra + blocks + [sick]))
    assert cons.skipped == {
        "QZSS records": 2,
        "SBAS records": 1,
        "NavIC records": 1,
        "unhealthy records": 6,
    }
    assert "; skipped 2 QZSS records, 1 SBAS records, 1 NavIC records, 6 unhealthy records)" in (
        cons.source
    )
    assert cons.satellite_ids == RinexNavConstellation.from_file(ELKO_2018).satellite_ids


def test_rinex_refusals_are_one_exact_sentence(tmp_path):
    header2, blocks2, _ = split_rinex(read(BRDC_2015))
    header3, blocks3, _ = split_rinex(read(ELKO_2018))
    g1 = blocks2[0]
    r01 = next(b for b in blocks3 if b[0].startswith("R01"))
    bad_number = g1[:2] + [g1[2][:3] + "-0.34x422855854D-05" + g1[2][22:]] + g1[3:]
    bad_head = [g1[0][:22] + " 0.187x28668141D-05" + g1[0][41:]] + g1[1:]
    misaligned = blocks3[0][:1] + [blocks3[0][1][2:]] + blocks3[0][2:]
    long_junk = "this is not a navigation record line at all, no"
    n0 = len(header2) + 1  # the first record line
    m0 = len(header3) + 1
    cases = [
        (header2, [bad_number], f"line {n0 + 2}: cannot read '-0.34x422855854D-05' as a number."),
        (header2, [bad_head], f"line {n0}: cannot read '0.187x28668141D-05' as a number."),
        (
            header2,
            [g1, [long_junk]],
            f"line {n0 + 8}: not a navigation record line ({long_junk[:30]!r}).",
        ),
        (
            header3,
            [misaligned],
            f"line {m0 + 1}: not a navigation record line ({misaligned[1][:30]!r}).",
        ),
        (header2, [], "contains no navigation records."),
        (
            header3,
            [["X01" + blocks3[0][0][3:]] + blocks3[0][1:]],
            f"line {m0}: unknown satellite system 'X'.",
        ),
        (
            header2,
            [[g1[0][:3] + "15 1x  7" + g1[0][11:]] + g1[1:]],
            f"line {n0}: cannot read the record epoch.",
        ),
        (
            header2,
            [[g1[0][:3] + "15 13  7" + g1[0][11:]] + g1[1:]],
            f"line {n0}: invalid record epoch.",
        ),
        (header3, [r01[:3]], f"line {m0}: GLONASS record has under 4 lines."),
        (
            header3,
            [r01[:3] + ["    " + " " * 19 + r01[3][23:]]],
            f"line {m0}: GLONASS record lacks its state vector.",
        ),
        (header2, [g1[:6]], f"line {n0}: GPS record has under 7 lines."),
    ]
    for header, blocks, message in cases:
        path = _nav(tmp_path, header, blocks)
        with pytest.raises(ValueError) as info:
            RinexNavConstellation.from_file(path)
        assert str(info.value) == f"{path}: {message}", message
    v4 = ["     4.00           N: GNSS NAV DATA    M: MIXED            RINEX VERSION / TYPE"]
    obs = ["     3.03           O: OBSERVATION DATA M: MIXED            RINEX VERSION / TYPE"]
    unreadable = [
        "     x.yz           N: GNSS NAV DATA    M: MIXED            RINEX VERSION / TYPE"
    ]
    for head, message in (
        (v4 + header3[1:], ": RINEX 4.0 navigation files are not supported."),
        (
            obs + header3[1:],
            ": RINEX file type 'O' is not supported (only 'N' navigation: RINEX 2 GPS or "
            "RINEX 3 mixed).",
        ),
        (unreadable + header3[1:], ": line 1: cannot read the RINEX version."),
        (header3[:-1], ": no 'END OF HEADER' line."),
    ):
        path = _nav(tmp_path, head, blocks3[:1])
        with pytest.raises(ValueError) as info:
            RinexNavConstellation.from_file(path)
        assert str(info.value) == f"{path}{message}", message


def test_rinex_select_keeps_records_sources_skips_and_age_limits(tmp_path):
    """select over a mixed file equals the file cut to those systems, and keeps its limits."""
    header, blocks, _ = split_rinex(read(ELKO_2018))
    elko = RinexNavConstellation.from_file(ELKO_2018, max_age_s={"GPS": 1000.0})
    kept = elko.select(["GLO", "GPS"])
    cut = RinexNavConstellation.from_file(
        _nav(tmp_path, header, [b for b in blocks if b[0][0] in "GR"]), max_age_s={"GPS": 1000.0}
    )
    assert kept.satellite_ids == cut.satellite_ids
    assert set(kept.systems) == {"GPS", "GLO"}
    assert kept.source == elko.source and kept.skipped == elko.skipped
    for epoch in (ELKO_EPOCH, ELKO_EPOCH + timedelta(minutes=40)):
        _same_positions(kept, cut, epoch)
    glonass_tocs = [
        datetime(*map(int, b[0][4:23].split()), tzinfo=UTC) for b in blocks if b[0][0] == "R"
    ]
    glo_file = RinexNavConstellation.from_file(
        _nav(tmp_path, header, [b for b in blocks if b[0][0] == "R"], "glo.rnx")
    )
    for toc in glonass_tocs:  # every GLONASS record is kept: each is used at its own epoch
        sats, ref = kept.at(toc), glo_file.at(toc)
        rows = [k for k, sid in enumerate(sats.ids) if sid[0] == "R"]
        assert tuple(sats.ids[k] for k in rows) == ref.ids
        np.testing.assert_array_equal(sats.ecef_m[rows], ref.ecef_m)
    glo_only = elko.select("GLO")
    assert set(glo_only.systems) == {"GLO"}
    _same_positions(glo_only, cut.select("GLO"), ELKO_EPOCH)
    # the 1000 s GPS limit still holds after select: 40 min from every GPS toe, no GPS left
    late = kept.at(datetime(2018, 7, 29, 11, 40, tzinfo=UTC))
    assert late.ids == cut.at(datetime(2018, 7, 29, 11, 40, tzinfo=UTC)).ids


@pytest.mark.parametrize(
    "stamp",
    ["2018 07 29 13 45 00", "2017 01 01 00 00 30", "2016 12 31 23 59 30", "2016 12 31 23 14 45"],
)
def test_glonass_record_at_its_own_utc_epoch_is_its_state_vector(tmp_path, stamp):
    """GLONASS record epochs are UTC (GLONASS ICD 3.3.3, RINEX 3.03 A10): asked for at that
    UTC instant, the satellite is where the record's X, Y, Z [km] put it, whatever the leap
    seconds (18 s after 2017-01-01 00:00 UTC, 17 s before), with no integration at all."""
    header, blocks, v3 = split_rinex(read(ELKO_2018))
    r01 = next(b for b in blocks if b[0].startswith("R01"))
    moved = [r01[0][:4] + stamp + r01[0][23:]] + r01[1:]
    cons = RinexNavConstellation.from_file(_nav(tmp_path, header, [moved]))
    values = block_values(moved, v3)
    epoch = datetime(*map(int, stamp.split()), tzinfo=UTC)
    sats = cons.at(epoch)
    assert sats.ids == ("R01",)
    np.testing.assert_array_equal(sats.ecef_m[0], np.array(values[3:12:4]) * 1e3)


def test_a_week_number_that_belongs_to_toc_is_moved_to_the_toe_week(tmp_path):
    """Broadcast week numbers next to a week end may name toc's week rather than toe's; the
    toe taken is the one within half a week of toc (IS-GPS-200 20.3.3.4.3.1 counts tk within
    +-302 400 s), so a week field one off gives the same orbit."""
    header, blocks, v3 = split_rinex(read(BRDC_2015))
    g1 = blocks[0]
    assert block_values(g1, v3)[21] == 1865.0
    for week in (" 0.186400000000D+04", " 0.186600000000D+04"):
        other = g1[:5] + [g1[5][:41] + week + g1[5][60:]] + g1[6:]
        assert block_values(other, v3)[21] != 1865.0
        shifted = RinexNavConstellation.from_file(_nav(tmp_path, header, [other], "w.rnx"))
        same = RinexNavConstellation.from_file(_nav(tmp_path, header, [g1], "g.rnx"))
        assert shifted.validity_utc == same.validity_utc
        _same_positions(shifted, same, datetime(2015, 10, 7, 1, tzinfo=UTC))


def test_seven_line_kepler_records_are_enough(tmp_path):
    """The last broadcast-orbit line (transmission time, fit interval) is not used: a record
    without it gives the same orbit; one without the health line is refused."""
    header, blocks, _ = split_rinex(read(BRDC_2015))
    cut = [b[:7] for b in blocks]
    _same_positions(
        RinexNavConstellation.from_file(_nav(tmp_path, header, cut)),
        brdc_of(),
        datetime(2015, 10, 7, 1, tzinfo=UTC),
    )


def test_bds_geo_are_c01_to_c05_and_c59_to_c63(tmp_path):
    """The BDS ICD's GEO PRNs: C01-C05 and C59-C63 take the GEO rotation, C06 and C58 do not
    (as MEO/IGSO elements, the same record swings by the 5 deg frame tilt)."""
    header, blocks, _ = split_rinex(C01_RECORD)
    toe = RinexNavConstellation.from_file(_nav(tmp_path, header, blocks)).validity_utc[0]
    epoch = toe + timedelta(hours=5)
    geo = RinexNavConstellation.from_file(_nav(tmp_path, header, blocks)).at(epoch).ecef_m[0]
    for prn, is_geo in (("05", True), ("59", True), ("63", True), ("06", False), ("58", False)):
        renamed = [["C" + prn + blocks[0][0][3:]] + blocks[0][1:]]
        pos = RinexNavConstellation.from_file(_nav(tmp_path, header, renamed)).at(epoch).ecef_m[0]
        assert (np.linalg.norm(pos - geo) < 1e-6) == is_geo, prn


def test_rinex_sources_count_the_records_used_and_skipped(tmp_path):
    header, blocks, v3 = split_rinex(read(ELKO_2018))
    assert RinexNavConstellation.from_file(ELKO_2018).source == (
        "RINEX 3.03 nav ELKO00USA_extract_20180729.rnx.gz (14 GPS, 19 GAL, 10 BDS, 16 GLO "
        "records; skipped 4 unhealthy records)"
    )
    assert (
        brdc_of().source
        == "RINEX 2 nav brdc2800_extract.15n (16 GPS records; skipped 1 unhealthy records)"
    )
    healthy = [b for b in blocks if b[0][0] in "GE" and block_values(b, v3)[24] == 0]
    clean = RinexNavConstellation.from_file(_nav(tmp_path, header, healthy, "clean.rnx"))
    assert clean.skipped == {}
    assert clean.source == "RINEX 3.03 nav clean.rnx (14 GPS, 19 GAL records)"
    sick = [b for b in blocks if b[0][0] == "G" and block_values(b, v3)[24] != 0]
    path = _nav(tmp_path, header, sick, "sick.rnx")
    with pytest.raises(ValueError) as info:
        RinexNavConstellation.from_file(path)
    assert str(info.value) == f"{path}: no usable (healthy GPS/GAL/BDS/GLO) navigation records."


def test_rinex_kepler_record_checks(tmp_path):
    header, blocks, v3 = split_rinex(read(BRDC_2015))
    g1 = blocks[0]
    n0 = len(header) + 1

    def with_field(line: int, col: int, text: str) -> list[str]:
        out = list(g1)
        out[line] = out[line][:col] + text + out[line][col + 19 :]
        return out

    e_line, e_col = 2, 3 + 19  # eccentricity: broadcast orbit 2, second field
    a_line, a_col = 2, 3 + 57  # sqrt(A): broadcast orbit 2, fourth field
    assert block_values(with_field(e_line, e_col, " 0.960000000000D+00"), v3)[8] == 0.96
    for record in (
        with_field(e_line, e_col, " 0.960000000000D+00"),
        with_field(e_line, e_col, "-0.100000000000D-02"),
        with_field(a_line, a_col, " 0.000000000000D+00"),
        with_field(a_line, a_col, "-0.515366233826D+04"),
    ):
        path = _nav(tmp_path, header, [record])
        with pytest.raises(ValueError) as info:
            RinexNavConstellation.from_file(path)
        assert str(info.value) == f"{path}: line {n0}: implausible eccentricity or sqrt(A)."
    for record in (
        with_field(e_line, e_col, " 0.000000000000D+00"),
        with_field(e_line, e_col, " 0.950000000000D+00"),
        with_field(a_line, a_col, " 0.100000000000D+01"),
    ):
        RinexNavConstellation.from_file(_nav(tmp_path, header, [record]))
    path = _nav(tmp_path, header, [with_field(3, 3, " " * 19)])  # toe left blank
    with pytest.raises(ValueError) as info:
        RinexNavConstellation.from_file(path)
    assert str(info.value) == f"{path}: line {n0}: GPS record lacks orbit parameters."


def test_rinex_age_limits_given_as_one_number_or_per_system():
    """max_age_s=1 keeps only the satellites whose toe is within 1 s; system names in any case."""
    toe_utc = datetime(2015, 10, 7, tzinfo=UTC) - timedelta(seconds=17)  # Wed 00:00 GPST
    tight = RinexNavConstellation.from_file(BRDC_2015, max_age_s=1.0)
    assert tight.at(toe_utc).ids == ("G01", "G02", "G03", "G05", "G06", "G07", "G08", "G09")
    with pytest.raises(ValueError, match="is outside the coverage of"):
        tight.at(toe_utc + timedelta(seconds=2))
    per_system = RinexNavConstellation.from_file(BRDC_2015, max_age_s={"gps": 1.0})
    assert per_system.at(toe_utc).ids == tight.at(toe_utc).ids
    with pytest.raises(ValueError, match="is outside the coverage of"):
        per_system.at(toe_utc + timedelta(seconds=2))
    assert len(brdc_of().at(toe_utc + timedelta(seconds=2))) == 8


def test_rinex_age_limits_must_be_positive_and_sets_carry_the_source():
    for bad in (0.0, -1.0, {"GLO": 0.0}, {"gal": -5.0}):
        with pytest.raises(ValueError) as info:
            RinexNavConstellation.from_file(BRDC_2015, max_age_s=bad)
        assert str(info.value) == "max_age_s must be positive."
    small = RinexNavConstellation.from_file(BRDC_2015, max_age_s=0.5)
    toe_utc = datetime(2015, 10, 7, tzinfo=UTC) - timedelta(seconds=17)
    assert small.at(toe_utc).source == small.source == brdc_of().source
