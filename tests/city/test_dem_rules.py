"""DEM triangulation, ground triangles, ground heights and building bases by hand.

Each raster is written here with rasterio; node positions are checked against pyproj (the
raster's CRS to WGS-84, then the topocentric frame), heights against the plane of each
triangle worked out by hand, and every refusal against its whole sentence.
"""

from __future__ import annotations

import math

import numpy as np
import pyproj
import pytest
import shapely
from shapely import box

from hapsplan.city import CityError
from hapsplan.city.terrain import (
    GROUND_BAND_M,
    GroundModel,
    TerrainMesh,
    footprint_base_m,
    ground_faces,
    load_dem,
)

rasterio = pytest.importorskip("rasterio")

ORIGIN = np.array([40.7066, -74.0098, 3.0])
CRS = "EPSG:32618"  # UTM 18N
RES = 5.0


def _origin_utm() -> tuple[float, float]:
    t = pyproj.Transformer.from_crs("EPSG:4326", CRS, always_xy=True)
    return t.transform(ORIGIN[1], ORIGIN[0])


def _write(path, z, *, west=None, north=None, nodata=-9999.0, crs=CRS):
    from rasterio.transform import from_origin

    x0, y0 = _origin_utm()
    west = x0 - 7.5 if west is None else west
    north = y0 + 7.5 if north is None else north
    z = np.asarray(z, dtype=np.float32)
    kw = {"crs": crs} if crs else {}
    with rasterio.open(
        path, "w", driver="GTiff", height=z.shape[0], width=z.shape[1], count=1,
        dtype="float32", transform=from_origin(west, north, RES, RES), nodata=nodata, **kw,
    ) as ds:  # fmt: skip
        ds.write(z, 1)
    return path, west, north


def _topo(lat, lon, h):
    lat0, lon0, h0 = (float(x) for x in ORIGIN)
    tr = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84 "
        f"+lat_0={lat0} +lon_0={lon0} +h_0={h0}"
    )
    return np.column_stack(
        tr.transform(np.radians(lon), np.radians(lat), np.asarray(h, float), radians=True)
    )


def test_every_pixel_centre_is_a_node_and_every_square_two_upward_triangles(tmp_path):
    z = np.arange(12, dtype=float).reshape(3, 4) + 10.0  # 3 rows (north to south), 4 columns
    path, west, north = _write(tmp_path / "d.tif", z)
    t = load_dem(path, ORIGIN)
    assert isinstance(t, TerrainMesh)
    assert t.source == f"dem:{path} (EPSG:32618, 3 x 4 nodes, stride 1)"
    assert t.faces.shape == (2 * 2 * 3, 3) and t.faces.dtype == np.int64
    # the nodes: pixel centres in UTM, through pyproj to lon/lat, elevation as the height
    cols, rows = np.meshgrid(np.arange(4) + 0.5, np.arange(3) + 0.5)
    x, y = west + RES * cols.ravel(), north - RES * rows.ravel()
    lon, lat = pyproj.Transformer.from_crs(CRS, "EPSG:4326", always_xy=True).transform(x, y)
    expected = _topo(lat, lon, z.ravel())
    np.testing.assert_allclose(t.vertices_enu_m, expected, rtol=0, atol=1e-6)
    tri = t.vertices_enu_m[t.faces]
    normal_z = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2]
    assert np.all(normal_z > 0)  # counter-clockwise seen from above
    # the triangles tile the 10 m x 15 m hull of the nodes once
    area = 0.5 * np.sum(normal_z)
    assert area == pytest.approx(2 * RES * 3 * RES, rel=1e-3)
    np.testing.assert_array_equal(t.origin_lla, ORIGIN)


