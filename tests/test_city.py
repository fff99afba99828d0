"""City model tests: loaders, extrusion, validation and the shipped Wall Street model."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import shapely
import trimesh
from shapely import Polygon, box

from hapsplan.city import City, CityError, extrude_prisms, parse_length_m
from hapsplan.constants import FOOT_M
from hapsplan.geodesy import enu_to_lla

DATA = Path(__file__).parent / "data"
ORIGIN = np.array([40.7066, -74.0098, 0.0])


def assert_one_sentence(exc: pytest.ExceptionInfo, name: str) -> None:
    msg = str(exc.value)
    assert name in msg
    assert msg.count(". ") == 0 and "\n" not in msg, msg


# ------------------------------------------------------------------ shipped model


def test_wall_street_model_loads_fast_with_metric_heights():
    t0 = time.perf_counter()
    city = City.wall_street()
    elapsed = time.perf_counter() - t0
    assert elapsed < 1.0
    assert city.n_buildings == 650
    assert len(city.footprints_enu_m) == 650
    assert city.load_report.n_skipped == 0
    assert "650 buildings" in city.source
    # One World Trade Center: height_roof 1408.377901 ft.
    assert city.heights_m.max() == pytest.approx(1408.377901 * FOOT_M, abs=1e-6)
    assert city.heights_m.max() == pytest.approx(429.27, abs=0.01)
    assert city.heights_m.min() > 17.0
    assert 0.0 <= city.base_m.max() <= 12.6 * 1.0 and city.base_m.min() > -0.1
    # Origin: the centre of the lon/lat bounding box, at 0 m.
    np.testing.assert_allclose(
        city.origin_lla, [0.5 * (40.70305 + 40.71499), 0.5 * (-74.01792 - 73.99603), 0.0], atol=1e-5
    )
    b = city.bounds_enu_m
    # Extent 1.85 km x 1.33 km about the origin; tallest roof about 431 m.
    assert b[0, 0] == pytest.approx(-925, abs=3) and b[1, 0] == pytest.approx(925, abs=3)
    assert b[0, 1] == pytest.approx(-663, abs=3) and b[1, 1] == pytest.approx(663, abs=3)
    assert 429.0 < b[1, 2] < 432.0
    # Corners map back to the documented lon/lat extent.
    sw = enu_to_lla([b[0, 0], b[0, 1], 0.0], city.origin_lla)
    assert sw[0] == pytest.approx(40.70305, abs=2e-5) and sw[1] == pytest.approx(
        -74.01792, abs=2e-5
    )


def test_wall_street_mesh_counts():
    city = City.wall_street()
    fps = city.footprints_enu_m
    n_ring_vertices = sum(len(r.coords) - 1 for p in fps for r in [p.exterior, *p.interiors])
    n_holes = sum(len(p.interiors) for p in fps)
    assert n_holes == 17  # 6 buildings with 1, 1, 1, 3, 4 and 7 courtyards
    walls = 2 * n_ring_vertices  # two triangles per edge
    roofs = sum(
        len(p.exterior.coords)
        - 1
        + sum(len(r.coords) - 1 for r in p.interiors)
        + 2 * len(p.interiors)
        - 2
        for p in fps
    )
    assert len(city.faces) == walls + roofs
    assert len(city.vertices_enu_m) == 2 * n_ring_vertices
    # Watertight except the open bottom: every edge has two faces, bottom edges one.
    mesh = city.to_trimesh()
    edges = np.sort(mesh.edges, axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.sum(counts == 1) == n_ring_vertices
    assert np.all(counts <= 2)
    # Roofs cover the footprints exactly (projected roof area == footprint area).
    roof = mesh.faces[walls:]
    tri = mesh.vertices[roof]
    d1, d2 = tri[:, 1, :2] - tri[:, 0, :2], tri[:, 2, :2] - tri[:, 0, :2]
    area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    assert area.sum() == pytest.approx(sum(p.area for p in fps), rel=1e-9)
    assert np.all(mesh.face_normals[walls:, 2] > 0.999)  # roofs face up
    # Walls face outward: a point 1 cm along the normal is outside the wall's own footprint
    # and 1 cm against it inside.
    per_poly = [len(r.coords) - 1 for p in fps for r in [p.exterior, *p.interiors]]
    ring_poly = np.repeat(np.arange(len(fps)), [1 + len(p.interiors) for p in fps])
    poly_of_vertex = np.repeat(ring_poly, per_poly)
    own = np.asarray(fps, dtype=object)[poly_of_vertex[mesh.faces[:walls, 0]]]
    wn = mesh.face_normals[:walls, :2]
    wc = mesh.triangles_center[:walls, :2]
    out = wc + 0.01 * wn
    inn = wc - 0.01 * wn
    assert not shapely.contains_xy(own, out[:, 0], out[:, 1]).any()
    assert shapely.contains_xy(own, inn[:, 0], inn[:, 1]).all()


def test_wall_street_street_canyon_is_nlos_low_los_high():
    city = City.wall_street()
    from hapsplan.receivers import WALL_STREET_ROI_LLA, roi_polygon_enu, sample_street_receivers

    rx = sample_street_receivers(city, 30, roi_polygon_enu(WALL_STREET_ROI_LLA, city.origin_lla))
    az = np.radians(np.arange(0, 360, 10.0))
    low = 2.02e7 * np.column_stack(
        [
            np.cos(np.radians(10)) * np.sin(az),
            np.cos(np.radians(10)) * np.cos(az),
            np.full_like(az, np.sin(np.radians(10))),
        ]
    )
    zen = np.array([[0.0, 0.0, 2.02e7]])
    assert city.los(rx, low).mean() < 0.1  # deep canyons
    assert city.los(rx, zen).mean() > 0.6


# ------------------------------------------------------------------ GeoJSON


def write_geojson(path: Path, features) -> Path:
    path.write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    return path


def lonlat_square(lat0, lon0, d_deg, hole=None):
    ring = [
        [lon0, lat0],
        [lon0 + d_deg, lat0],
        [lon0 + d_deg, lat0 + d_deg],
        [lon0, lat0 + d_deg],
        [lon0, lat0],
    ]
    return [ring] if hole is None else [ring, hole]


def test_geojson_multipolygon_with_hole(tmp_path):
    lat0, lon0 = 40.7, -74.01
    hole = [
        [lon0 + 2e-4, lat0 + 2e-4],
        [lon0 + 2e-4, lat0 + 8e-4],
        [lon0 + 8e-4, lat0 + 8e-4],
        [lon0 + 8e-4, lat0 + 2e-4],
        [lon0 + 2e-4, lat0 + 2e-4],
    ]
    feats = [
        {
            "type": "Feature",
            "properties": {"h": "100", "g": 2.0},
            "geometry": {
                "type": "MultiPolygon",
                "coordinates": [
                    lonlat_square(lat0, lon0, 1e-3, hole),
                    lonlat_square(lat0, lon0 + 2e-3, 5e-4),
                ],
            },
        },
        {
            "type": "Feature",
            "properties": {"h": 0},
            "geometry": {"type": "Polygon", "coordinates": lonlat_square(lat0 + 3e-3, lon0, 1e-4)},
        },
        {
            "type": "Feature",
            "properties": {},
            "geometry": {"type": "Polygon", "coordinates": lonlat_square(lat0 + 4e-3, lon0, 1e-4)},
        },
        {
            "type": "Feature",
            "properties": {"h": 5},
            "geometry": {"type": "Point", "coordinates": [lon0, lat0]},
        },
    ]
    path = write_geojson(tmp_path / "blocks.geojson", feats)
    city = City.from_geojson(path, height_property="h", ground_property="g", units="m")
    assert city.n_buildings == 1
    assert len(city.footprints_enu_m) == 2
    assert city.load_report.skipped == {
        "non-positive height": 1,
        "missing h": 1,
        "not a polygon": 1,
    }
    assert "3 skipped" in city.load_report.summary()
    outer = city.footprints_enu_m[0]
    assert len(outer.interiors) == 1
    np.testing.assert_allclose(city.heights_m, 100.0)
    np.testing.assert_allclose(city.base_m, 2.0, atol=0.2)  # ENU up incl. curvature
    # Area: 1e-3 deg square minus 6e-4 deg hole.
    assert outer.area == pytest.approx((111_000 * 1e-3) * (84_300 * 1e-3) * (1 - 0.36), rel=0.01)
    # A receiver in the courtyard sees the zenith but not a 30 deg source.
    c = outer.interiors[0].centroid
    rx = np.array([[c.x, c.y, 2.0 + 1.5]])
    src = rx + np.array(
        [[0, 0, 2e4], [2e4 * np.cos(np.radians(30)), 0, 2e4 * np.sin(np.radians(30))]]
    )
    np.testing.assert_array_equal(city.los(rx, src)[0], [True, False])


FEATURE = (
    '{{"type": "FeatureCollection", "features": [{{"type": "Feature", '
    '"properties": {{"height_roof": {h}}}, '
    '"geometry": {{"type": "Polygon", "coordinates": [[{ring}]]}}}}]}}'
)


@pytest.mark.parametrize(
    "content,problem",
    [
        (None, "does not exist"),
        ("{not json", "is not valid JSON"),
        ('{"type": "FeatureCollection", "features": []}', "has no features"),
        ('{"type": "Topology"}', "is not a GeoJSON FeatureCollection"),
        (
            FEATURE.format(h=0, ring="[0,0],[0.001,0],[0.001,0.001],[0,0]"),
            "has no buildings with a positive height",
        ),
        (
            FEATURE.format(h=50, ring="[0,0],[NaN,0],[0.001,0.001],[0,0]"),
            "has a non-finite coordinate",
        ),
    ],
)
def test_geojson_errors(tmp_path, content, problem):
    path = tmp_path / "bad.geojson"
    if content is not None:
        path.write_text(content)
    with pytest.raises(CityError, match=problem) as exc:
        City.from_geojson(path)
    assert_one_sentence(exc, "bad.geojson")


# ------------------------------------------------------------------ OSM


def test_osm_loader():
    city = City.from_osm(DATA / "small_city.osm")
    rep = city.load_report
    assert rep.loaded == 6
    assert rep.skipped == {
        "no height, building:levels or default height": 1,
        "outline replaced by building:part": 1,
    }
    assert rep.heights_from_levels == 1 and rep.defaulted_heights == 0
    areas = np.array([p.area for p in city.footprints_enu_m])
    holes = [len(p.interiors) for p in city.footprints_enu_m]
    # Relation (outer ring from two ways, one inner) comes first; 40 ft.
    assert holes == [1, 0, 0, 0, 0, 0]
    assert city.heights_m[0] == pytest.approx(40 * FOOT_M)
    assert areas[0] == pytest.approx(
        (4e-4 * 111_040) * (5e-4 * 84_290) - (2e-4 * 111_040) * (3e-4 * 84_290), rel=0.01
    )
    # Way "12 m", levels 4 x 3 m, the floating part 10 .. 20.5 m, and the two parts of G.
    np.testing.assert_allclose(city.heights_m, [12.192, 12.0, 12.0, 10.5, 50.0, 35 * FOOT_M - 3.0])
    np.testing.assert_allclose(city.base_m, [0, 0, 0, 10.0, 0, 3.0])
    # Floating part (10 .. 20.5 m): a segment passing under it is LOS, through it NLOS.
    c = city.footprints_enu_m[3].centroid
    rx = np.array([[c.x - 30, c.y, 1.5]])
    src = np.array([[c.x + 30, c.y, 4.0], [c.x + 30, c.y, 28.5], [c.x + 30, c.y, 60.0]])
    np.testing.assert_array_equal(city.los(rx, src)[0], [True, False, True])

    with_default = City.from_osm(
        DATA / "small_city.osm", default_height_m=9.0, metres_per_level=3.5
    )
    assert with_default.load_report.loaded == 7
    assert with_default.load_report.defaulted_heights == 1
    assert 14.0 in np.round(with_default.heights_m, 6)  # 4 levels x 3.5 m
    assert 9.0 in with_default.heights_m


@pytest.mark.parametrize(
    "value,expected",
    [
        ("12", 12.0),
        ("12 m", 12.0),
        ("12.5m", 12.5),
        ("12,5", 12.5),
        ("40 ft", 12.192),
        ("40'", 12.192),
        ("10'6\"", 3.2004),
        (7, 7.0),
        ("tall", None),
        ("", None),
        (None, None),
        ("12 m;13 m", None),
    ],
)
def test_parse_length(value, expected):
    got = parse_length_m(value)
    if expected is None:
        assert got is None
    else:
        assert got == pytest.approx(expected)
    assert parse_length_m("10", "ft") == pytest.approx(3.048)


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
]>
<{root}><node id="1" lat="0" lon="&lol3;"/></{root}>
"""


