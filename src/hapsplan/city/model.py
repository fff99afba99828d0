"""The city model: buildings as one triangle mesh in a local ENU frame, and its LOS test.

A :class:`City` holds the occluders of the LOS test as a triangle mesh in the local
east-north-up frame of ``origin_lla`` [m], and, for 2.5D models (extruded footprints, LOD1),
the footprints with their base and roof heights. The file formats live in one module each
(:mod:`~hapsplan.city.geojson`, :mod:`~hapsplan.city.osm`, :mod:`~hapsplan.city.cityjson`,
:mod:`~hapsplan.city.mesh`, :mod:`~hapsplan.city.mitsuba`, :mod:`~hapsplan.city.wall_street`);
each returns a :class:`~hapsplan.city.records.FootprintSet` or
:class:`~hapsplan.city.records.MeshScene`, and the ``City.from_*`` constructors here turn
that record into a city. The loaders never import this module, so the dependency is one-way.

Vertical datum
--------------
Heights are relative: the ENU up of a building base is the ground elevation of the file
(for NYC: NAVD88 feet converted to metres, placed as if it were ellipsoidal height at the
origin). The ~32 m NAVD88-ellipsoid offset in New York shifts the whole model and its
receivers together, so it does not change any LOS answer. Receivers stand on the local
ground of the model (:mod:`hapsplan.receivers`): the triangles flagged in ``ground_face``
(a DEM terrain, :meth:`City.on_terrain`, or a scene's ground), else the base of the
nearest building (``docs/city.md`` §4).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from hapsplan.city.cityjson import load_cityjson
from hapsplan.city.errors import CityError
from hapsplan.city.extrude import clean_polygons, extrude_prisms
from hapsplan.city.files import check_origin
from hapsplan.city.geojson import load_geojson
from hapsplan.city.heights import DEFAULT_HEIGHT_M, METRES_PER_LEVEL_M
from hapsplan.city.itu_p1410 import DEFAULT_EXTENT_M, DEFAULT_ORIGIN_LLA, load_itu_p1410
from hapsplan.city.mesh import load_mesh
from hapsplan.city.mitsuba import load_mitsuba
from hapsplan.city.osm import load_osm
from hapsplan.city.records import FootprintSet, LoadReport, MeshScene
from hapsplan.city.shadow import mesh_footprints
from hapsplan.city.terrain import GroundModel, TerrainMesh, footprint_base_m, ground_faces
from hapsplan.city.wall_street import load_wall_street
from hapsplan.visibility import (
    GRAZE_TOLERANCE_M,
    OcclusionEngine,
    graze_shrunk_prisms,
    los_matrix,
    los_pairs,
)

__all__ = ["City"]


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
    ground_face : (F,) bool, optional
        True for ground triangles (a terrain mesh, a scene's named ground): occluders that
        receivers stand on (:mod:`hapsplan.city.terrain`). None means no ground triangles:
        the ground is flat at the base of each building (``docs/city.md`` §4).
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
    ground_face: np.ndarray | None = None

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
        ground = np.zeros(len(self.faces), bool) if self.ground_face is None else self.ground_face
        frozen("ground_face", ground, bool, (-1,))
        if len(self.ground_face) != len(self.faces):
            raise CityError(f"{self.source}: ground_face needs one flag per triangle")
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
            if self.has_ground:
                ground_f = self.faces[self.ground_face]
                v, f = np.vstack([v, self.vertices_enu_m]), np.vstack([f, ground_f + len(v)])
            return OcclusionEngine(v, f)
        return OcclusionEngine(self.vertices_enu_m, self.faces)

    @property
    def has_ground(self) -> bool:
        """True when the city has ground triangles (terrain) for receivers to stand on."""
        return bool(self.ground_face.any())

    @cached_property
    def ground(self) -> GroundModel:
        """Vertical ray casts against the ground and the buildings, built on first use."""
        return GroundModel(self.vertices_enu_m, self.faces, self.ground_face)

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
        origin = check_origin(origin_lla, source)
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
        polys, index = clean_polygons(arr)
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
    def from_footprint_set(cls, footprints: FootprintSet) -> City:
        """Extrude the 2.5D buildings a loader returned (see :meth:`from_footprints`)."""
        return cls.from_footprints(
            footprints.footprints_enu_m,
            footprints.heights_m,
            footprints.origin_lla,
            base_m=footprints.base_m,
            source=footprints.source,
            load_report=footprints.load_report,
        )

    @classmethod
    def from_mesh_scene(cls, scene: MeshScene) -> City:
        """A non-prismatic city from a loaded mesh; footprints from the mesh's shadow.

        Parameters
        ----------
        scene : MeshScene
            Merged triangles with their ground flags (:mod:`hapsplan.city.mesh`).

        Returns
        -------
        City
            ``prismatic=False``; footprints, bases and heights from
            :func:`~hapsplan.city.shadow.mesh_footprints`, whose notes (why there are no
            footprints, if so) are added to the load report.
        """
        notes: list[str] = []
        ground = ground_faces(scene.vertices_enu_m, scene.faces, scene.ground_face)
        footprints, base, height = mesh_footprints(scene.vertices_enu_m, scene.faces, ground, notes)
        return cls(
            origin_lla=scene.origin_lla,
            vertices_enu_m=scene.vertices_enu_m,
            faces=scene.faces,
            footprints_enu_m=footprints,
            base_m=base,
            heights_m=height,
            source=scene.source,
            load_report=replace(scene.load_report, notes=scene.load_report.notes + tuple(notes)),
            prismatic=False,
            ground_face=ground,
        )

    def on_terrain(self, terrain: TerrainMesh) -> City:
        """This city standing on a terrain mesh (a DEM, :func:`~hapsplan.city.terrain.load_dem`).

        The terrain's triangles join the mesh as ground (occluders that receivers stand
        on). A prismatic city's buildings are extruded again from the lowest terrain point
        under each footprint (:func:`~hapsplan.city.terrain.footprint_base_m`), keeping
        each building's height above its base; a mesh city keeps its buildings as they are.

        Parameters
        ----------
        terrain : TerrainMesh
            In this city's ENU frame (the same ``origin_lla``).

        Returns
        -------
        City

        Raises
        ------
        CityError
            The terrain's origin differs from the city's, or a building has no terrain
            under its footprint.
        """
        if not np.allclose(terrain.origin_lla, self.origin_lla, rtol=0.0, atol=1e-9):
            raise CityError(f"{terrain.source} is not in the frame of {self.source}")
        t_faces = np.arange(len(terrain.faces))
        t_ground = GroundModel(terrain.vertices_enu_m, terrain.faces, np.ones_like(t_faces, bool))
        note = f"standing on {terrain.source}"
        if self.prismatic:
            base = footprint_base_m(list(self.footprints_enu_m), t_ground, terrain)
            if np.any(np.isnan(base)):
                k = int(np.flatnonzero(np.isnan(base))[0])
                raise CityError(
                    f"{terrain.source} does not reach under building {k} of {self.source}"
                )
            v, f = extrude_prisms(list(self.footprints_enu_m), base, self.heights_m)
            b_ground = np.zeros(len(f), bool)
        else:
            v, f, b_ground = self.vertices_enu_m, self.faces, self.ground_face
            base = self.base_m
        return City(
            origin_lla=self.origin_lla,
            vertices_enu_m=np.vstack([v, terrain.vertices_enu_m]),
            faces=np.vstack([f, terrain.faces + len(v)]),
            footprints_enu_m=self.footprints_enu_m,
            base_m=base,
            heights_m=self.heights_m,
            source=f"{self.source} {note}",
            load_report=replace(self.load_report, notes=self.load_report.notes + (note,)),
            prismatic=self.prismatic,
            ground_face=np.concatenate([b_ground, np.ones(len(terrain.faces), bool)]),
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
        metres_per_level: float = METRES_PER_LEVEL_M,
        default_height_m: float | None = DEFAULT_HEIGHT_M,
        levels_by_type: Mapping[str, float] | None = None,
    ) -> City:
        """2.5D buildings from a GeoJSON file; see :func:`hapsplan.city.geojson.load_geojson`."""
        return cls.from_footprint_set(
            load_geojson(
                path,
                origin_lla,
                height_property=height_property,
                ground_property=ground_property,
                units=units,
                metres_per_level=metres_per_level,
                default_height_m=default_height_m,
                levels_by_type=levels_by_type,
            )
        )

    @classmethod
    def wall_street(cls, origin_lla: ArrayLike | None = None) -> City:
        """The shipped Lower Manhattan model (650 tallest NYC OTI footprints).

        See :func:`hapsplan.city.wall_street.load_wall_street`.
        """
        return cls.from_footprint_set(load_wall_street(origin_lla))

    @classmethod
    def itu_p1410(
        cls,
        environment: str,
        *,
        extent_m: float = DEFAULT_EXTENT_M,
        seed: int = 0,
        origin_lla: ArrayLike = DEFAULT_ORIGIN_LLA,
    ) -> City:
        """A seeded synthetic city of an ITU-R P.1410 built-up environment.

        A regular grid of square buildings with Rayleigh heights, extruded from
        :func:`hapsplan.city.itu_p1410.load_itu_p1410` (``docs/morphology.md``, Sec. 2).

        Parameters
        ----------
        environment : str
            ``"suburban"``, ``"urban"``, ``"dense-urban"`` or ``"high-rise-urban"``.
        extent_m : float
            Side of the square area [m] (1000 m by default).
        seed : int
            Seed of the building heights (>= 0); the same seed gives the same city.
        origin_lla : (3,) float
            Frame origin: latitude [deg], longitude [deg], height [m] (default: the Wall
            Street region of :meth:`wall_street`, so the sky is the paper's).

        Returns
        -------
        City
            A prismatic city on flat ground.

        Raises
        ------
        CityError
            An unknown environment, extent, seed or origin, in one sentence.
        """
        return cls.from_footprint_set(
            load_itu_p1410(environment, extent_m=extent_m, seed=seed, origin_lla=origin_lla)
        )

    @classmethod
    def from_osm(
        cls,
        path: str | Path,
        origin_lla: ArrayLike | None = None,
        *,
        metres_per_level: float = METRES_PER_LEVEL_M,
        default_height_m: float | None = DEFAULT_HEIGHT_M,
        levels_by_type: Mapping[str, float] | None = None,
    ) -> City:
        """2.5D buildings from OpenStreetMap XML; see :func:`hapsplan.city.osm.load_osm`."""
        return cls.from_footprint_set(
            load_osm(
                path,
                origin_lla,
                metres_per_level=metres_per_level,
                default_height_m=default_height_m,
                levels_by_type=levels_by_type,
            )
        )

    @classmethod
    def from_cityjson(
        cls, path: str | Path, origin_lla: ArrayLike | None = None, *, crs: str | None = None
    ) -> City:
        """A CityJSON 1.x model (LoD1/LoD2); see :func:`hapsplan.city.cityjson.load_cityjson`."""
        return cls.from_mesh_scene(load_cityjson(path, origin_lla, crs=crs))

    @classmethod
    def from_mesh(cls, path: str | Path, origin_lla: ArrayLike, *, up: str = "z") -> City:
        """A triangle mesh file in local ENU metres; see :func:`hapsplan.city.mesh.load_mesh`."""
        return cls.from_mesh_scene(load_mesh(path, origin_lla, up=up))

    @classmethod
    def from_mitsuba(cls, path: str | Path, origin_lla: ArrayLike) -> City:
        """A Mitsuba 3 / Sionna RT scene; see :func:`hapsplan.city.mitsuba.load_mitsuba`."""
        return cls.from_mesh_scene(load_mitsuba(path, origin_lla))
