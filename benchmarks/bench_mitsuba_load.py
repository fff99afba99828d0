"""Mitsuba scenes of thousands of PLY files: loading until the Embree scene is built.

Two scenes:

* ``synthetic``: generated here, 3,000 binary PLY files in one Mitsuba XML, as Sionna RT
  writes city scenes: 2,999 box buildings (10 triangles each: walls and roof) on a 2 km
  square and one sloped terrain mesh (a 60 x 60 grid), about 37,000 triangles in all.
* ``munich``: Sionna RT's Munich scene (2,367 PLY files, 38,938 triangles) when
  ``HAPSPLAN_SIONNA_SCENES`` names a folder holding ``munich/munich.xml`` (the
  ``scenes`` folder of a Sionna RT checkout); skipped otherwise.

hapsplan is timed through :func:`hapsplan.city.load_mitsuba` (the XML, every PLY read with
numpy from its header layout, the merge) plus an Embree scene of the merged mesh
(:class:`hapsplan.visibility.OcclusionEngine`). The baseline does the same job with
trimesh's per-file scene handling, in the same process and alternately: parse the XML
(``xml.etree.ElementTree``), ``trimesh.load_scene(file).to_mesh()`` per shape, concatenate,
and an Embree scene. ``city_s`` is :meth:`City.from_mitsuba` once, which adds the
footprints derived from the mesh's shadow (full runs only).

Goal: about a second for a few thousand files and ~40,000 triangles; ratio (baseline time
/ hapsplan time) > 1.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import best_of_pair, table, write_csv  # noqa: E402

ORIGIN_LLA = (48.14, 11.58, 0.0)


def _write_ply(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    head = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    face = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"], face["i"] = 3, f
    path.write_bytes(head.encode() + np.asarray(v, "<f4").tobytes() + face.tobytes())


def generate_scene(folder: Path, n_files: int = 3000, seed: int = 0) -> Path:
    """A Mitsuba XML of ``n_files`` PLY files (boxes and one sloped terrain) in ``folder``."""
    rng = np.random.default_rng(seed)
    (folder / "meshes").mkdir(parents=True, exist_ok=True)
    g = np.linspace(-1000.0, 1000.0, 61)
    gx, gy = np.meshgrid(g, g)
    tv = np.column_stack([gx.ravel(), gy.ravel(), (0.02 * gx + 0.01 * gy).ravel()])
    idx = np.arange(61 * 61).reshape(61, 61)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:]
    d = d.ravel()
    tf = np.vstack([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    _write_ply(folder / "meshes" / "terrain.ply", tv, tf)
    shapes = ['<shape type="ply" id="mesh-terrain"><string name="filename" '
              'value="meshes/terrain.ply"/></shape>']  # fmt: skip
    roof = [[4, 5, 6], [4, 6, 7]]
    walls = [[i, (i + 1) % 4, (i + 1) % 4 + 4] for i in range(4)]
    walls += [[i, (i + 1) % 4 + 4, i + 4] for i in range(4)]
    faces = np.array(roof + walls)
    for k in range(n_files - 1):
        cx, cy = rng.uniform(-950, 950, 2)
        w, h = rng.uniform(8, 30, 2)
        z0 = 0.02 * cx + 0.01 * cy - 1.0
        z1 = z0 + rng.uniform(8, 60)
        xy = [(cx - w, cy - h), (cx + w, cy - h), (cx + w, cy + h), (cx - w, cy + h)]
        v = np.array([[x, y, z] for z in (z0, z1) for x, y in xy])
        _write_ply(folder / "meshes" / f"building_{k}-itu_concrete.ply", v, faces)
        shapes.append(
            f'<shape type="ply" id="mesh-building_{k}"><string name="filename" '
            f'value="meshes/building_{k}-itu_concrete.ply"/></shape>'
        )
    xml = folder / "scene.xml"
    xml.write_text('<scene version="2.1.0">\n' + "\n".join(shapes) + "\n</scene>\n")
    return xml


def hapsplan_load(xml: Path):
    from hapsplan.city import load_mitsuba
    from hapsplan.visibility import OcclusionEngine

    scene = load_mitsuba(xml, ORIGIN_LLA)
    return OcclusionEngine(scene.vertices_enu_m, scene.faces)


def trimesh_load(xml: Path):
    """The baseline: trimesh's scene loading per PLY file, then one Embree scene."""
    import trimesh
    from embreex import mesh_construction, rtcore_scene

    root = ET.parse(xml).getroot()
    vs, fs, n = [], [], 0
    for shape in root.findall("shape"):
        fn = next(s.get("value") for s in shape.findall("string") if s.get("name") == "filename")
        mesh = trimesh.load_scene(xml.parent / fn, process=False).to_mesh()
        vs.append(np.asarray(mesh.vertices))
        fs.append(np.asarray(mesh.faces) + n)
        n += len(mesh.vertices)
    v, f = np.vstack(vs), np.vstack(fs)
    scene = rtcore_scene.EmbreeScene()
    mesh = mesh_construction.TriangleMesh(scene, v.astype(np.float32), f.astype(np.int32))
    return scene, mesh


def _row(name: str, xml: Path, quick: bool) -> dict:
    from hapsplan.city import City, load_mitsuba

    scene = load_mitsuba(xml, ORIGIN_LLA)
    t_h, t_b = best_of_pair(
        lambda: hapsplan_load(xml), lambda: trimesh_load(xml), 1 if quick else 3
    )
    row = {
        "scene": name,
        "ply_files": len(ET.parse(xml).getroot().findall("shape")),
        "triangles": len(scene.faces),
        "hapsplan_s": t_h,
        "trimesh_per_file_s": t_b,
        "ratio": t_b / t_h,
    }
    if not quick:
        t0 = time.perf_counter()
        City.from_mitsuba(xml, ORIGIN_LLA)
        row["city_s"] = time.perf_counter() - t0
    return row


def run(quick: bool = False) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        xml = generate_scene(Path(tmp), 1000 if quick else 3000)
        rows.append(_row("synthetic", xml, quick))
    scenes = os.environ.get("HAPSPLAN_SIONNA_SCENES")
    munich = Path(scenes) / "munich" / "munich.xml" if scenes else None
    if munich is not None and munich.is_file():
        rows.append(_row("munich", munich, quick))
    else:
        print("(munich skipped: set HAPSPLAN_SIONNA_SCENES to a Sionna RT scenes folder)")
    return rows


def main(quick: bool = False) -> list[dict]:
    rows = run(quick)
    print(
        "\n## Mitsuba scenes: thousands of PLY files to an Embree scene "
        "(goal about a second, ratio > 1)\n"
    )
    print(table(rows))
    write_csv("mitsuba_load", rows)
    return rows


if __name__ == "__main__":
    main("--quick" in sys.argv)
