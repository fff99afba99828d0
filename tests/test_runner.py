"""The run folder: atomic checkpoints, interruption, resume, determinism and multi-epoch runs.

Runs use the embedded Wall Street scenario with a reduced budget (10 receivers, population
8, 6 generations), which takes a fraction of a second. "Identical" means the summaries agree
exactly apart from the timing fields and the folder they were written to.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hapsplan import cli, rundir
from hapsplan.config import RunConfig, parse_config, to_commented_toml
from hapsplan.orbits import DEFAULT_EPOCH_UTC
from hapsplan.runner import CHECKPOINT, HISTORY, SUMMARY, RunInterrupted, run_experiment
from hapsplan.scenario import Scenario

SMALL = {
    "receivers": {"count": 10},
    "optimizer": {"population": 8, "generations": 6},
    # a checkpoint after every generation, so that these tests can stop a run at any one;
    # the default time-based policy has its own test
    "output": {"figures": False, "report": False, "checkpoint_interval_s": 0.0},
}
TIMING_KEYS = ("elapsed_s", "timing_s", "run_dir")


def small_config(**sections) -> RunConfig:
    data = json.loads(json.dumps(SMALL))
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    return parse_config(data)


def comparable(summary: dict) -> dict:
    """A summary without its timing fields and without where it was written."""
    out = {k: v for k, v in summary.items() if k not in TIMING_KEYS}
    settings = dict(out["settings"])
    config = dict(settings["config"])
    config["output"] = {
        k: v for k, v in config["output"].items() if k not in ("dir", "checkpoint_interval_s")
    }
    settings["config"] = config
    settings["overrides"] = {k: v for k, v in settings["overrides"].items() if k != "output.dir"}
    out["settings"] = settings
    return out


def read_summary(run_dir: Path) -> dict:
    return json.loads((run_dir / SUMMARY).read_text(encoding="utf-8"))


def written(summary: dict) -> dict:
    """The summary.json a run wrote (as a reader sees it: non-finite values are null)."""
    return read_summary(Path(summary["run_dir"]))


def checkpoint_generation(run_dir: Path) -> int:
    saved = json.loads((run_dir / CHECKPOINT).read_text(encoding="utf-8"))
    return int(saved["state"]["generation"])


@pytest.fixture(scope="module")
def small_toml(tmp_path_factory) -> Path:
    """The small configuration as a file, for the command line."""
    path = tmp_path_factory.mktemp("config") / "small.toml"
    path.write_text(to_commented_toml(small_config()), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted run of the small configuration (seed 1)."""
    run_dir = tmp_path_factory.mktemp("reference") / "run"
    run_experiment(small_config(), run_dir)
    return run_dir


# --------------------------------------------------------------------------- determinism
def test_same_seed_gives_the_same_summary(tmp_path, reference):
    summary = run_experiment(small_config(), tmp_path / "again")
    assert comparable(written(summary)) == comparable(read_summary(reference))
    assert (tmp_path / "again" / HISTORY).read_text() == (reference / HISTORY).read_text()
    other = run_experiment(small_config(optimizer={"seed": 2}), tmp_path / "seed2")
    assert comparable(written(other))["best"] != comparable(written(summary))["best"]


def test_run_folder_contents_are_readable_and_complete(reference):
    names = {p.name for p in reference.iterdir()}
    plans = {rundir.PLAN_GEOJSON, rundir.PLAN_KML}
    assert names == {"config.toml", CHECKPOINT, HISTORY, SUMMARY, *plans}  # no temporary files
    mask = os.umask(0)
    os.umask(mask)
    for path in reference.iterdir():
        assert path.stat().st_mode & 0o777 == 0o666 & ~mask, path.name
    saved = json.loads((reference / CHECKPOINT).read_text(encoding="utf-8"))
    assert saved["state"]["generation"] == 6
    assert len((reference / HISTORY).read_text().splitlines()) == 1 + 7  # header, gens 0-6


