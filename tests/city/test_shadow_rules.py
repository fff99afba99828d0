"""Footprints of a general mesh by hand: the shadow of the building triangles, the ground
band, the triangle limit, and each footprint's lowest point and vertical extent."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hapsplan.city.shadow import mesh_footprints


def _box(x0, y0, x1, y1, z0, z1):
    m = trimesh.creation.box(bounds=[[x0, y0, z0], [x1, y1, z1]])
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def _merge(*parts):
    vs, fs, n = [], [], 0
    for v, f in parts:
        vs.append(v)
        fs.append(f + n)
        n += len(v)
    return np.vstack(vs), np.vstack(fs)


def _ground(half=100.0, z=0.0):
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def test_boxes_on_the_ground_give_their_outlines_bases_and_heights():
    v, f = _merge(_ground(), _box(0, 0, 10, 20, 2, 12), _box(30, 0, 40, 5, 0, 30))
    notes: list[str] = []
    fps, base, height = mesh_footprints(v, f, np.zeros(len(f), bool), notes)
    assert notes == [] and len(fps) == 2
    order = np.argsort([p.centroid.x for p in fps])
    assert [round(fps[k].area, 9) for k in order] == [200.0, 50.0]
    np.testing.assert_allclose(base[order], [2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(height[order], [10.0, 30.0], atol=1e-12)


def test_the_ground_band_is_one_metre_above_the_lowest_vertex():
    # flat plates at 0.9 m (ground) and 1.1 m (a building roof) over a ground at 0
    low = np.array([[0, 0, 0.9], [5, 0, 0.9], [5, 5, 0.9]])
    high = np.array([[10, 0, 1.1], [15, 0, 1.1], [15, 5, 1.1]])
    v, f = _merge(_ground(), (low, np.array([[0, 1, 2]])), (high, np.array([[0, 1, 2]])))
    fps, base, height = mesh_footprints(v, f, np.zeros(len(f), bool), [])
    assert len(fps) == 1 and fps[0].area == pytest.approx(12.5)
    assert base[0] == pytest.approx(1.1) and height[0] == 0.0
    # a plate tilted 15 degrees near the ground is a building, one tilted 5 degrees is ground
    t15 = np.array([[20, 0, 0], [25, 0, 5 * np.tan(np.radians(15))], [20, 5, 0]])
    t5 = np.array([[30, 0, 0], [35, 0, 5 * np.tan(np.radians(5))], [30, 5, 0]])
    v, f = _merge(_ground(), (t15, np.array([[0, 1, 2]])), (t5, np.array([[0, 1, 2]])))
    fps, _, height = mesh_footprints(v, f, np.zeros(len(f), bool), [])
    assert len(fps) == 1 and fps[0].centroid.x < 25
    assert height[0] == pytest.approx(5 * np.tan(np.radians(15)))
    # a named ground shape stays out whatever its height
    v, f = _merge(_ground(), _box(0, 0, 10, 10, 0, 10))
    named = np.r_[[False, False], np.ones(len(f) - 2, bool)]
    notes: list[str] = []
    assert mesh_footprints(v, f, named, notes)[0] == ()
    assert notes == ["no footprints derived: the mesh has no non-ground triangles"]


def test_walls_alone_and_slivers_give_no_footprints_and_say_why():
    wall = np.array([[0, 0, 0], [10, 0, 0], [10, 0, 10], [0, 0, 10]], float)
    v, f = _merge(_ground(z=-5.0), (wall, np.array([[0, 1, 2], [0, 2, 3]])))
    notes: list[str] = []
    fps, base, height = mesh_footprints(v, f, np.zeros(len(f), bool), notes)
    assert fps == () and base.shape == (0,) and height.shape == (0,)
    assert notes == ["no footprints derived: the mesh has no non-ground triangles"]
    sliver = np.array([[0, 0, 5], [1, 0, 5], [0, 0.0015, 6]])  # 7.5e-4 m^2 of shadow
    v, f = _merge(_ground(), (sliver, np.array([[0, 1, 2]])))
    notes = []
    assert mesh_footprints(v, f, np.zeros(len(f), bool), notes)[0] == ()
    assert notes == ["no footprints derived: the building shadow has no area"]


def test_the_triangle_limit():
    n = 100_000
    k = np.arange(n, dtype=float)
    v = np.column_stack([np.repeat(k, 3), np.tile([0.0, 1.0, 0.0], n),
                         np.zeros(3 * n)]).reshape(-1, 3)  # fmt: skip
    v[1::3, 0] += 0.5
    f = np.arange(3 * n).reshape(-1, 3)
    notes: list[str] = []
    mesh_footprints(v, f, np.zeros(n, bool), notes)  # flat and low: all ground
    assert notes == ["no footprints derived: the mesh has no non-ground triangles"]
    v2 = np.vstack([v, [[0, 0, 0], [1, 0, 0], [0, 1, 0]]])
    f2 = np.vstack([f, [[3 * n, 3 * n + 1, 3 * n + 2]]])
    notes = []
    assert mesh_footprints(v2, f2, np.zeros(n + 1, bool), notes)[0] == ()
    assert notes == ["no footprints derived: 100001 triangles exceed 100000"]


@pytest.mark.parametrize("slope_deg,footprints", [(9.5, 0), (10.5, 1)])
def test_a_low_plate_either_side_of_the_10_degree_limit(slope_deg, footprints):
    s = 5 * np.tan(np.radians(slope_deg))
    plate = np.array([[0, 0, 0], [5, 0, s], [0, 5, 0]], float)
    v, f = _merge(_ground(), (plate, np.array([[0, 1, 2]])))
    assert len(mesh_footprints(v, f, np.zeros(len(f), bool), [])[0]) == footprints


def test_a_tower_in_the_notch_of_an_l_shaped_building_is_not_part_of_its_height():
    """Each footprint's base and height come from the triangles over the footprint itself,
    not from those within its bounding box: a 60 m tower standing in the notch of a 10 m
    L-shaped block (inside the block's bounding box, apart from it) leaves the block 10 m."""
    block = _merge(_box(0, 0, 30, 10, 0, 10), _box(0, 10, 10, 30, 0, 10))
    tower = _box(18, 18, 26, 26, 0, 60)
    v, f = _merge(_ground(), block, tower)
    fps, base, height = mesh_footprints(v, f, np.zeros(len(f), bool), [])
    assert len(fps) == 2
    by_area = {round(p.area): h for p, h in zip(fps, height, strict=True)}
    assert by_area == {500: pytest.approx(10.0), 64: pytest.approx(60.0)}
    np.testing.assert_allclose(base, 0.0, atol=1e-12)


def test_a_shadow_geos_cannot_union_exactly_is_unioned_on_a_fine_grid(monkeypatch):
    """Where GEOS's floating-point overlay fails, the union is taken again on a 0.1 mm grid:
    the same footprints, to that grid."""
    import shapely

    real = shapely.union_all
    calls = []

    def union_all(geoms, grid_size=None, **kwargs):
        calls.append(grid_size)
        if grid_size is None:
            raise shapely.errors.GEOSException("TopologyException: side location conflict")
        return real(geoms, grid_size=grid_size, **kwargs)

    monkeypatch.setattr(shapely, "union_all", union_all)
    v, f = _merge(_ground(), _box(0, 0, 10, 20, 2, 12))
    notes: list[str] = []
    fps, base, height = mesh_footprints(v, f, np.zeros(len(f), bool), notes)
    assert calls == [None, 1e-4] and notes == []
    assert len(fps) == 1 and fps[0].area == pytest.approx(200.0, abs=1e-6)
    np.testing.assert_allclose([base[0], height[0]], [2.0, 10.0], atol=1e-12)


@pytest.mark.parametrize("case", ["too many", "ground only", "no area"])
def test_each_way_to_no_footprints_returns_empty_arrays(case, monkeypatch):
    from hapsplan.city import shadow

    if case == "too many":
        monkeypatch.setattr(shadow, "_MAX_SHADOW_TRIANGLES", 1)
        v, f = _box(0, 0, 10, 20, 2, 12)
    elif case == "ground only":
        v, f = _ground()
    else:  # a sliver: walls whose shadow has no area above the minimum
        v, f = _merge(_ground(), _box(0, 0, 1e-7, 10, 0, 10))
    notes: list[str] = []
    fps, base, height = shadow.mesh_footprints(v, f, np.zeros(len(f), bool), notes)
    assert fps == () and base.shape == (0,) and height.shape == (0,)
    assert len(notes) == 1 and notes[0].startswith("no footprints derived")
