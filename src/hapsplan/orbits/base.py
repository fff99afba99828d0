"""What every orbit source shares: the satellite set, the constellation base and the checks.

Every source is a :class:`Constellation`: ``at(epoch_utc)`` gives a :class:`SatelliteSet`
(names, systems and WGS-84 ECEF positions [m] of the satellites at that epoch), and
``at_many(epochs_utc)`` does the same for many epochs at once, vectorised over time. The
concrete sources derive from :class:`ConstellationBase`, which holds the shared ``select``,
the per-satellite properties, ``at`` and the epoch checks (``docs/orbits.md``, section
"Sources and their age limits").
"""

from __future__ import annotations

import gzip
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path
from typing import Protocol, Self, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan.geodesy import elevation_mask
from hapsplan.orbits.timescales import as_utc

__all__ = ["SYSTEMS", "SatelliteSet", "Constellation", "ConstellationBase", "visible_mask"]

#: System codes used throughout: GPS, Galileo, BeiDou, GLONASS.
SYSTEMS: tuple[str, ...] = ("GPS", "GAL", "BDS", "GLO")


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
        object.__setattr__(self, "epoch_utc", as_utc(self.epoch_utc))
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
        wanted = normalise_systems(systems)
        keep = [k for k, s in enumerate(self.systems) if s in wanted]
        return SatelliteSet(
            names=tuple(self.names[k] for k in keep),
            systems=tuple(self.systems[k] for k in keep),
            ecef_m=self.ecef_m[keep],
            epoch_utc=self.epoch_utc,
            source=self.source,
            ids=tuple(self.ids[k] for k in keep),
        )


def normalise_systems(systems: Iterable[str] | str) -> frozenset[str]:
    """Upper-cased system codes, checked against :data:`SYSTEMS`."""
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


class ConstellationBase:
    """The behaviour every orbit source shares.

    A subclass sets :attr:`source` and the per-satellite ``names``, ``systems`` and ``ids``
    (:meth:`_set_satellites`), and implements ``_sets`` (positions at checked UTC epochs),
    ``_subset`` (the source restricted to some selectable items) and, where the data have an
    age limit, ``_check_epochs``.
    """

    source: str
    #: What a selectable item is called in messages.
    _item_noun = "satellites"

    def _set_satellites(
        self, names: Sequence[str], systems: Sequence[str], ids: Sequence[str] | None = None
    ) -> None:
        self._names = tuple(str(n) for n in names)
        self._systems = tuple(str(s).strip().upper() for s in systems)
        normalise_systems(self._systems)
        self._ids = tuple(ids) if ids is not None else ("",) * len(self._names)

    @property
    def names(self) -> tuple[str, ...]:
        """Satellite (or slot) names, length M."""
        return self._names

    @property
    def systems(self) -> tuple[str, ...]:
        """System of each satellite, length M."""
        return self._systems

    @property
    def ids(self) -> tuple[str, ...]:
        """RINEX-style ids of the satellites (``""`` where unknown), length M."""
        return self._ids

    def _item_systems(self) -> tuple[str, ...]:
        """System of each item :meth:`select` filters (satellites unless overridden)."""
        return self._systems

    def _subset(self, keep: list[int]) -> Self:
        raise NotImplementedError

    def select(self, systems: Iterable[str]) -> Self:
        """The source restricted to some systems.

        Parameters
        ----------
        systems : iterable of str, or str
            System codes to keep.

        Returns
        -------
        Self
            The same kind of source with the kept satellites (``self`` when all are kept).

        Raises
        ------
        ValueError
            If no satellite of those systems is left.
        """
        wanted = normalise_systems(systems)
        items = self._item_systems()
        keep = [k for k, s in enumerate(items) if s in wanted]
        if not keep:
            raise ValueError(f"{self.source} has no {self._item_noun} of systems {sorted(wanted)}.")
        if len(keep) == len(items):
            return self
        return self._subset(keep)

    def _check_epochs(self, epochs_utc: list[datetime]) -> None:
        """Refuse epochs the data are too old or too young for (no limit by default)."""

    def _sets(self, epochs_utc: list[datetime]) -> list[SatelliteSet]:
        raise NotImplementedError

    def at(self, epoch_utc: datetime) -> SatelliteSet:
        """Satellites at one tz-aware UTC epoch (see :meth:`at_many`)."""
        return self.at_many([epoch_utc])[0]

    def at_many(self, epochs_utc: Sequence[datetime]) -> list[SatelliteSet]:
        """Satellites at T epochs, vectorised over epochs x satellites.

        Parameters
        ----------
        epochs_utc : sequence of datetime, length T
            Tz-aware epochs.

        Returns
        -------
        list of SatelliteSet, length T

        Raises
        ------
        ValueError
            If an epoch is naive, or beyond the age limit of the data.
        """
        epochs = [as_utc(t) for t in epochs_utc]
        if not epochs:
            return []
        self._check_epochs(epochs)
        return self._sets(epochs)


def refuse_far_epochs(
    epochs_utc: Sequence[datetime],
    first_utc: datetime,
    last_utc: datetime,
    max_age_days: float,
    what: str,
    advice: str,
) -> None:
    """Raise one sentence if an epoch lies more than ``max_age_days`` outside [first, last].

    ``what`` names the data's epochs (e.g. ``"the element epochs of <source> (<span>)"``) and
    ``advice`` ends the sentence.
    """
    reach = timedelta(days=max_age_days)
    for t in epochs_utc:
        if not first_utc - reach <= t <= last_utc + reach:
            raise ValueError(
                f"epoch {t.isoformat()} is more than {max_age_days:g} days from {what}; {advice}."
            )


def read_text(path: Path) -> str:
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
        True where the elevation is >= ``mask_deg``
        (:func:`hapsplan.geodesy.elevation_mask`, the one mask rule of hapsplan).
    """
    sats = np.asarray(sat_ecef_m, dtype=float).reshape(-1, 3)
    rx = np.atleast_2d(np.asarray(rx_ecef_m, dtype=float))
    if sats.shape[0] == 0:
        return np.zeros((rx.shape[0], 0), dtype=bool)
    return elevation_mask(rx, sats, float(mask_deg))