# --------------------------------------------------------------------------- resume in-process
def test_interrupt_then_resume_gives_the_uninterrupted_result(tmp_path, reference):
    run_dir = tmp_path / "run"

    def ctrl_c(state):
        if state.generation == 3:
            raise KeyboardInterrupt

    with pytest.raises(RunInterrupted) as info:
        run_experiment(small_config(), run_dir, on_generation=ctrl_c)
    assert info.value.generation == 3
    assert str(info.value) == (
        f"interrupted after generation 3; continue with 'hapsplan run --resume {run_dir}'"
    )
    assert checkpoint_generation(run_dir) == 3
    assert not (run_dir / SUMMARY).exists()

    summary = run_experiment(None, run_dir, resume=True)
    assert summary["timing_s"]["resumed"] is True
    assert comparable(written(summary)) == comparable(read_summary(reference))
    assert (run_dir / HISTORY).read_text() == (reference / HISTORY).read_text()
    assert (run_dir / CHECKPOINT).read_text() != ""
    ref_state = json.loads((reference / CHECKPOINT).read_text())["state"]
    assert json.loads((run_dir / CHECKPOINT).read_text())["state"] == ref_state


def test_checkpoints_by_time_and_on_ctrl_c_resume_to_the_uninterrupted_result(
    tmp_path, reference, monkeypatch
):
    """With ``checkpoint_interval_s`` the checkpoint is written once that much time has
    passed since the optimisation started or the last one, after the last generation and on
    Ctrl-C; resuming from such a checkpoint gives the uninterrupted run exactly."""
    from hapsplan import optimize, runner

    clock = {"t": 0.0}  # every generation takes 1 s on this clock
    real_step = optimize.ASDNSGA2.step

    def step(self, state):
        clock["t"] += 1.0
        return real_step(self, state)

    monkeypatch.setattr(optimize.ASDNSGA2, "step", step)
    monkeypatch.setattr(runner, "time", type("Clock", (), {"perf_counter": lambda: clock["t"]}))
    saved: list[int] = []
    real_replace = os.replace

    def replace(src, dst):
        if Path(dst).name == CHECKPOINT:
            saved.append(json.loads(Path(src).read_text())["state"]["generation"])
        return real_replace(src, dst)

    monkeypatch.setattr(rundir.os, "replace", replace)
    by_time = small_config(output={"checkpoint_interval_s": 2.5})
    run_experiment(by_time, tmp_path / "whole")
    assert saved == [3, 6]  # t = 3 (>= 2.5 after the start at 0) and the last generation
    assert comparable(read_summary(tmp_path / "whole")) == comparable(read_summary(reference))

    saved.clear()

    def ctrl_c(state):
        if state.generation == 5:
            raise KeyboardInterrupt

    run_dir = tmp_path / "run"
    with pytest.raises(RunInterrupted) as info:
        run_experiment(by_time, run_dir, on_generation=ctrl_c)
    assert saved == [3, 5]  # Ctrl-C writes the last complete generation
    assert info.value.generation == 5 == checkpoint_generation(run_dir)
    summary = run_experiment(None, run_dir, resume=True)
    assert saved == [3, 5, 6]
    assert comparable(written(summary)) == comparable(read_summary(reference))
    assert (run_dir / HISTORY).read_text() == (reference / HISTORY).read_text()
    ref_state = json.loads((reference / CHECKPOINT).read_text())["state"]
    assert json.loads((run_dir / CHECKPOINT).read_text())["state"] == ref_state


def test_ctrl_c_before_the_first_checkpoint_writes_one_and_resumes_exactly(tmp_path, reference):
    # the default interval (seconds) is far longer than this run's first generations
    config = small_config(output={"checkpoint_interval_s": 3600.0})

    def ctrl_c(state):
        if state.generation == 2:
            raise KeyboardInterrupt

    run_dir = tmp_path / "run"
    with pytest.raises(RunInterrupted) as info:
        run_experiment(config, run_dir, on_generation=ctrl_c)
    assert info.value.generation == 2 == checkpoint_generation(run_dir)
    summary = run_experiment(None, run_dir, resume=True)
    assert comparable(written(summary)) == comparable(read_summary(reference))
    assert (run_dir / HISTORY).read_text() == (reference / HISTORY).read_text()


