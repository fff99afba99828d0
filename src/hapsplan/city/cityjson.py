"""CityJSON 1.x city models (LoD1 and LoD2 solids and surfaces) as one triangle mesh.

CityJSON [1]_ is the JSON encoding of the CityGML data model that many official 3D city
models are published in (e.g. the Dutch 3D BAG). A file holds one shared vertex list of
integers, the affine ``transform`` that turns them into coordinates of the CRS named in
``metadata.referenceSystem``, and ``CityObjects`` whose geometries index that list:
``Solid`` (shells of surfaces), ``MultiSolid``/``CompositeSolid`` (solids),
``MultiSurface``/``CompositeSurface`` (surfaces); a surface is an outer ring and holes.

The file is read with the standard library (the format is plain JSON; the reference
reader ``cjio`` decompresses vertex by vertex in Python and needs a further package to
triangulate). Each surface is projected onto its plane (Newell's normal) and triangulated
with GEOS's constrained Delaunay triangulation through :mod:`shapely`, holes included,
in one vectorised call; triangle corners are mapped back to the file's 3D vertices.

Frames (``docs/city.md``, section 4): the horizontal coordinates go from the file's CRS
(its horizontal part for a compound CRS such as EPSG:7415, RD New + NAP) to WGS-84
longitude and latitude with :mod:`pyproj`; the height stays as the file gives it (NAP,
say) and is placed as if it were an ellipsoidal height at the origin, as for GeoJSON. The
datum offset shifts the whole model and its receivers together.

References
----------
.. [1] H. Ledoux, K. Arroyo Ohori, K. Kumar, B. Dukai, A. Labetski, and S. Vitalis,
   "CityJSON: a compact and easy-to-use encoding of the CityGML data model," *Open
   Geospatial Data, Software and Standards*, vol. 4, art. 4, 2019; CityJSON
   specification 1.1, https://www.cityjson.org/specs/1.1.3/.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from hapsplan.city.errors import CityError
from hapsplan.city.files import check_file, check_origin, default_origin
from hapsplan.city.records import LoadReport, MeshScene, count_skip
from hapsplan.geodesy import ecef_to_lla, lla_to_enu

__all__ = ["is_cityjson", "load_cityjson", "parse_reference_system"]

#: City object types whose geometry stands on the ground as an occluder (buildings and
#: the like); their count is the report's ``loaded``.
_OCCLUDER_TYPES = frozenset(
    {
        "Building",
        "BuildingPart",
        "BuildingInstallation",
        "BuildingConstructiveElement",
        "Bridge",
        "BridgePart",
        "BridgeInstallation",
        "BridgeConstructiveElement",
        "CityFurniture",
        "OtherConstruction",
        "Tunnel",
        "TunnelPart",
        "TunnelInstallation",
    }
)
#: City object types that are the ground: occluders, but flagged ``ground_face``.
_GROUND_TYPES = frozenset(
    {"TINRelief", "Road", "Railway", "TransportSquare", "Waterway", "WaterBody", "LandUse"}
)
#: Geometry types read, and how many levels of nesting lie above a surface.
_SURFACE_DEPTH = {
    "MultiSurface": 1,
    "CompositeSurface": 1,
    "Solid": 2,
    "MultiSolid": 3,
    "CompositeSolid": 3,
}
_EPSG = re.compile(r"EPSG(?:/[^/]*/|::?|:)(\d+)\s*$", re.IGNORECASE)


def is_cityjson(path: str | Path) -> bool:
    """True when ``path`` is a JSON object whose ``type`` is ``"CityJSON"``.

    Reads at most the first 4 kB, so a large GeoJSON file is not parsed twice.
    """
    try:
        with Path(path).open("rb") as fh:
            head = fh.read(4096).decode("utf-8", errors="ignore")
    except OSError:
        return False
    return re.search(r'"type"\s*:\s*"CityJSON"', head) is not None


def parse_reference_system(text: Any, path: Path):
    """The :class:`pyproj.CRS` of a CityJSON ``referenceSystem`` value.

    Accepts the CityJSON 1.1 OGC URL (``https://www.opengis.net/def/crs/EPSG/0/7415``),
    the 1.0 URN (``urn:ogc:def:crs:EPSG::7415``) and ``EPSG:7415``.

    Raises
    ------
    CityError
        Not a string naming an EPSG code that :mod:`pyproj` knows.
    """
    import pyproj

    m = _EPSG.search(text) if isinstance(text, str) else None
    if m is None:
        raise CityError(
            f"city file {path} has a metadata.referenceSystem that names no EPSG code ({text!r})"
        )
    try:
        return pyproj.CRS.from_epsg(int(m.group(1)))
    except pyproj.exceptions.CRSError as exc:
        raise CityError(
            f"city file {path} names an unknown CRS EPSG:{m.group(1)} in metadata.referenceSystem"
        ) from exc


def load_cityjson(
    path: str | Path,
    origin_lla: ArrayLike | None = None,
    *,
    crs: str | None = None,
) -> MeshScene:
    """Load a CityJSON 1.x file as one triangle mesh in the ENU frame of ``origin_lla``.

    Of each city object the geometry of the highest level of detail up to 2.x is read
    (LoD1 blocks, LoD2 roofs); an object with only LoD0 (a footprint without height) or
    no geometry, or whose surfaces all fail to triangulate, is skipped and counted. Terrain
    (``TINRelief``) and ground-level objects (roads, land use, water) are flagged as ground;
    vegetation is left out (named in the notes), and objects whose only geometry is a
    template (``GeometryInstance``) are skipped and counted. A parent whose own geometry is
    only LoD0 (as in the 3D BAG) is represented by its parts.

    Parameters
    ----------
    path : str or Path
        ``.json`` / ``.city.json`` file with ``"type": "CityJSON"``.
    origin_lla : (3,) float, optional
        ENU frame origin; default the centre of the vertices' lon/lat bounding box at 0 m.
    crs : str, optional
        The CRS of the coordinates (e.g. ``"EPSG:28992"``) when the file names none.

    Returns
    -------
    MeshScene
        Triangles of all objects; ``load_report.loaded`` counts building-like root objects
        (a ``BuildingPart`` counts with its parent), ``heights_from_tag`` the same (the
        geometry gives every height).

    Raises
    ------
    CityError
        Missing or invalid JSON, not CityJSON, no ``transform``, no or unknown CRS, no
        ``CityObjects``, indices outside the vertex list, or nothing to triangulate.
    """
    import pyproj

    path = Path(path)
    check_file(path)
    try:
        with path.open("rb") as fh:
            data = json.load(fh)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CityError(f"city file {path} is not valid JSON ({exc})") from exc
    if not isinstance(data, dict) or data.get("type") != "CityJSON":
        raise CityError(f'city file {path} is not CityJSON (no "type": "CityJSON")')
    objects = data.get("CityObjects")
    if not isinstance(objects, dict) or not objects:
        raise CityError(f"city file {path} has no CityObjects")
    transform = data.get("transform")
    try:
        scale = np.asarray(transform["scale"], dtype=np.float64).reshape(3)
        translate = np.asarray(transform["translate"], dtype=np.float64).reshape(3)
    except (TypeError, KeyError, ValueError) as exc:
        raise CityError(
            f"city file {path} has no valid transform (scale and translate, 3 numbers each)"
        ) from exc
    try:
        ints = np.asarray(data.get("vertices"), dtype=np.float64).reshape(-1, 3)
    except (TypeError, ValueError) as exc:
        raise CityError(f"city file {path} has vertices that are not integer triples") from exc
    if len(ints) == 0 or not (np.all(np.isfinite(ints)) and np.all(np.isfinite(scale + translate))):
        raise CityError(f"city file {path} has no vertices or non-finite ones")
    xyz = ints * scale + translate
    if crs is not None:
        try:
            src_crs = pyproj.CRS.from_user_input(crs)
        except pyproj.exceptions.CRSError as exc:
            raise CityError(f"city file {path}: crs {crs!r} is not a known CRS") from exc
    else:
        ref = (data.get("metadata") or {}).get("referenceSystem")
        if ref is None:
            raise CityError(f"city file {path} names no metadata.referenceSystem (give its crs)")
        src_crs = parse_reference_system(ref, path)

    # Surfaces of every object, ground flag, root object per surface.
    skipped: dict[str, int] = {}
    ignored: dict[str, int] = {}
    surfaces: list[list[list[int]]] = []
    surf_ground: list[bool] = []
    surf_root: list[str] = []
    for oid, obj in objects.items():
        kind = obj.get("type") if isinstance(obj, dict) else None
        if kind not in _OCCLUDER_TYPES and kind not in _GROUND_TYPES:
            ignored[str(kind)] = ignored.get(str(kind), 0) + 1
            continue
        geoms = [g for g in obj.get("geometry") or [] if isinstance(g, dict)]
        chosen = _pick_lod(geoms)
        if chosen is None:
            if obj.get("children"):
                continue  # a parent (e.g. with a LoD0 footprint) whose parts carry the solids
            if any(g.get("type") == "GeometryInstance" for g in geoms):
                reason = "geometry template (GeometryInstance) not read"
            elif any(0.0 <= _lod(g) < 1.0 for g in geoms):
                reason = "only LoD0 geometry"
            else:
                reason = "no LoD1/LoD2 geometry"
            count_skip(skipped, reason)
            continue
        for g in chosen:
            for surface in _surfaces(g["boundaries"], _SURFACE_DEPTH[g["type"]]):
                surfaces.append(surface)
                surf_ground.append(kind in _GROUND_TYPES)
                surf_root.append(_root(oid, objects) if kind in _OCCLUDER_TYPES else "")
    if not surfaces:
        raise CityError(f"city file {path} has no LoD1 or LoD2 surface to triangulate")

    flat_idx = np.fromiter((i for s in surfaces for ring in s for i in ring), dtype=np.int64)
    if flat_idx.size == 0 or flat_idx.min() < 0 or flat_idx.max() >= len(xyz):
        raise CityError(f"city file {path} has a surface that indexes a vertex that does not exist")
    tri_v, tri_surface, n_bad = _triangulate(surfaces, xyz)
    ignored_note = f"{n_bad} surfaces without area were not triangulated" if n_bad else ""
    if len(tri_surface) == 0:
        raise CityError(f"city file {path} has no surface with an area")
    # Objects whose surfaces all failed.
    roots_all = {r for r in surf_root if r}
    surf_root_arr = np.asarray(surf_root, dtype=object)
    roots_kept = {r for r in surf_root_arr[np.unique(tri_surface)] if r}
    for _ in roots_all - roots_kept:
        count_skip(skipped, "no surface with an area")

    # Coordinates: horizontal CRS -> WGS-84 lon/lat, height as given; then ENU.
    xyz_used = tri_v.reshape(-1, 3)
    lon, lat, h = _to_lonlat_h(src_crs, xyz_used, path)
    origin = (
        default_origin(lat, lon)
        if origin_lla is None
        else check_origin(origin_lla, f"city file {path}")
    )
    enu = lla_to_enu(np.column_stack([lat, lon, h]), origin)
    faces = np.arange(len(enu), dtype=np.int64).reshape(-1, 3)
    ground_face = np.asarray(surf_ground, dtype=bool)[tri_surface]
    notes = tuple(
        n
        for n in (
            ignored_note,
            ", ".join(f"{c} {k} objects left out" for k, c in sorted(ignored.items())),
        )
        if n
    )
    report = LoadReport(
        loaded=len(roots_kept),
        skipped=skipped,
        heights_from_tag=len(roots_kept),
        notes=notes,
    )
    return MeshScene(
        vertices_enu_m=enu,
        faces=faces,
        ground_face=ground_face,
        origin_lla=origin,
        source=f"cityjson:{path} ({len(roots_kept)} buildings, {len(faces)} triangles)",
        load_report=report,
    )


def _lod(geom: dict) -> float:
    try:
        return float(geom.get("lod", -1))
    except (TypeError, ValueError):
        return -1.0


def _pick_lod(geoms: list[dict]) -> list[dict] | None:
    """The geometries of the highest LoD in [1, 3) with a type this loader reads."""
    usable = [
        g
        for g in geoms
        if g.get("type") in _SURFACE_DEPTH and 1.0 <= _lod(g) < 3.0 and "boundaries" in g
    ]
    if not usable:
        return None
    best = max(_lod(g) for g in usable)
    return [g for g in usable if _lod(g) == best]


def _root(oid: str, objects: dict) -> str:
    """The top-level object of ``oid`` (a BuildingPart counts with its Building)."""
    seen = {oid}
    while True:
        parents = objects.get(oid, {}).get("parents") or []
        if not parents or parents[0] in seen or parents[0] not in objects:
            return oid
        oid = parents[0]
        seen.add(oid)


def _surfaces(boundaries: Any, depth: int) -> Iterator[list[list[int]]]:
    """Each surface (outer ring, holes) of a boundaries array nested ``depth`` deep."""
    if depth == 1:
        for surface in boundaries or []:
            if isinstance(surface, list) and surface and isinstance(surface[0], list):
                yield surface
        return
    for item in boundaries or []:
        if isinstance(item, list):
            yield from _surfaces(item, depth - 1)


def _triangulate(
    surfaces: list[list[list[int]]], xyz: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.int64], int]:
    """Triangles (T, 3, 3) of planar surfaces with holes, the surface of each, the failures.

    Each surface is rotated into its plane (Newell's normal of the outer ring), triangulated
    in 2D by GEOS's constrained Delaunay triangulation, and each triangle corner replaced by
    the file vertex it came from (the triangulation adds no vertices); corners that match
    no vertex (after a repair of an invalid ring) are lifted back onto the plane.
    """
    polys, planes, surface_of = [], [], []
    ring_uv, ring_v, ring_s = [], [], []
    n_bad = 0
    for s, surface in enumerate(surfaces):
        outer = xyz[np.asarray(surface[0], dtype=np.int64)]
        normal = _newell(outer)
        norm = np.linalg.norm(normal)
        if len(outer) < 3 or not norm > 0.0:
            n_bad += 1
            continue
        w = normal / norm
        a = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(w, a)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(w, e1)
        c = outer.mean(axis=0)
        basis = np.vstack([e1, e2])
        rings = []
        for ring in surface:
            idx = np.asarray(ring, dtype=np.int64)
            uv = (xyz[idx] - c) @ basis.T
            rings.append(uv)
            ring_uv.append(uv)
            ring_v.append(idx)
            ring_s.append(np.full(len(idx), len(polys)))
        poly = shapely.Polygon(rings[0], [r for r in rings[1:] if len(r) >= 3])
        if not poly.is_valid:
            poly = shapely.make_valid(poly)
        polys.append(poly)
        planes.append((c, e1, e2))
        surface_of.append(s)
    if not polys:
        return np.zeros((0, 3, 3)), np.zeros(0, dtype=np.int64), n_bad
    tris = shapely.constrained_delaunay_triangles(np.asarray(polys, dtype=object))
    parts, which = shapely.get_parts(tris, return_index=True)
    keep = shapely.area(parts) > 0.0
    parts, which = parts[keep], which[keep]
    corners = shapely.get_coordinates(shapely.get_exterior_ring(parts)).reshape(-1, 4, 2)[:, :3]
    # Wind every triangle like its surface's outer ring (counter-clockwise about the normal).
    d1, d2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    cw = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0] < 0.0
    corners[cw] = corners[cw][:, ::-1]
    n_tri = len(corners)
    got = np.zeros(len(polys), dtype=bool)
    got[which] = True
    n_bad += int(np.count_nonzero(~got))
    # Lift every corner onto its plane, then snap it to the file vertex with the same uv.
    c_all = np.array([p[0] for p in planes])[which]
    e1_all = np.array([p[1] for p in planes])[which]
    e2_all = np.array([p[2] for p in planes])[which]
    lifted = (
        c_all[:, None, :]
        + corners[:, :, :1] * e1_all[:, None, :]
        + corners[:, :, 1:2] * e2_all[:, None, :]
    )
    key_ring = _keys(np.concatenate(ring_s), np.vstack(ring_uv))
    key_tri = _keys(np.repeat(which, 3), corners.reshape(-1, 2))
    order = np.argsort(key_ring)
    pos = np.searchsorted(key_ring, key_tri, sorter=order)
    pos = np.minimum(pos, len(order) - 1)
    hit = key_ring[order[pos]] == key_tri
    vidx = np.concatenate(ring_v)[order[pos]]
    out = lifted.reshape(-1, 3)
    out[hit] = xyz[vidx[hit]]
    return out.reshape(n_tri, 3, 3), np.asarray(surface_of)[which], n_bad


def _keys(surface: NDArray[np.int64], uv: NDArray[np.float64]) -> NDArray[np.void]:
    """One sortable byte key per (surface, u, v) row, exact in the floats."""
    rows = np.empty(len(uv), dtype=[("s", "<i8"), ("u", "<f8"), ("v", "<f8")])
    rows["s"], rows["u"], rows["v"] = surface, uv[:, 0], uv[:, 1]
    return rows.view(np.dtype((np.void, 24))).reshape(-1)


def _newell(ring: NDArray[np.float64]) -> NDArray[np.float64]:
    """Newell's normal (3,) of a ring of points (N, 3) (first point not repeated)."""
    nxt = np.roll(ring, -1, axis=0)
    return np.array(
        [
            np.sum((ring[:, 1] - nxt[:, 1]) * (ring[:, 2] + nxt[:, 2])),
            np.sum((ring[:, 2] - nxt[:, 2]) * (ring[:, 0] + nxt[:, 0])),
            np.sum((ring[:, 0] - nxt[:, 0]) * (ring[:, 1] + nxt[:, 1])),
        ]
    )


def _to_lonlat_h(crs, xyz: NDArray[np.float64], path: Path):
    """Lon [deg], lat [deg] and height [m] of CRS coordinates (N, 3).

    A geocentric CRS is converted in full; otherwise the horizontal part of the CRS goes
    to WGS-84 longitude/latitude and the height is kept as the file gives it.
    """
    import pyproj

    if crs.is_geocentric:
        lla = ecef_to_lla(xyz)
        return lla[:, 1], lla[:, 0], lla[:, 2]
    horizontal = crs.sub_crs_list[0] if crs.is_compound else crs
    try:
        tr = pyproj.Transformer.from_crs(horizontal, "EPSG:4326", always_xy=True)
        lon, lat = tr.transform(xyz[:, 0], xyz[:, 1], errcheck=True)
    except pyproj.exceptions.ProjError as exc:
        raise CityError(
            f"city file {path} has coordinates that {horizontal.name} cannot map to WGS-84"
        ) from exc
    lon, lat = np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64)
    if not (np.all(np.isfinite(lon)) and np.all(np.isfinite(lat))):
        raise CityError(f"city file {path} has coordinates outside its CRS's area")
    return lon, lat, xyz[:, 2].copy()
