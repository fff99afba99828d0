"""Cell-centred grids over the feasible cone in (azimuth, elevation, altitude).

Grid points are the *centres* of a partition of (azimuth, elevation from ``p_c``, geodetic
altitude) into equal cells: azimuths ``(i + phase) 360/n_az``, elevations
``theta_min + (j + 1/2) (90 - theta_min)/n_el``, altitudes ``h_min + (k + 1/2)
(h_max - h_min)/n_alt``. Every grid point is strictly inside ``S`` (no projection needed), the
zenith is never duplicated, and no point sits exactly on ``theta = theta_min``. The last matters
on the Wall Street scenario: a HAPS at exactly 10 deg from ``p_c`` is below the 10 deg mask of
many receivers (each uses its own up), so the objective jumps there by ~4 m, while the
single-HAPS optimum lies just above that visibility cliff, at ~10.03 deg. A uniform grid can
only approach it to within one elevation step, which is why :func:`exhaustive_single` refines
its best cells (halving every side per level).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan import geodesy
from hapsplan.constants import WGS84_A_M, WGS84_E2
from hapsplan.region import HapsRegion

#: Newton tolerance [m] on the geodetic altitude of grid points.
_ALT_TOL_M = 1e-6


def cone_point_enu_m(
    region: HapsRegion, azimuth_deg: ArrayLike, elevation_deg: ArrayLike, alt_m: ArrayLike
) -> NDArray[np.float64]:
    """ENU point [m] seen from ``p_c`` at an azimuth and elevation, at a geodetic altitude.

    The slant range starts from the spherical formula of ``docs/theory.md`` Sec. 7
    (prime-vertical radius at ``p_c``) and is refined by Newton steps on the true geodetic
    altitude along the ray (the gradient of the height is the ellipsoid normal) to ``1e-6`` m.

    Parameters
    ----------
    region : HapsRegion
        Defines the frame (ENU about ``p_c``).
    azimuth_deg, elevation_deg : (...) float
        Direction from ``p_c`` [deg] (azimuth clockwise from north; elevation in (0, 90]).
    alt_m : (...) float
        Geodetic altitude [m] above the WGS-84 ellipsoid, broadcast with the angles.

    Returns
    -------
    (..., 3) float
        Positions in the region ENU frame [m].
    """
    az, el, alt = np.broadcast_arrays(
        np.radians(np.asarray(azimuth_deg, dtype=float)),
        np.radians(np.asarray(elevation_deg, dtype=float)),
        np.asarray(alt_m, dtype=float),
    )
    if np.any(el <= 0.0):
        raise ValueError("elevations must be positive")
    d = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=-1)
    lat, lon, h_c = (float(v) for v in region.center_lla)
    s2 = np.sin(np.radians(lat)) ** 2
    r_c = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s2) + h_c
    sin_el = np.sin(el)
    r_top = r_c - h_c + alt
    t = -r_c * sin_el + np.sqrt((r_c * sin_el) ** 2 + r_top**2 - r_c**2)
    rot = geodesy.enu_rotation(lat, lon)
    for _ in range(30):
        lla = region.to_lla(t[..., None] * d)
        err = lla[..., 2] - alt
        if np.all(np.abs(err) < _ALT_TOL_M):
            break
        up = geodesy.enu_rotation(lla[..., 0], lla[..., 1])[..., 2, :] @ rot.T
        t = t - err / np.sum(up * d, axis=-1)
    return t[..., None] * d


def cone_grid_cell(region: HapsRegion, n_az: int, n_el: int, n_alt: int) -> NDArray[np.float64]:
    """Cell size of :func:`cone_grid`: azimuth [deg], elevation [deg], altitude [m]."""
    return np.array(
        [
            360.0 / n_az,
            (90.0 - region.min_elevation_deg) / n_el,
            (region.alt_max_m - region.alt_min_m) / n_alt,
        ]
    )


def cone_grid(
    region: HapsRegion, n_az: int, n_el: int, n_alt: int, az_phase: float = 0.5
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Cell-centred grid over (azimuth, elevation from ``p_c``, geodetic altitude) of ``S``.

    Parameters
    ----------
    region : HapsRegion
    n_az, n_el, n_alt : int
        Cells along azimuth (360 deg), elevation (``theta_min`` to 90 deg) and altitude
        (``h_min`` to ``h_max``).
    az_phase : float
        Azimuths are ``(i + az_phase) 360 / n_az`` for ``i = 0 .. n_az - 1``; 0.5 gives cell
        centres, other values in ``[0, 1)`` rotate the grid.

    Returns
    -------
    points : (n_az n_el n_alt, 3) float
        ENU positions [m], all inside ``S``.
    angles : (n_az n_el n_alt, 3) float
        Azimuth [deg], elevation [deg], altitude [m] of each point.
    cell : (3,) float
        Cell size: azimuth [deg], elevation [deg], altitude [m].
    """
    n_az, n_el, n_alt = int(n_az), int(n_el), int(n_alt)
    if min(n_az, n_el, n_alt) < 1:
        raise ValueError("grid sizes must be at least 1")
    if not 0.0 <= az_phase < 1.0:
        raise ValueError("az_phase must lie in [0, 1)")
    cell = cone_grid_cell(region, n_az, n_el, n_alt)
    az = (np.arange(n_az) + az_phase) * cell[0]
    el = region.min_elevation_deg + (np.arange(n_el) + 0.5) * cell[1]
    alt = region.alt_min_m + (np.arange(n_alt) + 0.5) * cell[2]
    grid = np.stack(np.meshgrid(az, el, alt, indexing="ij"), axis=-1).reshape(-1, 3)
    return cone_point_enu_m(region, grid[:, 0], grid[:, 1], grid[:, 2]), grid, cell
