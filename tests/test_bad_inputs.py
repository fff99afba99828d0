"""Every bad input a user can give, in one table: exit status 2, one sentence, nothing written.

Each row is a command line (with the small input files it needs, written into an empty
working folder first) and a piece of the one sentence it must print. The command runs in
process through :func:`hapsplan.cli.main`; the test checks the exit status, that stderr is
exactly one line, a whole sentence starting with ``hapsplan``, with no traceback, that
stdout is empty, and that no file in the working folder was written, changed or removed.

The rows include the cases that other tests check one by one (``tests/test_cli.py``,
``tests/test_config.py``, ``tests/test_receivers.py``, ``tests/test_sweep.py``,
``tests/orbits``), so this table is the one list of what a user gets for bad input.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from hapsplan import cli
from hapsplan.config import parse_config
from hapsplan.region import HapsRegion
from hapsplan.validate import (
    GROUND_HEIGHT_M,
    HAPS_HEIGHT_M,
    PositionError,
    check_haps_in_region,
    position_problem,
    region_breaches,
)

DATA = Path(__file__).parent / "data"
YUMA = DATA / "orbits" / "almanac.yuma.week0149.405504.txt"
WALL_STREET_CENTRE = "40.70663,-74.00983"  # the default region centre p_c, to 1e-5 deg

RX_HEADER = "lat_deg,lon_deg,height_m\n"
RX_OK = "40.7066,-74.0098,1.5\n"


def _geojson_city() -> str:
    """A 6 x 6 block GeoJSON city (60 m buildings) in Berlin, as text."""
    features = []
    for i in range(6):
        for j in range(6):
            lat, lon = 52.5 + i * 0.0012, 13.4 + j * 0.00192
            ring = [
                [lon, lat],
                [lon + 0.0008, lat],
                [lon + 0.0008, lat + 0.0006],
                [lon, lat + 0.0006],
                [lon, lat],
            ]
            features.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "Polygon", "coordinates": [ring]},
                    "properties": {"height_roof": 60, "ground_elevation": 0},
                }
            )
    return json.dumps({"type": "FeatureCollection", "features": features})


def _rx_config(rows: str) -> dict[str, str]:
    return {"rx.csv": RX_HEADER + rows, "c.toml": '[receivers]\ncsv = "rx.csv"\n'}


def _fake_run(receivers_in_summary: int) -> dict[str, str]:
    """A run folder whose configuration now builds another number of receivers."""
    summary = {
        "best": {"count": 1},
        "by_count": {"1": {"haps": [{"lat_deg": 40.7, "lon_deg": -74.0, "alt_m": 2e4}]}},
        "threshold_m": 20.0,
        "settings": {"receivers": {"count": receivers_in_summary}},
    }
    return {"run/summary.json": json.dumps(summary), "run/config.toml": "[receivers]\ncount = 5\n"}


EVAL = ["evaluate", "--receivers", "5", "--haps"]

# (id, command line, files to write first, a piece of the sentence)
CASES = [
    # ---------------------------------------------------------------- HAPS positions
    ("haps-nan", [*EVAL, "nan,-74.007,20000"], {}, "its latitude is nan, not a finite number"),
    ("haps-inf-height", [*EVAL, "40.7,-74.0,inf"], {}, "its height is inf, not a finite"),
    ("haps-lat-95", [*EVAL, "95,-74.0,20000"], {}, "latitude 95 deg is outside [-90, 90] deg"),
    ("haps-lon-200", [*EVAL, "40.7,-200,20000"], {}, "longitude -200 deg is outside [-180, 180]"),
    ("haps-200-km", [*EVAL, "40.7,-74.0,200000"], {}, "height 200000 m is outside [-500, 100000]"),
    (
        "haps-underground",
        [*EVAL, f"{WALL_STREET_CENTRE},-500"],
        {},
        "is not above the ground: the region centre is at",
    ),
    ("haps-60-km", [*EVAL, f"{WALL_STREET_CENTRE},60000"], {}, "above the highest HAPS altitude"),
    ("haps-5-km", [*EVAL, f"{WALL_STREET_CENTRE},5000"], {}, "below the lowest HAPS altitude"),
    (
        "haps-beyond-extent",
        [*EVAL, "42.5,-74.0098,20000"],
        {},
        "beyond the feasible region's horizontal extent of 118.5 km",
    ),
    (
        "haps-below-10-deg",
        [*EVAL, "41.7,-74.0098,18100"],
        {},
        "below the minimum elevation 10 deg; pass --allow-outside",
    ),
    (
        "haps-second-of-two",
        [*EVAL, f"{WALL_STREET_CENTRE},20000", f"{WALL_STREET_CENTRE},30000"],
        {},
        "HAPS 2 (",
    ),
    ("haps-two-numbers", ["evaluate", "--haps", "40.9,-74.0"], {}, "--haps takes LAT,LON,ALT_M"),
    ("haps-words", ["evaluate", "--haps", "a,b,c"], {}, "--haps takes LAT,LON,ALT_M"),
    # ---------------------------------------------------------------- receivers CSV
    (
        "rx-lon-200",
        ["evaluate", "--config", "c.toml"],
        _rx_config("40.7,200,1.5\n"),
        "line 2 has an invalid coordinate: its longitude 200 deg is outside [-180, 180] deg",
    ),
    (
        "rx-lat-95",
        ["evaluate", "--config", "c.toml"],
        _rx_config(RX_OK + "95,-74.0,1.5\n"),
        "line 3 has an invalid coordinate: its latitude 95 deg",
    ),
    (
        "rx-nan",
        ["evaluate", "--config", "c.toml"],
        _rx_config("nan,-74.0,1.5\n"),
        "its latitude is nan, not a finite number",
    ),
    (
        "rx-height-100-km",
        ["evaluate", "--config", "c.toml"],
        _rx_config("40.7,-74.0,100000\n"),
        "its height 100000 m is outside [-500, 9000] m",
    ),
    (
        "rx-words",
        ["evaluate", "--config", "c.toml"],
        _rx_config("north,-74.0,1.5\n"),
        "line 2 has a non-numeric value",
    ),
    (
        "rx-short-row",
        ["evaluate", "--config", "c.toml"],
        _rx_config("40.7,-74.0\n"),
        "line 2 has the wrong number of fields",
    ),
    (
        "rx-no-header",
        ["evaluate", "--config", "c.toml"],
        {"rx.csv": "lat,lon\n1,2\n", "c.toml": '[receivers]\ncsv = "rx.csv"\n'},
        "lacks the header column(s) lat_deg, lon_deg, height_m",
    ),
    ("rx-empty", ["evaluate", "--config", "c.toml"], _rx_config(""), "has no receivers"),
    (
        "rx-empty-file",
        ["evaluate", "--config", "c.toml"],
        {"rx.csv": "", "c.toml": '[receivers]\ncsv = "rx.csv"\n'},
        "receiver file rx.csv is empty",
    ),
    (
        "rx-latin-1",
        ["evaluate", "--config", "c.toml"],
        {
            "rx.csv": RX_HEADER.encode() + b"40.7066,-74.0098,1.5\xb0\n",
            "c.toml": '[receivers]\ncsv = "rx.csv"\n',
        },
        "receiver file rx.csv is not UTF-8 text (byte 0xb0 at offset 45)",
    ),
    (
        "rx-semicolons",
        ["evaluate", "--config", "c.toml"],
        {
            "rx.csv": "lat_deg;lon_deg;height_m\n40.7066;-74.0098;1.5\n",
            "c.toml": '[receivers]\ncsv = "rx.csv"\n',
        },
        "its header is separated by ';', not commas",
    ),
    (
        "rx-missing",
        ["evaluate", "--config", "c.toml"],
        {"c.toml": '[receivers]\ncsv = "nowhere.csv"\n'},
        "file nowhere.csv does not exist",
    ),
    # ---------------------------------------------------------------- origins and ROI
    (
        "origin-nan-height",
        ["evaluate", "--config", "c.toml"],
        {"c.toml": "[city]\norigin_lla = [40.7, -74.0, nan]\n"},
        "city.origin_lla.2 must be a finite number (got nan)",
    ),
    (
        "origin-lon-200",
        ["evaluate", "--config", "c.toml"],
        {"c.toml": "[city]\norigin_lla = [40.7, 200.0, 0.0]\n"},
        "city.origin_lla.1 must be less than or equal to 180",
    ),
    (
        "origin-height-1e6",
        ["evaluate", "--config", "c.toml"],
        {"c.toml": "[city]\norigin_lla = [40.7, -74.0, 1e6]\n"},
        "city.origin_lla.2 must be less than or equal to 9000",
    ),
    (
        "roi-two-vertices",
        ["evaluate", "--config", "c.toml"],
        {"c.toml": "[city]\nroi_lla = [[40.70, -74.01], [40.71, -74.00]]\n"},
        "a region of interest needs at least 3 vertices",
    ),
    (
        "roi-lat-91",
        ["evaluate", "--config", "c.toml"],
        {"c.toml": "[city]\nroi_lla = [[91, -74.01], [40.71, -74.00], [40.70, -74.00]]\n"},
        "city.roi_lla.0.0 must be less than or equal to 90",
    ),
    (
        "roi-inf",
        ["evaluate", "--config", "c.toml"],
        {"c.toml": "[city]\nroi_lla = [[40.70, inf], [40.71, -74.00], [40.70, -74.00]]\n"},
        "city.roi_lla.0.1 must be a finite number (got inf)",
    ),
    (
        "roi-bowtie",
        ["evaluate", "--config", "c.toml"],
        {
            "c.toml": "[city]\nroi_lla = [[40.706, -74.010], [40.708, -74.008], "
            "[40.706, -74.008], [40.708, -74.010]]\n"
        },
        "roi_lla does not describe a simple polygon",
    ),
    # ---------------------------------------------------------------- city files
    (
        "city-unknown-type",
        ["evaluate", "--config", "c.toml"],
        {"city.txt": "hello\n", "c.toml": '[city]\nsource = "city.txt"\n'},
        "is of no type hapsplan reads: the accepted types are GeoJSON (.geojson, .json)",
    ),
    (
        "city-missing",
        ["evaluate", "--config", "c.toml"],
        {"c.toml": '[city]\nsource = "nowhere.geojson"\n'},
        "does not exist",
    ),
    (
        "city-geojson-projected",
        ["evaluate", "--config", "c.toml"],
        {
            "city.geojson": _geojson_city().replace("13.4", "980000.4"),
            "c.toml": '[city]\nsource = "city.geojson"\n',
        },
        "reproject a file in projected coordinates (metres or feet) to EPSG:4326",
    ),
    (
        "city-geojson-not-json",
        ["evaluate", "--config", "c.toml"],
        {"city.geojson": "{not json", "c.toml": '[city]\nsource = "city.geojson"\n'},
        "city.geojson",
    ),
    # ---------------------------------------------------------------- configuration
    (
        "config-typo",
        ["evaluate", "--config", "c.toml"],
        {"c.toml": "[receivers]\ncuont = 3\n"},
        "did you mean 'count'?",
    ),
    (
        "config-typo-in-a-model-section",
        ["evaluate", "--config", "c.toml"],
        {"c.toml": "[errors.satellite.los]\nsigma = 3\n"},
        "unknown key 'errors.satellite.los.sigma' in errors.satellite.los (did you mean 'sigma_m'",
    ),
    (
        "config-model-section-without-kind",
        ["evaluate", "--config", "c.toml"],
        {"c.toml": "[errors.satellite.los]\nsigma_m = 3\n"},
        "errors.satellite.los.kind is required (a section given in the file replaces its default",
    ),
    (
        "config-not-toml",
        ["evaluate", "--config", "c.toml"],
        {"c.toml": "[receivers\n"},
        "is not valid TOML",
    ),
    (
        "config-latin-1",
        ["evaluate", "--config", "c.toml"],
        {"c.toml": b"# caf\xe9\n[receivers]\ncount = 5\n"},
        "configuration file c.toml is not UTF-8 text (byte 0xe9 at offset 5), which TOML requires",
    ),
    ("config-missing", ["evaluate", "--config", "nowhere.toml"], {}, "does not exist"),
    ("run-odd-population", ["run", "--population", "7"], {}, "the population must be even"),
    ("run-receivers-0", ["run", "--receivers", "0"], {}, "receivers.count must be greater"),
    # ---------------------------------------------------------------- orbits
    (
        "yuma-20-years-off",
        ["evaluate", "--receivers", "5", "--config", "c.toml"],
        {
            "c.toml": f'[orbits]\nsource = "almanac"\npath = "{YUMA}"\n'
            'epoch_utc = "2042-02-17T16:00:00Z"\n'
        },
        "is more than 30 days from the time of applicability",
    ),
    (
        "tle-garbage",
        ["evaluate", "--config", "c.toml"],
        {"tle.txt": "not an orbit\nat all\n", "c.toml": '[orbits]\npath = "tle.txt"\n'},
        "line 2: not a TLE line",
    ),
    (
        "rinex-garbage",
        ["evaluate", "--config", "c.toml"],
        {"nav.rnx": "not rinex\n", "c.toml": '[orbits]\nsource = "rinex"\npath = "nav.rnx"\n'},
        "is not a RINEX file",
    ),
    # ---------------------------------------------------------------- run folders
    ("resume-nothing", ["run", "--resume", "nowhere"], {}, "has no checkpoint.json to resume"),
    ("report-nothing", ["report", "nowhere"], {}, "is not a finished hapsplan run"),
    (
        "run-over-a-run",
        ["run", "--out", "old"],
        {"old/checkpoint.json": "{}", "old/config.toml": ""},
        "old already holds a run; choose another --out or use --resume",
    ),
    (
        "run-bad-receivers",
        ["run", "--config", "c.toml", "--out", "new"],
        _rx_config("40.7,-74.0,1e5\n"),
        "its height 100000 m is outside",
    ),
    ("export-nothing", ["export", "nowhere", "--format", "kml"], {}, "is not a finished hapsplan"),
    ("export-format", ["export", "run", "--format", "shp"], _fake_run(5), "invalid choice: 'shp'"),
    ("export-no-format", ["export", "run"], _fake_run(5), "the following arguments are required"),
    (
        "export-out-folder",
        ["export", "run", "--format", "kml", "--out", "run"],
        _fake_run(5),
        "--out run is a folder; give the file to write, e.g. run/plan.kml",
    ),
    (
        "export-changed-inputs",
        ["export", "run", "--format", "geojson"],
        _fake_run(99),
        "no longer builds the run's scenario: it gives 5 receivers, summary.json 99",
    ),
    # ---------------------------------------------------------------- sweeps
    (
        "sweep-typo",
        ["sweep", "s.toml", "--workers", "0"],
        {"s.toml": '[grid]\n"optimizer.sede" = [1, 2]\n'},
        "optimizer.sede",
    ),
    (
        "sweep-bad-value",
        ["sweep", "s.toml", "--workers", "0"],
        {"s.toml": '[grid]\n"optimizer.threshold_m" = [20, -1]\n'},
        "must be greater than 0 (got -1)",
    ),
    (
        "sweep-workers-and-scheduler",
        ["sweep", "s.toml", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
        {"s.toml": '[grid]\n"optimizer.seed" = [1]\n'},
        "--workers sets the size of a local cluster",
    ),
]


def _snapshot(folder: Path) -> dict[str, tuple[int, int, str]]:
    """Every file under ``folder``: size, modification time [ns] and SHA-256."""
    out = {}
    for path in sorted(folder.rglob("*")):
        if path.is_file():
            st = path.stat()
            out[str(path.relative_to(folder))] = (
                st.st_size,
                st.st_mtime_ns,
                hashlib.sha256(path.read_bytes()).hexdigest(),
            )
        else:
            out[str(path.relative_to(folder)) + "/"] = (0, 0, "")
    return out


def _exit_status(argv: list[str]) -> int:
    try:
        return cli.main(argv)
    except SystemExit as exc:  # argparse's usage errors
        return int(exc.code)


@pytest.mark.parametrize(
    ("argv", "files", "message"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_bad_input_is_one_sentence_exit_2_and_writes_nothing(
    argv, files, message, tmp_path, monkeypatch, capsys
):
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        path = tmp_path / name
        path.write_bytes(text) if isinstance(text, bytes) else path.write_text(text)
    monkeypatch.chdir(tmp_path)
    before = _snapshot(tmp_path)
    code = _exit_status(argv)
    out, err = capsys.readouterr()
    assert code == 2, err
    assert message in err
    assert err.startswith("hapsplan") and err.endswith(".\n") and err.count("\n") == 1, err
    assert "Traceback" not in err and out == ""
    assert _snapshot(tmp_path) == before


def test_the_table_holds_every_case_once():
    ids = [c[0] for c in CASES]
    assert len(ids) == len(set(ids)) and len(ids) >= 45


def test_allow_outside_evaluates_with_one_warning_per_haps(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    inside = f"{WALL_STREET_CENTRE},20000"
    argv = [*EVAL, f"{WALL_STREET_CENTRE},60000", inside, "41.7,-74.0098,18100"]
    assert _exit_status([*argv, "--allow-outside", "--json"]) == 0
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert len(lines) == 2 and all(line.startswith("hapsplan: warning: HAPS ") for line in lines)
    assert "HAPS 1 (" in lines[0] and "22000 m" in lines[0] and "HAPS 3 (" in lines[1]
    result = json.loads(out)
    assert len(result["haps"]) == 3 and np.isfinite(result["with_haps_mean_crlb_m"])
    # without the flag the same HAPS are refused (the table above)
    assert _exit_status(argv) == 2
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ the checks themselves
@pytest.fixture(scope="module")
def region():
    return HapsRegion(np.array([40.7066, -74.0098, 10.0]))


def test_position_ranges_are_closed_intervals():
    lo, hi = GROUND_HEIGHT_M
    for lla in ([90.0, 180.0, lo], [-90.0, -180.0, hi], [0.0, 0.0, 0.0]):
        assert position_problem(lla, "ground") is None
    assert position_problem([0.0, 0.0, HAPS_HEIGHT_M[1]], "haps") is None
    assert "outside [-500, 9000] m" in position_problem([0.0, 0.0, hi + 1e-6], "ground")
    assert "outside [-500, 100000] m" in position_problem([0.0, 0.0, 1e5 + 1], "haps")
    assert "latitude" in position_problem([np.nextafter(90.0, 91.0), 0.0, 0.0])
    assert "not a finite number" in position_problem([0.0, -np.inf, 0.0])
    with pytest.raises(ValueError, match="kind"):
        position_problem([0.0, 0.0, 0.0], "satellite")


def test_the_schema_uses_the_same_ground_heights():
    lo, hi = GROUND_HEIGHT_M
    parse_config({"city": {"origin_lla": [40.7, -74.0, lo]}})
    parse_config({"city": {"origin_lla": [40.7, -74.0, hi]}})
    for h in (lo - 1.0, hi + 1.0):
        with pytest.raises(ValueError, match="origin_lla.2"):
            parse_config({"city": {"origin_lla": [40.7, -74.0, h]}})


def test_region_breaches_agree_with_the_region(region):
    """Points sampled in the region pass; the edges of the band and cone are where they stop."""
    rng = np.random.default_rng(3)
    inside = region.to_lla(region.sample(rng, 200))
    assert region_breaches(inside, region) == []
    # straight above p_c, 1 m under and over the altitude band
    lat, lon, _ = region.center_lla
    for alt, words in (
        (region.alt_min_m - 1.0, "below the lowest"),
        (22_001.0, "above the highest"),
    ):
        [(i, sentence, waivable)] = region_breaches([[lat, lon, alt]], region)
        assert i == 1 and words in sentence and waivable
    assert (
        region_breaches([[lat, lon, region.alt_min_m], [lat, lon, region.alt_max_m]], region) == []
    )
    # 20 km up, a little outside the cone: it lies within the box, so the elevation is named
    edge = region.edge_point_enu_m(200.0, 20_000.0)
    below = edge + 5.0 * np.array([np.sin(np.radians(200.0)), np.cos(np.radians(200.0)), 0.0])
    [(_, sentence, _)] = region_breaches(region.to_lla(below)[None], region)
    el = np.degrees(np.arctan2(below[2], np.hypot(below[0], below[1])))
    assert el < region.min_elevation_deg and "below the minimum elevation 10 deg" in sentence
    # far away at a valid altitude: beyond the horizontal extent (the box of the region)
    far = np.array([0.0, region.box_enu_m[1, 1] + 100.0, 19_000.0])
    lla_far = region.to_lla(far)
    lla_far[2] = 19_000.0
    [(_, sentence, _)] = region_breaches(lla_far[None], region)
    assert "horizontal extent of 118.5 km" in sentence


def test_a_haps_underground_is_refused_even_when_outside_is_allowed(region):
    lat, lon, h = region.center_lla
    with pytest.raises(PositionError, match="not above the ground: the region centre is at 10.0 m"):
        check_haps_in_region([[lat, lon, h - 500.0]], region, allow_outside=True)
    warnings = check_haps_in_region([[lat, lon, 60_000.0]], region, allow_outside=True)
    assert len(warnings) == 1 and warnings[0].endswith(
        "evaluated outside the feasible region as asked."
    )
    assert check_haps_in_region([[lat, lon, 20_000.0]], region) == []
