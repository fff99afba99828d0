"""Sorting, crowding and selection: fast non-dominated sort, ANND, SCD, IBTS, elite rule.

Reference values follow the definitions of docs/search.md Sec. 3-5 and are worked out by
hand in the comments.
"""

from __future__ import annotations

import numpy as np
import pytest

from hapsplan.optimize import (
    OptimizerSettings,
    annd_matrix,
    crossover_assignment,
    decision_crowding,
    duplicate_mask,
    elite_index,
    environmental_selection,
    fast_non_dominated_sort,
    ibts,
    objective_crowding,
    special_crowding_distance,
)
from hapsplan.region import HapsRegion

WALL_STREET = np.array([40.7069, -74.0113, 0.0])
REGION = HapsRegion(WALL_STREET)
BOX = np.array(REGION.box_enu_m)


def _brute_force_ranks(f: np.ndarray) -> np.ndarray:
    n = len(f)
    ranks = np.zeros(n, dtype=int)
    remaining = set(range(n))
    rank = 1
    while remaining:
        front = [
            i
            for i in remaining
            if not any(all(f[j] <= f[i]) and any(f[j] < f[i]) for j in remaining if j != i)
        ]
        for i in front:
            ranks[i] = rank
        remaining -= set(front)
        rank += 1
    return ranks


def test_fast_non_dominated_sort_matches_brute_force():
    rng = np.random.default_rng(6)
    for trial in range(30):
        n = rng.integers(1, 60)
        if trial % 2:  # heavy ties: few distinct values
            f = np.column_stack([rng.integers(0, 4, n), rng.integers(1, 9, n)]).astype(float)
        else:
            f = np.column_stack([rng.random(n) * 30, rng.integers(1, 9, n)])
        np.testing.assert_array_equal(fast_non_dominated_sort(f), _brute_force_ranks(f))
    # Equal vectors share a front; NaN counts as +inf, so (NaN, 5) is dominated by (inf, 1).
    f = np.array([[1.0, 2.0], [1.0, 2.0], [2.0, 1.0], [np.inf, 1.0], [np.nan, 5.0]])
    np.testing.assert_array_equal(fast_non_dominated_sort(f), [1, 1, 1, 2, 3])


STAIRCASE_N = np.array([2, 3, 4, 5, 6])
STAIRCASE_F1 = np.array([22.9, 19.5, 17.7, 16.3, 15.8])


def test_objective_crowding_reproduces_the_staircase_example():
    """docs/search.md Sec. 2.5 worked example, by hand.

    f1 sorted ascending: 15.8 (N6) 16.3 (N5) 17.7 (N4) 19.5 (N3) 22.9 (N2); range 7.1.
      N6 (min) -> 1; N2 (max) -> 0; N5 = (17.7-15.8)/7.1 = 0.2676; N4 = (19.5-16.3)/7.1 =
      0.4507; N3 = (22.9-17.7)/7.1 = 0.7324.
    N sorted ascending: 2..6, range 4: N2 (min) -> 1; N6 (max) -> 0; interior 2/4 = 0.5.
    Mean: N2 (0+1)/2 = 0.50; N3 (0.7324+0.5)/2 = 0.62; N4 = 0.48; N5 = 0.38; N6 = 0.50.
    """
    f = np.column_stack([STAIRCASE_F1, STAIRCASE_N])
    d_obj = objective_crowding(f, np.random.default_rng(0))
    expected = [0.5, (5.2 / 7.1 + 0.5) / 2, (3.2 / 7.1 + 0.5) / 2, (1.9 / 7.1 + 0.5) / 2, 0.5]
    np.testing.assert_allclose(d_obj, expected, atol=1e-12)
    np.testing.assert_allclose(np.round(d_obj, 2), [0.50, 0.62, 0.48, 0.38, 0.50])
    # Only N3 passes the strict "> 0.5" test; the boundaries sit at exactly 0.5
    # (docs/search.md Sec. 4.2).
    assert np.flatnonzero(d_obj > 0.5).tolist() == [1]
    # Paper-figure sum convention doubles everything and nearly all pass.
    d_sum = objective_crowding(f, np.random.default_rng(0), aggregation="sum")
    np.testing.assert_allclose(d_sum, 2 * np.asarray(expected), atol=1e-12)
    assert np.count_nonzero(d_sum > 0.5) == 5


def test_objective_crowding_singletons_zero_range_and_inf():
    np.testing.assert_array_equal(objective_crowding(np.array([[3.0, 2.0]])), [1.0])
    # Zero range in f1 (two clones): 1 for both in that objective; counts 3 (min) / 3 -> 1.
    f = np.array([[5.0, 3.0], [5.0, 3.0]])
    np.testing.assert_array_equal(objective_crowding(f), [1.0, 1.0])
    # Two members: min gets 1, max 0 in each objective.
    f = np.array([[5.0, 4.0], [9.0, 2.0]])
    np.testing.assert_array_equal(objective_crowding(f), [0.5, 0.5])
    f = np.array([[np.inf, 1.0], [10.0, 2.0], [8.0, 3.0]])
    d = objective_crowding(f)
    assert np.all(np.isfinite(d))
    assert d[0] == pytest.approx((0.0 + 1.0) / 2)  # the inf point is the f1 maximum


