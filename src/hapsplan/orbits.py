"""GNSS satellite ECEF positions at UTC epochs, from TLEs, almanacs, broadcast ephemerides
and nominal constellation tables.

Every source is a :class:`Constellation`: ``at(epoch_utc)`` gives a :class:`SatelliteSet`
(names, systems and WGS-84 ECEF positions [m] of the satellites at that epoch), and
``at_many(epochs_utc)`` does the same for many epochs at once, vectorised over time.

Sources
-------
* :class:`TleConstellation`: CelesTrak/Space-Track two-line elements through SGP4
  (``sgp4.api.SatrecArray``), then TEME -> Earth-fixed with the IAU-82 GMST as in Vallado's
  ``teme2ecef`` [1]_. Polar motion (about 0.3 arcsec, under 40 m at GPS altitude) is ignored,
  and UT1 = UTC + ``dut1_s`` (default 0; the IERS keeps ``|UT1 - UTC| < 0.9 s``, which rotates
  a GPS satellite by at most ``omega_E * rho * 0.9 s``, about 1.7 km, and by about 110 m for the
  0.06 s of early 2026). TLEs are good to about 1 km at their epoch and degrade by about
  1-3 km per day.
* :class:`AlmanacConstellation`: YUMA GPS almanacs propagated with the IS-GPS-200 Table 20-IV
  algorithm [2]_ without harmonic corrections (km-level).
* :class:`RinexNavConstellation`: RINEX 2 GPS and RINEX 3 mixed broadcast ephemerides, full
  IS-GPS-200 model for GPS, Galileo and BeiDou (including the BeiDou GEO rotation [4]_), and
  the GLONASS PZ-90 equations of motion integrated with RK4 [5]_ (metre-level near the
  reference time).
* :class:`NominalConstellation`: the SPS PS 24-slot GPS table and Walker constellations for
  Galileo, BeiDou MEO and GLONASS. Nominal geometry is statistical, not the real sky.

Positions are geometric positions at the requested instant, in the Earth-fixed frame of that
instant (no light-time or Sagnac correction: that belongs to a receiver's pseudorange model).
PZ-90.11 and the CGCS2000 and GTRF frames are treated as WGS-84; they differ by centimetres.

Time scales: the API takes tz-aware UTC ``datetime``. GPS time is UTC plus the leap seconds of
:func:`leap_seconds` (18 s since 2017-01-01); Galileo system time is taken equal to GPS time
(the GGTO is tens of nanoseconds); BeiDou time is GPS time - 14 s.

References
----------
.. [1] D. A. Vallado, P. Crawford, R. Hujsak, T. S. Kelso, "Revisiting Spacetrack Report #3",
   AIAA 2006-6753, 2006 (``gstime``, ``teme2ecef``).
.. [2] IS-GPS-200, "Navstar GPS Space Segment / Navigation User Interfaces", Table 20-IV and
   20.3.3.5.2.
.. [3] GPS SPS Performance Standard, 2001, Table 3-1 (reference orbit slots).
.. [4] BeiDou Navigation Satellite System Signal In Space ICD, B1I, version 3.0, 2019, 5.2.4.12.
.. [5] GLONASS ICD, edition 5.1, 2008, Appendix A.3.1.2.
.. [6] RINEX 2.11 and 3.03 format specifications (IGS/RTCM).
"""

from __future__ import annotations

import gzip
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from importlib import resources
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sgp4.api import SGP4_ERRORS, Satrec, SatrecArray, jday

from hapsplan.constants import (
    BDS_MU_M3_S2,
    BDS_OMEGA_EARTH_RAD_S,
    BDT_WEEK0_IN_GPS_WEEKS,
    GAL_MU_M3_S2,
    GAL_OMEGA_EARTH_RAD_S,
    GLO_A_M,
    GLO_J2,
    GLO_MU_M3_S2,
    GLO_OMEGA_EARTH_RAD_S,
    GPS_MU_M3_S2,
    GPST_MINUS_BDT_S,
    OMEGA_EARTH_RAD_S,
    WEEK_S,
)
from hapsplan.geodesy import look_angles

__all__ = [
    "SYSTEMS",
    "SatelliteSet",
    "Constellation",
    "TleConstellation",
    "AlmanacConstellation",
    "RinexNavConstellation",
    "NominalConstellation",
    "load_constellation",
    "default_constellation",
    "DEFAULT_EPOCH_UTC",
    "visible_mask",
    "leap_seconds",
]

#: System codes used throughout: GPS, Galileo, BeiDou, GLONASS.
SYSTEMS: tuple[str, ...] = ("GPS", "GAL", "BDS", "GLO")

#: Pinned default epoch: Monday 2026-03-09 18:00 UTC = 14:00 EDT in New York (US daylight time
#: began 2026-03-08), a weekday working-hours time. The shipped snapshot's element epochs run
#: 2026-03-03 09:25 ... 2026-03-09 21:58 UTC, 23 of 32 on 2026-03-09. At 18:00 the median
#: element age is 10.4 h, 24 of 32 sets are within 24 h (3 lie 1-4 h in the future) and the
#: oldest is 6.4 days old. With TLE errors of about 1 km at epoch growing by 1-3 km per day,
#: most satellites are good to a few km (< 0.01 deg as seen from the ground). Later epochs
#: only age the elements; earlier ones leave the newest sets in the future.
DEFAULT_EPOCH_UTC = datetime(2026, 3, 9, 18, 0, 0, tzinfo=UTC)

_DEFAULT_TLE_RESOURCE = "data/orbits/gps-ops_2026-03-09.txt"

_GPS_EPOCH = datetime(1980, 1, 6, tzinfo=UTC)
_GPS_EPOCH_NAIVE = datetime(1980, 1, 6)

#: GPST - UTC [s] from each UTC instant on (IERS Bulletin C; USNO leap-second table).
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

#: Newton iterations for Kepler's equation. From E0 = M (e < 0.8) or +-pi (e >= 0.8) the
#: residual is at the 1e-16 rad floor after <= 9 iterations for every e <= 0.95. A fixed count
#: keeps the solution identical element by element whatever the array shape.
_KEPLER_ITERATIONS = 10
_MAX_ECCENTRICITY = 0.95

#: BeiDou GEO orbit-plane tilt used by the broadcast algorithm [rad] (-5 deg, [4]_).
_BDS_GEO_TILT_RAD = math.radians(-5.0)

#: GLONASS RK4 step [s]; the truncation error over +-30 min at 60 s is far below a millimetre.
_GLONASS_STEP_S = 60.0

#: Default largest |t - toe| [s] for which a broadcast record is used, per system (as in
#: RTKLIB ``ephemeris.c`` MAXDTOE*: GPS curve-fit interval 4 h centred on toe, Galileo 4 h
#: validity, BeiDou 6 h, GLONASS 30 min between frames).
_MAX_AGE_S = {"GPS": 7200.0, "GAL": 14400.0, "BDS": 21600.0, "GLO": 1800.0}

_RINEX_SYSTEMS = {"G": "GPS", "E": "GAL", "C": "BDS", "R": "GLO"}
_RINEX_UNSUPPORTED = {"J": "QZSS", "S": "SBAS", "I": "NavIC"}
_SYSTEM_LETTER = {v: k for k, v in _RINEX_SYSTEMS.items()}


# =========================================================================== time
def _as_utc(epoch_utc: datetime) -> datetime:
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
    t = _as_utc(epoch_utc)
    if t < _GPS_EPOCH:
        raise ValueError(f"epoch {t.isoformat()} is before the GPS epoch 1980-01-06.")
    offset = 0
    for start, seconds in _LEAP_SECONDS:
        if t >= start:
            offset = seconds
    return offset


def _gpst_s(epochs_utc: Sequence[datetime]) -> NDArray[np.float64]:
    """Seconds of GPS time since the GPS epoch for UTC epochs, ``(T,)`` [s]."""
    out = np.empty(len(epochs_utc))
    for k, t in enumerate(epochs_utc):
        out[k] = (t - _GPS_EPOCH).total_seconds() + leap_seconds(t)
    return out


def _utc_from_gpst(gpst_s: float) -> datetime:
    """UTC epoch of a GPS time given in seconds since the GPS epoch."""
    t = _GPS_EPOCH + timedelta(seconds=float(gpst_s))
    guess = t - timedelta(seconds=leap_seconds(t))
    return t - timedelta(seconds=leap_seconds(guess))


def _calendar_s(year: int, month: int, day: int, hour: int, minute: int, second: float) -> float:
    """Seconds since 1980-01-06 00:00 of a calendar date in the same time scale [s]."""
    base = datetime(year, month, day, hour, minute)
    return (base - _GPS_EPOCH_NAIVE).total_seconds() + second


