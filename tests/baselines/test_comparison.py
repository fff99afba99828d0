"""The comparison over seeds, its CSV files and the ``hapsplan compare`` command."""

from __future__ import annotations

import csv
import io

import pytest

from hapsplan import baselines as B
from hapsplan.cli import main as cli_main
from hapsplan.config import RunConfig
from hapsplan.optimize import ASDNSGA2, OptimizerSettings


def _acceptance(scenario, seeds) -> list[float]:
    """Relative gap of the ASDNSGA-II's best single-HAPS CRLB to the exhaustive grid's."""
    settings = OptimizerSettings.preset("paper")
    grid = B.exhaustive_single(scenario.mean_crlb_m, scenario.region, settings=settings)
    gaps = []
    for seed in seeds:
        res = ASDNSGA2(scenario.mean_crlb_m, scenario.region, settings, seed).run()
        assert res.evaluations == B.default_budget(settings)
        gaps.append(res.lowest_f1_by_count[1] / grid.best_f1 - 1.0)
    return gaps


def test_acceptance_ga_single_haps_within_2_percent_of_grid(wall_street_20) -> None:
    """The issue's acceptance test: 20 receivers, the paper's settings and budget, 3 seeds."""
    gaps = _acceptance(wall_street_20, seeds=[1, 2, 3])
    assert max(gaps) <= 0.02, gaps


@pytest.mark.slow
def test_acceptance_full_size() -> None:
    """The acceptance test on the default scenario (100 receivers), three seeds."""
    from hapsplan.scenario import Scenario

    gaps = _acceptance(Scenario.wall_street(), seeds=[1, 2, 3])
    assert max(gaps) <= 0.02, gaps


def test_compare_table_and_csv(wall_street_20) -> None:
    s = OptimizerSettings.preset("paper", population=10, generations=2)
    logs: list[str] = []
    table = B.compare(
        wall_street_20, s, [3, 4], budget=35, grid=(24, 10, 2), refine_levels=1, log=logs.append
    )
    assert table.budget == 30  # rounded down to a multiple of N_pop
    assert any("rounded down" in line for line in logs)
    assert len(table.runs) == 2 * len(B.METHODS)
    assert all(r.evaluations == 30 for r in table.runs)
    assert [r.method for r in table.runs[: len(B.METHODS)]] == list(B.METHODS)
    rows = list(csv.DictReader(io.StringIO(table.to_csv(wall_street_20.region))))
    assert len(rows) == 2 * len(B.METHODS) + 1 and rows[-1]["method"] == "exhaustive_single"
    assert {r["seed"] for r in rows[:-1]} == {"3", "4"}
    summary = list(csv.DictReader(io.StringIO(table.summary_csv())))
    assert [r["method"] for r in summary] == [*B.METHODS, "exhaustive_single"]
    for row, method in zip(summary, B.METHODS, strict=False):
        runs = [r for r in table.runs if r.method == method]
        vals = sorted(r.lowest_f1_by_count[1] for r in runs)
        assert float(row["lowest_mean_crlb_m_count_1_min"]) == pytest.approx(vals[0], abs=1e-6)
        assert float(row["lowest_mean_crlb_m_count_1_max"]) == pytest.approx(vals[-1], abs=1e-6)
        assert int(row["runs"]) == 2
    text = table.format()
    for name in ("ASDNSGA-II", "pymoo NSGA-II", "random search", "greedy add-one", "exhaustive"):
        assert name in text


def test_compare_command_writes_both_csv_files_and_prints_nothing(tmp_path, capsys) -> None:
    config = RunConfig.model_validate(
        {"receivers": {"count": 20}, "optimizer": {"population": 10, "generations": 2}}
    )
    logs: list[str] = []
    outcome = B.compare_command(config, seeds=1, budget=None, out=tmp_path / "cmp", log=logs.append)
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""  # the library returns data; the CLI prints
    assert any("scenario built" in line for line in logs)
    assert outcome.out_dir == tmp_path / "cmp"
    assert outcome.paths == {
        "compare.csv": tmp_path / "cmp" / "compare.csv",
        "compare_summary.csv": tmp_path / "cmp" / "compare_summary.csv",
    }
    rows = list(csv.DictReader(outcome.paths["compare.csv"].open()))
    assert len(rows) == len(B.METHODS) + 1 == len(outcome.table.runs) + 1
    assert all(int(r["evaluations"]) == 30 for r in rows[:-1])
    assert outcome.paths["compare_summary.csv"].read_text() == outcome.table.summary_csv()
    assert not list((tmp_path / "cmp").glob(".*.tmp"))  # atomic writes leave no temporaries


def test_cli_compare_prints_the_table_and_progress(tmp_path, capsys) -> None:
    code = cli_main(
        ["compare", "--seeds", "1", "--budget", "50", "--receivers", "20", "--out", str(tmp_path)]
    )
    out = capsys.readouterr()
    assert code == 0
    assert "lowest mean 3D CRLB" in out.out and "compare:" in out.err
    assert f"wrote compare.csv and compare_summary.csv to {tmp_path}" in out.out
    assert (tmp_path / "compare.csv").exists() and (tmp_path / "compare_summary.csv").exists()


def test_cli_compare_rejects_bad_seed_count(tmp_path, capsys) -> None:
    code = cli_main(["compare", "--seeds", "0", "--receivers", "20", "--out", str(tmp_path)])
    assert code == 2 and "seeds" in capsys.readouterr().err
