"""Triangle mesh files (PLY, OBJ, STL, glTF/GLB) already in local ENU metres.

Binary PLY files of triangles, the files Sionna RT scenes are made of, are read directly
with numpy (:func:`read_binary_ply`): the header gives the byte layout of the vertex and
face elements, and one ``np.frombuffer`` per element reads them, so a scene of thousands
of small files loads in a fraction of the time trimesh's per-file scene handling takes.
Any other file, or a PLY variant outside that fast path (ASCII, polygons other than
triangles, list properties on the vertices), is read by trimesh (``docs/city.md`` §1).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan.city.errors import CityError
from hapsplan.city.files import check_origin
from hapsplan.city.records import LoadReport, MeshScene

__all__ = ["load_mesh", "read_mesh_file", "read_binary_ply", "mesh_scene"]

#: One shape of a scene: vertices (V, 3) [m], faces (F, 3), and whether it is ground.
MeshPart = tuple[NDArray[np.float64], NDArray[np.int64], bool]


def load_mesh(path: str | Path, origin_lla: ArrayLike, *, up: str = "z") -> MeshScene:
    """Load a triangle mesh (PLY, OBJ, STL, glTF/GLB) already in local ENU metres.

    Parameters
    ----------
    path : str or Path
        Mesh file; scenes are flattened with their node transforms.
    origin_lla : (3,) float
        Geodetic origin of the mesh's frame (deg, deg, m).
    up : {"z", "y"}
        The mesh's up axis. ``"z"`` (Sionna RT, Blender) keeps x=east, y=north,
        z=up; ``"y"`` (the glTF convention) maps (x, y, z) -> (x, -z, y).

    Returns
    -------
    MeshScene
        One shape; the city built from it is not prismatic, and its footprints are the
        union of the vertical shadow of all non-ground triangles.

    Raises
    ------
    CityError
        Missing or unreadable file, no triangles, or non-finite vertices.
    """
    path = Path(path)
    origin = check_origin(origin_lla, f"city file {path}")
    v, f = read_mesh_file(path)
    v = _apply_up(v, up, path)
    return mesh_scene([(v, f, False)], origin, f"mesh:{path} ({len(f)} triangles)", path, loaded=1)


def read_mesh_file(
    path: Path, referenced_by: Path | None = None
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertices and faces of a mesh file, its scene flattened with the node transforms.

    Parameters
    ----------
    path : Path
        Mesh file (any format trimesh reads).
    referenced_by : Path, optional
        The scene file that names ``path``, for the error message.

    Returns
    -------
    vertices : (V, 3) float
        In the file's units and axes.
    faces : (F, 3) int

    Raises
    ------
    CityError
        Missing or unreadable file, no triangles, or non-finite vertices.
    """
    what = (
        f"mesh file {path} (referenced by {referenced_by})"
        if referenced_by
        else f"city file {path}"
    )
    if not path.exists():
        raise CityError(f"{what} does not exist")
    if path.suffix.lower() == ".ply":
        try:
            fast = read_binary_ply(path)
        except OSError as exc:
            raise CityError(f"{what} could not be read as a mesh ({exc})") from exc
        if fast is not None:
            v, f = fast
            if len(f) == 0:
                raise CityError(f"{what} has no triangles")
            if not np.all(np.isfinite(v)):
                raise CityError(f"{what} has non-finite vertex coordinates")
            if f.min() < 0 or f.max() >= len(v):
                raise CityError(f"{what} has face indices outside its vertex list")
            return v, f
    import trimesh

    try:
        scene = trimesh.load_scene(path, process=False)
        mesh = scene.to_mesh() if len(scene.geometry) else None
    except Exception as exc:
        raise CityError(f"{what} could not be read as a mesh ({exc})") from exc
    if mesh is None or len(mesh.faces) == 0:
        raise CityError(f"{what} has no triangles")
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if not np.all(np.isfinite(v)):
        raise CityError(f"{what} has non-finite vertex coordinates")
    return v, f


#: PLY scalar type names (both spellings of the PLY 1.0 specification) to numpy codes.
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