@pytest.mark.parametrize("loader,root", [("osm", "osm"), ("mitsuba", "scene")])
def test_xml_entity_expansion_is_rejected(tmp_path, loader, root):
    path = tmp_path / f"attack.{'osm' if loader == 'osm' else 'xml'}"
    path.write_text(BILLION_LAUGHS.format(root=root))
    with pytest.raises(CityError, match="forbidden XML") as exc:
        if loader == "osm":
            City.from_osm(path)
        else:
            City.from_mitsuba(path, ORIGIN)
    assert_one_sentence(exc, path.name)


@pytest.mark.parametrize(
    "content,problem",
    [
        (None, "does not exist"),
        ("<osm><node", "is not well-formed XML"),
        ("<html/>", "is not OSM XML"),
        ('<osm><node id="1" lat="0" lon="0"/></osm>', "has no buildings"),
        (
            '<osm><node id="1" lat="0" lon="0"/><node id="2" lat="0" lon="0.001"/>'
            '<node id="3" lat="0.001" lon="0"/><way id="9"><nd ref="1"/><nd ref="2"/>'
            '<nd ref="3"/><nd ref="1"/><tag k="building" v="yes"/>'
            '<tag k="height" v="-3"/></way></osm>',
            "has no buildings with a positive height",
        ),
    ],
)
def test_osm_errors(tmp_path, content, problem):
    path = tmp_path / "bad.osm"
    if content is not None:
        path.write_text(content)
    with pytest.raises(CityError, match=problem) as exc:
        City.from_osm(path)
    assert_one_sentence(exc, "bad.osm")


