"""Nominal constellations: the SPS PS 24-slot GPS table and Walker constellations.

Nominal geometry is statistical, not the real sky: circular orbits with fixed slots, no nodal
regression and no J2 (``docs/orbits.md``, section "Nominal constellations").

Age: a nominal constellation has no age limit. Its positions are the idealised model itself,
exact at every epoch, and they never described where the real satellites are on any date; an
age guard would only refuse epochs without making any result truer. The epoch matters only
through the Earth's rotation, so a statistic over a day is the same on any day.

References
----------
.. [1] GPS SPS Performance Standard, 2001, Table 3-1 (reference orbit slots).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from datetime import UTC, datetime

import numpy as np
from numpy.typing import ArrayLike

from hapsplan.constants import (
    BDS_MU_M3_S2,
    GAL_MU_M3_S2,
    GLO_MU_M3_S2,
    GPS_MU_M3_S2,
    OMEGA_EARTH_RAD_S,
)
from hapsplan.orbits.base import ConstellationBase, SatelliteSet, normalise_systems
from hapsplan.orbits.kepler import plane_to_ecef
from hapsplan.orbits.timescales import as_utc

__all__ = ["NominalConstellation"]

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


class NominalConstellation(ConstellationBase):
    """Circular nominal constellations (statistical geometry, not the real sky).

    There is no age limit (see the module docstring): any epoch is as valid as the model.

    Each slot has a circular Kepler orbit: with ``n = sqrt(mu / a^3)``,
    ``u(t) = u0 + n (t - t0)`` and node longitude ``Omega_i - GHA(t0) - omega_E (t - t0)``
    (``docs/orbits.md``, section "Nominal constellations"). Nodal regression and J2 are
    ignored, so the geometry repeats every sidereal day. Useful for statistics over a day; it
    does not say which satellites are where on a real date. Time is counted in UTC seconds
    from ``epoch_utc``.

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
        self._set_satellites(names, systems)
        self._a_m = np.asarray(a_m, dtype=float).reshape(m)
        self._inc = np.asarray(inclination_rad, dtype=float).reshape(m)
        self._raan = np.asarray(raan_rad, dtype=float).reshape(m)
        self._u0 = np.asarray(arg_lat_rad, dtype=float).reshape(m)
        self._mu = np.broadcast_to(np.asarray(mu_m3_s2, dtype=float), (m,)).copy()
        self._epoch = as_utc(epoch_utc)
        self._gha = float(gha_rad)
        self.source = str(source)

    @classmethod
    def gps24(cls) -> NominalConstellation:
        """The SPS PS 2001 24-slot GPS baseline (Table 3-1 [1]_).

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
        normalise_systems(order)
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
    def epoch_utc(self) -> datetime:
        """Reference epoch t0 of the slot table."""
        return self._epoch

    _item_noun = "slots"

    def _subset(self, keep: list[int]) -> NominalConstellation:
        keep = np.asarray(keep, dtype=int)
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

    def _sets(self, epochs: list[datetime]) -> list[SatelliteSet]:
        """Slot positions, vectorised over epochs x slots."""
        dt = np.array([(t - self._epoch).total_seconds() for t in epochs])[:, None]
        n = np.sqrt(self._mu / self._a_m**3)
        u = self._u0 + n * dt
        node = self._raan - self._gha - OMEGA_EARTH_RAD_S * dt
        ecef = plane_to_ecef(
            np.broadcast_to(self._a_m, u.shape), u, np.broadcast_to(self._inc, u.shape), node
        )
        return [
            SatelliteSet(self._names, self._systems, ecef[k], t, self.source)
            for k, t in enumerate(epochs)
        ]
