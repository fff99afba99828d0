"""Sweeps: grid expansion and validation, Dask execution against serial runs, failures, resume.

Every run is the embedded Wall Street scenario with a tiny budget (10 receivers, population
8, 2 generations). The Dask tests share one real ``LocalCluster`` with two worker processes.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from hapsplan import cli, sweep
from hapsplan.config import ConfigError
from hapsplan.runner import CHECKPOINT, SUMMARY, RunInterrupted, run_experiment

distributed = pytest.importorskip("distributed")

TINY = """
[grid]
"receivers.count" = [10]
"optimizer.population" = [8]
"optimizer.generations" = [2]
"""
#: four runs: two thresholds x two optimiser seeds
FOUR = TINY + '"optimizer.threshold_m" = [18.0, 22.0]\n"optimizer.seed" = [1, 2]\n'
#: one good run and one whose epoch is far outside the TLE's reach (refused in the task)
FAILING = TINY + '"orbits.epoch_utc" = [2026-03-09T18:00:00Z, 2100-01-01T00:00:00Z]\n'


def write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def rows_of(out: Path) -> list[dict[str, str]]:
    with open(out / sweep.CSV_NAME, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def comparable(run_dir: Path) -> dict:
    """A run's summary.json without timing fields and without the folder it was written to."""
    summary = json.loads((run_dir / SUMMARY).read_text(encoding="utf-8"))
    for key in ("elapsed_s", "timing_s", "run_dir"):
        summary.pop(key)
    summary["settings"]["config"]["output"].pop("dir")
    return summary


@pytest.fixture(scope="module")
def client():
    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=50,
        ) as cluster,
        distributed.Client(cluster) as c,
    ):
        yield c


# --------------------------------------------------------------------------- the plan
def test_grid_expands_to_validated_runs_with_stable_ids(tmp_path):
    plan = sweep.load_sweep(write(tmp_path, FOUR), tmp_path / "out")
    assert plan.keys == (
        "receivers.count",
        "optimizer.population",
        "optimizer.generations",
        "optimizer.threshold_m",
        "optimizer.seed",
    )
    assert [(r.params["optimizer.threshold_m"], r.params["optimizer.seed"]) for r in plan.runs] == [
        (18.0, 1),
        (18.0, 2),
        (22.0, 1),
        (22.0, 2),
    ]
    ids = [r.run_id for r in plan.runs]
    assert len(set(ids)) == 4 and all(len(i) == 12 for i in ids)
    again = sweep.load_sweep(write(tmp_path, FOUR, "copy.toml"), tmp_path / "elsewhere")
    assert [r.run_id for r in again.runs] == ids  # the id is the configuration's, not the file's
    run = plan.runs[1]
    assert run.run_dir == tmp_path / "out" / "runs" / run.run_id
    assert run.config.output.dir == run.run_dir
    assert not run.config.output.figures and not run.config.output.report
    assert run.config.optimizer.seed == 2 and run.config.receivers.count == 10


def test_base_file_and_relative_paths_are_read_relative_to_the_sweep_file(tmp_path):
    (tmp_path / "conf").mkdir()
    (tmp_path / "conf" / "base.toml").write_text("[receivers]\ncount = 12\n")
    text = (
        'base = "conf/base.toml"\n[sweep]\nout = "results"\nfigures = true\nworkers = 3\n'
        '[grid]\n"optimizer.seed" = [4]\n'
    )
    plan = sweep.load_sweep(write(tmp_path, text))
    assert plan.out == (tmp_path / "results").resolve()
    assert plan.figures and plan.workers == 3
    (run,) = plan.runs
    assert run.config.receivers.count == 12 and run.config.optimizer.seed == 4
    assert run.config.output.figures and run.config.output.report


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            '[grid]\n"optimizer.thresold_m" = [18]\n',
            "unknown key 'optimizer.thresold_m' in optimizer (did you mean 'threshold_m'?).",
        ),
        (
            '[grid]\n"optimizer.threshold_m" = [20, -1]\n',
            "optimizer.threshold_m [m] must be greater than 0 (got -1).",
        ),
        ('[grid]\n"optimizer.seed" = 3\n', "needs a non-empty list of values (got 3)."),
        ('[grid]\n"optimizer.seed" = []\n', "needs a non-empty list of values (got [])."),
        ('[gird]\n"optimizer.seed" = [1]\n', "unknown key 'gird' at the top level"),
        ("[sweep]\nfigure = true\n", "unknown key 'figure' in [sweep] (did you mean 'figures'?)."),
        ('[grid]\n"output.dir" = ["x"]\n', "cannot set 'output.dir'"),
        ('[grid]\n"optimizer.seed" = [1, 1]\n', "are the same run"),
        ('[grid]\n"optimizer.seed.x" = [1]\n', "does not name a configuration value"),
        ('base = "missing.toml"\n', "missing.toml does not exist."),
    ],
)
def test_bad_sweep_files_are_one_sentence_errors(tmp_path, text, message):
    with pytest.raises(ConfigError) as info:
        sweep.load_sweep(write(tmp_path, text))
    assert message in str(info.value)
    assert str(info.value).count("\n") == 0


