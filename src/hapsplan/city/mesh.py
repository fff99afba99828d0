"""Triangle mesh files (PLY, OBJ, STL, glTF/GLB) already in local ENU metres."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan.city.errors import CityError
from hapsplan.city.files import check_origin
from hapsplan.city.records import LoadReport, MeshScene

__all__ = ["load_mesh", "read_mesh_file", "mesh_scene"]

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
    import trimesh

    what = (
        f"mesh file {path} (referenced by {referenced_by})"
        if referenced_by
        else f"city file {path}"
    )
    if not path.exists():
        raise CityError(f"{what} does not exist")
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
        load_report=LoadReport(loaded=loaded, skipped=skipped or {}),
    )
