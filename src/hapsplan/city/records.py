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
from typing import Any

import numpy as np
import shapely

__all__ = ["LOAD_WARNING_SHARE", "LoadReport", "FootprintSet", "MeshScene", "count_skip"]


#: Share of buildings whose height was assumed, or that were skipped, above which
#: :meth:`LoadReport.warning` speaks up (``docs/city.md``, section 3).
LOAD_WARNING_SHARE = 0.25


@dataclass(frozen=True)
class LoadReport:
    """What a loader kept, skipped and how it got each kept building's height.

    Every kept building's height has one origin (``docs/city.md``, section 3): the data
    (``heights_from_tag``: a height tag or property, or the geometry of a 3D model),
    ``building:levels`` (``heights_from_levels``) or the default height
    (``heights_assumed``). Mesh scenes, whose shapes are not buildings with heights, leave
    all three at 0.

    Attributes
    ----------
    loaded : int
        Buildings (features, ways, relations, city objects or mesh shapes) kept.
    skipped : dict of str to int
        Count of dropped inputs per reason (only unusable geometry drops a building).
    heights_from_tag : int
        Kept buildings whose height the data gave.
    heights_from_levels : int
        Kept buildings whose height came from ``building:levels`` (+ ``roof:levels``).
    heights_assumed : int
        Kept buildings that got the default height.
    notes : tuple of str
        Further remarks (e.g. unreadable height tags, why a mesh has no footprints).
    """

    loaded: int
    skipped: dict[str, int] = field(default_factory=dict)
    heights_from_tag: int = 0
    heights_from_levels: int = 0
    heights_assumed: int = 0
    notes: tuple[str, ...] = ()

    @property
    def n_skipped(self) -> int:
        """Total number of dropped inputs."""
        return sum(self.skipped.values())

    @property
    def defaulted_heights(self) -> int:
        """Kept buildings with the default height (the former name of ``heights_assumed``)."""
        return self.heights_assumed

    @property
    def assumed_or_skipped_share(self) -> float:
        """Share of the input buildings that were skipped or got an assumed height."""
        total = self.loaded + self.n_skipped
        return (self.heights_assumed + self.n_skipped) / total if total else 0.0

    def summary(self) -> str:
        """One line, e.g. ``"650 loaded (650 heights from the data), 0 skipped"``."""
        sources = [
            f"{n} {what}"
            for n, what in (
                (self.heights_from_tag, "heights from the data"),
                (self.heights_from_levels, "from building:levels"),
                (self.heights_assumed, "assumed"),
            )
            if n
        ]
        text = f"{self.loaded} loaded"
        if sources:
            text += f" ({', '.join(sources)})"
        text += f", {self.n_skipped} skipped"
        if self.skipped:
            reasons = "; ".join(f"{n} {why}" for why, n in sorted(self.skipped.items()))
            text += f" ({reasons})"
        return text

    def warning(self, share: float = LOAD_WARNING_SHARE) -> str | None:
        """One line when more than ``share`` of the buildings were assumed or skipped, else None.

        Parameters
        ----------
        share : float
            Threshold on :attr:`assumed_or_skipped_share` (default
            :data:`LOAD_WARNING_SHARE`, 25 %).
        """
        if self.assumed_or_skipped_share <= share:
            return None
        total = self.loaded + self.n_skipped
        return (
            f"warning: {self.heights_assumed} of {total} buildings got an assumed height and "
            f"{self.n_skipped} were skipped ({100 * self.assumed_or_skipped_share:.0f} %, more "
            f"than {100 * share:.0f} %), so the LOS results describe a partly guessed city"
        )

    def to_dict(self) -> dict[str, Any]:
        """The report as plain JSON types (the ``city_load`` object of ``summary.json``)."""
        return {
            "loaded": self.loaded,
            "heights_from_tag": self.heights_from_tag,
            "heights_from_levels": self.heights_from_levels,
            "heights_assumed": self.heights_assumed,
            "skipped": dict(sorted(self.skipped.items())),
            "skipped_total": self.n_skipped,
            "assumed_or_skipped_share": self.assumed_or_skipped_share,
            "warning": self.warning(),
            "notes": list(self.notes),
        }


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