def test_no_data_leaves_holes_and_a_stride_thins_the_grid(tmp_path):
    z = np.full((3, 4), 5.0)
    z[0, 0] = -9999.0  # the nodata value: the one square touching it goes
    z[2, 3] = np.nan  # not finite: likewise
    t = load_dem(_write(tmp_path / "h.tif", z)[0], ORIGIN)
    assert len(t.faces) == 12 - 2 - 2
    assert len(t.vertices_enu_m) == 12 - 2  # the two invalid nodes are in no triangle
    np.testing.assert_allclose(t.vertices_enu_m[:, 2], 5.0 - 3.0, atol=1e-3)
    big = np.add.outer(np.arange(9.0), np.arange(9.0))  # 81 nodes, z = row + col
    thin = load_dem(_write(tmp_path / "b.tif", big)[0], ORIGIN, max_nodes=20)
    # stride ceil(sqrt(81 / 20)) = 3: rows and columns 0, 3, 6
    assert thin.source.endswith("(EPSG:32618, 3 x 3 nodes, stride 3)")
    assert len(thin.faces) == 2 * 2 * 2
    got = sorted(np.round(thin.vertices_enu_m[:, 2] + 3.0).astype(int))
    assert got == sorted(r + c for r in (0, 3, 6) for c in (0, 3, 6))
    exact = load_dem(_write(tmp_path / "e.tif", big)[0], ORIGIN, max_nodes=81)
    assert exact.source.endswith("9 x 9 nodes, stride 1)")
    assert "stride 2" in load_dem(tmp_path / "e.tif", ORIGIN, max_nodes=80).source


def test_a_window_reads_the_box_and_one_pixel_more(tmp_path):
    x0, y0 = _origin_utm()
    z = np.zeros((40, 40))
    path, *_ = _write(tmp_path / "w.tif", z, west=x0 - 100.0, north=y0 + 100.0)
    t = load_dem(path, ORIGIN, bounds_enu_m=(-12.0, -8.0, 14.0, 6.0))
    e, n = t.vertices_enu_m[:, 0], t.vertices_enu_m[:, 1]
    # the nodes cover the box, and reach at most two pixels (one, plus the rounding) beyond
    assert e.min() < -12.0 and e.max() > 14.0 and n.min() < -8.0 and n.max() > 6.0
    assert e.min() > -12.0 - 2.5 * RES and e.max() < 14.0 + 2.5 * RES
    assert n.min() > -8.0 - 2.5 * RES and n.max() < 6.0 + 2.5 * RES
    with pytest.raises(CityError) as exc:
        load_dem(path, ORIGIN, bounds_enu_m=(5000.0, 5000.0, 5100.0, 5100.0))
    assert str(exc.value) == f"terrain file {path} does not cover the city"


def test_dem_refusals_are_exact_sentences(tmp_path):
    path, *_ = _write(tmp_path / "row.tif", np.zeros((1, 5)))
    with pytest.raises(CityError) as exc:
        load_dem(path, ORIGIN)
    assert str(exc.value) == f"terrain file {path} has fewer than 2 x 2 pixels over the city"
    z = np.full((3, 3), -9999.0)
    z[0, 0] = z[2, 2] = 1.0
    path, *_ = _write(tmp_path / "sparse.tif", z)
    with pytest.raises(CityError) as exc:
        load_dem(path, ORIGIN)
    assert str(exc.value) == f"terrain file {path} has no square of valid pixels over the city"
    path, *_ = _write(tmp_path / "nocrs.tif", np.zeros((3, 3)), crs=None)
    with pytest.raises(CityError) as exc:
        load_dem(path, ORIGIN)
    assert str(exc.value) == f"terrain file {path} has no coordinate reference system"
    with pytest.raises(CityError) as exc:
        load_dem(path, [95.0, 0.0, 0.0])
    assert str(exc.value) == (
        f"terrain file {path}: origin_lla must be finite (lat_deg, lon_deg, h_m)"
    )
    with pytest.raises(CityError) as exc:
        load_dem(tmp_path, ORIGIN)
    assert str(exc.value) == f"terrain file {tmp_path} does not exist"


