"""Broadcast ephemerides against IS-GPS-200 Table 20-IV written out as a scalar loop.

The reference is the interface specification's algorithm, coded here independently of the
package (plain ``math``, fixed-point Kepler iteration, time scales done by hand), with the
BeiDou GEO rotation of the BDS ICD B1I 3.0, 5.2.4.12.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from hapsplan.orbits import RinexNavConstellation
from orbits.orbit_data import (
    BRDC_2015,
    C01_RECORD,
    ELKO_2018,
    block_id,
    block_values,
    read,
    split_rinex,
    write_records,
)


def _is_gps_200_position(v: list[float], t_sow: float, mu: float, we: float, geo: bool):
    """IS-GPS-200 Table 20-IV in scalar loop form (+ BDS GEO rotation), from record values."""
    crs, dn, m0, cuc, e, cus, sqrt_a, toe, cic, om0, cis, i0, crc, w, omd, idot = v[4:20]
    a = sqrt_a * sqrt_a
    tk = t_sow - toe
    if tk > 302400:
        tk -= 604800
    elif tk < -302400:
        tk += 604800
    mk = m0 + (math.sqrt(mu / a**3) + dn) * tk
    ek = mk
    for _ in range(60):  # fixed-point iteration, contraction factor e
        ek = mk + e * math.sin(ek)
    nu = math.atan2(math.sqrt(1 - e * e) * math.sin(ek), math.cos(ek) - e)
    phi = nu + w
    uk = phi + cus * math.sin(2 * phi) + cuc * math.cos(2 * phi)
    rk = a * (1 - e * math.cos(ek)) + crs * math.sin(2 * phi) + crc * math.cos(2 * phi)
    ik = i0 + idot * tk + cis * math.sin(2 * phi) + cic * math.cos(2 * phi)
    xp, yp = rk * math.cos(uk), rk * math.sin(uk)
    om = om0 + (omd * tk if geo else (omd - we) * tk) - we * toe
    x = xp * math.cos(om) - yp * math.cos(ik) * math.sin(om)
    y = xp * math.sin(om) + yp * math.cos(ik) * math.cos(om)
    z = yp * math.sin(ik)
    pos = np.array([x, y, z])
    if geo:
        f, p = math.radians(-5.0), we * tk
        rx = np.array([[1, 0, 0], [0, math.cos(f), math.sin(f)], [0, -math.sin(f), math.cos(f)]])
        rz = np.array([[math.cos(p), math.sin(p), 0], [-math.sin(p), math.cos(p), 0], [0, 0, 1]])
        pos = rz @ rx @ pos
    return pos


def _sow(t: datetime, week0: datetime) -> float:
    return (t - week0).total_seconds() % 604800.0


@pytest.mark.parametrize(
    ("path", "sat", "leap_s"),
    [
        (BRDC_2015, "G01", 17),
        (ELKO_2018, "G09", 18),
        (ELKO_2018, "E01", 18),
        (ELKO_2018, "C11", 18),
        (ELKO_2018, "C06", 18),
        (None, "C01", 18),
    ],
)
def test_rinex_full_model_matches_independent_loop(tmp_path, path, sat, leap_s):
    """Module vs IS-GPS-200 in loop form, with the time scales done by hand in the test.

    GPS time = UTC + leap; Galileo week = GPS week; BDT = GPST - 14 s counted from
    2006-01-01. Same equations, so agreement to rounding (< 1 mm); a 14 s slip would be ~50 km.
    """
    text = C01_RECORD if path is None else read(path)
    header, blocks, v3 = split_rinex(text)
    block = next(b for b in blocks if block_id(b, v3) == sat and block_values(b, v3)[24] == 0.0)
    cons = RinexNavConstellation.from_file(write_records(tmp_path / "one.rnx", header, [block]))
    values = block_values(block, v3)
    mu, we, week0 = {
        "G": (3.986005e14, 7.2921151467e-5, datetime(1980, 1, 6, tzinfo=UTC)),
        "E": (3.986004418e14, 7.2921151467e-5, datetime(1980, 1, 6, tzinfo=UTC)),
        "C": (3.986004418e14, 7.2921150e-5, datetime(2006, 1, 1, tzinfo=UTC)),
    }[sat[0]]
    sys_minus_utc = leap_s - (14 if sat[0] == "C" else 0)
    toe_sys = week0 + timedelta(weeks=values[21], seconds=values[11])  # system time scale
    for offset_s in (0.0, 1234.5, -3000.0):
        t_sys = toe_sys + timedelta(seconds=offset_s)
        t_utc = t_sys - timedelta(seconds=sys_minus_utc)
        got = cons.at(t_utc).ecef_m[0]
        ref = _is_gps_200_position(values, _sow(t_sys, week0), mu, we, sat in ("C01",))
        assert np.linalg.norm(got - ref) < 1e-3, (sat, offset_s)
