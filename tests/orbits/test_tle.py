"""Tests of hapsplan.orbits.tle: TLE parsing, SGP4 positions and the 30-day age guard."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from hapsplan.orbits import (
    DEFAULT_EPOCH_UTC,
    Constellation,
    TleConstellation,
    default_constellation,
    visible_mask,
)
from orbits.orbit_data import TLE_2022_BDS, TLE_2022_GAL, TLE_2022_GLO, WALL_ST_ECEF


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
    for path, system, sample in (
        (TLE_2022_GAL, "GAL", "E11"),
        (TLE_2022_BDS, "BDS", "C19"),
        (TLE_2022_GLO, "GLO", None),
    ):
        cons = TleConstellation.from_file(path)
        assert set(cons.systems) == {system} and len(cons.names) == 3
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
    # About 31 operational GPS satellites: 8-12 above 10 deg from mid-latitudes.
    assert 8 <= count <= 12


def test_tle_age_limit_is_30_days_either_side():
    """29.9 days beyond the newest (or before the oldest) element epoch is used, 30.1 is not."""
    tle = default_constellation()
    first, last = tle.validity_utc
    assert len(tle.at(last + timedelta(days=29.9))) == 32
    assert len(tle.at(first - timedelta(days=29.9))) == 32
    for epoch in (last + timedelta(days=30.1), first - timedelta(days=30.1)):
        with pytest.raises(ValueError, match="more than 30 days from the element epochs") as info:
            tle.at(epoch)
        text = str(info.value)
        assert epoch.isoformat() in text and "2026-03-03 to 2026-03-09" in text
        assert text.endswith(".") and "\n" not in text


def _checksum(line: str) -> str:
    """The TLE checksum (digits, plus 1 per minus sign, modulo 10), coded from the format."""
    return str(sum(int(c) if c.isdigit() else (c == "-") for c in line[:68]) % 10)


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_tle_system_and_id_from_every_name_pattern(tmp_path: Path):
    """CelesTrak names: NAVSTAR -> GPS, GALILEO -> GAL, COMPASS -> BDS, KOSMOS/GLONASS -> GLO.

    The ids come from "(PRN xx)" (GPS, Galileo) or "(Cxx)" (BeiDou); names without them,
    and every GLONASS name, give "".
    """
    (a1, a2), (b1, b2) = default_constellation().lines[:2]
    names = [
        "NAVSTAR 43 (USA 132)",
        "GALILEO 5 (PRN E12)",
        "COMPASS-G1",
        "KOSMOS 2425",
        "GLONASS-K1 (702K)",
        "navstar 44",
        "BEIDOU 2",
        "0 GPS BIIR-2  (PRN 13)",
    ]
    text = "".join(f"{n}\n{a1}\n{a2}\n" for n in names)
    cons = TleConstellation.from_file(_write(tmp_path, "names.txt", text))
    assert cons.systems == ("GPS", "GAL", "BDS", "GLO", "GLO", "GPS", "BDS", "GPS")
    assert cons.ids == ("", "E12", "", "", "", "", "", "G13")
    assert cons.names[-1] == "GPS BIIR-2  (PRN 13)"  # the "0 " of three-line 3LE files
    assert cons.names[:2] == ("NAVSTAR 43 (USA 132)", "GALILEO 5 (PRN E12)")
    assert TleConstellation.from_file(TLE_2022_GLO).ids == ("", "", "")
    assert TleConstellation.from_file(TLE_2022_BDS).ids == ("C19", "C20", "C27")
    bare = TleConstellation.from_file(
        _write(tmp_path, "bare.txt", f"{a1}\n{a2}\n{b1}\n{b2}\n"), "gps"
    )
    # columns 3-7 of line 1, the catalog number, as read off the two lines
    assert bare.names == ("NORAD 24876", "NORAD 26407") and bare.systems == ("GPS", "GPS")


def test_tle_refusals_name_the_file_and_line(tmp_path: Path):
    (a1, a2), (b1, b2) = default_constellation().lines[:2]
    long_bad = "1 this line is far too short and not a TLE"
    cases = [
        (f"GPS A\n{a1}\n", "t.txt: line 1: incomplete TLE (expected lines 1 and 2)."),
        (f"GPS A\n{a1[:60]}\n{a2}\n", f"t.txt: line 2: not a TLE line 1 ({a1[:30]!r})."),
        (f"GPS A\n{long_bad}\n{a2}\n", f"t.txt: line 2: not a TLE line 1 ({long_bad[:30]!r})."),
        (f"GPS A\n{a1}\n{b2}\n", "t.txt: line 3: catalog numbers of lines 1 and 2 differ."),
        ("\n  \n", "t.txt: contains no two-line element sets."),
        (
            f"SOMETHING\n{a1}\n{a2}\n",
            "t.txt: line 2: cannot infer the GNSS system of 'SOMETHING'; pass system=.",
        ),
    ]
    for text, message in cases:
        path = _write(tmp_path, "t.txt", text)
        with pytest.raises(ValueError) as info:
            TleConstellation.from_file(path)
        assert str(info.value) == f"{path.parent}/{message}", text
    with pytest.raises(ValueError) as info:
        TleConstellation.from_file(_write(tmp_path, "t.txt", f"{a1}\n{a2}\n"), system="QZS")
    assert str(info.value) == (
        "unknown system 'QZS'; expected one of ('GPS', 'GAL', 'BDS', 'GLO')."
    )


def test_tle_lines_keep_the_69_columns_of_the_format(tmp_path: Path):
    """Characters after the checksum column (here a trailing comment) are not element data."""
    (a1, a2) = default_constellation().lines[0]
    cons = TleConstellation.from_file(_write(tmp_path, "x.txt", f"GPS A\n{a1} xx\n{a2}  yy\n"))
    assert cons.lines == ((a1, a2),) and len(a1) == len(a2) == 69


def test_tle_constructor_refusals_and_the_dut1_bound():
    shipped = default_constellation()
    names, systems, lines = shipped.names, shipped.systems, shipped.lines
    for args in ((names[:2], systems[:2], lines[:3]), ((), (), ())):
        with pytest.raises(ValueError) as info:
            TleConstellation(*args, source="x")
        assert str(info.value) == "names, systems and lines must be non-empty and of equal length."
    assert TleConstellation(names, systems, lines, "x", dut1_s=0.9).dut1_s == 0.9
    assert TleConstellation(names, systems, lines, "x", dut1_s=-0.9).dut1_s == -0.9
    for dut1 in (0.9000001, -0.95, 1.5):
        with pytest.raises(ValueError) as info:
            TleConstellation(names, systems, lines, "x", dut1_s=dut1)
        assert str(info.value) == (
            f"dut1_s = {dut1} s is outside the IERS bound |UT1 - UTC| < 0.9 s."
        )


def test_tle_sources_name_their_files():
    shipped = default_constellation()
    assert shipped.source == "TLE gps-ops_2026-03-09.txt (CelesTrak GP, shipped; 32 sats)"
    assert TleConstellation.from_file(TLE_2022_GAL).source == (
        "TLE tle_2022-02-04_galileo.txt (3 sats)"
    )
    assert shipped.at(DEFAULT_EPOCH_UTC).source == shipped.source
    own = TleConstellation(shipped.names, shipped.systems, shipped.lines, "my elements")
    assert own.source == "my elements" and own.at(DEFAULT_EPOCH_UTC).source == "my elements"
    with pytest.raises(ValueError) as info:
        shipped.at(DEFAULT_EPOCH_UTC + timedelta(days=40))
    assert str(info.value) == (
        f"epoch {(DEFAULT_EPOCH_UTC + timedelta(days=40)).isoformat()} is more than 30 days "
        f"from the element epochs of {shipped.source} (2026-03-03 to 2026-03-09); TLE "
        "positions degrade by kilometres per day, so use elements near the epoch."
    )


def test_tle_select_keeps_the_elements_of_the_kept_systems(tmp_path: Path):
    gal = TleConstellation.from_file(TLE_2022_GAL, dut1_s=0.3)
    glo = TleConstellation.from_file(TLE_2022_GLO, dut1_s=0.3)
    mixed = TleConstellation(
        glo.names + gal.names, glo.systems + gal.systems, glo.lines + gal.lines, "mix", dut1_s=0.3
    )
    epoch = datetime(2022, 2, 5, 6, tzinfo=UTC)
    kept = mixed.select(["gal"])
    assert kept.names == gal.names and kept.lines == gal.lines and kept.ids == gal.ids
    assert kept.source == "mix" and kept.dut1_s == 0.3
    np.testing.assert_array_equal(kept.at(epoch).ecef_m, gal.at(epoch).ecef_m)


def test_tle_dut1_turns_the_earth_by_the_gmst_rate_times_dut1(tmp_path: Path):
    """UT1 = UTC + DUT1: the Earth-fixed positions turn about the pole by theta_dot * DUT1.

    theta_dot, the GMST82 rate per UT1 second, is Skyfield's (``theta_GMST1982``) at the
    epoch; the rotation angle of every satellite is checked to 1e-12 rad (2.6e-5 m at GPS
    radius).
    """
    sgp4lib = pytest.importorskip("skyfield.sgp4lib")
    from sgp4.api import jday

    path = tmp_path / "gps.txt"
    shipped = default_constellation()
    pairs = zip(shipped.names, shipped.lines, strict=True)
    path.write_text("".join(f"{n}\n{a}\n{b}\n" for n, (a, b) in pairs))
    base = TleConstellation.from_file(path).at(DEFAULT_EPOCH_UTC).ecef_m
    turned = TleConstellation.from_file(path, dut1_s=0.9).at(DEFAULT_EPOCH_UTC).ecef_m
    _, rate_rad_day = sgp4lib.theta_GMST1982(*jday(2026, 3, 9, 18, 0, 0.0))
    angle = np.arctan2(base[:, 1], base[:, 0]) - np.arctan2(turned[:, 1], turned[:, 0])
    np.testing.assert_allclose(angle, rate_rad_day / 86400.0 * 0.9, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(turned[:, 2], base[:, 2])


@pytest.mark.parametrize("year", [1700, 1900, 2026, 2300])
def test_gmst82_matches_skyfields_theta_gmst1982(year):
    """The Greenwich mean sidereal angle against Skyfield's own code of Vallado's gstime.

    Centuries from J2000 the cubic term (6.2e-6 s per century cubed) is tens of nanoradians.
    """
    sgp4lib = pytest.importorskip("skyfield.sgp4lib")
    from sgp4.api import jday

    from hapsplan.orbits.tle import _gmst82_rad

    jd, fr = zip(*(jday(year, 3, 9, h, 17, 41.25) for h in range(0, 24, 5)), strict=True)
    got = _gmst82_rad(np.array(jd), np.array(fr))
    ref = np.array([sgp4lib.theta_GMST1982(j, f)[0] for j, f in zip(jd, fr, strict=True)])
    assert np.all((got >= 0) & (got < 2 * np.pi))
    np.testing.assert_allclose(np.cos(got - ref), 1.0, rtol=0, atol=1e-20)
    np.testing.assert_allclose(np.remainder(got - ref + np.pi, 2 * np.pi) - np.pi, 0, atol=2e-12)


def test_tle_fractional_seconds_against_skyfield():
    """Epochs with microseconds: the same elements in Skyfield, same DUT1, agree to < 1 cm."""
    api = pytest.importorskip("skyfield.api")
    framelib = pytest.importorskip("skyfield.framelib")
    ts = api.load.timescale(builtin=True)
    shipped = default_constellation()
    (l1, l2), name = shipped.lines[0], shipped.names[0]
    for epoch in (
        DEFAULT_EPOCH_UTC + timedelta(seconds=0.25),
        DEFAULT_EPOCH_UTC + timedelta(hours=3, seconds=12.999),
    ):
        t = ts.from_datetime(epoch)
        ref = api.EarthSatellite(l1, l2, name, ts).at(t).frame_xyz(framelib.itrs).m
        cons = TleConstellation(shipped.names[:1], ("GPS",), shipped.lines[:1], "x", float(t.dut1))
        assert np.linalg.norm(cons.at(epoch).ecef_m[0] - ref) < 0.01


def test_sgp4_failure_names_the_satellite_and_the_first_failing_epoch(tmp_path: Path):
    """A TLE with an impossible eccentricity (here one SGP4 reports as out of range)."""
    from sgp4.api import SGP4_ERRORS, Satrec, jday

    good1, good2 = default_constellation().lines[0]
    l1 = "1 99999U 26001A   26068.00000000  .00000000  00000+0  50000-0 0  999"
    l2 = "2 99999  51.6000  10.0000 0005000  90.0000 270.0000 16.00000000    1"
    l1, l2 = l1 + _checksum(l1), l2[:68] + _checksum(l2)
    text = f"GPS GOOD\n{good1}\n{good2}\nGPS BROKEN\n{l1}\n{l2}\n"
    cons = TleConstellation.from_file(_write(tmp_path, "broken.txt", text))
    epochs = [DEFAULT_EPOCH_UTC, DEFAULT_EPOCH_UTC + timedelta(hours=1)]
    code, _, _ = Satrec.twoline2rv(l1, l2).sgp4(*jday(2026, 3, 9, 18, 0, 0.0))
    assert code != 0
    with pytest.raises(ValueError) as info:
        cons.at_many(epochs)
    assert str(info.value) == (
        f"SGP4 failed for GPS BROKEN at {epochs[0].isoformat()}: {SGP4_ERRORS[code]}."
    )
