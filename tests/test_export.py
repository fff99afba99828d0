"""plan.geojson and plan.kml: read back with GeoJSON and KML readers, checked against the run.

One small run (12 receivers, 3 generations) writes both files; the GeoJSON is read with
shapely (``shapely.geometry.shape``) and, where it is installed, with GDAL/OGR through
pyogrio, and the KML is parsed with ``xml.etree``. Each is compared with what
``summary.json`` says of the same run, computed there separately.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import shape

from hapsplan import cli, export, rundir
from hapsplan.config import RunConfig, parse_config
from hapsplan.geodesy import lla_to_enu
from hapsplan.receivers import WALL_STREET_ROI_LLA
from hapsplan.runner import run_experiment

KML = "{http://www.opengis.net/kml/2.2}"


def small_config(**sections) -> RunConfig:
    data = {
        "receivers": {"count": 12},
        "optimizer": {"population": 8, "generations": 3, "seed": 4},
        "output": {"figures": False, "report": False},
    }
    for key, value in sections.items():
        data.setdefault(key, {}).update(value)
    return parse_config(data)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("export") / "run"
    summary = run_experiment(small_config(), run_dir)
    return run_dir, summary


def _features(run_dir: Path, kind: str) -> list[dict]:
    doc = json.loads((run_dir / rundir.PLAN_GEOJSON).read_text())
    return [f for f in doc["features"] if f["properties"]["kind"] == kind]


def test_a_run_writes_both_plan_files(run):
    run_dir, _ = run
    names = {p.name for p in run_dir.iterdir()}
    assert {rundir.PLAN_GEOJSON, rundir.PLAN_KML} <= names
    assert not [n for n in names if n.endswith(".tmp")]


def test_geojson_is_strict_rfc7946_json(run):
    run_dir, _ = run

    def no_constants(name):
        raise AssertionError(f"{name} is not JSON")

    doc = json.loads((run_dir / rundir.PLAN_GEOJSON).read_text(), parse_constant=no_constants)
    assert doc["type"] == "FeatureCollection" and "crs" not in doc  # RFC 7946 Sec. 4
    kinds = {"haps", "receiver", "region_of_interest", "feasible_region"}
    assert {f["properties"]["kind"] for f in doc["features"]} == kinds
    for feature in doc["features"]:
        assert feature["type"] == "Feature"
        geom = shape(feature["geometry"])
        assert geom.is_valid
        xy = np.asarray(shapely.get_coordinates(geom, include_z=geom.has_z))
        assert np.all(np.abs(xy[:, 0]) <= 180.0) and np.all(np.abs(xy[:, 1]) <= 90.0)
        if feature["geometry"]["type"] == "Polygon":
            ring = feature["geometry"]["coordinates"][0]
            assert ring[0] == ring[-1]  # closed
            assert shapely.LinearRing(np.asarray(ring)[:, :2]).is_ccw  # right-hand rule


def test_haps_points_are_the_best_per_count_of_the_summary(run):
    run_dir, summary = run
    haps = _features(run_dir, "haps")
    assert all(shape(f["geometry"]).geom_type == "Point" for f in haps)
    by_count = summary["by_count"]
    assert sorted({f["properties"]["count"] for f in haps}) == sorted(int(k) for k in by_count)
    assert len(haps) == sum(int(k) for k in by_count)
    for f in haps:
        p = f["properties"]
        lon, lat, alt = f["geometry"]["coordinates"]
        want = by_count[str(p["count"])]["haps"][p["index"] - 1]
        assert (lat, lon, alt) == (want["lat_deg"], want["lon_deg"], want["alt_m"])
        assert alt == p["alt_m"] and 18_000.0 - 1e-3 <= alt <= 22_000.0 + 1e-3
        assert p["best"] == (p["count"] == summary["best"]["count"])
        assert p["mean_crlb_m"] == pytest.approx(by_count[str(p["count"])]["mean_m"], rel=1e-12)


def test_receiver_bounds_per_count_match_the_summary(run):
    run_dir, summary = run
    rx = _features(run_dir, "receiver")
    assert len(rx) == summary["settings"]["receivers"]["count"] == 12
    counts = [0, *sorted(int(k) for k in summary["by_count"])]
    keys = {export.crlb_property(c) for c in counts}
    for f in rx:
        assert shape(f["geometry"]).geom_type == "Point"
        assert set(f["properties"]) == {"kind", "index", *keys}
        assert -10.0 < f["geometry"]["coordinates"][2] < 30.0  # street level in Manhattan
    assert [f["properties"]["index"] for f in rx] == list(range(12))
    for c in counts:
        values = np.array([f["properties"][export.crlb_property(c)] for f in rx], dtype=float)
        stats = summary["satellite_only"] if c == 0 else summary["by_count"][str(c)]
        assert values.mean() == pytest.approx(stats["mean_m"], rel=1e-12)
        assert values.max() == pytest.approx(stats["worst_m"], rel=1e-12)
        assert int(np.argmax(values)) == stats["worst_receiver"]
    # more HAPS never hurt a receiver's bound on average here, and satellites only is worst
    sat = np.array([f["properties"]["crlb_m_count_0"] for f in rx])
    best = np.array([f["properties"][export.crlb_property(counts[-1])] for f in rx])
    assert np.all(best <= sat + 1e-9)


def test_regions_are_the_roi_and_the_feasible_outline(run):
    run_dir, summary = run
    [roi] = _features(run_dir, "region_of_interest")
    want = shapely.Polygon([(lon, lat) for lat, lon in WALL_STREET_ROI_LLA])
    assert shape(roi["geometry"]).equals(want)
    [outline] = _features(run_dir, "feasible_region")
    p = outline["properties"]
    assert (p["alt_min_m"], p["alt_max_m"], p["min_elevation_deg"]) == (18_000.0, 22_000.0, 10.0)
    centre = summary["settings"]["region_center_lla"]
    assert [p["center_lat_deg"], p["center_lon_deg"], p["center_height_m"]] == centre
    ring = np.asarray(outline["geometry"]["coordinates"][0])
    np.testing.assert_allclose(ring[:, 2], 22_000.0, atol=1e-6)
    # every vertex is on the 10 deg cone seen from p_c: its elevation there is 10 deg
    enu = lla_to_enu(ring[:, [1, 0, 2]], centre)
    elevation_deg = np.degrees(np.arctan2(enu[:, 2], np.hypot(enu[:, 0], enu[:, 1])))
    np.testing.assert_allclose(elevation_deg, 10.0, atol=1e-6)
    # about 118 km from p_c (the spherical estimate: 22 km at 10 deg on a 6371 km Earth)
    r_earth, el = 6_371e3, math.radians(10.0)
    slant = -r_earth * math.sin(el) + math.sqrt(
        (r_earth * math.sin(el)) ** 2 + 22e3 * (2 * r_earth + 22e3)
    )
    assert np.hypot(enu[:, 0], enu[:, 1]) == pytest.approx(slant * math.cos(el), rel=0.01)
    # the polygon holds p_c, the ROI and every HAPS of the plan
    poly = shape(outline["geometry"])
    assert poly.contains(shapely.Point(centre[1], centre[0])) and poly.contains(want)
    for f in _features(run_dir, "haps"):
        assert poly.contains(shapely.Point(f["geometry"]["coordinates"][:2]))


def test_gdal_reads_the_geojson(run):
    pyogrio = pytest.importorskip("pyogrio")
    from pyogrio.raw import read

    run_dir, summary = run
    path = run_dir / rundir.PLAN_GEOJSON
    info = pyogrio.read_info(path)
    assert info["crs"] == "EPSG:4326"
    meta, _, wkb, fields = read(path)
    geoms = shapely.from_wkb(wkb)
    column = dict(zip(meta["fields"], fields, strict=True))
    kinds = column["kind"]
    n_haps = sum(int(k) for k in summary["by_count"])
    assert list(kinds).count("haps") == n_haps and list(kinds).count("receiver") == 12
    is_haps = kinds == "haps"
    assert all(g.geom_type == "Point" and g.has_z for g in geoms[is_haps])
    np.testing.assert_array_equal(shapely.get_z(geoms[is_haps]), column["alt_m"][is_haps])
    rx = kinds == "receiver"
    np.testing.assert_allclose(
        np.mean(column["crlb_m_count_0"][rx]), summary["satellite_only"]["mean_m"], rtol=1e-12
    )


def _placemarks(folder) -> list:
    return folder.findall(f"{KML}Placemark")


def test_kml_has_a_folder_per_count_with_extruded_haps_and_coloured_receivers(run):
    run_dir, summary = run
    text = (run_dir / rundir.PLAN_KML).read_text(encoding="utf-8")
    assert text.startswith('<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns=')
    root = ET.parse(run_dir / rundir.PLAN_KML).getroot()
    doc = root.find(f"{KML}Document")
    assert "tau = 20.0 m" in doc.find(f"{KML}description").text
    folders = {f.find(f"{KML}name").text: f for f in doc.findall(f"{KML}Folder")}
    counts = sorted(int(k) for k in summary["by_count"])
    best = summary["best"]["count"]
    names = ["Region", "Satellites only"] + [
        f"{c} HAPS" + (" (chosen plan)" if c == best else "") for c in counts
    ]
    assert list(folders) == names
    assert [p.find(f"{KML}name").text for p in _placemarks(folders["Region"])] == [
        "Region of interest",
        "Feasible HAPS region (upper edge)",
    ]
    total = len(root.findall(f".//{KML}Placemark"))
    assert total == 2 + sum(counts) + 12 * (len(counts) + 1)
    styles = {s.get("id"): s for s in root.iter(f"{KML}Style")}
    rx_features = _features(run_dir, "receiver")
    for c, name in zip(counts, names[2:], strict=True):
        folder = folders[name]
        assert folder.find(f"{KML}visibility").text == ("1" if c == best else "0")
        haps = _placemarks(folder)
        assert len(haps) == c
        for index, pm in enumerate(haps, 1):
            point = pm.find(f"{KML}Point")
            assert point.find(f"{KML}extrude").text == "1"
            assert point.find(f"{KML}altitudeMode").text == "absolute"
            lon, lat, alt = (float(v) for v in point.find(f"{KML}coordinates").text.split(","))
            want = summary["by_count"][str(c)]["haps"][index - 1]
            assert (lat, lon, alt) == (want["lat_deg"], want["lon_deg"], want["alt_m"])
        [receivers] = folder.findall(f"{KML}Folder")
        for pm, f in zip(_placemarks(receivers), rx_features, strict=True):
            value = f["properties"][export.crlb_property(c)]
            k = export.crlb_class(math.inf if value is None else value, 20.0)
            rgb = export.UNBOUNDED_COLOUR if k < 0 else export.COLOUR_SCALE[k][1]
            style = styles[pm.find(f"{KML}styleUrl").text.lstrip("#")]
            colour = style.find(f"{KML}IconStyle/{KML}color").text
            assert colour == f"ff{rgb[4:6]}{rgb[2:4]}{rgb[0:2]}"  # KML aabbggrr
            assert pm.find(f"{KML}Point/{KML}altitudeMode").text == "clampToGround"


def test_colour_classes_follow_the_stated_scale():
    tau = 20.0
    assert [export.crlb_class(v, tau) for v in (0.0, 10.0, 10.01, 20.0, 30.0, 40.0, 40.1)] == [
        0,
        0,
        1,
        1,
        2,
        3,
        4,
    ]
    assert export.crlb_class(math.inf, tau) == -1 and export.crlb_class(math.nan, tau) == -1


def test_export_command_rebuilds_the_same_plan_for_an_old_run(run, tmp_path, capsys):
    run_dir, _ = run
    for fmt, name in (("geojson", "plan.geojson"), ("kml", "plan.kml")):
        out = tmp_path / f"again.{fmt}"
        assert cli.main(["export", str(run_dir), "--format", fmt, "--out", str(out)]) == 0
        assert capsys.readouterr().out == f"wrote {out}\n"
        if fmt == "geojson":
            assert json.loads(out.read_text()) == json.loads((run_dir / name).read_text())
        else:  # element ids are simplekml's counters; everything else is the same
            strip = [
                (el.tag, (el.text or "").strip())
                for el in ET.parse(out).getroot().iter()
                if el.tag != f"{KML}styleUrl"
            ]
            want = [
                (el.tag, (el.text or "").strip())
                for el in ET.parse(run_dir / name).getroot().iter()
                if el.tag != f"{KML}styleUrl"
            ]
            assert strip == want
    assert not list(tmp_path.glob(".*.tmp"))


def test_export_of_a_run_folder_without_plan_files_writes_them_there(run, tmp_path):
    run_dir, _ = run
    old = tmp_path / "old"
    old.mkdir()
    for name in (rundir.SUMMARY, rundir.CONFIG):
        (old / name).write_bytes((run_dir / name).read_bytes())
    path = export.export_run(old, "geojson")
    assert path == old / rundir.PLAN_GEOJSON
    assert json.loads(path.read_text()) == json.loads((run_dir / rundir.PLAN_GEOJSON).read_text())
    with pytest.raises(ValueError, match="unknown export format 'shp'"):
        export.export_run(old, "shp")


def test_satellites_alone_meeting_tau_is_said_so(tmp_path, monkeypatch, capsys):
    """With tau above the satellite-only bound the outcome says no HAPS are needed."""
    config = small_config(optimizer={"threshold_m": 40.0, "generations": 2})
    summary = run_experiment(config, tmp_path / "open")
    sat = summary["satellite_only_mean_crlb_m"]
    assert sat <= 40.0
    assert summary["outcome"] == f"satellites alone meet τ ({sat:.2f} m ≤ 40 m); no HAPS needed"
    assert summary["by_count"] and summary["best"]["count"] >= 1  # still reported
    toml = tmp_path / "open.toml"
    toml.write_text(
        "[receivers]\ncount = 12\n[optimizer]\npopulation = 8\ngenerations = 2\nseed = 4\n"
        "threshold_m = 40.0\n[output]\nfigures = false\nreport = false\n"
    )
    assert cli.main(["run", "--config", str(toml), "--out", str(tmp_path / "cli"), "--quiet"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]  # the outcome comes last
    assert line.startswith("satellites alone meet τ (") and "; no HAPS needed; best found " in line
    assert "HAPS meet the" not in line and "-0.0" not in line
