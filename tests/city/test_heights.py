"""The height chain on real-world-shaped data: no building dropped, no height misread.

The OSM extract is written here: 24 buildings on a block grid in West Oakland, tagged the
way OpenStreetMap buildings are (most with neither ``height`` nor ``building:levels``), and
four broken ways. Each building's expected height is stated next to its tags, so a
dropped building or a misread tag fails the test by name.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hapsplan.city import City, CityError, LoadReport
from hapsplan.city.heights import DEFAULT_HEIGHT_M, DEFAULT_LEVELS_BY_TYPE, HeightRule
from hapsplan.constants import FOOT_M

LAT0, LON0 = 37.8100, -122.2900  # West Oakland
STEP_DEG = 3e-4  # ~33 m (north) x ~26 m (east) between building corners
SIDE_DEG = 1.5e-4

#: (tags, expected height [m], expected base [m], expected source)
BUILDINGS: list[tuple[dict[str, str], float, float, str]] = [
    ({"building": "yes", "height": "12"}, 12.0, 0.0, "tag"),
    ({"building": "yes", "height": "12 m"}, 12.0, 0.0, "tag"),
    ({"building": "commercial", "height": "40 ft"}, 40 * FOOT_M, 0.0, "tag"),
    ({"building": "yes", "height": "12,5"}, 12.5, 0.0, "tag"),
    ({"building": "yes", "height": "10'6\""}, 10.5 * FOOT_M, 0.0, "tag"),
    ({"building": "yes", "building:height": "7"}, 7.0, 0.0, "tag"),
    ({"building": "apartments", "building:levels": "5"}, 15.0, 0.0, "levels"),
    ({"building": "house", "building:levels": "2", "roof:levels": "1"}, 9.0, 0.0, "levels"),
    ({"building": "house", "building:levels": "1.5"}, 4.5, 0.0, "levels"),
    ({"building": "retail", "height": "approx. 8", "building:levels": "3"}, 9.0, 0.0, "levels"),
    ({"building": "yes", "height": "0", "building:levels": "4"}, 12.0, 0.0, "levels"),
    ({"building": "house"}, DEFAULT_HEIGHT_M, 0.0, "assumed"),
    ({"building": "yes"}, DEFAULT_HEIGHT_M, 0.0, "assumed"),
    ({"building": "residential"}, DEFAULT_HEIGHT_M, 0.0, "assumed"),
    ({"building": "industrial"}, DEFAULT_HEIGHT_M, 0.0, "assumed"),
    ({"building": "garage"}, 3.0, 0.0, "assumed"),
    ({"building": "garages"}, 3.0, 0.0, "assumed"),
    ({"building": "shed"}, 3.0, 0.0, "assumed"),
    ({"building": "greenhouse"}, 3.0, 0.0, "assumed"),
    ({"building": "yes", "parking": "multi-storey"}, 15.0, 0.0, "assumed"),
    ({"building": "yes", "building:levels": "many"}, DEFAULT_HEIGHT_M, 0.0, "assumed"),
    ({"building": "yes", "roof:levels": "2"}, DEFAULT_HEIGHT_M, 0.0, "assumed"),
    ({"building:part": "yes", "height": "20", "min_height": "6"}, 20.0, 6.0, "tag"),
    ({"building:part": "yes", "building:levels": "6", "building:min_level": "2"}, 18.0, 6.0,
     "levels"),
]  # fmt: skip


def _square(i: int) -> list[tuple[float, float]]:
    """Lat/lon corners (closed) of building ``i`` on a 6-wide grid, counter-clockwise."""
    lat, lon = LAT0 + (i // 6) * STEP_DEG, LON0 + (i % 6) * STEP_DEG
    return [
        (lat, lon),
        (lat, lon + SIDE_DEG),
        (lat + SIDE_DEG, lon + SIDE_DEG),
        (lat + SIDE_DEG, lon),
        (lat, lon),
    ]


def write_oakland_extract(path: Path) -> Path:
    """The OSM XML extract: :data:`BUILDINGS` as closed ways, then four broken ways."""
    nodes, ways = [], []
    nid = 0

    def node(lat: float, lon: float) -> int:
        nonlocal nid
        nid += 1
        nodes.append(f'<node id="{nid}" lat="{lat:.7f}" lon="{lon:.7f}"/>')
        return nid

    def way(wid: int, refs: list[int], tags: dict[str, str]) -> None:
        nds = "".join(f'<nd ref="{r}"/>' for r in refs)
        tg = "".join(f'<tag k="{k}" v="{v.replace(chr(34), "&quot;")}"/>' for k, v in tags.items())
        ways.append(f'<way id="{wid}">{nds}{tg}</way>')

    for i, (tags, *_) in enumerate(BUILDINGS):
        ids = [node(lat, lon) for lat, lon in _square(i)[:-1]]
        way(1000 + i, ids + ids[:1], tags)
    n = len(BUILDINGS)
    # Broken: unclosed, a missing node, collinear (no area), two nodes only.
    ids = [node(lat, lon) for lat, lon in _square(n)[:-1]]
    way(2000, ids, {"building": "yes", "height": "10"})
    ids = [node(lat, lon) for lat, lon in _square(n + 1)[:-1]]
    way(2001, [*ids, 99_999, ids[0]], {"building": "house"})
    lat, lon = _square(n + 2)[0]
    ids = [node(lat, lon + k * 1e-5) for k in range(3)]
    way(2002, [*ids, ids[0]], {"building": "shed"})
    way(2003, [ids[0], ids[1]], {"building": "yes"})
    # Not a building, and a building=no: neither is counted.
    ids = [node(lat, lon) for lat, lon in _square(n + 3)[:-1]]
    way(2004, ids + ids[:1], {"landuse": "grass"})
    way(2005, ids + ids[:1], {"building": "no", "height": "5"})
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6">\n'
        + "\n".join(nodes + ways)
        + "\n</osm>\n"
    )
    return path


@pytest.fixture
def oakland(tmp_path) -> City:
    return City.from_osm(write_oakland_extract(tmp_path / "west_oakland.osm"))


def _expected_centres_enu(city: City) -> np.ndarray:
    from hapsplan.geodesy import lla_to_enu

    centres = np.array(
        [[LAT0 + (i // 6) * STEP_DEG, LON0 + (i % 6) * STEP_DEG] for i in range(len(BUILDINGS))]
    ) + (SIDE_DEG / 2)
    lla = np.column_stack([centres, np.full(len(centres), city.origin_lla[2])])
    return lla_to_enu(lla, city.origin_lla)[:, :2]


def test_every_usable_osm_building_is_kept_with_its_height(oakland):
    rep = oakland.load_report
    assert rep.loaded == len(BUILDINGS) == 24
    assert rep.skipped == {
        "unclosed way": 2,
        "references missing nodes": 1,
        "footprint without area": 1,
    }
    sources = [s for *_, s in BUILDINGS]
    assert rep.heights_from_tag == sources.count("tag")
    assert rep.heights_from_levels == sources.count("levels")
    assert rep.heights_assumed == sources.count("assumed") == 11
    assert rep.notes == (
        "1 unreadable or non-positive building:levels values fell back to the next height rule",
        "2 unreadable or non-positive height values fell back to the next height rule",
    )
    # Match each expected building to its footprint by position: none missing, none misread.
    centres = _expected_centres_enu(oakland)
    got = np.array([[p.centroid.x, p.centroid.y] for p in oakland.footprints_enu_m])
    assert len(got) == len(centres)
    for (tags, height, base, _), c in zip(BUILDINGS, centres, strict=True):
        d = np.hypot(*(got - c).T)
        k = int(np.argmin(d))
        assert d[k] < 0.05, f"building {tags} was dropped"
        assert oakland.base_m[k] == pytest.approx(base, abs=1e-9), tags
        assert oakland.heights_m[k] == pytest.approx(height - base, abs=1e-9), tags


def test_an_assumed_height_occludes_like_a_tagged_one(oakland):
    """A ray across the 3 m shed at 2 m is blocked, at 4 m free; the 9 m house likewise."""
    centres = _expected_centres_enu(oakland)
    for name, i, low, high in (("shed", 17, 2.0, 4.0), ("house", 11, 8.0, 10.0)):
        c = centres[i]
        rx = np.array([[c[0] - 10.0, c[1], low], [c[0] - 10.0, c[1], high]])
        src = rx + np.array([20.0, 0.0, 0.0])  # both ends in the gaps beside the building
        np.testing.assert_array_equal(oakland.los_pairs(rx, src), [False, True], err_msg=name)


def test_the_old_rule_dropped_what_the_chain_keeps(tmp_path):
    """Without a default the 11 buildings without height or storeys are skipped, and said so."""
    city = City.from_osm(
        write_oakland_extract(tmp_path / "x.osm"), default_height_m=None, levels_by_type={}
    )
    assert city.load_report.loaded == 13  # 7 from tags, 6 from storeys
    assert city.load_report.skipped["no height or building:levels (no default height)"] == 11
    assert city.load_report.warning() is not None


def test_the_rule_is_configurable(tmp_path):
    city = City.from_osm(
        write_oakland_extract(tmp_path / "x.osm"),
        metres_per_level=3.5,
        default_height_m=6.0,
        levels_by_type={},
    )
    heights = {round(float(h), 9) for h in city.heights_m}
    assert 17.5 in heights  # 5 storeys x 3.5 m
    assert 6.0 in heights and 3.0 not in heights  # one default for every type
    assert city.load_report.heights_assumed == 11


def test_osm_extract_report_and_warning(oakland):
    rep = oakland.load_report
    assert rep.summary() == (
        "24 loaded (7 heights from the data, 6 from building:levels, 11 assumed), "
        "4 skipped (1 footprint without area; 1 references missing nodes; 2 unclosed way)"
    )
    # 11 assumed + 4 skipped of 28 inputs: 54 %, more than the 25 % that warrants a line.
    assert rep.assumed_or_skipped_share == pytest.approx(15 / 28)
    assert rep.warning() == (
        "warning: 11 of 28 buildings got an assumed height and 4 were skipped (54 %, more "
        "than 25 %), so the LOS results describe a partly guessed city"
    )
    d = rep.to_dict()
    assert d["loaded"] == 24 and d["skipped_total"] == 4 and d["heights_assumed"] == 11
    assert json.loads(json.dumps(d)) == d


def write_half_missing_geojson(path: Path, n: int = 40) -> Path:
    """``n`` footprints (feet, NYC style): even ones with ``height_roof``, odd ones without;
    every fourth of the odd ones has ``building:levels`` instead."""
    feats = []
    for i in range(n):
        lat, lon = 40.70 + (i // 8) * 3e-4, -74.01 + (i % 8) * 3e-4
        ring = [[lon, lat], [lon + 1.5e-4, lat], [lon + 1.5e-4, lat + 1.5e-4], [lon, lat + 1.5e-4]]
        props: dict[str, object] = {"ground_elevation": "10"}
        if i % 2 == 0:
            props["height_roof"] = str(30 + i)  # feet
        elif i % 4 == 1:
            props["building:levels"] = 4
        else:
            props["height_roof"] = None  # present but empty, as in many exports
        feats.append(
            {
                "type": "Feature",
                "properties": props,
                "geometry": {"type": "Polygon", "coordinates": [ring + ring[:1]]},
            }
        )
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return path


def test_geojson_with_half_its_heights_missing_keeps_every_feature(tmp_path):
    city = City.from_geojson(write_half_missing_geojson(tmp_path / "half.geojson"))
    rep = city.load_report
    assert rep.loaded == 40 and rep.skipped == {}
    assert (rep.heights_from_tag, rep.heights_from_levels, rep.heights_assumed) == (20, 10, 10)
    expected = [
        (30 + i) * FOOT_M if i % 2 == 0 else (12.0 if i % 4 == 1 else DEFAULT_HEIGHT_M)
        for i in range(40)
    ]
    np.testing.assert_allclose(city.heights_m, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(city.base_m, 10 * FOOT_M, atol=0.05)  # ground in feet too
    assert rep.warning() is None  # 10 of 40 assumed: 25 %, not more
    strict = City.from_geojson(tmp_path / "half.geojson", default_height_m=None)
    assert strict.load_report.loaded == 30
    assert strict.load_report.warning() is None
    assert strict.load_report.skipped == {
        "no height_roof or building:levels (no default height)": 10
    }


def test_geojson_heights_under_another_key_are_pointed_out(tmp_path):
    """Footprints with 'height' (OSM, Overture, Microsoft) and the NYC default key: a note."""
    feats = [
        {
            "type": "Feature",
            "geometry": {
                "type": "Polygon",
                "coordinates": [[[lon, lat] for lat, lon in _square(i)]],
            },
            "properties": {"height": 30 + i},
        }
        for i in range(4)
    ]
    path = tmp_path / "h.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    guessed = City.from_geojson(path).load_report
    assert guessed.heights_assumed == 4
    assert guessed.notes == (
        "no feature has a usable 'height_roof', but 4 have 'height': set [city] "
        'height_property = "height" (and height_units) to read it',
    )
    read = City.from_geojson(path, height_property="height", units="m")
    np.testing.assert_allclose(read.heights_m, [30, 31, 32, 33], rtol=0, atol=1e-9)
    assert read.load_report.heights_from_tag == 4 and read.load_report.notes == ()


def test_height_rule_chain_unit_cases():
    rule = HeightRule()
    assert rule.height({"height": "7 m", "building:levels": "9"}) == (7.0, "tag", [])
    assert rule.height({"height": "x", "building:levels": "2", "roof:levels": "1"}) == (
        9.0,
        "levels",
        ["height"],
    )
    assert rule.height({"building": "shed"}) == (3.0, "assumed", [])
    assert rule.height({"building:part": "yes", "building": "garage"}) == (3.0, "assumed", [])
    assert HeightRule(default_height_m=None).height({"building": "yes"}) == (None, None, [])
    assert rule.base({"min_height": "4"}) == 4.0
    assert rule.base({"building:min_level": "2"}) == 6.0
    assert rule.base({}) == 0.0
    assert set(DEFAULT_LEVELS_BY_TYPE) >= {"garage", "shed", "parking=multi-storey"}
    with pytest.raises(ValueError, match="metres_per_level must be positive"):
        HeightRule(metres_per_level=0.0)


def test_bad_height_rule_is_one_sentence(tmp_path, one_sentence):
    path = write_oakland_extract(tmp_path / "x.osm")
    with pytest.raises(CityError, match="default_height_m must be positive") as exc:
        City.from_osm(path, default_height_m=-1.0)
    one_sentence(exc, "x.osm")


def test_load_report_defaults_and_old_name():
    rep = LoadReport(loaded=3, heights_assumed=2)
    assert rep.defaulted_heights == 2
    assert rep.summary() == "3 loaded (2 assumed), 0 skipped"
    assert LoadReport(loaded=0).assumed_or_skipped_share == 0.0


def _oakland_config(tmp_path: Path, extra: str = "") -> Path:
    osm = write_oakland_extract(tmp_path / "west_oakland.osm")
    path = tmp_path / "oakland.toml"
    path.write_text(
        f'[city]\nsource = "{osm}"\nmargin_m = 5.0\n{extra}\n'
        "[receivers]\ncount = 12\nclearance_m = 1.0\n"
        "[optimizer]\npopulation = 8\ngenerations = 2\n"
        "[output]\nfigures = false\nreport = true\n"
    )
    return path


def test_evaluate_prints_and_returns_the_load_report(tmp_path, capsys):
    from hapsplan import cli

    config = _oakland_config(tmp_path)
    assert cli.main(["evaluate", "--config", str(config)]) == 0
    lines = capsys.readouterr().out.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("buildings"))
    assert lines[i] == (
        "buildings      24 loaded: 7 heights from the data, 6 from building:levels, "
        "11 assumed; 4 skipped (1 footprint without area; 1 references missing nodes; "
        "2 unclosed way)"
    )
    assert lines[i + 1].strip().startswith("warning: 11 of 28 buildings got an assumed height")
    assert cli.main(["evaluate", "--config", str(config), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["city_load"]["loaded"] == 24 and out["city_load"]["heights_assumed"] == 11


def test_config_keys_reach_the_loader(tmp_path):
    from hapsplan.build import load_city
    from hapsplan.config import RunConfig, load_config

    assert RunConfig().city.default_height_m == DEFAULT_HEIGHT_M  # schema default = loader's
    config = load_config(
        _oakland_config(
            tmp_path,
            "default_height_m = 12.0\ndefault_height_by_type = false\nmetres_per_level = 3.5",
        )
    )
    city = load_city(config.city)
    heights = {round(float(h), 9) for h in city.heights_m}
    assert 12.0 in heights and 3.0 not in heights and 17.5 in heights  # 5 x 3.5 m


def test_run_stores_and_reports_the_load_report(tmp_path, capsys):
    from hapsplan import cli

    out = tmp_path / "run"
    assert cli.main(["run", "--config", str(_oakland_config(tmp_path)), "--out", str(out),
                     "--quiet"]) == 0  # fmt: skip
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("buildings 24 loaded: 7 heights from the data")
    assert printed[1].startswith("warning: 11 of 28 buildings")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["city_load"]["skipped"] == {
        "footprint without area": 1,
        "references missing nodes": 1,
        "unclosed way": 2,
    }
    page = (out / "report.html").read_text()
    assert "The city model holds 24 buildings: 7 with a height from the data" in page
    assert "Warning: 11 of 28 buildings got an assumed height" in page


def test_the_loader_notes_are_printed_and_in_the_report(tmp_path, capsys):
    """A loader's notes (here the synthetic city's height draw) reach evaluate and the page."""
    from hapsplan import cli
    from hapsplan.report.html import _city_load_text

    config = tmp_path / "c.toml"
    config.write_text(
        '[city]\nsource = "itu-p1410:suburban"\nextent_m = 600\n[receivers]\ncount = 3\n'
    )
    assert cli.main(["evaluate", "--config", str(config)]) == 0
    lines = capsys.readouterr().out.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("buildings"))
    assert lines[i + 1].strip().startswith("note: alpha=0.1, beta=750/km^2, gamma=8 m")
    assert lines[i + 1].endswith("heights drawn from Rayleigh(8 m)")
    assert lines[i + 2].startswith("epoch")
    load = {"loaded": 2, "heights_from_tag": 2, "heights_from_levels": 0, "heights_assumed": 0}
    page = _city_load_text({**load, "skipped_total": 0, "warning": None, "notes": ["a", "b"]})
    assert page.endswith("0 inputs were skipped. Loader notes: a; b.")
    assert "Loader notes" not in _city_load_text({**load, "skipped_total": 0, "notes": []})


REAL_OSM = Path(__file__).resolve().parents[1] / "data" / "osm"


def _independent_building_count(path: Path) -> int:
    """Building ways not used as a relation's outer ring, plus building multipolygons,
    counted straight from the XML (no hapsplan code)."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()

    def is_building(el) -> bool:
        tags = {t.get("k"): t.get("v") for t in el.findall("tag")}
        return any(tags.get(k, "no") != "no" for k in ("building", "building:part"))

    ways = {w.get("id"): w for w in root.iter("way")}
    rel_ways, n_rel = set(), 0
    for rel in root.iter("relation"):
        tags = {t.get("k"): t.get("v") for t in rel.findall("tag")}
        outers = [
            m.get("ref")
            for m in rel.findall("member")
            if m.get("type") == "way" and m.get("role", "") in ("outer", "")
        ]
        old_style = len(outers) == 1 and outers[0] in ways and is_building(ways[outers[0]])
        if tags.get("type") == "multipolygon" and (is_building(rel) or old_style):
            n_rel += 1
            rel_ways.update(outers)
    return n_rel + sum(1 for wid, w in ways.items() if is_building(w) and wid not in rel_ways)