def test_checkpoint_keeps_infinite_and_nan_values_exactly(tmp_path):
    # a 50 deg mask leaves receivers unobservable: every objective value is inf; generation
    # 0 has no crossover (sbx_fraction NaN). Both must read back as they were.
    config = small_config(orbits={"elevation_mask_deg": 50.0})
    run_experiment(config, tmp_path / "whole")
    whole = read_summary(tmp_path / "whole")
    assert whole["best"]["mean_crlb_m"] is None  # unbounded, written as null

    def ctrl_c(state):
        if state.generation == 2:
            raise KeyboardInterrupt

    run_dir = tmp_path / "run"
    with pytest.raises(RunInterrupted):
        run_experiment(config, run_dir, on_generation=ctrl_c)
    state = json.loads((run_dir / CHECKPOINT).read_text())["state"]
    assert np.all(np.isinf(state["f1"]))
    assert np.isnan(state["history"][0]["sbx_fraction"])
    from hapsplan.optimize import OptimizerState

    # NaN != NaN, so compare the JSON texts (json writes NaN and Infinity as such)
    assert json.dumps(OptimizerState.from_dict(state).to_dict()) == json.dumps(state)
    run_experiment(None, run_dir, resume=True)
    assert comparable(read_summary(run_dir)) == comparable(whole)
    assert (run_dir / HISTORY).read_text() == (tmp_path / "whole" / HISTORY).read_text()


def test_interrupt_during_a_checkpoint_write_resumes_from_the_previous_one(
    tmp_path, reference, monkeypatch
):
    run_dir = tmp_path / "run"
    real_replace = os.replace
    calls = {"n": 0}

    def replace_then_ctrl_c(src, dst):
        # the checkpoint of generation 3 is being written when Ctrl-C arrives
        if (
            Path(dst).name == CHECKPOINT
            and json.loads(Path(src).read_text())["state"]["generation"] == 3
        ):
            calls["n"] += 1
            raise KeyboardInterrupt
        return real_replace(src, dst)

    monkeypatch.setattr(rundir.os, "replace", replace_then_ctrl_c)
    with pytest.raises(RunInterrupted) as info:
        run_experiment(small_config(), run_dir)
    monkeypatch.setattr(rundir.os, "replace", real_replace)
    assert calls["n"] == 1
    assert info.value.generation == 2 == checkpoint_generation(run_dir)
    assert not list(run_dir.glob(".*.tmp"))
    summary = run_experiment(None, run_dir, resume=True)
    assert comparable(written(summary)) == comparable(read_summary(reference))


