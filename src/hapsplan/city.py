"""3D city models: buildings as one triangle mesh in a local ENU frame.

A :class:`City` holds the occluders of the LOS test as a triangle mesh in the local
east-north-up frame of ``origin_lla`` [m], and, for 2.5D models (extruded footprints, LOD1),
the footprints with their base and roof heights. Loaders:

* :meth:`City.from_geojson` - footprint polygons with height properties (NYC Open Data
  preset: ``height_roof`` and ``ground_elevation`` in feet).
* :meth:`City.from_osm` - OpenStreetMap XML (``building``/``building:part`` ways and
  multipolygon relations, ``height``/``min_height``/``building:levels``).
* :meth:`City.from_mesh` - PLY, OBJ, STL, glTF/GLB meshes already in local ENU metres.
* :meth:`City.from_mitsuba` - Mitsuba 3 XML scenes as used by Sionna RT.
* :meth:`City.from_footprints` - extrude 2.5D prisms (every 2.5D loader goes through it).
* :meth:`City.wall_street` - the shipped Lower Manhattan model (650 tallest buildings).

Vertical datum
--------------
Heights are relative: the ENU up of a building base is the ground elevation of the file
(for NYC: NAVD88 feet converted to metres, placed as if it were ellipsoidal height at the
origin). The ~32 m NAVD88-ellipsoid offset in New York shifts the whole model and its
receivers together, so it does not change any LOS answer. Receivers stand on the local
ground of the model (:mod:`hapsplan.receivers`). Terrain between buildings is not modelled.

All XML is parsed with :mod:`defusedxml` (no entity expansion, no external entities).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from hapsplan.constants import FOOT_M
from hapsplan.geodesy import lla_to_enu
from hapsplan.visibility import (
    GRAZE_TOLERANCE_M,
    OcclusionEngine,
    graze_shrunk_prisms,
    los_matrix,
    los_pairs,
)

__all__ = [
    "CityError",
    "LoadReport",
    "City",
    "extrude_prisms",
    "parse_length_m",
    "METRES_PER_LEVEL_M",
    "WALL_STREET_GEOJSON",
]

#: Storey height [m] used for OSM ``building:levels`` when ``height`` is missing (the
#: common OSM 3D convention, e.g. OSM Buildings and Blosm use about 3 m per level).
METRES_PER_LEVEL_M = 3.0
#: File name of the shipped Lower Manhattan model in ``hapsplan/data/city``.
WALL_STREET_GEOJSON = "lower_manhattan_nyc_oti_footprints_tall.geojson"
#: Ring vertices closer than this are merged before extrusion [m].
_DEDUP_TOLERANCE_M = 1.0e-4
#: Footprint polygons smaller than this are dropped [m^2].
_MIN_FOOTPRINT_AREA_M2 = 1.0e-3
#: Mesh triangles that are near-horizontal (|n_z| >= cos 10 deg) and within this height of
#: the mesh's lowest point are treated as ground when deriving footprints [m].
_GROUND_BAND_M = 1.0
#: Meshes with more triangles than this get no derived footprints (too slow to union).
_MAX_SHADOW_TRIANGLES = 100_000
#: Mitsuba shape ids or file names matching this are ground/terrain (kept as occluders,
#: left out of the footprints).
_GROUND_NAME = re.compile(r"ground|terrain|floor|plane|earth|street|road", re.IGNORECASE)

_UNIT_M = {"m": 1.0, "ft": FOOT_M}


class CityError(ValueError):
    """A city file or footprint set cannot be turned into a city model."""


@dataclass(frozen=True)
class LoadReport:
    """What a loader kept, skipped and defaulted.

    Attributes
    ----------
    loaded : int
        Buildings (features, ways, relations or mesh shapes) kept.
    skipped : dict of str to int
        Count of dropped inputs per reason.
    defaulted_heights : int
        Buildings whose height came from the loader's default height.
    heights_from_levels : int
        OSM buildings whose height came from ``building:levels``.
    notes : tuple of str
        Further remarks (e.g. why a mesh has no footprints).
    """

    loaded: int
    skipped: dict[str, int] = field(default_factory=dict)
    defaulted_heights: int = 0
    heights_from_levels: int = 0
    notes: tuple[str, ...] = ()

    @property
    def n_skipped(self) -> int:
        """Total number of dropped inputs."""
        return sum(self.skipped.values())

    def summary(self) -> str:
        """One line, e.g. ``"650 loaded, 0 skipped, 0 heights defaulted"``."""
        parts = [f"{self.loaded} loaded", f"{self.n_skipped} skipped"]
        if self.skipped:
            reasons = "; ".join(f"{n} {why}" for why, n in sorted(self.skipped.items()))
            parts[-1] += f" ({reasons})"
        parts.append(f"{self.defaulted_heights} heights defaulted")
        if self.heights_from_levels:
            parts.append(f"{self.heights_from_levels} heights from building:levels")
        return ", ".join(parts)


def _count(skipped: dict[str, int], reason: str) -> None:
    skipped[reason] = skipped.get(reason, 0) + 1


# --------------------------------------------------------------------------------------
# Extrusion
# --------------------------------------------------------------------------------------


def _clean_polygons(polygons: Iterable[Any]) -> tuple[list[shapely.Polygon], list[int]]:
    """Valid, CCW-oriented polygons with no repeated vertices, and their input index."""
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
    keep = (shapely.get_type_id(parts) == 3) & (shapely.area(parts) > _MIN_FOOTPRINT_AREA_M2)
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
    tri_parts, tri_poly = shapely.get_parts(tris, return_index=True)
    tri_xy = shapely.get_coordinates(tri_parts).reshape(-1, 4, 2)[:, :3, :]
    n_tri = len(tri_parts)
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


# --------------------------------------------------------------------------------------
# Parsing helpers
# --------------------------------------------------------------------------------------

_LENGTH = re.compile(
    r"^\s*(?P<num>[+-]?(?:\d+(?:[.,]\d*)?|[.,]\d+))\s*"
    r"(?P<unit>m|meters?|metres?|ft|feet|foot|'|)\s*$",
    re.IGNORECASE,
)
_FEET_INCHES = re.compile(r"^\s*(?P<ft>\d+)\s*'\s*(?P<inch>\d+(?:\.\d*)?)\s*(?:\"|'')\s*$")


def parse_length_m(value: Any, default_unit: str = "m") -> float | None:
    """Parse an OSM/GeoJSON length into metres.

    Accepts numbers and strings such as ``"12"``, ``"12 m"``, ``"12,5"``, ``"40 ft"``,
    ``"40'"`` and ``"10'6\\""`` (feet and inches).

    Parameters
    ----------
    value : str or float
        The tag or property value.
    default_unit : {"m", "ft"}
        Unit of a bare number.

    Returns
    -------
    float or None
        Length [m], or None when the value is missing or cannot be parsed.
    """
    if value is None or isinstance(value, bool):
        return None
    if isinstance(value, int | float):
        v = float(value)
        return v * _UNIT_M[default_unit] if math.isfinite(v) else None
    text = str(value).strip()
    m = _FEET_INCHES.match(text)
    if m:
        return (float(m["ft"]) + float(m["inch"]) / 12.0) * FOOT_M
    m = _LENGTH.match(text)
    if not m:
        return None
    v = float(m["num"].replace(",", "."))
    unit = m["unit"].lower()
    if unit in ("ft", "feet", "foot", "'"):
        scale = FOOT_M
    elif unit:
        scale = 1.0
    else:
        scale = _UNIT_M[default_unit]
    return v * scale if math.isfinite(v) else None


def _read_text_checked(path: Path) -> None:
    if not path.exists():
        raise CityError(f"city file {path} does not exist")
    if not path.is_file():
        raise CityError(f"city file {path} is not a regular file")


def _parse_xml(path: Path):
    import defusedxml.ElementTree as DET
    from defusedxml import DefusedXmlException

    _read_text_checked(path)
    try:
        return DET.parse(path).getroot()
    except DefusedXmlException as exc:
        raise CityError(
            f"city file {path} was rejected because it uses forbidden XML constructs "
            f"({type(exc).__name__})"
        ) from exc
    except Exception as exc:  # ParseError and friends
        raise CityError(f"city file {path} is not well-formed XML ({exc})") from exc


def _default_origin(lat: NDArray[np.float64], lon: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array(
        [0.5 * (lat.min() + lat.max()), 0.5 * (lon.min() + lon.max()), 0.0], dtype=np.float64
    )


def _origin(origin_lla: ArrayLike | None, name: str) -> NDArray[np.float64]:
    o = np.asarray(origin_lla, dtype=np.float64).reshape(-1)
    if o.shape != (3,) or not np.all(np.isfinite(o)) or abs(o[0]) > 90.0:
        raise CityError(f"{name}: origin_lla must be finite (lat_deg, lon_deg, h_m)")
    return o


# --------------------------------------------------------------------------------------
# City
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class City:
    """Buildings as one triangle mesh in the local ENU frame of ``origin_lla``.

    Attributes
    ----------
    origin_lla : (3,) float
        Frame origin: latitude [deg], longitude [deg], height [m].
    vertices_enu_m : (V, 3) float
        Mesh vertices, east/north/up [m].
    faces : (F, 3) int
        Triangles (vertex indices).
    footprints_enu_m : tuple of shapely.Polygon
        Footprints in the ENU plane [m]. For 2.5D cities these are the extruded polygons;
        for general meshes the union of the mesh's vertical shadow without the ground (empty
        when the mesh is too large, see ``load_report.notes``).
    base_m, heights_m : (K,) float
        Per footprint: bottom (ENU up of the local ground) and roof height above it [m].
        For general meshes: lowest and highest point of the mesh over the footprint.
    source : str
        Where the model came from, e.g. ``"geojson:/path/file.geojson (650 buildings)"``.
    load_report : LoadReport
        Counts of loaded, skipped and defaulted inputs.
    prismatic : bool
        True when the mesh is exactly the extrusion of the footprints (2.5D); only then is
        the grazing erosion of :mod:`hapsplan.visibility` applied.
    """

    origin_lla: np.ndarray
    vertices_enu_m: np.ndarray
    faces: np.ndarray
    footprints_enu_m: tuple[shapely.Polygon, ...]
    base_m: np.ndarray
    heights_m: np.ndarray
    source: str
    load_report: LoadReport
    prismatic: bool = True

    def __post_init__(self) -> None:
        def frozen(name: str, value: Any, dtype: Any, shape: tuple[int, ...] | None) -> None:
            arr = np.array(value, dtype=dtype)
            if shape is not None:
                arr = arr.reshape(shape)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

        frozen("origin_lla", self.origin_lla, np.float64, (3,))
        frozen("vertices_enu_m", self.vertices_enu_m, np.float64, (-1, 3))
        frozen("faces", self.faces, np.int64, (-1, 3))
        frozen("base_m", self.base_m, np.float64, (-1,))
        frozen("heights_m", self.heights_m, np.float64, (-1,))
        object.__setattr__(self, "footprints_enu_m", tuple(self.footprints_enu_m))
        if len(self.base_m) != len(self.footprints_enu_m) or len(self.heights_m) != len(
            self.footprints_enu_m
        ):
            raise CityError(f"{self.source}: base_m and heights_m need one value per footprint")
        if self.faces.size and (
            self.faces.min() < 0 or self.faces.max() >= len(self.vertices_enu_m)
        ):
            raise CityError(f"{self.source}: faces index vertices that do not exist")

    # ---------------------------------------------------------------- properties

    @property
    def bounds_enu_m(self) -> NDArray[np.float64]:
        """(2, 3) float: min and max corner of the mesh [m]."""
        if len(self.vertices_enu_m) == 0:
            return np.zeros((2, 3))
        return np.vstack([self.vertices_enu_m.min(axis=0), self.vertices_enu_m.max(axis=0)])

    @property
    def n_buildings(self) -> int:
        """Number of buildings (or mesh shapes) loaded."""
        return self.load_report.loaded

    @cached_property
    def footprint_union(self) -> shapely.Geometry:
        """Union of all footprints (shapely geometry, ENU plane [m]), prepared."""
        u = shapely.union_all(np.asarray(self.footprints_enu_m, dtype=object))
        shapely.prepare(u)
        return u

    @cached_property
    def engine(self) -> OcclusionEngine:
        """The Embree occlusion engine, built on first use.

        For prismatic cities its mesh is the extrusion of the footprints eroded by
        :data:`~hapsplan.visibility.GRAZE_TOLERANCE_M` (the grazing rule); otherwise it is
        the city mesh itself.
        """
        if self.prismatic:
            fps, base, height = graze_shrunk_prisms(
                self.footprints_enu_m, self.base_m, self.heights_m, GRAZE_TOLERANCE_M
            )
            v, f = extrude_prisms(fps, base, height)
            return OcclusionEngine(v, f)
        return OcclusionEngine(self.vertices_enu_m, self.faces)

    # ---------------------------------------------------------------- LOS

    def los(self, rx_enu_m: ArrayLike, src_enu_m: ArrayLike) -> NDArray[np.bool_]:
        """LOS from every receiver to every source.

        Parameters
        ----------
        rx_enu_m : (N, 3) float
            Receivers in this city's ENU frame [m].
        src_enu_m : (M, 3) float
            Sources (satellites, HAPS) in this city's ENU frame [m].

        Returns
        -------
        (N, M) bool
            True = line of sight (see :func:`hapsplan.visibility.los_pairs`).
        """
        return los_matrix(self.engine, rx_enu_m, src_enu_m)

    def los_pairs(self, rx_enu_m: ArrayLike, src_enu_m: ArrayLike) -> NDArray[np.bool_]:
        """LOS of elementwise pairs, receiver ``i`` to source ``i``.

        Parameters
        ----------
        rx_enu_m, src_enu_m : (R, 3) float
            Receivers and sources in this city's ENU frame [m].

        Returns
        -------
        (R,) bool
            True = line of sight.
        """
        return los_pairs(self.engine, rx_enu_m, src_enu_m)

    def to_trimesh(self):
        """The city mesh as a ``trimesh.Trimesh`` (ENU metres, no processing)."""
        import trimesh

        return trimesh.Trimesh(
            vertices=np.array(self.vertices_enu_m), faces=np.array(self.faces), process=False
        )

    # ---------------------------------------------------------------- constructors

    @classmethod
    def from_footprints(
        cls,
        footprints_enu_m: Sequence[shapely.Polygon],
        heights_m: ArrayLike,
        origin_lla: ArrayLike,
        base_m: ArrayLike | None = None,
        source: str = "footprints",
        *,
        load_report: LoadReport | None = None,
    ) -> City:
        """Extrude 2.5D footprints into vertical prisms (walls and roofs).

        Parameters
        ----------
        footprints_enu_m : sequence of shapely.Polygon or MultiPolygon
            Footprints in the ENU plane of ``origin_lla`` [m]. Holes are allowed; invalid
            polygons are repaired with ``make_valid``; a MultiPolygon gives one prism per part.
        heights_m : (K,) float
            Roof height above the base of each footprint [m], > 0.
        origin_lla : (3,) float
            Frame origin: latitude [deg], longitude [deg], height [m].
        base_m : (K,) float, optional
            ENU up of each footprint's ground [m]; 0 by default.
        source : str
            Description stored in :attr:`source`.
        load_report : LoadReport, optional
            Report from a file loader; by default every footprint counts as one building.

        Returns
        -------
        City

        Raises
        ------
        CityError
            No footprints, non-finite coordinates or heights, or non-positive heights.
        """
        origin = _origin(origin_lla, source)
        geoms = list(footprints_enu_m)
        k = len(geoms)
        if k == 0:
            raise CityError(f"{source} has no buildings")
        height = np.asarray(heights_m, dtype=np.float64).reshape(-1)
        base = np.zeros(k) if base_m is None else np.asarray(base_m, dtype=np.float64).reshape(-1)
        if len(height) != k or len(base) != k:
            raise CityError(
                f"{source} has {k} footprints but {len(height)} heights and {len(base)} bases"
            )
        if not (np.all(np.isfinite(height)) and np.all(np.isfinite(base))):
            raise CityError(f"{source} has a non-finite building height or base")
        if np.any(height <= 0.0):
            raise CityError(f"{source} has a building with zero or negative height")
        arr = np.asarray(geoms, dtype=object)
        if not np.all(shapely.is_geometry(arr)):
            raise CityError(f"{source} has a footprint that is not a shapely geometry")
        coords = shapely.get_coordinates(arr)
        if not np.all(np.isfinite(coords)):
            raise CityError(f"{source} has a footprint with non-finite coordinates")
        polys, index = _clean_polygons(arr)
        if not polys:
            raise CityError(f"{source} has no footprint with a positive area")
        idx = np.asarray(index, dtype=np.int64)
        base_k, height_k = base[idx], height[idx]
        vertices, faces = extrude_prisms(polys, base_k, height_k)
        report = load_report if load_report is not None else LoadReport(loaded=k)
        return cls(
            origin_lla=origin,
            vertices_enu_m=vertices,
            faces=faces,
            footprints_enu_m=tuple(polys),
            base_m=base_k,
            heights_m=height_k,
            source=source,
            load_report=report,
            prismatic=True,
        )

    @classmethod
    def from_geojson(
        cls,
        path: str | Path,
        origin_lla: ArrayLike | None = None,
        *,
        height_property: str = "height_roof",
        ground_property: str | None = "ground_elevation",
        units: str = "ft",
    ) -> City:
        """Load 2.5D buildings from a GeoJSON file of footprints (WGS-84 lon/lat).

        Parameters
        ----------
        path : str or Path
            GeoJSON ``FeatureCollection`` (or single ``Feature``) of ``Polygon`` and
            ``MultiPolygon`` features, holes allowed.
        origin_lla : (3,) float, optional
            ENU frame origin (deg, deg, m). Default: the centre of the footprints'
            lon/lat bounding box at height 0 m.
        height_property : str
            Property holding the roof height above the ground.
        ground_property : str or None
            Property holding the ground elevation (base); missing means 0.
        units : {"ft", "m"}
            Unit of bare numbers in both properties. The default (NYC Open Data preset,
            dataset 5zhs-2jue) is feet.

        Returns
        -------
        City
            One building per feature (a MultiPolygon gives several footprints);
            features with missing or non-positive heights, or without polygons, are
            skipped and counted in ``load_report``.

        Raises
        ------
        CityError
            Missing or unparsable file, non-finite coordinates, or no usable building.
        """
        path = Path(path)
        if units not in _UNIT_M:
            raise CityError(f"city file {path}: units must be 'ft' or 'm', not {units!r}")
        _read_text_checked(path)
        try:
            with path.open("rb") as fh:
                data = json.load(fh)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise CityError(f"city file {path} is not valid JSON ({exc})") from exc
        if isinstance(data, dict) and data.get("type") == "FeatureCollection":
            features = data.get("features")
        elif isinstance(data, dict) and data.get("type") == "Feature":
            features = [data]
        else:
            raise CityError(f"city file {path} is not a GeoJSON FeatureCollection or Feature")
        if not isinstance(features, list) or not features:
            raise CityError(f"city file {path} has no features")
        skipped: dict[str, int] = {}
        rings_lonlat: list[NDArray[np.float64]] = []  # all rings, flattened
        ring_layout: list[tuple[int, int, int]] = []  # (building, polygon, ring) per ring
        heights: list[float] = []
        grounds: list[float] = []
        n_poly = 0
        for i_feature, feature in enumerate(features):
            geom = feature.get("geometry") if isinstance(feature, dict) else None
            props = (feature.get("properties") or {}) if isinstance(feature, dict) else {}
            if not isinstance(geom, dict) or geom.get("type") not in ("Polygon", "MultiPolygon"):
                _count(skipped, "not a polygon")
                continue
            h = parse_length_m(props.get(height_property), units)
            if h is None:
                _count(skipped, f"missing {height_property}")
                continue
            if h <= 0.0:
                _count(skipped, "non-positive height")
                continue
            g = parse_length_m(props.get(ground_property), units) if ground_property else None
            polys = geom.get("coordinates") or []
            if geom["type"] == "Polygon":
                polys = [polys]
            b = len(heights)
            got = False
            for poly in polys:
                rings = []
                for ring in poly or []:
                    try:
                        xy = np.asarray(ring, dtype=np.float64)[:, :2]
                    except (ValueError, TypeError, IndexError) as exc:
                        raise CityError(
                            f"city file {path} has a malformed coordinate ring in feature "
                            f"{i_feature}"
                        ) from exc
                    if not np.all(np.isfinite(xy)):
                        raise CityError(
                            f"city file {path} has a non-finite coordinate in feature {i_feature}"
                        )
                    rings.append(xy)
                if not rings or len(rings[0]) < 4:
                    continue  # no usable shell
                for r, xy in enumerate(x for x in rings if len(x) >= 4):
                    rings_lonlat.append(xy)
                    ring_layout.append((b, n_poly, r))
                n_poly += 1
                got = True
            if not got:
                _count(skipped, "empty geometry")
                continue
            heights.append(h)
            grounds.append(0.0 if g is None else g)
        if not heights:
            raise CityError(f"city file {path} has no buildings with a positive height")
        allxy = np.vstack(rings_lonlat)
        lon, lat = allxy[:, 0], allxy[:, 1]
        if np.any(np.abs(lat) > 90.0) or np.any(np.abs(lon) > 360.0):
            raise CityError(f"city file {path} has coordinates outside lon/lat range")
        origin = (
            _default_origin(lat, lon)
            if origin_lla is None
            else _origin(origin_lla, f"city file {path}")
        )
        layout = np.asarray(ring_layout, dtype=np.int64)
        ring_len = np.array([len(r) for r in rings_lonlat])
        ground_v = np.repeat(np.asarray(grounds)[layout[:, 0]], ring_len)
        enu = lla_to_enu(np.column_stack([lat, lon, ground_v]), origin)
        pieces = np.split(enu, np.cumsum(ring_len)[:-1])
        footprints: list[shapely.Polygon] = []
        fp_building: list[int] = []
        i = 0
        while i < len(pieces):
            bld, pid, _ = ring_layout[i]
            shell = pieces[i][:, :2]
            holes = []
            i += 1
            while i < len(pieces) and ring_layout[i][1] == pid and ring_layout[i][2] > 0:
                holes.append(pieces[i][:, :2])
                i += 1
            footprints.append(shapely.Polygon(shell, holes))
            fp_building.append(bld)
        fb = np.asarray(fp_building)
        # Base: the ENU up of the building's ground at its first vertex (includes curvature).
        first_up = {}
        for r, (bld, _, _) in enumerate(ring_layout):
            first_up.setdefault(bld, pieces[r][0, 2])
        base_b = np.array([first_up[b] for b in range(len(heights))])
        report = LoadReport(loaded=len(heights), skipped=skipped)
        return cls.from_footprints(
            footprints,
            np.asarray(heights)[fb],
            origin,
            base_m=base_b[fb],
            source=f"geojson:{path} ({len(heights)} buildings)",
            load_report=report,
        )

    @classmethod
    def wall_street(cls, origin_lla: ArrayLike | None = None) -> City:
        """The shipped Lower Manhattan model: the 650 tallest NYC OTI footprints.

        Heights are ``height_roof`` [ft -> m] above ``ground_elevation`` [ft -> m, NAVD88].
        Buildings under about 17 m are missing (see ``hapsplan/data/city/ATTRIBUTION.md``).

        Parameters
        ----------
        origin_lla : (3,) float, optional
            ENU frame origin; default the centre of the model's lon/lat bounding box at 0 m.

        Returns
        -------
        City
        """
        ref = resources.files("hapsplan") / "data" / "city" / WALL_STREET_GEOJSON
        with resources.as_file(ref) as path:
            city = cls.from_geojson(path, origin_lla)
        # name the embedded data, not the install location
        source = (
            f"embedded Wall Street model: {WALL_STREET_GEOJSON} "
            f"(NYC OTI / NYC Open Data, {city.n_buildings} buildings)"
        )
        return replace(city, source=source)

    @classmethod
    def from_osm(
        cls,
        path: str | Path,
        origin_lla: ArrayLike | None = None,
        *,
        metres_per_level: float = METRES_PER_LEVEL_M,
        default_height_m: float | None = None,
    ) -> City:
        """Load 2.5D buildings from an OpenStreetMap XML file.

        Buildings are ways tagged ``building`` or ``building:part`` (any value but
        ``no``) and ``type=multipolygon`` relations with those tags, whose ``outer`` and
        ``inner`` rings are assembled from member ways. Following the Simple 3D Buildings
        convention, a ``building`` outline that contains a ``building:part`` is replaced by
        its parts (skipped, counted).

        Heights: ``height`` (``"12"``, ``"12 m"``, ``"40 ft"``, ``"12,5"``), else
        ``building:levels x metres_per_level``, else ``default_height_m``, else the building
        is skipped. The prism starts at ``min_height`` (else
        ``building:min_level x metres_per_level``, else 0) above a flat ground at ENU up 0.

        Parameters
        ----------
        path : str or Path
            ``.osm`` XML file.
        origin_lla : (3,) float, optional
            ENU frame origin; default the centre of the buildings' bounding box at 0 m.
        metres_per_level : float
            Storey height [m] for ``building:levels`` (default 3 m).
        default_height_m : float, optional
            Height [m] for buildings with neither ``height`` nor ``building:levels``.

        Returns
        -------
        City

        Raises
        ------
        CityError
            Missing, malformed or unsafe XML, or no building with a positive height.
        """
        path = Path(path)
        root = _parse_xml(path)
        if root.tag != "osm":
            raise CityError(f"city file {path} is not OSM XML (root element <{root.tag}>)")
        nodes: dict[str, tuple[float, float]] = {}
        for nd in root.iter("node"):
            try:
                lat, lon = float(nd.get("lat")), float(nd.get("lon"))
            except (TypeError, ValueError) as exc:
                raise CityError(
                    f"city file {path} has a node without numeric lat/lon (id {nd.get('id')})"
                ) from exc
            if not (math.isfinite(lat) and math.isfinite(lon)):
                raise CityError(f"city file {path} has a non-finite coordinate")
            nodes[nd.get("id")] = (lat, lon)

        def tags_of(el) -> dict[str, str]:
            return {t.get("k"): t.get("v") for t in el.findall("tag")}

        def is_building(tags: dict[str, str]) -> bool:
            return any(tags.get(k, "no") != "no" for k in ("building", "building:part"))

        ways: dict[str, tuple[list[str], dict[str, str]]] = {}
        for w in root.iter("way"):
            ways[w.get("id")] = ([n.get("ref") for n in w.findall("nd")], tags_of(w))

        skipped: dict[str, int] = {}
        candidates: list[tuple[list[list[str]], list[list[str]], dict[str, str]]] = []
        relation_outer_ways: set[str] = set()
        for rel in root.iter("relation"):
            tags = tags_of(rel)
            if tags.get("type") != "multipolygon":
                continue
            outer_ids = [
                m.get("ref")
                for m in rel.findall("member")
                if m.get("type") == "way" and m.get("role", "") in ("outer", "")
            ]
            inner_ids = [
                m.get("ref")
                for m in rel.findall("member")
                if m.get("type") == "way" and m.get("role") == "inner"
            ]
            if not is_building(tags):
                # Old-style tagging: building tags on the outer way; give it its holes.
                if (
                    len(outer_ids) == 1
                    and outer_ids[0] in ways
                    and is_building(ways[outer_ids[0]][1])
                ):
                    tags = ways[outer_ids[0]][1]
                else:
                    continue
            relation_outer_ways.update(outer_ids)
            if any(i not in ways for i in outer_ids + inner_ids):
                _count(skipped, "relation references missing ways")
                continue
            outers = _assemble_rings([ways[i][0] for i in outer_ids])
            inners = _assemble_rings([ways[i][0] for i in inner_ids])
            if outers is None or inners is None or not outers:
                _count(skipped, "unclosed multipolygon ring")
                continue
            candidates.append((outers, inners, tags))
        for wid, (refs, tags) in ways.items():
            if not is_building(tags):
                continue
            if wid in relation_outer_ways:
                continue  # loaded through its relation
            if len(refs) < 4 or refs[0] != refs[-1]:
                _count(skipped, "unclosed way")
                continue
            candidates.append(([refs], [], tags))

        # Resolve geometry in lon/lat, then heights.
        shells_ll: list[tuple[shapely.Polygon, dict[str, str]]] = []
        for outers, inners, tags in candidates:
            rings = outers + inners
            if any(r not in nodes for ring in rings for r in ring):
                _count(skipped, "references missing nodes")
                continue

            def xy(ring: list[str]) -> list[tuple[float, float]]:
                return [(nodes[r][1], nodes[r][0]) for r in ring]

            holes = [shapely.Polygon(xy(r)) for r in inners]
            for shell in outers:
                p = shapely.Polygon(xy(shell))
                mine = [h.exterior.coords for h in holes if p.contains(h.representative_point())]
                shells_ll.append((shapely.Polygon(p.exterior.coords, mine), tags))
        if not shells_ll:
            raise CityError(f"city file {path} has no buildings")
        # Simple 3D Buildings: outlines that contain parts are represented by the parts.
        part_points = [
            shapely.Polygon(p).representative_point()
            for p, t in shells_ll
            if t.get("building:part", "no") != "no"
        ]
        tree = shapely.STRtree(part_points) if part_points else None
        kept: list[tuple[shapely.Polygon, float, float]] = []
        n_default = n_levels = 0
        for poly, tags in shells_ll:
            is_outline = tags.get("building:part", "no") == "no"
            if is_outline and tree is not None and len(tree.query(poly, "contains_properly")):
                _count(skipped, "outline replaced by building:part")
                continue
            h = parse_length_m(tags.get("height"))
            from_levels = from_default = False
            if h is None:
                levels = parse_length_m(tags.get("building:levels"))
                if levels is not None:
                    h = levels * metres_per_level
                    from_levels = True
                elif default_height_m is not None:
                    h = float(default_height_m)
                    from_default = True
                else:
                    _count(skipped, "no height, building:levels or default height")
                    continue
            mh = parse_length_m(tags.get("min_height"))
            if mh is None:
                min_level = parse_length_m(tags.get("building:min_level"))
                mh = 0.0 if min_level is None else min_level * metres_per_level
            if not h > mh:
                _count(skipped, "height not above min_height")
                continue
            n_levels += from_levels
            n_default += from_default
            kept.append((poly, mh, h - mh))
        if not kept:
            raise CityError(f"city file {path} has no buildings with a positive height")
        all_ll = shapely.get_coordinates(np.asarray([k[0] for k in kept], dtype=object))
        origin = (
            _default_origin(all_ll[:, 1], all_ll[:, 0])
            if origin_lla is None
            else _origin(origin_lla, f"city file {path}")
        )
        footprints = [_lonlat_polygon_to_enu(p, origin) for p, _, _ in kept]
        report = LoadReport(
            loaded=len(kept),
            skipped=skipped,
            defaulted_heights=n_default,
            heights_from_levels=n_levels,
        )
        return cls.from_footprints(
            footprints,
            np.array([k[2] for k in kept]),
            origin,
            base_m=np.array([k[1] for k in kept]),
            source=f"osm:{path} ({len(kept)} buildings)",
            load_report=report,
        )

    @classmethod
    def from_mesh(cls, path: str | Path, origin_lla: ArrayLike, *, up: str = "z") -> City:
        """Load a triangle mesh (PLY, OBJ, STL, glTF/GLB) already in local ENU metres.

        Parameters
        ----------
        path : str or Path
            Mesh file; scenes are flattened with their node transforms.
        origin_lla : (3,) float
            Geodetic origin of the mesh's frame (deg, deg, m).
        up : {"z", "y"}
            The mesh's up axis. ``"z"`` (Sionna RT, Blender) keeps x=east, y=north,
            z=up; ``"y"`` (the glTF convention) maps (x, y, z) -> (x, -z, y).

        Returns
        -------
        City
            ``prismatic=False``; footprints are the union of the vertical shadow of all
            non-ground triangles.

        Raises
        ------
        CityError
            Missing or unreadable file, no triangles, or non-finite vertices.
        """
        path = Path(path)
        origin = _origin(origin_lla, f"city file {path}")
        v, f = _load_mesh_file(path)
        v = _apply_up(v, up, path)
        return _city_from_triangles(
            [(v, f, False)], origin, f"mesh:{path} ({len(f)} triangles)", path, loaded=1
        )

    @classmethod
    def from_mitsuba(cls, path: str | Path, origin_lla: ArrayLike) -> City:
        """Load a Mitsuba 3 XML scene as Sionna RT writes it.

        Reads each top-level ``<shape>`` of type ``ply``, ``obj``, ``rectangle`` or
        ``cube``: ``<string name="filename" value="meshes/x.ply"/>`` is relative to the XML
        file; an optional ``<transform name="to_world">`` made of ``matrix``, ``translate``,
        ``scale``, ``rotate`` and ``lookat`` steps (applied in order) places it. ``$name``
        values are resolved from ``<default>`` elements. Ground and terrain shapes stay in as
        occluders; shapes whose id or file name says ground/terrain/floor/plane/street are
        left out of the derived footprints. Other shape types are skipped and counted.

        Parameters
        ----------
        path : str or Path
            Mitsuba XML scene file.
        origin_lla : (3,) float
            Geodetic origin of the scene frame (x east, y north, z up [m]).

        Returns
        -------
        City
            ``prismatic=False``.

        Raises
        ------
        CityError
            Missing, malformed or unsafe XML, a missing mesh file, or no triangles.
        """
        path = Path(path)
        origin = _origin(origin_lla, f"city file {path}")
        root = _parse_xml(path)
        if root.tag != "scene":
            raise CityError(f"city file {path} is not a Mitsuba scene (root <{root.tag}>)")
        defaults = {d.get("name"): d.get("value") for d in root.findall("default")}

        def val(el, attr: str, fallback: str | None = None) -> str | None:
            v = el.get(attr, fallback)
            if isinstance(v, str) and v.startswith("$"):
                v = defaults.get(v[1:], v)
            return v

        parts: list[tuple[NDArray[np.float64], NDArray[np.int64], bool]] = []
        skipped: dict[str, int] = {}
        for shape in root.findall("shape"):
            kind = val(shape, "type")
            name = shape.get("id", "") or ""
            if kind in ("ply", "obj", "stl"):
                fn = next(
                    (
                        val(s, "value")
                        for s in shape.findall("string")
                        if s.get("name") == "filename"
                    ),
                    None,
                )
                if not fn:
                    raise CityError(f"city file {path} has a {kind} shape without a filename")
                mesh_path = (path.parent / fn).resolve()
                v, f = _load_mesh_file(mesh_path, referenced_by=path)
                name += " " + fn
            elif kind == "rectangle":
                v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=np.float64)
                f = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
            elif kind == "cube":
                import trimesh

                box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
                v, f = np.asarray(box.vertices, float), np.asarray(box.faces, np.int64)
            else:
                _count(skipped, f"unsupported shape type {kind!r}")
                continue
            matrix = np.eye(4)
            for tr in shape.findall("transform"):
                if tr.get("name") == "to_world":
                    matrix = _mitsuba_transform(tr, val, path)
            v = v @ matrix[:3, :3].T + matrix[:3, 3]
            parts.append((v, f, bool(_GROUND_NAME.search(name))))
        if not parts:
            raise CityError(f"city file {path} has no mesh shapes")
        n_tri = sum(len(p[1]) for p in parts)
        return _city_from_triangles(
            parts,
            origin,
            f"mitsuba:{path} ({len(parts)} shapes, {n_tri} triangles)",
            path,
            loaded=len(parts),
            skipped=skipped,
        )


# --------------------------------------------------------------------------------------
# Loader internals
# --------------------------------------------------------------------------------------


def _lonlat_polygon_to_enu(poly: shapely.Polygon, origin: NDArray[np.float64]) -> shapely.Polygon:
    def conv(coords) -> NDArray[np.float64]:
        ll = np.asarray(coords, dtype=np.float64)
        lla = np.column_stack([ll[:, 1], ll[:, 0], np.full(len(ll), origin[2])])
        return lla_to_enu(lla, origin)[:, :2]

    return shapely.Polygon(conv(poly.exterior.coords), [conv(r.coords) for r in poly.interiors])


def _assemble_rings(way_refs: list[list[str]]) -> list[list[str]] | None:
    """Join member ways end to end into closed rings; None if one cannot be closed."""
    pending = [list(w) for w in way_refs if w]
    rings: list[list[str]] = []
    while pending:
        ring = pending.pop(0)
        while ring[0] != ring[-1]:
            for i, w in enumerate(pending):
                if w[0] == ring[-1]:
                    ring += w[1:]
                elif w[-1] == ring[-1]:
                    ring += w[::-1][1:]
                elif w[-1] == ring[0]:
                    ring = w[:-1] + ring
                elif w[0] == ring[0]:
                    ring = w[::-1][:-1] + ring
                else:
                    continue
                pending.pop(i)
                break
            else:
                return None
        if len(ring) < 4:
            return None
        rings.append(ring)
    return rings


def _load_mesh_file(
    path: Path, referenced_by: Path | None = None
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    import trimesh

    what = (
        f"mesh file {path} (referenced by {referenced_by})"
        if referenced_by
        else f"city file {path}"
    )
    if not path.exists():
        raise CityError(f"{what} does not exist")
    try:
        scene = trimesh.load_scene(path, process=False)
        mesh = scene.to_mesh() if len(scene.geometry) else None
    except Exception as exc:
        raise CityError(f"{what} could not be read as a mesh ({exc})") from exc
    if mesh is None or len(mesh.faces) == 0:
        raise CityError(f"{what} has no triangles")
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if not np.all(np.isfinite(v)):
        raise CityError(f"{what} has non-finite vertex coordinates")
    return v, f


def _apply_up(v: NDArray[np.float64], up: str, path: Path) -> NDArray[np.float64]:
    if up == "z":
        return v
    if up == "y":
        return np.column_stack([v[:, 0], -v[:, 2], v[:, 1]])
    raise CityError(f"city file {path}: up must be 'z' or 'y', not {up!r}")


def _floats(text: str | None, n: tuple[int, ...], what: str, path: Path) -> NDArray[np.float64]:
    try:
        values = np.array([float(x) for x in re.split(r"[,\s]+", (text or "").strip()) if x])
    except ValueError as exc:
        raise CityError(f"city file {path} has a non-numeric {what} value {text!r}") from exc
    if len(values) not in n or not np.all(np.isfinite(values)):
        raise CityError(f"city file {path} has a malformed {what} value {text!r}")
    return values


def _mitsuba_transform(tr, val, path: Path) -> NDArray[np.float64]:
    """4x4 matrix of a Mitsuba ``<transform>``: each step left-multiplies the previous."""

    def xyz(el, default: float) -> NDArray[np.float64]:
        if el.get("value") is not None:
            v = _floats(val(el, "value"), (1, 3), el.tag, path)
            return np.repeat(v, 3) if len(v) == 1 else v
        return np.array([float(val(el, a, str(default))) for a in ("x", "y", "z")])

    m = np.eye(4)
    for step in tr:
        s = np.eye(4)
        if step.tag == "translate":
            s[:3, 3] = xyz(step, 0.0)
        elif step.tag == "scale":
            s[:3, :3] = np.diag(xyz(step, 1.0))
        elif step.tag == "rotate":
            axis = xyz(step, 0.0)
            norm = np.linalg.norm(axis)
            if norm == 0.0:
                raise CityError(f"city file {path} has a rotate step with a zero axis")
            k = axis / norm
            ang = math.radians(float(val(step, "angle", "0")))
            kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
            s[:3, :3] = np.eye(3) + math.sin(ang) * kx + (1 - math.cos(ang)) * kx @ kx
        elif step.tag == "matrix":
            v = _floats(val(step, "value"), (9, 16), "matrix", path)
            if len(v) == 16:
                s = v.reshape(4, 4)
            else:
                s[:3, :3] = v.reshape(3, 3)
        elif step.tag == "lookat":
            o = _floats(val(step, "origin"), (3,), "lookat origin", path)
            t = _floats(val(step, "target"), (3,), "lookat target", path)
            u = _floats(val(step, "up", "0 0 1"), (3,), "lookat up", path)
            d = (t - o) / np.linalg.norm(t - o)
            left = np.cross(u, d)
            left /= np.linalg.norm(left)
            s[:3, 0], s[:3, 1], s[:3, 2], s[:3, 3] = left, np.cross(d, left), d, o
        else:
            raise CityError(f"city file {path} has an unsupported transform step <{step.tag}>")
        m = s @ m
    return m


def _city_from_triangles(
    parts: list[tuple[NDArray[np.float64], NDArray[np.int64], bool]],
    origin: NDArray[np.float64],
    source: str,
    path: Path,
    *,
    loaded: int,
    skipped: dict[str, int] | None = None,
) -> City:
    """Merge mesh parts ``(vertices, faces, is_ground)`` and derive their footprints."""
    offsets = np.cumsum([0] + [len(p[0]) for p in parts])
    v = np.vstack([p[0] for p in parts])
    f = np.vstack([p[1] + o for p, o in zip(parts, offsets[:-1], strict=True)])
    ground_face = np.concatenate([np.full(len(p[1]), p[2]) for p in parts])
    if len(f) == 0:
        raise CityError(f"city file {path} has no triangles")
    if not np.all(np.isfinite(v)):
        raise CityError(f"city file {path} has non-finite vertex coordinates")
    notes: list[str] = []
    footprints, base, height = _mesh_footprints(v, f, ground_face, notes)
    return City(
        origin_lla=origin,
        vertices_enu_m=v,
        faces=f,
        footprints_enu_m=footprints,
        base_m=base,
        heights_m=height,
        source=source,
        load_report=LoadReport(loaded=loaded, skipped=skipped or {}, notes=tuple(notes)),
        prismatic=False,
    )


def _mesh_footprints(
    v: NDArray[np.float64], f: NDArray[np.int64], ground_face: NDArray[np.bool_], notes: list[str]
) -> tuple[tuple[shapely.Polygon, ...], NDArray[np.float64], NDArray[np.float64]]:
    """Footprints of a general mesh: the union of its non-ground triangles' shadows."""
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
    union = shapely.union_all(polys, grid_size=1e-4)
    fps = [
        p
        for p in shapely.get_parts(union)
        if shapely.get_type_id(p) == 3 and p.area > _MIN_FOOTPRINT_AREA_M2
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
