"""``hapsplan study``: cities x methods x seeds, its tables, report, resume and bad files."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
from pathlib import Path

import numpy as np
import pytest

from hapsplan import study as S
from hapsplan.cli import main as cli_main
from hapsplan.config import ConfigError
from hapsplan.statistics import receiver_statistics

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "study_morphologies.toml"

TINY = """
[study]
cities = ["wall-street", "dense-urban"]
methods = ["asdnsga2", "cma_es", "greedy_add_one"]
seeds = [1, 2]
budget = 60
[settings]
"receivers.count" = 10
"optimizer.population" = 10
"haps.count_max" = 3
"""


def _csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[S.Study, dict, str]:
    """The tiny study run once in this process (a few seconds)."""
    root = tmp_path_factory.mktemp("study")
    (root / "tiny.toml").write_text(TINY)
    study = S.load_study(root / "tiny.toml", root / "out")
    log = io.StringIO()
    outcome = S.run_study(study, serial=True, log=log)
    return study, outcome, log.getvalue()


def test_tiny_study_writes_every_table_and_the_report(tiny) -> None:
    study, outcome, log = tiny
    assert len(study.cells) == 2 * 3 * 2 and outcome["cells"] == 12 and not outcome["failed"]
    out = study.out
    for name in (
        "study.csv",
        "study_summary.csv",
        "study_methods.csv",
        "study_pairwise.csv",
        "study.html",
        "study_bound_vs_count.png",
        "study_method_spread.png",
    ):
        assert (out / name).stat().st_size > 0, name
    rows = _csv(out / "study.csv")
    for col in (
        "city",
        "method",
        "seed",
        "count",
        "mean_crlb_m",
        "rms_crlb_m",
        "std_crlb_m",
        "cv_crlb",
        "median_crlb_m",
        "p95_crlb_m",
        "worst_crlb_m",
        "evaluations",
        "meets_threshold",
    ):
        assert col in rows[0], col
    keys = [(r["city"], r["method"], r["seed"], r["count"]) for r in rows]
    assert len(keys) == len(set(keys))  # one row per city, method, seed and count
    for city in ("wall-street", "dense-urban"):
        for m in ("asdnsga2", "cma_es"):  # these evaluate every count
            for seed in ("1", "2"):
                got = sorted(
                    int(r["count"])
                    for r in rows
                    if (r["city"], r["method"], r["seed"]) == (city, m, seed)
                )
                assert got == [1, 2, 3]
    assert all(r["evaluations"] == "60" for r in rows)
    html = (out / "study.html").read_text()
    assert "Fewest HAPS meeting the threshold" in html and "Mann-Whitney" in html


def test_rows_are_the_statistics_of_the_recorded_deployments(tiny) -> None:
    """Every row's numbers are receiver_statistics of its HAPS, evaluated afresh."""
    study, _, _ = tiny
    from hapsplan.scenario import Scenario

    rows = _csv(study.out / "study.csv")
    scenario = Scenario.from_config(study.cities["dense-urban"])
    for r in [r for r in rows if r["city"] == "dense-urban"][:4]:
        lla = np.array([[float(v) for v in p.split()] for p in r["haps_lla"].split(";")])
        stats = receiver_statistics(scenario.crlb_m(lla))
        assert float(r["count"]) == len(lla)
        for col, key in S.STATISTICS.items():
            assert float(r[col]) == pytest.approx(stats[key], rel=1e-5, abs=1e-5), col
        assert r["meets_threshold"] == str(int(stats["mean_m"] <= 20.0))


def test_summary_is_the_best_per_count_and_its_reduction(tiny) -> None:
    study, outcome, _ = tiny
    rows = _csv(study.out / "study.csv")
    summary = _csv(study.out / "study_summary.csv")
    for city in study.cities:
        mine = [s for s in summary if s["city"] == city]
        sat = next(s for s in mine if s["count"] == "0")
        for s in (s for s in mine if s["count"] != "0"):
            best = min(
                float(r["mean_crlb_m"])
                for r in rows
                if (r["city"], r["count"]) == (city, s["count"])
            )
            assert float(s["mean_crlb_m"]) == best
            for col in ("mean_crlb_m", "std_crlb_m", "cv_crlb"):
                expected = 100 * (1 - float(s[col]) / float(sat[col]))
                assert float(s[f"{col}_reduction_pct"]) == pytest.approx(expected, abs=0.01)
        meeting = [
            int(s["count"]) for s in mine if s["count"] != "0" and s["meets_threshold"] == "1"
        ]
        fewest = min(meeting) if meeting else None
        assert outcome["fewest"][city] == fewest
        assert {s["fewest_haps_meeting_tau"] for s in mine} == {
            "" if fewest is None else str(fewest)
        }


