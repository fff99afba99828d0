"""Tests of hapsplan.orbits.timescales: leap seconds, GPS time, the 10-bit week rollover."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest

from hapsplan.orbits import DEFAULT_EPOCH_UTC, full_gps_week, leap_seconds
from hapsplan.orbits.timescales import gpst_s, utc_from_gpst


def test_leap_seconds_table():
    assert leap_seconds(datetime(1980, 1, 6, tzinfo=UTC)) == 0
    assert leap_seconds(datetime(2015, 10, 7, tzinfo=UTC)) == 17
    assert leap_seconds(datetime(2016, 12, 31, 23, 59, 59, tzinfo=UTC)) == 17
    assert leap_seconds(datetime(2017, 1, 1, tzinfo=UTC)) == 18
    assert leap_seconds(DEFAULT_EPOCH_UTC) == 18
    with pytest.raises(ValueError, match="before the GPS epoch"):
        leap_seconds(datetime(1979, 12, 31, tzinfo=UTC))


def test_gps_time_round_trip_and_week_start():
    # GPS week 2197 starts Sunday 2022-02-13 00:00:00 GPST = 2022-02-12 23:59:42 UTC.
    week_start = datetime(2022, 2, 12, 23, 59, 42, tzinfo=UTC)
    assert gpst_s([week_start])[0] == 2197 * 604800.0
    assert utc_from_gpst(2197 * 604800.0) == week_start
    t = datetime(2015, 10, 7, 12, 34, 56, tzinfo=UTC)
    assert utc_from_gpst(float(gpst_s([t])[0])) == t


@pytest.mark.parametrize(
    ("week", "reference", "expected"),
    [
        (149, datetime(2022, 2, 17, tzinfo=UTC), 2197),
        (149, datetime(2002, 7, 4, tzinfo=UTC), 1173),
        (149, datetime(1982, 11, 1, tzinfo=UTC), 149),
        # 2026-03-09 is GPS week 2409 = 1024 x 2 + 361: week 361 resolves to it.
        (361, datetime(2026, 3, 9, tzinfo=UTC), 2409),
        (2197, datetime(1990, 1, 1, tzinfo=UTC), 2197),  # a full week is kept as it is
    ],
)
def test_full_gps_week_from_reference_epoch(week, reference, expected):
    assert full_gps_week(week, reference) == expected


def test_naive_epochs_are_rejected():
    with pytest.raises(ValueError, match="naive"):
        full_gps_week(149, datetime(2022, 2, 17))
    with pytest.raises(ValueError, match="naive"):
        leap_seconds(datetime(2022, 2, 17) + timedelta(hours=1))
