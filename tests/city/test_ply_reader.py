"""The numpy PLY reader against files written byte by byte from the PLY format's rules.

Each file is built here from its header lines and a body packed with numpy structured
dtypes in the order the header declares (Turk, "The PLY polygon file format", 1994), so
the expected vertices and faces are the ones packed, not what another reader says.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hapsplan.city import CityError
from hapsplan.city.mesh import read_binary_ply, read_mesh_file

V = np.array([[0.5, -1.25, 3.0], [10.0, 0.0, -2.5], [1e5, 2e5, 3.0], [-7.0, 8.0, 9.0]])
F = np.array([[0, 1, 2], [0, 2, 3], [3, 2, 1]])


def _write(path: Path, header: list[str], body: bytes) -> Path:
    path.write_bytes(("\n".join(["ply", *header, "end_header"]) + "\n").encode() + body)
    return path


def _pack(rows: dict[str, np.ndarray], dtype: list) -> bytes:
    arr = np.zeros(len(next(iter(rows.values()))), dtype=dtype)
    for k, v in rows.items():
        arr[k] = v
    return arr.tobytes()


def _xyz(v: np.ndarray) -> dict:
    return {"x": v[:, 0], "y": v[:, 1], "z": v[:, 2]}


def test_double_vertices_ushort_counts_uint_indices_and_other_elements(tmp_path):
    header = [
        "format binary_little_endian 1.0",
        "comment a comment line",
        "obj_info made by hand",
        "element material 2",
        "property uchar r",
        "property int16 g",
        f"element vertex {len(V)}",
        "property double x",
        "property float64 y",
        "property double z",
        "property short s",
        f"element face {len(F)}",
        "property uint8 flags",
        "property list ushort uint vertex_index",
        "property float32 w",
        "element edge 5",  # declared but absent from the body: never read
        "property int vertex1",
    ]
    material = _pack({"r": [1, 2], "g": [-3, 4]}, [("r", "u1"), ("g", "<i2")])
    vert = _pack(
        {**_xyz(V), "s": np.arange(4)},
        [("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("s", "<i2")],
    )
    face = _pack(
        {"flags": [9, 9, 9], "n": [3, 3, 3], "i": F, "w": [0.5, 0.5, 0.5]},
        [("flags", "u1"), ("n", "<u2"), ("i", "<u4", (3,)), ("w", "<f4")],
    )
    path = _write(tmp_path / "a.ply", header, material + vert + face)
    v, f = read_binary_ply(path)
    np.testing.assert_array_equal(v, V)
    np.testing.assert_array_equal(f, F)
    assert v.dtype == np.float64 and f.dtype == np.int64


@pytest.mark.parametrize(
    "scalar,code",
    [("char", "i1"), ("int8", "i1"), ("uchar", "u1"), ("short", "i2"), ("ushort", "u2"),
     ("int", "i4"), ("int32", "i4"), ("uint", "u4"), ("uint32", "u4"), ("uint16", "u2"),
     ("float", "f4"), ("float32", "f4")],
)  # fmt: skip
def test_every_scalar_type_name_of_the_format(tmp_path, scalar, code):
    """Integer-valued vertices stored in each of the format's scalar types, big-endian."""
    v = np.array([[1, 2, 3], [4, 5, 6], [7, 8, 9]])
    header = ["format binary_big_endian 1.0", "element vertex 3"]
    header += [f"property {scalar} {c}" for c in "xyz"]
    header += ["element face 1", "property list uchar int vertex_indices"]
    body = _pack(_xyz(v), [(c, ">" + code) for c in "xyz"])
    body += _pack({"n": [3], "i": [[2, 1, 0]]}, [("n", "u1"), ("i", ">i4", (3,))])
    got_v, got_f = read_binary_ply(_write(tmp_path / "t.ply", header, body))
    np.testing.assert_array_equal(got_v, v)
    np.testing.assert_array_equal(got_f, [[2, 1, 0]])


def _simple(fmt="binary_little_endian 1.0", vprops=("float x", "float y", "float z")):
    header = [f"format {fmt}", "element vertex 3", *(f"property {p}" for p in vprops)]
    return header + ["element face 1", "property list uchar int vertex_indices"]


