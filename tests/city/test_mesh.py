"""Mesh files: round trips through PLY/OBJ/STL/GLB, up axes, errors."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hapsplan.city import City, CityError, MeshScene, load_mesh

ORIGIN = np.array([40.7066, -74.0098, 0.0])


@pytest.mark.parametrize("ext", ["ply", "obj", "stl", "glb"])
def test_mesh_round_trip(tmp_path, ext, two_boxes, ray_sample):
    ref = two_boxes
    path = tmp_path / f"city.{ext}"
    ref.to_trimesh().export(path)
    city = City.from_mesh(path, ORIGIN)
    assert not city.prismatic
    assert len(city.faces) == len(ref.faces)
    np.testing.assert_allclose(city.bounds_enu_m, ref.bounds_enu_m, atol=1e-5)
    rx, src = ray_sample(ref)
    los_ref = ref.los_pairs(rx, src)
    assert 0.2 < los_ref.mean() < 0.95
    np.testing.assert_array_equal(city.los_pairs(rx, src), los_ref)
    # Footprints derived from the mesh's shadow.
    assert len(city.footprints_enu_m) == 2
    assert city.footprint_union.area == pytest.approx(ref.footprint_union.area, rel=1e-6)
    np.testing.assert_allclose(np.sort(city.heights_m), [25.0, 60.0], atol=1e-6)


def test_mesh_y_up(tmp_path, two_boxes):
    ref = two_boxes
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
def test_mesh_errors(tmp_path, content, problem, one_sentence):
    path = tmp_path / "bad.ply"
    if content is not None:
        path.write_text(content)
    with pytest.raises(CityError, match=problem) as exc:
        City.from_mesh(path, ORIGIN)
    one_sentence(exc, "bad.ply")


def test_mesh_without_triangles(tmp_path, one_sentence):
    path = tmp_path / "empty.obj"
    path.write_text("# nothing\n")
    with pytest.raises(CityError, match="has no triangles") as exc:
        City.from_mesh(path, ORIGIN)
    one_sentence(exc, "empty.obj")


def test_ground_only_mesh_has_no_footprints_and_says_why(tmp_path):
    # A flat 100 m square at z = 0: an occluder (rays going down stop on it), no footprint.
    plane = trimesh.Trimesh(
        [[-50, -50, 0], [50, -50, 0], [50, 50, 0], [-50, 50, 0]], [[0, 1, 2], [0, 2, 3]]
    )
    path = tmp_path / "ground.ply"
    plane.export(path)
    city = City.from_mesh(path, ORIGIN)
    assert city.footprints_enu_m == () and len(city.heights_m) == 0
    assert city.load_report.notes == (
        "no footprints derived: the mesh has no non-ground triangles",
    )
    assert not city.los_pairs([[0.0, 0.0, 1.5]], [[10.0, 0.0, -1.0]]).any()
    assert city.los_pairs([[0.0, 0.0, 1.5]], [[10.0, 0.0, 5.0]]).all()


def test_loader_record_and_classmethod_agree(tmp_path, two_boxes):
    path = tmp_path / "boxes.ply"
    two_boxes.to_trimesh().export(path)
    scene = load_mesh(path, ORIGIN)
    assert isinstance(scene, MeshScene)
    assert scene.load_report.notes == ()  # notes come when footprints are derived
    city = City.from_mesh(path, ORIGIN)
    np.testing.assert_array_equal(scene.vertices_enu_m, city.vertices_enu_m)
    np.testing.assert_array_equal(scene.faces, city.faces)
    assert not scene.ground_face.any()
