"""2.5D extrusion: footprint polygons to vertical prisms (walls and roofs) as triangles."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

__all__ = ["MIN_FOOTPRINT_AREA_M2", "clean_polygons", "extrude_prisms"]

#: Ring vertices closer than this are merged before extrusion [m].
_DEDUP_TOLERANCE_M = 1.0e-4
#: Footprint polygons smaller than this are dropped [m^2].
MIN_FOOTPRINT_AREA_M2 = 1.0e-3


def clean_polygons(polygons: Iterable[Any]) -> tuple[list[shapely.Polygon], list[int]]:
    """Valid, CCW-oriented polygons with no repeated vertices, and their input index.

    Parameters
    ----------
    polygons : iterable of shapely geometries
        Footprints in the ENU plane [m]; invalid ones are repaired with ``make_valid`` and
        multi-part ones split.

    Returns
    -------
    polygons : list of shapely.Polygon
        The parts with an area above :data:`MIN_FOOTPRINT_AREA_M2`.
    index : list of int
        For each part, the index of the input geometry it came from.
    """
    geoms = np.asarray(list(polygons), dtype=object)
    if geoms.size == 0:
        return [], []
    geoms = shapely.remove_repeated_points(geoms, _DEDUP_TOLERANCE_M)
    bad = ~shapely.is_valid(geoms)
    if np.any(bad):
        geoms[bad] = shapely.make_valid(geoms[bad])
    parts, index = shapely.get_parts(geoms, return_index=True)
    # make_valid can return collections that nest polygons one level deeper.
    parts2, index2 = shapely.get_parts(parts, return_index=True)
    parts, index = parts2, index[index2]
    keep = (shapely.get_type_id(parts) == 3) & (shapely.area(parts) > MIN_FOOTPRINT_AREA_M2)
    parts = shapely.orient_polygons(parts[keep], exterior_cw=False)
    return list(parts), [int(i) for i in index[keep]]


def extrude_prisms(
    footprints: Sequence[shapely.Polygon], base_m: ArrayLike, heights_m: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Triangle mesh of vertical prisms over 2.5D footprints (walls and roofs, no floors).

    Parameters
    ----------
    footprints : sequence of shapely.Polygon
        Valid polygons in the ENU plane [m], holes allowed; exterior counter-clockwise.
    base_m, heights_m : (K,) float
        Bottom (ENU up) and height of each prism [m].

    Returns
    -------
    vertices : (V, 3) float
        A bottom and a top copy of every ring vertex [m].
    faces : (F, 3) int
        Two triangles per ring edge (walls, outward normals) followed by the roof
        triangles (constrained Delaunay triangulation of each footprint with its holes,
        normals up). ``F = 2 E + sum_k (n_k + 2 h_k - 2)`` for ``n_k`` ring vertices and
        ``h_k`` holes.
    """
    polys = np.asarray(list(footprints), dtype=object)
    base = np.asarray(base_m, dtype=np.float64).reshape(-1)
    height = np.asarray(heights_m, dtype=np.float64).reshape(-1)
    if len(polys) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    rings, ring_poly = shapely.get_rings(polys, return_index=True)
    coords, ring_of = shapely.get_coordinates(rings, return_index=True)
    # Drop each ring's closing vertex.
    last = np.r_[ring_of[1:] != ring_of[:-1], True]
    coords, ring_of = coords[~last], ring_of[~last]
    k = len(coords)
    vpoly = ring_poly[ring_of]
    bottom = np.column_stack([coords, base[vpoly]])
    top = np.column_stack([coords, base[vpoly] + height[vpoly]])
    vertices = np.vstack([bottom, top])
    # Walls: each vertex i to the next vertex of its ring.
    idx = np.arange(k)
    ring_start = np.r_[0, np.flatnonzero(ring_of[1:] != ring_of[:-1]) + 1]
    ring_first = np.repeat(ring_start, np.diff(np.r_[ring_start, k]))
    nxt = np.where(np.r_[ring_of[1:] != ring_of[:-1], True], ring_first, idx + 1)
    walls = np.concatenate(
        [
            np.column_stack([idx, nxt, nxt + k]),
            np.column_stack([idx, nxt + k, idx + k]),
        ]
    )
    walls = walls.reshape(2, k, 3).transpose(1, 0, 2).reshape(-1, 3)
    # Roofs: triangulate, then map triangle corners back to the top ring vertices.
    tris = shapely.constrained_delaunay_triangles(polys)
    # The corners straight from the collections (four per closed triangle, in order): the
    # same floats as through the triangles as objects, without creating one per triangle.
    tri_coords, tri_of = shapely.get_coordinates(tris, return_index=True)
    tri_xy = tri_coords.reshape(-1, 4, 2)[:, :3, :]
    tri_poly = tri_of[::4]
    n_tri = len(tri_xy)
    keys_v = np.column_stack([vpoly.astype(np.float64), coords])
    keys_t = np.column_stack([np.repeat(tri_poly, 3).astype(np.float64), tri_xy.reshape(-1, 2)])
    _, inverse = np.unique(np.vstack([keys_v, keys_t]), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    lut = np.full(inverse.max() + 1, -1, dtype=np.int64)
    lut[inverse[:k]] = idx
    corner = lut[inverse[k:]]
    if np.any(corner < 0):
        # A corner that is not a ring vertex (not produced by GEOS today): add it.
        missing = np.flatnonzero(corner < 0)
        extra_poly = np.repeat(tri_poly, 3)[missing]
        extra = np.column_stack(
            [tri_xy.reshape(-1, 2)[missing], base[extra_poly] + height[extra_poly]]
        )
        corner[missing] = len(vertices) + np.arange(len(missing))
        vertices = np.vstack([vertices, extra])
    roof = corner.reshape(n_tri, 3) + np.where(corner.reshape(n_tri, 3) < k, k, 0)
    # Orient roof triangles counter-clockwise seen from above (normal +up).
    p = vertices[roof]
    cross_z = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (
        p[:, 2, 0] - p[:, 0, 0]
    )
    flip = cross_z < 0
    roof[flip] = roof[flip][:, ::-1]
    return vertices, np.vstack([walls, roof]).astype(np.int64)