def test_a_bad_grid_point_stops_the_command_before_anything_runs(tmp_path, capsys):
    path = write(tmp_path, FOUR + '"receivers.clearance_m" = [1.0, -2.0]\n')
    rc = cli.main(["sweep", str(path), "--workers", "0", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("hapsplan: ") and err.count("\n") == 1
    assert "receivers.clearance_m" in err
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- execution
def test_dask_sweep_equals_the_same_runs_done_serially(tmp_path, client):
    path = write(tmp_path, FOUR)
    serial = sweep.load_sweep(path, tmp_path / "serial")
    sweep.run_sweep(serial, serial=True, log=io.StringIO())
    parallel = sweep.load_sweep(path, tmp_path / "dask")
    log = io.StringIO()
    rows = sweep.run_sweep(parallel, client=client, log=log)

    assert all(r["status"] == "done" and r["attempts"] == 1 for r in rows.values())
    for a, b in zip(serial.runs, parallel.runs, strict=True):
        assert a.run_id == b.run_id
        assert comparable(a.run_dir) == comparable(b.run_dir)
        assert (a.run_dir / "history.csv").read_text() == (b.run_dir / "history.csv").read_text()
        assert (a.run_dir / CHECKPOINT).read_text().split('"state"')[1] == (
            (b.run_dir / CHECKPOINT).read_text().split('"state"')[1]
        )
    drop = {"wall_s"}
    table_a = [{k: v for k, v in r.items() if k not in drop} for r in rows_of(serial.out)]
    table_b = [{k: v for k, v in r.items() if k not in drop} for r in rows_of(parallel.out)]
    assert table_a == table_b
    assert [r["run_id"] for r in table_b] == [r.run_id for r in parallel.runs]
    for suffix in (".png", ".pdf"):
        assert (parallel.out / (sweep.FIGURE_STEM + suffix)).stat().st_size > 0
    assert log.getvalue().count("\n") == 2 + len(parallel.runs)  # start, one per run, end

    # the city and the orbits were loaded once per worker, not once per run
    info = client.run(sweep.worker_cache_info)
    assert sum(i["city"]["hits"] + i["city"]["misses"] for i in info.values()) >= 4
    assert all(i["city"]["misses"] <= 1 and i["orbits"]["misses"] <= 1 for i in info.values())


def test_a_failing_run_is_retried_once_then_recorded_and_the_sweep_goes_on(tmp_path, client):
    plan = sweep.load_sweep(write(tmp_path, FAILING), tmp_path / "out")
    rows = sweep.run_sweep(plan, client=client, log=io.StringIO())
    good, bad = (rows[r.run_id] for r in plan.runs)
    assert good["status"] == "done" and good["attempts"] == 1
    assert bad["status"] == "failed" and bad["attempts"] == 2  # the first try and one retry
    assert bad["error"].startswith("ValueError: epoch 2100-01-01")
    table = rows_of(plan.out)
    assert [r["status"] for r in table] == ["done", "failed"]
    assert table[1]["error"] == bad["error"] and table[1]["count"] == ""
    assert "Traceback" in (plan.runs[1].run_dir / "error.txt").read_text()
    assert (plan.runs[0].run_dir / SUMMARY).exists()


def test_the_command_exit_status_tells_of_failures(tmp_path, capsys):
    path = write(tmp_path, FAILING)
    rc = cli.main(["sweep", str(path), "--workers", "0", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 1
    assert "failed after 2 attempts: ValueError: epoch 2100-01-01" in err
    assert err.strip().splitlines()[-1].startswith("sweep: 1 of 2 runs complete, 1 failed")
    # the folder now holds a sweep: without --resume it is refused, before anything runs
    rc = cli.main(["sweep", str(path), "--workers", "0", "--out", str(tmp_path / "out")])
    assert rc == 2
    assert "already holds a sweep; continue it with --resume" in capsys.readouterr().err


def test_the_library_returns_the_rows_and_the_cli_owns_the_exit_status(tmp_path, capsys):
    path = write(tmp_path, FAILING)
    rows = sweep.execute_sweep(path, workers=0, out=tmp_path / "out", log=io.StringIO())
    assert sorted(r["status"] for r in rows.values()) == ["done", "failed"]
    assert capsys.readouterr() == ("", "")  # the library prints nothing of its own


def test_an_interrupted_sweep_tells_how_to_continue(tmp_path, capsys, monkeypatch):
    path = write(tmp_path, FOUR)

    def ctrl_c(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep.execute, "run_sweep", ctrl_c)
    out = tmp_path / "out"
    rc = cli.main(["sweep", str(path), "--workers", "0", "--out", str(out)])
    assert rc == 130
    assert capsys.readouterr().err == (
        f"hapsplan: sweep interrupted; continue with 'hapsplan sweep --resume {path} --out {out}'\n"
    )


def test_resume_skips_complete_runs_and_continues_unfinished_ones(tmp_path, capsys):
    path = write(tmp_path, FOUR)
    reference = sweep.load_sweep(path, tmp_path / "reference")
    sweep.run_sweep(reference, serial=True, log=io.StringIO())

    plan = sweep.load_sweep(path, tmp_path / "out")
    sweep.run_sweep(plan, serial=True, log=io.StringIO())
    complete = plan.runs[0].run_dir / SUMMARY
    stamp = complete.stat().st_mtime_ns
    # run 2: interrupted after generation 1 (a checkpoint, no summary); run 3: never started
    unfinished, missing = plan.runs[1], plan.runs[2]
    for run in (unfinished, missing):
        for item in run.run_dir.iterdir():
            item.unlink()
        run.run_dir.rmdir()

    def ctrl_c(state):
        if state.generation == 1:
            raise KeyboardInterrupt

    with pytest.raises(RunInterrupted):
        run_experiment(
            unfinished.config,
            unfinished.run_dir,
            progress=False,
            on_generation=ctrl_c,
            overrides=unfinished.params,
        )

    rc = cli.main(["sweep", str(path), "--resume", "--workers", "0", "--out", str(plan.out)])
    err = capsys.readouterr().err
    assert rc == 0
    assert "4 runs (2 already complete)" in err
    assert err.count(", resumed\n") == 1
    assert complete.stat().st_mtime_ns == stamp  # not rerun
    summary = json.loads((unfinished.run_dir / SUMMARY).read_text())
    assert summary["timing_s"]["resumed"] is True
    for a, b in zip(reference.runs, plan.runs, strict=True):
        assert comparable(a.run_dir) == comparable(b.run_dir)
    assert [r["status"] for r in rows_of(plan.out)] == ["done"] * 4


def test_the_command_on_a_local_cluster_and_on_an_existing_scheduler(tmp_path, client, capsys):
    path = write(tmp_path, FOUR)
    rows = sweep.execute_sweep(path, workers=2, out=tmp_path / "local")
    assert [r["status"] for r in rows.values()] == ["done"] * 4
    err = capsys.readouterr().err
    assert "(2 workers)" in err and "sweep: 4 of 4 runs complete" in err
    address = client.scheduler.address
    rows = sweep.execute_sweep(path, scheduler=address, out=tmp_path / "remote")
    assert [r["status"] for r in rows.values()] == ["done"] * 4
    assert f"in {address} (2 workers)" in capsys.readouterr().err
    for a, b in zip(rows_of(tmp_path / "local"), rows_of(tmp_path / "remote"), strict=True):
        assert {k: v for k, v in a.items() if k != "wall_s"} == {
            k: v for k, v in b.items() if k != "wall_s"
        }
    with pytest.raises(ValueError, match="drop it with --scheduler"):
        sweep.execute_sweep(path, scheduler=address, workers=2, out=tmp_path / "x")
