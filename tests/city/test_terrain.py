"""The ground of a city: a sloped Mitsuba terrain scene and a sloped GeoTIFF DEM under a
footprint city, each written by the test; receivers on the slope, none under a roof or
near a wall, heights above the ground read as such, the terrain occluding low sources."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import shapely
from shapely import box

from hapsplan.city import City, CityError
from hapsplan.city.terrain import load_dem
from hapsplan.geodesy import enu_to_lla, lla_to_enu
from hapsplan.receivers import ReceiverError, place_csv_receivers, sample_street_receivers

ORIGIN = np.array([40.7066, -74.0098, 12.0])
# Mitsuba scene: terrain z = 20 + 0.08 x + 0.03 y (a 4.9 deg slope), 9 box buildings.
SLOPE = (20.0, 0.08, 0.03)
BLOCKS = [(cx, cy) for cx in (-80.0, 0.0, 80.0) for cy in (-80.0, 0.0, 80.0)]
HALF_SIDE_M = 15.0


def _terrain_z(x, y):
    c, a, b = SLOPE
    return c + a * np.asarray(x) + b * np.asarray(y)


def _write_ply(path, v, f):
    head = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    face = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"], face["i"] = 3, f
    path.write_bytes(head.encode() + np.asarray(v, "<f4").tobytes() + face.tobytes())


def _box_mesh(x0, y0, x1, y1, z0, z1):
    v = np.array([[x, y, z] for z in (z0, z1) for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))])
    f = [[4, 5, 6], [4, 6, 7]]  # roof
    for i in range(4):
        j = (i + 1) % 4
        f += [[i, j, j + 4], [i, j + 4, i + 4]]
    return v, np.array(f)


@pytest.fixture(scope="module")
def sloped_scene(tmp_path_factory):
    """A Mitsuba scene of a 400 m sloped terrain (20 m grid) and 9 boxes standing on it."""
    d = tmp_path_factory.mktemp("sloped")
    (d / "meshes").mkdir()
    g = np.arange(-200.0, 200.1, 20.0)
    gx, gy = np.meshgrid(g, g)
    v = np.column_stack([gx.ravel(), gy.ravel(), _terrain_z(gx, gy).ravel()])
    n = len(g)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, e = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:]
    f = np.vstack([np.column_stack([a, b, e.ravel()]), np.column_stack([a, e.ravel(), c])])
    _write_ply(d / "meshes" / "terrain.ply", v, f)
    shapes = ['<shape type="ply" id="mesh-terrain"><string name="filename" '
              'value="meshes/terrain.ply"/></shape>']  # fmt: skip
    for k, (cx, cy) in enumerate(BLOCKS):
        x0, y0, x1, y1 = cx - HALF_SIDE_M, cy - HALF_SIDE_M, cx + HALF_SIDE_M, cy + HALF_SIDE_M
        base = float(np.min(_terrain_z([x0, x1, x1, x0], [y0, y0, y1, y1])))
        bv, bf = _box_mesh(x0, y0, x1, y1, base, base + 15.0 + 3.0 * k)
        _write_ply(d / "meshes" / f"building_{k}.ply", bv, bf)
        shapes.append(
            f'<shape type="ply" id="mesh-building_{k}"><string name="filename" '
            f'value="meshes/building_{k}.ply"/></shape>'
        )
    xml = d / "scene.xml"
    xml.write_text('<scene version="2.1.0">' + "".join(shapes) + "</scene>")
    return xml


def _box_distance(xy):
    """Horizontal distance of each point to the nearest of the 9 box footprints [m]."""
    fps = [box(cx - HALF_SIDE_M, cy - HALF_SIDE_M, cx + HALF_SIDE_M, cy + HALF_SIDE_M)
           for cx, cy in BLOCKS]  # fmt: skip
    return shapely.distance(shapely.points(xy)[:, None], np.array(fps)[None, :]).min(axis=1)


def test_mitsuba_terrain_is_ground_and_receivers_stand_on_the_slope(sloped_scene):
    city = City.from_mitsuba(sloped_scene, ORIGIN)
    assert city.has_ground and city.ground_face.sum() == 2 * 20 * 20
    assert len(city.footprints_enu_m) == 9  # the terrain is no building
    assert city.load_report.loaded == 9
    assert "1 ground/terrain shape(s) kept as ground" in city.load_report.notes
    roi = box(-95, -95, 95, 95)
    rx = sample_street_receivers(city, 400, roi, clearance_m=2.0, height_m=1.5, margin_m=0.0)
    assert rx.shape == (400, 3)
    # On the ground surface plus the antenna height (float32 PLY vertices: ~1e-5 m).
    np.testing.assert_allclose(rx[:, 2], _terrain_z(rx[:, 0], rx[:, 1]) + 1.5, atol=1e-4)
    # None under a roof and none within the clearance of a wall.
    assert _box_distance(rx[:, :2]).min() >= 2.0
    # Spread over the whole slope (ground 15 m lower at the west edge than at the east).
    assert rx[:, 0].min() < -85 and rx[:, 0].max() > 85
    assert np.array_equal(
        rx, sample_street_receivers(city, 400, roi, clearance_m=2.0, height_m=1.5, margin_m=0.0)
    )


def test_mesh_receivers_keep_clearance_without_footprints(sloped_scene):
    # A mesh too large for derived footprints: clearance from the building triangles; a
    # larger clearance moves every receiver at least that far from the walls.
    city = dataclasses.replace(
        City.from_mitsuba(sloped_scene, ORIGIN), footprints_enu_m=(), base_m=[], heights_m=[]
    )
    rx = sample_street_receivers(
        city, 300, box(-95, -95, 95, 95), clearance_m=12.0, margin_m=0.0, seed=4
    )
    d = _box_distance(rx[:, :2])
    assert d.min() >= 12.0 and d.min() < 13.0


def test_terrain_occludes_a_low_source_uphill(sloped_scene):
    city = City.from_mitsuba(sloped_scene, ORIGIN)
    rx = np.array([[150.0, -190.0, float(_terrain_z(150.0, -190.0)) + 1.5]])
    # Up the 4.9 deg slope, east of every building: 1 deg runs into the terrain within
    # 25 m, 10 deg is free.
    az = np.arctan2(0.08, 0.03)  # the steepest ascent direction, 69 deg from north
    srcs = []
    for el in (1.0, 10.0):
        e = np.radians(el)
        u = np.array([np.cos(e) * np.sin(az), np.cos(e) * np.cos(az), np.sin(e)])
        srcs.append(rx[0] + 2e4 * u)
    los = city.los(rx, np.array(srcs))[0]
    assert not los[0] and los[1]
    # Far from any building: without the terrain the low source would be in view.
    buildings = City.from_footprints([box(500, 500, 510, 510)], [10.0], ORIGIN)
    assert buildings.los(rx, np.array(srcs))[0].all()


def test_csv_heights_on_the_slope_ground_and_ellipsoid(sloped_scene, tmp_path):
    city = City.from_mitsuba(sloped_scene, ORIGIN)
    xy = np.array([[-120.0, -40.0], [40.0, 120.0], [130.0, -130.0]])
    ground = _terrain_z(xy[:, 0], xy[:, 1])
    lla_ground = enu_to_lla(np.column_stack([xy, np.zeros(3)]), city.origin_lla)
    abs_enu = np.column_stack([xy, ground + 1.5])
    lla_abs = enu_to_lla(abs_enu, city.origin_lla)

    def rows(lla, h):
        body = (f"{a:.10f},{b:.10f},{c:.6f}\n" for (a, b, _), c in zip(lla, h, strict=True))
        return "lat_deg,lon_deg,height_m\n" + "".join(body)

    (tmp_path / "ground.csv").write_text(rows(lla_ground, [1.5] * 3))
    (tmp_path / "abs.csv").write_text(rows(lla_abs, lla_abs[:, 2]))
    on_ground = place_csv_receivers(tmp_path / "ground.csv", city).rx_enu_m
    absolute = place_csv_receivers(
        tmp_path / "abs.csv", city, height_reference="ellipsoid"
    ).rx_enu_m
    np.testing.assert_allclose(on_ground, abs_enu, atol=1e-3)
    np.testing.assert_allclose(absolute, abs_enu, atol=1e-3)
    # The absolute file read as heights above ground would float 20-40 m up: not allowed
    # to pass unnoticed as the same receivers.
    misread = place_csv_receivers(tmp_path / "abs.csv", city).rx_enu_m
    assert np.all(misread[:, 2] - abs_enu[:, 2] > 10.0)
    # Below the terrain: refused naming the line.
    (tmp_path / "under.csv").write_text(rows(lla_abs, lla_abs[:, 2] - [0, 3.0, 0]))
    with pytest.raises(ReceiverError, match="line 3 is below the ground surface"):
        place_csv_receivers(tmp_path / "under.csv", city, height_reference="ellipsoid")
    # Inside building 4 (the central box): refused, or dropped and counted.
    inside = enu_to_lla(np.array([[0.0, 0.0, _terrain_z(0.0, 0.0) + 1.5]]), city.origin_lla)
    (tmp_path / "in.csv").write_text(
        rows(np.vstack([lla_abs, inside]), [*lla_abs[:, 2], inside[0, 2]])
    )
    with pytest.raises(ReceiverError, match="line 5 is inside a building"):
        place_csv_receivers(tmp_path / "in.csv", city, height_reference="ellipsoid")
    (tmp_path / "in_g.csv").write_text(rows(np.vstack([lla_ground, inside]), [1.5] * 4))
    dropped = place_csv_receivers(tmp_path / "in_g.csv", city, on_invalid="drop")
    assert dropped.dropped == 1 and "line 5 is inside a building" in dropped.first_dropped
    np.testing.assert_allclose(dropped.rx_enu_m, abs_enu, atol=1e-3)
    # Off the terrain's edge there is no ground to stand on.
    far = enu_to_lla(np.array([[400.0, 0.0, 0.0]]), city.origin_lla)
    (tmp_path / "far.csv").write_text(rows(far, [1.5]))
    with pytest.raises(ReceiverError, match="line 2 is not over the ground surface"):
        place_csv_receivers(tmp_path / "far.csv", city)


# ----------------------------------------------------------------- GeoTIFF DEM


DEM_CRS = "EPSG:32618"  # UTM zone 18N
DEM_SLOPE = (10.0, 0.05, -0.02)  # elevation = c + a (x - x0) + b (y - y0) in UTM metres


def _utm(lla):
    from pyproj import Transformer

    t = Transformer.from_crs("EPSG:4326", DEM_CRS, always_xy=True)
    return np.column_stack(t.transform(lla[:, 1], lla[:, 0]))


def _dem_elevation(lla, x0y0):
    c, a, b = DEM_SLOPE
    xy = _utm(lla) - x0y0
    return c + a * xy[:, 0] + b * xy[:, 1]


@pytest.fixture(scope="module")
def dem(tmp_path_factory):
    """A 5 m GeoTIFF in UTM 18N, 800 m square about the origin, sloped 3 deg."""
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import from_origin

    x0y0 = _utm(ORIGIN[None, :])[0]
    res, half = 5.0, 400.0
    n = int(2 * half / res)
    west, north = x0y0[0] - half, x0y0[1] + half
    xs = west + res * (np.arange(n) + 0.5)
    ys = north - res * (np.arange(n) + 0.5)
    gx, gy = np.meshgrid(xs - x0y0[0], ys - x0y0[1])
    c, a, b = DEM_SLOPE
    z = (c + a * gx + b * gy).astype(np.float32)
    path = tmp_path_factory.mktemp("dem") / "dem.tif"
    with rasterio.open(
        path, "w", driver="GTiff", height=n, width=n, count=1, dtype="float32",
        crs=DEM_CRS, transform=from_origin(west, north, res, res), nodata=-9999.0,
    ) as ds:  # fmt: skip
        ds.write(z, 1)
    return path, x0y0


FOOTPRINTS = [box(-60, -40, -20, 0), box(10, 10, 50, 30), box(-30, 40, 0, 90)]


def _expected_up(xy, x0y0):
    """ENU up of the DEM surface at ENU points, computed through pyproj independently."""
    lla = enu_to_lla(np.column_stack([xy, np.zeros(len(xy))]), ORIGIN)
    lla[:, 2] = _dem_elevation(lla, x0y0)
    return lla_to_enu(lla, ORIGIN)[:, 2]


def test_dem_city_buildings_stand_on_the_lowest_ground(dem):
    path, x0y0 = dem
    flat = City.from_footprints(FOOTPRINTS, [20.0, 30.0, 40.0], ORIGIN)
    city = flat.on_terrain(load_dem(path, ORIGIN, bounds_enu_m=(-300, -300, 300, 300)))
    assert city.prismatic and city.has_ground
    for k, fp in enumerate(FOOTPRINTS):
        corners = np.asarray(fp.exterior.coords)[:-1]
        expected = _expected_up(corners, x0y0).min()  # a plane's minimum is at a corner
        assert city.base_m[k] == pytest.approx(expected, abs=2e-3)
        assert city.heights_m[k] == flat.heights_m[k]
    assert "standing on dem:" in city.source


def test_dem_city_receivers_on_the_ground_and_off_the_buildings(dem):
    path, x0y0 = dem
    city = City.from_footprints(FOOTPRINTS, [20.0, 30.0, 40.0], ORIGIN).on_terrain(
        load_dem(path, ORIGIN, bounds_enu_m=(-300, -300, 300, 300))
    )
    rx = sample_street_receivers(city, 300, box(-60, -40, 50, 90), margin_m=0.0)
    np.testing.assert_allclose(rx[:, 2], _expected_up(rx[:, :2], x0y0) + 1.5, atol=2e-3)
    d = shapely.distance(shapely.points(rx[:, :2])[:, None], np.array(FOOTPRINTS)[None, :])
    assert d.min() >= 2.0
    # Flat ground sits at 0 m; this ground runs 10 m +- 7 m, so a flat reading would fail.
    assert np.ptp(rx[:, 2]) > 5.0


def test_dem_scenario_from_toml(dem, tmp_path):
    from hapsplan.scenario import Scenario

    path, x0y0 = dem
    ll = [enu_to_lla(np.column_stack([np.asarray(fp.exterior.coords), np.zeros(5)]), ORIGIN)
          for fp in FOOTPRINTS]  # fmt: skip
    features = [
        {
            "type": "Feature",
            "properties": {"height_roof": h},
            "geometry": {"type": "Polygon", "coordinates": [ring[:, [1, 0]].tolist()]},
        }
        for ring, h in zip(ll, (20.0, 30.0, 40.0), strict=True)
    ]
    (tmp_path / "city.geojson").write_text(
        json.dumps({"type": "FeatureCollection", "features": features})
    )
    (tmp_path / "run.toml").write_text(
        '[city]\nsource = "city.geojson"\nheight_units = "m"\nground_property = ""\n'
        f'terrain = "{path}"\norigin_lla = {[float(x) for x in ORIGIN]}\n'
        "roi_lla = " + json.dumps(enu_to_lla(np.array(
            [[-59, -39, 0], [49, -39, 0], [49, 89, 0], [-59, 89, 0]]), ORIGIN
        )[:, :2].tolist()) + "\nmargin_m = 0\n[receivers]\ncount = 50\n"
    )  # fmt: skip
    scenario = Scenario.from_toml(tmp_path / "run.toml")
    rx = scenario.receivers_enu_m
    np.testing.assert_allclose(rx[:, 2], _expected_up(rx[:, :2], x0y0) + 1.5, atol=2e-3)
    assert scenario.city.has_ground


def test_dem_errors_are_one_sentence(tmp_path, dem, one_sentence):
    path, _ = dem
    with pytest.raises(CityError, match="does not exist") as exc:
        load_dem(tmp_path / "none.tif", ORIGIN)
    one_sentence(exc, "none.tif")
    (tmp_path / "bad.tif").write_text("not a raster")
    with pytest.raises(CityError, match="could not be read as a DEM") as exc:
        load_dem(tmp_path / "bad.tif", ORIGIN)
    one_sentence(exc, "bad.tif")
    far = City.from_footprints([box(5000, 5000, 5020, 5020)], [10.0], ORIGIN)
    with pytest.raises(CityError, match="does not reach under building 0") as exc:
        far.on_terrain(load_dem(path, ORIGIN))
    one_sentence(exc, "dem.tif")
