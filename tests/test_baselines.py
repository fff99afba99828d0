"""Baselines: budgets, feasibility, the latent-slot encoding, known optima, determinism,
the comparison table and the issue's acceptance test (ASDNSGA-II vs the single-HAPS grid).

Most checks use a cheap synthetic objective with a known optimum for every count; only the
acceptance test and the end-to-end comparison build a (reduced) Wall Street scenario.
"""

from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest

from hapsplan import baselines as B
from hapsplan.cli import main as cli_main
from hapsplan.config import RunConfig
from hapsplan.optimize import ASDNSGA2, OptimizerSettings
from hapsplan.region import HapsRegion

WALL_STREET = np.array([40.7069, -74.0113, 0.0])
#: A cell centre of both the default exhaustive grid (180 x 80 x 4) and the test grid
#: (36 x 16 x 4): azimuth 125 deg, elevation 42.5 deg, altitude 19.5 km.
TARGET_ANGLES = (125.0, 42.5, 19_500.0)
TEST_GRID = (36, 16, 4)


class Bump:
    """Synthetic CRLB-like objective with a known optimum for every count.

    ``f1 = sigma0 / sqrt(1 + gain * sum_k g(p_k))`` with ``g = exp(-|z - z*|^2 / (2 w^2))`` in
    box-normalised coordinates: adding a HAPS never hurts (like adding Fisher information),
    and the best ``n``-HAPS configuration puts every HAPS on the target, giving
    ``sigma0 / sqrt(1 + gain n)``. With the defaults and ``tau = 20 m`` one HAPS is
    infeasible (21.21 m) and two are feasible (17.32 m).

    Every call checks that all active HAPS are feasible and logs what it was given.
    """

    def __init__(
        self,
        region: HapsRegion,
        target: np.ndarray,
        sigma0: float = 30.0,
        gain: float = 1.0,
        width: float = 0.15,
    ) -> None:
        self.region = region
        self.target = np.asarray(target, dtype=float)
        self.sigma0, self.gain, self.width = sigma0, gain, width
        lo, hi = region.box_enu_m
        self.lo, self.span = np.asarray(lo), np.asarray(hi) - np.asarray(lo)
        self.calls = 0
        self.candidates = 0
        self.log: list[tuple[np.ndarray, np.ndarray]] = []

    def __call__(self, haps: np.ndarray, active: np.ndarray) -> np.ndarray:
        assert haps.ndim == 3 and active.shape == haps.shape[:2]
        assert self.region.contains(haps[active]).all(), "infeasible HAPS evaluated"
        self.calls += 1
        self.candidates += len(haps)
        self.log.append((haps.copy(), active.copy()))
        z = (haps - self.lo) / self.span
        zt = (self.target - self.lo) / self.span
        g = np.exp(-np.sum((z - zt) ** 2, axis=-1) / (2.0 * self.width**2))
        return self.sigma0 / np.sqrt(1.0 + self.gain * np.sum(np.where(active, g, 0.0), axis=-1))

    def optimum(self, n: int) -> float:
        return self.sigma0 / math.sqrt(1.0 + self.gain * n)

    def evaluated_counts(self) -> np.ndarray:
        return np.concatenate([a.sum(axis=1) for _, a in self.log])


@pytest.fixture(scope="module")
def region() -> HapsRegion:
    return HapsRegion(WALL_STREET)


@pytest.fixture(scope="module")
def target(region: HapsRegion) -> np.ndarray:
    return B.cone_point_enu_m(region, *TARGET_ANGLES)


@pytest.fixture(scope="module")
def small_settings() -> OptimizerSettings:
    return OptimizerSettings.preset("paper", population=20, generations=4)


BUDGETED = {
    "asdnsga2": B.asdnsga2,
    "pymoo_nsga2": B.pymoo_nsga2,
    "random_search": B.random_search,
    "greedy_add_one": B.greedy_add_one,
}


