"""CityJSON 1.1: LoD1 boxes and an LoD2 gabled house in RD New + NAP (EPSG:7415).

The file is written here. Its geometry is simple enough to check each LOS answer by hand,
and its coordinates are checked against :mod:`pyproj` directly.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyproj
import pytest

from hapsplan.city import City, CityError, is_cityjson, load_cityjson
from hapsplan.geodesy import enu_to_lla, lla_to_enu

X0, Y0 = 85_000.0, 447_000.0  # RD New [m], Delft
SCALE = 0.001  # [m] per integer unit
_RD_TO_WGS84 = pyproj.Transformer.from_crs("EPSG:28992", "EPSG:4326", always_xy=True)


def rd_to_enu(points_rd: np.ndarray, origin_lla: np.ndarray) -> np.ndarray:
    """RD New x, y and NAP height (N, 3) [m] to the city ENU frame, through pyproj."""
    p = np.atleast_2d(points_rd)
    lon, lat = _RD_TO_WGS84.transform(p[:, 0], p[:, 1])
    return lla_to_enu(np.column_stack([lat, lon, p[:, 2]]), origin_lla)


def _box(x0, y0, x1, y1, z0, z1):
    """The 8 corners and 6 faces (outward, CityJSON order) of an axis-aligned box."""
    v = [
        (x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
        (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1),
    ]  # fmt: skip
    faces = [
        [0, 3, 2, 1],  # ground
        [4, 5, 6, 7],  # roof
        [0, 1, 5, 4],
        [1, 2, 6, 5],
        [2, 3, 7, 6],
        [3, 0, 4, 7],
    ]
    return v, faces


def _gabled(x0, y0, x1, y1, eaves, ridge):
    """A gabled house with the ridge along x at the middle of y: 10 vertices, 7 faces."""
    ym = 0.5 * (y0 + y1)
    v = [
        (x0, y0, 0), (x1, y0, 0), (x1, y1, 0), (x0, y1, 0),
        (x0, y0, eaves), (x1, y0, eaves), (x1, y1, eaves), (x0, y1, eaves),
        (x0, ym, ridge), (x1, ym, ridge),
    ]  # fmt: skip
    faces = [
        [0, 3, 2, 1],  # ground
        [0, 1, 5, 4],  # south wall
        [2, 3, 7, 6],  # north wall
        [1, 2, 6, 9, 5],  # east gable
        [3, 0, 4, 8, 7],  # west gable
        [4, 5, 9, 8],  # south roof
        [6, 7, 8, 9],  # north roof
    ]
    types = ["GroundSurface", "WallSurface", "WallSurface", "WallSurface", "WallSurface"]
    return v, faces, types + ["RoofSurface", "RoofSurface"]


def write_delft(path: Path, **overrides) -> Path:
    """Two LoD1 blocks, an LoD2 gabled house (as a BuildingPart), a canopy with a hole,
    a LoD0-only building, a terrain square and a tree, as CityJSON 1.1 in EPSG:7415."""
    verts: list[tuple[float, float, float]] = []

    def add(points, rings):
        base = len(verts)
        verts.extend(points)
        return [[i + base for i in ring] for ring in rings]

    va, fa = _box(0, 0, 20, 10, 0, 15)
    vb, fb = _box(40, 0, 50, 20, 0, 30)
    vc, fc, types_c = _gabled(0, 30, 10, 38, 6, 10)
    a, b, c = add(va, fa), add(vb, fb), add(vc, fc)
    canopy_outer = add([(60, 30, 5), (70, 30, 5), (70, 40, 5), (60, 40, 5)], [[0, 1, 2, 3]])
    canopy_hole = add([(63, 33, 5), (63, 37, 5), (67, 37, 5), (67, 33, 5)], [[0, 1, 2, 3]])
    lod0 = add([(0, 60, 0), (5, 60, 0), (5, 65, 0), (0, 65, 0)], [[0, 1, 2, 3]])
    ground = add([(-50, -50, 0), (150, -50, 0), (150, 150, 0), (-50, 150, 0)], [[0, 1, 2, 3]])
    objects = {
        "A": {
            "type": "Building",
            "geometry": [
                {"type": "MultiSurface", "lod": "0", "boundaries": [a[0]]},
                {"type": "Solid", "lod": "1.2", "boundaries": [[[r] for r in a]]},
            ],
        },
        "B": {
            "type": "Building",
            "geometry": [{"type": "Solid", "lod": 1, "boundaries": [[[r] for r in b]]}],
        },
        "C": {  # as in the 3D BAG: a LoD0 footprint on the parent, the solids on its part
            "type": "Building",
            "children": ["C-1"],
            "geometry": [{"type": "MultiSurface", "lod": "0", "boundaries": [c[0]]}],
        },
        "C-1": {
            "type": "BuildingPart",
            "parents": ["C"],
            "geometry": [
                {"type": "Solid", "lod": "1.2", "boundaries": [[[r] for r in a]]},  # ignored
                {
                    "type": "Solid",
                    "lod": "2.2",
                    "boundaries": [[[r] for r in c]],
                    "semantics": {
                        "surfaces": [{"type": t} for t in types_c],
                        "values": [list(range(len(types_c)))],
                    },
                },
            ],
        },
        "D": {
            "type": "OtherConstruction",
            "geometry": [
                {"type": "MultiSurface", "lod": "2", "boundaries": [canopy_outer + canopy_hole]}
            ],
        },
        "E": {
            "type": "Building",
            "geometry": [{"type": "MultiSurface", "lod": "0", "boundaries": [lod0]}],
        },
        "T": {
            "type": "TINRelief",
            "geometry": [{"type": "CompositeSurface", "lod": "1", "boundaries": [ground]}],
        },
        "tree": {"type": "SolitaryVegetationObject", "geometry": []},
        "lamp": {
            "type": "CityFurniture",
            "geometry": [{"type": "GeometryInstance", "template": 0, "boundaries": [0]}],
        },
    }
    ints = np.round(np.asarray(verts, dtype=float) / SCALE).astype(int)
    doc = {
        "type": "CityJSON",
        "version": "1.1",
        "transform": {"scale": [SCALE, SCALE, SCALE], "translate": [X0, Y0, 0.0]},
        "metadata": {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/7415"},
        "CityObjects": objects,
        "vertices": ints.tolist(),
    }
    doc.update(overrides)
    doc = {k: v for k, v in doc.items() if v is not None}
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture
def origin() -> np.ndarray:
    lon, lat = _RD_TO_WGS84.transform(X0, Y0)
    return np.array([lat, lon, 0.0])


@pytest.fixture
def delft(tmp_path, origin) -> City:
    return City.from_cityjson(write_delft(tmp_path / "delft.city.json"), origin)


def test_report_counts_buildings_and_skips(delft):
    rep = delft.load_report
    # A, B, C (through its part C-1) and the canopy D; E has only LoD0.
    assert rep.loaded == 4 and rep.heights_from_tag == 4
    assert rep.skipped == {
        "only LoD0 geometry": 1,
        "geometry template (GeometryInstance) not read": 1,
    }
    assert rep.notes[0] == "1 SolitaryVegetationObject objects left out"
    # 6 + 6 box faces as 12 + 12 triangles, the house 2 + 2 + 2 + 3 + 3 + 2 + 2, the
    # canopy with a hole 8, the terrain 2.
    assert len(delft.faces) == 12 + 12 + 16 + 8 + 2
    assert not delft.prismatic


def test_vertices_are_the_file_vertices_through_pyproj(tmp_path, origin):
    """Every mesh vertex is a file vertex mapped by pyproj (RD New -> WGS-84), NAP kept."""
    path = write_delft(tmp_path / "d.json")
    scene = load_cityjson(path, origin)
    doc = json.loads(path.read_text())
    file_rd = np.asarray(doc["vertices"], dtype=float) * SCALE + [X0, Y0, 0.0]
    lla = enu_to_lla(scene.vertices_enu_m, origin)
    lon, lat = _RD_TO_WGS84.transform(file_rd[:, 0], file_rd[:, 1])
    ref = np.column_stack([lat, lon, file_rd[:, 2]])
    # nearest file vertex of each mesh vertex, in degrees and metres
    d = np.abs(lla[:, None, :] - ref[None, :, :])
    k = np.argmin(d[:, :, 0] + d[:, :, 1] + d[:, :, 2] * 1e-5, axis=1)
    np.testing.assert_allclose(lla[:, :2], ref[k, :2], rtol=0, atol=1e-10)  # ~1e-5 m
    np.testing.assert_allclose(lla[:, 2], ref[k, 2], rtol=0, atol=1e-6)
    # the RD axes are not ENU's: the meridian convergence at Delft turns them by ~0.6 deg
    east = rd_to_enu(np.array([[X0 + 100.0, Y0, 0.0]]), origin)[0]
    assert 0.3 < abs(np.degrees(np.arctan2(east[1], east[0]))) < 1.0


def test_ground_flags_only_the_terrain(tmp_path, origin):
    scene = load_cityjson(write_delft(tmp_path / "d.json"), origin)
    assert int(scene.ground_face.sum()) == 2
    tri = scene.vertices_enu_m[scene.faces[scene.ground_face]]
    assert np.ptp(tri[:, :, 2]) < 0.01  # the flat terrain square


def test_los_against_rays_checked_by_hand(delft, origin):
    def ray(a, b):  # ends in metres from (X0, Y0) in RD, NAP height
        off = np.array([X0, Y0, 0.0])
        return rd_to_enu(off + [a], origin), rd_to_enu(off + [b], origin)

    cases = [
        # LoD1 block A (0..20 x 0..10, 15 m): through at 5 m, over at 20 m.
        (((-5, 5, 5), (25, 5, 5)), False),
        (((-5, 5, 20), (25, 5, 20)), True),
        # LoD2 house (0..10 x 30..38, eaves 6 m, ridge 10 m along x at y = 34): a ray
        # along x 1 m inside the south wall meets the roof at 6 + 4 * 1/4 = 7 m.
        (((-5, 31, 8), (15, 31, 8)), True),
        (((-5, 31, 6.5), (15, 31, 6.5)), False),
        (((-5, 34, 9.5), (15, 34, 9.5)), False),  # under the ridge
        (((-5, 34, 10.5), (15, 34, 10.5)), True),  # over it
        # Canopy (60..70 x 30..40 at 5 m) with a 4 x 4 m hole: up through the hole, and
        # up through the roof.
        (((65, 35, 1), (65, 35, 50)), True),
        (((61, 31, 1), (61, 31, 50)), False),
        # Terrain at 0 m: a ray that dips below it is blocked.
        (((100, 100, 1), (120, 100, -1)), False),
    ]
    for (a, b), expected in cases:
        rx, src = ray(a, b)
        assert bool(delft.los_pairs(rx, src)[0]) is expected, (a, b)


def test_footprints_come_from_the_solids(delft, origin):
    fps = delft.footprints_enu_m
    areas = sorted(round(p.area) for p in fps)
    # A 200 m^2, B 200 m^2, the house 80 m^2, the canopy 100 - 16 = 84 m^2 (RD scale ~1).
    assert areas == [80, 84, 200, 200]
    a_centre = rd_to_enu(np.array([[X0 + 10.0, Y0 + 5.0, 0.0]]), origin)[0]
    k = int(np.argmin([p.centroid.distance(_pt(a_centre)) for p in fps]))
    # NAP 0 .. 15 m; the ENU up of the corners is lower by the Earth's curvature (~4e-5 m).
    assert delft.base_m[k] == pytest.approx(0.0, abs=1e-4)
    assert delft.heights_m[k] == pytest.approx(15.0, abs=1e-4)


def _pt(xy):
    import shapely

    return shapely.Point(xy[0], xy[1])


def test_detected_by_content(tmp_path):
    path = write_delft(tmp_path / "model.json")
    assert is_cityjson(path)
    other = tmp_path / "fc.json"
    other.write_text('{"type": "FeatureCollection", "features": []}')
    assert not is_cityjson(other)


@pytest.mark.parametrize(
    "overrides,problem",
    [
        ({"transform": None}, "has no valid transform"),
        (
            {"metadata": {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/999999"}},
            "names an unknown CRS EPSG:999999",
        ),
        ({"metadata": {"referenceSystem": "RD New"}}, "names no EPSG code"),
        ({"metadata": None}, "names no metadata.referenceSystem"),
        ({"CityObjects": {}}, "has no CityObjects"),
        ({"type": "FeatureCollection"}, "is not CityJSON"),
    ],
)
def test_broken_cityjson_is_one_sentence(tmp_path, overrides, problem, one_sentence):
    path = write_delft(tmp_path / "bad.city.json", **overrides)
    with pytest.raises(CityError, match=problem) as exc:
        City.from_cityjson(path)
    one_sentence(exc, "bad.city.json")


def test_crs_argument_when_the_file_names_none(tmp_path, origin):
    path = write_delft(tmp_path / "d.json", metadata=None)
    city = City.from_cityjson(path, origin, crs="EPSG:28992")
    assert city.load_report.loaded == 4


def test_solids_are_closed_outward_and_of_the_right_volume(delft):
    """trimesh, a peer library, finds each solid watertight, outward wound, with the volume
    of the drawing: A 20 x 10 x 15, B 10 x 20 x 30, the house 10 x 8 x 6 + 8 x 4 / 2 x 10."""
    import trimesh

    mesh = trimesh.Trimesh(delft.vertices_enu_m, delft.faces, process=True)
    groups = trimesh.graph.connected_components(
        mesh.face_adjacency, nodes=np.arange(len(mesh.faces)), engine="scipy"
    )
    parts = mesh.submesh(groups, append=False)
    solids = [m for m in parts if m.is_watertight]
    assert len(parts) == 5  # A, B, the house, the canopy, the terrain
    # RD New is conformal with a scale k != 1: an RD area is k^2 times the true one.
    areal = pyproj.Proj("EPSG:28992").get_factors(*_RD_TO_WGS84.transform(X0, Y0)).areal_scale
    volumes = sorted(m.volume for m in solids)
    # (and the ENU plane is tangent: the curvature changes the rest by a few 1e-6)
    np.testing.assert_allclose(volumes, np.array([640.0, 3000.0, 6000.0]) / areal, rtol=1e-5)
    assert all(m.is_winding_consistent for m in solids)


DATA = Path(__file__).resolve().parents[1] / "data" / "cityjson"


def test_real_lod2_samples_load_whole():
    """Two published samples (tests/data/SOURCES.md): Den Haag LoD2 solids with building
    parts (the file names no CRS; it is RD New + NAP) and one Rotterdam LoD2 building."""
    import trimesh

    dh = City.from_cityjson(DATA / "den_haag_DH_01_subs.city.json", crs="EPSG:7415")
    assert dh.load_report.loaded == 4 and dh.load_report.skipped == {}
    mesh = trimesh.Trimesh(dh.vertices_enu_m, dh.faces, process=True)
    assert mesh.is_watertight and mesh.volume > 0
    assert len(dh.footprints_enu_m) == 4
    assert np.all((dh.heights_m > 8.0) & (dh.heights_m < 10.0))  # two-storey houses
    rot = City.from_cityjson(DATA / "rotterdam_one.city.json")
    assert rot.load_report.loaded == 1
    assert rot.load_report.notes == (
        "1 surfaces without area were not triangulated",
    )  # the file's surface [8, 8, 18, 18] has no area
    assert rot.heights_m[0] == pytest.approx(15.311, abs=1e-3)
    # Straight down onto the roof is blocked; beside the building it is not.
    c = rot.footprints_enu_m[0].representative_point()
    rx = np.array([[c.x, c.y, 1.0], [c.x + 50.0, c.y, 1.0]])
    np.testing.assert_array_equal(rot.los_pairs(rx, rx + [0, 0, 100.0]), [False, True])


def _config(tmp_path: Path, city: Path) -> Path:
    """Receivers in the streets between the blocks, the house and the canopy (RD 5..55 m
    east, 12..28 m north of (X0, Y0))."""
    corners = [(5, 12), (55, 12), (55, 28), (5, 28)]
    lon, lat = _RD_TO_WGS84.transform([X0 + x for x, _ in corners], [Y0 + y for _, y in corners])
    roi = ", ".join(f"[{a:.8f}, {o:.8f}]" for a, o in zip(lat, lon, strict=True))
    path = tmp_path / "cj.toml"
    path.write_text(
        f'[city]\nsource = "{city}"\nmargin_m = 2.0\nroi_lla = [{roi}]\n[receivers]\ncount = 10\n'
    )
    return path


@pytest.mark.parametrize("name", ["delft.city.json", "delft.json"])
def test_city_source_detected_by_content(tmp_path, capsys, name):
    from hapsplan import cli

    config = _config(tmp_path, write_delft(tmp_path / name))
    assert cli.main(["evaluate", "--config", str(config), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["city"].startswith("cityjson:") and out["city_load"]["loaded"] == 4
    assert out["receivers"] == 10


@pytest.mark.parametrize(
    "overrides,problem",
    [
        ({"transform": None}, "has no valid transform"),
        (
            {"metadata": {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/999999"}},
            "names an unknown CRS EPSG:999999",
        ),
        ({"CityObjects": {}}, "has no CityObjects"),
    ],
)
def test_broken_cityjson_exits_2_from_the_cli(tmp_path, capsys, overrides, problem):
    from hapsplan import cli

    config = _config(tmp_path, write_delft(tmp_path / "bad.city.json", **overrides))
    assert cli.main(["evaluate", "--config", str(config)]) == 2
    err = capsys.readouterr().err.strip()
    assert problem in err and "bad.city.json" in err
    assert "\n" not in err and "Traceback" not in err