def test_annd_matrix_by_hand():
    pos = np.zeros((4, 3, 3))
    pos[0, :1] = [[0, 0, 0]]  # A = {a}
    pos[1, :2] = [[0, 0, 0], [1, 0, 0]]  # B = {a, b}
    pos[2, :2] = [[0, 1, 0], [1, 1, 0]]  # C: B shifted by 1 in y
    pos[3, :3] = [[0, 0, 3], [1, 0, 3], [5, 5, 3]]  # D
    counts = np.array([1, 2, 2, 3])
    d = annd_matrix(pos, counts)
    assert d[0, 1] == 0.0  # A nested in B: ANND(A -> B) = 0 (docs/search.md Sec. 3.3)
    assert d[1, 2] == pytest.approx(1.0)  # equal counts: mean of both directions (1 and 1)
    assert d[0, 2] == pytest.approx(1.0)  # A -> C: nearest is (0, 1, 0)
    assert d[1, 3] == pytest.approx(3.0)  # B -> D: both at distance 3
    assert d[2, 3] == pytest.approx(np.sqrt(10.0))  # C -> D: each sqrt(1 + 9)
    np.testing.assert_allclose(d, d.T)
    assert np.all(np.diag(d) == 0)
    d_sum = annd_matrix(pos, counts, aggregation="sum")
    assert d_sum[1, 3] == pytest.approx(6.0) and d_sum[0, 2] == pytest.approx(1.0)
    # Equal-count asymmetry is averaged: E = {(0,0,0),(0,0,0)} vs B: E->B = 0, B->E = 0.5.
    e = np.zeros((2, 2, 3))
    e[1] = [[0, 0, 0], [1, 0, 0]]
    assert annd_matrix(e, np.array([2, 2]))[0, 1] == pytest.approx(0.25)


