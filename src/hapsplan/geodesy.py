"""WGS-84 geodesy: geodetic <-> ECEF <-> local east-north-up, and look angles.

The formulas and their checks are in ``docs/theory.md`` §1.

Conventions
-----------
* Arrays are ``(..., 3)`` with the coordinate on the last axis and broadcast over the
  leading axes (receivers x sources x candidates).
* Geodetic coordinates are ``lla_deg``: latitude [deg], longitude [deg], height above the
  WGS-84 ellipsoid [m] (named ``lla`` although the last entry is metres).
* ECEF is WGS-84 Earth-centred Earth-fixed [m]; ENU is the local east-north-up frame of a
  geodetic origin (geodetic, not geocentric, latitude) [m].
* Azimuth is clockwise from true north in [0, 360) deg; elevation is from the local
  horizontal plane in [-90, 90] deg.

References
----------
.. [1] National Imagery and Mapping Agency, "Department of Defense World Geodetic System 1984,"
       NIMA TR8350.2, 3rd ed., 2000.
.. [2] T. Takasu, RTKLIB: an open source program package for GNSS positioning, ``src/rtkcmn.c``:
       ``pos2ecef``, ``ecef2pos``, ``xyz2enu``, ``satazel``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan.constants import WGS84_A_M, WGS84_E2

__all__ = [
    "lla_to_ecef",
    "ecef_to_lla",
    "enu_rotation",
    "ecef_to_enu",
    "enu_to_ecef",
    "lla_to_enu",
    "enu_to_lla",
    "look_angles",
    "enu_look_angles",
    "above_elevation_mask",
    "elevation_mask",
    "sin_elevation",
]


def lla_to_ecef(lla_deg: ArrayLike) -> NDArray[np.float64]:
    """Convert geodetic coordinates to ECEF.

    Parameters
    ----------
    lla_deg : (..., 3) float
        Latitude [deg], longitude [deg], ellipsoidal height [m].

    Returns
    -------
    (..., 3) float
        ECEF position [m].
    """
    lla = np.asarray(lla_deg, dtype=float)
    lat = np.radians(lla[..., 0])
    lon = np.radians(lla[..., 1])
    h = lla[..., 2]
    sin_lat = np.sin(lat)
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sin_lat**2)
    x = (n + h) * np.cos(lat) * np.cos(lon)
    y = (n + h) * np.cos(lat) * np.sin(lon)
    z = (n * (1.0 - WGS84_E2) + h) * sin_lat
    return np.stack([x, y, z], axis=-1)


def ecef_to_lla(ecef_m: ArrayLike) -> NDArray[np.float64]:
    """Convert ECEF positions to geodetic coordinates.

    Uses the fixed-point iteration of RTKLIB ``ecef2pos`` [2]_, run to convergence
    (better than 1e-9 m in height anywhere outside the Earth's core).

    Parameters
    ----------
    ecef_m : (..., 3) float
        ECEF position [m].

    Returns
    -------
    (..., 3) float
        Latitude [deg], longitude [deg], ellipsoidal height [m].
    """
    p = np.asarray(ecef_m, dtype=float)
    x, y, z0 = p[..., 0], p[..., 1], p[..., 2]
    r2 = x**2 + y**2
    z = z0.copy()  # p[..., 2] is an array (0-d for a single point)
    v = np.full_like(z, WGS84_A_M)  # pragma: no mutate (§2.3-6)
    for _ in range(40):  # pragma: no mutate (§2.3-3)
        sin_p = z / np.sqrt(r2 + z**2)
        v = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sin_p**2)
        z_next = z0 + v * WGS84_E2 * sin_p
        done = bool((np.abs(z_next - z) < 1e-6).all())  # pragma: no mutate (§2.3-3)
        z = z_next
        if done:
            break
    lat = np.arctan2(z, np.sqrt(r2))
    lon = np.arctan2(y, x)
    h = np.sqrt(r2 + z**2) - v
    return np.stack([np.degrees(lat), np.degrees(lon), h], axis=-1)


def enu_rotation(lat_deg: ArrayLike, lon_deg: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix from ECEF to local ENU axes at a geodetic position.

    Parameters
    ----------
    lat_deg, lon_deg : (...) float
        Geodetic latitude and longitude of the frame origin [deg].

    Returns
    -------
    (..., 3, 3) float
        ``R`` with ``enu = R @ (ecef - ecef_origin)``; rows are the east, north and up unit
        vectors in ECEF.
    """
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    zero = np.zeros_like(sl)
    east = np.stack([-so, co, zero], axis=-1)
    north = np.stack([-sl * co, -sl * so, cl], axis=-1)
    up = np.stack([cl * co, cl * so, sl], axis=-1)
    return np.stack([east, north, up], axis=-2)


def ecef_to_enu(ecef_m: ArrayLike, origin_lla_deg: ArrayLike) -> NDArray[np.float64]:
    """Express ECEF positions in the ENU frame of a geodetic origin.

    Parameters
    ----------
    ecef_m : (..., 3) float
        ECEF positions [m].
    origin_lla_deg : (3,) float
        Frame origin: latitude [deg], longitude [deg], height [m].

    Returns
    -------
    (..., 3) float
        East, north, up [m].
    """
    origin = np.asarray(origin_lla_deg, dtype=float)  # pragma: no mutate (§2.3-1)
    rot = enu_rotation(origin[0], origin[1])
    d = np.asarray(ecef_m, dtype=float) - lla_to_ecef(origin)  # pragma: no mutate (§2.3-1)
    return d @ rot.T


def enu_to_ecef(enu_m: ArrayLike, origin_lla_deg: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`ecef_to_enu`.

    Parameters
    ----------
    enu_m : (..., 3) float
        East, north, up [m] in the frame of ``origin_lla_deg``.
    origin_lla_deg : (3,) float
        Frame origin: latitude [deg], longitude [deg], height [m].

    Returns
    -------
    (..., 3) float
        ECEF positions [m].
    """
    origin = np.asarray(origin_lla_deg, dtype=float)  # pragma: no mutate (§2.3-1)
    rot = enu_rotation(origin[0], origin[1])
    return np.asarray(enu_m, dtype=float) @ rot + lla_to_ecef(origin)  # pragma: no mutate (§2.3-1)


def lla_to_enu(lla_deg: ArrayLike, origin_lla_deg: ArrayLike) -> NDArray[np.float64]:
    """Geodetic coordinates to ENU about ``origin_lla_deg`` [m]."""
    return ecef_to_enu(lla_to_ecef(lla_deg), origin_lla_deg)


def enu_to_lla(enu_m: ArrayLike, origin_lla_deg: ArrayLike) -> NDArray[np.float64]:
    """ENU about ``origin_lla_deg`` [m] to geodetic coordinates (deg, deg, m)."""
    return ecef_to_lla(enu_to_ecef(enu_m, origin_lla_deg))


def _angles_from_enu(d_enu: NDArray[np.float64]) -> NDArray[np.float64]:
    e, n, u = d_enu[..., 0], d_enu[..., 1], d_enu[..., 2]
    horizontal2 = e**2 + n**2
    rng = np.sqrt(horizontal2 + u**2)
    # RTKLIB convention: azimuth 0 when the source is (numerically) at the zenith.
    az = np.degrees(np.arctan2(e, n)) % 360.0
    zenith = horizontal2 < 1e-12  # pragma: no mutate (§2.3-2)
    az = np.where(zenith | (az >= 360.0), 0.0, az)  # -0.0 % 360 can round to 360
    # |u| <= rng exactly (a correctly rounded square root), so u / rng needs no clip; a zero
    # displacement gives 0 / 0, NaN, without a warning.
    with np.errstate(invalid="ignore"):  # pragma: no mutate (§2.3-13)
        el = np.degrees(np.arcsin(u / rng))
    return np.stack([az, el, rng], axis=-1)


def look_angles(rx_ecef_m: ArrayLike, src_ecef_m: ArrayLike) -> NDArray[np.float64]:
    """Azimuth, elevation and range of sources as seen from receivers.

    Each receiver uses its own geodetic up (not the region centre's).

    Parameters
    ----------
    rx_ecef_m : (N, 3) float
        Receiver ECEF positions [m].
    src_ecef_m : (M, 3) float
        Source (satellite or HAPS) ECEF positions [m].

    Returns
    -------
    (N, M, 3) float
        Azimuth [deg], elevation [deg], range [m].
    """
    rx = np.atleast_2d(np.asarray(rx_ecef_m, dtype=float))  # pragma: no mutate (§2.3-1)
    src = np.atleast_2d(np.asarray(src_ecef_m, dtype=float))  # pragma: no mutate (§2.3-1)
    rx_lla = ecef_to_lla(rx)
    rot = enu_rotation(rx_lla[:, 0], rx_lla[:, 1])  # (N, 3, 3)
    d = src[None, :, :] - rx[:, None, :]  # (N, M, 3)
    d_enu = np.einsum("nij,nmj->nmi", rot, d)  # pragma: no mutate (§2.3-7)
    return _angles_from_enu(d_enu)


def enu_look_angles(d_enu_m: ArrayLike) -> NDArray[np.float64]:
    """Azimuth, elevation and range of ENU displacement vectors.

    Parameters
    ----------
    d_enu_m : (..., 3) float
        Source minus receiver in one ENU frame [m].

    Returns
    -------
    (..., 3) float
        Azimuth [deg], elevation [deg], range [m] in that frame.
    """
    return _angles_from_enu(np.asarray(d_enu_m, dtype=float))


def above_elevation_mask(
    unit_to_source: ArrayLike, receiver_up: ArrayLike, mask_deg: float
) -> NDArray[np.bool_]:
    """Whether each source is at or above the elevation mask of each receiver.

    The one elevation-mask rule of hapsplan: every caller (satellites and HAPS in
    :class:`hapsplan.scenario.Scenario`, :func:`elevation_mask`,
    :func:`hapsplan.orbits.visible_mask`) goes through it. A source is kept when
    ``sin(el) = u . up >= sin(mask_deg)``, with ``up`` the receiver's own geodetic up (not
    the frame origin's; ``docs/theory.md`` §2), so a source exactly on the mask is kept.

    Parameters
    ----------
    unit_to_source : (..., N, M, 3) float
        Unit vectors from each of ``N`` receivers to each of ``M`` sources [-], in any
        Cartesian frame (ECEF, or a local ENU frame); leading axes (candidates) broadcast.
    receiver_up : (N, 3) float
        Each receiver's geodetic up, a unit vector in the same frame [-].
    mask_deg : float
        Elevation mask [deg].

    Returns
    -------
    (..., N, M) bool
        True where the source's elevation is at least ``mask_deg``.
    """
    # pragma: no mutate start (§2.3-1)
    u = np.asarray(unit_to_source, dtype=float)
    up = np.asarray(receiver_up, dtype=float)[:, None, :]  # (N, 1, 3), against (..., N, M)
    # pragma: no mutate end
    sin_el = sin_elevation(u[..., 0], u[..., 1], u[..., 2], up[..., 0], up[..., 1], up[..., 2])
    return sin_el >= np.sin(np.radians(mask_deg))


def sin_elevation(
    ux: ArrayLike, uy: ArrayLike, uz: ArrayLike, up_x: ArrayLike, up_y: ArrayLike, up_z: ArrayLike
) -> NDArray[np.float64]:
    """``sin(el) = u . up`` of unit vectors given coordinate by coordinate (broadcast).

    The rule of :func:`above_elevation_mask`, for callers that keep each coordinate in an
    array of its own. The products are added as ``(ux upx + uz upz) + uy upy``, the order in
    which ``np.einsum`` adds a contiguous length-3 axis (the formula this rule was first
    written with), so every elevation comes out as it did (``tests/test_fast_paths.py``).

    Parameters
    ----------
    ux, uy, uz : (...) float
        Coordinates of the unit vectors towards the sources [-].
    up_x, up_y, up_z : (...) float
        Coordinates of each receiver's geodetic up in the same frame [-].

    Returns
    -------
    (...) float
        Sine of the elevation [-].
    """
    return (np.multiply(ux, up_x) + np.multiply(uz, up_z)) + np.multiply(uy, up_y)


def elevation_mask(
    rx_ecef_m: ArrayLike, src_ecef_m: ArrayLike, mask_deg: float
) -> NDArray[np.bool_]:
    """Whether each source is at or above the elevation mask of each receiver (ECEF input).

    :func:`above_elevation_mask` on ECEF positions: each receiver's up is its geodetic up at
    its own latitude and longitude (:func:`ecef_to_lla`).

    Parameters
    ----------
    rx_ecef_m : (N, 3) or (3,) float
        Receiver ECEF positions [m].
    src_ecef_m : (M, 3) or (3,) float
        Source ECEF positions [m].
    mask_deg : float
        Elevation mask [deg].

    Returns
    -------
    (N, M) bool
        ``el >= mask_deg``, the geometric elevation (no refraction, no terrain).
    """
    rx = np.atleast_2d(np.asarray(rx_ecef_m, dtype=float))  # pragma: no mutate (§2.3-1)
    src = np.atleast_2d(np.asarray(src_ecef_m, dtype=float))  # pragma: no mutate (§2.3-1)
    rx_lla = ecef_to_lla(rx)
    up = enu_rotation(rx_lla[:, 0], rx_lla[:, 1])[:, 2]  # (N, 3) ECEF
    d = src[None, :, :] - rx[:, None, :]  # (N, M, 3)
    rng = np.sqrt(np.einsum("nmj,nmj->nm", d, d))  # pragma: no mutate (§2.3-7)
    unit = d / np.where(rng > 0.0, rng, 1.0)[..., None]  # pragma: no mutate (§2.3-6)
    return above_elevation_mask(unit, up, mask_deg)