# =========================================================================== SatelliteSet
@dataclass(frozen=True, eq=False)
class SatelliteSet:
    """Satellites at one epoch.

    Parameters
    ----------
    names : tuple of str, length M
        Human-readable names, e.g. ``"GPS BIIF-7 (PRN 09)"``.
    systems : tuple of str, length M
        System of each satellite: ``"GPS"``, ``"GAL"``, ``"BDS"`` or ``"GLO"``.
    ecef_m : (M, 3) float
        WGS-84 ECEF positions [m] (stored as a read-only copy).
    epoch_utc : datetime
        Tz-aware epoch (converted to UTC).
    source : str
        Where the positions came from (file name and kind).
    ids : tuple of str, length M, optional
        RINEX-style satellite ids (``"G09"``, ``"E11"``, ``"C19"``, ``"R07"``); ``""`` where
        unknown (nominal slots, TLEs without a PRN in the name). Default: all ``""``.

    Notes
    -----
    Equality is identity (``eq=False``): the positions are an array.
    """

    names: tuple[str, ...]
    systems: tuple[str, ...]
    ecef_m: np.ndarray
    epoch_utc: datetime
    source: str
    ids: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        systems = tuple(str(s) for s in self.systems)
        ecef = np.array(self.ecef_m, dtype=float, copy=True)
        if ecef.size == 0:
            ecef = ecef.reshape(0, 3)
        if ecef.ndim != 2 or ecef.shape[1] != 3:
            raise ValueError(f"ecef_m must be an (M, 3) array, got shape {ecef.shape}.")
        m = ecef.shape[0]
        if len(names) != m or len(systems) != m:
            raise ValueError(
                f"names ({len(names)}), systems ({len(systems)}) and ecef_m ({m}) differ in length."
            )
        unknown = sorted(set(systems) - set(SYSTEMS))
        if unknown:
            raise ValueError(f"unknown satellite systems {unknown}; expected some of {SYSTEMS}.")
        ids = tuple(str(i) for i in self.ids) if self.ids else ("",) * m
        if len(ids) != m:
            raise ValueError(f"ids has {len(ids)} entries for {m} satellites.")
        ecef.setflags(write=False)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "systems", systems)
        object.__setattr__(self, "ecef_m", ecef)
        object.__setattr__(self, "epoch_utc", _as_utc(self.epoch_utc))
        object.__setattr__(self, "source", str(self.source))
        object.__setattr__(self, "ids", ids)

    def __len__(self) -> int:
        """Number of satellites M."""
        return len(self.names)

    def select(self, systems: Iterable[str]) -> SatelliteSet:
        """The satellites of some systems only.

        Parameters
        ----------
        systems : iterable of str, or str
            System codes to keep (``"GPS"``, ``"GAL"``, ``"BDS"``, ``"GLO"``).

        Returns
        -------
        SatelliteSet
            The kept satellites in their original order (possibly none).
        """
        wanted = _normalise_systems(systems)
        keep = [k for k, s in enumerate(self.systems) if s in wanted]
        return SatelliteSet(
            names=tuple(self.names[k] for k in keep),
            systems=tuple(self.systems[k] for k in keep),
            ecef_m=self.ecef_m[keep],
            epoch_utc=self.epoch_utc,
            source=self.source,
            ids=tuple(self.ids[k] for k in keep),
        )


def _normalise_systems(systems: Iterable[str] | str) -> frozenset[str]:
    if isinstance(systems, str):
        systems = (systems,)
    wanted = frozenset(str(s).strip().upper() for s in systems)
    unknown = sorted(wanted - set(SYSTEMS))
    if unknown:
        raise ValueError(f"unknown satellite systems {unknown}; expected some of {SYSTEMS}.")
    return wanted


@runtime_checkable
class Constellation(Protocol):
    """Anything that gives satellite positions at UTC epochs."""

    source: str

    def at(self, epoch_utc: datetime) -> SatelliteSet:
        """Satellites at one tz-aware UTC epoch."""
        ...

    def at_many(self, epochs_utc: Sequence[datetime]) -> list[SatelliteSet]:
        """Satellites at several epochs (vectorised over time where the backend allows)."""
        ...


