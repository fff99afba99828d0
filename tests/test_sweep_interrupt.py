"""Ctrl-C on a sweep: one line on stderr, and run folders that are complete or resumable.

The fast test builds the state a Ctrl-C leaves (one run finished, one stopped mid-run with
the temporary file of a killed writer, one never started) and checks what the client then
records; the slow one sends SIGINT to the whole process group of a real ``hapsplan sweep``
on a local Dask cluster, as a terminal's Ctrl-C does, and resumes it.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hapsplan import cli
from hapsplan.rundir import CHECKPOINT, SUMMARY
from hapsplan.sweep import execute, load_sweep

THREE = """
[grid]
"receivers.count" = [10]
"optimizer.population" = [8]
"optimizer.generations" = [2]
"optimizer.seed" = [1, 2, 3]
"""


def statuses(out: Path) -> dict[str, tuple[str, str]]:
    with open(out / execute.CSV_NAME, newline="", encoding="utf-8") as fh:
        return {r["run_id"]: (r["status"], r["error"]) for r in csv.DictReader(fh)}


def test_after_ctrl_c_each_run_folder_is_complete_interrupted_or_absent(tmp_path, capsys):
    path = tmp_path / "sweep.toml"
    path.write_text(THREE)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--workers", "0", "--out", str(out)]) == 0
    capsys.readouterr()
    plan = load_sweep(path, out)
    done, stopped, unstarted = plan.runs
    # the state a Ctrl-C leaves: the client recorded one run, another stopped after a
    # checkpoint with a killed writer's temporary file, and one never started
    with open(out / execute.CSV_NAME, newline="", encoding="utf-8") as fh:
        recorded = {r["run_id"]: r for r in csv.DictReader(fh) if r["run_id"] == done.run_id}
    execute.write_sweep_csv(out / execute.CSV_NAME, plan, recorded)
    assert statuses(out)[stopped.run_id] == ("pending", "")
    (stopped.run_dir / SUMMARY).unlink()
    leftover = stopped.run_dir / f".{CHECKPOINT}.x1y2z3.tmp"
    leftover.write_text("{")
    for f in unstarted.run_dir.iterdir():
        f.unlink()
    unstarted.run_dir.rmdir()
    execute._tidy_after_interrupt(plan)
    rows = statuses(out)
    assert rows[done.run_id] == ("done", "")
    assert rows[stopped.run_id][0] == "interrupted" and "--resume" in rows[stopped.run_id][1]
    assert rows[unstarted.run_id] == ("pending", "")
    assert not leftover.exists() and (stopped.run_dir / CHECKPOINT).exists()
    # --resume finishes the two and leaves the complete one as it was
    before = (done.run_dir / SUMMARY).read_bytes()
    argv = ["sweep", str(path), "--workers", "0", "--out", str(out), "--resume"]
    assert cli.main(argv) == 0
    assert "3 of 3 runs complete" in capsys.readouterr().err
    assert {s for s, _ in statuses(out).values()} == {"done"}
    assert (done.run_dir / SUMMARY).read_bytes() == before


@pytest.mark.slow
def test_ctrl_c_on_a_local_cluster_is_one_line_and_resumable(tmp_path):
    pytest.importorskip("distributed")
    path = tmp_path / "sweep.toml"
    path.write_text(THREE.replace("[2]", "[400]").replace("[1, 2, 3]", "[1, 2, 3, 4]"))
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "hapsplan", "sweep", str(path), "--workers", "2"]
    proc = subprocess.Popen(
        [*argv, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while not list(out.glob(f"runs/*/{CHECKPOINT}")) and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the client and every worker
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    lines = err.strip().splitlines()
    assert "Traceback" not in err and lines[-1].startswith("hapsplan: sweep interrupted;")
    assert [ln for ln in lines if not ln.startswith(("sweep: ", "["))] == lines[-1:]
    rows = statuses(out)
    for run_dir in out.glob("runs/*"):
        names = {p.name for p in run_dir.iterdir()}
        assert not [n for n in names if n.endswith(".tmp")], names
        status = rows[run_dir.name][0]
        assert status in ("done", "interrupted"), status
        assert CHECKPOINT in names and (status != "done" or SUMMARY in names)
    resumed = subprocess.run(
        [*argv, "--out", str(out), "--resume"], capture_output=True, text=True, timeout=600
    )
    assert resumed.returncode == 0, resumed.stderr
    assert {s for s, _ in statuses(out).values()} == {"done"}
