"""City: the shipped Wall Street model, extrusion of footprints, immutability."""

from __future__ import annotations

import time

import numpy as np
import pytest
import shapely
import trimesh
from shapely import Polygon, box

from hapsplan.city import City, CityError, extrude_prisms
from hapsplan.constants import FOOT_M
from hapsplan.geodesy import enu_to_lla

ORIGIN = np.array([40.7066, -74.0098, 0.0])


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
def test_from_footprints_errors(polys, heights, problem, one_sentence):
    with pytest.raises(CityError, match=problem) as exc:
        City.from_footprints(polys, heights, ORIGIN, source="my footprints")
    one_sentence(exc, "my footprints")


def test_invalid_footprint_is_repaired():
    bowtie = Polygon([(0, 0), (10, 10), (10, 0), (0, 10)])
    city = City.from_footprints([bowtie], [10.0], ORIGIN)
    assert len(city.footprints_enu_m) == 2
    assert sum(p.area for p in city.footprints_enu_m) == pytest.approx(50.0)


def test_city_is_immutable(two_boxes):
    city = two_boxes
    with pytest.raises(AttributeError):
        city.source = "x"
    with pytest.raises(ValueError):
        city.vertices_enu_m[0, 0] = 1.0
    assert city.footprint_union.area == pytest.approx(800 + 300)
