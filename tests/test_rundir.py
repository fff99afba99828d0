"""The run folder's files: atomic writes, and summary and history written then read back."""

from __future__ import annotations

import json
import math
import os
from types import SimpleNamespace

import numpy as np
import pytest

from hapsplan import rundir


# --------------------------------------------------------------------------- atomic writes
def test_atomic_write_keeps_the_old_file_when_the_write_fails(tmp_path, monkeypatch):
    target = tmp_path / "checkpoint.json"
    rundir.atomic_write_text(target, '{"old": true}')

    def broken_fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rundir.os, "fsync", broken_fsync)
    with pytest.raises(OSError):
        rundir.atomic_write_text(target, '{"new": ' + "1" * 100_000)
    assert target.read_text() == '{"old": true}'
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.json"]


def test_atomic_write_interrupted_before_the_rename_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "summary.json"
    rundir.atomic_write_text(target, "old")

    def interrupted(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(rundir.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        rundir.atomic_write_text(target, "new")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_atomic_write_makes_the_folder_and_honours_the_umask(tmp_path):
    target = tmp_path / "new" / "deeper" / "f.bin"
    rundir.atomic_write_bytes(target, b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
    mask = os.umask(0)
    os.umask(mask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~mask


def test_atomic_write_flushes_file_and_folder_unless_asked_not_to(tmp_path, monkeypatch):
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(rundir.os, "fsync", lambda fd: synced.append(fd) or real_fsync(fd))
    rundir.atomic_write_text(tmp_path / "a.csv", "x\n")
    assert len(synced) == 2  # the file, then its folder entry
    synced.clear()
    rundir.atomic_write_text(tmp_path / "a.csv", "y\n", durable=False)
    assert synced == [] and (tmp_path / "a.csv").read_text() == "y\n"
    assert [p.name for p in tmp_path.iterdir()] == ["a.csv"]  # renamed, no temporary left


def test_stale_temporaries_go_and_targets_stay(tmp_path):
    (tmp_path / "summary.json").write_text("{}")
    (tmp_path / ".summary.json.abc123.tmp").write_text("half")
    (tmp_path / ".checkpoint.json.x.tmp").write_text("half")
    (tmp_path / "notes.tmp").write_text("not ours")  # not a hidden writer's temporary
    rundir.remove_stale_temporaries(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.tmp", "summary.json"]


# --------------------------------------------------------------------------- summary.json
def test_summary_json_is_strict_and_reads_non_finite_as_unbounded(tmp_path):
    summary = {
        "best": {"mean_crlb_m": np.float64(12.5), "count": np.int64(3)},
        "worst": [1.0, np.inf, -np.inf, np.nan],
        "positions": np.array([[1.0, 2.0]]),
        7: "int key",
    }
    text = rundir.summary_json_text(summary)
    assert text.endswith("}\n") and "Infinity" not in text and "NaN" not in text
    rundir.atomic_write_text(tmp_path / rundir.SUMMARY, text)
    back = rundir.read_summary(tmp_path / rundir.SUMMARY)
    assert back == {
        "best": {"mean_crlb_m": 12.5, "count": 3},
        "worst": [1.0, None, None, None],
        "positions": [[1.0, 2.0]],
        "7": "int key",
    }
    assert json.loads(text) == back  # plain json reads it too
    assert rundir.summary_float(back["best"]["mean_crlb_m"]) == 12.5
    assert rundir.summary_float(back["worst"][1]) == math.inf
    assert rundir.summary_float(3) == 3.0 and isinstance(rundir.summary_float(3), float)


# --------------------------------------------------------------------------- history.csv
def _record(generation, best_f1, lowest, sbx=0.25, feasible=True):
    return SimpleNamespace(
        generation=generation,
        evaluations=10 * (generation + 1),
        best_count=2,
        best_f1=best_f1,
        best_feasible=feasible,
        sbx_fraction=sbx,
        lowest_f1_by_count=lowest,
    )


def test_history_is_written_as_documented_and_reads_back():
    records = [
        _record(0, 30.1234567, {1: 40.0, 2: 30.1234567}, sbx=float("nan"), feasible=False),
        _record(1, 19.5, {2: 19.5, 3: 21.0000004}),
    ]
    text = rundir.history_csv_text(records, count_max=3)
    assert text.splitlines() == [
        "generation,evaluations,best_count,best_mean_crlb_m,best_feasible,sbx_fraction,"
        "lowest_mean_crlb_m_count_1,lowest_mean_crlb_m_count_2,lowest_mean_crlb_m_count_3",
        "0,10,2,30.123457,0,,40.000000,30.123457,",
        "1,20,2,19.500000,1,0.2500,,19.500000,21.000000",
    ]
    h = rundir.History.from_csv_text(text)
    assert h.generation.tolist() == [0, 1] and h.evaluations.tolist() == [10, 20]
    assert h.best_count.tolist() == [2, 2]
    assert h.best_mean_crlb_m.tolist() == [30.123457, 19.5]
    assert h.best_feasible.tolist() == [False, True]
    assert sorted(h.lowest_by_count) == [1, 2, 3]
    assert h.lowest_by_count[1][0] == 40.0 and np.isnan(h.lowest_by_count[1][1])
    assert np.isnan(h.lowest_by_count[3][0]) and h.lowest_by_count[3][1] == 21.0


def test_read_history_of_a_file_and_of_an_empty_one(tmp_path):
    path = tmp_path / rundir.HISTORY
    rundir.atomic_write_text(path, rundir.history_csv_text([_record(0, 5.0, {1: 5.0})], 1))
    assert rundir.read_history(path).best_mean_crlb_m.tolist() == [5.0]
    rundir.atomic_write_text(path, rundir.history_csv_text([], 1))
    with pytest.raises(ValueError, match="no generations"):
        rundir.read_history(path)


def test_a_finished_run_needs_its_summary_and_its_configuration(tmp_path):
    with pytest.raises(ValueError, match=r"has no summary\.json and no config\.toml"):
        rundir.finished_run(tmp_path)
    (tmp_path / rundir.CONFIG).write_text("", encoding="utf-8")
    with pytest.raises(ValueError, match=r"finished hapsplan run: it has no summary\.json \("):
        rundir.finished_run(str(tmp_path))
    (tmp_path / rundir.SUMMARY).write_text("{}", encoding="utf-8")
    assert rundir.finished_run(str(tmp_path)) == tmp_path
