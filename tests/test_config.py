"""Configuration: validation messages, TOML round trip, CLI exit status."""

import subprocess
import sys
import tomllib

import pytest

from hapsplan.config import ConfigError, RunConfig, load_config, parse_config, to_commented_toml
from hapsplan.scenario import Scenario


def test_default_round_trips_through_commented_toml(tmp_path):
    text = to_commented_toml(RunConfig())
    path = tmp_path / "default.toml"
    path.write_text(text)
    assert load_config(path) == RunConfig()
    assert tomllib.loads(text)["optimizer"]["threshold_m"] == 20.0


def test_non_default_round_trips(tmp_path):
    data = {
        "receivers": {"count": 17, "seed": 5},
        "orbits": {"epoch_utc": "2026-03-09T18:30:00Z", "time_aggregate": "max"},
        "optimizer": {"preset": "robust", "population": 20, "generations": 3},
        "errors": {"haps": {"los": {"kind": "gaussian", "sigma_m": 5.0}}},
    }
    config = parse_config(data)
    path = tmp_path / "c.toml"
    path.write_text(to_commented_toml(config))
    assert load_config(path) == config


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        ({"city": {"sourc": "x"}}, "unknown key 'city.sourc' in city (did you mean 'source'?)"),
        ({"optimiser": {}}, "unknown key 'optimiser' in the top level (did you mean 'optimizer'?)"),
        ({"receivers": {"count": 0}}, "receivers.count must be greater than or equal to 1"),
        ({"orbits": {"elevation_mask_deg": 95}}, "orbits.elevation_mask_deg [deg] must be less"),
        ({"haps": {"alt_min_m": 30000}}, "haps.alt_max_m must be greater than haps.alt_min_m"),
        ({"city": {"source": "/no/such/city.geojson"}}, "does not exist"),
        ({"orbits": {"source": "almanac"}}, "orbit source 'almanac' needs a path"),
        ({"optimizer": {"population": 51}}, "the population must be even"),
        ({"optimizer": {"preset": "fast"}}, "optimizer.preset must be 'paper' or 'robust'"),
        (
            {"errors": {"haps": {"los": {"kind": "gaussian"}}}},
            "a gaussian error model needs sigma_m",
        ),
        (
            {
                "errors": {
                    "haps": {
                        "nlos": {
                            "kind": "mixture",
                            "means_m": [1],
                            "sigmas_m": [1],
                            "weights": [0.5],
                        }
                    }
                }
            },
            "mixture weights must sum to 1",
        ),
        ({"orbits": {"window_start_utc": "2026-03-09T00:00:00Z"}}, "an epoch window needs"),
    ],
)
def test_invalid_configs_give_one_sentence(data, expected):
    with pytest.raises(ConfigError) as info:
        parse_config(data, where="case.toml")
    message = str(info.value)
    assert message.startswith("case.toml: ")
    assert expected in message
    assert message.endswith(".") and "\n" not in message


def test_unparsable_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[city\nsource = 1")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.toml")


def test_relative_paths_are_relative_to_the_file(tmp_path):
    (tmp_path / "rx.csv").write_text("lat_deg,lon_deg,height_m\n40.7,-74.0,1.5\n")
    path = tmp_path / "c.toml"
    path.write_text('[receivers]\ncsv = "rx.csv"\n')
    assert load_config(path).receivers.csv == tmp_path / "rx.csv"


def test_epoch_window_expands():
    from datetime import UTC, datetime

    oc = parse_config(
        {
            "orbits": {
                "window_start_utc": "2026-03-09T00:00:00Z",
                "window_end_utc": "2026-03-09T02:00:00Z",
                "window_step_s": 3600,
            }
        }
    ).orbits
    assert oc.resolved_epochs_utc(datetime(2000, 1, 1, tzinfo=UTC)) == [
        datetime(2026, 3, 9, h, tzinfo=UTC) for h in range(3)
    ]


def test_cli_bad_config_exits_2_with_one_line(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[receivers]\ncuont = 3\n")
    proc = subprocess.run(
        [sys.executable, "-m", "hapsplan", "evaluate", "--config", str(path)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "did you mean 'count'?" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_cli_config_prints_loadable_toml(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "hapsplan", "config"], capture_output=True, text=True, check=True
    )
    path = tmp_path / "printed.toml"
    path.write_text(proc.stdout)
    assert load_config(path) == RunConfig()


def _grid_city_geojson(path, n=6, block_deg=0.0012, lat0=52.5, lon0=13.4):
    import json

    features = []
    for i in range(n):
        for j in range(n):
            lat, lon = lat0 + i * block_deg, lon0 + j * block_deg * 1.6
            ring = [
                [lon, lat],
                [lon + block_deg, lat],
                [lon + block_deg, lat + block_deg * 0.6],
                [lon, lat + block_deg * 0.6],
                [lon, lat],
            ]
            features.append(
                {
                    "type": "Feature",
                    "properties": {"height_m": 30.0 + 5 * ((i + j) % 4)},
                    "geometry": {"type": "Polygon", "coordinates": [ring]},
                }
            )
    path.write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    return path


def test_own_city_without_roi_uses_the_model_interior(tmp_path):
    import numpy as np

    city = _grid_city_geojson(tmp_path / "grid.geojson")
    config = parse_config(
        {
            "city": {
                "source": str(city),
                "height_property": "height_m",
                "height_units": "m",
                "ground_property": None,
                "margin_m": 100.0,
            },
            "receivers": {"count": 12},
        }
    )
    scenario = Scenario.from_config(config)
    lat, lon = scenario.receivers_lla[:, 0], scenario.receivers_lla[:, 1]
    assert np.all((lat > 52.5) & (lat < 52.5 + 6 * 0.0012) & (lon > 13.4))
    assert np.all(np.isfinite(scenario.satellite_only_crlb_m))
    roi = np.asarray(scenario.provenance["roi_lla"])
    assert roi.shape == (4, 2) and abs(scenario.region.center_lla[0] - roi[:, 0].mean()) < 1e-6


def test_own_city_too_small_for_its_margin(tmp_path):
    from hapsplan.receivers import ReceiverError

    city = _grid_city_geojson(tmp_path / "tiny.geojson", n=2)
    config = parse_config(
        {
            "city": {
                "source": str(city),
                "height_property": "height_m",
                "height_units": "m",
                "ground_property": None,
                "margin_m": 500.0,
            }
        }
    )
    with pytest.raises(ReceiverError, match="too small to keep a 500 m margin"):
        Scenario.from_config(config)
