"""Details the broader tests pass over: the area threshold of lon/lat footprints, the DEM
window's pixel range, the commonest other height key, the shipped model's origin and source,
and meshes handed on without processing."""

from __future__ import annotations

import json
import math

import numpy as np
import pyproj
import pytest
import shapely
from shapely import box

from hapsplan.city import City, load_geojson, load_wall_street
from hapsplan.city.extrude import MIN_FOOTPRINT_AREA_M2
from hapsplan.city.lonlat import has_area_lonlat, ring_has_area_lonlat
from hapsplan.city.mesh import read_mesh_file

_GEOD = pyproj.Geod(ellps="WGS84")


def _square_of_area(area_m2: float, lat: float, lon: float = 10.0) -> np.ndarray:
    """A closed lon/lat square whose geodesic area is ``area_m2`` (to 1e-6)."""
    side = math.sqrt(area_m2) / 111_320.0  # a first guess [deg], refined below
    for _ in range(3):
        ring = np.array([[lon, lat], [lon + side / math.cos(math.radians(lat)), lat],
                         [lon + side / math.cos(math.radians(lat)), lat + side],
                         [lon, lat + side], [lon, lat]])  # fmt: skip
        got = abs(_GEOD.polygon_area_perimeter(ring[:, 0], ring[:, 1])[0])
        side *= math.sqrt(area_m2 / got)
    return ring


@pytest.mark.parametrize("lat", [0.0, 60.0, -70.0])
def test_footprints_have_an_area_above_one_thousandth_of_a_square_metre(lat):
    assert MIN_FOOTPRINT_AREA_M2 == 1e-3
    small = _square_of_area(0.8e-3, lat)
    large = _square_of_area(1.25e-3, lat)
    assert not ring_has_area_lonlat(small) and ring_has_area_lonlat(large)
    # the same ring clockwise: the area is a magnitude
    assert ring_has_area_lonlat(large[::-1])
    got = has_area_lonlat(np.array([shapely.Polygon(small), shapely.Polygon(large)]))
    np.testing.assert_array_equal(got, [False, True])


def test_the_commonest_other_height_key_is_named(tmp_path):
    def feat(props, j):
        lon, lat = -74.0 + j * 3e-4, 40.7
        ring = [[lon, lat], [lon + 2e-4, lat], [lon + 2e-4, lat + 2e-4], [lon, lat + 2e-4]]
        geometry = {"type": "Polygon", "coordinates": [ring + ring[:1]]}
        return {"type": "Feature", "properties": props, "geometry": geometry}

    feats = [feat({"height": 5}, j) for j in range(3)] + [feat({"HEIGHT": 5}, 3)]
    path = tmp_path / "k.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    assert load_geojson(path).load_report.notes == (
        "no feature has a usable 'height_roof', but 3 have 'height': set [city] "
        'height_property = "height" (and height_units) to read it',
    )


def test_the_shipped_model_in_a_given_frame_with_its_own_source():
    origin = np.array([40.7080, -74.0110, 5.0])
    fs = load_wall_street(origin)
    np.testing.assert_array_equal(fs.origin_lla, origin)
    assert fs.source == (
        "embedded Wall Street model: lower_manhattan_nyc_oti_footprints_tall.geojson "
        "(NYC OTI / NYC Open Data, 650 buildings)"
    )
    city = City.wall_street(origin)
    np.testing.assert_array_equal(city.origin_lla, origin)
    assert city.source == fs.source


def test_meshes_are_handed_on_without_merging_vertices(tmp_path):
    # two triangles whose shared corners are written twice, as many exporters do
    path = tmp_path / "dup.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 4 6 5\n")
    v, f = read_mesh_file(path)
    assert v.shape == (6, 3) and f.shape == (2, 3)
    one = tmp_path / "one.obj"
    one.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    v, f = read_mesh_file(one)
    np.testing.assert_array_equal(f, [[0, 1, 2]])
    # two buildings sharing a wall: their corners stay separate vertices in to_trimesh
    city = City.from_footprints([box(0, 0, 10, 10), box(10, 0, 20, 10)], [5.0, 5.0],
                                [40.7, -74.0, 0.0])  # fmt: skip
    mesh = city.to_trimesh()
    np.testing.assert_array_equal(mesh.vertices, city.vertices_enu_m)
    np.testing.assert_array_equal(mesh.faces, city.faces)


def test_file_checks_and_the_origin_rule_by_hand(tmp_path):
    from hapsplan.city import CityError
    from hapsplan.city.files import check_file, check_origin, default_origin, parse_xml

    with pytest.raises(CityError) as exc:
        check_file(tmp_path / "no.osm")
    assert str(exc.value) == f"city file {tmp_path / 'no.osm'} does not exist"
    with pytest.raises(CityError) as exc:
        check_file(tmp_path)
    assert str(exc.value) == f"city file {tmp_path} is not a regular file"
    bad = tmp_path / "bad.xml"
    bad.write_text("<osm><node></osm>")
    with pytest.raises(CityError) as exc:
        parse_xml(bad)
    assert str(exc.value).startswith(f"city file {bad} is not well-formed XML (mismatched tag")
    evil = tmp_path / "evil.xml"
    evil.write_text('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY e "x">]><r>&e;</r>')
    with pytest.raises(CityError) as exc:
        parse_xml(evil)
    assert str(exc.value) == (
        f"city file {evil} was rejected because it uses forbidden XML constructs "
        "(EntitiesForbidden)"
    )
    good = tmp_path / "good.xml"
    good.write_text("<scene><a/></scene>")
    assert parse_xml(good).tag == "scene"
    lat, lon = np.array([40.0, 41.0, 40.5]), np.array([-74.0, -73.0, -75.0])
    np.testing.assert_array_equal(default_origin(lat, lon), [40.5, -74.0, 0.0])
    np.testing.assert_array_equal(check_origin([90, -180, -5], "x"), [90.0, -180.0, -5.0])
    assert check_origin((1, 2, 3), "x").dtype == np.float64
    for bad_origin in ([90.0001, 0, 0], [0, 0, np.nan], [0, 0], [[0, 0, 0], [0, 0, 0]]):
        with pytest.raises(CityError) as exc:
            check_origin(bad_origin, "x")
        assert str(exc.value) == "x: origin_lla must be finite (lat_deg, lon_deg, h_m)"
