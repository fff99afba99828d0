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
