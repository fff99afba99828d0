"""The ground of a city: a terrain mesh from a DEM, ground triangles, heights on the ground.

A city's ground is the set of its triangles flagged as ground (``City.ground_face``): the
terrain shapes a Mitsuba/Sionna scene names (``ground``, ``terrain``, ...), the
near-horizontal lowest triangles of a mesh, or a terrain mesh built from a digital
elevation model (DEM) under a footprint city. This module

* reads a GeoTIFF DEM with rasterio and triangulates it in the city's ENU frame
  (:func:`load_dem`, a :class:`TerrainMesh`);
* flags the ground triangles of a mesh (:func:`ground_faces`);
* answers, vectorised over points, where the ground is and what stands on it
  (:class:`GroundModel`: ground height under a point, roof above a point).

``docs/city.md`` §4 states the rules: the DEM's heights are placed in the city's vertical
datum like the ground elevation of a footprint file, a building stands on the lowest
terrain point under its footprint, and receivers stand on the ground surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from hapsplan.city.errors import CityError
from hapsplan.city.files import check_origin
from hapsplan.geodesy import lla_to_enu

__all__ = [
    "GROUND_BAND_M",
    "MAX_DEM_NODES",
    "TerrainMesh",
    "GroundModel",
    "load_dem",
    "ground_faces",
    "footprint_base_m",
]

#: Triangles that are near-horizontal (|n_z| >= cos 10 deg) and within this height of the
#: mesh's lowest point count as ground in a mesh without named ground shapes [m] (the same
#: band :mod:`hapsplan.city.shadow` leaves out of the footprints).
GROUND_BAND_M = 1.0
#: Largest number of DEM nodes triangulated; a larger crop is thinned by a whole-number
#: stride in both directions, and the stride is stated in the terrain's source line.
MAX_DEM_NODES = 1_000_000
#: Height above the highest vertex from which rays are cast down onto the ground [m].
_CAST_HEADROOM_M = 10.0


@dataclass(frozen=True, eq=False)
class TerrainMesh:
    """A terrain surface as triangles in the ENU frame of ``origin_lla``.

    Attributes
    ----------
    vertices_enu_m : (V, 3) float
        Terrain nodes, east/north/up [m].
    faces : (F, 3) int
        Triangles (vertex indices), F > 0.
    origin_lla : (3,) float
        Frame origin: latitude [deg], longitude [deg], height [m].
    source : str
        Where the terrain came from (file, CRS, grid and stride).
    """

    vertices_enu_m: np.ndarray
    faces: np.ndarray
    origin_lla: np.ndarray
    source: str


def load_dem(
    path: str | Path,
    origin_lla: ArrayLike,
    *,
    bounds_enu_m: ArrayLike | None = None,
    max_nodes: int = MAX_DEM_NODES,
) -> TerrainMesh:
    """Triangulate a GeoTIFF digital elevation model in the ENU frame of ``origin_lla``.

    Each pixel is a node at its centre with the pixel's elevation; each square of four
    valid neighbouring nodes gives two triangles (no-data pixels leave holes). The nodes'
    horizontal coordinates are transformed from the raster's CRS to latitude/longitude
    with pyproj, and the elevations are taken as heights in the city's vertical datum, as
    footprint files' ground elevations are (``docs/city.md`` §4), so
    ``ENU up = elevation - origin height`` up to Earth curvature.

    Parameters
    ----------
    path : str or Path
        GeoTIFF (any single-band raster rasterio reads) with a CRS; band 1 is read.
    origin_lla : (3,) float
        City frame origin (deg, deg, m).
    bounds_enu_m : (4,) float, optional
        ``(east_min, north_min, east_max, north_max)`` [m]: only the pixels whose centres
        fall in this box (transformed to the raster's CRS, plus one pixel) are read.
    max_nodes : int
        Largest number of nodes; larger crops are thinned by a whole-number stride.

    Returns
    -------
    TerrainMesh

    Raises
    ------
    CityError
        rasterio not installed, missing or unreadable file, no CRS, or fewer than one
        square of valid pixels in the box.
    """
    try:
        import rasterio
        import rasterio.windows
    except ImportError as exc:  # pragma: no cover - the test extra installs rasterio
        raise CityError(f"terrain file {path} needs rasterio (install hapsplan[terrain])") from exc
    from pyproj import Transformer

    path = Path(path)
    origin = check_origin(origin_lla, f"terrain file {path}")
    if not path.is_file():
        raise CityError(f"terrain file {path} does not exist")
    try:
        with rasterio.open(path) as ds:
            if ds.crs is None:
                raise CityError(f"terrain file {path} has no coordinate reference system")
            to_ll = Transformer.from_crs(ds.crs, "EPSG:4326", always_xy=True)
            window = None
            if bounds_enu_m is not None:
                window = _window(ds, to_ll, np.asarray(bounds_enu_m, float), origin)
            z = ds.read(1, window=window, masked=True).astype(np.float64)
            transform = ds.window_transform(window) if window is not None else ds.transform
            crs_name = ds.crs.to_string()
    except CityError:
        raise
    except Exception as exc:
        raise CityError(f"terrain file {path} could not be read as a DEM ({exc})") from exc
    valid = ~np.ma.getmaskarray(z) & np.isfinite(np.ma.getdata(z))
    z = np.ma.getdata(z)
    stride = max(1, math.ceil(math.sqrt(z.size / max_nodes)))
    rows = np.arange(0, z.shape[0], stride)
    cols = np.arange(0, z.shape[1], stride)
    z, valid = z[np.ix_(rows, cols)], valid[np.ix_(rows, cols)]
    if z.shape[0] < 2 or z.shape[1] < 2:
        raise CityError(f"terrain file {path} has fewer than 2 x 2 pixels over the city")
    cc, rr = np.meshgrid(cols + 0.5, rows + 0.5)
    t = transform  # affine: x = a col + b row + c, y = d col + e row + f
    x = t.a * cc.ravel() + t.b * rr.ravel() + t.c
    y = t.d * cc.ravel() + t.e * rr.ravel() + t.f
    lon, lat = to_ll.transform(x, y)
    lla = np.column_stack([lat, lon, z.ravel()])
    keep = valid.ravel()
    lla[~keep, 2] = 0.0
    v = lla_to_enu(lla, origin)
    nr, nc = z.shape
    idx = np.arange(nr * nc).reshape(nr, nc)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    cell_ok = keep[a] & keep[b] & keep[c] & keep[d]
    a, b, c, d = a[cell_ok], b[cell_ok], c[cell_ok], d[cell_ok]
    faces = np.concatenate([np.column_stack([a, c, b]), np.column_stack([b, c, d])])
    if len(faces) == 0:
        raise CityError(f"terrain file {path} has no square of valid pixels over the city")
    used, faces = np.unique(faces, return_inverse=True)
    faces = faces.reshape(-1, 3)
    return TerrainMesh(
        vertices_enu_m=v[used],
        faces=faces.astype(np.int64),
        origin_lla=origin,
        source=f"dem:{path} ({crs_name}, {nr} x {nc} nodes, stride {stride})",
    )


def _window(ds, to_ll, bounds: NDArray[np.float64], origin: NDArray[np.float64]):
    """The raster window holding the ENU box ``bounds`` (plus one pixel each side)."""
    import rasterio.windows

    from hapsplan.geodesy import enu_to_lla

    x0, y0, x1, y1 = bounds
    e, n = np.meshgrid(np.linspace(x0, x1, 9), np.linspace(y0, y1, 9))
    lla = enu_to_lla(np.column_stack([e.ravel(), n.ravel(), np.zeros(e.size)]), origin)
    x, y = to_ll.transform(lla[:, 1], lla[:, 0], direction="INVERSE")
    win = rasterio.windows.from_bounds(
        float(np.min(x)), float(np.min(y)), float(np.max(x)), float(np.max(y)), ds.transform
    )
    col0, row0 = math.floor(win.col_off) - 1, math.floor(win.row_off) - 1
    col1 = math.ceil(win.col_off + win.width) + 1
    row1 = math.ceil(win.row_off + win.height) + 1
    full = rasterio.windows.Window(0, 0, ds.width, ds.height)
    try:
        return rasterio.windows.Window(col0, row0, col1 - col0, row1 - row0).intersection(full)
    except rasterio.errors.WindowError as exc:
        raise CityError(f"terrain file {ds.name} does not cover the city") from exc


def ground_faces(
    vertices_enu_m: NDArray[np.float64], faces: NDArray[np.int64], named: NDArray[np.bool_]
) -> NDArray[np.bool_]:
    """Which triangles of a mesh are ground.

    The triangles of shapes named as ground or terrain (``named``), and the triangles
    that are near-horizontal (within 10 deg of flat) and within :data:`GROUND_BAND_M`
    of the lowest vertex (the floor of a mesh without named ground).

    Parameters
    ----------
    vertices_enu_m : (V, 3) float
        Vertices [m].
    faces : (F, 3) int
        Triangles.
    named : (F,) bool
        Triangles of shapes whose name says ground or terrain.

    Returns
    -------
    (F,) bool
    """
    if len(faces) == 0:
        return np.zeros(0, dtype=bool)
    tri = vertices_enu_m[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(n, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        nz = np.abs(n[:, 2]) / area2
    flat_low = (nz >= math.cos(math.radians(10.0))) & (
        tri[:, :, 2].max(axis=1) <= vertices_enu_m[:, 2].min() + GROUND_BAND_M
    )
    return np.asarray(named, dtype=bool) | flat_low


class GroundModel:
    """Vertical ray casts against a city's ground and its buildings (Embree).

    Parameters
    ----------
    vertices_enu_m : (V, 3) float
        City mesh vertices [m].
    faces : (F, 3) int
        City mesh triangles.
    ground_face : (F,) bool
        True for ground triangles; the others are buildings.

    Notes
    -----
    Heights are exact in float64: Embree (float32) finds which ground triangle lies under
    a point, and the height is the triangle's plane evaluated at the point.
    """

    def __init__(self, vertices_enu_m: ArrayLike, faces: ArrayLike, ground_face: ArrayLike) -> None:
        v = np.asarray(vertices_enu_m, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        g = np.asarray(ground_face, dtype=bool).reshape(-1)
        self._ground_tri = v[f[g]]
        self.top_m = float(v[:, 2].max()) + _CAST_HEADROOM_M if len(v) else 0.0
        # (scene, mesh) pairs: each Embree mesh must live as long as its scene.
        self._ground_pair = _scene(v, f[g])
        self._building_pair = _scene(v, f[~g])
        self._ground = self._ground_pair[0]
        self._building = self._building_pair[0]
        self.has_ground = bool(g.any())

    def ground_height_m(self, xy_enu_m: ArrayLike) -> NDArray[np.float64]:
        """Height of the highest ground surface under each point [m].

        Parameters
        ----------
        xy_enu_m : (N, 2) float
            East, north [m].

        Returns
        -------
        (N,) float
            ENU up of the ground [m]; NaN where no ground triangle lies under the point.
        """
        xy = np.asarray(xy_enu_m, dtype=np.float64).reshape(-1, 2)
        out = np.full(len(xy), np.nan)
        if self._ground is None or len(xy) == 0:
            return out
        o = np.column_stack([xy, np.full(len(xy), self.top_m)]).astype(np.float32)
        d = np.broadcast_to(np.array([0.0, 0.0, -1.0], np.float32), o.shape).copy()
        hit = self._ground.run(o, d, query="INTERSECT", output=1)["primID"]
        ok = hit >= 0
        tri = self._ground_tri[hit[ok]]
        out[ok] = _plane_height(tri, xy[ok])
        return out

    def building_above(self, xyz_enu_m: ArrayLike) -> NDArray[np.bool_]:
        """Whether a building triangle lies straight above each point (a roof over it).

        Parameters
        ----------
        xyz_enu_m : (N, 3) float
            Points [m].

        Returns
        -------
        (N,) bool
        """
        p = np.asarray(xyz_enu_m, dtype=np.float64).reshape(-1, 3)
        if self._building is None or len(p) == 0:
            return np.zeros(len(p), dtype=bool)
        o = p.astype(np.float32)
        d = np.broadcast_to(np.array([0.0, 0.0, 1.0], np.float32), o.shape).copy()
        return self._building.run(o, d, query="OCCLUDED") >= 0


def _scene(v: NDArray[np.float64], f: NDArray[np.int64]) -> tuple:
    """An Embree scene of triangles ``f`` and its mesh, or ``(None, None)`` for none."""
    if len(f) == 0:
        return None, None
    from embreex import mesh_construction, rtcore_scene

    scene = rtcore_scene.EmbreeScene()
    mesh = mesh_construction.TriangleMesh(scene, v.astype(np.float32), f.astype(np.int32))
    return scene, mesh


def _plane_height(tri: NDArray[np.float64], xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Height at ``xy`` of the plane through each triangle ``tri`` (K, 3, 3) [m]."""
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    with np.errstate(invalid="ignore", divide="ignore"):
        z = (
            tri[:, 0, 2]
            - (n[:, 0] * (xy[:, 0] - tri[:, 0, 0]) + n[:, 1] * (xy[:, 1] - tri[:, 0, 1])) / n[:, 2]
        )
    return z


def footprint_base_m(
    footprints_enu_m: list[shapely.Polygon], ground: GroundModel, terrain: TerrainMesh
) -> NDArray[np.float64]:
    """The lowest terrain point under each footprint [m]: the base a building stands on.

    The minimum of the terrain surface over the footprint polygon: the surface is linear
    on each triangle, so its minimum over the polygon is at a polygon vertex or at a
    terrain node inside the polygon (or on an edge crossing, whose height lies between
    those of the nodes either side, so it is never lower than both). That is the height
    from which OpenStreetMap measures ``height`` ("from the lowest point at ground
    level") [1].

    Parameters
    ----------
    footprints_enu_m : list of shapely.Polygon
        Footprints [m].
    ground : GroundModel
        The terrain's ground model.
    terrain : TerrainMesh
        The terrain (its nodes inside footprints are taken).

    Returns
    -------
    (K,) float
        Base heights [m]; NaN for a footprint with no terrain under it.

    References
    ----------
    .. [1] OpenStreetMap Wiki, "Key:height," 2024.
    """
    arr = np.asarray(footprints_enu_m, dtype=object)
    coords, owner = shapely.get_coordinates(shapely.get_exterior_ring(arr), return_index=True)
    z = ground.ground_height_m(coords)
    base = np.full(len(arr), np.inf)
    ok = np.isfinite(z)
    np.minimum.at(base, owner[ok], z[ok])
    nodes = terrain.vertices_enu_m
    tree = shapely.STRtree(arr)
    node_idx, fp_idx = tree.query(shapely.points(nodes[:, :2]), predicate="within")
    np.minimum.at(base, fp_idx, nodes[node_idx, 2])
    return np.where(np.isfinite(base), base, np.nan)
