"""Tests of hapsplan.orbits.load: opening each kind, and one sentence for each bad input."""

from __future__ import annotations

import gzip
from datetime import UTC, datetime
from pathlib import Path

import pytest

from hapsplan.orbits import (
    DEFAULT_EPOCH_UTC,
    AlmanacConstellation,
    TleConstellation,
    default_constellation,
    load_constellation,
)
from orbits.orbit_data import ELKO_2018, TLE_2022_GPS, YUMA


def test_load_constellation_kinds_and_errors(tmp_path: Path):
    assert isinstance(load_constellation("tle"), TleConstellation)
    nominal = load_constellation("nominal", systems=["GPS", "GAL"])
    assert len(nominal.at(DEFAULT_EPOCH_UTC)) == 48
    assert len(load_constellation("nominal").at(DEFAULT_EPOCH_UTC)) == 24
    rinex = load_constellation("rinex", ELKO_2018, systems=["GAL", "GPS"])
    assert set(rinex.at(datetime(2018, 7, 29, 11, tzinfo=UTC)).systems) == {"GAL", "GPS"}
    assert isinstance(load_constellation("almanac", YUMA), AlmanacConstellation)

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
        (("tle", TLE_2022_GPS), None),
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


def test_load_constellation_refusal_sentences(tmp_path: Path):
    with pytest.raises(ValueError) as info:
        load_constellation(" SP3 ")
    assert str(info.value) == (
        "Unknown constellation kind ' SP3 '; expected one of tle, almanac, rinex, nominal."
    )
    with pytest.raises(ValueError) as info:
        load_constellation("Rinex")
    assert str(info.value) == "The rinex orbit source needs a file path."
    with pytest.raises(ValueError) as info:
        load_constellation("nominal", tmp_path)
    assert str(info.value) == f"A nominal constellation is built from tables, not from {tmp_path}."
    with pytest.raises(ValueError) as info:
        load_constellation("tle", tmp_path / "none.txt")
    assert str(info.value) == f"Orbit file {tmp_path / 'none.txt'} does not exist."
    assert load_constellation(" TLE ", systems=("gps",)).source == default_constellation().source