def test_pairwise_tests_cover_every_pair(tiny) -> None:
    study, _, _ = tiny
    tests = _csv(study.out / "study_pairwise.csv")
    elite = [t for t in tests if t["measure"] == "elite"]
    assert len(elite) == 2 * 3  # two cities, three pairs of methods
    for t in tests:
        if t["p_value"]:
            assert float(t["p_value"]) <= float(t["p_holm"]) <= 1.0


def test_resume_runs_only_the_missing_cells_and_gives_the_same_tables(tiny, tmp_path) -> None:
    study, _, _ = tiny
    copy = tmp_path / "copy"
    import shutil

    shutil.copytree(study.out, copy)
    moved = dataclasses.replace(study, out=copy)
    (copy / "cells" / "dense-urban" / "cma_es-seed2.json").unlink()
    log = io.StringIO()
    outcome = S.run_study(moved, serial=True, resume=True, log=log)
    assert outcome["skipped"] == 11
    assert "(11 already complete)" in log.getvalue()
    assert log.getvalue().count("] dense-urban cma_es seed 2") == 1
    # the rerun cell is the same (seeded); every table is byte-identical
    for name in ("study.csv", "study_summary.csv", "study_methods.csv", "study_pairwise.csv"):
        assert (copy / name).read_text() == (study.out / name).read_text(), name
    with pytest.raises(ValueError, match="already holds a study"):
        S.run_study(moved, serial=True)


def test_a_cell_is_reproducible(tiny) -> None:
    study, _, _ = tiny
    cell = study.cells[4]
    before = json.loads(cell.path.read_text())
    again = S.run_cell(cell)
    after = json.loads(cell.path.read_text())
    before.pop("elapsed_s"), after.pop("elapsed_s")
    assert before == after and again["best_count"] == before["best_count"]


@pytest.mark.parametrize(
    ("text", "phrase"),
    [
        ("[study]\nseeds = 2\n[extra]\n", "unknown key 'extra'"),
        ("[study]\nseed = 2\n", "unknown key study.seed (did you mean 'seeds'?)"),
        ('[study]\nmethods = ["asdnsga2", "psoo"]\n', "unknown method 'psoo'"),
        ('[study]\ncities = ["dense_urban"]\n', "unknown city 'dense_urban'"),
        ("[study]\nbudget = 1234\n", "must be a multiple of the population"),
        ('[study]\n[settings]\n"receivers.cuont" = 3\n', "receivers.cuont"),
        ('[study]\n[settings]\n"city.seed" = 3\n', "would apply to every city"),
        ('[study]\ncities = ["mine"]\n[cities.mine]\nsource = "itu-p1410:jungle"\n', "jungle"),
    ],
)
def test_bad_study_files_are_one_sentence_and_exit_2(tmp_path, capsys, text, phrase) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError):
        S.load_study(path)
    assert cli_main(["study", str(path), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert phrase in err, err
    assert err.count("\n") == 0 and err.endswith(".") and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_example_study_is_valid_and_as_documented() -> None:
    study = S.load_study(EXAMPLE)
    assert list(study.cities) == [
        "wall-street",
        "suburban",
        "urban",
        "dense-urban",
        "high-rise-urban",
    ]
    from hapsplan.baselines import METHODS

    assert set(study.methods) == set(METHODS) and len(study.seeds) >= 5
    assert study.cities["dense-urban"].city.source == "itu-p1410:dense-urban"
    assert study.cities["wall-street"].city.source is None


@pytest.mark.slow
def test_example_study_reduced_on_a_local_cluster(tmp_path) -> None:
    """Every city and method of the example, two seeds and a smaller budget, on two Dask
    workers (about a minute on two cores)."""
    study = dataclasses.replace(S.load_study(EXAMPLE, tmp_path / "out"), seeds=(1, 2), budget=400)
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        outcome = S.run_study(study, client=client, log=io.StringIO())
    assert outcome["cells"] == 5 * len(study.methods) * 2 and not outcome["failed"]
    assert outcome["workers"] == 2
    assert set(outcome["fewest"]) == set(study.cities)