# --------------------------------------------------------------------------- grids
def test_cone_point_has_the_requested_angles_and_altitude(region: HapsRegion) -> None:
    rng = np.random.default_rng(3)
    az = rng.uniform(0, 360, 200)
    el = rng.uniform(region.min_elevation_deg, 90, 200)
    alt = rng.uniform(region.alt_min_m, region.alt_max_m, 200)
    p = B.cone_point_enu_m(region, az, el, alt)
    np.testing.assert_allclose(region.altitude_m(p), alt, atol=1e-5)
    np.testing.assert_allclose(region.elevation_deg(p), el, atol=1e-9)
    az_back = np.degrees(np.arctan2(p[:, 0], p[:, 1])) % 360
    np.testing.assert_allclose(np.cos(np.radians(az_back - az)), 1.0, atol=1e-12)
    assert region.contains(p).all()


def test_cone_grid_is_cell_centred_and_feasible(region: HapsRegion) -> None:
    pts, angles, cell = B.cone_grid(region, 12, 8, 2)
    assert pts.shape == (12 * 8 * 2, 3) and angles.shape == pts.shape
    np.testing.assert_allclose(cell, [30.0, 10.0, 2000.0])
    assert region.contains(pts, tol_m=0.0).all()
    assert np.isclose(angles[:, 1].min(), region.min_elevation_deg + 5.0)
    assert np.isclose(angles[:, 1].max(), 85.0)
    assert set(np.round(angles[:, 2])) == {19_000.0, 21_000.0}
    assert np.isclose(angles[:, 0].min(), 15.0)
    rotated = B.cone_grid(region, 12, 8, 2, az_phase=0.0)[1]
    assert np.isclose(rotated[:, 0].min(), 0.0)
    with pytest.raises(ValueError):
        B.cone_grid(region, 12, 8, 2, az_phase=1.0)


# --------------------------------------------------------------------------- latent slots
def test_latent_encoding_round_trips(region: HapsRegion) -> None:
    s = OptimizerSettings.preset("paper")
    rng = np.random.default_rng(0)
    counts = rng.integers(s.count_min, s.count_max + 1, size=40)
    pos = region.sample(rng, 40 * s.count_max).reshape(40, s.count_max, 3)
    x = B.encode_latent(counts, pos, region)
    assert x.shape == (40, 1 + 3 * s.count_max)
    assert np.all((x[:, 1:] >= 0.0) & (x[:, 1:] <= 1.0))
    c, p, active = B.decode_latent(x, region, s)
    np.testing.assert_array_equal(c, counts)
    np.testing.assert_allclose(p, pos, atol=1e-6)
    np.testing.assert_array_equal(active, np.arange(s.count_max)[None] < counts[:, None])


def test_count_gene_decodes_half_up_and_clips(region: HapsRegion) -> None:
    s = OptimizerSettings.preset("paper")
    lo, hi = s.count_bounds
    x0 = np.array([lo, 1.4999, 1.5, 2.5, 3.49, 7.5, hi - 1e-9, hi])
    x = np.zeros((len(x0), 1 + 3 * s.count_max))
    x[:, 0] = x0
    counts, _, active = B.decode_latent(x, region, s)
    np.testing.assert_array_equal(counts, [1, 1, 2, 3, 3, 8, 8, 8])
    np.testing.assert_array_equal(active.sum(axis=1), counts)


