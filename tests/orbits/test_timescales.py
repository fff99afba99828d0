"""Tests of hapsplan.orbits.timescales: leap seconds, GPS time, the 10-bit week rollover."""

from __future__ import annotations

import time
from datetime import UTC, datetime, timedelta, timezone, tzinfo

import pytest

from hapsplan.orbits import DEFAULT_EPOCH_UTC, full_gps_week, leap_seconds
from hapsplan.orbits.timescales import as_utc, calendar_s, gpst_s, utc_from_gpst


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


def _month_starts(first_year: int, last_year: int) -> list[datetime]:
    return [datetime(y, m, 1, tzinfo=UTC) for y in range(first_year, last_year + 1) for m in (1, 7)]


def test_leap_seconds_match_skyfields_table_at_and_just_before_every_possible_step():
    """GPST - UTC = (TAI - UTC) - 19 s, with TAI - UTC from Skyfield's own leap-second table.

    Leap seconds are inserted only at the end of June or December, so checking each 1 January
    and 1 July (and the second before it) from 1980 to 2026 checks every step of the table:
    its dates and its values.
    """
    api = pytest.importorskip("skyfield.api")
    ts = api.load.timescale(builtin=True)
    checked = 0
    for start in _month_starts(1980, 2026):
        for t in (start, start - timedelta(seconds=1)):
            if t < datetime(1980, 1, 6, tzinfo=UTC):
                continue
            args = (t.year, t.month, t.day, t.hour, t.minute, t.second)
            tai_minus_utc = round((ts.utc(*args).tai - ts.tai(*args).tai) * 86400.0)
            assert leap_seconds(t) == tai_minus_utc - 19, t
            checked += 1
    assert checked == 186


def test_gps_time_on_both_sides_of_a_leap_second():
    """2016-12-31 23:59:59 UTC is GPST 23:59:59 + 17 s; 2017-01-01 00:00:00 UTC is + 18 s.

    Counted by hand: GPS week 1930 starts Sunday 2017-01-01 00:00 GPST, so 2017-01-01
    00:00:00 UTC is second 18 of week 1930, and the second before it is second 16
    (17 s earlier on the GPS clock minus the inserted second 23:59:60).
    """
    before = datetime(2016, 12, 31, 23, 59, 59, tzinfo=UTC)
    after = datetime(2017, 1, 1, tzinfo=UTC)
    week = 1930 * 604800.0
    assert gpst_s([before, after]).tolist() == [week + 16.0, week + 18.0]
    assert utc_from_gpst(week + 16.0) == before
    assert utc_from_gpst(week + 18.0) == after
    assert utc_from_gpst(week + 19.5) == after + timedelta(seconds=1.5)
    assert utc_from_gpst(week + 15.25) == before - timedelta(seconds=0.75)
    # the GPS epoch itself, and a fractional second of GPS time
    assert gpst_s([datetime(1980, 1, 6, tzinfo=UTC)])[0] == 0.0
    assert utc_from_gpst(0.5) == datetime(1980, 1, 6, 0, 0, 0, 500000, tzinfo=UTC)


def test_calendar_seconds_count_from_the_gps_epoch():
    """Seconds since 1980-01-06 00:00 of a calendar date, in that date's own time scale."""
    assert calendar_s(1980, 1, 6, 0, 0, 0.0) == 0.0
    assert calendar_s(1980, 1, 13, 0, 0, 0.0) == 604800.0
    # GPS week 2197 (2022-02-13) + Thursday 16:38:24 = second 405 504 of the week
    assert calendar_s(2022, 2, 17, 16, 38, 24.0) == 2197 * 604800.0 + 405504.0
    assert calendar_s(2018, 7, 29, 11, 59, 59.5) == 2012 * 604800.0 + 43199.5


@pytest.mark.parametrize(
    ("week", "reference", "expected"),
    [
        (1024, datetime(2022, 2, 17, tzinfo=UTC), 1024),  # already a full week
        (1023, datetime(2022, 2, 17, tzinfo=UTC), 2047),  # 150 weeks back, not 874 ahead
        (0, datetime(1980, 1, 6, tzinfo=UTC), 0),
        (1000, datetime(1980, 1, 6, tzinfo=UTC), 1000),  # never before GPS week 0
        (600, datetime(2019, 4, 7, tzinfo=UTC), 1624),  # week 2048 - 424 -> 1624, not 2648
    ],
)
def test_full_gps_week_at_the_edges(week, reference, expected):
    assert full_gps_week(week, reference) == expected


class _NoOffset(tzinfo):
    """A tzinfo whose utcoffset is None: such a datetime is naive (Python datetime docs)."""

    def utcoffset(self, dt):
        return None

    def dst(self, dt):
        return None


def test_epochs_must_be_aware_datetimes_and_come_back_in_utc(monkeypatch):
    with pytest.raises(TypeError) as info:
        leap_seconds("2022-02-17")
    assert str(info.value) == "epochs must be datetime objects, got str."
    unaware = datetime(2022, 2, 17, 12, tzinfo=_NoOffset())
    with pytest.raises(ValueError) as info:
        leap_seconds(unaware)
    assert str(info.value) == (
        f"epoch {unaware.isoformat()} is naive; pass a tz-aware UTC datetime."
    )
    # converted to UTC itself, not to the machine's local time zone
    monkeypatch.setenv("TZ", "Asia/Tokyo")
    time.tzset()
    try:
        tokyo = datetime(2022, 2, 17, 21, tzinfo=timezone(timedelta(hours=9)))
        got = as_utc(tokyo)
        assert got == datetime(2022, 2, 17, 12, tzinfo=UTC)
        assert got.utcoffset() == timedelta(0) and got.hour == 12
    finally:
        monkeypatch.delenv("TZ")
        time.tzset()