_VBODY = np.zeros(3, [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]).tobytes()
_FBODY = _pack({"n": [3], "i": [[0, 1, 2]]}, [("n", "u1"), ("i", "<i4", (3,))])


@pytest.mark.parametrize(
    "header,body",
    [
        (_simple("ascii 1.0"), b"0 0 0\n0 0 0\n0 0 0\n3 0 1 2\n"),  # not binary
        (_simple("binary_middle_endian 1.0"), _VBODY + _FBODY),  # no such byte order
        (["format binary_little_endian 1.0", "element vertex", *_simple()[2:]], b""),
        (["format binary_little_endian 1.0", "property float x", *_simple()[1:]], b""),
        ([*_simple(), "unknown line"], _VBODY + _FBODY),
        (_simple(vprops=("float x", "float y", "float128 z")), _VBODY + _FBODY),
        (_simple(vprops=("float x", "float y")), _VBODY[:24] + _FBODY),  # no z
        (_simple(vprops=("float x", "float y", "float z", "list uchar int i")), b""),
        (
            [*_simple()[:-1], "property list uchar int128 vertex_indices"],
            _VBODY + _FBODY,
        ),
        ([*_simple()[:-1], "property list uchar vertex_indices"], _VBODY + _FBODY),
        ([*_simple(), "property list uchar int texcoord"], _VBODY + _FBODY + _FBODY),
        (_simple(), _VBODY + _FBODY[:-1]),  # body one byte short
        (_simple()[:5], _VBODY),  # no face element
    ],
)
def test_outside_the_fast_path_is_none(tmp_path, header, body):
    assert read_binary_ply(_write(tmp_path / "x.ply", header, body)) is None


def test_not_a_ply_header_is_none(tmp_path):
    path = _write(tmp_path / "magic.ply", _simple(), _VBODY + _FBODY)
    path.write_bytes(b"plx" + path.read_bytes()[3:])  # a sound header without the magic
    assert read_binary_ply(path) is None
    path = tmp_path / "x.ply"
    path.write_bytes(b"plz\nformat binary_little_endian 1.0\nend_header\n")
    assert read_binary_ply(path) is None
    path.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 0\n")
    assert read_binary_ply(path) is None
    path.write_bytes(b"ply\nformat binary_little_endian 1.0\nend_header")  # no newline
    assert read_binary_ply(path) is None


def test_the_simple_file_itself_is_read(tmp_path):
    v, f = read_binary_ply(_write(tmp_path / "ok.ply", _simple(), _VBODY + _FBODY))
    np.testing.assert_array_equal(v, np.zeros((3, 3)))
    np.testing.assert_array_equal(f, [[0, 1, 2]])


