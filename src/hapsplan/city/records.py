"""What a city loader hands to :class:`hapsplan.city.City`: a load report and raw geometry.

Loaders are pure functions from a file to one of two records, so that they depend on
nothing above them and :mod:`hapsplan.city.model` depends on them, never the reverse:

* :class:`FootprintSet` - 2.5D buildings (footprint polygons, bases and heights in the
  local ENU frame), extruded by :meth:`City.from_footprints
  <hapsplan.city.model.City.from_footprints>`.
* :class:`MeshScene` - one triangle soup in the local ENU frame with a per-triangle ground
  flag, turned into a non-prismatic city by :meth:`City.from_mesh_scene
  <hapsplan.city.model.City.from_mesh_scene>`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely

__all__ = ["LoadReport", "FootprintSet", "MeshScene", "count_skip"]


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


def count_skip(skipped: dict[str, int], reason: str) -> None:
    """Add one dropped input to ``skipped[reason]`` (in place)."""
    skipped[reason] = skipped.get(reason, 0) + 1


@dataclass(frozen=True, eq=False)
class FootprintSet:
    """2.5D buildings read from a file, in the ENU frame of ``origin_lla``, not yet extruded.

    Attributes
    ----------
    footprints_enu_m : sequence of shapely.Polygon
        Footprints in the ENU plane [m] (holes allowed; repaired and oriented on extrusion).
    heights_m : (K,) float
        Roof height above the base of each footprint [m].
    base_m : (K,) float
        ENU up of each footprint's ground [m].
    origin_lla : (3,) float
        Frame origin: latitude [deg], longitude [deg], height [m].
    source : str
        Description of where the buildings came from.
    load_report : LoadReport
        Counts of loaded, skipped and defaulted inputs.
    """

    footprints_enu_m: Sequence[shapely.Polygon]
    heights_m: np.ndarray
    base_m: np.ndarray
    origin_lla: np.ndarray
    source: str
    load_report: LoadReport


@dataclass(frozen=True, eq=False)
class MeshScene:
    """A triangle mesh read from a file, in the ENU frame of ``origin_lla``.

    Attributes
    ----------
    vertices_enu_m : (V, 3) float
        Vertices, east/north/up [m], all finite.
    faces : (F, 3) int
        Triangles (vertex indices), F > 0.
    ground_face : (F,) bool
        True for triangles of shapes named as ground or terrain (occluders that are left
        out of the derived footprints).
    origin_lla : (3,) float
        Frame origin: latitude [deg], longitude [deg], height [m].
    source : str
        Description of where the mesh came from.
    load_report : LoadReport
        Counts of loaded and skipped shapes (notes are added when footprints are derived).
    """

    vertices_enu_m: np.ndarray
    faces: np.ndarray
    ground_face: np.ndarray
    origin_lla: np.ndarray
    source: str
    load_report: LoadReport
