"""GeoJSON loading rule by rule: units, grounds, rings, notes, frames and exact sentences.

Each file is written here; lengths are checked against the foot of 0.3048 m, positions
against pyproj's topocentric conversion, and every refusal against its whole sentence.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyproj
import pytest

from hapsplan.city import City, CityError, load_geojson, load_itu_p1410

FT = 0.3048
LAT0, LON0 = 40.70, -74.01
D = 2e-4  # ~22 m north, ~17 m east


def _ring(i: int, j: int, n: float = 1.0) -> list[list[float]]:
    lat, lon = LAT0 + i * D, LON0 + j * D
    return [[lon, lat], [lon + n * D, lat], [lon + n * D, lat + n * D], [lon, lat + n * D],
            [lon, lat]]  # fmt: skip


def _feature(props, coords, kind="Polygon") -> dict:
    geometry = {"type": kind, "coordinates": coords}
    return {"type": "Feature", "properties": props, "geometry": geometry}


def _write(path: Path, features, single: bool = False) -> Path:
    doc = features[0] if single else {"type": "FeatureCollection", "features": features}
    path.write_text(json.dumps(doc))
    return path


def test_units_grounds_and_defaults_of_each_feature(tmp_path):
    feats = [
        _feature({"height_roof": "100", "ground_elevation": "10"}, [_ring(0, 0)]),
        _feature({"height_roof": 50, "ground_elevation": None}, [_ring(0, 3)]),
        _feature({"building:levels": "2", "roof:levels": "1"}, [_ring(0, 6)]),
        _feature({"building": "garage"}, [_ring(0, 9)]),
        _feature(None, [_ring(0, 12)]),
        _feature(["not", "a", "dict"], [_ring(0, 15)]),
    ]
    path = _write(tmp_path / "u.geojson", feats)
    fs = load_geojson(path)
    np.testing.assert_allclose(fs.heights_m, [100 * FT, 50 * FT, 9.0, 3.0, 9.0, 9.0], atol=1e-12)
    rep = fs.load_report
    assert (rep.loaded, rep.heights_from_tag, rep.heights_from_levels, rep.heights_assumed) == (
        6, 2, 1, 3)  # fmt: skip
    # ENU up of the first corner, ~130 m from the origin: below 10 ft by d^2 / 2R ~ 1.4 mm
    assert fs.base_m[0] == pytest.approx(10 * FT - 1.4e-3, abs=3e-4)
    assert abs(fs.base_m[1]) < 3e-3
    assert fs.source == f"geojson:{path} (6 buildings)"
    metres = load_geojson(path, units="m", metres_per_level=4.0, levels_by_type={})
    np.testing.assert_allclose(metres.heights_m, [100, 50, 12, 9, 9, 9], atol=1e-12)
    assert metres.base_m[0] == pytest.approx(10.0 - 1.4e-3, abs=3e-4)
    flat = load_geojson(path, ground_property=None)
    assert np.all(np.abs(flat.base_m) < 3e-3)
    other = load_geojson(path, height_property="h", default_height_m=None)
    assert other.load_report.loaded == 2  # the storeys and the garage
    assert other.load_report.skipped == {"no h or building:levels (no default height)": 4}


def test_the_classmethod_passes_every_option_on(tmp_path):
    feats = [
        _feature({"building:levels": "2", "h": "30", "g": "2"}, [_ring(0, 0)]),
        _feature({"building": "house"}, [_ring(0, 3)]),
    ]
    path = _write(tmp_path / "c.geojson", feats)
    city = City.from_geojson(
        path,
        [LAT0, LON0, 0.0],
        height_property="h",
        ground_property="g",
        units="m",
        metres_per_level=4.0,
        default_height_m=5.0,
        levels_by_type={"house": 3},
    )
    np.testing.assert_allclose(city.heights_m, [30.0, 12.0], atol=1e-12)
    assert city.base_m[0] == pytest.approx(2.0, abs=1e-6)  # its first corner is the origin
    np.testing.assert_array_equal(city.origin_lla, [LAT0, LON0, 0.0])
    levels = City.from_geojson(path, height_property="none", metres_per_level=4.0)
    np.testing.assert_allclose(levels.heights_m, [8.0, 9.0], atol=1e-12)


def test_the_itu_classmethod_passes_every_option_on():
    city = City.itu_p1410("urban", extent_m=200.0, seed=3, origin_lla=(10.0, 20.0, 5.0))
    fs = load_itu_p1410("urban", extent_m=200.0, seed=3, origin_lla=(10.0, 20.0, 5.0))
    assert city.n_buildings == 16 and city.source == fs.source
    np.testing.assert_array_equal(city.origin_lla, [10.0, 20.0, 5.0])
    heights = 15.0 * np.sqrt(2.0 * np.random.default_rng(3).standard_exponential(16))
    np.testing.assert_allclose(city.heights_m, heights, rtol=1e-12)
    default = City.itu_p1410("suburban")
    assert default.n_buildings == 27 * 27  # round(1000 / 36.51) = 27 cells a side
    assert "(seed 0, 27x27 buildings" in default.source
    np.testing.assert_array_equal(default.origin_lla, [40.7066, -74.0098, 0.0])


def test_rings_holes_and_multipolygon_parts(tmp_path):
    hole = [[LON0 + a * D, LAT0 + b * D] for a, b in ((1, 1), (1, 2), (2, 2), (2, 1), (1, 1))]
    short_hole = [[LON0 + D, LAT0 + D], [LON0 + 2 * D, LAT0 + D], [LON0 + D, LAT0 + D]]
    feats = [
        _feature({"height_roof": 30}, [_ring(0, 0, 3), hole, short_hole]),
        # one part without an area and one with: the feature is kept with one footprint
        _feature({"height_roof": 40}, [[_ring(0, 5, 0.0)], [_ring(0, 10)]], "MultiPolygon"),
        _feature({"height_roof": 50}, [[_ring(0, 20)], [_ring(0, 25)]], "MultiPolygon"),
        _feature({"height_roof": 60}, [_ring(5, 0)[:3]]),  # three positions: no shell
        _feature({"height_roof": 70}, []),
        {"type": "Feature", "properties": {}, "geometry": None},
        {"type": "Feature", "properties": {}, "geometry": {"type": "LineString"}},
        "not a feature",
    ]
    fs = load_geojson(_write(tmp_path / "r.geojson", feats))
    assert not any(p.has_z for p in fs.footprints_enu_m)  # footprints in the ENU plane
    rep = fs.load_report
    assert rep.loaded == 3
    assert rep.skipped == {"no ring with an area": 2, "not a polygon": 3}
    assert [len(p.interiors) for p in fs.footprints_enu_m] == [1, 0, 0, 0]
    np.testing.assert_allclose(fs.heights_m, np.array([30, 40, 50, 50]) * FT, atol=1e-12)
    outer, inner = (abs(pyproj.Geod(ellps="WGS84").polygon_area_perimeter(*zip(*r, strict=True))[0])
                    for r in (_ring(0, 0, 3), hole))  # fmt: skip
    assert fs.footprints_enu_m[0].area == pytest.approx(outer - inner, rel=1e-5)


def test_a_single_feature_file_and_the_default_origin(tmp_path):
    path = _write(tmp_path / "one.geojson", [_feature({"height_roof": 30}, [_ring(0, 0, 2)])],
                  single=True)  # fmt: skip
    fs = load_geojson(path)
    assert fs.load_report.loaded == 1
    np.testing.assert_allclose(fs.origin_lla, [LAT0 + D, LON0 + D, 0.0], rtol=0, atol=1e-12)
    topo = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84 "
        f"+lat_0={LAT0 + D} +lon_0={LON0 + D} +h_0=0"
    )
    lon, lat = np.array(_ring(0, 0, 2)).T
    e, n, u = topo.transform(np.radians(lon), np.radians(lat), np.zeros(5), radians=True)
    np.testing.assert_allclose(
        np.asarray(fs.footprints_enu_m[0].exterior.coords), np.column_stack([e, n]), atol=1e-6
    )
    # a ground of 0 at a corner ~24 m from the origin lies below the tangent plane
    assert fs.base_m[0] == pytest.approx(u[0], abs=1e-6) and fs.base_m[0] < 0


def test_a_height_under_another_key_is_pointed_out_once_by_its_commonest_key(tmp_path):
    feats = [
        _feature({"HEIGHT": 10}, [_ring(0, 0)]),
        _feature({"height": 10}, [_ring(0, 3)]),
        _feature({"height": 10, "Height": 3}, [_ring(0, 6)]),
        _feature({"height_m": 10}, [_ring(0, 9)]),
        _feature({"HEIGHT": 10}, [_ring(0, 12)]),
    ]
    rep = load_geojson(_write(tmp_path / "k.geojson", feats)).load_report
    # HEIGHT and height twice each: the first in sorted order (upper case first) is named
    assert rep.notes == (
        "no feature has a usable 'height_roof', but 2 have 'HEIGHT': set [city] "
        'height_property = "HEIGHT" (and height_units) to read it',
    )
    rep = load_geojson(_write(tmp_path / "k.geojson", feats), height_property="height").load_report
    assert rep.notes == ()
    assert rep.heights_from_tag == 2
    feats.append(_feature({"height_roof": 5}, [_ring(0, 15)]))
    assert load_geojson(_write(tmp_path / "k.geojson", feats)).load_report.notes == ()


@pytest.mark.parametrize(
    "doc,tail",
    [
        ({"type": "FeatureCollection"}, "has no features"),
        ({"type": "FeatureCollection", "features": {}}, "has no features"),
        ([1, 2], "is not a GeoJSON FeatureCollection or Feature"),
        (
            {"type": "FeatureCollection", "features": [_feature({}, [[[0, 0], [1]]])]},
            "has a malformed coordinate ring in feature 0",
        ),
        (
            {"type": "FeatureCollection", "features": [_feature({}, [_ring(0, 0)]),
                                                       _feature({}, [[[0, 0], [1, "x"]]])]},
            "has a malformed coordinate ring in feature 1",
        ),
        (
            {"type": "FeatureCollection", "features": [
                _feature({}, [[[500000, 4500000], [500100, 4500000], [500100, 4500100],
                               [500000, 4500000]]])]},
            "has coordinates outside lon/lat range (e.g. 500000, 4.5e+06): GeoJSON is WGS 84 "
            "longitude and latitude in degrees (RFC 7946), so reproject a file in projected "
            "coordinates (metres or feet) to EPSG:4326",
        ),
        (
            {"type": "FeatureCollection", "features": [
                {"type": "Feature", "geometry": {"type": "Point"}},
                _feature({}, [_ring(0, 0, 0.0)])]},
            "has no usable building (skipped: 1 no ring with an area; 1 not a polygon)",
        ),
    ],
)  # fmt: skip
def test_refusals_are_exact_sentences(tmp_path, doc, tail):
    path = tmp_path / "bad.geojson"
    path.write_text(json.dumps(doc))
    with pytest.raises(CityError) as exc:
        load_geojson(path)
    assert str(exc.value) == f"city file {path} {tail}"


def test_argument_refusals_are_exact_sentences(tmp_path):
    path = _write(tmp_path / "a.geojson", [_feature({}, [_ring(0, 0)])])
    with pytest.raises(CityError) as exc:
        load_geojson(path, units="km")
    assert str(exc.value) == f"city file {path}: units must be 'ft' or 'm', not 'km'"
    with pytest.raises(CityError) as exc:
        load_geojson(path, origin_lla=[LAT0, LON0])
    assert str(exc.value) == f"city file {path}: origin_lla must be finite (lat_deg, lon_deg, h_m)"
    with pytest.raises(CityError) as exc:
        load_geojson(path, default_height_m=0.0)
    assert str(exc.value) == f"city file {path}: default_height_m must be positive, not 0.0"
    with pytest.raises(CityError) as exc:
        load_geojson(tmp_path / "none.geojson")
    assert str(exc.value) == f"city file {tmp_path / 'none.geojson'} does not exist"
    with pytest.raises(CityError) as exc:
        load_geojson(tmp_path)
    assert str(exc.value) == f"city file {tmp_path} is not a regular file"
    binary = tmp_path / "b.geojson"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(CityError) as exc:
        load_geojson(binary)
    assert str(exc.value).startswith(f"city file {binary} is not valid JSON (")


@pytest.mark.parametrize(
    "lon,lat,ok",
    [(-74.0, 90.5, False), (360.5, 40.0, False), (-360.5, 40.0, False), (-74.0, -90.5, False),
     (-74.0, 89.9, True), (359.9, 40.0, True), (-74.0, 90.0, True), (360.0, 40.0, True)],
)  # fmt: skip
def test_longitudes_to_360_and_latitudes_to_90_are_accepted(tmp_path, lon, lat, ok):
    """One vertex of the second feature moved to (lon, lat); the first stays near New York."""
    ring = _ring(0, 3)
    ring[2] = [lon, lat]
    feats = [_feature({"height_roof": 30}, [_ring(0, 0)]), _feature({"height_roof": 30}, [ring])]
    path = _write(tmp_path / "far.geojson", feats)
    if ok:
        assert load_geojson(path, origin_lla=[LAT0, LON0, 0.0]).load_report.loaded == 2
        return
    with pytest.raises(CityError) as exc:
        load_geojson(path)
    assert str(exc.value).startswith(
        f"city file {path} has coordinates outside lon/lat range (e.g. {lon:g}, {lat:g}): "
    )
