"""Footprints in WGS-84 lon/lat: whether they have an area, and their ENU coordinates."""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import NDArray

from hapsplan.city.extrude import MIN_FOOTPRINT_AREA_M2
from hapsplan.constants import WGS84_A_M
from hapsplan.geodesy import lla_to_enu

__all__ = ["has_area_lonlat", "lonlat_to_enu_xy", "ring_has_area_lonlat"]

#: Metres per degree of arc on a sphere of the WGS-84 semi-major axis [m/deg].
_M_PER_DEG = float(np.radians(WGS84_A_M))


def has_area_lonlat(geoms_ll: NDArray[np.object_]) -> NDArray[np.bool_]:
    """True for lon/lat footprints whose repaired area exceeds ``MIN_FOOTPRINT_AREA_M2``.

    Parameters
    ----------
    geoms_ll : (K,) shapely geometries
        Footprints, x = longitude [deg], y = latitude [deg].

    Returns
    -------
    (K,) bool
        The area [deg^2] of the ``make_valid`` repair, scaled to m^2 with the metres per
        degree at the footprint's latitude (a sphere of radius a, ample for a threshold of
        1e-3 m^2, the one the extrusion drops parts below).
    """
    fixed = shapely.make_valid(geoms_ll)
    lat = np.nan_to_num(shapely.get_y(shapely.centroid(shapely.envelope(geoms_ll))))
    area_m2 = shapely.area(fixed) * _M_PER_DEG**2 * np.cos(np.radians(lat))
    return area_m2 > MIN_FOOTPRINT_AREA_M2


def ring_has_area_lonlat(ring_ll: NDArray[np.float64]) -> bool:
    """True when a closed lon/lat ring (N, 2) [deg] encloses more than 1e-3 m^2 (shoelace).

    The shoelace runs on offsets from the first vertex: on the degrees themselves its two
    dot products (~1e3 deg^2) would cancel to within their rounding (~1e-13 deg^2, some
    1e-3 m^2), the size of the threshold.
    """
    x, y = ring_ll[:, 0] - ring_ll[0, 0], ring_ll[:, 1]
    area_deg2 = 0.5 * abs(float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1])))
    return area_deg2 * _M_PER_DEG**2 * np.cos(np.radians(float(y.mean()))) > MIN_FOOTPRINT_AREA_M2


def lonlat_to_enu_xy(lonlat: NDArray[np.float64], origin: NDArray[np.float64]) -> NDArray:
    """(N, 2) lon/lat [deg], placed at the origin's height, to (N, 2) ENU east/north [m]."""
    lla = np.column_stack([lonlat[:, 1], lonlat[:, 0], np.full(len(lonlat), origin[2])])
    return lla_to_enu(lla, origin)[:, :2]
