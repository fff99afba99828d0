"""GNSS satellite ECEF positions at UTC epochs, from TLEs, almanacs, broadcast ephemerides
and nominal constellation tables.

Every source is a :class:`Constellation`: ``at(epoch_utc)`` gives a :class:`SatelliteSet`
(names, systems and WGS-84 ECEF positions [m] of the satellites at that epoch), and
``at_many(epochs_utc)`` does the same for many epochs at once, vectorised over time. The
sources share :class:`~hapsplan.orbits.base.ConstellationBase` (``select``, ``at`` and the
age guards); ``docs/orbits.md`` describes the models, time scales and age limits.

Modules
-------
``timescales``
    UTC, GPS time, leap seconds, the GPS week rollover.
``base``
    :class:`SatelliteSet`, the constellation base, :func:`visible_mask`.
``kepler``
    Kepler propagation shared by the almanac and broadcast models.
``tle``
    Two-line elements through SGP4 (:class:`TleConstellation`, the shipped default).
``almanac``
    YUMA GPS almanacs (:class:`AlmanacConstellation`).
``rinex``
    RINEX 2/3 broadcast ephemerides, GLONASS RK4, BeiDou GEO (:class:`RinexNavConstellation`).
``nominal``
    The 24-slot GPS table and Walker constellations (:class:`NominalConstellation`).
``load``
    :func:`load_constellation` by kind.

Positions are geometric positions at the requested instant, in the Earth-fixed frame of that
instant (no light-time or Sagnac correction: that belongs to a receiver's pseudorange model).
"""

from hapsplan.orbits.almanac import ALMANAC_MAX_AGE_DAYS, AlmanacConstellation
from hapsplan.orbits.base import (
    SYSTEMS,
    Constellation,
    ConstellationBase,
    SatelliteSet,
    visible_mask,
)
from hapsplan.orbits.load import load_constellation
from hapsplan.orbits.nominal import NominalConstellation
from hapsplan.orbits.rinex import BROADCAST_MAX_AGE_S, RinexNavConstellation
from hapsplan.orbits.timescales import full_gps_week, leap_seconds
from hapsplan.orbits.tle import (
    DEFAULT_EPOCH_UTC,
    TLE_MAX_AGE_DAYS,
    TleConstellation,
    default_constellation,
)

__all__ = [
    "SYSTEMS",
    "SatelliteSet",
    "Constellation",
    "ConstellationBase",
    "TleConstellation",
    "AlmanacConstellation",
    "RinexNavConstellation",
    "NominalConstellation",
    "load_constellation",
    "default_constellation",
    "DEFAULT_EPOCH_UTC",
    "TLE_MAX_AGE_DAYS",
    "ALMANAC_MAX_AGE_DAYS",
    "BROADCAST_MAX_AGE_S",
    "visible_mask",
    "leap_seconds",
    "full_gps_week",
]