# ------------------------------------------------------------------ footprints / extrusion


def two_box_city() -> City:
    return City.from_footprints(
        [box(10, -20, 30, 20), shapely.affinity.rotate(box(-40, 0, -20, 15), 25)],
        [25.0, 60.0],
        ORIGIN,
        base_m=[0.0, 1.0],
        source="two boxes",
    )


def test_extrusion_counts_and_hole():
    p = Polygon(
        [(0, 0), (10, 0), (10, 10), (0, 10)],
        [[(2, 2), (4, 2), (4, 4), (2, 4)], [(6, 6), (8, 6), (8, 8), (6, 8)]],
    )
    v, f = extrude_prisms([p], [1.0], [5.0])
    assert len(v) == 2 * 12
    assert len(f) == 2 * 12 + (12 + 2 * 2 - 2)
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.vertices[:, 2].min() == 1.0 and mesh.vertices[:, 2].max() == 6.0
    roof = f[24:]
    tri = v[roof]
    d1, d2 = tri[:, 1, :2] - tri[:, 0, :2], tri[:, 2, :2] - tri[:, 0, :2]
    a = 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    assert np.all(a > 0) and a.sum() == pytest.approx(p.area)


@pytest.mark.parametrize(
    "polys,heights,problem",
    [
        ([], [], "has no buildings"),
        ([box(0, 0, 1, 1)], [0.0], "zero or negative height"),
        ([box(0, 0, 1, 1)], [-5.0], "zero or negative height"),
        ([box(0, 0, 1, 1)], [np.nan], "non-finite building height"),
        ([Polygon([(0, 0), (np.inf, 0), (1, 1)])], [3.0], "non-finite coordinates"),
        ([box(0, 0, 1, 1)], [1.0, 2.0], "1 footprints but 2 heights"),
        ([Polygon([(0, 0), (1, 0), (2, 0), (0, 0)])], [3.0], "no footprint with a positive area"),
    ],
)
def test_from_footprints_errors(polys, heights, problem):
    with pytest.raises(CityError, match=problem) as exc:
        City.from_footprints(polys, heights, ORIGIN, source="my footprints")
    assert_one_sentence(exc, "my footprints")


