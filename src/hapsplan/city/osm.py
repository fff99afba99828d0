"""OpenStreetMap XML buildings: ways and multipolygon relations, heights from tags."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import shapely
from numpy.typing import ArrayLike

from hapsplan.city.errors import CityError
from hapsplan.city.files import check_origin, default_origin, parse_xml
from hapsplan.city.heights import (
    DEFAULT_HEIGHT_M,
    METRES_PER_LEVEL_M,
    HeightTally,
    height_rule,
)
from hapsplan.city.lonlat import has_area_lonlat, lonlat_to_enu_xy
from hapsplan.city.records import FootprintSet, LoadReport, count_skip

__all__ = ["load_osm"]


def load_osm(
    path: str | Path,
    origin_lla: ArrayLike | None = None,
    *,
    metres_per_level: float = METRES_PER_LEVEL_M,
    default_height_m: float | None = DEFAULT_HEIGHT_M,
    levels_by_type: Mapping[str, float] | None = None,
) -> FootprintSet:
    """Load 2.5D buildings from an OpenStreetMap XML file; no usable building is dropped.

    Buildings are ways tagged ``building`` or ``building:part`` (any value but
    ``no``) and ``type=multipolygon`` relations with those tags, whose ``outer`` and
    ``inner`` rings are assembled from member ways. Following the Simple 3D Buildings
    convention, a ``building`` outline that contains a ``building:part`` is replaced by
    its parts (skipped, counted).

    Heights follow the chain of :class:`~hapsplan.city.heights.HeightRule`
    (``docs/city.md``, section 3): ``height`` (``"12"``, ``"12 m"``, ``"40 ft"``,
    ``"12,5"``; else ``building:height``), else ``(building:levels + roof:levels) x
    metres_per_level``, else the default (one storey for garages, sheds and the like, five
    for multi-storey car parks, else ``default_height_m``). The prism starts at
    ``min_height`` (else ``building:min_level x metres_per_level``, else 0) above a flat
    ground at ENU up 0. Only unusable geometry drops a building: an unclosed way or ring,
    missing nodes or member ways, a footprint without area, or a part whose height is not
    above its ``min_height``; each is counted by reason in the load report.

    Parameters
    ----------
    path : str or Path
        ``.osm`` XML file.
    origin_lla : (3,) float, optional
        ENU frame origin; default the centre of the buildings' bounding box at 0 m.
    metres_per_level : float
        Storey height [m] (default 3 m).
    default_height_m : float or None
        Height [m] for buildings with neither a height nor storeys (default 9 m, three
        storeys); None skips and counts them instead.
    levels_by_type : mapping of str to float, optional
        Storeys assumed per ``building`` value; default
        :data:`~hapsplan.city.heights.DEFAULT_LEVELS_BY_TYPE`, ``{}`` for none.

    Returns
    -------
    FootprintSet
        With a load report that counts heights from tags, from storeys and assumed.

    Raises
    ------
    CityError
        Missing, malformed or unsafe XML, a bad height rule, or no usable building.
    """
    path = Path(path)
    rule = height_rule(path, metres_per_level, default_height_m, levels_by_type)
    root = parse_xml(path)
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
            if len(outer_ids) == 1 and outer_ids[0] in ways and is_building(ways[outer_ids[0]][1]):
                tags = ways[outer_ids[0]][1]
            else:
                continue
        relation_outer_ways.update(outer_ids)
        if any(i not in ways for i in outer_ids + inner_ids):
            count_skip(skipped, "relation references missing ways")
            continue
        outers = _assemble_rings([ways[i][0] for i in outer_ids])
        inners = _assemble_rings([ways[i][0] for i in inner_ids])
        if outers is None or inners is None or not outers:
            count_skip(skipped, "unclosed multipolygon ring")
            continue
        candidates.append((outers, inners, tags))
    for wid, (refs, tags) in ways.items():
        if not is_building(tags):
            continue
        if wid in relation_outer_ways:
            continue  # loaded through its relation
        if len(refs) < 4 or refs[0] != refs[-1]:
            count_skip(skipped, "unclosed way")
            continue
        candidates.append(([refs], [], tags))

    # Resolve geometry in lon/lat, one entry per building (several shells stay one building).
    buildings_ll: list[tuple[shapely.Geometry, dict[str, str]]] = []
    for outers, inners, tags in candidates:
        rings = outers + inners
        if any(r not in nodes for ring in rings for r in ring):
            count_skip(skipped, "references missing nodes")
            continue

        def xy(ring: list[str]) -> list[tuple[float, float]]:
            return [(nodes[r][1], nodes[r][0]) for r in ring]

        holes = [shapely.Polygon(xy(r)) for r in inners]
        shells = []
        for shell in outers:
            p = shapely.Polygon(xy(shell))
            mine = [h.exterior.coords for h in holes if p.contains(h.representative_point())]
            shells.append(shapely.Polygon(p.exterior.coords, mine) if mine else p)
        geom = shells[0] if len(shells) == 1 else shapely.MultiPolygon(shells)
        buildings_ll.append((geom, tags))
    if not buildings_ll and not skipped:
        raise CityError(f"city file {path} has no buildings")
    usable = has_area_lonlat(np.asarray([g for g, _ in buildings_ll], dtype=object))
    if not buildings_ll:
        usable = np.zeros(0, dtype=bool)
    for _ in range(int(np.count_nonzero(~usable))):
        count_skip(skipped, "footprint without area")
    buildings_ll = [b for b, ok in zip(buildings_ll, usable, strict=True) if ok]
    # Simple 3D Buildings: outlines that contain parts are represented by the parts.
    part_points = [
        g.representative_point() for g, t in buildings_ll if t.get("building:part", "no") != "no"
    ]
    tree = shapely.STRtree(part_points) if part_points else None
    kept: list[tuple[shapely.Geometry, float, float]] = []
    tally = HeightTally()
    for geom, tags in buildings_ll:
        is_outline = tags.get("building:part", "no") == "no"
        if is_outline and tree is not None and len(tree.query(geom, "contains_properly")):
            count_skip(skipped, "outline replaced by building:part")
            continue
        h, source, unreadable = rule.height(tags)
        if h is None:
            count_skip(skipped, "no height or building:levels (no default height)")
            continue
        mh = rule.base(tags)
        if not h > mh:
            count_skip(skipped, "height not above min_height")
            continue
        tally.add(source, unreadable)
        kept.append((geom, mh, h - mh))
    if not kept:
        reasons = "; ".join(f"{n} {why}" for why, n in sorted(skipped.items()))
        raise CityError(f"city file {path} has no usable building (skipped: {reasons})")
    geoms_ll = np.asarray([k[0] for k in kept], dtype=object)
    all_ll = shapely.get_coordinates(geoms_ll)
    origin = (
        default_origin(all_ll[:, 1], all_ll[:, 0])
        if origin_lla is None
        else check_origin(origin_lla, f"city file {path}")
    )
    geoms_enu = shapely.transform(geoms_ll, lambda ll: lonlat_to_enu_xy(ll, origin))
    footprints = list(geoms_enu)
    report = LoadReport(
        loaded=len(kept),
        skipped=skipped,
        heights_from_tag=tally.from_tag,
        heights_from_levels=tally.from_levels,
        heights_assumed=tally.assumed,
        notes=tally.notes(),
    )
    return FootprintSet(
        footprints_enu_m=footprints,
        heights_m=np.array([k[2] for k in kept]),
        base_m=np.array([k[1] for k in kept]),
        origin_lla=origin,
        source=f"osm:{path} ({len(kept)} buildings)",
        load_report=report,
    )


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
