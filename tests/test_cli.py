"""The command line: the evaluate contract and one-sentence errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

from hapsplan import Scenario


def hapsplan(*args, check=True):
    proc = subprocess.run(
        [sys.executable, "-m", "hapsplan", *args], capture_output=True, text=True, timeout=300
    )
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


@pytest.fixture(scope="module")
def small_config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "small.toml"
    path.write_text("[receivers]\ncount = 15\n")
    return path


def test_evaluate_json_contract_matches_the_python_api(small_config):
    haps = "40.95,-74.0098,20000"
    out = json.loads(
        hapsplan("evaluate", "--config", str(small_config), "--haps", haps, "--json").stdout
    )
    for key in (
        "epoch_utc",
        "region_center_lla",
        "receivers",
        "satellite_only_mean_crlb_m",
        "with_haps_mean_crlb_m",
        "los_share",
        "satellites",
    ):
        assert key in out
    assert out["epoch_utc"].endswith("Z") and out["receivers"] == 15
    scenario = Scenario.from_toml(small_config)
    assert out["satellite_only_mean_crlb_m"] == pytest.approx(
        np.mean(scenario.satellite_only_crlb_m), rel=1e-12
    )
    assert out["with_haps_mean_crlb_m"] == pytest.approx(
        np.mean(scenario.crlb_m([[40.95, -74.0098, 20000.0]])), rel=1e-12
    )
    assert out["los_share"] == pytest.approx(scenario.satellite_los_share())
    assert all(
        s["el_deg"] >= 10.0 and 0 <= s["az_deg"] < 360 and s["name"] for s in out["satellites"]
    )
    # the CLI prints the API's result, key for key and in the same order
    api = scenario.evaluate([[40.95, -74.0098, 20000.0]]).to_dict()
    assert list(out) == list(api)
    assert out == json.loads(json.dumps(api))


def test_evaluation_without_haps_has_no_haps_keys(small_config):
    result = Scenario.from_toml(small_config).evaluate()
    assert result.haps is None and "haps" not in result.to_dict()
    assert "with_haps_mean_crlb_m" not in result.to_dict()
    assert result.receivers == 15 and result.roi_area_m2 > 0
    assert result.to_dict()["epoch_utc"] == result.epochs_utc[0]


def test_evaluate_text_names_its_inputs(small_config):
    text = hapsplan("evaluate", "--config", str(small_config)).stdout
    for word in (
        "city",
        "epoch (UTC)",
        "receivers      15",
        "ROI",
        "LOS share",
        "satellite-only mean 3D CRLB",
    ):
        assert word in text


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["evaluate", "--haps", "40.9,-74.0"], "--haps takes LAT,LON,ALT_M"),
        (["run", "--resume", "/no/such/run"], "has no checkpoint.json to resume from"),
        (["report", "/no/such/run"], "is not a finished hapsplan run"),
        (["evaluate", "--config", "/no/such.toml"], "does not exist"),
    ],
)
def test_bad_input_is_one_sentence_and_exit_2(args, message):
    proc = hapsplan(*args, check=False)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr and proc.stderr.strip().count("\n") == 0


def test_a_reader_that_goes_away_ends_the_command_quietly():
    """'hapsplan config | head -1': stdout's reader is gone; no error line, exit status 1."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "hapsplan", "config"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    proc.stdout.close()  # before the command writes: its first write finds no reader
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 1
    assert stderr == ""


def test_the_console_script_runs_main_and_leaves_the_final_collections_out(monkeypatch):
    """``hapsplan`` (and ``python -m hapsplan``) is :func:`hapsplan.cli.entry`: main's exit
    status, with the process's objects frozen so that the interpreter's final garbage
    collections do not walk them."""
    import gc
    from importlib.metadata import entry_points

    from hapsplan import cli

    (script,) = [e for e in entry_points(group="console_scripts") if e.name == "hapsplan"]
    assert script.value == "hapsplan.cli:entry"
    monkeypatch.setattr(cli, "main", lambda argv=None: 7)
    try:
        assert cli.entry() == 7
        assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()
    done = subprocess.run([sys.executable, "-m", "hapsplan", "--version"], capture_output=True)
    assert done.returncode == 0 and done.stdout.startswith(b"hapsplan ")