def test_invalid_footprint_is_repaired():
    bowtie = Polygon([(0, 0), (10, 10), (10, 0), (0, 10)])
    city = City.from_footprints([bowtie], [10.0], ORIGIN)
    assert len(city.footprints_enu_m) == 2
    assert sum(p.area for p in city.footprints_enu_m) == pytest.approx(50.0)


def test_city_is_immutable():
    city = two_box_city()
    with pytest.raises(AttributeError):
        city.source = "x"
    with pytest.raises(ValueError):
        city.vertices_enu_m[0, 0] = 1.0
    assert city.footprint_union.area == pytest.approx(800 + 300)


# ------------------------------------------------------------------ meshes


def rays_for(city: City, n: int = 3000, seed: int = 0):
    rng = np.random.default_rng(seed)
    rx = []
    while len(rx) < n:
        xy = rng.uniform(-80, 80, 2)
        if city.footprint_union.distance(shapely.Point(xy)) > 0.5:
            rx.append([*xy, 1.5])
    rx = np.array(rx)
    az, el = rng.uniform(0, 2 * np.pi, n), rng.uniform(0.05, 1.5, n)
    rng_m = rng.choice([50.0, 2e4, 2.02e7], n)
    src = rx + rng_m[:, None] * np.column_stack(
        [np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)]
    )
    return rx, src