def test_fast_path_refusals_are_exact_sentences(tmp_path):
    nan_v = np.zeros(3, [("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    nan_v["y"][1] = np.nan
    path = _write(tmp_path / "nan.ply", _simple(), nan_v.tobytes() + _FBODY)
    with pytest.raises(CityError) as exc:
        read_mesh_file(path)
    assert str(exc.value) == f"city file {path} has non-finite vertex coordinates"
    neg = _pack({"n": [3], "i": [[0, -1, 2]]}, [("n", "u1"), ("i", "<i4", (3,))])
    path = _write(tmp_path / "neg.ply", _simple(), _VBODY + neg)
    with pytest.raises(CityError) as exc:
        read_mesh_file(path, referenced_by=Path("s.xml"))
    assert str(exc.value) == (
        f"mesh file {path} (referenced by s.xml) has face indices outside its vertex list"
    )
    top = _pack({"n": [3], "i": [[0, 1, 3]]}, [("n", "u1"), ("i", "<i4", (3,))])
    path = _write(tmp_path / "top.ply", _simple(), _VBODY + top)
    with pytest.raises(CityError, match="has face indices outside its vertex list"):
        read_mesh_file(path)
    empty = [*_simple()[:3], *_simple()[3:5], "element face 0", _simple()[-1]]
    path = _write(tmp_path / "none.ply", empty, _VBODY)
    with pytest.raises(CityError) as exc:
        read_mesh_file(path)
    assert str(exc.value) == f"city file {path} has no triangles"
    folder = tmp_path / "folder.ply"
    folder.mkdir()
    with pytest.raises(CityError) as exc:
        read_mesh_file(folder)
    assert str(exc.value).startswith(f"city file {folder} could not be read as a mesh (")


def test_the_header_ends_at_the_first_end_header_within_64_kib(tmp_path):
    """A body whose bytes spell ``end_header`` is still body; a header that runs past
    64 KiB is left to trimesh."""
    header = _simple()[:2] + [f"property uchar c{k}" for k in range(10)] + _simple()[2:]
    vert = np.zeros(3, [*[(f"c{k}", "u1") for k in range(10)], ("x", "<f4"), ("y", "<f4"),
                        ("z", "<f4")])  # fmt: skip
    for k, byte in enumerate(b"end_header"):
        vert[f"c{k}"] = byte
    vert["x"] = [1.0, 2.0, 3.0]
    path = _write(tmp_path / "spell.ply", header, vert.tobytes() + _FBODY)
    v, f = read_binary_ply(path)
    np.testing.assert_array_equal(v[:, 0], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(f, [[0, 1, 2]])
    long = [_simple()[0], *(["comment " + "x" * 100] * 700), *_simple()[1:]]
    path = _write(tmp_path / "long.ply", long, _VBODY + _FBODY)
    assert path.read_bytes().find(b"end_header") > 65536
    assert read_binary_ply(path) is None
    v, f = read_mesh_file(path)  # trimesh reads it
    np.testing.assert_array_equal(f, [[0, 1, 2]])


def test_load_mesh_report_source_axes_and_sentences(tmp_path):
    from hapsplan.city import load_mesh

    v = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 10.0]])
    header = _simple()
    body = v.astype("<f4").tobytes() + _FBODY
    path = _write(tmp_path / "m.ply", header, body)
    scene = load_mesh(path, [40.0, -74.0, 0.0])
    assert scene.load_report.loaded == 1 and scene.load_report.skipped == {}
    assert scene.source == f"mesh:{path} (1 triangles)"
    np.testing.assert_array_equal(scene.vertices_enu_m, v)
    # glTF's y up: (x, y, z) -> east x, north -z, up y
    yup = load_mesh(path, [40.0, -74.0, 0.0], up="y").vertices_enu_m
    np.testing.assert_array_equal(yup, [[1.0, -3.0, 2.0], [4.0, -6.0, 5.0], [7.0, -10.0, 8.0]])
    with pytest.raises(CityError) as exc:
        load_mesh(path, [40.0, -74.0, 0.0], up="x")
    assert str(exc.value) == f"city file {path}: up must be 'z' or 'y', not 'x'"
    with pytest.raises(CityError) as exc:
        load_mesh(path, [40.0, np.inf, 0.0])
    assert str(exc.value) == f"city file {path}: origin_lla must be finite (lat_deg, lon_deg, h_m)"


@pytest.mark.parametrize("shift,fast", [(0, True), (1, False)])
def test_end_header_must_end_within_the_first_64_kib(tmp_path, shift, fast):
    """``end_header`` ending at byte 65,536 is found; one byte later it is not."""
    head = "\n".join(["ply", "format binary_little_endian 1.0"]) + "\n"
    rest = "\n".join(_simple()[1:]) + "\n"
    pad = 65536 - len("end_header") - len(head) - len(rest) - len("comment \n") + shift
    text = head + "comment " + "x" * pad + "\n" + rest + "end_header\n"
    path = tmp_path / "edge.ply"
    path.write_bytes(text.encode() + _VBODY + _FBODY)
    assert path.read_bytes().find(b"end_header") + len("end_header") == 65536 + shift
    assert (read_binary_ply(path) is not None) is fast


def test_header_details_without_a_format_or_with_odd_bytes(tmp_path):
    no_format = [line for line in _simple() if not line.startswith("format")]
    assert read_binary_ply(_write(tmp_path / "nf.ply", no_format, _VBODY + _FBODY)) is None
    # a comment with a byte that is no ASCII, and a face property whose name starts with n
    header = [*_simple()[:1], "comment caf\xe9", *_simple()[1:], "property uchar nx"]
    body = _VBODY + _FBODY + bytes(1)
    path = tmp_path / "odd.ply"
    path.write_bytes(("\n".join(["ply", *header, "end_header"]) + "\n").encode("latin-1") + body)
    v, f = read_binary_ply(path)
    np.testing.assert_array_equal(f, [[0, 1, 2]])
