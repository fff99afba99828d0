"""OpenStreetMap XML buildings: ways and multipolygon relations, heights from tags."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from hapsplan.city.errors import CityError
from hapsplan.city.files import check_origin, default_origin, parse_xml
from hapsplan.city.records import FootprintSet, LoadReport, count_skip
from hapsplan.city.units import METRES_PER_LEVEL_M, parse_length_m
from hapsplan.geodesy import lla_to_enu

__all__ = ["load_osm"]


def load_osm(
    path: str | Path,
    origin_lla: ArrayLike | None = None,
    *,
    metres_per_level: float = METRES_PER_LEVEL_M,
    default_height_m: float | None = None,
) -> FootprintSet:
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
    FootprintSet

    Raises
    ------
    CityError
        Missing, malformed or unsafe XML, or no building with a positive height.
    """
    path = Path(path)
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

    # Resolve geometry in lon/lat, then heights.
    shells_ll: list[tuple[shapely.Polygon, dict[str, str]]] = []
    for outers, inners, tags in candidates:
        rings = outers + inners
        if any(r not in nodes for ring in rings for r in ring):
            count_skip(skipped, "references missing nodes")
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
            count_skip(skipped, "outline replaced by building:part")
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
                count_skip(skipped, "no height, building:levels or default height")
                continue
        mh = parse_length_m(tags.get("min_height"))
        if mh is None:
            min_level = parse_length_m(tags.get("building:min_level"))
            mh = 0.0 if min_level is None else min_level * metres_per_level
        if not h > mh:
            count_skip(skipped, "height not above min_height")
            continue
        n_levels += from_levels
        n_default += from_default
        kept.append((poly, mh, h - mh))
    if not kept:
        raise CityError(f"city file {path} has no buildings with a positive height")
    all_ll = shapely.get_coordinates(np.asarray([k[0] for k in kept], dtype=object))
    origin = (
        default_origin(all_ll[:, 1], all_ll[:, 0])
        if origin_lla is None
        else check_origin(origin_lla, f"city file {path}")
    )
    footprints = [_lonlat_polygon_to_enu(p, origin) for p, _, _ in kept]
    report = LoadReport(
        loaded=len(kept),
        skipped=skipped,
        defaulted_heights=n_default,
        heights_from_levels=n_levels,
    )
    return FootprintSet(
        footprints_enu_m=footprints,
        heights_m=np.array([k[2] for k in kept]),
        base_m=np.array([k[1] for k in kept]),
        origin_lla=origin,
        source=f"osm:{path} ({len(kept)} buildings)",
        load_report=report,
    )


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
