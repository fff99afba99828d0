"""CityJSON rule by rule: the transform, CRS names, LoD choice, parents, nesting, sentences.

Each document is written here around one unit box; expected vertex positions come from
pyproj (the file's CRS to WGS-84, then the topocentric frame) and expected areas and
normals from the box drawn by hand.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyproj
import pytest

from hapsplan.city import CityError, load_cityjson
from hapsplan.city.cityjson import parse_reference_system

X0, Y0 = 500_000.0, 5_700_000.0  # UTM 31N [m], near 51.4 N 3 E
UTM = "EPSG:32631"


def _box(x0, y0, x1, y1, z0, z1):
    v = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
         (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]  # fmt: skip
    faces = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    return v, faces


class Doc:
    """A CityJSON document built object by object on one shared vertex list."""

    def __init__(self, scale=(0.01, 0.01, 0.01), translate=(X0, Y0, 0.0)):
        self.verts: list[tuple[float, float, float]] = []
        self.objects: dict[str, dict] = {}
        self.scale, self.translate = np.asarray(scale), np.asarray(translate)

    def box(self, *args) -> list[list[int]]:
        v, faces = _box(*args)
        base = len(self.verts)
        self.verts.extend(v)
        return [[i + base for i in f] for f in faces]

    def add(self, oid: str, kind: str, geometry: list, **extra) -> None:
        self.objects[oid] = {"type": kind, "geometry": geometry, **extra}

    def write(self, path: Path, ref="https://www.opengis.net/def/crs/EPSG/0/32631", **over):
        ints = np.round((np.asarray(self.verts) - self.translate) / self.scale).astype(int)
        doc = {
            "type": "CityJSON",
            "version": "1.1",
            "transform": {"scale": self.scale.tolist(), "translate": self.translate.tolist()},
            "metadata": {"referenceSystem": ref},
            "CityObjects": self.objects,
            "vertices": ints.tolist(),
        }
        doc.update(over)
        path.write_text(json.dumps({k: v for k, v in doc.items() if v is not None}))
        return path


def solid(faces, lod="1"):
    return {"type": "Solid", "lod": lod, "boundaries": [[[f] for f in faces]]}


def _expected_enu(points_utm: np.ndarray, origin: np.ndarray) -> np.ndarray:
    lon, lat = pyproj.Transformer.from_crs(UTM, "EPSG:4326", always_xy=True).transform(
        points_utm[:, 0], points_utm[:, 1]
    )
    lat0, lon0, h0 = (float(x) for x in origin)
    tr = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84 "
        f"+lat_0={lat0} +lon_0={lon0} +h_0={h0}"
    )
    return np.column_stack(
        tr.transform(np.radians(lon), np.radians(lat), points_utm[:, 2], radians=True)
    )


@pytest.mark.parametrize(
    "scale,translate",
    [((0.01, 0.01, 0.01), (X0, Y0, 0.0)), ((0.5, 0.25, 0.125), (X0 - 3.0, Y0 + 7.0, -40.0))],
)
def test_every_vertex_is_the_file_integer_times_scale_plus_translate(tmp_path, scale, translate):
    doc = Doc(scale, translate)
    doc.add("A", "Building", [solid(doc.box(X0, Y0, X0 + 20, Y0 + 10, 0, 15))])
    path = doc.write(tmp_path / "t.city.json")
    origin = np.array([51.4, 3.0, 0.0])
    scene = load_cityjson(path, origin)
    ints = np.asarray(json.loads(path.read_text())["vertices"], float)
    expected = _expected_enu(ints * scale + translate, origin)
    # every mesh vertex is one of the file's vertices, mapped independently
    d = np.linalg.norm(scene.vertices_enu_m[:, None, :] - expected[None, :, :], axis=2)
    assert d.min(axis=1).max() < 1e-6
    assert len(scene.faces) == 12 and not scene.ground_face.any()
    assert scene.source == f"cityjson:{path} (1 buildings, 12 triangles)"


def test_the_default_origin_is_the_bounding_box_centre(tmp_path):
    doc = Doc()
    doc.add("A", "Building", [solid(doc.box(X0, Y0, X0 + 40, Y0 + 20, 0, 10))])
    scene = load_cityjson(doc.write(tmp_path / "o.json"))
    tr = pyproj.Transformer.from_crs(UTM, "EPSG:4326", always_xy=True)
    lon, lat = tr.transform([X0, X0 + 40, X0 + 40, X0], [Y0, Y0, Y0 + 20, Y0 + 20])
    np.testing.assert_allclose(
        scene.origin_lla,
        [0.5 * (min(lat) + max(lat)), 0.5 * (min(lon) + max(lon)), 0.0],
        rtol=0,
        atol=1e-10,
    )


@pytest.mark.parametrize(
    "text,code",
    [
        ("https://www.opengis.net/def/crs/EPSG/0/7415", 7415),
        ("http://www.opengis.net/def/crs/EPSG/0/28992", 28992),
        ("urn:ogc:def:crs:EPSG::7415", 7415),
        ("urn:ogc:def:crs:EPSG:28992", 28992),
        ("EPSG:32631", 32631),
        ("epsg:32631 ", 32631),
    ],
)
def test_reference_system_spellings(text, code):
    assert parse_reference_system(text, Path("f.json")).to_epsg() == code


@pytest.mark.parametrize("text", ["RD New", "EPSG:7415 extra", "EPSG", 7415, None])
def test_reference_systems_without_a_code_are_one_sentence(text):
    with pytest.raises(CityError) as exc:
        parse_reference_system(text, Path("f.json"))
    assert str(exc.value) == (
        f"city file f.json has a metadata.referenceSystem that names no EPSG code ({text!r})"
    )


def test_a_geocentric_crs_is_converted_in_full(tmp_path):
    origin = np.array([51.4, 3.0, 0.0])
    ecef_tr = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    corners = np.array([[3.0, 51.4, 10.0], [3.0001, 51.4, 10.0], [3.0, 51.4001, 30.0]])
    ecef = np.column_stack(ecef_tr.transform(*corners.T))
    g = Doc(scale=(0.001, 0.001, 0.001), translate=tuple(ecef[0]))
    g.verts = [tuple(p) for p in ecef]
    g.add("T", "TINRelief", [{"type": "MultiSurface", "lod": 1, "boundaries": [[[0, 1, 2]]]}])
    geo = load_cityjson(g.write(tmp_path / "g.json", ref="EPSG:4978"), origin)
    lat, lon, h = corners[:, 1], corners[:, 0], corners[:, 2]
    expected = _expected_enu_lla(lat, lon, h, origin)
    d = np.linalg.norm(geo.vertices_enu_m[:, None, :] - expected[None, :, :], axis=2)
    assert d.min(axis=1).max() < 1e-3  # the millimetre integers of the file
    assert geo.ground_face.all() and geo.load_report.loaded == 0


def _expected_enu_lla(lat, lon, h, origin):
    lat0, lon0, h0 = (float(x) for x in origin)
    tr = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84 "
        f"+lat_0={lat0} +lon_0={lon0} +h_0={h0}"
    )
    return np.column_stack(tr.transform(np.radians(lon), np.radians(lat), h, radians=True))


def test_the_highest_lod_below_3_is_read_and_parts_count_with_their_root(tmp_path):
    doc = Doc()
    low = doc.box(X0, Y0, X0 + 10, Y0 + 10, 0, 5)
    high = doc.box(X0, Y0, X0 + 10, Y0 + 10, 0, 8)
    lod3 = doc.box(X0, Y0, X0 + 10, Y0 + 10, 0, 20)
    doc.add("A", "Building", [solid(low, "1.3"), solid(high, "2.2"), solid(lod3, "3")],
            children=["A-1"])  # fmt: skip
    part = doc.box(X0 + 30, Y0, X0 + 40, Y0 + 10, 0, 12)
    doc.add("A-1", "BuildingPart", [solid(part, 2)], parents=["A"])
    sub = doc.box(X0 + 60, Y0, X0 + 70, Y0 + 10, 0, 6)
    doc.add("A-1-1", "BuildingInstallation", [solid(sub, 2)], parents=["A-1"])
    loop = doc.box(X0 + 90, Y0, X0 + 95, Y0 + 5, 0, 3)
    doc.add("L1", "Bridge", [solid(loop)], parents=["L2"])
    doc.add("L2", "BridgePart", [], parents=["L1"])
    orphan = doc.box(X0 + 120, Y0, X0 + 125, Y0 + 5, 0, 3)
    doc.add("O", "Tunnel", [solid(orphan)], parents=["missing"])
    scene = load_cityjson(doc.write(tmp_path / "l.json"))
    rep = scene.load_report
    # A (with A-1 and A-1-1), the loop L1/L2 counted once, O: three roots
    assert rep.loaded == 3 and rep.heights_from_tag == 3
    assert rep.skipped == {"no LoD1/LoD2 geometry": 1}  # L2 has no geometry
    z = scene.vertices_enu_m[:, 2]
    assert z.max() < 13.0  # the LoD3 solid is not read
    assert len(scene.faces) == 12 * 5  # A's LoD2.2, A-1, A-1-1, L1, O


def test_nesting_depths_types_and_notes(tmp_path):
    doc = Doc()
    a = doc.box(X0, Y0, X0 + 10, Y0 + 10, 0, 5)
    b = doc.box(X0 + 20, Y0, X0 + 30, Y0 + 10, 0, 5)
    c = doc.box(X0 + 40, Y0, X0 + 50, Y0 + 10, 0, 5)
    two = [[[[f] for f in a]], [[[f] for f in b]]]
    doc.add("M", "Building", [{"type": "MultiSolid", "lod": 1, "boundaries": two}])
    doc.add("C", "CityFurniture", [{"type": "CompositeSurface", "lod": 2,
                                    "boundaries": [[f] for f in c]}])  # fmt: skip
    doc.add("W", "WaterBody", [{"type": "MultiSurface", "lod": 1, "boundaries": [[c[0]]]}])
    doc.add("R", "Road", [{"type": "MultiSurface", "lod": 1, "boundaries": [[c[0]]]}])
    doc.add("T1", "PlantCover", [])
    doc.add("T2", "PlantCover", [])
    doc.add("X", "GenericCityObject", [])
    doc.add("P", "Building", [{"type": "MultiPoint", "lod": 1, "boundaries": [0, 1]}])
    doc.add("Z", "Building", [{"type": "MultiSurface", "lod": 0, "boundaries": [[a[0]]]}],
            children=["nothing"])  # fmt: skip
    scene = load_cityjson(doc.write(tmp_path / "n.json"))
    rep = scene.load_report
    assert rep.loaded == 2  # M and C; water and road are ground
    assert len(scene.faces) == 24 + 12 + 2 + 2
    np.testing.assert_array_equal(scene.ground_face, [False] * 36 + [True] * 4)
    assert rep.skipped == {"no LoD1/LoD2 geometry": 1}  # P's points
    assert rep.notes == ("1 GenericCityObject objects left out, 2 PlantCover objects left out",)


def test_surfaces_without_area_are_noted_and_their_objects_skipped(tmp_path):
    doc = Doc()
    a = doc.box(X0, Y0, X0 + 10, Y0 + 10, 0, 5)
    doc.verts += [(X0 + 20, Y0, 0), (X0 + 21, Y0, 0), (X0 + 22, Y0, 0)]  # collinear
    doc.add("A", "Building", [solid(a)])
    flat = [[[8, 9, 10]], [[8, 9]]]
    doc.add("F", "Building", [{"type": "MultiSurface", "lod": 1, "boundaries": flat}])
    scene = load_cityjson(doc.write(tmp_path / "z.json"))
    rep = scene.load_report
    assert rep.loaded == 1 and rep.skipped == {"no surface with an area": 1}
    assert rep.notes == ("2 surfaces without area were not triangulated",)
    only = Doc()
    only.verts = [(X0, Y0, 0), (X0 + 1, Y0, 0), (X0 + 2, Y0, 0)]
    only.add("F", "Building", [{"type": "MultiSurface", "lod": 1, "boundaries": [[[0, 1, 2]]]}])
    path = only.write(tmp_path / "flat.json")
    with pytest.raises(CityError) as exc:
        load_cityjson(path)
    assert str(exc.value) == f"city file {path} has no surface with an area"


def test_a_surface_with_a_hole_and_a_non_convex_outline_by_area(tmp_path):
    doc = Doc()
    # an L-shaped roof at 10 m (area 300 m^2) with a 2 x 3 m hole, as one surface
    ring = [(0, 0), (20, 0), (20, 10), (10, 10), (10, 20), (0, 20)]
    hole = [(2, 2), (2, 5), (4, 5), (4, 2)]
    base = len(doc.verts)
    doc.verts += [(X0 + x, Y0 + y, 10.0) for x, y in ring + hole]
    surface = [list(range(base, base + 6)), list(range(base + 6, base + 10))]
    doc.add("R", "Building", [{"type": "MultiSurface", "lod": 2, "boundaries": [surface]}])
    scene = load_cityjson(doc.write(tmp_path / "h.json"))
    tri = scene.vertices_enu_m[scene.faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    # UTM's scale factor near the central meridian is 0.9996: areas shrink by its square
    k = pyproj.Proj(UTM).get_factors(3.0, 51.4).areal_scale
    assert 0.5 * np.linalg.norm(n, axis=1).sum() == pytest.approx((300.0 - 6.0) / k, rel=1e-5)
    assert np.all(n[:, 2] > 0)  # wound like the outer ring: counter-clockwise, up
    assert len(scene.faces) == 6 + 4 + 2 * 1 - 2


@pytest.mark.parametrize(
    "over,tail",
    [
        ({"vertices": [[0, 0]]}, "has vertices that are not integer triples"),
        ({"vertices": [[0, 0, "a"]]}, "has vertices that are not integer triples"),
        ({"vertices": []}, "has no vertices or non-finite ones"),
        ({"transform": {"scale": [1, 1], "translate": [0, 0, 0]}},
         "has no valid transform (scale and translate, 3 numbers each)"),
        ({"transform": {"scale": [1, 1, 1]}},
         "has no valid transform (scale and translate, 3 numbers each)"),
        ({"transform": {"scale": [1, 1, float("nan")], "translate": [0, 0, 0]}},
         "has no vertices or non-finite ones"),
        ({"CityObjects": []}, "has no CityObjects"),
        ({"CityObjects": {"t": {"type": "SolitaryVegetationObject"}}},
         "has no LoD1 or LoD2 surface to triangulate"),
        ({"CityObjects": {"A": {"type": "Building", "geometry": [
            {"type": "MultiSurface", "lod": 1, "boundaries": [[[0, 1, 99]]]}]}}},
         "has a surface that indexes a vertex that does not exist"),
        ({"CityObjects": {"A": {"type": "Building", "geometry": [
            {"type": "MultiSurface", "lod": 1, "boundaries": [[[0, 1, -1]]]}]}}},
         "has a surface that indexes a vertex that does not exist"),
        ({"CityObjects": {"A": {"type": "Building", "geometry": [
            {"type": "MultiSurface", "lod": 1, "boundaries": [[[0, 1, 8]]]}]}}},
         "has a surface that indexes a vertex that does not exist"),  # one past the last
        ({"metadata": {}}, "names no metadata.referenceSystem (give its crs)"),
    ],
)  # fmt: skip
def test_refusals_are_exact_sentences(tmp_path, over, tail):
    doc = Doc()
    doc.add("A", "Building", [solid(doc.box(X0, Y0, X0 + 10, Y0 + 10, 0, 5))])
    path = doc.write(tmp_path / "bad.json", **over)
    with pytest.raises(CityError) as exc:
        load_cityjson(path)
    assert str(exc.value) == f"city file {path} {tail}"


def test_crs_and_area_refusals(tmp_path):
    doc = Doc()
    doc.add("A", "Building", [solid(doc.box(X0, Y0, X0 + 10, Y0 + 10, 0, 5))])
    path = doc.write(tmp_path / "c.json", metadata=None)
    with pytest.raises(CityError) as exc:
        load_cityjson(path, crs="not a crs")
    assert str(exc.value) == f"city file {path}: crs 'not a crs' is not a known CRS"
    assert load_cityjson(path, crs=UTM).load_report.loaded == 1
    far = Doc(scale=(1.0, 1.0, 1.0), translate=(1e12, 1e12, 0.0))
    far.add("A", "Building", [solid(far.box(1e12, 1e12, 1e12 + 10, 1e12 + 10, 0, 5))])
    path = far.write(tmp_path / "far.json")
    with pytest.raises(CityError) as exc:
        load_cityjson(path)
    assert str(exc.value) == (
        f"city file {path} has coordinates that WGS 84 / UTM zone 31N cannot map to WGS-84"
    )
    path.write_text('{"type": "CityJSON", "CityObjects": {"a": 1}, "transform": ')
    with pytest.raises(CityError) as exc:
        load_cityjson(path)
    assert str(exc.value).startswith(f"city file {path} is not valid JSON (")


def test_lod_values_junk_surfaces_and_parents_outside_the_file(tmp_path):
    doc = Doc()
    a = doc.box(X0, Y0, X0 + 10, Y0 + 10, 0, 5)
    b = doc.box(X0 + 20, Y0, X0 + 30, Y0 + 10, 0, 5)
    c = doc.box(X0 + 40, Y0, X0 + 50, Y0 + 10, 0, 5)
    doc.add("nolod", "Building", [{"type": "Solid", "boundaries": [[[f] for f in a]]}])
    doc.add("badlod", "Building", [{"type": "Solid", "lod": "x", "boundaries": [[[f] for f in a]]}])
    junk = [5, [], [[c[0][0], c[0][1], c[0][2]]], "x"]
    doc.add("J", "Building", [{"type": "MultiSurface", "lod": 1, "boundaries": junk}])
    doc.add("K1", "BuildingPart", [solid(b)], parents=["gone"])
    doc.add("K2", "BuildingPart", [solid(b)], parents=["gone"])
    doc.add("P", "Building", [solid(b)], parents=["L1"])
    doc.add("L1", "Building", [solid(b)], parents=["L2"])
    doc.add("L2", "Building", [solid(b)], parents=["L1"])
    scene = load_cityjson(doc.write(tmp_path / "j.json"))
    rep = scene.load_report
    assert rep.skipped == {"no LoD1/LoD2 geometry": 2}  # no lod, and a lod that is no number
    # roots: J; K1 and K2 each their own (their parent is not in the file); P and L1 end at
    # L2, where the walk meets L1 again, and L2 at L1: five
    assert rep.loaded == 5
    assert len(scene.faces) == 1 + 12 * 5


def test_the_content_sniff_reads_the_first_4_kib_only(tmp_path):
    from hapsplan.city import is_cityjson

    assert not is_cityjson(tmp_path / "none.json")
    tag = '"type": "CityJSON"'
    for pad, found in ((4096 - len(tag) - 1, True), (4096 - len(tag), False)):
        path = tmp_path / f"p{pad}.json"
        path.write_text("{" + " " * pad + tag + "}")
        assert path.read_bytes().find(tag.encode()) + len(tag) == 4096 + (not found)
        assert is_cityjson(path) is found
    # a two-byte character cut by the 4 KiB boundary, and bytes that are no UTF-8 at all
    cut = tmp_path / "cut.json"
    cut.write_bytes(("{" + tag + ', "x": "' + " " * (4096 - 30 - len(tag)) + "é" * 20).encode())
    assert is_cityjson(cut)
    latin = tmp_path / "latin.json"
    latin.write_bytes(b'{"name": "Caf\xe9", ' + tag.encode() + b"}")
    assert is_cityjson(latin)


def test_a_city_object_that_is_no_object_is_ignored_like_an_unknown_type(tmp_path):
    """A CityObjects entry that is a list or a number (not a JSON object) is set aside with
    the objects of no known type; the buildings beside it load."""
    doc = Doc()
    doc.add("A", "Building", [solid(doc.box(X0, Y0, X0 + 10, Y0 + 10, 0, 5))])
    doc.objects["junk"] = [1, 2, 3]
    doc.objects["n"] = 7
    scene = load_cityjson(doc.write(tmp_path / "junk.json"))
    assert scene.load_report.loaded == 1 and len(scene.faces) == 12
    assert scene.vertices_enu_m[:, 2].max() == pytest.approx(5.0, abs=1e-4)  # curvature


def test_a_geometry_without_a_lod_is_none_of_lod1_or_lod2(tmp_path):
    """A geometry that names no ``lod`` (CityJSON requires one) is not read: its object is
    skipped with the others that have no LoD1 or LoD2 geometry."""
    doc = Doc()
    doc.add("A", "Building", [solid(doc.box(X0, Y0, X0 + 10, Y0 + 10, 0, 5))])
    bare = solid(doc.box(X0 + 30, Y0, X0 + 40, Y0 + 10, 0, 8))
    del bare["lod"]
    doc.add("B", "Building", [bare])
    rep = load_cityjson(doc.write(tmp_path / "nolod.json")).load_report
    assert rep.loaded == 1 and rep.skipped == {"no LoD1/LoD2 geometry": 1}