def test_resume_ignores_a_half_written_temporary_file(tmp_path, reference):
    run_dir = tmp_path / "run"

    def ctrl_c(state):
        if state.generation == 2:
            raise KeyboardInterrupt

    with pytest.raises(RunInterrupted):
        run_experiment(small_config(), run_dir, on_generation=ctrl_c)
    # what a process killed in the middle of writing the next checkpoint leaves behind
    good = (run_dir / CHECKPOINT).read_text()
    stale = run_dir / f".{CHECKPOINT}.k1ll3d.tmp"
    stale.write_text(good[: len(good) // 2])
    summary = run_experiment(None, run_dir, resume=True)
    assert not stale.exists()
    assert comparable(written(summary)) == comparable(read_summary(reference))


def test_resume_of_a_run_with_relative_input_paths_from_another_folder(tmp_path, monkeypatch):
    from importlib import resources

    tle = resources.files("hapsplan") / "data" / "orbits" / "gps-ops_2026-03-09.txt"
    (tmp_path / "inputs").mkdir()
    (tmp_path / "inputs" / "gps.txt").write_text(tle.read_text(encoding="ascii"))
    monkeypatch.chdir(tmp_path / "inputs")
    config = small_config(orbits={"source": "tle", "path": "gps.txt"})

    def ctrl_c(state):
        if state.generation == 2:
            raise KeyboardInterrupt

    with pytest.raises(RunInterrupted):
        run_experiment(config, tmp_path / "run", on_generation=ctrl_c)
    monkeypatch.chdir(tmp_path)
    summary = run_experiment(None, tmp_path / "run", resume=True)
    assert summary["settings"]["config"]["orbits"]["path"] == str(tmp_path / "inputs" / "gps.txt")
    fresh = run_experiment(
        small_config(orbits={"source": "tle", "path": str(tmp_path / "inputs" / "gps.txt")}),
        tmp_path / "fresh",
    )
    assert comparable(written(summary)) == comparable(written(fresh))


# --------------------------------------------------------------------------- the command line
def test_run_refuses_a_folder_that_holds_a_run(tmp_path, capsys, reference, small_toml):
    before = {p.name: p.stat().st_mtime_ns for p in reference.iterdir()}
    rc = cli.main(["run", "--config", str(small_toml), "--out", str(reference), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err == (
        f"hapsplan: {reference} already holds a run; choose another --out or use --resume.\n"
    )
    assert {p.name: p.stat().st_mtime_ns for p in reference.iterdir()} == before


def test_progress_callback_sees_every_generation_once(tmp_path):
    seen = []
    run_experiment(
        small_config(), tmp_path / "run", progress=lambda rec, total: seen.append((rec, total))
    )
    assert [rec.generation for rec, _ in seen] == [1, 2, 3, 4, 5, 6]
    assert {total for _, total in seen} == {6}
    history = (tmp_path / "run" / HISTORY).read_text().splitlines()
    last = history[-1].split(",")
    assert int(last[2]) == seen[-1][0].best_count
    assert float(last[3]) == pytest.approx(seen[-1][0].best_f1, abs=5e-7)


def test_library_run_prints_nothing_and_the_cli_prints_progress(tmp_path, capsys, small_toml):
    run_experiment(small_config(), tmp_path / "quiet")
    assert capsys.readouterr() == ("", "")
    rc = cli.main(["run", "--config", str(small_toml), "--out", str(tmp_path / "cli")])
    captured = capsys.readouterr()
    assert rc == 0
    lines = captured.err.splitlines()  # stderr is no terminal here: one line per generation
    assert [line.split(":")[0] for line in lines] == [f"generation {g}/6" for g in range(1, 7)]
    assert all(line.endswith(" evaluations") and "CRLB=" in line for line in lines)
    assert str(tmp_path / "cli") in captured.out


def test_resume_of_a_folder_without_a_checkpoint_is_bad_input(tmp_path, capsys):
    rc = cli.main(["run", "--resume", str(tmp_path)])
    assert rc == 2
    assert capsys.readouterr().err == f"hapsplan: {tmp_path} has no {CHECKPOINT} to resume from.\n"


#: ``python -m hapsplan`` with each generation slowed by 0.3 s and the step after generation
#: 2 waiting a minute, so that a signal sent once generation 2 is saved finds the run in the
#: middle of the optimisation however busy the machine is; the rest is the command line.
#: The wait is in short sleeps: a signal the kernel hands to another thread (Embree's) does
#: not wake the main thread's sleep, and Python runs the handler only when it wakes.
SLOW_CLI = (
    "import sys, time\n"
    "from hapsplan import optimize\n"
    "step = optimize.ASDNSGA2.step\n"
    "def slow_step(self, state):\n"
    "    for _ in range(3 if state.generation < 2 else 600):\n"
    "        time.sleep(0.1)\n"
    "    return step(self, state)\n"
    "optimize.ASDNSGA2.step = slow_step\n"
    "from hapsplan.cli import main\n"
    "raise SystemExit(main(sys.argv[1:]))\n"
)


def _default_sigint() -> None:
    """In the child before exec: Ctrl-C as in a terminal's foreground job. A test run started
    in the background of a non-interactive shell ignores SIGINT, an ignored signal stays
    ignored across ``exec``, and Python then installs no KeyboardInterrupt handler."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_and_wait(run_dir: Path, config: Path, generation: int) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_CLI, "run", "--config", str(config), "--out", str(run_dir)]
        + ["--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_sigint,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if checkpoint_generation(run_dir) >= generation:
                return proc
        except (OSError, ValueError, KeyError):
            pass  # not written yet
        if proc.poll() is not None:
            break
        time.sleep(0.02)
    proc.kill()
    out, err = proc.communicate()
    pytest.fail(f"the run did not reach generation {generation}: rc {proc.returncode}, {err}")


def _resume_cli(run_dir: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "hapsplan", "run", "--resume", str(run_dir), "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_sigint_stops_cleanly_and_resume_gives_the_uninterrupted_result(
    tmp_path, reference, small_toml
):
    run_dir = tmp_path / "run"
    proc = _start_and_wait(run_dir, small_toml, 2)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    saved = checkpoint_generation(run_dir)
    assert 2 <= saved < 6
    assert err == (
        f"hapsplan: interrupted after generation {saved}; continue with "
        f"'hapsplan run --resume {run_dir}'\n"
    )
    assert not (run_dir / SUMMARY).exists()
    assert not list(run_dir.glob(".*.tmp"))

    done = _resume_cli(run_dir)
    assert done.returncode == 0, done.stderr
    assert str(run_dir) in done.stdout
    assert comparable(read_summary(run_dir)) == comparable(read_summary(reference))
    assert (run_dir / HISTORY).read_text() == (reference / HISTORY).read_text()


def test_sigint_with_figure_workers_running_is_one_line(tmp_path):
    """Ctrl-C while figure worker processes wait for the end of the optimisation: the run
    stops with its one line (the workers ignore SIGINT and are shut down by the run)."""
    config = tmp_path / "figures.toml"
    config.write_text(
        to_commented_toml(small_config(output={"figures": True, "report": False})),
        encoding="utf-8",
    )
    run_dir = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-c", "import hapsplan.report.workers as w; w.MIN_CPUS = 1\n" + SLOW_CLI]
        + ["run", "--config", str(config), "--out", str(run_dir), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
        preexec_fn=_default_sigint,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if checkpoint_generation(run_dir) >= 2:
                break
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.02)
    time.sleep(1.0)  # the workers are up by now
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the whole process group
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    saved = checkpoint_generation(run_dir)
    assert err == (
        f"hapsplan: interrupted after generation {saved}; continue with "
        f"'hapsplan run --resume {run_dir}'\n"
    )


def test_sigkill_leaves_a_valid_checkpoint_and_resume_gives_the_same_result(
    tmp_path, reference, small_toml
):
    run_dir = tmp_path / "run"
    proc = _start_and_wait(run_dir, small_toml, 2)
    proc.kill()
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    saved = checkpoint_generation(run_dir)  # parses: never half-written
    assert 2 <= saved < 6
    assert not (run_dir / SUMMARY).exists()

    done = _resume_cli(run_dir)
    assert done.returncode == 0, done.stderr
    assert comparable(read_summary(run_dir)) == comparable(read_summary(reference))
    assert read_summary(run_dir)["timing_s"]["resumed"] is True


# --------------------------------------------------------------------------- epochs
def test_one_epoch_list_is_the_default_scenario_bit_for_bit(tmp_path, reference):
    default = Scenario.from_config(small_config())
    listed = Scenario.from_config(
        small_config(orbits={"epochs_utc": [DEFAULT_EPOCH_UTC.isoformat()]})
    )
    assert listed.epochs_utc == default.epochs_utc == (DEFAULT_EPOCH_UTC,)
    for a, b in zip(default.satellite_links, listed.satellite_links, strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    rng = np.random.default_rng(7)
    haps = default.region.sample(rng, 5 * 3).reshape(5, 3, 3)
    active = rng.random((5, 3)) < 0.7
    np.testing.assert_array_equal(
        default.mean_crlb_m(haps, active), listed.mean_crlb_m(haps, active)
    )
    np.testing.assert_array_equal(default.satellite_only_crlb_m, listed.satellite_only_crlb_m)

    summary = run_experiment(
        small_config(orbits={"epochs_utc": [DEFAULT_EPOCH_UTC.isoformat()]}),
        tmp_path / "listed",
    )
    a, b = comparable(written(summary)), comparable(read_summary(reference))
    assert a["settings"]["config"]["orbits"]["epochs_utc"] is not None
    for s in (a, b):
        s["settings"]["config"]["orbits"]["epochs_utc"] = None
    assert a == b
    assert "by_epoch" not in summary


@pytest.mark.parametrize("aggregate", ["mean", "max"])
def test_multi_epoch_run_reports_each_epoch_and_plots_them(tmp_path, aggregate):
    orbits = {
        "window_start_utc": "2026-03-09T12:00:00Z",
        "window_end_utc": "2026-03-09T20:00:00Z",
        "window_step_s": 4 * 3600.0,
        "time_aggregate": aggregate,
    }
    config = small_config(
        orbits=orbits, output={"figures": aggregate == "mean", "formats": ["png", "pdf"]}
    )
    summary = run_experiment(config, tmp_path / "run")
    epochs = ["2026-03-09T12:00:00Z", "2026-03-09T16:00:00Z", "2026-03-09T20:00:00Z"]
    assert summary["settings"]["epochs_utc"] == epochs
    assert summary["settings"]["time_aggregate"] == aggregate
    by_epoch = summary["by_epoch"]
    assert [e["epoch_utc"] for e in by_epoch] == epochs

    scenario = Scenario.from_config(config)
    best = np.array([[h["lat_deg"], h["lon_deg"], h["alt_m"]] for h in summary["best"]["haps"]])
    enu = scenario.haps_lla_to_region_enu(best)[None]
    per_epoch = scenario.crlb_batch_m(enu)[:, 0].mean(axis=-1)  # (E,)
    sat_epoch = scenario.crlb_batch_m(np.zeros((1, 0, 3)))[:, 0].mean(axis=-1)
    np.testing.assert_allclose([e["best_mean_crlb_m"] for e in by_epoch], per_epoch, rtol=1e-12)
    np.testing.assert_allclose(
        [e["satellite_only_mean_crlb_m"] for e in by_epoch], sat_epoch, rtol=1e-12
    )
    # the objective of the chosen configuration is the aggregate of its per-epoch means
    combine = np.mean if aggregate == "mean" else np.max
    assert summary["best"]["mean_crlb_m"] == pytest.approx(combine(per_epoch), rel=1e-9)
    if aggregate == "mean":
        for stem in ("fig_crlb_over_time", "fig_crlb_by_count_final"):
            assert (tmp_path / "run" / f"{stem}.png").stat().st_size > 0
            assert (tmp_path / "run" / f"{stem}.pdf").stat().st_size > 0


def test_a_refused_scenario_ends_the_figure_workers_started_before_it(tmp_path):
    """The figure worker starts before the scenario is built; when the scenario refuses
    its inputs the error reaches the caller, nothing is written and no worker is left."""
    import multiprocessing

    def refuse(config):
        raise ValueError("no such receivers")

    config = small_config(output={"figures": True, "report": True})
    with pytest.raises(ValueError, match="no such receivers"):
        run_experiment(config, tmp_path / "run", scenario_factory=refuse, figure_processes=1)
    assert not (tmp_path / "run").exists()
    assert multiprocessing.active_children() == []


def test_figure_workers_started_by_the_caller_draw_the_run_and_stay_the_callers(tmp_path):
    """Workers the caller started from the configuration alone (as the command line does,
    before it imports the run's modules) get the run folder from the run, draw its figures
    there, and are left running for the caller to close."""
    from hapsplan.report.workers import start_figure_workers

    config = small_config(output={"figures": True, "report": True})
    run_dir = tmp_path / "run"
    workers = start_figure_workers(None, 1, config)
    try:
        assert workers.run_dir is None
        run_experiment(config, run_dir, figure_workers=workers)
        assert workers.run_dir == run_dir
        assert workers._pool.submit(int, "7").result(timeout=120) == 7  # not closed
    finally:
        workers.close()
    assert {"fig_receivers_map.png", "fig_crlb_maps.png", "report.html"} <= {
        p.name for p in run_dir.iterdir()
    }


def test_figure_workers_without_a_run_folder_refuse_figures_until_they_have_one(tmp_path):
    from hapsplan.report.workers import FigureWorkers

    with pytest.raises(ValueError, match="need the run folder or the configuration"):
        FigureWorkers(None, 1)
    config = small_config(output={"figures": True, "report": True})
    with (
        FigureWorkers(None, 1, config) as workers,
        pytest.raises(ValueError, match="before their run folder was set"),
    ):
        workers.share(["fig_receivers_map"], ("png",), True)


@pytest.mark.parametrize("figure_processes", [0, 1])
def test_the_answer_comes_before_any_figure_report_or_plan_file(
    tmp_path, monkeypatch, figure_processes
):
    """``on_summary`` (the command line's result line) is called once summary.json is
    written and before any figure, page or plan file exists, with or without a worker (which
    has drawn the receivers map by then, into memory)."""
    from hapsplan.report.workers import FigureWorkers

    # the worker draws the figures even if this short run ends before its start-up does
    monkeypatch.setattr(FigureWorkers, "ready", lambda self, timeout=0.0: self._warm.wait(120))
    config = small_config(output={"figures": True, "report": True})
    run_dir = tmp_path / "run"
    seen = []

    def on_summary(summary: dict) -> None:
        seen.append(sorted(p.name for p in run_dir.iterdir() if not p.name.startswith(".")))
        assert comparable(read_summary(run_dir)) == comparable(json.loads(json.dumps(summary)))

    run_experiment(config, run_dir, on_summary=on_summary, figure_processes=figure_processes)
    assert seen == [[CHECKPOINT, rundir.CONFIG, HISTORY, SUMMARY]]
    after = {p.name for p in run_dir.iterdir()}
    assert {"fig_receivers_map.png", "report.html", "view3d.html", "plan.kml"} <= after