# ------------------------------------------------------------------ ground and bases


def _plane_mesh(c=2.0, a=0.1, b=-0.05, half=50.0):
    """Two triangles of the plane z = c + a x + b y over a square."""
    xy = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    v = np.column_stack([xy, c + a * xy[:, 0] + b * xy[:, 1]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def test_ground_height_is_the_plane_under_each_point_and_nan_outside():
    v, f = _plane_mesh()
    g = GroundModel(v, f, [True, True])
    xy = np.array([[0.0, 0.0], [10.0, -20.0], [-49.0, 49.0], [37.3, 12.1], [60.0, 0.0]])
    expected = 2.0 + 0.1 * xy[:, 0] - 0.05 * xy[:, 1]
    got = g.ground_height_m(xy)
    np.testing.assert_allclose(got[:4], expected[:4], rtol=0, atol=1e-12)
    assert np.isnan(got[4])
    assert g.has_ground and g.top_m == pytest.approx(2.0 + 5.0 + 2.5 + 10.0)
    assert g.ground_height_m(np.zeros((0, 2))).shape == (0,)
    none = GroundModel(v, f, [False, False])
    assert not none.has_ground and np.isnan(none.ground_height_m([[0.0, 0.0]])).all()


def test_the_highest_ground_under_a_point_and_roofs_above_it():
    low, f = _plane_mesh(c=0.0, a=0.0, b=0.0)
    high, _ = _plane_mesh(c=5.0, a=0.0, b=0.0, half=10.0)
    roof = np.array([[20.0, 20.0, 30.0], [40.0, 20.0, 30.0], [20.0, 40.0, 30.0]])
    v = np.vstack([low, high, roof])
    faces = np.vstack([f, f + 4, [[8, 9, 10]]])
    g = GroundModel(v, faces, [True, True, True, True, False])
    np.testing.assert_allclose(g.ground_height_m([[0.0, 0.0], [30.0, 0.0]]), [5.0, 0.0])
    above = g.building_above([[25.0, 25.0, 1.0], [25.0, 25.0, 31.0], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(above, [True, False, False])
    assert g.building_above(np.zeros((0, 3))).shape == (0,)
    one = g.building_above([25.0, 25.0, 1.0])
    assert one.dtype == bool and one.tolist() == [True]
    bare = GroundModel(low, f, [True, True])
    none = bare.building_above([[0.0, 0.0, -1.0]])
    assert none.dtype == bool and none.tolist() == [False]


def test_ground_triangles_are_named_or_flat_and_low():
    # five triangles: flat at 0, tilted 5 deg at 0, tilted 15 deg at 0, flat at exactly the
    # band's top, flat just above it
    def tri(z0, slope_deg, dx):
        s = math.tan(math.radians(slope_deg))
        return [[dx, 0.0, z0], [dx + 1.0, 0.0, z0 + s], [dx, 1.0, z0]]

    t = [tri(0.0, 0.0, 0), tri(0.0, 5.0, 2), tri(0.0, 15.0, 4), tri(GROUND_BAND_M, 0.0, 6),
         tri(GROUND_BAND_M + 0.01, 0.0, 8), tri(50.0, 0.0, 10)]  # fmt: skip
    v = np.array(t, dtype=float).reshape(-1, 3)
    f = np.arange(len(v)).reshape(-1, 3)
    named = np.array([False, False, False, False, False, True])
    assert GROUND_BAND_M == 1.0
    np.testing.assert_array_equal(ground_faces(v, f, named), [True, True, False, True, False, True])
    assert ground_faces(v, np.zeros((0, 3), int), np.zeros(0, bool)).shape == (0,)


def _sunken_plane():
    """The plane z = 10 + 0.1 x on a 10 m grid from -20 to 20 m, its node at (0, 0) pushed
    4 m down: the terrain mesh and its ground model."""
    xs = np.arange(-20.0, 21.0, 10.0)
    gx, gy = np.meshgrid(xs, xs)
    z = 10.0 + 0.1 * gx
    z[2, 2] -= 4.0  # the node at (0, 0)
    v = np.column_stack([gx.ravel(), gy.ravel(), z.ravel()])
    idx = np.arange(25).reshape(5, 5)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    f = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    return TerrainMesh(v, f, ORIGIN, "plane"), GroundModel(v, f, np.ones(len(f), bool))


def test_a_building_stands_on_the_lowest_terrain_under_it():
    # the sunken node lies inside the first footprint
    terrain, ground = _sunken_plane()
    fps = [box(-3, -3, 3, 3), box(12, -2, 18, 2), box(100, 100, 110, 110)]
    base = footprint_base_m(fps, ground, terrain)
    assert base[0] == pytest.approx(6.0, abs=1e-12)  # the sunken node inside
    assert base[1] == pytest.approx(10.0 + 0.1 * 12, abs=1e-12)  # its west corners
    assert np.isnan(base[2])  # no terrain under it


def _pixel_range(bounds_enu, west, north, n_px):
    """The pixel columns and rows a window over ``bounds_enu`` holds: those the box's UTM
    bounding box touches, one more on each side, within the raster (pyproj throughout)."""
    lat0, lon0, h0 = (float(x) for x in ORIGIN)
    topo = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84 "
        f"+lat_0={lat0} +lon_0={lon0} +h_0={h0}"
    )
    e0, n0, e1, n1 = bounds_enu
    e, n = np.array([e0, e1, e1, e0]), np.array([n0, n0, n1, n1])
    lon, lat, _ = topo.transform(e, n, np.zeros(4), direction="INVERSE", radians=True)
    x, y = pyproj.Transformer.from_crs("EPSG:4326", CRS, always_xy=True).transform(
        np.degrees(lon), np.degrees(lat)
    )
    c0 = max(0, math.floor((min(x) - west) / RES) - 1)
    c1 = min(n_px, math.ceil((max(x) - west) / RES) + 1)
    r0 = max(0, math.floor((north - max(y)) / RES) - 1)
    r1 = min(n_px, math.ceil((north - min(y)) / RES) + 1)
    return c1 - c0, r1 - r0, west + RES * (c0 + 0.5), north - RES * (r0 + 0.5)


@pytest.mark.parametrize(
    "bounds", [(-12.0, -8.0, 14.0, 6.0), (-130.0, -3.0, -90.0, 140.0), (-95.0, 95.0, 10.0, 99.0)]
)
def test_the_window_holds_exactly_the_touched_pixels_and_one_more(tmp_path, bounds):
    x0, y0 = _origin_utm()
    west, north = x0 - 100.0, y0 + 100.0
    z = np.add.outer(np.arange(40.0), 100.0 * np.arange(40.0))  # z = row + 100 col
    path, *_ = _write(tmp_path / "w.tif", z, west=west, north=north)
    t = load_dem(path, ORIGIN, bounds_enu_m=bounds)
    nc, nr, x_first, y_first = _pixel_range(bounds, west, north, 40)
    assert t.source.endswith(f"(EPSG:32618, {nr} x {nc} nodes, stride 1)")
    # the first node is the window's north-west pixel: its elevation names its row and column
    col, row = round((x_first - west) / RES - 0.5), round((north - y_first) / RES - 0.5)
    assert t.vertices_enu_m[0, 2] + ORIGIN[2] == pytest.approx(row + 100.0 * col, abs=0.01)


def test_only_terrain_nodes_inside_a_footprint_lower_its_base():
    terrain, ground = _sunken_plane()
    # a triangle whose bounding box holds the sunken node but which does not (x + y >= 1)
    tri = shapely.Polygon([(-5, 6), (6, 6), (6, -5)])
    # a footprint half beyond the terrain's east edge (x = 20): its western half stands on it
    half = box(15, 5, 25, 8)
    base = footprint_base_m([tri, half], ground, terrain)
    # its corners by hand: (-5, 6) 9.5, (6, 6) on the diagonal from the sunken node (6 m)
    # to (10, 10) (11 m): 9.0, (6, -5) 10.6; no terrain node lies inside it
    assert base[0] == pytest.approx(9.0, abs=1e-9)
    assert base[1] == pytest.approx(10.0 + 0.1 * 15, abs=1e-12)


def test_one_point_over_one_ground_triangle():
    v = np.array([[0.0, 0.0, 1.0], [10.0, 0.0, 2.0], [0.0, 10.0, 3.0]])
    g = GroundModel(v, [[0, 1, 2]], [True])
    # the plane through the three corners: z = 1 + 0.1 x + 0.2 y
    np.testing.assert_allclose(g.ground_height_m([2.0, 3.0]), [1.0 + 0.2 + 0.6], atol=1e-12)
    np.testing.assert_allclose(g.ground_height_m([[2.0, 3.0], [1.0, 1.0]]), [1.8, 1.3], atol=1e-12)
    assert g.top_m == 13.0
    empty = GroundModel(np.zeros((0, 3)), np.zeros((0, 3), int), np.zeros(0, bool))
    assert empty.top_m == 0.0 and not empty.has_ground


@pytest.mark.parametrize("slope_deg,flat", [(9.5, True), (10.5, False)])
def test_one_ground_triangle_either_side_of_the_10_degree_limit(slope_deg, flat):
    s = math.tan(math.radians(slope_deg))
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, s], [0.0, 1.0, 0.0]])
    got = ground_faces(v, np.array([[0, 1, 2]]), np.array([False]))
    assert got.tolist() == [flat]