@pytest.mark.parametrize(
    "name,loaded,levels,skipped",
    [
        ("west_oakland.osm.bz2", 23, 2, {}),
        (
            "village_10.068_48.135_10.071_48.137.osm",
            32,
            9,
            {"relation references missing ways": 1, "unclosed way": 1},
        ),
    ],
)
def test_real_osm_extracts_keep_every_building(tmp_path, name, loaded, levels, skipped):
    """Two published extracts (tests/data/SOURCES.md) where the old rule kept 2 of 23 and
    9 of 34: now every building with a usable outline is kept, and the skipped ones are
    the relation whose member ways lie outside the cut and a way cut open by it."""
    import bz2

    path = REAL_OSM / name
    if name.endswith(".bz2"):
        path = tmp_path / name.removesuffix(".bz2")
        path.write_bytes(bz2.decompress((REAL_OSM / name).read_bytes()))
    city = City.from_osm(path)
    rep = city.load_report
    assert rep.loaded + rep.n_skipped == _independent_building_count(path)
    assert (rep.loaded, rep.heights_from_levels, rep.skipped) == (loaded, levels, skipped)
    assert rep.heights_from_tag == 0 and rep.heights_assumed == loaded - levels
    assert rep.warning() is not None  # most heights are assumed, and the user is told
    old_rule = City.from_osm(path, default_height_m=None, levels_by_type={})
    assert old_rule.load_report.loaded == levels  # what the old loader kept


def test_sweep_workers_key_their_city_cache_on_every_key_the_loader_reads():
    """A sweep over default_height_m (or any [city] key build reads) must not reuse a city
    loaded with another value."""
    import inspect
    import re

    from hapsplan import build
    from hapsplan.sweep import worker

    source = inspect.getsource(build.load_city) + inspect.getsource(build._height_rule)
    read = set(re.findall(r"\bcc\.([a-z_]+)", source))
    assert read, "build.load_city no longer reads cc.<key>"
    assert read <= set(worker._CITY_LOAD_FIELDS), read - set(worker._CITY_LOAD_FIELDS)
