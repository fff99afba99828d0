"""Footprint cities: loading 10,000 OSM or GeoJSON buildings, until the Embree scene is built.

The city is generated: 10,000 rotated rectangles (8-25 m sides) on a jittered 100 x 100
grid about Oakland, tagged as OpenStreetMap buildings are (40 % ``height``, 20 %
``building:levels``, 40 % nothing, which the height chain gives the default), written once
as OSM XML and once as GeoJSON. hapsplan is timed through ``City.from_osm`` /
``City.from_geojson`` plus the first ``city.engine`` (the Embree scene of the LOS test).

The baseline does the same job the plain way, in the same process and alternately: parse
the file (``xml.etree.ElementTree`` / ``json``), one ``shapely`` polygon per building in a
local equirectangular frame, ``trimesh.creation.extrude_polygon`` per building,
``trimesh.util.concatenate``, and an Embree scene of the result. It applies the same
heights (tag, else levels x 3 m, else 9 m) but checks nothing.

Goal: a few seconds for 10,000 buildings; ratio (baseline time / hapsplan time) > 1.
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import best_of_pair, table, write_csv  # noqa: E402

LAT0, LON0 = 37.81, -122.29
M_PER_DEG_LAT = 111_000.0


def generate_buildings(n: int, seed: int = 0) -> list[tuple[np.ndarray, dict[str, str]]]:
    """``n`` closed lon/lat rings (5, 2) [deg] with OSM-like tags."""
    rng = np.random.default_rng(seed)
    side = math.ceil(math.sqrt(n))
    m_per_deg_lon = M_PER_DEG_LAT * math.cos(math.radians(LAT0))
    out = []
    for i in range(n):
        cx, cy = (i % side) * 40.0 + rng.uniform(-5, 5), (i // side) * 40.0 + rng.uniform(-5, 5)
        w, d, a = rng.uniform(8, 25), rng.uniform(8, 25), rng.uniform(0, math.pi)
        corners = np.array([[-w, -d], [w, -d], [w, d], [-w, d], [-w, -d]]) / 2
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        xy = corners @ rot.T + [cx, cy]
        ring = np.column_stack([LON0 + xy[:, 0] / m_per_deg_lon, LAT0 + xy[:, 1] / M_PER_DEG_LAT])
        u = rng.uniform()
        tags = {"building": "yes"}
        if u < 0.4:
            tags["height"] = f"{rng.uniform(4, 60):.1f}"
        elif u < 0.6:
            tags["building:levels"] = str(int(rng.integers(1, 12)))
        out.append((ring, tags))
    return out


def write_osm(path: Path, buildings) -> Path:
    lines, ways, nid = ['<?xml version="1.0"?>', '<osm version="0.6">'], [], 0
    for k, (ring, tags) in enumerate(buildings):
        ids = []
        for lon, lat in ring[:-1]:
            nid += 1
            lines.append(f'<node id="{nid}" lat="{lat:.7f}" lon="{lon:.7f}"/>')
            ids.append(nid)
        nds = "".join(f'<nd ref="{r}"/>' for r in ids + ids[:1])
        tg = "".join(f'<tag k="{a}" v="{b}"/>' for a, b in tags.items())
        ways.append(f'<way id="{k + 1}">{nds}{tg}</way>')
    path.write_text("\n".join(lines + ways + ["</osm>"]))
    return path


def write_geojson(path: Path, buildings) -> Path:
    feats = []
    for ring, tags in buildings:
        props = {k: v for k, v in tags.items() if k != "building"}
        feats.append(
            {
                "type": "Feature",
                "properties": props,
                "geometry": {"type": "Polygon", "coordinates": [ring.tolist()]},
            }
        )
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return path


def _height(tags: dict) -> float:
    if tags.get("height"):
        return float(tags["height"])
    if tags.get("building:levels"):
        return 3.0 * float(tags["building:levels"])
    return 9.0


def _baseline_mesh(rings_tags) -> object:
    """shapely + trimesh: extrude each polygon, concatenate, build an Embree scene."""
    import shapely
    import trimesh
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    m_per_deg_lon = M_PER_DEG_LAT * math.cos(math.radians(LAT0))
    meshes = []
    for ring, tags in rings_tags:
        xy = np.column_stack(
            [(ring[:, 0] - LON0) * m_per_deg_lon, (ring[:, 1] - LAT0) * M_PER_DEG_LAT]
        )
        meshes.append(trimesh.creation.extrude_polygon(shapely.Polygon(xy), _height(tags)))
    mesh = trimesh.util.concatenate(meshes)
    scene = RayMeshIntersector(mesh)
    scene.intersects_any(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))  # builds the BVH
    return scene


def baseline_osm(path: Path):
    root = ET.parse(path).getroot()
    nodes = {n.get("id"): (float(n.get("lon")), float(n.get("lat"))) for n in root.iter("node")}
    rings_tags = []
    for w in root.iter("way"):
        ring = np.array([nodes[nd.get("ref")] for nd in w.findall("nd")])
        rings_tags.append((ring, {t.get("k"): t.get("v") for t in w.findall("tag")}))
    return _baseline_mesh(rings_tags)


def baseline_geojson(path: Path):
    data = json.loads(path.read_text())
    rings_tags = [
        (np.asarray(f["geometry"]["coordinates"][0]), f["properties"]) for f in data["features"]
    ]
    return _baseline_mesh(rings_tags)


def run(quick: bool = False) -> list[dict]:
    from hapsplan.city import City

    try:
        import mapbox_earcut  # noqa: F401 - the triangulation engine of the baseline
    except ImportError:
        raise SystemExit(
            "bench_footprint_load needs mapbox-earcut for its trimesh baseline "
            "(pip install .[bench])"
        ) from None

    n = 10_000
    repeat = 2 if quick else 3
    buildings = generate_buildings(n)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        osm = write_osm(Path(tmp) / "city.osm", buildings)
        gj = write_geojson(Path(tmp) / "city.geojson", buildings)

        def ours_osm():
            city = City.from_osm(osm)
            city.engine  # noqa: B018 - the Embree scene is part of loading
            return city

        def ours_geojson():
            city = City.from_geojson(gj, height_property="height", units="m")
            city.engine  # noqa: B018
            return city

        for fmt_name, ours, base, path in (
            ("osm", ours_osm, baseline_osm, osm),
            ("geojson", ours_geojson, baseline_geojson, gj),
        ):
            city = ours()
            rep = city.load_report
            assert rep.loaded == n, rep.summary()  # nothing dropped
            t_ours, t_base = best_of_pair(ours, lambda b=base, p=path: b(p), repeat=repeat)
            rows.append(
                {
                    "format": fmt_name,
                    "buildings": n,
                    "file_MB": path.stat().st_size / 1e6,
                    "triangles": len(city.faces),
                    "hapsplan_s": t_ours,
                    "baseline_s": t_base,
                    "ratio": t_base / t_ours,
                    "heights_tag_levels_assumed": (
                        f"{rep.heights_from_tag}/{rep.heights_from_levels}/{rep.heights_assumed}"
                    ),
                }
            )
    return rows


def main(quick: bool = False) -> list[dict]:
    rows = run(quick)
    print(
        "\n## Footprint cities: 10,000 OSM / GeoJSON buildings to an Embree scene "
        "(goal a few seconds, ratio > 1)\n"
    )
    print(table(rows))
    write_csv("footprint_load", rows)
    return rows


if __name__ == "__main__":
    main("--quick" in sys.argv)