def test_repair_projects_every_slot_and_is_idempotent(region: HapsRegion) -> None:
    s = OptimizerSettings.preset("paper")
    rng = np.random.default_rng(1)
    x = rng.random((60, 1 + 3 * s.count_max))
    x[:, 0] = rng.uniform(s.count_min - 1.0, s.count_max + 1.0, 60)  # also outside the bounds
    repair = B.LatentSlotRepair(region, s)
    y = repair._do(None, x)
    assert np.all((y[:, 0] >= s.count_bounds[0]) & (y[:, 0] <= s.count_bounds[1]))
    _, pos, _ = B.decode_latent(y, region, s)
    assert region.contains(pos.reshape(-1, 3)).all()  # every slot, active or not
    _, raw, _ = B.decode_latent(x, region, s)
    np.testing.assert_allclose(
        pos, region.project(raw.reshape(-1, 3)).reshape(pos.shape), atol=1e-6
    )
    np.testing.assert_array_equal(repair._do(None, y), y)  # idempotent, bit-identical
    # a feasible vector passes unchanged
    feasible = B.encode_latent(
        np.full(5, 3), region.sample(rng, 5 * s.count_max).reshape(5, -1, 3), region
    )
    np.testing.assert_array_equal(repair._do(None, feasible), feasible)


def test_sampling_is_stratified_and_feasible(region: HapsRegion) -> None:
    s = OptimizerSettings.preset("paper")
    x = B.LatentSlotSampling(region, s)._do(None, 48, random_state=np.random.default_rng(2))
    counts, pos, _ = B.decode_latent(x, region, s)
    np.testing.assert_array_equal(np.bincount(counts, minlength=9)[1:], np.full(8, 6))
    assert region.contains(pos.reshape(-1, 3), tol_m=0.0).all()


def test_canonical_key_identifies_the_same_deployment(region: HapsRegion) -> None:
    s = OptimizerSettings.preset("paper")
    rng = np.random.default_rng(4)
    pos = region.sample(rng, s.count_max).reshape(1, s.count_max, 3)
    x = B.encode_latent([3], pos, region)
    other_inactive = x.copy()
    other_inactive[0, 1 + 9 :] = rng.random(3 * (s.count_max - 3))
    permuted = x.copy()
    permuted[0, 1:10] = x[0, 1:10].reshape(3, 3)[[2, 0, 1]].ravel()
    other_count = x.copy()
    other_count[0, 0] = 4.0
    keys = B.canonical_latent(np.concatenate([x, other_inactive, permuted, other_count]), s)
    np.testing.assert_array_equal(keys[0], keys[1])
    np.testing.assert_array_equal(keys[0], keys[2])
    assert not np.array_equal(keys[0], keys[3])