@pytest.mark.parametrize("ext", ["ply", "obj", "stl", "glb"])
def test_mesh_round_trip(tmp_path, ext):
    ref = two_box_city()
    path = tmp_path / f"city.{ext}"
    ref.to_trimesh().export(path)
    city = City.from_mesh(path, ORIGIN)
    assert not city.prismatic
    assert len(city.faces) == len(ref.faces)
    np.testing.assert_allclose(city.bounds_enu_m, ref.bounds_enu_m, atol=1e-5)
    rx, src = rays_for(ref)
    los_ref = ref.los_pairs(rx, src)
    assert 0.2 < los_ref.mean() < 0.95
    np.testing.assert_array_equal(city.los_pairs(rx, src), los_ref)
    # Footprints derived from the mesh's shadow.
    assert len(city.footprints_enu_m) == 2
    assert city.footprint_union.area == pytest.approx(ref.footprint_union.area, rel=1e-6)
    np.testing.assert_allclose(np.sort(city.heights_m), [25.0, 60.0], atol=1e-6)


def test_mesh_y_up(tmp_path):
    ref = two_box_city()
    m = ref.to_trimesh()
    v = m.vertices
    m_y = trimesh.Trimesh(np.column_stack([v[:, 0], v[:, 2], -v[:, 1]]), m.faces, process=False)
    path = tmp_path / "yup.glb"
    m_y.export(path)
    city = City.from_mesh(path, ORIGIN, up="y")
    np.testing.assert_allclose(city.bounds_enu_m, ref.bounds_enu_m, atol=1e-5)
    with pytest.raises(CityError, match="up must be"):
        City.from_mesh(path, ORIGIN, up="x")


