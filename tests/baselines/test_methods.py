"""Every budgeted method: budgets, known optima, determinism, the common interface."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.synthetic import TEST_GRID, Bump
from hapsplan import baselines as B
from hapsplan.optimize import OptimizerSettings
from hapsplan.region import HapsRegion

#: The registry, checked against the method functions by name below.
BUDGETED = B.BUDGETED


def test_registry_lists_every_method_with_the_common_interface() -> None:
    """Each registered method has the BudgetedMethod signature and a display name."""
    import inspect

    assert set(B.METHODS) <= set(BUDGETED)
    assert BUDGETED == {
        "asdnsga2": B.asdnsga2,
        "pymoo_nsga2": B.pymoo_nsga2,
        "random_search": B.random_search,
        "greedy_add_one": B.greedy_add_one,
        "pso": B.pso,
        "de": B.differential_evolution,
        "cma_es": B.cma_es,
    }
    for key, method in BUDGETED.items():
        assert key in B.DISPLAY_NAMES
        params = list(inspect.signature(method).parameters.values())
        names = [p.name for p in params[:5]]
        assert names == ["objective", "region", "settings", "seed", "budget"], key
        assert all(p.kind is p.KEYWORD_ONLY for p in params[5:]), key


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
        # one run per count on 250 evaluations each (docs/search.md Sec. 8.2); DE/rand/1
        # converges slowly in 12 generations (9 % above the 2-HAPS optimum with seed 1)
        "pso": (0.01, 0.05, True),
        "de": (0.01, 0.15, True),
        "cma_es": (0.01, 0.05, True),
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