# =========================================================================== shared maths
def _solve_kepler(mean_anomaly_rad: NDArray, e: NDArray) -> NDArray[np.float64]:
    """Eccentric anomaly E from E - e sin E = M, elementwise (Newton, fixed iterations) [rad]."""
    m = np.remainder(np.asarray(mean_anomaly_rad, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    e = np.broadcast_to(np.asarray(e, dtype=float), m.shape)
    ecc_anom = np.where(e < 0.8, m, np.where(m < 0.0, -np.pi, np.pi))
    for _ in range(_KEPLER_ITERATIONS):
        ecc_anom = ecc_anom - (ecc_anom - e * np.sin(ecc_anom) - m) / (1.0 - e * np.cos(ecc_anom))
    return ecc_anom


def _plane_to_ecef(
    r_m: NDArray, u_rad: NDArray, i_rad: NDArray, node_rad: NDArray
) -> NDArray[np.float64]:
    """Rotate orbit-plane polar coordinates (r, argument of latitude u) into ECEF.

    ``node_rad`` is the longitude of the ascending node in the Earth-fixed frame.
    Returns ``(..., 3)`` [m].
    """
    xp = r_m * np.cos(u_rad)
    yp = r_m * np.sin(u_rad)
    cos_node, sin_node = np.cos(node_rad), np.sin(node_rad)
    cos_i = np.cos(i_rad)
    x = xp * cos_node - yp * cos_i * sin_node
    y = xp * sin_node + yp * cos_i * cos_node
    z = yp * np.sin(i_rad)
    return np.stack([x, y, z], axis=-1)


def _gmst82_rad(jd_ut1: NDArray, fraction_ut1: NDArray) -> NDArray[np.float64]:
    """IAU-82 Greenwich mean sidereal angle [rad] of a two-part UT1 Julian date.

    Vallado's ``gstime`` [1]_ (AIAA 2006-6753, Appendix C) with the whole-day rotations taken
    out first, so the day fraction keeps full precision.
    """
    t_cent = ((jd_ut1 - 2451545.0) + fraction_ut1) / 36525.0
    g_s = 67310.54841 + (8640184.812866 + (0.093104 - 6.2e-6 * t_cent) * t_cent) * t_cent
    turns = np.remainder(jd_ut1, 1.0) + fraction_ut1 + np.remainder(g_s / 86400.0, 1.0)
    return 2.0 * np.pi * np.remainder(turns, 1.0)


def _read_text(path: Path) -> str:
    """Text of a file, gunzipped when it is gzip data (by content, not only by name)."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read orbit file {path}: {exc.strerror or exc}.") from exc
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise ValueError(f"{path} looks gzip-compressed but cannot be decompressed.") from exc
    if b"\x00" in raw:
        raise ValueError(f"{path} is a binary file, not a text orbit file.")
    return raw.decode("utf-8", errors="replace")


# =========================================================================== TLE
_TLE_PRN = re.compile(r"\(PRN\s*([A-Z]?)\s*(\d{1,3})\)")
_TLE_BDS = re.compile(r"\(C(\d{2})\)")


def _tle_checksum(line: str) -> int:
    return sum(int(c) if c.isdigit() else (1 if c == "-" else 0) for c in line[:68]) % 10


def _infer_tle_system(name: str) -> str | None:
    upper = name.upper()
    if upper.startswith("GPS") or "NAVSTAR" in upper:
        return "GPS"
    if upper.startswith("GSAT") or "GALILEO" in upper:
        return "GAL"
    if "BEIDOU" in upper or upper.startswith("COMPASS"):
        return "BDS"
    if "COSMOS" in upper or "GLONASS" in upper or upper.startswith("KOSMOS"):
        return "GLO"
    return None


def _tle_id(name: str, system: str) -> str:
    """RINEX-style id from a CelesTrak name, ``""`` when the name carries no PRN."""
    match = _TLE_PRN.search(name)
    if match and system in ("GPS", "GAL"):
        letter = match.group(1) or _SYSTEM_LETTER[system]
        return f"{letter}{int(match.group(2)):02d}"
    match = _TLE_BDS.search(name)
    if match and system == "BDS":
        return f"C{int(match.group(1)):02d}"
    return ""


def _parse_tle_text(
    text: str, where: str, system: str | None
) -> tuple[list[str], list[str], list[tuple[str, str]]]:
    """Names, systems and (line 1, line 2) pairs of a 3-line or bare 2-line TLE text."""
    if system is not None:
        system = str(system).strip().upper()
        if system not in SYSTEMS:
            raise ValueError(f"unknown system {system!r}; expected one of {SYSTEMS}.")
    lines = [(n + 1, ln.rstrip()) for n, ln in enumerate(text.splitlines())]
    lines = [(n, ln) for n, ln in lines if ln.strip()]
    names: list[str] = []
    systems: list[str] = []
    pairs: list[tuple[str, str]] = []
    k = 0
    while k < len(lines):
        name = None
        n, ln = lines[k]
        if not ln.startswith("1 "):
            name = ln.strip()
            if name.startswith("0 "):
                name = name[2:].strip()
            k += 1
        got = lines[k : k + 2]
        for j, tag in enumerate("12"):
            if j >= len(got):
                raise ValueError(f"{where}: line {n}: incomplete TLE (expected lines 1 and 2).")
            num, line = got[j]
            if not line.startswith(tag + " ") or len(line) < 69:
                raise ValueError(f"{where}: line {num}: not a TLE line {tag} ({line[:30]!r}).")
            if not line[68].isdigit() or _tle_checksum(line) != int(line[68]):
                raise ValueError(
                    f"{where}: line {num}: TLE checksum mismatch (computed "
                    f"{_tle_checksum(line)}, found {line[68]!r})."
                )
        (n1, l1), (n2, l2) = got
        if l1[2:7] != l2[2:7]:
            raise ValueError(f"{where}: line {n2}: catalog numbers of lines 1 and 2 differ.")
        if name is None:
            name = f"NORAD {l1[2:7].strip()}"
        sys_k = system or _infer_tle_system(name)
        if sys_k is None:
            raise ValueError(
                f"{where}: line {n1}: cannot infer the GNSS system of {name!r}; pass system=."
            )
        names.append(name)
        systems.append(sys_k)
        pairs.append((l1[:69], l2[:69]))
        k += 2
    if not pairs:
        raise ValueError(f"{where}: contains no two-line element sets.")
    return names, systems, pairs


#: Epochs farther than this from every TLE element epoch are refused [days]: SGP4 errors
#: grow by about 1-3 km per day, i.e. tens of km (0.1 deg of direction) after a month.
TLE_MAX_AGE_DAYS = 30


class _AtOneEpoch:
    """``at(epoch)`` for a constellation that propagates epochs in batches (``at_many``)."""

    def at(self, epoch_utc: datetime) -> SatelliteSet:
        """Satellites at one tz-aware UTC epoch (see :meth:`at_many`)."""
        return self.at_many([epoch_utc])[0]


class TleConstellation(_AtOneEpoch):
    """Satellites from two-line element sets, propagated with SGP4.

    SGP4 (``sgp4.api.SatrecArray``, WGS-72 constants as in the official code) gives TEME
    positions; they are rotated to the Earth-fixed frame by the IAU-82 GMST of
    UT1 = UTC + ``dut1_s`` (Vallado's ``teme2ecef`` [1]_). Polar motion is ignored (< 40 m at
    GPS altitude). TLE positions are good to about 1 km at the element epoch and degrade by
    about 1-3 km per day, so use epochs within a few days of :attr:`validity_utc`.

    Parameters
    ----------
    names : sequence of str, length M
        Satellite names.
    systems : sequence of str, length M
        System of each satellite.
    lines : sequence of (str, str), length M
        TLE line 1 and line 2 of each satellite.
    source : str
        Description of where the elements came from.
    dut1_s : float, optional
        UT1 - UTC [s] used for the Earth rotation angle (default 0; |DUT1| < 0.9 s).
    """

    def __init__(
        self,
        names: Sequence[str],
        systems: Sequence[str],
        lines: Sequence[tuple[str, str]],
        source: str,
        dut1_s: float = 0.0,
    ) -> None:
        if not (len(names) == len(systems) == len(lines)) or not lines:
            raise ValueError("names, systems and lines must be non-empty and of equal length.")
        if abs(float(dut1_s)) > 0.9:
            raise ValueError(f"dut1_s = {dut1_s} s is outside the IERS bound |UT1 - UTC| < 0.9 s.")
        self._names = tuple(names)
        self._systems = tuple(str(s).strip().upper() for s in systems)
        _normalise_systems(self._systems)
        self._lines = tuple((str(a), str(b)) for a, b in lines)
        self._satrecs = [Satrec.twoline2rv(a, b) for a, b in self._lines]
        self._array = SatrecArray(self._satrecs)
        self._ids = tuple(_tle_id(n, s) for n, s in zip(self._names, self._systems, strict=True))
        self._dut1_s = float(dut1_s)
        self.source = str(source)

    @classmethod
    def from_file(
        cls, path: str | Path, system: str | None = None, *, dut1_s: float = 0.0
    ) -> TleConstellation:
        """Read a CelesTrak 3-line (name + 2 lines) or bare 2-line TLE file.

        Parameters
        ----------
        path : str or Path
            Text file (gzip accepted).
        system : str, optional
            System of every satellite in the file. Default: inferred from each name
            (``GPS``/``NAVSTAR`` -> GPS, ``GSAT``/``GALILEO`` -> GAL, ``BEIDOU`` -> BDS,
            ``COSMOS``/``GLONASS`` -> GLO). Bare 2-line files carry no names, so they need it.
        dut1_s : float, optional
            UT1 - UTC [s] (default 0).

        Returns
        -------
        TleConstellation

        Raises
        ------
        ValueError
            On a malformed line or a bad checksum (naming the file and line), or when a
            system cannot be inferred.
        """
        path = Path(path)
        names, systems, pairs = _parse_tle_text(_read_text(path), str(path), system)
        return cls(
            names, systems, pairs, source=f"TLE {path.name} ({len(pairs)} sats)", dut1_s=dut1_s
        )

    @property
    def names(self) -> tuple[str, ...]:
        """Satellite names, length M."""
        return self._names

    @property
    def systems(self) -> tuple[str, ...]:
        """System of each satellite, length M."""
        return self._systems

    @property
    def ids(self) -> tuple[str, ...]:
        """RINEX-style ids parsed from the names (``""`` where the name has no PRN)."""
        return self._ids

    @property
    def lines(self) -> tuple[tuple[str, str], ...]:
        """TLE (line 1, line 2) of each satellite."""
        return self._lines

    @property
    def dut1_s(self) -> float:
        """UT1 - UTC used for the Earth rotation angle [s]."""
        return self._dut1_s

    @property
    def epochs_utc(self) -> tuple[datetime, ...]:
        """Element epoch of each satellite (UTC)."""
        out = []
        for sat in self._satrecs:
            year = 2000 + sat.epochyr if sat.epochyr < 57 else 1900 + sat.epochyr
            out.append(datetime(year, 1, 1, tzinfo=UTC) + timedelta(days=sat.epochdays - 1.0))
        return tuple(out)

    @property
    def validity_utc(self) -> tuple[datetime, datetime]:
        """Oldest and newest element epoch (UTC)."""
        epochs = self.epochs_utc
        return min(epochs), max(epochs)

    def select(self, systems: Iterable[str]) -> TleConstellation:
        """The satellites of some systems only (may raise if none is left)."""
        wanted = _normalise_systems(systems)
        keep = [k for k, s in enumerate(self._systems) if s in wanted]
        if not keep:
            raise ValueError(f"{self.source} has no satellites of systems {sorted(wanted)}.")
        return TleConstellation(
            [self._names[k] for k in keep],
            [self._systems[k] for k in keep],
            [self._lines[k] for k in keep],
            source=self.source,
            dut1_s=self._dut1_s,
        )

    def at_many(self, epochs_utc: Sequence[datetime]) -> list[SatelliteSet]:
        """Satellites at T epochs, one vectorised SGP4 call over satellites x times.

        Parameters
        ----------
        epochs_utc : sequence of datetime, length T
            Tz-aware epochs.

        Returns
        -------
        list of SatelliteSet, length T
        """
        epochs = [_as_utc(t) for t in epochs_utc]
        if not epochs:
            return []
        first, last = self.validity_utc
        reach = timedelta(days=TLE_MAX_AGE_DAYS)
        for t in epochs:
            if not first - reach <= t <= last + reach:
                raise ValueError(
                    f"epoch {t.isoformat()} is more than {TLE_MAX_AGE_DAYS} days from the "
                    f"element epochs of {self.source} ({first:%Y-%m-%d} to {last:%Y-%m-%d}); "
                    "TLE positions degrade by kilometres per day, so use elements near the epoch."
                )
        jd = np.empty(len(epochs))
        fr = np.empty(len(epochs))
        for k, t in enumerate(epochs):
            jd[k], fr[k] = jday(
                t.year, t.month, t.day, t.hour, t.minute, t.second + t.microsecond * 1e-6
            )
        err, r_km, _ = self._array.sgp4(jd, fr)  # (M, T), (M, T, 3) TEME [km]
        if np.any(err):
            m, k = np.argwhere(err)[0]
            raise ValueError(
                f"SGP4 failed for {self._names[m]} at {epochs[k].isoformat()}: "
                f"{SGP4_ERRORS[int(err[m, k])]}."
            )
        theta = _gmst82_rad(jd, fr + self._dut1_s / 86400.0)  # (T,)
        cos_t, sin_t = np.cos(theta), np.sin(theta)
        x, y, z = r_km[..., 0] * 1e3, r_km[..., 1] * 1e3, r_km[..., 2] * 1e3
        ecef = np.stack([cos_t * x + sin_t * y, -sin_t * x + cos_t * y, z], axis=-1)
        return [
            SatelliteSet(self._names, self._systems, ecef[:, k], t, self.source, self._ids)
            for k, t in enumerate(epochs)
        ]


def default_constellation() -> TleConstellation:
    """The shipped GPS TLE snapshot (CelesTrak ``gps-ops``, element epochs 2026-03-03..09).

    Returns
    -------
    TleConstellation
        32 GPS satellites; use with :data:`DEFAULT_EPOCH_UTC`. See
        ``hapsplan/data/orbits/ATTRIBUTION.md`` for provenance.
    """
    resource = resources.files("hapsplan").joinpath(_DEFAULT_TLE_RESOURCE)
    text = resource.read_text(encoding="ascii")
    name = _DEFAULT_TLE_RESOURCE.rsplit("/", 1)[-1]
    names, systems, pairs = _parse_tle_text(text, name, None)
    return TleConstellation(
        names, systems, pairs, source=f"TLE {name} (CelesTrak GP, shipped; {len(pairs)} sats)"
    )


# =========================================================================== YUMA almanac
_YUMA_KEYS = {
    "id": "prn",
    "health": "health",
    "eccentricity": "e",
    "time of applicability": "toa_s",
    "orbital inclination": "i_rad",
    "rate of right ascen": "omega_dot_rad_s",
    "sqrt(a)": "sqrt_a",
    "right ascen at week": "omega0_rad",
    "argument of perigee": "arg_perigee_rad",
    "mean anom": "m0_rad",
    "af0": "af0_s",
    "af1": "af1_s_s",
    "week": "week",
}
_YUMA_REQUIRED = tuple(f for f in _YUMA_KEYS.values() if f not in ("af0_s", "af1_s_s"))


def _full_gps_week(
    week: int, week_rollover: int | None, reference_utc: datetime | None
) -> tuple[int, str]:
    """Full GPS week of a (possibly 10-bit) almanac week, and how it was decided."""
    if week >= 1024:
        return week, "full week in file"
    if week_rollover is not None:
        if int(week_rollover) < 0:
            raise ValueError(f"week_rollover must be >= 0, got {week_rollover}.")
        return week + 1024 * int(week_rollover), f"week_rollover={int(week_rollover)}"
    ref = _as_utc(reference_utc) if reference_utc is not None else datetime.now(UTC)
    ref_week = (ref - _GPS_EPOCH).total_seconds() / WEEK_S
    k = max(0, round((ref_week - week) / 1024.0))
    return week + 1024 * k, f"rollover {k} inferred from {ref.date().isoformat()}"


class AlmanacConstellation(_AtOneEpoch):
    """GPS satellites from an almanac, propagated with IS-GPS-200 Table 20-IV (no harmonics).

    Almanac orbits are good to a few km near the time of applicability and degrade slowly
    (tens of km after weeks). Only healthy satellites (health 0) are used unless
    ``include_unhealthy``; the excluded PRNs are in :attr:`unhealthy_prns`.

    Parameters
    ----------
    prns : sequence of int, length M
        PRN numbers.
    full_week : sequence of int, length M
        Full (rollover-resolved) GPS week of the time of applicability.
    toa_s : (M,) float
        Time of applicability, seconds of that week [s].
    e : (M,) float
        Eccentricity [-].
    i_rad : (M,) float
        Inclination [rad] (YUMA gives the full inclination, not the offset from 0.3 pi).
    omega_dot_rad_s : (M,) float
        Rate of right ascension [rad/s].
    sqrt_a : (M,) float
        Square root of the semi-major axis [m^0.5].
    omega0_rad : (M,) float
        Longitude of the ascending node at the start of the week [rad].
    arg_perigee_rad : (M,) float
        Argument of perigee [rad].
    m0_rad : (M,) float
        Mean anomaly at toa [rad].
    source : str
        Description of the origin.
    unhealthy_prns : sequence of int, optional
        PRNs left out as unhealthy (for the report only).
    """

    def __init__(
        self,
        prns: Sequence[int],
        full_week: Sequence[int],
        toa_s: ArrayLike,
        e: ArrayLike,
        i_rad: ArrayLike,
        omega_dot_rad_s: ArrayLike,
        sqrt_a: ArrayLike,
        omega0_rad: ArrayLike,
        arg_perigee_rad: ArrayLike,
        m0_rad: ArrayLike,
        source: str,
        unhealthy_prns: Sequence[int] = (),
    ) -> None:
        self._prns = tuple(int(p) for p in prns)
        m = len(self._prns)
        if m == 0:
            raise ValueError("an almanac needs at least one satellite.")
        self._week = np.asarray(full_week, dtype=int).reshape(m)
        fields = {}
        for key, value in (
            ("toa_s", toa_s),
            ("e", e),
            ("i_rad", i_rad),
            ("omega_dot_rad_s", omega_dot_rad_s),
            ("sqrt_a", sqrt_a),
            ("omega0_rad", omega0_rad),
            ("arg_perigee_rad", arg_perigee_rad),
            ("m0_rad", m0_rad),
        ):
            arr = np.asarray(value, dtype=float).reshape(m)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"almanac field {key} has non-finite values.")
            fields[key] = arr
        if np.any((fields["e"] < 0) | (fields["e"] > _MAX_ECCENTRICITY)):
            raise ValueError(f"almanac eccentricities must lie in [0, {_MAX_ECCENTRICITY}].")
        if np.any(fields["sqrt_a"] <= 0):
            raise ValueError("almanac sqrt(A) must be positive.")
        self._el = fields
        self._toa_gpst_s = self._week * WEEK_S + fields["toa_s"]
        self._unhealthy = tuple(int(p) for p in unhealthy_prns)
        self.source = str(source)

    @classmethod
    def from_yuma(
        cls,
        path: str | Path,
        week_rollover: int | None = None,
        *,
        reference_utc: datetime | None = None,
        include_unhealthy: bool = False,
    ) -> AlmanacConstellation:
        """Read a YUMA almanac (USCG NAVCEN format).

        YUMA week numbers are 10-bit (mod 1024): week 149 is GPS week 149, 1173 or 2197.

        Parameters
        ----------
        path : str or Path
            YUMA text file.
        week_rollover : int, optional
            Number of 1024-week rollovers to add (0: 1980-1999, 1: 1999-2019, 2: 2019-2038);
            ``week 149`` with ``week_rollover=2`` is week 2197 (2022-02). Default: inferred as
            the rollover that puts the almanac closest to ``reference_utc``.
        reference_utc : datetime, optional
            Epoch used to infer the rollover (default: the current time, which is right for
            almanacs less than about 9.8 years old).
        include_unhealthy : bool, optional
            Keep satellites whose health word is not 0 (default False).

        Returns
        -------
        AlmanacConstellation
        """
        path = Path(path)
        records: list[dict[str, float]] = []
        current: dict[str, float] | None = None
        for n, line in enumerate(_read_text(path).splitlines(), start=1):
            text = line.strip()
            if not text:
                continue
            if text.startswith("*"):
                current = {"_line": float(n)}
                records.append(current)
                continue
            if ":" not in text or current is None:
                raise ValueError(f"{path}: line {n}: not a YUMA almanac line ({text[:40]!r}).")
            key, value = (part.strip() for part in text.split(":", 1))
            field = next((f for k, f in _YUMA_KEYS.items() if key.lower().startswith(k)), None)
            if field is None:
                raise ValueError(f"{path}: line {n}: unknown YUMA field {key!r}.")
            try:
                current[field] = float(value)
            except ValueError as exc:
                raise ValueError(f"{path}: line {n}: cannot read {value!r} as a number.") from exc
        if not records:
            raise ValueError(f"{path} contains no YUMA almanac records.")
        for rec in records:
            missing = [f for f in _YUMA_REQUIRED if f not in rec]
            if missing:
                raise ValueError(
                    f"{path}: line {int(rec['_line'])}: almanac record lacks {', '.join(missing)}."
                )
        healthy = [r for r in records if include_unhealthy or r["health"] == 0]
        unhealthy = [int(r["prn"]) for r in records if r["health"] != 0]
        if not healthy:
            raise ValueError(f"{path} has no healthy satellites.")
        weeks, how = [], ""
        for r in healthy:
            week, how = _full_gps_week(int(r["week"]), week_rollover, reference_utc)
            weeks.append(week)
        dropped = (
            ""
            if include_unhealthy or not unhealthy
            else (f"; unhealthy PRNs left out: {', '.join(f'{p:02d}' for p in unhealthy)}")
        )
        source = (
            f"YUMA almanac {path.name} (GPS week {weeks[0]}, toa {healthy[0]['toa_s']:.0f} s, "
            f"{how}; {len(healthy)} sats{dropped})"
        )
        return cls(
            prns=[int(r["prn"]) for r in healthy],
            full_week=weeks,
            toa_s=[r["toa_s"] for r in healthy],
            e=[r["e"] for r in healthy],
            i_rad=[r["i_rad"] for r in healthy],
            omega_dot_rad_s=[r["omega_dot_rad_s"] for r in healthy],
            sqrt_a=[r["sqrt_a"] for r in healthy],
            omega0_rad=[r["omega0_rad"] for r in healthy],
            arg_perigee_rad=[r["arg_perigee_rad"] for r in healthy],
            m0_rad=[r["m0_rad"] for r in healthy],
            source=source,
            unhealthy_prns=[] if include_unhealthy else unhealthy,
        )

    @property
    def prns(self) -> tuple[int, ...]:
        """PRN of each satellite, length M."""
        return self._prns

    @property
    def unhealthy_prns(self) -> tuple[int, ...]:
        """PRNs left out because their health word was not 0."""
        return self._unhealthy

    @property
    def full_weeks(self) -> tuple[int, ...]:
        """Full GPS week of each satellite's time of applicability."""
        return tuple(int(w) for w in self._week)

    @property
    def toa_utc(self) -> datetime:
        """Time of applicability of the first satellite, as UTC."""
        return _utc_from_gpst(float(self._toa_gpst_s[0]))

    def select(self, systems: Iterable[str]) -> AlmanacConstellation:
        """Keep the satellites of ``systems`` (an almanac is GPS only; raises if none left)."""
        if "GPS" not in _normalise_systems(systems):
            raise ValueError(f"{self.source} is a GPS almanac and has no other systems.")
        return self

    def _ecef(self, gpst_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """(T, M, 3) ECEF [m] at GPS times ``gpst_s`` (T,)."""
        el = self._el
        tk = gpst_s[:, None] - self._toa_gpst_s[None, :]
        a_m = el["sqrt_a"] ** 2
        n0 = np.sqrt(GPS_MU_M3_S2 / a_m**3)
        ecc_anom = _solve_kepler(el["m0_rad"] + n0 * tk, el["e"])
        e = el["e"]
        nu = np.arctan2(np.sqrt(1.0 - e**2) * np.sin(ecc_anom), np.cos(ecc_anom) - e)
        u = nu + el["arg_perigee_rad"]
        r = a_m * (1.0 - e * np.cos(ecc_anom))
        node = (
            el["omega0_rad"]
            + (el["omega_dot_rad_s"] - OMEGA_EARTH_RAD_S) * tk
            - OMEGA_EARTH_RAD_S * el["toa_s"]
        )
        return _plane_to_ecef(r, u, np.broadcast_to(el["i_rad"], tk.shape), node)

    def at_many(self, epochs_utc: Sequence[datetime]) -> list[SatelliteSet]:
        """Healthy almanac satellites at T epochs, vectorised over epochs x satellites.

        Parameters
        ----------
        epochs_utc : sequence of datetime, length T
            Tz-aware epochs (converted to GPS time with :func:`leap_seconds`).

        Returns
        -------
        list of SatelliteSet, length T
        """
        epochs = [_as_utc(t) for t in epochs_utc]
        if not epochs:
            return []
        ecef = self._ecef(_gpst_s(epochs))
        names = tuple(f"GPS PRN {p:02d}" for p in self._prns)
        ids = tuple(f"G{p:02d}" for p in self._prns)
        systems = ("GPS",) * len(names)
        return [
            SatelliteSet(names, systems, ecef[k], t, self.source, ids) for k, t in enumerate(epochs)
        ]


# =========================================================================== RINEX nav
# Index of each Kepler field in the flattened record values (clock line first with 3 values,
# then 4 per broadcast-orbit line): RINEX 2.11 Table A4, RINEX 3.03 Tables A6 (GPS),
# A8 (Galileo) and A14 (BeiDou) share this layout.
# fmt: off
_KEPLER_INDEX = {
    "crs_m": 4, "delta_n_rad_s": 5, "m0_rad": 6, "cuc_rad": 7, "e": 8, "cus_rad": 9,
    "sqrt_a": 10, "toe_sow_s": 11, "cic_rad": 12, "omega0_rad": 13, "cis_rad": 14,
    "i0_rad": 15, "crc_m": 16, "arg_perigee_rad": 17, "omega_dot_rad_s": 18, "idot_rad_s": 19,
}
# fmt: on
_KEPLER_FIELDS = tuple(_KEPLER_INDEX)
_KEPLER_WEEK, _KEPLER_HEALTH = 21, 24
_GLO_POS, _GLO_VEL, _GLO_ACC, _GLO_HEALTH = (3, 7, 11), (4, 8, 12), (5, 9, 13), 6


def _rinex_float(text: str, where: str, line_no: int) -> float:
    s = text.strip()
    if not s:
        return math.nan
    try:
        return float(s.replace("D", "E").replace("d", "e"))
    except ValueError as exc:
        raise ValueError(f"{where}: line {line_no}: cannot read {s!r} as a number.") from exc


@dataclass(frozen=True)
class _Records:
    """Broadcast records of one propagation kind, as arrays over records (K,)."""

    sat_ids: tuple[str, ...]
    systems: tuple[str, ...]
    ref_gpst_s: NDArray[np.float64]  # toe (Kepler) or toc (GLONASS), GPST seconds
    values: dict[str, NDArray[np.float64]]

    def subset(self, keep: Sequence[int]) -> _Records:
        idx = np.asarray(keep, dtype=int)
        return _Records(
            tuple(self.sat_ids[k] for k in idx),
            tuple(self.systems[k] for k in idx),
            self.ref_gpst_s[idx],
            {k: v[idx] for k, v in self.values.items()},
        )


@dataclass(frozen=True)
class _RecordTable:
    """Records grouped by satellite: indices and reference times padded to (M, W)."""

    sats: tuple[str, ...]
    index: NDArray[np.int64]
    ref_gpst_s: NDArray[np.float64]
    limit_s: NDArray[np.float64]

    @classmethod
    def build(cls, records: _Records, max_age_s: Mapping[str, float]) -> _RecordTable:
        sats = tuple(sorted(set(records.sat_ids)))
        by_sat: dict[str, list[int]] = {s: [] for s in sats}
        for k, s in enumerate(records.sat_ids):
            by_sat[s].append(k)
        width = max((len(v) for v in by_sat.values()), default=0)
        index = np.zeros((len(sats), width), dtype=int)
        ref = np.full((len(sats), width), np.inf)
        limit = np.empty(len(sats))
        for m, s in enumerate(sats):
            ks = by_sat[s]
            index[m, : len(ks)] = ks
            ref[m, : len(ks)] = records.ref_gpst_s[ks]
            limit[m] = max_age_s[records.systems[ks[0]]]
        return cls(sats, index, ref, limit)

    def nearest(self, gpst_s: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """Record nearest in time per epoch and satellite (T, M), and whether it is in age."""
        age = np.abs(gpst_s[:, None, None] - self.ref_gpst_s[None, :, :])  # (T, M, W)
        best = np.argmin(age, axis=2)  # first of equals: deterministic
        rec = self.index[np.arange(len(self.sats))[None, :], best]
        best_age = np.take_along_axis(age, best[..., None], 2)[..., 0]
        return rec, best_age <= self.limit_s[None, :]


def _broadcast_ecef(v: Mapping[str, NDArray], tk_s: NDArray, geo: NDArray) -> NDArray:
    """Full broadcast-ephemeris model (IS-GPS-200 Table 20-IV; BDS GEO per [4]_), (..., 3) [m].

    ``v`` holds per-element Kepler fields plus ``mu`` and ``omega_e``; ``geo`` flags BeiDou GEO.
    """
    a_m = v["sqrt_a"] ** 2
    n = np.sqrt(v["mu"] / a_m**3) + v["delta_n_rad_s"]
    e = v["e"]
    ecc_anom = _solve_kepler(v["m0_rad"] + n * tk_s, e)
    nu = np.arctan2(np.sqrt(1.0 - e**2) * np.sin(ecc_anom), np.cos(ecc_anom) - e)
    phi = nu + v["arg_perigee_rad"]
    sin2, cos2 = np.sin(2.0 * phi), np.cos(2.0 * phi)
    u = phi + v["cus_rad"] * sin2 + v["cuc_rad"] * cos2
    r = a_m * (1.0 - e * np.cos(ecc_anom)) + v["crs_m"] * sin2 + v["crc_m"] * cos2
    inc = v["i0_rad"] + v["cis_rad"] * sin2 + v["cic_rad"] * cos2 + v["idot_rad_s"] * tk_s
    we = v["omega_e"]
    node_meo = v["omega0_rad"] + (v["omega_dot_rad_s"] - we) * tk_s - we * v["toe_sow_s"]
    node_geo = v["omega0_rad"] + v["omega_dot_rad_s"] * tk_s - we * v["toe_sow_s"]
    pos = _plane_to_ecef(r, u, inc, np.where(geo, node_geo, node_meo))
    # BeiDou GEO: elements refer to a frame tilted by -5 deg about x and frozen at toe;
    # rotate R_Z(omega_e tk) R_X(-5 deg).
    c5, s5 = math.cos(_BDS_GEO_TILT_RAD), math.sin(_BDS_GEO_TILT_RAD)
    x1 = pos[..., 0]
    y1 = c5 * pos[..., 1] + s5 * pos[..., 2]
    z1 = -s5 * pos[..., 1] + c5 * pos[..., 2]
    ct, st = np.cos(we * tk_s), np.sin(we * tk_s)
    rotated = np.stack([ct * x1 + st * y1, -st * x1 + ct * y1, z1], axis=-1)
    return np.where(geo[..., None], rotated, pos)


def _glonass_accel(pos: NDArray, vel: NDArray, acc_ls: NDArray) -> NDArray:
    """PZ-90 acceleration in the rotating Earth-fixed frame (GLONASS ICD A.3.1.2) [m/s^2]."""
    x, y, z = pos[..., 0], pos[..., 1], pos[..., 2]
    r2 = x * x + y * y + z * z
    r = np.sqrt(r2)
    mu_r3 = GLO_MU_M3_S2 / (r2 * r)
    j2 = 1.5 * GLO_J2 * GLO_MU_M3_S2 * GLO_A_M**2 / (r2 * r2 * r)  # 3/2 J2 mu a^2 / r^5
    five_z2 = 5.0 * z * z / r2
    w = GLO_OMEGA_EARTH_RAD_S
    ax = -mu_r3 * x - j2 * x * (1.0 - five_z2) + w * w * x + 2.0 * w * vel[..., 1]
    ay = -mu_r3 * y - j2 * y * (1.0 - five_z2) + w * w * y - 2.0 * w * vel[..., 0]
    az = -mu_r3 * z - j2 * z * (3.0 - five_z2)
    return np.stack([ax, ay, az], axis=-1) + acc_ls


def _glonass_propagate(pos: NDArray, vel: NDArray, acc_ls: NDArray, dt_s: NDArray) -> NDArray:
    """RK4 integration of the PZ-90 equations by ``dt_s`` (...,), elementwise steps <= 60 s.

    Each element takes ``ceil(|dt| / 60 s)`` equal steps, so the result does not depend on
    the other elements in the batch. Returns positions (..., 3) [m].
    """
    steps = np.maximum(np.ceil(np.abs(dt_s) / _GLONASS_STEP_S), 1.0)
    h = (dt_s / steps)[..., None]
    for k in range(int(steps.max()) if steps.size else 0):
        active = (k < steps)[..., None]
        k1v = _glonass_accel(pos, vel, acc_ls)
        k1p = vel
        k2v = _glonass_accel(pos + 0.5 * h * k1p, vel + 0.5 * h * k1v, acc_ls)
        k2p = vel + 0.5 * h * k1v
        k3v = _glonass_accel(pos + 0.5 * h * k2p, vel + 0.5 * h * k2v, acc_ls)
        k3p = vel + 0.5 * h * k2v
        k4v = _glonass_accel(pos + h * k3p, vel + h * k3v, acc_ls)
        k4p = vel + h * k3v
        new_pos = pos + h / 6.0 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p)
        new_vel = vel + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        pos = np.where(active, new_pos, pos)
        vel = np.where(active, new_vel, vel)
    return pos


def _parse_rinex_nav(text: str, where: str) -> tuple[float, _Records, _Records, dict[str, int]]:
    """Parse a RINEX 2 GPS or RINEX 3 mixed navigation file."""
    lines = text.splitlines()
    if not lines or "RINEX VERSION / TYPE" not in lines[0]:
        raise ValueError(f"{where} is not a RINEX file (no 'RINEX VERSION / TYPE' first line).")
    try:
        version = float(lines[0][:9])
    except ValueError as exc:
        raise ValueError(f"{where}: line 1: cannot read the RINEX version.") from exc
    file_type = lines[0][20:21].upper()
    if version >= 4.0:
        raise ValueError(f"{where}: RINEX {version} navigation files are not supported.")
    if file_type != "N":
        raise ValueError(
            f"{where}: RINEX file type {file_type!r} is not supported (only 'N' navigation: "
            "RINEX 2 GPS or RINEX 3 mixed)."
        )
    v3 = version >= 3.0
    end = next((k for k, ln in enumerate(lines) if "END OF HEADER" in ln[60:]), None)
    if end is None:
        raise ValueError(f"{where}: no 'END OF HEADER' line.")
    start_re = re.compile(r"^[A-Z][ 0-9]\d " if v3 else r"^[ \d]\d ")
    cont_prefix = " " * (4 if v3 else 3)
    first_col = 23 if v3 else 22
    cont_col = 4 if v3 else 3

    blocks: list[tuple[int, list[str]]] = []
    for n, line in enumerate(lines[end + 1 :], start=end + 2):
        if not line.strip():
            continue
        if start_re.match(line):
            blocks.append((n, [line]))
        elif line.startswith(cont_prefix) and blocks:
            blocks[-1][1].append(line)
        else:
            raise ValueError(f"{where}: line {n}: not a navigation record line ({line[:30]!r}).")
    if not blocks:
        raise ValueError(f"{where}: contains no navigation records.")

    skipped: dict[str, int] = {}
    kep: dict[str, list] = {"id": [], "sys": [], "ref": [], "vals": []}
    glo: dict[str, list] = {"id": [], "sys": [], "ref": [], "vals": []}
    for n, block in blocks:
        head = block[0]
        if v3:
            letter, prn_text, date_text = head[0], head[1:3], head[3:first_col]
        else:
            letter, prn_text, date_text = "G", head[0:2], head[2:first_col]
        if letter in _RINEX_UNSUPPORTED:
            key = f"{_RINEX_UNSUPPORTED[letter]} records"
            skipped[key] = skipped.get(key, 0) + 1
            continue
        if letter not in _RINEX_SYSTEMS:
            raise ValueError(f"{where}: line {n}: unknown satellite system {letter!r}.")
        system = _RINEX_SYSTEMS[letter]
        try:
            prn = int(prn_text)
            parts = date_text.split()
            year, month, day, hour, minute = (int(float(p)) for p in parts[:5])
            second = float(parts[5])
        except (ValueError, IndexError) as exc:
            raise ValueError(f"{where}: line {n}: cannot read the record epoch.") from exc
        if year < 100:
            year += 2000 if year < 80 else 1900
        sat_id = f"{letter}{prn:02d}"
        values = [
            _rinex_float(head[c : c + 19], where, n) for c in range(first_col, first_col + 57, 19)
        ]
        for j, line in enumerate(block[1:], start=1):
            values += [
                _rinex_float(line[c : c + 19], where, n + j)
                for c in range(cont_col, cont_col + 76, 19)
            ]
        try:
            toc_s = _calendar_s(year, month, day, hour, minute, second)
        except ValueError as exc:
            raise ValueError(f"{where}: line {n}: invalid record epoch.") from exc
        if system == "GLO":
            if len(block) < 4:
                raise ValueError(f"{where}: line {n}: GLONASS record has under 4 lines.")
            state = [values[i] for i in (*_GLO_POS, *_GLO_VEL, *_GLO_ACC)]
            if not all(math.isfinite(x) for x in state):
                raise ValueError(f"{where}: line {n}: GLONASS record lacks its state vector.")
            if values[_GLO_HEALTH] != 0:
                skipped["unhealthy records"] = skipped.get("unhealthy records", 0) + 1
                continue
            # GLONASS epochs are UTC: convert to GPS time.
            utc = datetime(year, month, day, hour, minute, tzinfo=UTC) + timedelta(seconds=second)
            glo["id"].append(sat_id)
            glo["sys"].append(system)
            glo["ref"].append(toc_s + leap_seconds(utc))
            glo["vals"].append(state)
            continue
        if len(block) < 7:
            raise ValueError(f"{where}: line {n}: {system} record has under 7 lines.")
        fields = [values[_KEPLER_INDEX[f]] for f in _KEPLER_FIELDS]
        week = values[_KEPLER_WEEK]
        if not all(math.isfinite(x) for x in (*fields, week)):
            raise ValueError(f"{where}: line {n}: {system} record lacks orbit parameters.")
        ecc, sqrt_a = values[_KEPLER_INDEX["e"]], values[_KEPLER_INDEX["sqrt_a"]]
        if not 0.0 <= ecc <= _MAX_ECCENTRICITY or sqrt_a <= 0.0:
            raise ValueError(f"{where}: line {n}: implausible eccentricity or sqrt(A).")
        if values[_KEPLER_HEALTH] != 0:
            skipped["unhealthy records"] = skipped.get("unhealthy records", 0) + 1
            continue
        toe_sow = values[_KEPLER_INDEX["toe_sow_s"]]
        if system == "BDS":
            # BDT week/seconds -> GPS seconds: BDT week 0 = GPS week 1356, GPST = BDT + 14 s.
            toe_gpst = (week + BDT_WEEK0_IN_GPS_WEEKS) * WEEK_S + toe_sow + GPST_MINUS_BDT_S
            toc_gpst = toc_s + GPST_MINUS_BDT_S
        else:
            toe_gpst = week * WEEK_S + toe_sow  # GPS week; the RINEX GAL week equals it
            toc_gpst = toc_s
        # Guard against week numbers that belong to toc rather than toe at week ends.
        toe_gpst += WEEK_S * round((toc_gpst - toe_gpst) / WEEK_S)
        kep["id"].append(sat_id)
        kep["sys"].append(system)
        kep["ref"].append(toe_gpst)
        kep["vals"].append(fields + [float(system == "BDS" and (prn <= 5 or prn >= 59))])

    kep_vals = np.array(kep["vals"], dtype=float).reshape(-1, len(_KEPLER_FIELDS) + 1)
    kep_dict = {f: kep_vals[:, j].copy() for j, f in enumerate(_KEPLER_FIELDS)}
    kep_dict["geo"] = kep_vals[:, -1].copy()
    mu = {"GPS": GPS_MU_M3_S2, "GAL": GAL_MU_M3_S2, "BDS": BDS_MU_M3_S2}
    we = {"GPS": OMEGA_EARTH_RAD_S, "GAL": GAL_OMEGA_EARTH_RAD_S, "BDS": BDS_OMEGA_EARTH_RAD_S}
    kep_dict["mu"] = np.array([mu[s] for s in kep["sys"]], dtype=float)
    kep_dict["omega_e"] = np.array([we[s] for s in kep["sys"]], dtype=float)
    glo_vals = np.array(glo["vals"], dtype=float).reshape(-1, 9) * 1e3  # km -> m
    glo_dict = {"pos": glo_vals[:, 0:3], "vel": glo_vals[:, 3:6], "acc": glo_vals[:, 6:9]}
    kepler = _Records(tuple(kep["id"]), tuple(kep["sys"]), np.array(kep["ref"], float), kep_dict)
    glonass = _Records(tuple(glo["id"]), tuple(glo["sys"]), np.array(glo["ref"], float), glo_dict)
    if not kepler.sat_ids and not glonass.sat_ids:
        raise ValueError(f"{where}: no usable (healthy GPS/GAL/BDS/GLO) navigation records.")
    return version, kepler, glonass, skipped


class RinexNavConstellation(_AtOneEpoch):
    """Satellites from RINEX broadcast ephemerides (RINEX 2 GPS ``.n``, RINEX 3 mixed).

    For each satellite and epoch the record whose reference time (toe; toc for GLONASS) is
    nearest is used, if within ``max_age_s`` of the epoch (RTKLIB's limits by default: GPS
    2 h, Galileo 4 h, BeiDou 6 h, GLONASS 30 min); satellites without such a record are absent
    from that epoch's set. GPS, Galileo and BeiDou use the full IS-GPS-200 model (Delta n,
    IDOT, Omega dot, Cuc/Cus/Crc/Crs/Cic/Cis), BeiDou GEO (C01-C05, C59-C63) the BDS ICD GEO
    rotation; GLONASS integrates the PZ-90 equations with RK4. Unhealthy records (health not 0)
    and QZSS/SBAS/NavIC records are skipped and counted in :attr:`skipped`.

    Use :meth:`from_file`; the constructor is internal.
    """

    def __init__(
        self,
        kepler: _Records,
        glonass: _Records,
        source: str,
        skipped: Mapping[str, int],
        max_age_s: Mapping[str, float] | float | None = None,
    ) -> None:
        self._kepler = kepler
        self._glonass = glonass
        self._skipped = dict(skipped)
        if max_age_s is None:
            ages = dict(_MAX_AGE_S)
        elif isinstance(max_age_s, Mapping):
            ages = {**_MAX_AGE_S, **{str(k).upper(): float(v) for k, v in max_age_s.items()}}
        else:
            ages = dict.fromkeys(SYSTEMS, float(max_age_s))
        if any(not a > 0 for a in ages.values()):
            raise ValueError("max_age_s must be positive.")
        self._max_age_s = ages
        self._kepler_table = _RecordTable.build(kepler, ages)
        self._glonass_table = _RecordTable.build(glonass, ages)
        self.source = str(source)

    @classmethod
    def from_file(
        cls, path: str | Path, *, max_age_s: Mapping[str, float] | float | None = None
    ) -> RinexNavConstellation:
        """Read a RINEX 2 GPS or RINEX 3 mixed navigation file (``.gz`` accepted).

        Parameters
        ----------
        path : str or Path
            Navigation file.
        max_age_s : float or mapping of system -> float, optional
            Largest |epoch - toe| [s] for which a record is used (default per system, see
            the class docstring).

        Returns
        -------
        RinexNavConstellation
        """
        path = Path(path)
        version, kepler, glonass, skipped = _parse_rinex_nav(_read_text(path), str(path))
        counts = {}
        for s in (*kepler.systems, *glonass.systems):
            counts[s] = counts.get(s, 0) + 1
        used = ", ".join(f"{counts[s]} {s}" for s in SYSTEMS if s in counts)
        skip = "; skipped " + ", ".join(f"{v} {k}" for k, v in skipped.items()) if skipped else ""
        source = f"RINEX {version:g} nav {path.name} ({used} records{skip})"
        return cls(kepler, glonass, source, skipped, max_age_s)

    @property
    def skipped(self) -> dict[str, int]:
        """Counts of records left out, by reason (e.g. ``"unhealthy records"``)."""
        return dict(self._skipped)

    @property
    def satellite_ids(self) -> tuple[str, ...]:
        """Sorted ids of the satellites with at least one usable record."""
        return tuple(sorted(set(self._kepler.sat_ids) | set(self._glonass.sat_ids)))

    @property
    def validity_utc(self) -> tuple[datetime, datetime]:
        """Earliest and latest record reference time (toe / GLONASS toc), as UTC."""
        ref = np.concatenate([self._kepler.ref_gpst_s, self._glonass.ref_gpst_s])
        return _utc_from_gpst(float(ref.min())), _utc_from_gpst(float(ref.max()))

    def select(self, systems: Iterable[str]) -> RinexNavConstellation:
        """The records of some systems only (raises if none is left)."""
        wanted = _normalise_systems(systems)
        kep = self._kepler.subset([k for k, s in enumerate(self._kepler.systems) if s in wanted])
        glo = self._glonass.subset([k for k, s in enumerate(self._glonass.systems) if s in wanted])
        if not kep.sat_ids and not glo.sat_ids:
            raise ValueError(f"{self.source} has no records of systems {sorted(wanted)}.")
        return RinexNavConstellation(kep, glo, self.source, self._skipped, self._max_age_s)

    def at_many(self, epochs_utc: Sequence[datetime]) -> list[SatelliteSet]:
        """Satellites at T epochs, vectorised over epochs x satellites.

        Parameters
        ----------
        epochs_utc : sequence of datetime, length T
            Tz-aware epochs.

        Returns
        -------
        list of SatelliteSet, length T
            Per epoch, the satellites with a record within ``max_age_s``, sorted by id.

        Raises
        ------
        ValueError
            If an epoch is farther than ``max_age_s`` from every record of the file.
        """
        epochs = [_as_utc(t) for t in epochs_utc]
        if not epochs:
            return []
        gpst = _gpst_s(epochs)
        parts: list[tuple[tuple[str, ...], NDArray, NDArray]] = []
        if self._kepler.sat_ids:
            sats = self._kepler_table.sats
            rec, ok = self._kepler_table.nearest(gpst)
            v = {k: arr[rec] for k, arr in self._kepler.values.items()}  # (T, M) each
            tk = gpst[:, None] - self._kepler.ref_gpst_s[rec]
            parts.append((sats, _broadcast_ecef(v, tk, v["geo"] > 0.5), ok))
        if self._glonass.sat_ids:
            sats = self._glonass_table.sats
            rec, ok = self._glonass_table.nearest(gpst)
            g = self._glonass.values
            # Records out of age are masked out below; do not integrate them.
            dt = np.where(ok, gpst[:, None] - self._glonass.ref_gpst_s[rec], 0.0)
            pos = _glonass_propagate(g["pos"][rec], g["vel"][rec], g["acc"][rec], dt)
            parts.append((sats, pos, ok))
        sat_ids = tuple(s for p in parts for s in p[0])
        ecef = np.concatenate([p[1] for p in parts], axis=1)  # (T, M, 3)
        ok = np.concatenate([p[2] for p in parts], axis=1)  # (T, M)
        order = np.argsort(np.array(sat_ids), kind="stable")
        systems = tuple(_RINEX_SYSTEMS[sat_ids[k][0]] for k in order)
        ids = tuple(sat_ids[k] for k in order)
        out = []
        for t_idx, t in enumerate(epochs):
            keep = [j for j, k in enumerate(order) if ok[t_idx, k]]
            if not keep:
                first, last = self.validity_utc
                raise ValueError(
                    f"epoch {t.isoformat()} is outside the coverage of {self.source} "
                    f"(records {first.isoformat()} ... {last.isoformat()})."
                )
            out.append(
                SatelliteSet(
                    names=tuple(f"{systems[j]} {ids[j]}" for j in keep),
                    systems=tuple(systems[j] for j in keep),
                    ecef_m=ecef[t_idx, order[keep]],
                    epoch_utc=t,
                    source=self.source,
                    ids=tuple(ids[j] for j in keep),
                )
            )
        return out


# =========================================================================== nominal
#: SPS PS 2001 Table 3-1: plane -> (RAAN [deg], argument of latitude of slots 1-4 [deg]).
_GPS24_SLOTS: dict[str, tuple[float, tuple[float, float, float, float]]] = {
    "A": (272.847, (268.126, 161.786, 11.676, 41.806)),
    "B": (332.847, (80.956, 173.336, 309.976, 204.376)),
    "C": (32.847, (111.876, 11.796, 339.666, 241.556)),
    "D": (92.847, (135.226, 265.446, 35.156, 167.356)),
    "E": (152.847, (197.046, 302.596, 66.066, 333.686)),
    "F": (212.847, (238.886, 345.226, 105.206, 135.346)),
}
#: SPS PS reference epoch and its Greenwich hour angle (18h36m14.4s).
_GPS24_EPOCH_UTC = datetime(1993, 7, 1, tzinfo=UTC)
_GPS24_GHA_DEG = 279.060
_GPS24_A_M = 26_559_700.0
_GPS24_INC_DEG = 55.0


class NominalConstellation(_AtOneEpoch):
    """Circular nominal constellations (statistical geometry, not the real sky).

    Each slot has a circular Kepler orbit: with ``n = sqrt(mu / a^3)``,
    ``u(t) = u0 + n (t - t0)`` and node longitude ``Omega_i - GHA(t0) - omega_E (t - t0)``
    (gnss.md section 2.2). Nodal regression and J2 are ignored, so the geometry repeats every
    sidereal day. Useful for statistics over a day; it does not say which satellites are where
    on a real date. Time is counted in UTC seconds from ``epoch_utc``.

    Parameters
    ----------
    names, systems : sequence of str, length M
        Slot names and system codes.
    a_m, inclination_rad, raan_rad, arg_lat_rad : (M,) float
        Semi-major axis [m], inclination [rad], inertial right ascension of the node [rad] and
        argument of latitude at ``epoch_utc`` [rad].
    mu_m3_s2 : (M,) float
        Gravitational parameter of each slot's system [m^3/s^2].
    epoch_utc : datetime
        Reference epoch t0.
    gha_rad : float
        Greenwich hour angle at t0 [rad].
    source : str
        Description.
    """

    def __init__(
        self,
        names: Sequence[str],
        systems: Sequence[str],
        a_m: ArrayLike,
        inclination_rad: ArrayLike,
        raan_rad: ArrayLike,
        arg_lat_rad: ArrayLike,
        mu_m3_s2: ArrayLike,
        epoch_utc: datetime,
        gha_rad: float,
        source: str,
    ) -> None:
        m = len(names)
        self._names = tuple(names)
        self._systems = tuple(systems)
        _normalise_systems(self._systems)
        self._a_m = np.asarray(a_m, dtype=float).reshape(m)
        self._inc = np.asarray(inclination_rad, dtype=float).reshape(m)
        self._raan = np.asarray(raan_rad, dtype=float).reshape(m)
        self._u0 = np.asarray(arg_lat_rad, dtype=float).reshape(m)
        self._mu = np.broadcast_to(np.asarray(mu_m3_s2, dtype=float), (m,)).copy()
        self._epoch = _as_utc(epoch_utc)
        self._gha = float(gha_rad)
        self.source = str(source)

    @classmethod
    def gps24(cls) -> NominalConstellation:
        """The SPS PS 2001 24-slot GPS baseline (Table 3-1 [3]_, gnss.md section 2.1).

        Epoch 1993-07-01 00:00 UTC, GHA 279.060 deg, a = 26 559.7 km, i = 55 deg, circular.
        Slots are named ``"GPS slot A1"`` ... ``"GPS slot F4"``.
        """
        names, raan, u0 = [], [], []
        for plane, (node_deg, slots) in _GPS24_SLOTS.items():
            for k, u_deg in enumerate(slots, start=1):
                names.append(f"GPS slot {plane}{k}")
                raan.append(node_deg)
                u0.append(u_deg)
        m = len(names)
        return cls(
            names,
            ("GPS",) * m,
            np.full(m, _GPS24_A_M),
            np.full(m, math.radians(_GPS24_INC_DEG)),
            np.radians(raan),
            np.radians(u0),
            GPS_MU_M3_S2,
            _GPS24_EPOCH_UTC,
            math.radians(_GPS24_GHA_DEG),
            "nominal GPS 24-slot (SPS PS 2001 Table 3-1; statistical geometry, not the real sky)",
        )

    @classmethod
    def walker(
        cls,
        system: str,
        total: int,
        planes: int,
        phasing: int,
        a_m: float,
        inclination_deg: float,
        mu_m3_s2: float,
    ) -> NominalConstellation:
        """A Walker delta constellation i:T/P/F with zero reference phases.

        Plane p (0-based) has RAAN ``360 p / P`` and slot s the argument of latitude
        ``360 s / (T/P) + 360 F p / T`` at the GPS table's epoch and GHA. The phases are
        arbitrary, so only statistics over time are meaningful. Slots are named
        ``"<system> nominal A1"`` (plane letter, slot number).

        Parameters
        ----------
        system : str
            System code.
        total, planes, phasing : int
            T (satellites), P (planes), F (phasing).
        a_m : float
            Semi-major axis [m].
        inclination_deg : float
            Inclination [deg].
        mu_m3_s2 : float
            Gravitational parameter [m^3/s^2].
        """
        if total <= 0 or planes <= 0 or total % planes:
            raise ValueError(
                f"a Walker constellation needs T divisible by P, got {total}/{planes}."
            )
        per_plane = total // planes
        names, raan, u0 = [], [], []
        for p in range(planes):
            for s in range(per_plane):
                names.append(f"{system} nominal {chr(ord('A') + p)}{s + 1}")
                raan.append(360.0 * p / planes)
                u0.append(360.0 * s / per_plane + 360.0 * phasing * p / total)
        return cls(
            names,
            (system,) * total,
            np.full(total, a_m),
            np.full(total, math.radians(inclination_deg)),
            np.radians(raan),
            np.radians(u0),
            mu_m3_s2,
            _GPS24_EPOCH_UTC,
            math.radians(_GPS24_GHA_DEG),
            f"nominal {system} Walker {inclination_deg:g}:{total}/{planes}/{phasing}, "
            f"a {a_m / 1e3:g} km (statistical geometry, not the real sky)",
        )

    @classmethod
    def galileo(cls) -> NominalConstellation:
        """Galileo nominal: Walker 56:24/3/1, a = 29 600 km (statistical geometry)."""
        return cls.walker("GAL", 24, 3, 1, 29_600e3, 56.0, GAL_MU_M3_S2)

    @classmethod
    def beidou_meo(cls) -> NominalConstellation:
        """BeiDou-3 MEO nominal: Walker 55:24/3/1, a = 27 906 km (statistical geometry)."""
        return cls.walker("BDS", 24, 3, 1, 27_906e3, 55.0, BDS_MU_M3_S2)

    @classmethod
    def glonass(cls) -> NominalConstellation:
        """GLONASS nominal: Walker 64.8:24/3/1, a = 25 510 km (statistical geometry)."""
        return cls.walker("GLO", 24, 3, 1, 25_510e3, 64.8, GLO_MU_M3_S2)

    @classmethod
    def of(cls, systems: Iterable[str]) -> NominalConstellation:
        """Nominal constellations of several systems together, in the order given.

        Parameters
        ----------
        systems : iterable of str
            Any of ``"GPS"`` (24-slot table), ``"GAL"``, ``"BDS"`` (MEO), ``"GLO"``.
        """
        if isinstance(systems, str):
            systems = (systems,)
        order = list(dict.fromkeys(str(s).strip().upper() for s in systems))
        _normalise_systems(order)
        if not order:
            raise ValueError("no systems given for a nominal constellation.")
        build = {"GPS": cls.gps24, "GAL": cls.galileo, "BDS": cls.beidou_meo, "GLO": cls.glonass}
        parts = [build[s]() for s in order]
        if len(parts) == 1:
            return parts[0]
        return cls._concat(parts, "nominal " + " + ".join(order) + " (statistical geometry)")

    @classmethod
    def _concat(cls, parts: Sequence[NominalConstellation], source: str) -> NominalConstellation:
        return cls(
            [n for p in parts for n in p._names],
            [s for p in parts for s in p._systems],
            np.concatenate([p._a_m for p in parts]),
            np.concatenate([p._inc for p in parts]),
            np.concatenate([p._raan for p in parts]),
            np.concatenate([p._u0 for p in parts]),
            np.concatenate([p._mu for p in parts]),
            parts[0]._epoch,
            parts[0]._gha,
            source,
        )

    @property
    def names(self) -> tuple[str, ...]:
        """Slot names, length M."""
        return self._names

    @property
    def epoch_utc(self) -> datetime:
        """Reference epoch t0 of the slot table."""
        return self._epoch

    def select(self, systems: Iterable[str]) -> NominalConstellation:
        """The slots of some systems only (raises if none is left)."""
        wanted = _normalise_systems(systems)
        keep = np.array([k for k, s in enumerate(self._systems) if s in wanted], dtype=int)
        if keep.size == 0:
            raise ValueError(f"{self.source} has no slots of systems {sorted(wanted)}.")
        return NominalConstellation(
            [self._names[k] for k in keep],
            [self._systems[k] for k in keep],
            self._a_m[keep],
            self._inc[keep],
            self._raan[keep],
            self._u0[keep],
            self._mu[keep],
            self._epoch,
            self._gha,
            self.source,
        )

    def at_many(self, epochs_utc: Sequence[datetime]) -> list[SatelliteSet]:
        """Slot positions at T epochs, vectorised over epochs x slots.

        Parameters
        ----------
        epochs_utc : sequence of datetime, length T
            Tz-aware epochs.

        Returns
        -------
        list of SatelliteSet, length T
            ECEF [m] of every slot.
        """
        epochs = [_as_utc(t) for t in epochs_utc]
        if not epochs:
            return []
        dt = np.array([(t - self._epoch).total_seconds() for t in epochs])[:, None]
        n = np.sqrt(self._mu / self._a_m**3)
        u = self._u0 + n * dt
        node = self._raan - self._gha - OMEGA_EARTH_RAD_S * dt
        ecef = _plane_to_ecef(
            np.broadcast_to(self._a_m, u.shape), u, np.broadcast_to(self._inc, u.shape), node
        )
        return [
            SatelliteSet(self._names, self._systems, ecef[k], t, self.source)
            for k, t in enumerate(epochs)
        ]


# =========================================================================== entry points
_KINDS = ("tle", "almanac", "rinex", "nominal")
_Selectable = TleConstellation | AlmanacConstellation | RinexNavConstellation | NominalConstellation


def load_constellation(
    kind: str, path: str | Path | None = None, systems: Sequence[str] | None = None
) -> Constellation:
    """Open a constellation of a given kind.

    Parameters
    ----------
    kind : {"tle", "almanac", "rinex", "nominal"}
        Source kind. ``"tle"`` without a path is the shipped GPS snapshot
        (:func:`default_constellation`); ``"almanac"`` reads YUMA with the GPS week rollover
        inferred from today's date; ``"rinex"`` reads RINEX 2/3 navigation files (``.gz`` ok).
    path : str or Path, optional
        The orbit file (not used by ``"nominal"``).
    systems : sequence of str, optional
        Systems to keep. For ``"nominal"``, the systems to build (default ``("GPS",)``).

    Returns
    -------
    Constellation

    Raises
    ------
    ValueError
        With one sentence, for an unknown kind, a missing or unreadable file, a file that does
        not parse, or a selection that leaves no satellite.
    """
    kind_norm = str(kind).strip().lower()
    if kind_norm not in _KINDS:
        raise ValueError(
            f"Unknown constellation kind {kind!r}; expected one of {', '.join(_KINDS)}."
        )
    if kind_norm == "nominal":
        if path is not None:
            raise ValueError(f"A nominal constellation is built from tables, not from {path}.")
        return NominalConstellation.of(systems if systems is not None else ("GPS",))
    if path is None:
        if kind_norm != "tle":
            raise ValueError(f"The {kind_norm} orbit source needs a file path.")
        constellation: _Selectable = default_constellation()
    else:
        p = Path(path).expanduser()
        if not p.is_file():
            raise ValueError(f"Orbit file {p} does not exist.")
        if kind_norm == "tle":
            constellation = TleConstellation.from_file(p)
        elif kind_norm == "almanac":
            constellation = AlmanacConstellation.from_yuma(p)
        else:
            constellation = RinexNavConstellation.from_file(p)
    if systems is not None:
        constellation = constellation.select(systems)
    return constellation


def visible_mask(rx_ecef_m: ArrayLike, sat_ecef_m: ArrayLike, mask_deg: float) -> NDArray[np.bool_]:
    """Which satellites are above an elevation mask from each receiver (geometric, no terrain).

    Parameters
    ----------
    rx_ecef_m : (N, 3) or (3,) float
        Receiver ECEF positions [m].
    sat_ecef_m : (M, 3) float
        Satellite ECEF positions [m].
    mask_deg : float
        Elevation mask [deg], from each receiver's own geodetic horizon.

    Returns
    -------
    (N, M) bool
        True where the elevation is >= ``mask_deg``.
    """
    sats = np.asarray(sat_ecef_m, dtype=float).reshape(-1, 3)
    rx = np.atleast_2d(np.asarray(rx_ecef_m, dtype=float))
    if sats.shape[0] == 0:
        return np.zeros((rx.shape[0], 0), dtype=bool)
    return look_angles(rx, sats)[..., 1] >= float(mask_deg)
