"""Tests of hapsplan.orbits.base: SatelliteSet, the shared select/at/at_many, visible_mask."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pytest

from hapsplan.geodesy import lla_to_ecef, look_angles
from hapsplan.orbits import (
    DEFAULT_EPOCH_UTC,
    ConstellationBase,
    NominalConstellation,
    RinexNavConstellation,
    SatelliteSet,
    TleConstellation,
    default_constellation,
    visible_mask,
)
from orbits.orbit_data import BRDC_2015, WALL_ST_ECEF


def test_every_source_shares_the_base(almanac, elko):
    sources = [default_constellation(), NominalConstellation.gps24(), almanac, elko]
    for cons in sources:
        assert isinstance(cons, ConstellationBase)
        assert len(cons.names) == len(cons.systems) == len(cons.ids)
        assert cons.select(sorted(set(cons.systems))) is cons  # everything kept: itself
    with pytest.raises(ValueError, match="has no satellites of systems"):
        almanac.select(["GAL"])
    with pytest.raises(ValueError, match="has no slots of systems"):
        NominalConstellation.gps24().select("GLO")
    gps = elko.select(["GPS"])
    assert set(gps.systems) == {"GPS"} and set(gps.ids) < set(elko.ids)


def test_at_many_equals_loop_of_at_exactly(almanac, elko):
    epochs = [datetime(2018, 7, 29, 10, tzinfo=UTC) + timedelta(minutes=7 * k) for k in range(20)]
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


def test_visible_mask_shapes_and_threshold():
    sats = default_constellation().at(DEFAULT_EPOCH_UTC)
    rx = np.stack([WALL_ST_ECEF, lla_to_ecef((-33.9, 151.2, 30.0))])
    mask = visible_mask(rx, sats.ecef_m, 10.0)
    el = look_angles(rx, sats.ecef_m)[..., 1]
    assert mask.shape == (2, 32)
    np.testing.assert_array_equal(mask, el >= 10.0)
    assert visible_mask(rx, np.zeros((0, 3)), 10.0).shape == (2, 0)
    assert visible_mask(WALL_ST_ECEF, sats.ecef_m, -90.0).all()


def test_satellite_set_select_keeps_ids_and_source():
    sats = NominalConstellation.of(["GPS", "GLO"]).at(DEFAULT_EPOCH_UTC)
    tagged = SatelliteSet(
        sats.names,
        sats.systems,
        sats.ecef_m,
        sats.epoch_utc,
        "tagged",
        [f"X{k}" for k in range(48)],
    )
    glo = tagged.select("GLO")
    assert glo.ids == tuple(f"X{k}" for k in range(24, 48))
    assert glo.source == "tagged" and glo.epoch_utc == DEFAULT_EPOCH_UTC


def test_age_limit_is_inclusive_at_exactly_30_days():
    """'More than 30 days' is refused: exactly 30 days from the oldest or newest element epoch
    is still used (docs/orbits.md, "Sources and their age limits")."""
    tle = default_constellation()
    first, last = tle.validity_utc
    assert len(tle.at(last + timedelta(days=30))) == 32
    assert len(tle.at(first - timedelta(days=30))) == 32
    for epoch in (
        last + timedelta(days=30, microseconds=1),
        first - timedelta(days=30, microseconds=1),
    ):
        with pytest.raises(ValueError, match="more than 30 days"):
            tle.at(epoch)


def test_visible_mask_of_one_and_of_no_satellite():
    sats = default_constellation().at(DEFAULT_EPOCH_UTC)
    rx = np.stack([WALL_ST_ECEF, lla_to_ecef((-33.9, 151.2, 30.0))])
    el = look_angles(rx, sats.ecef_m)[..., 1]
    k = int(np.argmax(el[0]))  # the highest satellite over Wall Street
    one = visible_mask(rx, sats.ecef_m[k], 10.0)
    assert one.shape == (2, 1) and one.dtype == bool
    np.testing.assert_array_equal(one[:, 0], el[:, k] >= 10.0)
    assert one[0, 0]
    none = visible_mask(rx, np.zeros((0, 3)), 10.0)
    assert none.shape == (2, 0) and none.dtype == bool


def test_satellite_set_normalises_its_fields():
    """Lists become tuples of str, ECEF an (M, 3) float copy, the epoch UTC, the source a str,
    and missing ids empty strings."""
    ecef = np.array([[1, 2, 3], [4, 5, 6]])
    cet = timezone(timedelta(hours=1))
    sats = SatelliteSet(["a", "b"], ["GPS", "GAL"], ecef, datetime(2026, 3, 9, 19, tzinfo=cet), 7)
    assert sats.names == ("a", "b") and isinstance(sats.names, tuple)
    assert sats.systems == ("GPS", "GAL") and isinstance(sats.systems, tuple)
    assert sats.ids == ("", "")
    assert sats.source == "7"
    assert sats.epoch_utc == DEFAULT_EPOCH_UTC and sats.epoch_utc.utcoffset() == timedelta(0)
    assert sats.epoch_utc.hour == 18
    assert sats.ecef_m.dtype == np.float64
    floats = np.array([[1.0, 2.0, 3.0]])
    own = SatelliteSet(("a",), ("GPS",), floats, DEFAULT_EPOCH_UTC, "x")
    floats[0, 0] = 99.0  # the caller's array stays its own, and writeable
    assert own.ecef_m[0, 0] == 1.0 and floats.flags.writeable
    empty = SatelliteSet((), (), [], DEFAULT_EPOCH_UTC, "none")
    assert len(empty) == 0 and empty.ecef_m.shape == (0, 3)
    assert NominalConstellation.gps24().ids == ("",) * 24


def test_satellite_set_refusals():
    cases = [
        (
            (("a", "b"), ("GPS", "GPS"), np.zeros((2, 2))),
            "ecef_m must be an (M, 3) array, got shape (2, 2).",
        ),
        (
            (("a", "b"), ("GPS", "GPS"), np.zeros(6)),
            "ecef_m must be an (M, 3) array, got shape (6,).",
        ),
        (
            (("a",), ("XYZ",), np.zeros((1, 3))),
            "unknown satellite systems ['XYZ']; expected some of ('GPS', 'GAL', 'BDS', 'GLO').",
        ),
        (
            (("a",), ("gps",), np.zeros((1, 3))),
            "unknown satellite systems ['gps']; expected some of ('GPS', 'GAL', 'BDS', 'GLO').",
        ),
    ]
    for args, message in cases:
        with pytest.raises(ValueError) as info:
            SatelliteSet(*args, DEFAULT_EPOCH_UTC, "x")
        assert str(info.value) == message
    with pytest.raises(ValueError) as info:
        SatelliteSet(("a",), ("GPS",), np.zeros((1, 3)), DEFAULT_EPOCH_UTC, "x", ("G01", "G02"))
    assert str(info.value) == "ids has 2 entries for 1 satellites."


def test_orbit_files_read_as_utf8_with_stray_bytes_replaced(tmp_path):
    """A Latin-1 byte in a comment (here the header's run-by field) does not stop the reading;
    unreadable and broken-gzip files are refused with one sentence."""
    text = BRDC_2015.read_bytes()
    latin = text.replace(b"CDDIS   ", b"Z\xfcrich  ", 1)
    assert latin != text and len(latin) == len(text)
    path = tmp_path / "latin1.15n"
    path.write_bytes(latin)
    a = RinexNavConstellation.from_file(path).at(datetime(2015, 10, 7, 1, tzinfo=UTC))
    b = RinexNavConstellation.from_file(BRDC_2015).at(datetime(2015, 10, 7, 1, tzinfo=UTC))
    np.testing.assert_array_equal(a.ecef_m, b.ecef_m)
    with pytest.raises(ValueError) as info:
        TleConstellation.from_file(tmp_path)
    assert str(info.value) == f"cannot read orbit file {tmp_path}: Is a directory."
    broken = tmp_path / "broken.gz"
    broken.write_bytes(b"\x1f\x8b" + b"not really gzip data")
    with pytest.raises(ValueError) as info:
        RinexNavConstellation.from_file(broken)
    assert str(info.value) == f"{broken} looks gzip-compressed but cannot be decompressed."
