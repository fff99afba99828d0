"""RINEX 2 GPS and RINEX 3 mixed navigation files: broadcast ephemerides of four systems.

GPS, Galileo and BeiDou records use the full broadcast Kepler model of IS-GPS-200
Table 20-IV [1]_ (:func:`hapsplan.orbits.kepler.broadcast_ecef`, including the BeiDou GEO
rotation [2]_); GLONASS records carry a PZ-90 state vector that is integrated with RK4 [3]_.
Record layouts follow the RINEX 2.11 and 3.03 specifications [4]_ (``docs/orbits.md``,
section "RINEX broadcast ephemerides"). PZ-90.11, CGCS2000 and GTRF are treated as WGS-84;
they differ by centimetres.

References
----------
.. [1] IS-GPS-200, "Navstar GPS Space Segment / Navigation User Interfaces", Table 20-IV.
.. [2] BeiDou Navigation Satellite System Signal In Space ICD, B1I, version 3.0, 2019, 5.2.4.12.
.. [3] GLONASS ICD, edition 5.1, 2008, Appendix A.3.1.2.
.. [4] RINEX 2.11 and 3.03 format specifications (IGS/RTCM).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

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
from hapsplan.orbits.base import SYSTEMS, ConstellationBase, SatelliteSet, read_text
from hapsplan.orbits.kepler import MAX_ECCENTRICITY, broadcast_ecef
from hapsplan.orbits.timescales import calendar_s, gpst_s, leap_seconds, utc_from_gpst

__all__ = ["BROADCAST_MAX_AGE_S", "RinexNavConstellation"]

#: GLONASS RK4 step [s]; the truncation error over +-30 min at 60 s is far below a millimetre.
_GLONASS_STEP_S = 60.0

#: Default largest |t - toe| [s] for which a broadcast record is used, per system (as in
#: RTKLIB ``ephemeris.c`` MAXDTOE*: GPS curve-fit interval 4 h centred on toe, Galileo 4 h
#: validity, BeiDou 6 h, GLONASS 30 min between frames). This is the broadcast age guard: an
#: epoch with no record this close is refused.
BROADCAST_MAX_AGE_S = {"GPS": 7200.0, "GAL": 14400.0, "BDS": 21600.0, "GLO": 1800.0}

_RINEX_SYSTEMS = {"G": "GPS", "E": "GAL", "C": "BDS", "R": "GLO"}
_RINEX_UNSUPPORTED = {"J": "QZSS", "S": "SBAS", "I": "NavIC"}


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
            toc_s = calendar_s(year, month, day, hour, minute, second)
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
        if not 0.0 <= ecc <= MAX_ECCENTRICITY or sqrt_a <= 0.0:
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


class RinexNavConstellation(ConstellationBase):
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

    _item_noun = "records"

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
            ages = dict(BROADCAST_MAX_AGE_S)
        elif isinstance(max_age_s, Mapping):
            ages = {
                **BROADCAST_MAX_AGE_S,
                **{str(k).upper(): float(v) for k, v in max_age_s.items()},
            }
        else:
            ages = dict.fromkeys(SYSTEMS, float(max_age_s))
        if any(not a > 0 for a in ages.values()):
            raise ValueError("max_age_s must be positive.")
        self._max_age_s = ages
        self._kepler_table = _RecordTable.build(kepler, ages)
        self._glonass_table = _RecordTable.build(glonass, ages)
        self.source = str(source)
        ids = sorted(set(kepler.sat_ids) | set(glonass.sat_ids))
        systems = [_RINEX_SYSTEMS[i[0]] for i in ids]
        self._set_satellites([f"{s} {i}" for s, i in zip(systems, ids, strict=True)], systems, ids)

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
        version, kepler, glonass, skipped = _parse_rinex_nav(read_text(path), str(path))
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
        return self._ids

    @property
    def validity_utc(self) -> tuple[datetime, datetime]:
        """Earliest and latest record reference time (toe / GLONASS toc), as UTC."""
        ref = np.concatenate([self._kepler.ref_gpst_s, self._glonass.ref_gpst_s])
        return utc_from_gpst(float(ref.min())), utc_from_gpst(float(ref.max()))

    def _item_systems(self) -> tuple[str, ...]:
        return (*self._kepler.systems, *self._glonass.systems)

    def _subset(self, keep: list[int]) -> RinexNavConstellation:
        n_kep = len(self._kepler.systems)
        kep = self._kepler.subset([k for k in keep if k < n_kep])
        glo = self._glonass.subset([k - n_kep for k in keep if k >= n_kep])
        return RinexNavConstellation(kep, glo, self.source, self._skipped, self._max_age_s)

    def _sets(self, epochs: list[datetime]) -> list[SatelliteSet]:
        """Per epoch, the satellites with a record within ``max_age_s``, sorted by id.

        Raises ``ValueError`` if an epoch is farther than ``max_age_s`` from every record.
        """
        gpst = gpst_s(epochs)
        parts: list[tuple[tuple[str, ...], NDArray, NDArray]] = []
        if self._kepler.sat_ids:
            sats = self._kepler_table.sats
            rec, ok = self._kepler_table.nearest(gpst)
            v = {k: arr[rec] for k, arr in self._kepler.values.items()}  # (T, M) each
            tk = gpst[:, None] - self._kepler.ref_gpst_s[rec]
            parts.append((sats, broadcast_ecef(v, tk, v["geo"] > 0.5), ok))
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
