"""Footprints of a general mesh: the union of the vertical shadow of its building triangles.

Mesh cities (PLY/OBJ/glTF, Mitsuba scenes) have no footprints of their own; receivers are
sampled outside the footprints (:mod:`hapsplan.receivers`), so they are derived here from
the triangles that are neither named ground nor flat and low.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from numpy.typing import NDArray

from hapsplan.city.extrude import MIN_FOOTPRINT_AREA_M2

__all__ = ["mesh_footprints"]

#: Mesh triangles that are near-horizontal (|n_z| >= cos 10 deg) and within this height of
#: the mesh's lowest point are treated as ground when deriving footprints [m].
_GROUND_BAND_M = 1.0
#: Meshes with more triangles than this get no derived footprints (too slow to union).
_MAX_SHADOW_TRIANGLES = 100_000


def mesh_footprints(
    v: NDArray[np.float64], f: NDArray[np.int64], ground_face: NDArray[np.bool_], notes: list[str]
) -> tuple[tuple[shapely.Polygon, ...], NDArray[np.float64], NDArray[np.float64]]:
    """Footprints of a general mesh: the union of its non-ground triangles' shadows.

    Parameters
    ----------
    v : (V, 3) float
        Vertices, ENU [m].
    f : (F, 3) int
        Triangles.
    ground_face : (F,) bool
        Triangles of shapes named as ground or terrain.
    notes : list of str
        Appended to (in place) with the reason when no footprints can be derived.

    Returns
    -------
    footprints : tuple of shapely.Polygon
        Parts of the shadow union with a positive area, ENU plane [m].
    base_m, heights_m : (K,) float
        Lowest point and vertical extent of the building triangles over each footprint [m].
    """
    if len(f) > _MAX_SHADOW_TRIANGLES:
        notes.append(f"no footprints derived: {len(f)} triangles exceed {_MAX_SHADOW_TRIANGLES}")
        return (), np.zeros(0), np.zeros(0)
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(n, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        nz = np.abs(n[:, 2]) / area2
    z_min = v[:, 2].min()
    flat_low = (nz >= math.cos(math.radians(10.0))) & (
        tri[:, :, 2].max(axis=1) <= z_min + _GROUND_BAND_M
    )
    building = ~(ground_face | flat_low)
    shadow = building & (np.abs(n[:, 2]) > 2.0 * 1e-6)
    if not np.any(shadow):
        notes.append("no footprints derived: the mesh has no non-ground triangles")
        return (), np.zeros(0), np.zeros(0)
    polys = shapely.polygons(tri[shadow][:, :, :2])
    try:
        # Floating-point overlay: about 7x faster than a 0.1 mm snapping grid on a city
        # scene (Sionna's Munich: 1.4 s against 9.9 s for 21,685 triangles here); the grid
        # is kept for the rare input GEOS cannot union exactly.
        union = shapely.union_all(polys)
    except shapely.errors.GEOSException:
        union = shapely.union_all(polys, grid_size=1e-4)
    fps = [
        p
        for p in shapely.get_parts(union)
        if shapely.get_type_id(p) == 3 and p.area > MIN_FOOTPRINT_AREA_M2
    ]
    if not fps:
        notes.append("no footprints derived: the building shadow has no area")
        return (), np.zeros(0), np.zeros(0)
    # Bounding prism of each footprint from the building triangles that touch it.
    b_tri = tri[building]
    boxes = shapely.box(
        b_tri[:, :, 0].min(1), b_tri[:, :, 1].min(1), b_tri[:, :, 0].max(1), b_tri[:, :, 1].max(1)
    )
    tree = shapely.STRtree(boxes)
    fp_idx, tri_idx = tree.query(np.asarray(fps, dtype=object), predicate="intersects")
    lo = np.full(len(fps), np.inf)
    hi = np.full(len(fps), -np.inf)
    np.minimum.at(lo, fp_idx, b_tri[tri_idx, :, 2].min(axis=1))
    np.maximum.at(hi, fp_idx, b_tri[tri_idx, :, 2].max(axis=1))
    height = np.where(hi > lo, hi - lo, 0.0)
    return tuple(fps), lo, height
