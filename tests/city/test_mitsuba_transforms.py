"""Mitsuba ``to_world`` transforms and shape handling against hand-built matrices.

Each case places Mitsuba's built-in ``rectangle`` (corners (-1, -1, 0), (1, -1, 0),
(1, 1, 0), (-1, 1, 0)) or ``cube`` ([-1, 1]^3) with one transform and compares the scene's
vertices with the corners moved by hand: a translation adds, a scale multiplies, a rotation
is scipy's rotation vector ``angle * axis`` (right-handed, as Mitsuba's ``rotate``), a
``matrix`` is row-major, ``lookat`` maps the local z axis onto the viewing direction, x onto
``normalize(up x dir)`` and y onto ``dir x x`` (Mitsuba 3, ``Transform4f.look_at``), and
the steps apply in document order, each after the ones before it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from hapsplan.city import CityError, load_mitsuba
from hapsplan.city.mitsuba import GROUND_NAME

ORIGIN = np.array([40.7066, -74.0098, 0.0])
RECT = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=float)


def _scene(tmp_path: Path, body: str, defaults: str = "") -> Path:
    path = tmp_path / "scene.xml"
    path.write_text(f'<scene version="3.0.0">{defaults}{body}</scene>')
    return path


def _rect(tmp_path: Path, steps: str, defaults: str = "") -> np.ndarray:
    body = (
        f'<shape type="rectangle" id="panel"><transform name="to_world">{steps}</transform></shape>'
    )
    return load_mitsuba(_scene(tmp_path, body, defaults), ORIGIN).vertices_enu_m


@pytest.mark.parametrize(
    "steps,expected",
    [
        ('<translate x="1" y="2" z="3"/>', RECT + [1, 2, 3]),
        ('<translate value="1, 2, 3"/>', RECT + [1, 2, 3]),
        ('<translate y="-4"/>', RECT + [0, -4, 0]),
        ('<scale value="2"/>', 2 * RECT),
        ('<scale value="2 3 4"/>', RECT * [2, 3, 4]),
        ('<scale x="3"/>', RECT * [3, 1, 1]),
        ('<scale y="5"/>', RECT * [1, 5, 1]),
        ('<rotate z="1"/>', RECT),  # no angle: Mitsuba's default of 0 degrees
        (
            '<matrix value="1 0 0 5  0 1 0 6  0 0 1 7  0 0 0 1"/>',
            RECT + [5, 6, 7],
        ),
        ('<matrix value="0 -1 0 1 0 0 0 0 1"/>', RECT[:, [1, 0, 2]] * [-1, 1, 1]),
        ('<matrix value="2 0 0 0 0 3 0 0 0 0 1 0 0 0 0 1"/>', RECT * [2, 3, 1]),
        # translate first, then scale: 2 (p + t); the other order: 2 p + t
        ('<translate x="1"/><scale value="2"/>', 2 * (RECT + [1, 0, 0])),
        ('<scale value="2"/><translate x="1"/>', 2 * RECT + [1, 0, 0]),
        (
            '<rotate z="1" angle="90"/><translate x="10"/>',
            RECT[:, [1, 0, 2]] * [-1, 1, 1] + [10, 0, 0],
        ),
        # looking down from 10 m with north up: x -> -east, y -> north
        (
            '<lookat origin="0 0 10" target="0 0 0" up="0 1 0"/>',
            RECT * [-1, 1, 1] + [0, 0, 10],
        ),
        # looking east with the default up (+z): x -> north, y -> up, z -> east
        ('<lookat origin="1 2 3" target="5 2 3"/>', RECT[:, [2, 0, 1]] + [1, 2, 3]),
        # the same with the local z axis in use (2 m along it: 2 m east) and an up vector
        # that is not of unit length (the frame is normalised)
        (
            '<translate z="2"/><lookat origin="1 2 3" target="5 2 3" up="0 0 5"/>',
            (RECT + [0, 0, 2])[:, [2, 0, 1]] + [1, 2, 3],
        ),
    ],
)
def test_transform_steps_by_hand(tmp_path, steps, expected):
    np.testing.assert_allclose(_rect(tmp_path, steps), expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "axis,angle",
    [((1, 0, 0), 30.0), ((0, 1, 0), -45.0), ((0, 0, 2), 120.0), ((1, 2, 3), 77.0)],
)
def test_rotate_is_the_right_handed_rotation_about_its_axis(tmp_path, axis, angle):
    x, y, z = axis
    got = _rect(tmp_path, f'<rotate x="{x}" y="{y}" z="{z}" angle="{angle}"/>')
    rotvec = np.radians(angle) * np.asarray(axis, float) / np.linalg.norm(axis)
    np.testing.assert_allclose(got, Rotation.from_rotvec(rotvec).apply(RECT), atol=1e-12)


def test_defaults_resolve_types_and_values(tmp_path):
    defaults = (
        '<default name="kind" value="rectangle"/><default name="s" value="2"/>'
        '<default name="dx" value="7"/>'
    )
    body = (
        '<shape type="$kind" id="p"><transform name="to_world">'
        '<scale value="$s"/><translate x="$dx"/></transform></shape>'
    )
    v = load_mitsuba(_scene(tmp_path, body, defaults), ORIGIN).vertices_enu_m
    np.testing.assert_allclose(v, 2 * RECT + [7, 0, 0], atol=1e-12)


def test_only_the_to_world_transform_places_a_shape(tmp_path):
    body = (
        '<shape type="rectangle" id="p"><transform name="other"><translate x="9"/>'
        "</transform></shape>"
    )
    np.testing.assert_array_equal(load_mitsuba(_scene(tmp_path, body), ORIGIN).vertices_enu_m, RECT)


def test_cube_rectangle_and_mesh_shapes_with_their_report(tmp_path):
    (tmp_path / "meshes").mkdir()
    tri = trimesh.Trimesh([[0, 0, 0], [4, 0, 0], [0, 4, 0]], [[0, 1, 2]], process=False)
    tri.export(tmp_path / "meshes" / "roof.ply")
    tri.export(tmp_path / "meshes" / "Terrain.obj")
    tri.export(tmp_path / "meshes" / "wall.stl")
    body = (
        '<shape type="cube" id="block"/>'
        '<shape type="ply" id="a"><string name="filename" value="meshes/roof.ply"/></shape>'
        '<shape type="obj" id="b"><string name="filename" value="meshes/Terrain.obj"/></shape>'
        '<shape type="stl" id="c"><string name="filename" value="./meshes/../meshes/wall.stl"/>'
        "</shape>"
        '<shape type="rectangle" id="floor-1"/>'
        '<shape type="sphere" id="s1"/><shape type="disk" id="d1"/><shape type="sphere"/>'
    )
    path = _scene(tmp_path, body)
    scene = load_mitsuba(path, ORIGIN)
    cube = scene.vertices_enu_m[:8]
    np.testing.assert_array_equal(
        np.sort(np.unique(cube, axis=0), axis=0)[[0, -1]], [[-1] * 3, [1] * 3]
    )
    assert len(np.unique(cube, axis=0)) == 8 and scene.faces.shape == (12 + 1 + 1 + 1 + 2, 3)
    # ground: the obj named by its file (Terrain) and the rectangle named by its id (floor)
    np.testing.assert_array_equal(scene.ground_face, [False] * 13 + [True, False, True, True])
    rep = scene.load_report
    assert rep.loaded == 3  # cube, roof, wall
    assert rep.skipped == {"unsupported shape type 'sphere'": 2, "unsupported shape type 'disk'": 1}
    assert rep.notes == ("2 ground/terrain shape(s) kept as ground",)
    assert scene.source == f"mitsuba:{path} (5 shapes, 17 triangles)"
    np.testing.assert_array_equal(scene.origin_lla, ORIGIN)


@pytest.mark.parametrize(
    "name", ["ground", "Terrain_01", "floor", "ground-plane", "Earth", "street_3", "road"]
)
def test_ground_words(name):
    assert GROUND_NAME.search(name)


@pytest.mark.parametrize("name", ["building_12", "roof", "wall", "mesh-a"])
def test_building_words(name):
    assert not GROUND_NAME.search(name)


@pytest.mark.parametrize(
    "steps,tail",
    [
        ('<rotate x="0" y="0" z="0" angle="10"/>', "has a rotate step with a zero axis"),
        ("<shear/>", "has an unsupported transform step <shear>"),
        ('<translate value="a b c"/>', "has a non-numeric translate value 'a b c'"),
        ('<translate value="1 2"/>', "has a malformed translate value '1 2'"),
        ('<scale value="1 2 inf"/>', "has a malformed scale value '1 2 inf'"),
        (
            '<matrix value="1 0 0 0 1 0 0 0 1 0"/>',
            "has a malformed matrix value '1 0 0 0 1 0 0 0 1 0'",
        ),
        ('<lookat origin="0 0 0"/>', "has a malformed lookat target value None"),
        ('<lookat origin="0 0" target="1 0 0"/>', "has a malformed lookat origin value '0 0'"),
        (
            '<lookat origin="0 0 0" target="1 0 0" up="0 1"/>',
            "has a malformed lookat up value '0 1'",
        ),
    ],
)
def test_bad_transforms_are_one_exact_sentence(tmp_path, steps, tail):
    with pytest.raises(CityError) as exc:
        _rect(tmp_path, steps)
    assert str(exc.value) == f"city file {tmp_path / 'scene.xml'} {tail}"


def test_bad_scenes_are_one_exact_sentence(tmp_path):
    path = _scene(tmp_path, '<shape type="ply" id="x"><string name="other" value="a.ply"/></shape>')
    with pytest.raises(CityError) as exc:
        load_mitsuba(path, ORIGIN)
    assert str(exc.value) == f"city file {path} has a ply shape without a filename"
    path = _scene(tmp_path, '<shape type="sphere"/>')
    with pytest.raises(CityError) as exc:
        load_mitsuba(path, ORIGIN)
    assert str(exc.value) == f"city file {path} has no mesh shapes"
    path.write_text("<osm/>")
    with pytest.raises(CityError) as exc:
        load_mitsuba(path, ORIGIN)
    assert str(exc.value) == f"city file {path} is not a Mitsuba scene (root <osm>)"
    with pytest.raises(CityError) as exc:
        load_mitsuba(path, [91.0, 0.0, 0.0])
    assert str(exc.value) == (
        f"city file {path}: origin_lla must be finite (lat_deg, lon_deg, h_m)"
    )
    path = _scene(
        tmp_path, '<shape type="ply"><string name="filename" value="m/none.ply"/></shape>'
    )
    with pytest.raises(CityError) as exc:
        load_mitsuba(path, ORIGIN)
    assert str(exc.value) == (
        f"mesh file {tmp_path / 'm' / 'none.ply'} (referenced by {path}) does not exist"
    )


def test_names_undefined_defaults_and_missing_values(tmp_path):
    (tmp_path / "m").mkdir()
    tri = trimesh.Trimesh([[0, 0, 0], [4, 0, 0], [0, 4, 0]], [[0, 1, 2]], process=False)
    tri.export(tmp_path / "m" / "part.ply")
    body = (
        '<shape type="ply" id="terrain-7"><string name="filename" value="m/part.ply"/></shape>'
        '<shape type="ply"><string name="filename" value="m/part.ply"/></shape>'
        '<shape type="$nope" id="x"/>'
    )
    scene = load_mitsuba(_scene(tmp_path, body), ORIGIN)
    np.testing.assert_array_equal(scene.ground_face, [True, False])  # the id names it ground
    assert scene.load_report.skipped == {"unsupported shape type '$nope'": 1}
    path = _scene(tmp_path, '<shape type="ply" id="a"><string name="filename"/></shape>')
    with pytest.raises(CityError) as exc:
        load_mitsuba(path, ORIGIN)
    assert str(exc.value) == f"city file {path} has a ply shape without a filename"


@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_a_transform_that_overflows_is_refused(tmp_path):
    path = _scene(
        tmp_path,
        '<shape type="rectangle" id="p"><transform name="to_world">'
        '<translate x="1e308"/><translate x="1e308"/></transform></shape>',
    )
    with pytest.raises(CityError) as exc:
        load_mitsuba(path, ORIGIN)
    assert str(exc.value) == f"city file {path} has non-finite vertex coordinates"


def test_the_built_in_rectangle_is_two_triangles_of_the_unit_square_and_no_ground(tmp_path):
    scene = load_mitsuba(_scene(tmp_path, '<shape type="rectangle" id="panel"/>'), ORIGIN)
    np.testing.assert_array_equal(scene.faces, [[0, 1, 2], [0, 2, 3]])
    tri = scene.vertices_enu_m[scene.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    np.testing.assert_allclose(area, [2.0, 2.0])
    assert scene.load_report.notes == () and scene.load_report.loaded == 1
