"""Mesh files: round trips through PLY/OBJ/STL/GLB, up axes, errors."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hapsplan.city import City, CityError, MeshScene, load_mesh
from hapsplan.city.mesh import read_binary_ply, read_mesh_file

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


def _ply_bytes(v, f, *, order="<", extra_vertex=True, counts=None):
    """A binary PLY file written by hand: float x y z (+ normals and uchar colours), faces
    as ``uchar`` counts and ``int`` indices, then a trailing ``edge`` element."""
    fmt = "binary_little_endian" if order == "<" else "binary_big_endian"
    head = ["ply", f"format {fmt} 1.0", "comment written by the test", f"element vertex {len(v)}"]
    head += [f"property float {c}" for c in "xyz"]
    vfields = [(c, order + "f4") for c in "xyz"]
    if extra_vertex:
        head += ["property float nx", "property uchar red"]
        vfields += [("nx", order + "f4"), ("red", "u1")]
    head += [f"element face {len(f)}", "property list uchar int vertex_indices"]
    head += ["property uchar flags", "element edge 1", "property int vertex1"]
    head += ["property int vertex2", "end_header"]
    vert = np.zeros(len(v), dtype=vfields)
    for i, c in enumerate("xyz"):
        vert[c] = v[:, i]
    face = np.zeros(len(f), dtype=[("n", "u1"), ("i", order + "i4", (3,)), ("flags", "u1")])
    face["n"] = 3 if counts is None else counts
    face["i"] = f
    return ("\n".join(head) + "\n").encode() + vert.tobytes() + face.tobytes() + bytes(8)


@pytest.mark.parametrize("order", ["<", ">"])
def test_binary_ply_read_with_numpy_agrees_with_trimesh(tmp_path, order):
    rng = np.random.default_rng(3)
    v = rng.uniform(-50, 50, (40, 3)).astype(np.float32).astype(np.float64)
    f = rng.integers(0, 40, (60, 3))
    path = tmp_path / "part.ply"
    path.write_bytes(_ply_bytes(v, f, order=order))
    fast = read_binary_ply(path)
    assert fast is not None
    np.testing.assert_array_equal(fast[0], v)
    np.testing.assert_array_equal(fast[1], f)
    ref = trimesh.load(path, process=False)
    np.testing.assert_array_equal(fast[0], np.asarray(ref.vertices))
    np.testing.assert_array_equal(fast[1], np.asarray(ref.faces))


def test_ply_outside_the_fast_path_is_read_by_trimesh(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=float)
    quad = np.array([[0, 1, 2, 3]])
    ascii_path = tmp_path / "ascii.ply"
    trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False).export(ascii_path, encoding="ascii")
    assert read_binary_ply(ascii_path) is None
    vv, ff = read_mesh_file(ascii_path)
    assert len(ff) == 2 and vv.shape == (4, 3)
    # A face with 4 corners: the fixed-size record does not hold, so trimesh triangulates.
    head = "ply\nformat binary_little_endian 1.0\nelement vertex 4\n" + "".join(
        f"property float {c}\n" for c in "xyz"
    )
    head += "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    body = v.astype("<f4").tobytes() + np.uint8(4).tobytes() + quad.astype("<i4").tobytes()
    quad_path = tmp_path / "quad.ply"
    quad_path.write_bytes(head.encode() + body)
    assert read_binary_ply(quad_path) is None
    vv, ff = read_mesh_file(quad_path)
    assert len(ff) == 2


def test_binary_ply_with_bad_indices_is_one_sentence(tmp_path, one_sentence):
    v = np.zeros((3, 3))
    path = tmp_path / "bad_index.ply"
    path.write_bytes(_ply_bytes(v, np.array([[0, 1, 7]])))
    with pytest.raises(CityError, match="face indices outside") as exc:
        read_mesh_file(path)
    one_sentence(exc, "bad_index.ply")


def test_a_mesh_with_a_non_finite_vertex_is_one_exact_sentence(tmp_path):
    path = tmp_path / "nan.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 nan 0\nf 1 2 3\n")
    with pytest.raises(CityError) as exc:
        read_mesh_file(path)
    assert str(exc.value) == f"city file {path} has non-finite vertex coordinates"