def test_a_rotated_raster_puts_each_pixel_centre_where_its_geotransform_says(tmp_path):
    """A geotransform with rotation terms (``b``, ``d`` non-zero: rows and columns not
    along east and north): each node is the pixel centre ``(a c + b r + c0, d c + e r +
    f0)`` in the raster's CRS, through pyproj to the city frame."""
    from affine import Affine

    x0, y0 = _origin_utm()
    transform = (
        Affine.translation(x0 - 8.0, y0 + 9.0) * Affine.rotation(-30.0) * Affine.scale(RES, -RES)
    )
    assert transform.b != 0.0 and transform.d != 0.0
    z = np.arange(12, dtype=np.float32).reshape(3, 4) + 20.0
    path = tmp_path / "rot.tif"
    with rasterio.open(
        path, "w", driver="GTiff", height=3, width=4, count=1, dtype="float32",
        transform=transform, crs=CRS, nodata=-9999.0,
    ) as ds:  # fmt: skip
        ds.write(z, 1)
    t = load_dem(path, ORIGIN)
    cols, rows = np.meshgrid(np.arange(4) + 0.5, np.arange(3) + 0.5)
    c, r = cols.ravel(), rows.ravel()
    x = transform.a * c + transform.b * r + transform.c
    y = transform.d * c + transform.e * r + transform.f
    lon, lat = pyproj.Transformer.from_crs(CRS, "EPSG:4326", always_xy=True).transform(x, y)
    np.testing.assert_allclose(t.vertices_enu_m, _topo(lat, lon, z.ravel()), rtol=0, atol=1e-6)


def test_two_by_two_pixels_are_enough(tmp_path):
    """The smallest raster read: one square of four nodes, two triangles."""
    path, *_ = _write(tmp_path / "two.tif", [[1.0, 2.0], [3.0, 4.0]])
    t = load_dem(path, ORIGIN)
    assert t.vertices_enu_m.shape == (4, 3) and t.faces.shape == (2, 3)
    for shape in ((1, 2), (2, 1)):
        path, *_ = _write(tmp_path / f"{shape}.tif", np.zeros(shape))
        with pytest.raises(CityError, match="has fewer than 2 x 2 pixels over the city"):
            load_dem(path, ORIGIN)