def read_binary_ply(path: Path) -> tuple[NDArray[np.float64], NDArray[np.int64]] | None:
    """Vertices and triangles of a binary PLY file, read with numpy from its header layout.

    The header [1] declares each element (``vertex``, ``face``, ...) with its count and
    properties; a binary body stores the elements one after the other, each row the
    properties in order. When every face is a triangle (its list count, e.g. ``uchar``, is
    3), the face element is a fixed-size record and the whole file is read by one
    ``np.frombuffer`` per element.

    Parameters
    ----------
    path : Path
        PLY file.

    Returns
    -------
    (vertices, faces) or None
        ``vertices`` (V, 3) float [file units] from ``x``, ``y``, ``z``; ``faces`` (F, 3)
        int. None when the file is outside this fast path (ASCII, not a PLY header, faces
        that are not all triangles, list properties other than the face's vertex indices,
        or a body shorter than the header says); the caller then reads it with trimesh.

    References
    ----------
    .. [1] G. Turk, "The PLY polygon file format," Stanford University, 1994.
    """
    data = path.read_bytes()
    end = data.find(b"end_header", 0, 65536)
    if not data.startswith(b"ply") or end < 0:
        return None
    body = data.find(b"\n", end) + 1
    if body == 0:
        return None
    elements: list[tuple[str, int, list[tuple[str, ...]]]] = []
    byte_order = None
    for line in data[:end].decode("ascii", "replace").splitlines()[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            byte_order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(words[1])
        elif words[0] == "element" and len(words) == 3:
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            elements[-1][2].append(tuple(words[1:]))
        else:
            return None
    if byte_order is None:
        return None
    offset = body
    out: dict[str, np.ndarray] = {}
    for name, count, props in elements:
        if "vertex" in out and "face" in out:
            break
        fields = []
        for i, prop in enumerate(props):
            if prop[0] == "list":
                if name != "face" or len(prop) != 4:
                    return None
                n_type, i_type = _PLY_TYPES.get(prop[1]), _PLY_TYPES.get(prop[2])
                if n_type is None or i_type is None:
                    return None
                fields += [(f"n{i}", byte_order + n_type), (prop[3], byte_order + i_type, (3,))]
            elif len(prop) == 2 and prop[0] in _PLY_TYPES:
                fields.append((prop[1], byte_order + _PLY_TYPES[prop[0]]))
            else:
                return None
        dtype = np.dtype(fields)
        if offset + count * dtype.itemsize > len(data):
            return None
        if name in ("vertex", "face"):
            out[name] = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
        offset += count * dtype.itemsize
    vertex, face = out.get("vertex"), out.get("face")
    if vertex is None or face is None or not {"x", "y", "z"} <= set(vertex.dtype.names):
        return None
    lists = [n for n in face.dtype.names if n.startswith("n") and n[1:].isdigit()]
    if len(lists) != 1:
        return None
    index_name = face.dtype.names[face.dtype.names.index(lists[0]) + 1]
    if np.any(face[lists[0]] != 3):
        return None
    v = np.column_stack([vertex["x"], vertex["y"], vertex["z"]]).astype(np.float64)
    return v, face[index_name].astype(np.int64)


def _apply_up(v: NDArray[np.float64], up: str, path: Path) -> NDArray[np.float64]:
    if up == "z":
        return v
    if up == "y":
        return np.column_stack([v[:, 0], -v[:, 2], v[:, 1]])
    raise CityError(f"city file {path}: up must be 'z' or 'y', not {up!r}")


def mesh_scene(
    parts: list[MeshPart],
    origin: NDArray[np.float64],
    source: str,
    path: Path,
    *,
    loaded: int,
    skipped: dict[str, int] | None = None,
    notes: tuple[str, ...] = (),
) -> MeshScene:
    """Merge mesh parts ``(vertices, faces, is_ground)`` into one :class:`MeshScene`.

    Raises
    ------
    CityError
        No triangles in all parts together, or non-finite vertices.
    """
    offsets = np.cumsum([0] + [len(p[0]) for p in parts])
    v = np.vstack([p[0] for p in parts])
    f = np.vstack([p[1] + o for p, o in zip(parts, offsets[:-1], strict=True)])
    ground_face = np.concatenate([np.full(len(p[1]), p[2]) for p in parts])
    if len(f) == 0:
        raise CityError(f"city file {path} has no triangles")
    if not np.all(np.isfinite(v)):
        raise CityError(f"city file {path} has non-finite vertex coordinates")
    return MeshScene(
        vertices_enu_m=v,
        faces=f,
        ground_face=ground_face,
        origin_lla=origin,
        source=source,
        load_report=LoadReport(loaded=loaded, skipped=skipped or {}, notes=notes),
    )