# --------------------------------------------------------------------------- budgets
@pytest.mark.parametrize("method", list(BUDGETED))
@pytest.mark.parametrize("budget", [67, 100])
def test_budget_is_respected_and_elite_feasible(
    method: str, budget: int, region: HapsRegion, target: np.ndarray, small_settings
) -> None:
    obj = Bump(region, target)
    res = BUDGETED[method](obj, region, small_settings, 5, budget)
    expected = (
        small_settings.population * (budget // small_settings.population)
        if method == "asdnsga2"
        else budget
    )
    assert obj.candidates == res.evaluations == expected
    assert res.budget == budget
    assert res.best_positions_enu_m.shape == (res.best_count, 3)
    assert region.contains(res.best_positions_enu_m).all()
    assert res.lowest_f1_by_count[res.best_count] <= res.best_f1
    if method in ("pymoo_nsga2", "asdnsga2"):
        # one objective call per generation (plus the initial population)
        assert obj.calls == math.ceil(expected / small_settings.population)
    again = obj(res.best_positions_enu_m[None], np.ones((1, res.best_count), bool))[0]
    assert res.best_f1 == pytest.approx(again, rel=1e-12)


def test_budget_below_one_population_is_refused(region, target, small_settings) -> None:
    for fn in (B.pymoo_nsga2, B.asdnsga2):
        with pytest.raises(ValueError, match="population"):
            fn(Bump(region, target), region, small_settings, 0, small_settings.population - 1)
    with pytest.raises(ValueError):
        B.random_search(Bump(region, target), region, small_settings, 0, 0)


def test_archive_refuses_to_exceed_its_budget(region: HapsRegion, target: np.ndarray) -> None:
    obj = Bump(region, target)
    archive = B.EvaluationArchive(obj, 2, budget=5)
    pts = region.sample(np.random.default_rng(0), 8).reshape(4, 2, 3)
    archive(pts, np.ones((4, 2), bool))
    with pytest.raises(RuntimeError, match="exceed"):
        archive(pts[:2], np.ones((2, 2), bool))
    assert archive.evaluations == obj.candidates == 4 and archive.remaining == 1


def test_default_budget_is_what_the_ga_spends() -> None:
    s = OptimizerSettings.preset("paper")
    assert B.default_budget(s) == 5050


def test_random_search_is_stratified(region, target, small_settings) -> None:
    obj = Bump(region, target)
    B.random_search(obj, region, small_settings, 0, 101, batch_size=7)
    counts = obj.evaluated_counts()
    np.testing.assert_array_equal(
        np.bincount(counts, minlength=9)[1:], [13, 13, 13, 13, 13, 12, 12, 12]
    )
    assert max(len(h) for h, _ in obj.log) <= 7  # batched, never beyond batch_size


def test_greedy_truncates_its_last_step_to_the_budget(region, target, small_settings) -> None:
    obj = Bump(region, target)
    res = B.greedy_add_one(obj, region, small_settings, 0, 500)
    np.testing.assert_array_equal(np.bincount(obj.evaluated_counts()), [0, 432, 68])
    assert res.evaluations == 500
    assert res.best_count == 2 and res.best_feasible


def test_greedy_stops_at_tau_and_at_n_max(region, target) -> None:
    s = OptimizerSettings.preset("paper")
    obj = Bump(region, target)
    res = B.greedy_add_one(obj, region, s, 0, 10_000)
    assert res.best_feasible and res.best_count == 2 and res.evaluations == 2 * 432
    strict = OptimizerSettings.preset("paper", threshold_m=1.0, count_max=3)
    obj = Bump(region, target)
    res = B.greedy_add_one(obj, region, strict, 0, 10_000)
    assert not res.best_feasible and res.best_count == 3 and res.evaluations == 3 * 432


def test_pymoo_decoded_duplicate_elimination(region, target, small_settings) -> None:
    """No deployment is evaluated twice in this run (pymoo checks offspring against the
    population and the batch, so a repeat of a discarded one is possible, but rare)."""
    obj = Bump(region, target)
    B.pymoo_nsga2(obj, region, small_settings, 0, 400)
    keys = []
    lo, span = obj.lo, obj.span
    for haps, active in obj.log:
        z = (haps - lo) / span
        x = np.concatenate([active.sum(axis=1, keepdims=True), z.reshape(len(z), -1)], axis=1)
        keys.append(B.canonical_latent(x, small_settings))
    keys = np.concatenate(keys)
    assert len(np.unique(keys, axis=0)) == len(keys) == 400


# --------------------------------------------------------------------------- known optima
def test_exhaustive_grid_finds_the_single_haps_optimum(region, target) -> None:
    obj = Bump(region, target)
    res = B.exhaustive_single(obj, region, *TEST_GRID, refine_levels=2, refine_top=4)
    assert res.best_count == 1 and res.seed is None
    assert res.best_f1 == pytest.approx(obj.optimum(1), rel=1e-12)
    assert np.linalg.norm(res.best_positions_enu_m[0] - target) < 1e-3
    assert res.evaluations == obj.candidates == np.prod(TEST_GRID) + 2 * 4 * 8
    assert res.lowest_f1_by_count == {1: res.best_f1}
    assert not res.best_feasible  # 21.2 m > tau


def test_exhaustive_refinement_approaches_an_off_grid_optimum(region) -> None:
    off = B.cone_point_enu_m(region, 127.3, 41.1, 20_100.0)
    plain = B.exhaustive_single(Bump(region, off), region, *TEST_GRID, refine_levels=0)
    fine = B.exhaustive_single(Bump(region, off), region, *TEST_GRID, refine_levels=8)
    opt = Bump(region, off).optimum(1)
    assert fine.best_f1 - opt < 0.01 * (plain.best_f1 - opt)
    assert fine.best_f1 == pytest.approx(opt, rel=1e-5)


def test_each_baseline_gets_close_to_the_known_optimum(region, target) -> None:
    s = OptimizerSettings.preset("paper", population=20, generations=99)  # budget 2000
    # per method: largest relative gap at count 1 and at count 2, and whether it must find
    # the minimal feasible count (2)
    bounds = {
        "asdnsga2": (0.01, 0.05, True),
        "pymoo_nsga2": (0.01, 0.05, True),
        "random_search": (0.10, None, False),
        "greedy_add_one": (0.10, 0.15, True),
    }
    for method, (gap1, gap2, exact_count) in bounds.items():
        obj = Bump(region, target)
        res = BUDGETED[method](obj, region, s, 1)
        assert res.lowest_f1_by_count[1] <= (1 + gap1) * obj.optimum(1), method
        assert res.lowest_f1_by_count[1] >= obj.optimum(1) - 1e-12, method
        if gap2 is not None:
            assert res.lowest_f1_by_count[2] <= (1 + gap2) * obj.optimum(2), method
        assert res.best_feasible, method
        if exact_count:
            assert res.best_count == 2, method


# --------------------------------------------------------------------------- determinism
@pytest.mark.parametrize("method", list(BUDGETED))
def test_same_seed_same_result(method, region, target, small_settings) -> None:
    a = BUDGETED[method](Bump(region, target), region, small_settings, 11, 100)
    b = BUDGETED[method](Bump(region, target), region, small_settings, 11, 100)
    c = BUDGETED[method](Bump(region, target), region, small_settings, 12, 100)
    for field in ("best_count", "best_f1", "best_feasible", "lowest_f1_by_count", "evaluations"):
        assert getattr(a, field) == getattr(b, field), field
    np.testing.assert_array_equal(a.best_positions_enu_m, b.best_positions_enu_m)
    assert not np.array_equal(a.best_positions_enu_m, c.best_positions_enu_m)


def test_exhaustive_is_deterministic(region, target) -> None:
    a = B.exhaustive_single(Bump(region, target), region, 12, 8, 2, refine_levels=2)
    b = B.exhaustive_single(Bump(region, target), region, 12, 8, 2, refine_levels=2)
    assert a.best_f1 == b.best_f1
    np.testing.assert_array_equal(a.best_positions_enu_m, b.best_positions_enu_m)


# --------------------------------------------------------------------------- Wall Street
@pytest.fixture(scope="module")
def wall_street_20():
    from hapsplan.scenario import Scenario

    return Scenario.wall_street(receivers={"count": 20})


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


def test_compare_command_writes_both_csv_files(tmp_path, capsys) -> None:
    config = RunConfig.model_validate(
        {"receivers": {"count": 20}, "optimizer": {"population": 10, "generations": 2}}
    )
    assert B.compare_command(config, seeds=1, budget=None, out=tmp_path / "cmp") == 0
    out = capsys.readouterr()
    assert "lowest mean 3D CRLB" in out.out and "compare:" in out.err
    rows = list(csv.DictReader((tmp_path / "cmp" / "compare.csv").open()))
    assert len(rows) == len(B.METHODS) + 1
    assert all(int(r["evaluations"]) == 30 for r in rows[:-1])
    assert (tmp_path / "cmp" / "compare_summary.csv").exists()
    assert not list((tmp_path / "cmp").glob(".*.tmp"))  # atomic writes leave no temporaries


def test_cli_compare_rejects_bad_seed_count(tmp_path, capsys) -> None:
    code = cli_main(["compare", "--seeds", "0", "--receivers", "20", "--out", str(tmp_path)])
    assert code == 2 and "seeds" in capsys.readouterr().err
