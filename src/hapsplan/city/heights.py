"""The height of a 2.5D building from its tags: data, then storeys, then a stated default.

The chain (``docs/city.md``, section 3), the same for OpenStreetMap tags and GeoJSON
properties:

1. a height value (``height``, else ``building:height``; ``"12"``, ``"12 m"``, ``"40 ft"``),
2. else ``building:levels`` (+ ``roof:levels``) x ``metres_per_level``,
3. else the default: ``default_levels_by_type[building]`` x ``metres_per_level`` for the
   small building types listed there, else ``default_height_m``.

A value that is present but unreadable or not positive falls through to the next step and
is counted, so that the load report can say so. The defaults:

* :data:`METRES_PER_LEVEL_M` = 3 m per storey: the usual OSM 3D convention, close to the
  residential floor-to-floor height of 3.1 m of the CTBUH height calculator [1]_ (offices:
  3.9 m).
* :data:`DEFAULT_HEIGHT_M` = 9 m: OSM2World's three storeys for a building whose tags give
  no height [2]_, at 3 m per storey.
* :data:`DEFAULT_LEVELS_BY_TYPE`: OSM2World's one storey for garages, carports, sheds,
  huts, cabins, greenhouses and roofs, and five for multi-storey car parks [2]_.

References
----------
.. [1] Council on Tall Buildings and Urban Habitat, "CTBUH height calculator: assumptions,"
   Chicago, IL, USA, 2013. Floor-to-floor heights 3.9 m (office), 3.1 m (residential or
   hotel), 3.5 m (mixed use).
.. [2] T. Knerr et al., "OSM2World," ``BuildingDefaults.java``, open-source OpenStreetMap
   to 3D converter, 2024. Default 3 levels; 1 level for garage(s), carport, hut, shed,
   cabin, greenhouse and roof; 5 for ``parking=multi-storey``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from hapsplan.city.errors import CityError
from hapsplan.city.units import METRES_PER_LEVEL_M, parse_length_m

__all__ = [
    "DEFAULT_HEIGHT_M",
    "DEFAULT_LEVELS_BY_TYPE",
    "HeightRule",
    "HeightTally",
    "METRES_PER_LEVEL_M",
    "height_rule",
]

#: Height [m] of a building with neither a height nor storeys nor a listed type [2]_.
DEFAULT_HEIGHT_M = 3 * METRES_PER_LEVEL_M
#: Storeys assumed for building types that are usually lower (or higher) than the default
#: [2]_; the key is the ``building`` (or ``building:part``) value, ``parking=multi-storey``
#: is looked up as ``"parking=multi-storey"``.
DEFAULT_LEVELS_BY_TYPE: Mapping[str, float] = {
    "garage": 1,
    "garages": 1,
    "carport": 1,
    "shed": 1,
    "hut": 1,
    "cabin": 1,
    "greenhouse": 1,
    "roof": 1,
    "parking=multi-storey": 5,
}

HeightSource = Literal["tag", "levels", "assumed"]


@dataclass(frozen=True)
class HeightRule:
    """How a loader turns tags into a height [m] (``docs/city.md``, section 3).

    Attributes
    ----------
    metres_per_level : float
        Storey height [m] for ``building:levels``, ``roof:levels``, ``building:min_level``
        and the per-type defaults, > 0.
    default_height_m : float or None
        Height [m] of a building that gives neither a height nor storeys and whose type
        is not in ``levels_by_type``; None skips (and counts) such buildings.
    levels_by_type : mapping of str to float
        Storeys assumed per building type; empty for one default for every type.
    """

    metres_per_level: float = METRES_PER_LEVEL_M
    default_height_m: float | None = DEFAULT_HEIGHT_M
    levels_by_type: Mapping[str, float] = field(
        default_factory=lambda: dict(DEFAULT_LEVELS_BY_TYPE)
    )

    def __post_init__(self) -> None:
        if not self.metres_per_level > 0.0:
            raise ValueError(f"metres_per_level must be positive, not {self.metres_per_level}")
        if self.default_height_m is not None and not self.default_height_m > 0.0:
            raise ValueError(f"default_height_m must be positive, not {self.default_height_m}")

    def default_for(self, tags: Mapping[str, Any]) -> float | None:
        """The assumed height [m] of a building with these tags, or None (skip it)."""
        if tags.get("parking") == "multi-storey" and "parking=multi-storey" in self.levels_by_type:
            return self.levels_by_type["parking=multi-storey"] * self.metres_per_level
        kind = tags.get("building:part")
        if kind in (None, "yes", "no"):
            kind = tags.get("building")
        if isinstance(kind, str) and kind in self.levels_by_type:
            return self.levels_by_type[kind] * self.metres_per_level
        return self.default_height_m

    def height(
        self, tags: Mapping[str, Any], unit: str = "m", height_key: str = "height"
    ) -> tuple[float | None, HeightSource | None, list[str]]:
        """The roof height [m] above the ground, where it came from, and what was unreadable.

        Parameters
        ----------
        tags : mapping
            OSM tags or GeoJSON properties.
        unit : {"m", "ft"}
            Unit of a bare number in the height value.
        height_key : str
            The height tag or property (``building:height`` is the fallback of ``height``).

        Returns
        -------
        height_m : float or None
            Roof height above the ground [m]; None when the chain ends without a default.
        source : {"tag", "levels", "assumed"} or None
            Which step gave it.
        unreadable : list of str
            Keys whose value was present but not a positive length or count.
        """
        unreadable: list[str] = []
        keys = [height_key] + (["building:height"] if height_key == "height" else [])
        for key in keys:
            value = tags.get(key)
            if value is None or value == "":
                continue
            h = parse_length_m(value, unit)
            if h is not None and h > 0.0:
                return h, "tag", unreadable
            unreadable.append(key)
        value = tags.get("building:levels")
        if value is not None and value != "":
            levels = _count(value)
            if levels is not None and levels > 0.0:
                roof = _count(tags.get("roof:levels"))
                if tags.get("roof:levels") not in (None, "") and roof is None:
                    unreadable.append("roof:levels")
                return (levels + (roof or 0.0)) * self.metres_per_level, "levels", unreadable
            unreadable.append("building:levels")
        h = self.default_for(tags)
        return h, (None if h is None else "assumed"), unreadable

    def base(self, tags: Mapping[str, Any], unit: str = "m") -> float:
        """The ENU up of the bottom of the building above its ground [m] (0 by default).

        ``min_height``, else ``building:min_level`` x ``metres_per_level``, else 0.
        """
        mh = parse_length_m(tags.get("min_height"), unit)
        if mh is not None and mh >= 0.0:
            return mh
        levels = _count(tags.get("building:min_level"))
        return 0.0 if levels is None or levels < 0.0 else levels * self.metres_per_level


def height_rule(
    path: Path,
    metres_per_level: float,
    default_height_m: float | None,
    levels_by_type: Mapping[str, float] | None,
) -> HeightRule:
    """The :class:`HeightRule` of a loader's arguments, or CityError naming the file.

    ``levels_by_type=None`` means :data:`DEFAULT_LEVELS_BY_TYPE`.
    """
    try:
        return HeightRule(
            metres_per_level=float(metres_per_level),
            default_height_m=None if default_height_m is None else float(default_height_m),
            levels_by_type=dict(
                DEFAULT_LEVELS_BY_TYPE if levels_by_type is None else levels_by_type
            ),
        )
    except (TypeError, ValueError) as exc:
        raise CityError(f"city file {path}: {exc}") from exc


def _count(value: Any) -> float | None:
    """A storey count (``"3"``, ``3``, ``"2.5"``), or None when missing or unreadable."""
    v = parse_length_m(value)
    if v is None or isinstance(value, str) and any(c.isalpha() for c in value):
        return None
    return v


@dataclass
class HeightTally:
    """Running counts of height sources and unreadable values while a loader reads tags."""

    from_tag: int = 0
    from_levels: int = 0
    assumed: int = 0
    unreadable: dict[str, int] = field(default_factory=dict)

    def add(self, source: HeightSource, unreadable: list[str]) -> None:
        """Count one kept building whose height came from ``source``."""
        if source == "tag":
            self.from_tag += 1
        elif source == "levels":
            self.from_levels += 1
        else:
            self.assumed += 1
        for key in unreadable:
            self.unreadable[key] = self.unreadable.get(key, 0) + 1

    def notes(self) -> tuple[str, ...]:
        """One note per key with unreadable values, for the load report."""
        return tuple(
            f"{n} unreadable or non-positive {key} values fell back to the next height rule"
            for key, n in sorted(self.unreadable.items())
        )
