"""Time scales of the orbit sources: UTC, GPS time, leap seconds and the GPS week rollover.

The API takes tz-aware UTC ``datetime``. GPS time is UTC plus the leap seconds of
:func:`leap_seconds` (18 s since 2017-01-01); Galileo system time is taken equal to GPS time
(the GGTO is tens of nanoseconds); BeiDou time is GPS time - 14 s (``docs/orbits.md``,
section "Time scales").

References
----------
.. [1] IS-GPS-200, "Navstar GPS Space Segment / Navigation User Interfaces", 20.3.3.5.2
   (GPS week number, modulo 1024 in the legacy navigation message).
.. [2] IERS Bulletin C (leap seconds).
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime, timedelta

import numpy as np
from numpy.typing import NDArray

from hapsplan.constants import WEEK_S

__all__ = ["GPS_EPOCH_UTC", "leap_seconds", "full_gps_week"]

#: Start of GPS time, 1980-01-06 00:00 UTC (GPS week 0).
GPS_EPOCH_UTC = datetime(1980, 1, 6, tzinfo=UTC)
_GPS_EPOCH_NAIVE = datetime(1980, 1, 6)

#: Weeks per rollover of a 10-bit GPS week number [1]_.
WEEKS_PER_ROLLOVER = 1024

#: GPST - UTC [s] from each UTC instant on (IERS Bulletin C [2]_).
#: No leap second has been introduced since 2017-01-01; extend this table when one is.
# fmt: off
_LEAP_SECONDS: tuple[tuple[datetime, int], ...] = tuple(
    (datetime(y, m, 1, tzinfo=UTC), s)
    for (y, m, s) in (
        (1981, 7, 1), (1982, 7, 2), (1983, 7, 3), (1985, 7, 4), (1988, 1, 5), (1990, 1, 6),
        (1991, 1, 7), (1992, 7, 8), (1993, 7, 9), (1994, 7, 10), (1996, 1, 11), (1997, 7, 12),
        (1999, 1, 13), (2006, 1, 14), (2009, 1, 15), (2012, 7, 16), (2015, 7, 17),
        (2017, 1, 18),
    )
)
# fmt: on


def as_utc(epoch_utc: datetime) -> datetime:
    """Check that an epoch is a tz-aware ``datetime`` and return it in UTC."""
    if not isinstance(epoch_utc, datetime):
        raise TypeError(f"epochs must be datetime objects, got {type(epoch_utc).__name__}.")
    if epoch_utc.tzinfo is None or epoch_utc.utcoffset() is None:
        raise ValueError(f"epoch {epoch_utc.isoformat()} is naive; pass a tz-aware UTC datetime.")
    return epoch_utc.astimezone(UTC)


def leap_seconds(epoch_utc: datetime) -> int:
    """GPS time minus UTC at a UTC epoch.

    Parameters
    ----------
    epoch_utc : datetime
        Tz-aware epoch, on or after the GPS epoch 1980-01-06.

    Returns
    -------
    int
        GPST - UTC [s] (18 since 2017-01-01 00:00 UTC).
    """
    t = as_utc(epoch_utc)
    if t < GPS_EPOCH_UTC:
        raise ValueError(f"epoch {t.isoformat()} is before the GPS epoch 1980-01-06.")
    offset = 0
    for start, seconds in _LEAP_SECONDS:
        if t >= start:
            offset = seconds
    return offset


def gpst_s(epochs_utc: Sequence[datetime]) -> NDArray[np.float64]:
    """Seconds of GPS time since the GPS epoch for UTC epochs, ``(T,)`` [s]."""
    out = np.empty(len(epochs_utc))
    for k, t in enumerate(epochs_utc):
        out[k] = (t - GPS_EPOCH_UTC).total_seconds() + leap_seconds(t)
    return out


def utc_from_gpst(gpst_seconds: float) -> datetime:
    """UTC epoch of a GPS time given in seconds since the GPS epoch."""
    t = GPS_EPOCH_UTC + timedelta(seconds=float(gpst_seconds))
    guess = t - timedelta(seconds=leap_seconds(t))
    return t - timedelta(seconds=leap_seconds(guess))


def calendar_s(year: int, month: int, day: int, hour: int, minute: int, second: float) -> float:
    """Seconds since 1980-01-06 00:00 of a calendar date in the same time scale [s]."""
    base = datetime(year, month, day, hour, minute)
    return (base - _GPS_EPOCH_NAIVE).total_seconds() + second


def full_gps_week(week: int, reference_utc: datetime) -> int:
    """The full GPS week of a 10-bit week number: the one nearest a reference epoch.

    A 10-bit week (0-1023) names GPS weeks ``week + 1024 k``; the rollover ``k`` is the one
    that puts the week closest to ``reference_utc`` (never before GPS week 0). Right whenever
    the reference is within about 9.8 years (512 weeks) of the data.

    Parameters
    ----------
    week : int
        Week number as broadcast, 0-1023 (a full week >= 1024 is returned unchanged).
    reference_utc : datetime
        Tz-aware epoch the data are used at (the configured epoch).

    Returns
    -------
    int
        Full GPS week.

    Examples
    --------
    >>> from datetime import UTC, datetime
    >>> full_gps_week(149, datetime(2022, 2, 17, tzinfo=UTC))
    2197
    """
    week = int(week)
    if week >= WEEKS_PER_ROLLOVER:
        return week
    ref_week = (as_utc(reference_utc) - GPS_EPOCH_UTC).total_seconds() / WEEK_S
    k = max(0, round((ref_week - week) / WEEKS_PER_ROLLOVER))
    return week + WEEKS_PER_ROLLOVER * k
