"""Mitsuba 3 XML scenes as Sionna RT writes them: shapes, mesh files and transforms."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan.city.errors import CityError
from hapsplan.city.files import check_origin, parse_xml
from hapsplan.city.mesh import MeshPart, mesh_scene, read_mesh_file
from hapsplan.city.records import MeshScene, count_skip

__all__ = ["GROUND_NAME", "load_mitsuba"]

#: Mitsuba shape ids or file names matching this are ground/terrain (kept as occluders,
#: left out of the footprints).
GROUND_NAME = re.compile(r"ground|terrain|floor|plane|earth|street|road", re.IGNORECASE)


def load_mitsuba(path: str | Path, origin_lla: ArrayLike) -> MeshScene:
    """Load a Mitsuba 3 XML scene as Sionna RT writes it.

    Reads each top-level ``<shape>`` of type ``ply``, ``obj``, ``rectangle`` or
    ``cube``: ``<string name="filename" value="meshes/x.ply"/>`` is relative to the XML
    file; an optional ``<transform name="to_world">`` made of ``matrix``, ``translate``,
    ``scale``, ``rotate`` and ``lookat`` steps (applied in order) places it. ``$name``
    values are resolved from ``<default>`` elements. Ground and terrain shapes stay in as
    occluders; shapes whose id or file name says ground/terrain/floor/plane/street are
    left out of the derived footprints. Other shape types are skipped and counted.

    Parameters
    ----------
    path : str or Path
        Mitsuba XML scene file.
    origin_lla : (3,) float
        Geodetic origin of the scene frame (x east, y north, z up [m]).

    Returns
    -------
    MeshScene
        One part per shape; the city built from it is not prismatic. Its load report
        counts the building shapes as loaded and notes the ground/terrain shapes.

    Raises
    ------
    CityError
        Missing, malformed or unsafe XML, a missing mesh file, or no triangles.
    """
    path = Path(path)
    origin = check_origin(origin_lla, f"city file {path}")
    root = parse_xml(path)
    if root.tag != "scene":
        raise CityError(f"city file {path} is not a Mitsuba scene (root <{root.tag}>)")
    defaults = {d.get("name"): d.get("value") for d in root.findall("default")}

    def val(el, attr: str, fallback: str | None = None) -> str | None:
        v = el.get(attr, fallback)
        if isinstance(v, str) and v.startswith("$"):
            v = defaults.get(v[1:], v)
        return v

    parent = os.path.abspath(path.parent)
    parts: list[MeshPart] = []
    skipped: dict[str, int] = {}
    for shape in root.findall("shape"):
        kind = val(shape, "type")
        name = shape.get("id", "") or ""
        if kind in ("ply", "obj", "stl"):
            fn = next(
                (val(s, "value") for s in shape.findall("string") if s.get("name") == "filename"),
                None,
            )
            if not fn:
                raise CityError(f"city file {path} has a {kind} shape without a filename")
            mesh_path = Path(os.path.normpath(os.path.join(parent, fn)))
            v, f = read_mesh_file(mesh_path, referenced_by=path)
            name += " " + fn
        elif kind == "rectangle":
            v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=np.float64)
            f = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
        elif kind == "cube":
            import trimesh

            box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
            v, f = np.asarray(box.vertices, float), np.asarray(box.faces, np.int64)
        else:
            count_skip(skipped, f"unsupported shape type {kind!r}")
            continue
        matrix = np.eye(4)
        for tr in shape.findall("transform"):
            if tr.get("name") == "to_world":
                matrix = _mitsuba_transform(tr, val, path)
        v = v @ matrix[:3, :3].T + matrix[:3, 3]
        parts.append((v, f, bool(GROUND_NAME.search(name))))
    if not parts:
        raise CityError(f"city file {path} has no mesh shapes")
    n_tri = sum(len(p[1]) for p in parts)
    n_ground = sum(p[2] for p in parts)
    return mesh_scene(
        parts,
        origin,
        f"mitsuba:{path} ({len(parts)} shapes, {n_tri} triangles)",
        path,
        loaded=len(parts) - n_ground,
        skipped=skipped,
        notes=(f"{n_ground} ground/terrain shape(s) kept as ground",) if n_ground else (),
    )


def _floats(text: str | None, n: tuple[int, ...], what: str, path: Path) -> NDArray[np.float64]:
    try:
        values = np.array([float(x) for x in re.split(r"[,\s]+", (text or "").strip()) if x])
    except ValueError as exc:
        raise CityError(f"city file {path} has a non-numeric {what} value {text!r}") from exc
    if len(values) not in n or not np.all(np.isfinite(values)):
        raise CityError(f"city file {path} has a malformed {what} value {text!r}")
    return values


def _mitsuba_transform(tr, val, path: Path) -> NDArray[np.float64]:
    """4x4 matrix of a Mitsuba ``<transform>``: each step left-multiplies the previous."""

    def xyz(el, default: float) -> NDArray[np.float64]:
        if el.get("value") is not None:
            v = _floats(val(el, "value"), (1, 3), el.tag, path)
            return np.repeat(v, 3) if len(v) == 1 else v
        return np.array([float(val(el, a, str(default))) for a in ("x", "y", "z")])

    m = np.eye(4)
    for step in tr:
        s = np.eye(4)
        if step.tag == "translate":
            s[:3, 3] = xyz(step, 0.0)
        elif step.tag == "scale":
            s[:3, :3] = np.diag(xyz(step, 1.0))
        elif step.tag == "rotate":
            axis = xyz(step, 0.0)
            norm = np.linalg.norm(axis)
            if norm == 0.0:
                raise CityError(f"city file {path} has a rotate step with a zero axis")
            k = axis / norm
            ang = math.radians(float(val(step, "angle", "0")))
            kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
            s[:3, :3] = np.eye(3) + math.sin(ang) * kx + (1 - math.cos(ang)) * kx @ kx
        elif step.tag == "matrix":
            v = _floats(val(step, "value"), (9, 16), "matrix", path)
            if len(v) == 16:
                s = v.reshape(4, 4)
            else:
                s[:3, :3] = v.reshape(3, 3)
        elif step.tag == "lookat":
            o = _floats(val(step, "origin"), (3,), "lookat origin", path)
            t = _floats(val(step, "target"), (3,), "lookat target", path)
            u = _floats(val(step, "up", "0 0 1"), (3,), "lookat up", path)
            d = (t - o) / np.linalg.norm(t - o)
            left = np.cross(u, d)
            left /= np.linalg.norm(left)
            s[:3, 0], s[:3, 1], s[:3, 2], s[:3, 3] = left, np.cross(d, left), d, o
        else:
            raise CityError(f"city file {path} has an unsupported transform step <{step.tag}>")
        m = s @ m
    return m