def test_decision_crowding_rules():
    np.testing.assert_array_equal(decision_crowding(np.zeros((1, 1))), [1.0])
    np.testing.assert_array_equal(decision_crowding(np.zeros((3, 3))), [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(decision_crowding(np.array([[0, 2.0], [2.0, 0]])), [2.0, 2.0])
    # Three members on a line at 0, 1, 3: d = [[0,1,3],[1,0,2],[3,2,0]], D_max = 3.
    d = np.array([[0, 1.0, 3.0], [1.0, 0, 2.0], [3.0, 2.0, 0]])
    np.testing.assert_allclose(decision_crowding(d), [(1 + 3) / 3, (1 + 2) / 3, (2 + 3) / 3])
    np.testing.assert_allclose(decision_crowding(d, rule="nearest"), [1 / 3, 1 / 3, 2 / 3])


def test_special_crowding_distance_max_min_rule_is_strict():
    # Means: d_dec 0.5, d_obj 0.75.
    d_dec = np.array([0.25, 0.5, 0.75])
    d_obj = np.array([1.0, 0.75, 0.5])
    # 0: d_obj 1.0 > 0.75 -> max = 1.0; 1: neither strictly above -> min = 0.5;
    # 2: d_dec 0.75 > 0.5 -> max = 0.75.
    np.testing.assert_array_equal(special_crowding_distance(d_dec, d_obj), [1.0, 0.5, 0.75])


def test_ibts_rank_then_scd_then_coin():
    rng = np.random.default_rng(7)
    assert np.all(ibts(np.array([1, 2]), np.array([0.0, 9.0]), 500, rng) == 0)
    # Three individuals: 2 never wins (worst rank); 1 beats 0 (same rank, larger SCD).
    # Uniform distinct pairs {0,1}, {0,2}, {1,2}: 0 wins 1/3 of the tournaments, 1 wins 2/3.
    sel = ibts(np.array([1, 1, 2]), np.array([0.1, 0.9, 5.0]), 30_000, rng)
    assert not np.any(sel == 2)
    assert abs(np.mean(sel == 1) - 2 / 3) < 0.015
    # Full tie: fair coin.
    sel = ibts(np.array([1, 1]), np.array([0.3, 0.3]), 20_000, rng)
    assert abs(np.mean(sel == 0) - 0.5) < 0.015


def test_crossover_assignment_is_strict():
    ranks = np.array([1, 1, 1, 2, 1])
    d_dec = np.array([0.6, 0.5, 0.9, 0.9, 0.51])
    d_obj = np.array([0.6, 0.9, 0.5, 0.9, 0.51])
    np.testing.assert_array_equal(
        crossover_assignment(ranks, d_dec, d_obj, 0.5, 0.5), [True, False, False, False, True]
    )


def test_elite_selection_eq_1_2():
    # Feasible (<= 20): indices 1 (19, N3), 2 (18, N3), 3 (15, N4), 4 (19, N3). N* = 3.
    f1 = np.array([25.0, 19.0, 18.0, 15.0, 19.0])
    counts = np.array([2, 3, 3, 4, 3])
    assert elite_index(f1, counts, 20.0) == (2, True)
    # f1 == tau is feasible; ties -> lowest index.
    assert elite_index(np.array([20.0, 20.0, 10.0]), np.array([2, 2, 5]), 20.0) == (0, True)
    # Infeasible fallback: lowest f1, ties -> fewer HAPS; flagged.
    f1 = np.array([30.0, 25.0, 25.0, 40.0])
    counts = np.array([1, 5, 4, 8])
    assert elite_index(f1, counts, 20.0) == (2, False)
    assert elite_index(np.array([np.inf, np.nan]), np.array([3, 2]), 20.0) == (1, False)


def _pool_two_fronts():
    """Front 1: (10, 2), (9, 3), (8, 4). Front 2: the staircase of docs/search.md Sec. 2.5."""
    f1 = np.concatenate([[10.0, 9.0, 8.0], STAIRCASE_F1])
    counts = np.concatenate([[2, 3, 4], STAIRCASE_N])
    pos = np.zeros((8, 8, 3))  # identical positions: d_dec = 0 in every front
    return f1, counts, pos


def test_environmental_selection_whole_fronts_then_descending_scd():
    """Front 2 has d_dec = 0 (D_max = 0) and d_obj = [0.50, 0.62, 0.48, 0.38, 0.50] with mean
    0.4951, so SCD = max(0, d_obj) = [0.50, 0.62, 0, 0, 0.50] for N = 2, 3, 6 and min = 0 for
    N = 4, 5. Six survivors: front 1 plus N3, then N2 and N6."""
    f1, counts, pos = _pool_two_fronts()
    settings = OptimizerSettings()
    for seed in range(5):
        keep, rescued = environmental_selection(
            f1, counts, pos, 6, settings, np.random.default_rng(seed)
        )
        assert not rescued
        assert keep[:3].tolist() == [0, 1, 2]
        assert keep[3] == 4  # N3 of front 2 (SCD 0.62)
        assert set(keep[4:].tolist()) == {3, 7}  # N2, N6 (SCD 0.5 each)
    keep, _ = environmental_selection(f1, counts, pos, 3, settings, np.random.default_rng(0))
    assert keep.tolist() == [0, 1, 2]


def test_environmental_selection_keeps_the_elite_when_front_one_overflows():
    """Front 1 = elite E (10, N2), B (9, N3), C (8, N4); E's HAPS are a subset of B's, C far.

    d_obj = [0.5, 1, 0.5] (mean 0.67); ANND: D(E,B) = 0, D(E,C) = D(B,C) ~ D_max, so
    d_dec ~ [1, 1, 2] (mean 1.33). E: both below the means -> SCD = min = 0.5; B: d_obj above
    -> 1; C: d_dec above -> 2. Two survivors by SCD are C and B; the guard puts E back."""
    f1 = np.array([10.0, 9.0, 8.0])
    counts = np.array([2, 3, 4])
    pos = np.zeros((3, 4, 3))
    pos[0, :2] = [[0, 0, 0], [1, 0, 0]]
    pos[1, :3] = [[0, 0, 0], [1, 0, 0], [0.5, 0.1, 0]]
    pos[2, :4] = [[10, 10, 10], [11, 10, 10], [10, 11, 10], [10, 10, 11]]
    off = OptimizerSettings(keep_elite=False)
    keep, rescued = environmental_selection(f1, counts, pos, 2, off, np.random.default_rng(0))
    assert sorted(keep.tolist()) == [1, 2] and not rescued
    on = OptimizerSettings(keep_elite=True)
    keep, rescued = environmental_selection(f1, counts, pos, 2, on, np.random.default_rng(0))
    assert sorted(keep.tolist()) == [0, 2] and rescued


def test_duplicate_mask_is_order_independent():
    rng = np.random.default_rng(8)
    ref = rng.random((3, 4, 3))
    ref_counts = np.array([2, 3, 4])
    new = np.zeros((4, 4, 3))
    new[0, :3] = ref[1, [2, 0, 1]]  # permutation of ref 1 -> duplicate
    new[1, :2] = ref[1, :2]  # subset, other count -> not a duplicate
    new[2, :2] = rng.random((2, 3))  # novel
    new[3, :2] = new[2, [1, 0]]  # duplicate of an earlier new one
    new_counts = np.array([3, 2, 2, 2])
    np.testing.assert_array_equal(
        duplicate_mask(new_counts, new, ref_counts, ref), [True, False, False, True]
    )
