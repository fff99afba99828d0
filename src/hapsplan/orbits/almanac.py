"""GPS almanacs in the YUMA format, propagated with the almanac Kepler model.

Almanac orbits follow IS-GPS-200 Table 20-IV without the harmonic corrections [1]_: a few km
near the time of applicability (toa), tens of km after weeks. YUMA week numbers are 10-bit
(modulo 1024); unless the rollover is given, it is resolved from the epoch the almanac is
used at, never from the wall clock (``docs/orbits.md``, sections "YUMA almanac" and "Sources
and their age limits").

References
----------
.. [1] IS-GPS-200, "Navstar GPS Space Segment / Navigation User Interfaces", Table 20-IV and
   20.3.3.5.2.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from hapsplan.constants import WEEK_S
from hapsplan.orbits.base import ConstellationBase, SatelliteSet, read_text, refuse_far_epochs
from hapsplan.orbits.kepler import MAX_ECCENTRICITY, almanac_ecef
from hapsplan.orbits.timescales import (
    WEEKS_PER_ROLLOVER,
    full_gps_week,
    gpst_s,
    utc_from_gpst,
)

__all__ = ["ALMANAC_MAX_AGE_DAYS", "AlmanacConstellation"]

#: Epochs farther than this from the almanac's time of applicability are refused [days].
#: Almanac positions drift from kilometres at toa to tens of kilometres after a few weeks,
#: and a week number taken from the wrong 1024-week rollover puts every satellite on the
#: wrong side of its orbit, so an almanac far from the epoch is refused, not used.
ALMANAC_MAX_AGE_DAYS = 30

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


class AlmanacConstellation(ConstellationBase):
    """GPS satellites from an almanac, propagated with IS-GPS-200 Table 20-IV (no harmonics).

    Almanac orbits are good to a few km near the time of applicability and degrade slowly
    (tens of km after weeks); epochs more than :data:`ALMANAC_MAX_AGE_DAYS` from the time of
    applicability are refused. Only healthy satellites (health 0) are used unless
    ``include_unhealthy``; the excluded PRNs are in :attr:`unhealthy_prns`.

    Parameters
    ----------
    prns : sequence of int, length M
        PRN numbers.
    full_week : sequence of int, length M
        GPS week of the time of applicability: the full (rollover-resolved) week, or the
        10-bit week when ``rollover_from_epoch``.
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
    rollover_from_epoch : bool, optional
        ``full_week`` holds 10-bit weeks; each epoch asked for picks the 1024-week rollover
        nearest to it (:func:`~hapsplan.orbits.timescales.full_gps_week`). Default False.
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
        *,
        rollover_from_epoch: bool = False,
    ) -> None:
        self._prns = tuple(int(p) for p in prns)
        m = len(self._prns)
        if m == 0:
            raise ValueError("an almanac needs at least one satellite.")
        self._week = np.asarray(full_week, dtype=int).reshape(m)
        if rollover_from_epoch and np.any(self._week >= WEEKS_PER_ROLLOVER):
            raise ValueError("rollover_from_epoch needs 10-bit weeks (0-1023).")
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
        if np.any((fields["e"] < 0) | (fields["e"] > MAX_ECCENTRICITY)):
            raise ValueError(f"almanac eccentricities must lie in [0, {MAX_ECCENTRICITY}].")
        if np.any(fields["sqrt_a"] <= 0):
            raise ValueError("almanac sqrt(A) must be positive.")
        self._el = fields
        self._lazy = bool(rollover_from_epoch)
        self._unhealthy = tuple(int(p) for p in unhealthy_prns)
        self.source = str(source)
        self._set_satellites(
            [f"GPS PRN {p:02d}" for p in self._prns],
            ("GPS",) * m,
            [f"G{p:02d}" for p in self._prns],
        )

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
            ``week 149`` with ``week_rollover=2`` is week 2197 (2022-02).
        reference_utc : datetime, optional
            Epoch that fixes the rollover now: the one that puts the almanac closest to it.
        include_unhealthy : bool, optional
            Keep satellites whose health word is not 0 (default False).

        Returns
        -------
        AlmanacConstellation
            With neither ``week_rollover`` nor ``reference_utc`` (and 10-bit weeks in the
            file), the rollover is resolved from each epoch the almanac is asked for.
        """
        path = Path(path)
        records: list[dict[str, float]] = []
        current: dict[str, float] | None = None
        for n, line in enumerate(read_text(path).splitlines(), start=1):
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
        if week_rollover is not None and int(week_rollover) < 0:
            raise ValueError(f"week_rollover must be >= 0, got {week_rollover}.")
        raw_weeks = [int(r["week"]) for r in healthy]
        lazy = False
        if all(w >= WEEKS_PER_ROLLOVER for w in raw_weeks):
            weeks, how = raw_weeks, f"GPS week {raw_weeks[0]}, full week in file"
        elif week_rollover is not None:
            weeks = [w + WEEKS_PER_ROLLOVER * int(week_rollover) for w in raw_weeks]
            how = f"GPS week {weeks[0]}, week_rollover={int(week_rollover)}"
        elif reference_utc is not None:
            weeks = [full_gps_week(w, reference_utc) for w in raw_weeks]
            k = (weeks[0] - raw_weeks[0]) // WEEKS_PER_ROLLOVER
            how = f"GPS week {weeks[0]}, rollover {k} from {reference_utc.date().isoformat()}"
        else:
            weeks, lazy = [w % WEEKS_PER_ROLLOVER for w in raw_weeks], True
            how = f"GPS week {weeks[0]} mod 1024, rollover resolved from the epoch"
        dropped = (
            ""
            if include_unhealthy or not unhealthy
            else (f"; unhealthy PRNs left out: {', '.join(f'{p:02d}' for p in unhealthy)}")
        )
        source = (
            f"YUMA almanac {path.name} ({how}, toa {healthy[0]['toa_s']:.0f} s; "
            f"{len(healthy)} sats{dropped})"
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
            rollover_from_epoch=lazy,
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
    def rollover_from_epoch(self) -> bool:
        """Whether the week rollover is resolved from each epoch asked for."""
        return self._lazy

    def _require_full_weeks(self) -> None:
        if self._lazy:
            raise ValueError(
                f"the week rollover of {self.source} is resolved from the epoch; "
                "call resolved_at(epoch_utc) first."
            )

    @property
    def full_weeks(self) -> tuple[int, ...]:
        """Full GPS week of each satellite's time of applicability."""
        self._require_full_weeks()
        return tuple(int(w) for w in self._week)

    @property
    def toa_utc(self) -> datetime:
        """Time of applicability of the first satellite, as UTC."""
        self._require_full_weeks()
        return utc_from_gpst(float(self._week[0] * WEEK_S + self._el["toa_s"][0]))

    def resolved_at(self, epoch_utc: datetime) -> AlmanacConstellation:
        """This almanac with its week rollover fixed to the one nearest ``epoch_utc``.

        Parameters
        ----------
        epoch_utc : datetime
            Tz-aware epoch the almanac is used at.

        Returns
        -------
        AlmanacConstellation
            ``self`` when the rollover is already fixed.
        """
        if not self._lazy:
            return self
        weeks = [full_gps_week(int(w), epoch_utc) for w in self._week]
        return self._copy(np.arange(len(self._prns)), weeks, lazy=False)

    def _copy(self, keep: ArrayLike, weeks: ArrayLike, lazy: bool) -> AlmanacConstellation:
        el = self._el
        new = AlmanacConstellation(
            [self._prns[k] for k in np.asarray(keep)],
            np.asarray(weeks),
            **{k: v[keep] for k, v in el.items()},
            source=self.source,
            unhealthy_prns=self._unhealthy,
            rollover_from_epoch=lazy,
        )
        return new

    def _subset(self, keep: list[int]) -> AlmanacConstellation:
        return self._copy(keep, self._week[keep], self._lazy)

    def _toa_gpst_s(self, epochs_utc: Sequence[datetime]) -> np.ndarray:
        """GPS time of applicability of each satellite (T, M) [s], rollover per epoch."""
        if self._lazy:
            weeks = np.array([[full_gps_week(int(w), t) for w in self._week] for t in epochs_utc])
        else:
            weeks = np.broadcast_to(self._week, (len(epochs_utc), len(self._week)))
        return weeks * WEEK_S + self._el["toa_s"]

    def _check_epochs(self, epochs_utc: list[datetime]) -> None:
        toa = self._toa_gpst_s(epochs_utc)
        for t, row in zip(epochs_utc, toa, strict=True):
            first, last = utc_from_gpst(float(row.min())), utc_from_gpst(float(row.max()))
            refuse_far_epochs(
                [t],
                first,
                last,
                ALMANAC_MAX_AGE_DAYS,
                f"the time of applicability of {self.source} ({first:%Y-%m-%d %H:%M} UTC)",
                "almanac orbits degrade with age, so use an almanac near the epoch",
            )

    def _sets(self, epochs: list[datetime]) -> list[SatelliteSet]:
        """Healthy almanac satellites, vectorised over epochs x satellites."""
        tk = gpst_s(epochs)[:, None] - self._toa_gpst_s(epochs)
        ecef = almanac_ecef(self._el, tk)
        return [
            SatelliteSet(self._names, self._systems, ecef[k], t, self.source, self._ids)
            for k, t in enumerate(epochs)
        ]
