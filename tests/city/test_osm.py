"""OpenStreetMap XML: ways, relations, building parts, heights from tags, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hapsplan.city import City, CityError, FootprintSet, load_osm
from hapsplan.constants import FOOT_M

DATA = Path(__file__).resolve().parents[1] / "data"


def test_osm_loader():
    city = City.from_osm(DATA / "small_city.osm")
    rep = city.load_report
    # Every building is kept: E has no height tags and gets the 9 m default.
    assert rep.loaded == 7
    assert rep.skipped == {"outline replaced by building:part": 1}
    assert (rep.heights_from_tag, rep.heights_from_levels, rep.heights_assumed) == (5, 1, 1)
    areas = np.array([p.area for p in city.footprints_enu_m])
    holes = [len(p.interiors) for p in city.footprints_enu_m]
    # Relation (outer ring from two ways, one inner) comes first; 40 ft.
    assert holes == [1, 0, 0, 0, 0, 0, 0]
    assert city.heights_m[0] == pytest.approx(40 * FOOT_M)
    assert areas[0] == pytest.approx(
        (4e-4 * 111_040) * (5e-4 * 84_290) - (2e-4 * 111_040) * (3e-4 * 84_290), rel=0.01
    )
    # Way "12 m", levels 4 x 3 m, the floating part 10 .. 20.5 m, E at the 9 m default,
    # and the two parts of G.
    np.testing.assert_allclose(
        city.heights_m, [12.192, 12.0, 12.0, 10.5, 9.0, 50.0, 35 * FOOT_M - 3.0]
    )
    np.testing.assert_allclose(city.base_m, [0, 0, 0, 10.0, 0, 0, 3.0])
    # Floating part (10 .. 20.5 m): a segment passing under it is LOS, through it NLOS.
    c = city.footprints_enu_m[3].centroid
    rx = np.array([[c.x - 30, c.y, 1.5]])
    src = np.array([[c.x + 30, c.y, 4.0], [c.x + 30, c.y, 28.5], [c.x + 30, c.y, 60.0]])
    np.testing.assert_array_equal(city.los(rx, src)[0], [True, False, True])

    other = City.from_osm(DATA / "small_city.osm", default_height_m=11.0, metres_per_level=3.5)
    assert other.load_report.loaded == 7
    assert other.load_report.heights_assumed == 1
    assert 14.0 in np.round(other.heights_m, 6)  # 4 levels x 3.5 m
    assert 11.0 in other.heights_m
    strict = City.from_osm(DATA / "small_city.osm", default_height_m=None)
    assert strict.load_report.loaded == 6
    assert strict.load_report.skipped == {
        "no height or building:levels (no default height)": 1,
        "outline replaced by building:part": 1,
    }


@pytest.mark.parametrize(
    "content,problem",
    [
        (None, "does not exist"),
        ("<osm><node", "is not well-formed XML"),
        ("<html/>", "is not OSM XML"),
        ('<osm><node id="1" lat="0" lon="0"/></osm>', "has no buildings"),
        (
            '<osm><node id="1" lat="0" lon="0"/><node id="2" lat="0" lon="0.001"/>'
            '<node id="3" lat="0.001" lon="0"/><way id="9"><nd ref="1"/><nd ref="2"/>'
            '<nd ref="3"/><nd ref="2"/><tag k="building" v="yes"/>'
            '<tag k="height" v="-3"/></way></osm>',
            "has no usable building [(]skipped: 1 unclosed way[)]",
        ),
        (
            '<osm><node id="1" lat="0" lon="0"/><node id="2" lat="0" lon="0.001"/>'
            '<node id="3" lat="0" lon="0.002"/><way id="9"><nd ref="1"/><nd ref="2"/>'
            '<nd ref="3"/><nd ref="1"/><tag k="building" v="yes"/></way></osm>',
            "has no usable building [(]skipped: 1 footprint without area[)]",
        ),
    ],
)
def test_osm_errors(tmp_path, content, problem, one_sentence):
    path = tmp_path / "bad.osm"
    if content is not None:
        path.write_text(content)
    with pytest.raises(CityError, match=problem) as exc:
        City.from_osm(path)
    one_sentence(exc, "bad.osm")


def test_load_osm_returns_the_footprints_the_city_extrudes():
    record = load_osm(DATA / "small_city.osm")
    assert isinstance(record, FootprintSet)
    city = City.from_footprint_set(record)
    assert city.n_buildings == record.load_report.loaded == 7
    # One footprint per kept building here (no multipolygon splits), same heights and bases.
    np.testing.assert_array_equal(city.heights_m, record.heights_m)
    np.testing.assert_array_equal(city.base_m, record.base_m)
    assert city.source == record.source
