"""GeoJSON footprints with height properties (NYC Open Data preset: feet)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from hapsplan.city.errors import CityError
from hapsplan.city.files import check_file, check_origin, default_origin
from hapsplan.city.heights import (
    DEFAULT_HEIGHT_M,
    METRES_PER_LEVEL_M,
    HeightTally,
    height_rule,
)
from hapsplan.city.lonlat import ring_has_area_lonlat
from hapsplan.city.records import FootprintSet, LoadReport, count_skip
from hapsplan.city.units import UNIT_M, parse_length_m
from hapsplan.geodesy import lla_to_enu

__all__ = ["load_geojson"]


#: Property names that other GeoJSON sources give the building height under (OSM through
#: osmtogeojson, Overture Maps and Microsoft's footprints use ``height``).
_OTHER_HEIGHT_KEYS = frozenset({"height", "building:height", "height_m", "HEIGHT", "Height"})


def _other_height_note(other: dict[str, int], height_property: str, from_data: int) -> tuple:
    """A note when no feature has ``height_property`` but some have another height key."""
    if from_data or not other:
        return ()
    key, n = max(sorted(other.items()), key=lambda kv: kv[1])
    return (
        f"no feature has a usable '{height_property}', but {n} have '{key}': set [city] "
        f'height_property = "{key}" (and height_units) to read it',
    )


def load_geojson(
    path: str | Path,
    origin_lla: ArrayLike | None = None,
    *,
    height_property: str = "height_roof",
    ground_property: str | None = "ground_elevation",
    units: str = "ft",
    metres_per_level: float = METRES_PER_LEVEL_M,
    default_height_m: float | None = DEFAULT_HEIGHT_M,
    levels_by_type: Mapping[str, float] | None = None,
) -> FootprintSet:
    """Load 2.5D buildings from a GeoJSON file of footprints (WGS-84 lon/lat).

    Heights follow the chain of :class:`~hapsplan.city.heights.HeightRule`
    (``docs/city.md``, section 3): the ``height_property``, else the ``building:levels``
    (+ ``roof:levels``) properties x ``metres_per_level``, else the default (per
    ``building`` type, else ``default_height_m``). Only unusable geometry drops a feature:
    not a polygon, no ring of four positions, or no area; each is counted by reason.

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
    metres_per_level : float
        Storey height [m] for ``building:levels`` and ``roof:levels`` (default 3 m).
    default_height_m : float or None
        Height [m] of a feature with neither a height nor storeys (default 9 m, three
        storeys); None skips and counts such features instead.
    levels_by_type : mapping of str to float, optional
        Storeys assumed per ``building`` property value; default
        :data:`~hapsplan.city.heights.DEFAULT_LEVELS_BY_TYPE`, ``{}`` for none.

    Returns
    -------
    FootprintSet
        One building per feature (a MultiPolygon gives several footprints), with a load
        report that counts heights from the data, from storeys and assumed.

    Raises
    ------
    CityError
        Missing or unparsable file, non-finite coordinates, or no usable building.
    """
    path = Path(path)
    if units not in UNIT_M:
        raise CityError(f"city file {path}: units must be 'ft' or 'm', not {units!r}")
    rule = height_rule(path, metres_per_level, default_height_m, levels_by_type)
    check_file(path)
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
    tally = HeightTally()
    other_keys: dict[str, int] = {}  # height-like properties that height_property is not
    for i_feature, feature in enumerate(features):
        geom = feature.get("geometry") if isinstance(feature, dict) else None
        props = (feature.get("properties") or {}) if isinstance(feature, dict) else {}
        if not isinstance(geom, dict) or geom.get("type") not in ("Polygon", "MultiPolygon"):
            count_skip(skipped, "not a polygon")
            continue
        if not isinstance(props, dict):
            props = {}
        h, h_source, unreadable = rule.height(props, units, height_property)
        for key in _OTHER_HEIGHT_KEYS.intersection(props).difference([height_property]):
            other_keys[key] = other_keys.get(key, 0) + 1
        if h is None:
            count_skip(skipped, f"no {height_property} or building:levels (no default height)")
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
                        f"city file {path} has a malformed coordinate ring in feature {i_feature}"
                    ) from exc
                if not np.all(np.isfinite(xy)):
                    raise CityError(
                        f"city file {path} has a non-finite coordinate in feature {i_feature}"
                    )
                rings.append(xy)
            if not rings or len(rings[0]) < 4 or not ring_has_area_lonlat(rings[0]):
                continue  # no usable shell
            for r, xy in enumerate(x for x in rings if len(x) >= 4):
                rings_lonlat.append(xy)
                ring_layout.append((b, n_poly, r))
            n_poly += 1
            got = True
        if not got:
            count_skip(skipped, "no ring with an area")
            continue
        tally.add(h_source, unreadable)
        heights.append(h)
        grounds.append(0.0 if g is None else g)
    if not heights:
        raise CityError(f"city file {path} has no usable building ({_reasons(skipped)})")
    allxy = np.vstack(rings_lonlat)
    lon, lat = allxy[:, 0], allxy[:, 1]
    outside = np.flatnonzero((np.abs(lat) > 90.0) | (np.abs(lon) > 360.0))
    if outside.size:
        k = outside[0]
        raise CityError(
            f"city file {path} has coordinates outside lon/lat range (e.g. {lon[k]:g}, "
            f"{lat[k]:g}): GeoJSON is WGS 84 longitude and latitude in degrees (RFC 7946), "
            "so reproject a file in projected coordinates (metres or feet) to EPSG:4326"
        )
    origin = (
        default_origin(lat, lon)
        if origin_lla is None
        else check_origin(origin_lla, f"city file {path}")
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
    report = LoadReport(
        loaded=len(heights),
        skipped=skipped,
        heights_from_tag=tally.from_tag,
        heights_from_levels=tally.from_levels,
        heights_assumed=tally.assumed,
        notes=tally.notes() + _other_height_note(other_keys, height_property, tally.from_tag),
    )
    return FootprintSet(
        footprints_enu_m=footprints,
        heights_m=np.asarray(heights)[fb],
        base_m=base_b[fb],
        origin_lla=origin,
        source=f"geojson:{path} ({len(heights)} buildings)",
        load_report=report,
    )


def _reasons(skipped: dict[str, int]) -> str:
    return "skipped: " + "; ".join(f"{n} {why}" for why, n in sorted(skipped.items()))
