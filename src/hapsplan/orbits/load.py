"""Opening an orbit source by kind: ``"tle"``, ``"almanac"``, ``"rinex"`` or ``"nominal"``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from hapsplan.orbits.almanac import AlmanacConstellation
from hapsplan.orbits.base import Constellation
from hapsplan.orbits.nominal import NominalConstellation
from hapsplan.orbits.rinex import RinexNavConstellation
from hapsplan.orbits.tle import TleConstellation, default_constellation

__all__ = ["load_constellation"]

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
        resolved from each epoch it is asked for; ``"rinex"`` reads RINEX 2/3 navigation
        files (``.gz`` ok).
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
