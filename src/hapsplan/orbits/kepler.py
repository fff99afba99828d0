"""Keplerian orbit propagation shared by the almanac and broadcast-ephemeris sources.

The almanac model is IS-GPS-200 Table 20-IV without the harmonic corrections [1]_; the
broadcast model is the full table (Delta n, IDOT, Omega dot and the six harmonic terms), with
the BeiDou GEO rotation of the BDS ICD [2]_ (``docs/orbits.md``, section "Kepler models").

References
----------
.. [1] IS-GPS-200, "Navstar GPS Space Segment / Navigation User Interfaces", Table 20-IV.
.. [2] BeiDou Navigation Satellite System Signal In Space ICD, B1I, version 3.0, 2019, 5.2.4.12.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from hapsplan.constants import GPS_MU_M3_S2, OMEGA_EARTH_RAD_S

#: Newton iterations for Kepler's equation. From E0 = M (e < 0.8) or +-pi (e >= 0.8) the
#: residual is at the 1e-16 rad floor after <= 9 iterations for every e <= 0.95. A fixed count
#: keeps the solution identical element by element whatever the array shape.
KEPLER_ITERATIONS = 10
#: Largest eccentricity accepted from an almanac or a broadcast record [-].
MAX_ECCENTRICITY = 0.95

#: BeiDou GEO orbit-plane tilt used by the broadcast algorithm [rad] (-5 deg, [2]_).
BDS_GEO_TILT_RAD = math.radians(-5.0)


def solve_kepler(mean_anomaly_rad: NDArray, e: NDArray) -> NDArray[np.float64]:
    """Eccentric anomaly E from E - e sin E = M, elementwise (Newton, fixed iterations) [rad]."""
    m = np.remainder(np.asarray(mean_anomaly_rad, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    e = np.broadcast_to(np.asarray(e, dtype=float), m.shape)
    ecc_anom = np.where(e < 0.8, m, np.where(m < 0.0, -np.pi, np.pi))
    for _ in range(KEPLER_ITERATIONS):
        ecc_anom = ecc_anom - (ecc_anom - e * np.sin(ecc_anom) - m) / (1.0 - e * np.cos(ecc_anom))
    return ecc_anom


def plane_to_ecef(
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


def almanac_ecef(el: Mapping[str, NDArray], tk_s: NDArray) -> NDArray[np.float64]:
    """Almanac orbit (Table 20-IV without harmonics [1]_) at ``tk_s`` from toa, (..., 3) [m].

    ``el`` holds ``sqrt_a``, ``e``, ``m0_rad``, ``arg_perigee_rad``, ``i_rad``,
    ``omega0_rad``, ``omega_dot_rad_s`` and ``toa_s`` (seconds of week), broadcastable
    against ``tk_s``.
    """
    a_m = el["sqrt_a"] ** 2
    n0 = np.sqrt(GPS_MU_M3_S2 / a_m**3)
    ecc_anom = solve_kepler(el["m0_rad"] + n0 * tk_s, el["e"])
    e = el["e"]
    nu = np.arctan2(np.sqrt(1.0 - e**2) * np.sin(ecc_anom), np.cos(ecc_anom) - e)
    u = nu + el["arg_perigee_rad"]
    r = a_m * (1.0 - e * np.cos(ecc_anom))
    node = (
        el["omega0_rad"]
        + (el["omega_dot_rad_s"] - OMEGA_EARTH_RAD_S) * tk_s
        - OMEGA_EARTH_RAD_S * el["toa_s"]
    )
    return plane_to_ecef(r, u, np.broadcast_to(el["i_rad"], tk_s.shape), node)


def broadcast_ecef(v: Mapping[str, NDArray], tk_s: NDArray, geo: NDArray) -> NDArray:
    """Full broadcast-ephemeris model (Table 20-IV [1]_; BDS GEO per [2]_), (..., 3) [m].

    ``v`` holds per-element Kepler fields plus ``mu`` and ``omega_e``; ``geo`` flags BeiDou GEO.
    """
    a_m = v["sqrt_a"] ** 2
    n = np.sqrt(v["mu"] / a_m**3) + v["delta_n_rad_s"]
    e = v["e"]
    ecc_anom = solve_kepler(v["m0_rad"] + n * tk_s, e)
    nu = np.arctan2(np.sqrt(1.0 - e**2) * np.sin(ecc_anom), np.cos(ecc_anom) - e)
    phi = nu + v["arg_perigee_rad"]
    sin2, cos2 = np.sin(2.0 * phi), np.cos(2.0 * phi)
    u = phi + v["cus_rad"] * sin2 + v["cuc_rad"] * cos2
    r = a_m * (1.0 - e * np.cos(ecc_anom)) + v["crs_m"] * sin2 + v["crc_m"] * cos2
    inc = v["i0_rad"] + v["cis_rad"] * sin2 + v["cic_rad"] * cos2 + v["idot_rad_s"] * tk_s
    we = v["omega_e"]
    node_meo = v["omega0_rad"] + (v["omega_dot_rad_s"] - we) * tk_s - we * v["toe_sow_s"]
    node_geo = v["omega0_rad"] + v["omega_dot_rad_s"] * tk_s - we * v["toe_sow_s"]
    pos = plane_to_ecef(r, u, inc, np.where(geo, node_geo, node_meo))
    # BeiDou GEO: elements refer to a frame tilted by -5 deg about x and frozen at toe;
    # rotate R_Z(omega_e tk) R_X(-5 deg).
    c5, s5 = math.cos(BDS_GEO_TILT_RAD), math.sin(BDS_GEO_TILT_RAD)
    x1 = pos[..., 0]
    y1 = c5 * pos[..., 1] + s5 * pos[..., 2]
    z1 = -s5 * pos[..., 1] + c5 * pos[..., 2]
    ct, st = np.cos(we * tk_s), np.sin(we * tk_s)
    rotated = np.stack([ct * x1 + st * y1, -st * x1 + ct * y1, z1], axis=-1)
    return np.where(geo[..., None], rotated, pos)
