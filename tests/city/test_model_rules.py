"""The City record and the extrusion by hand: refusals, frozen arrays, parts, wall and roof
areas against shapely's lengths and areas, the terrain frame, and footprint cleaning."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely import Polygon, box

from hapsplan.city import City, CityError, LoadReport
from hapsplan.city.extrude import clean_polygons, extrude_prisms
from hapsplan.city.terrain import TerrainMesh

ORIGIN = np.array([40.7, -74.0, 0.0])


def _city(**over) -> City:
    args = dict(
        origin_lla=ORIGIN,
        vertices_enu_m=[[0, 0, 0], [1, 0, 0], [0, 1, 0]],
        faces=[[0, 1, 2]],
        footprints_enu_m=[box(0, 0, 1, 1)],
        base_m=[0],
        heights_m=[3],
        source="hand city",
        load_report=LoadReport(loaded=1),
    )
    return City(**(args | over))


def test_the_record_freezes_and_types_its_arrays():
    city = _city()
    assert city.vertices_enu_m.dtype == np.float64 and city.faces.dtype == np.int64
    assert city.base_m.dtype == np.float64 and city.heights_m.dtype == np.float64
    np.testing.assert_array_equal(city.ground_face, [False])
    assert city.ground_face.dtype == bool and not city.has_ground
    for arr in (city.origin_lla, city.vertices_enu_m, city.faces, city.base_m, city.heights_m,
                city.ground_face):  # fmt: skip
        assert not arr.flags.writeable
    assert isinstance(city.footprints_enu_m, tuple) and city.n_buildings == 1
    np.testing.assert_array_equal(city.bounds_enu_m, [[0, 0, 0], [1, 1, 0]])
    empty = _city(vertices_enu_m=np.zeros((0, 3)), faces=np.zeros((0, 3)), footprints_enu_m=[],
                  base_m=[], heights_m=[])  # fmt: skip
    np.testing.assert_array_equal(empty.bounds_enu_m, np.zeros((2, 3)))
    assert _city(ground_face=[True]).has_ground


@pytest.mark.parametrize(
    "over,message",
    [
        ({"ground_face": [True, False]}, "hand city: ground_face needs one flag per triangle"),
        ({"base_m": [0, 1]}, "hand city: base_m and heights_m need one value per footprint"),
        ({"heights_m": []}, "hand city: base_m and heights_m need one value per footprint"),
        ({"faces": [[0, 1, 3]]}, "hand city: faces index vertices that do not exist"),
        ({"faces": [[0, -1, 2]]}, "hand city: faces index vertices that do not exist"),
    ],
)
def test_inconsistent_records_are_one_exact_sentence(over, message):
    with pytest.raises(CityError) as exc:
        _city(**over)
    assert str(exc.value) == message


def test_parts_of_a_multipolygon_share_its_height_and_the_report_counts_inputs():
    two = shapely.MultiPolygon([box(0, 0, 10, 10), box(20, 0, 30, 5)])
    city = City.from_footprints([two, box(50, 0, 60, 10)], [10.0, 20.0], ORIGIN, base_m=[1, 2])
    np.testing.assert_array_equal(city.heights_m, [10.0, 10.0, 20.0])
    np.testing.assert_array_equal(city.base_m, [1.0, 1.0, 2.0])
    assert city.load_report == LoadReport(loaded=2) and city.source == "footprints"
    assert city.prismatic and city.n_buildings == 2
    np.testing.assert_array_equal(City.from_footprints([box(0, 0, 1, 1)], [4], ORIGIN).base_m, [0])
    rep = LoadReport(loaded=7, notes=("x",))
    assert City.from_footprints([box(0, 0, 1, 1)], [4], ORIGIN, load_report=rep).load_report is rep


@pytest.mark.parametrize(
    "polys,heights,base,message",
    [
        ([box(0, 0, 1, 1)], [1.0], [0.0, 1.0], "s has 1 footprints but 1 heights and 2 bases"),
        ([box(0, 0, 1, 1), box(2, 0, 3, 1)], [1.0], None,
         "s has 2 footprints but 1 heights and 2 bases"),
        (["not a polygon"], [1.0], None, "s has a footprint that is not a shapely geometry"),
        ([box(0, 0, 1, 1)], [1.0], [np.inf], "s has a non-finite building height or base"),
        ([box(0, 0, 1, 1)], [np.inf], None, "s has a non-finite building height or base"),
    ],
)  # fmt: skip
def test_from_footprints_sentences(polys, heights, base, message):
    with pytest.raises(CityError) as exc:
        City.from_footprints(polys, heights, ORIGIN, base_m=base, source="s")
    assert str(exc.value) == message


def test_from_footprints_names_its_source_when_the_origin_is_impossible():
    with pytest.raises(CityError) as exc:
        City.from_footprints([box(0, 0, 1, 1)], [1.0], [91.0, 0.0, 0.0], source="blocks.geojson")
    assert str(exc.value) == "blocks.geojson: origin_lla must be finite (lat_deg, lon_deg, h_m)"


def test_walls_and_roofs_have_the_areas_of_the_footprints():
    """Wall area = ring length x height, roof area = footprint area, per prism (shapely)."""
    courtyard = Polygon(
        [(0, 0), (30, 0), (30, 20), (0, 20)], [[(5, 5), (5, 15), (12, 15), (12, 5)]]
    )
    ell = Polygon([(40, 0), (60, 0), (60, 8), (48, 8), (48, 25), (40, 25)])
    polys, _ = clean_polygons([courtyard, ell])
    v, f = extrude_prisms(polys, [2.0, -1.0], [10.0, 4.0])
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(n, axis=1)
    walls = np.abs(n[:, 2]) < 1e-9
    x = tri[:, :, 0].mean(axis=1)
    for poly, h, base, side in ((polys[0], 10.0, 2.0, x < 35), (polys[1], 4.0, -1.0, x > 35)):
        assert area[walls & side].sum() == pytest.approx(poly.length * h, rel=1e-12)
        assert area[~walls & side].sum() == pytest.approx(poly.area, rel=1e-12)
        assert np.all(n[~walls & side, 2] > 0)  # roofs face up
        z = tri[side].reshape(-1, 3)[:, 2]
        assert set(np.round(z, 12)) == {base, base + h}
    assert len(v) == 2 * (4 + 4 + 6)
    assert extrude_prisms([], [], [])[0].shape == (0, 3)
    assert extrude_prisms([], [], [])[1].dtype == np.int64


def test_cleaning_orients_dedups_drops_slivers_and_keeps_the_input_index():
    cw = Polygon([(0, 0), (0, 10), (10, 10), (10, 0)])  # clockwise
    dup = Polygon([(20, 0), (30, 0), (30, 0.00005), (30, 10), (20, 10)])  # a vertex 5e-5 m on
    sliver = box(40, 0, 40.0009, 1)  # 9e-4 m^2
    kept = box(50, 0, 50.0011, 1)  # 1.1e-3 m^2
    bowtie = Polygon([(60, 0), (70, 10), (70, 0), (60, 10)])  # invalid: two triangles
    polys, index = clean_polygons([cw, dup, sliver, kept, bowtie])
    assert index == [0, 1, 3, 4, 4]
    assert all(p.exterior.is_ccw for p in polys)
    assert len(polys[1].exterior.coords) == 5  # the near-duplicate vertex merged
    assert sorted(round(p.area, 9) for p in polys[3:]) == [25.0, 25.0]
    assert clean_polygons([]) == ([], [])
    holed = Polygon([(0, 0), (10, 0), (10, 10), (0, 10)], [[(2, 2), (4, 2), (4, 4), (2, 4)]])
    (p,), _ = clean_polygons([holed])
    assert p.exterior.is_ccw and not p.interiors[0].is_ccw


def test_a_city_on_terrain_in_another_frame_is_refused_and_a_mesh_city_keeps_its_mesh():
    v = np.array([[-50, -50, 1], [50, -50, 1], [50, 50, 1], [-50, 50, 1]], dtype=float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    flat = City.from_footprints([box(0, 0, 10, 10)], [5.0], ORIGIN, source="blocks")
    other = TerrainMesh(v, f, ORIGIN + [3e-9, 0, 0], "dem:x")  # 1e-9 deg is the limit
    with pytest.raises(CityError) as exc:
        flat.on_terrain(other)
    assert str(exc.value) == "dem:x is not in the frame of blocks"
    same = TerrainMesh(v, f, ORIGIN + [5e-10, 0, 0], "dem:y")
    city = flat.on_terrain(same)
    np.testing.assert_array_equal(city.base_m, [1.0])
    np.testing.assert_array_equal(city.heights_m, [5.0])
    assert city.source == "blocks standing on dem:y"
    assert city.load_report.notes == ("standing on dem:y",)
    np.testing.assert_array_equal(city.ground_face, [False] * (len(city.faces) - 2) + [True] * 2)
    mesh = City(ORIGIN, [[0, 0, 0], [1, 0, 5], [0, 1, 5]], [[0, 1, 2]], (), [], [], "m",
                LoadReport(loaded=1), prismatic=False)  # fmt: skip
    on = mesh.on_terrain(same)
    np.testing.assert_array_equal(on.vertices_enu_m[:3], mesh.vertices_enu_m)
    np.testing.assert_array_equal(on.faces, [[0, 1, 2], [3, 4, 5], [3, 5, 6]])
    np.testing.assert_array_equal(on.ground_face, [False, True, True])
    assert not on.prismatic