@pytest.mark.parametrize(
    "content,problem",
    [(None, "does not exist"), ("garbage", "could not be read as a mesh")],
)
def test_mesh_errors(tmp_path, content, problem):
    path = tmp_path / "bad.ply"
    if content is not None:
        path.write_text(content)
    with pytest.raises(CityError, match=problem) as exc:
        City.from_mesh(path, ORIGIN)
    assert_one_sentence(exc, "bad.ply")


def test_mesh_without_triangles(tmp_path):
    path = tmp_path / "empty.obj"
    path.write_text("# nothing\n")
    with pytest.raises(CityError, match="has no triangles") as exc:
        City.from_mesh(path, ORIGIN)
    assert_one_sentence(exc, "empty.obj")


MITSUBA = """<scene version="2.1.0">
  <default name="gx" value="0"/>
  <bsdf type="diffuse" id="mat-concrete"/>
  <shape type="ply" id="mesh-a">
    <string name="filename" value="meshes/a.ply"/>
    <ref id="mat-concrete" name="bsdf"/>
  </shape>
  <shape type="ply" id="mesh-b">
    <string name="filename" value="meshes/b.ply"/>
    <transform name="to_world">
      <rotate z="1" angle="90"/>
      <translate x="-50" y="$gx" z="0"/>
    </transform>
  </shape>
  <shape type="rectangle" id="Ground">
    <transform name="to_world"><scale value="200"/></transform>
  </shape>
  <shape type="sphere" id="lamp"/>
</scene>
"""


def test_mitsuba_scene(tmp_path):
    (tmp_path / "meshes").mkdir()
    # a: box 20 x 40 x 25 at x 10..30; b: box 10 (x) x 30 (y) x 60 centred at the origin,
    # rotated by 90 deg about z (-> 30 x 10) and moved 50 m west.
    a = City.from_footprints([box(10, -20, 30, 20)], [25.0], ORIGIN).to_trimesh()
    b = City.from_footprints([box(-5, -15, 5, 15)], [60.0], ORIGIN).to_trimesh()
    a.export(tmp_path / "meshes" / "a.ply")
    b.export(tmp_path / "meshes" / "b.ply")
    xml = tmp_path / "scene.xml"
    xml.write_text(MITSUBA)
    city = City.from_mitsuba(xml, ORIGIN)
    assert city.n_buildings == 3
    assert city.load_report.skipped == {"unsupported shape type 'sphere'": 1}
    ref = City.from_footprints([box(10, -20, 30, 20), box(-65, -5, -35, 5)], [25.0, 60.0], ORIGIN)
    # The ground rectangle (z = 0, 400 m square) is an occluder but not a footprint.
    assert len(city.footprints_enu_m) == 2
    assert city.footprint_union.area == pytest.approx(ref.footprint_union.area, rel=1e-6)
    np.testing.assert_allclose(city.bounds_enu_m, [[-200, -200, 0], [200, 200, 60]], atol=1e-6)
    rx, src = rays_for(ref)
    np.testing.assert_array_equal(city.los_pairs(rx, src), ref.los_pairs(rx, src))
    # Rays going down hit the ground.
    assert not city.los_pairs([[0.0, -50.0, 1.5]], [[0.0, -60.0, -5.0]]).any()


def test_mitsuba_errors(tmp_path):
    xml = tmp_path / "scene.xml"
    xml.write_text(
        '<scene><shape type="ply"><string name="filename" value="nope.ply"/></shape></scene>'
    )
    with pytest.raises(CityError, match="does not exist") as exc:
        City.from_mitsuba(xml, ORIGIN)
    assert "nope.ply" in str(exc.value) and "scene.xml" in str(exc.value)
    xml.write_text('<scene><shape type="sphere"/></scene>')
    with pytest.raises(CityError, match="has no mesh shapes"):
        City.from_mitsuba(xml, ORIGIN)
    xml.write_text("<osm/>")
    with pytest.raises(CityError, match="is not a Mitsuba scene"):
        City.from_mitsuba(xml, ORIGIN)
