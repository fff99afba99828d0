"""OpenStreetMap relations, parts, skips and frames, each file written here node by node.

Expected rings are worked out by hand from the member ways; areas come from pyproj's
geodesic polygon area and vertex positions from pyproj's topocentric conversion (both
independent of hapsplan's geodesy).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyproj
import pytest
import shapely

from hapsplan.city import CityError, load_osm
from hapsplan.city.osm import _assemble_rings

LAT0, LON0 = 48.1350, 11.5800  # Munich
D = 2e-4  # grid step [deg]: ~22 m north, ~15 m east
_GEOD = pyproj.Geod(ellps="WGS84")


# ------------------------------------------------------------------ ring assembly


@pytest.mark.parametrize(
    "ways,rings",
    [
        ([], []),
        ([[1, 2, 3, 1]], [[1, 2, 3, 1]]),
        ([[], [1, 2, 3, 1]], [[1, 2, 3, 1]]),
        ([[1, 2, 3], [3, 4, 1]], [[1, 2, 3, 4, 1]]),  # next way continues the ring
        ([[1, 2, 3], [1, 4, 3]], [[1, 2, 3, 4, 1]]),  # next way runs backwards
        ([[1, 2, 3], [4, 5, 1], [3, 4]], [[4, 5, 1, 2, 3, 4]]),  # a way ending at the start
        ([[1, 2, 3], [1, 5, 4], [3, 4]], [[4, 5, 1, 2, 3, 4]]),  # one starting at the start
        ([[1, 2, 3], [7, 8, 9, 7], [3, 4, 1]], [[1, 2, 3, 4, 1], [7, 8, 9, 7]]),
        ([[1, 2], [2, 3], [3, 4], [4, 1]], [[1, 2, 3, 4, 1]]),
        ([[1, 2], [3, 4], [2, 3], [1, 4]], [[1, 2, 3, 4, 1]]),
    ],
)
def test_member_ways_join_into_rings_by_hand(ways, rings):
    assert _assemble_rings(ways) == rings


@pytest.mark.parametrize(
    "ways", [[[1, 2, 3], [4, 5]], [[1, 2, 1]], [[1, 2], [2, 1]], [[1, 2, 3], [3, 4, 5, 9]]]
)
def test_rings_that_cannot_close_or_are_too_short_are_none(ways):
    assert _assemble_rings(ways) is None


def test_assembly_leaves_the_member_lists_alone():
    ways = [[1, 2, 3], [1, 4, 3]]
    _assemble_rings(ways)
    assert ways == [[1, 2, 3], [1, 4, 3]]


# ------------------------------------------------------------------ whole files


class Osm:
    """An OSM XML document built node by node on a grid of step ``D`` around (LAT0, LON0)."""

    def __init__(self) -> None:
        self.nodes: dict[tuple[int, int], int] = {}
        self.lines: list[str] = []
        self.ways: list[str] = []

    def node(self, i: int, j: int) -> int:
        """The node at ``i`` steps north and ``j`` steps east (one per grid point)."""
        if (i, j) not in self.nodes:
            nid = len(self.nodes) + 1
            self.nodes[(i, j)] = nid
            self.lines.append(f'<node id="{nid}" lat="{LAT0 + i * D!r}" lon="{LON0 + j * D!r}"/>')
        return self.nodes[(i, j)]

    def way(self, wid: int, points, tags: dict[str, str] | None = None) -> int:
        refs = [self.node(i, j) if isinstance(i, int) else i for i, j in points]
        nds = "".join(f'<nd ref="{r}"/>' for r in refs)
        self.ways.append(f'<way id="{wid}">{nds}{_tags(tags)}</way>')
        return wid

    def relation(self, rid: int, members, tags: dict[str, str]) -> None:
        m = "".join(f'<member type="way" ref="{w}" role="{role}"/>' for w, role in members)
        self.ways.append(f'<relation id="{rid}">{m}{_tags(tags)}</relation>')

    def write(self, path: Path) -> Path:
        path.write_text("<osm>" + "".join(self.lines + self.ways) + "</osm>")
        return path


def _tags(tags: dict[str, str] | None) -> str:
    return "".join(f'<tag k="{k}" v="{v}"/>' for k, v in (tags or {}).items())


def _square(i0: int, j0: int, n: int = 1) -> list[tuple[int, int]]:
    return [(i0, j0), (i0, j0 + n), (i0 + n, j0 + n), (i0 + n, j0), (i0, j0)]


def _geodesic_area_m2(points) -> float:
    lat = [LAT0 + i * D for i, _ in points]
    lon = [LON0 + j * D for _, j in points]
    return abs(_GEOD.polygon_area_perimeter(lon, lat)[0])


def test_a_relation_of_split_reversed_ways_with_a_hole(tmp_path):
    osm = Osm()
    # outer 0..3 x 0..3 as two ways, the second drawn backwards; a 1 x 1 hole in the middle
    osm.way(1, [(0, 0), (0, 3), (3, 3)])
    osm.way(2, [(0, 0), (3, 0), (3, 3)])
    osm.way(3, _square(1, 1))
    tags = {"type": "multipolygon", "building": "yes", "height": "20"}
    osm.relation(10, [(1, "outer"), (2, ""), (3, "inner")], tags)
    fs = load_osm(osm.write(tmp_path / "r.osm"))
    assert fs.load_report.loaded == 1 and fs.load_report.skipped == {}
    (poly,) = fs.footprints_enu_m
    assert len(poly.interiors) == 1
    area = _geodesic_area_m2(_square(0, 0, 3)) - _geodesic_area_m2(_square(1, 1))
    assert poly.area == pytest.approx(area, rel=1e-5)
    np.testing.assert_array_equal(fs.heights_m, [20.0])
    np.testing.assert_array_equal(fs.base_m, [0.0])


def test_two_outers_are_one_building_and_each_hole_goes_to_its_outer(tmp_path):
    osm = Osm()
    osm.way(1, _square(0, 0, 3))
    osm.way(2, _square(0, 10, 3))
    osm.way(3, _square(1, 11))  # inside the second outer only
    tags = {"type": "multipolygon", "building:part": "yes", "building:levels": "2"}
    osm.relation(10, [(1, "outer"), (2, "outer"), (3, "inner")], tags)
    fs = load_osm(osm.write(tmp_path / "r.osm"))
    assert fs.load_report.loaded == 1 and fs.load_report.heights_from_levels == 1
    (geom,) = fs.footprints_enu_m
    assert geom.geom_type == "MultiPolygon"
    first, second = sorted(geom.geoms, key=lambda p: p.centroid.x)
    assert (len(first.interiors), len(second.interiors)) == (0, 1)
    assert second.area == pytest.approx(
        _geodesic_area_m2(_square(0, 10, 3)) - _geodesic_area_m2(_square(1, 11)), rel=1e-5
    )
    np.testing.assert_array_equal(fs.heights_m, [6.0])


def test_old_style_relation_takes_the_outer_ways_tags_and_loads_it_once(tmp_path):
    osm = Osm()
    osm.way(1, _square(0, 0, 3), {"building": "yes", "height": "12"})
    osm.way(2, _square(1, 1))
    osm.relation(10, [(1, "outer"), (2, "inner")], {"type": "multipolygon"})
    fs = load_osm(osm.write(tmp_path / "r.osm"))
    assert fs.load_report.loaded == 1 and fs.load_report.heights_from_tag == 1
    (poly,) = fs.footprints_enu_m
    assert len(poly.interiors) == 1
    np.testing.assert_array_equal(fs.heights_m, [12.0])


def test_relations_that_are_not_buildings_leave_their_ways_to_load_alone(tmp_path):
    osm = Osm()
    osm.way(1, _square(0, 0), {"building": "yes", "height": "7"})
    osm.way(2, _square(0, 5), {"building": "yes", "height": "8"})
    osm.way(3, _square(0, 10), {"building": "yes", "height": "9"})
    osm.relation(10, [(1, "outer"), (2, "outer")], {"type": "multipolygon"})  # two outers
    osm.relation(11, [(3, "outer")], {"type": "building", "building": "yes", "height": "30"})
    osm.relation(12, [(2, "outer")], {"type": "multipolygon", "landuse": "grass"})
    fs = load_osm(osm.write(tmp_path / "r.osm"))
    assert fs.load_report.loaded == 3
    assert sorted(fs.heights_m) == [7.0, 8.0, 9.0]


def test_broken_relations_are_counted_by_reason(tmp_path):
    osm = Osm()
    osm.way(1, [(0, 0), (0, 3), (3, 3)])
    osm.way(2, [(5, 0), (5, 3)])
    osm.way(3, _square(0, 10), {"building": "yes"})
    osm.way(4, _square(0, 20), {"building": "yes"})
    osm.relation(10, [(1, "outer"), (99, "outer")], {"type": "multipolygon", "building": "yes"})
    osm.relation(11, [(1, "outer"), (2, "outer")], {"type": "multipolygon", "building": "yes"})
    osm.relation(12, [(3, "inner")], {"type": "multipolygon", "building": "yes"})
    osm.relation(13, [(3, "outer"), (98, "inner")], {"type": "multipolygon", "building": "yes"})
    fs = load_osm(osm.write(tmp_path / "r.osm"))
    assert fs.load_report.skipped == {
        "relation references missing ways": 2,
        "unclosed multipolygon ring": 2,
    }
    # way 3 is an outer of relation 13, so it is not loaded a second time on its own
    assert fs.load_report.loaded == 1


def test_parts_replace_their_outline_and_min_height_rules(tmp_path):
    osm = Osm()
    osm.way(1, _square(0, 0, 4), {"building": "yes", "height": "30"})  # outline
    osm.way(2, _square(1, 1), {"building:part": "yes", "height": "20", "min_height": "5"})
    osm.way(3, _square(0, 10, 4), {"building": "yes", "height": "10"})  # no part inside
    osm.way(4, _square(0, 20), {"building:part": "yes", "height": "5", "min_height": "5"})
    osm.way(5, _square(3, 20), {"building:part": "yes", "height": "5", "min_height": "4.5"})
    osm.way(6, _square(0, 30), {"building": "no", "height": "5"})
    osm.way(7, _square(0, 40), {"building:part": "no", "height": "5"})
    osm.way(8, _square(3, 30), {"building:part": "no", "building": "shed"})
    fs = load_osm(osm.write(tmp_path / "p.osm"))
    rep = fs.load_report
    assert rep.skipped == {
        "outline replaced by building:part": 1,
        "height not above min_height": 1,
    }
    assert rep.loaded == 4
    np.testing.assert_allclose(sorted(zip(fs.base_m, fs.heights_m, strict=True)),
                               [(0.0, 3.0), (0.0, 10.0), (4.5, 0.5), (5.0, 15.0)])  # fmt: skip
    assert fs.source == f"osm:{tmp_path / 'p.osm'} (4 buildings)"


def test_vertices_and_default_origin_against_pyproj(tmp_path):
    osm = Osm()
    osm.way(1, _square(0, 0, 2), {"building": "yes"})
    osm.way(2, _square(4, 6), {"building": "yes"})
    path = osm.write(tmp_path / "v.osm")
    fs = load_osm(path)
    # the centre of the kept buildings' bounding box (0..5 north, 0..7 east), at 0 m
    np.testing.assert_allclose(fs.origin_lla, [LAT0 + 2.5 * D, LON0 + 3.5 * D, 0.0], atol=1e-12)
    lat0, lon0 = (float(x) for x in fs.origin_lla[:2])
    topo = pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat0!r} +lon_0={lon0!r} +h_0=0"
    )
    small = fs.footprints_enu_m[1]
    got = np.asarray(small.exterior.coords)
    lat = [LAT0 + i * D for i, _ in _square(4, 6)]
    lon = [LON0 + j * D for _, j in _square(4, 6)]
    e, n, _ = topo.transform(np.radians(lon), np.radians(lat), np.zeros(5), radians=True)
    np.testing.assert_allclose(got, np.column_stack([e, n]), rtol=0, atol=1e-6)
    # a given origin (with a height) is used as it is
    other = load_osm(path, origin_lla=[LAT0, LON0, 30.0])
    np.testing.assert_array_equal(other.origin_lla, [LAT0, LON0, 30.0])
    assert other.footprints_enu_m[0].exterior.coords[0] == pytest.approx((0.0, 0.0), abs=1e-6)


@pytest.mark.parametrize(
    "body,tail",
    [
        ('<node id="7" lon="11.5"/>', "has a node without numeric lat/lon (id 7)"),
        ('<node id="8" lat="north" lon="11.5"/>', "has a node without numeric lat/lon (id 8)"),
        ('<node id="9" lat="nan" lon="11.5"/>', "has a non-finite coordinate"),
        ('<node id="9" lat="48" lon="inf"/>', "has a non-finite coordinate"),
        ('<node id="1" lat="48" lon="11"/>', "has no buildings"),
    ],
)
def test_bad_nodes_and_empty_files_are_exact_sentences(tmp_path, body, tail):
    path = tmp_path / "n.osm"
    path.write_text(f"<osm>{body}</osm>")
    with pytest.raises(CityError) as exc:
        load_osm(path)
    assert str(exc.value) == f"city file {path} {tail}"


def test_nothing_usable_lists_every_reason_and_a_bad_origin_is_refused(tmp_path):
    osm = Osm()
    osm.way(1, [(0, 0), (0, 1), (1, 1)], {"building": "yes"})
    osm.way(2, [(5, 5), ("404", None), (5, 6), (5, 5)], {"building": "yes"})
    osm.way(3, _square(0, 10), {"building:part": "yes", "height": "3", "min_height": "4"})
    path = osm.write(tmp_path / "x.osm")
    with pytest.raises(CityError) as exc:
        load_osm(path)
    assert str(exc.value) == (
        f"city file {path} has no usable building (skipped: 1 height not above min_height; "
        "1 references missing nodes; 1 unclosed way)"
    )
    root = tmp_path / "root.osm"
    root.write_text("<html/>")
    with pytest.raises(CityError) as exc:
        load_osm(root)
    assert str(exc.value) == f"city file {root} is not OSM XML (root element <html>)"
    good = Osm()
    good.way(1, _square(0, 0), {"building": "yes"})
    gpath = good.write(tmp_path / "g.osm")
    with pytest.raises(CityError) as exc:
        load_osm(gpath, origin_lla=[0.0, 0.0])
    assert str(exc.value) == (
        f"city file {gpath}: origin_lla must be finite (lat_deg, lon_deg, h_m)"
    )
    assert shapely.get_num_coordinates(load_osm(gpath).footprints_enu_m[0]) == 5


def test_members_without_a_role_are_outer_and_node_members_are_ignored(tmp_path):
    from hapsplan.city import City

    osm = Osm()
    osm.way(1, _square(0, 0, 3))
    osm.way(2, _square(1, 1))
    nid = osm.node(9, 9)
    osm.ways.append(
        f'<relation id="10"><member type="way" ref="1"/><member type="way" ref="2" '
        f'role="inner"/><member type="node" ref="{nid}" role=""/>'
        '<tag k="type" v="multipolygon"/><tag k="building" v="yes"/></relation>'
    )
    path = osm.write(tmp_path / "m.osm")
    fs = load_osm(path)
    assert fs.load_report.loaded == 1 and fs.load_report.skipped == {}
    assert len(fs.footprints_enu_m[0].interiors) == 1
    city = City.from_osm(path, [LAT0, LON0, 0.0])
    np.testing.assert_array_equal(city.origin_lla, [LAT0, LON0, 0.0])
    assert city.footprints_enu_m[0].exterior.coords[0] == pytest.approx((0.0, 0.0), abs=1e-6)


def test_relations_of_other_types_before_a_building_relation_are_passed_over(tmp_path):
    osm = Osm()
    osm.way(1, _square(0, 0, 3))
    osm.way(2, _square(1, 1))
    osm.relation(9, [(1, "")], {"type": "route", "route": "bus"})
    osm.relation(10, [(1, "outer"), (2, "inner")], {"type": "multipolygon", "building": "yes"})
    fs = load_osm(osm.write(tmp_path / "t.osm"))
    assert fs.load_report.loaded == 1
    assert len(fs.footprints_enu_m[0].interiors) == 1
