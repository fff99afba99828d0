"""Two-line element sets propagated with SGP4, rotated to the Earth-fixed frame.

SGP4 (``sgp4.api.SatrecArray``) gives TEME positions; they are rotated to the Earth-fixed
frame with the IAU-82 GMST as in Vallado's ``teme2ecef`` [1]_. Polar motion (about 0.3 arcsec,
under 40 m at GPS altitude) is ignored, and UT1 = UTC + ``dut1_s`` (default 0; the IERS keeps
``|UT1 - UTC| < 0.9 s``, which rotates a GPS satellite by at most ``omega_E * rho * 0.9 s``,
about 1.7 km, and by about 110 m for the 0.06 s of early 2026). TLEs are good to about 1 km at
their epoch and degrade by about 1-3 km per day (``docs/orbits.md``, section "TLE").

References
----------
.. [1] D. A. Vallado, P. Crawford, R. Hujsak, T. S. Kelso, "Revisiting Spacetrack Report #3",
   AIAA 2006-6753, 2006 (``gstime``, ``teme2ecef``).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from datetime import UTC, datetime, timedelta
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from sgp4.api import SGP4_ERRORS, Satrec, SatrecArray, jday

from hapsplan.orbits.base import (
    SYSTEMS,
    ConstellationBase,
    SatelliteSet,
    read_text,
    refuse_far_epochs,
)

__all__ = ["DEFAULT_EPOCH_UTC", "TLE_MAX_AGE_DAYS", "TleConstellation", "default_constellation"]


#: Pinned default epoch: Monday 2026-03-09 18:00 UTC = 14:00 EDT in New York (US daylight time
#: began 2026-03-08), a weekday working-hours time. The shipped snapshot's element epochs run
#: 2026-03-03 09:25 ... 2026-03-09 21:58 UTC, 23 of 32 on 2026-03-09. At 18:00 the median
#: element age is 10.4 h, 24 of 32 sets are within 24 h (3 lie 1-4 h in the future) and the
#: oldest is 6.4 days old. With TLE errors of about 1 km at epoch growing by 1-3 km per day,
#: most satellites are good to a few km (< 0.01 deg as seen from the ground). Later epochs
#: only age the elements; earlier ones leave the newest sets in the future.
DEFAULT_EPOCH_UTC = datetime(2026, 3, 9, 18, 0, 0, tzinfo=UTC)

_DEFAULT_TLE_RESOURCE = "data/orbits/gps-ops_2026-03-09.txt"

#: Epochs farther than this from every TLE element epoch are refused [days]: SGP4 errors
#: grow by about 1-3 km per day, i.e. tens of km (0.1 deg of direction) after a month.
TLE_MAX_AGE_DAYS = 30

_LETTER = {"GPS": "G", "GAL": "E", "BDS": "C", "GLO": "R"}


def _gmst82_rad(jd_ut1: NDArray, fraction_ut1: NDArray) -> NDArray[np.float64]:
    """IAU-82 Greenwich mean sidereal angle [rad] of a two-part UT1 Julian date.

    Vallado's ``gstime`` [1]_ (AIAA 2006-6753, Appendix C) with the whole-day rotations taken
    out first, so the day fraction keeps full precision.
    """
    t_cent = ((jd_ut1 - 2451545.0) + fraction_ut1) / 36525.0
    g_s = 67310.54841 + (8640184.812866 + (0.093104 - 6.2e-6 * t_cent) * t_cent) * t_cent
    turns = np.remainder(jd_ut1, 1.0) + fraction_ut1 + np.remainder(g_s / 86400.0, 1.0)
    return 2.0 * np.pi * np.remainder(turns, 1.0)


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
        letter = match.group(1) or _LETTER[system]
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


class TleConstellation(ConstellationBase):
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
        self._lines = tuple((str(a), str(b)) for a, b in lines)
        self._satrecs = [Satrec.twoline2rv(a, b) for a, b in self._lines]
        self._array = SatrecArray(self._satrecs)
        ids = [_tle_id(str(n), str(s).strip().upper()) for n, s in zip(names, systems, strict=True)]
        self._set_satellites(names, systems, ids)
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
        names, systems, pairs = _parse_tle_text(read_text(path), str(path), system)
        return cls(
            names, systems, pairs, source=f"TLE {path.name} ({len(pairs)} sats)", dut1_s=dut1_s
        )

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

    def _subset(self, keep: list[int]) -> TleConstellation:
        return TleConstellation(
            [self._names[k] for k in keep],
            [self._systems[k] for k in keep],
            [self._lines[k] for k in keep],
            source=self.source,
            dut1_s=self._dut1_s,
        )

    def _check_epochs(self, epochs_utc: list[datetime]) -> None:
        first, last = self.validity_utc
        refuse_far_epochs(
            epochs_utc,
            first,
            last,
            TLE_MAX_AGE_DAYS,
            f"the element epochs of {self.source} ({first:%Y-%m-%d} to {last:%Y-%m-%d})",
            "TLE positions degrade by kilometres per day, so use elements near the epoch",
        )

    def _sets(self, epochs: list[datetime]) -> list[SatelliteSet]:
        """One vectorised SGP4 call over satellites x times."""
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
