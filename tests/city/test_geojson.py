"""GeoJSON footprints: multipolygons with holes, skipped features, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hapsplan.city import City, CityError


def write_geojson(path: Path, features) -> Path:
    path.write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    return path


def lonlat_square(lat0, lon0, d_deg, hole=None):
    ring = [
        [lon0, lat0],
        [lon0 + d_deg, lat0],
        [lon0 + d_deg, lat0 + d_deg],
        [lon0, lat0 + d_deg],
        [lon0, lat0],
    ]
    return [ring] if hole is None else [ring, hole]


def test_geojson_multipolygon_with_hole(tmp_path):
    lat0, lon0 = 40.7, -74.01
    hole = [
        [lon0 + 2e-4, lat0 + 2e-4],
        [lon0 + 2e-4, lat0 + 8e-4],
        [lon0 + 8e-4, lat0 + 8e-4],
        [lon0 + 8e-4, lat0 + 2e-4],
        [lon0 + 2e-4, lat0 + 2e-4],
    ]
    feats = [
        {
            "type": "Feature",
            "properties": {"h": "100", "g": 2.0},
            "geometry": {
                "type": "MultiPolygon",
                "coordinates": [
                    lonlat_square(lat0, lon0, 1e-3, hole),
                    lonlat_square(lat0, lon0 + 2e-3, 5e-4),
                ],
            },
        },
        {
            "type": "Feature",
            "properties": {"h": 0},
            "geometry": {"type": "Polygon", "coordinates": lonlat_square(lat0 + 3e-3, lon0, 1e-4)},
        },
        {
            "type": "Feature",
            "properties": {},
            "geometry": {"type": "Polygon", "coordinates": lonlat_square(lat0 + 4e-3, lon0, 1e-4)},
        },
        {
            "type": "Feature",
            "properties": {"h": 5},
            "geometry": {"type": "Point", "coordinates": [lon0, lat0]},
        },
    ]
    path = write_geojson(tmp_path / "blocks.geojson", feats)
    city = City.from_geojson(path, height_property="h", ground_property="g", units="m")
    # The two features without a usable height get the 9 m default; the point is skipped.
    assert city.n_buildings == 3
    assert len(city.footprints_enu_m) == 4
    assert city.load_report.skipped == {"not a polygon": 1}
    assert (city.load_report.heights_from_tag, city.load_report.heights_assumed) == (1, 2)
    assert city.load_report.notes == (
        "1 unreadable or non-positive h values fell back to the next height rule",
    )
    assert "1 skipped" in city.load_report.summary()
    np.testing.assert_allclose(city.heights_m[2:], 9.0)
    outer = city.footprints_enu_m[0]
    assert len(outer.interiors) == 1
    np.testing.assert_allclose(city.heights_m[:2], 100.0)
    np.testing.assert_allclose(city.base_m[:2], 2.0, atol=0.2)  # ENU up incl. curvature
    # Area: 1e-3 deg square minus 6e-4 deg hole.
    assert outer.area == pytest.approx((111_000 * 1e-3) * (84_300 * 1e-3) * (1 - 0.36), rel=0.01)
    # A receiver in the courtyard sees the zenith but not a 30 deg source.
    c = outer.interiors[0].centroid
    rx = np.array([[c.x, c.y, 2.0 + 1.5]])
    src = rx + np.array(
        [[0, 0, 2e4], [2e4 * np.cos(np.radians(30)), 0, 2e4 * np.sin(np.radians(30))]]
    )
    np.testing.assert_array_equal(city.los(rx, src)[0], [True, False])


FEATURE = (
    '{{"type": "FeatureCollection", "features": [{{"type": "Feature", '
    '"properties": {{"height_roof": {h}}}, '
    '"geometry": {{"type": "Polygon", "coordinates": [[{ring}]]}}}}]}}'
)


@pytest.mark.parametrize(
    "content,problem",
    [
        (None, "does not exist"),
        ("{not json", "is not valid JSON"),
        ('{"type": "FeatureCollection", "features": []}', "has no features"),
        ('{"type": "Topology"}', "is not a GeoJSON FeatureCollection"),
        (
            FEATURE.format(h=0, ring="[0,0],[0.001,0],[0.002,0],[0,0]"),
            "has no usable building [(]skipped: 1 no ring with an area[)]",
        ),
        (
            FEATURE.format(h=50, ring="[0,0],[NaN,0],[0.001,0.001],[0,0]"),
            "has a non-finite coordinate",
        ),
    ],
)
def test_geojson_errors(tmp_path, content, problem, one_sentence):
    path = tmp_path / "bad.geojson"
    if content is not None:
        path.write_text(content)
    with pytest.raises(CityError, match=problem) as exc:
        City.from_geojson(path)
    one_sentence(exc, "bad.geojson")
