"""Particle swarm, differential evolution and CMA-ES: one run per HAPS count on a shared
budget (docs/search.md Sec. 8.2), and the pairwise tests of Sec. 8.3."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import mannwhitneyu

from baselines.synthetic import Bump
from hapsplan import baselines as B
from hapsplan.baselines import pairwise as P
from hapsplan.baselines import per_count as PC
from hapsplan.optimize import OptimizerSettings
from hapsplan.region import HapsRegion

PER_COUNT = ("pso", "de", "cma_es")


def test_split_budget_is_even_and_adds_up() -> None:
    assert PC.split_budget(101, 1, 8) == {1: 13, 2: 13, 3: 13, 4: 13, 5: 13, 6: 12, 7: 12, 8: 12}
    assert PC.split_budget(5, 2, 4) == {2: 2, 3: 2, 4: 1}
    assert sum(PC.split_budget(5050, 1, 8).values()) == 5050


def test_count_seeds_differ_by_count_and_method_and_repeat() -> None:
    seeds = {PC.count_seed(s, n, m) for s in (0, 1) for n in range(1, 9) for m in PER_COUNT}
    assert len(seeds) == 2 * 8 * 3 and all(0 < s < 2**31 for s in seeds)
    assert PC.count_seed(3, 2, "pso") == PC.count_seed(3, 2, "pso")


def test_decode_box_is_the_projection_of_the_box_point(region: HapsRegion) -> None:
    rng = np.random.default_rng(4)
    x = rng.random((50, 6))
    pos = PC.decode_box(x, region)
    lo, hi = region.box_enu_m
    raw = lo + x.reshape(50, 2, 3) * (hi - lo)
    np.testing.assert_array_equal(pos, region.project(raw))
    assert region.contains(pos).all()
    feasible = region.sample(rng, 20).reshape(10, 2, 3)  # feasible points come back unchanged
    np.testing.assert_allclose(
        PC.decode_box(PC.encode_box(feasible, region), region), feasible, atol=1e-6
    )


@pytest.mark.parametrize("method", PER_COUNT)
def test_each_count_gets_its_share_and_every_candidate_is_feasible(
    method: str, region: HapsRegion, target: np.ndarray, small_settings: OptimizerSettings
) -> None:
    """Budgets that are not multiples of the population or of the counts are spent exactly;
    a share smaller than the population spends it on the initial population."""
    for budget in (13, 67, 333):
        obj = Bump(region, target)  # asserts that every evaluated HAPS is feasible
        res = B.BUDGETED[method](obj, region, small_settings, 2, budget)
        assert res.evaluations == obj.candidates == budget
        counts = np.bincount(obj.evaluated_counts(), minlength=9)[1:]
        expected = PC.split_budget(budget, 1, 8)
        assert counts.tolist() == [expected[n] for n in range(1, 9)]
        assert set(res.lowest_f1_by_count) == {n for n, k in expected.items() if k > 0}


@pytest.mark.parametrize("method", PER_COUNT)
def test_the_elite_is_the_fewest_count_meeting_tau_then_lowest(
    method: str, region: HapsRegion, target: np.ndarray
) -> None:
    """Against the archive's records: fewest HAPS whose best meets tau, then lowest f1."""
    s = OptimizerSettings.preset("paper", population=20)
    obj = Bump(region, target)
    res = B.BUDGETED[method](obj, region, s, 3, 800)
    f1 = np.concatenate([_values(obj, h, a) for h, a in obj.log])
    counts = obj.evaluated_counts()
    meets = f1 <= s.threshold_m
    fewest = counts[meets].min()
    assert res.best_feasible and res.best_count == fewest
    assert res.best_f1 == f1[(counts == fewest)].min()


def _values(obj: Bump, haps: np.ndarray, active: np.ndarray) -> np.ndarray:
    z = (haps - obj.lo) / obj.span
    zt = (obj.target - obj.lo) / obj.span
    g = np.exp(-np.sum((z - zt) ** 2, axis=-1) / (2.0 * obj.width**2))
    return obj.sigma0 / np.sqrt(1.0 + obj.gain * np.sum(np.where(active, g, 0.0), axis=-1))


def test_cma_es_leaves_numpy_global_state_alone(region, target, small_settings) -> None:
    np.random.seed(123)  # noqa: NPY002 - the legacy global state is what is checked
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    B.cma_es(Bump(region, target), region, small_settings, 0, 200)
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002


def test_cma_es_restarts_until_its_share_is_spent(region, target) -> None:
    """On the smooth bump CMA-ES converges and stops long before 1,500 evaluations of one
    count; the restarts spend the rest, and the count's best is the optimum."""
    s = OptimizerSettings.preset("paper", count_min=1, count_max=1)
    obj = Bump(region, target)
    res = B.cma_es(obj, region, s, 0, 1500)
    assert res.evaluations == 1500
    assert res.lowest_f1_by_count[1] == pytest.approx(obj.optimum(1), rel=1e-6)


# ------------------------------------------------------------------ pairwise tests
def test_mann_whitney_exact_p_and_a12_on_separated_samples() -> None:
    """Two fully separated samples of 5: the exact two-sided p is 2 / C(10, 5) = 2/252."""
    (t,) = P.pairwise_tests({"a": [1, 2, 3, 4, 5], "b": [6, 7, 8, 9, 10]}, "x")
    assert t.p_value == pytest.approx(2 / 252, rel=1e-12) and t.u == 0.0
    assert t.a12 == 1.0 and t.better == "a" and t.p_holm == t.p_value


def test_a12_counts_ties_as_half_and_matches_u() -> None:
    a, b = [1.0, 2.0, 2.0, 5.0], [2.0, 3.0, 4.0]
    # by hand: pairs (a<b) = 1:3, 2:2 (+ tie), 2:2 (+ tie), 5:0 -> (3 + 2.5 + 2.5 + 0) / 12
    assert P.vargha_delaney_a12(a, b) == pytest.approx(8.0 / 12.0)
    u = mannwhitneyu(a, b).statistic  # U of a counts a > b: A12 = 1 - U / (n_a n_b)
    assert P.vargha_delaney_a12(a, b) == pytest.approx(1 - u / 12.0)


def test_holm_by_hand() -> None:
    p = [0.01, 0.04, 0.03, float("nan"), 0.005]
    # sorted 0.005 x4 = 0.02, 0.01 x3 = 0.03, 0.03 x2 = 0.06, 0.04 x1 -> max(0.06, 0.04)
    np.testing.assert_allclose(P.holm(p), [0.03, 0.06, 0.06, np.nan, 0.02])


def test_elite_rank_keys_order_is_eqs_1_2() -> None:
    keys = P.elite_rank_keys(
        [True, True, False, True, False], [3, 2, 1, 2, 1], [15.0, 19.0, 21.0, 18.0, 25.0]
    )
    # feasible with 2 HAPS (18 < 19), then 3 HAPS, then the infeasible by f1
    assert np.argsort(keys).tolist() == [3, 1, 0, 2, 4]


def test_compare_prints_the_pairwise_tests(wall_street_20) -> None:
    s = OptimizerSettings.preset("paper", population=10)
    table = B.compare(wall_street_20, s, [1, 2, 3], budget=80, reference=False)
    tests = table.pairwise()
    n = len(table.methods)
    assert sum(t.measure == "elite" for t in tests) == n * (n - 1) // 2
    assert "Mann-Whitney" in table.format()
