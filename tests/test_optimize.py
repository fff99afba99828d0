"""Modified ASDNSGA-II: operators, sorting, crowding, selection and the engine.

The reference values come from the definitions in research/algorithm.md (Sec. 1.3-2.9) and
are worked out by hand in the comments; the end-to-end tests use a cheap synthetic objective
whose optimum per HAPS count is known in closed form.
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from hapsplan.optimize import (
    ASDNSGA2,
    OptimizerSettings,
    OptimizerState,
    align_positions,
    annd_matrix,
    assemble_child,
    blx_alpha_crossover,
    crossover_assignment,
    crossover_pairs,
    decision_crowding,
    duplicate_mask,
    elite_index,
    environmental_selection,
    fast_non_dominated_sort,
    ibts,
    mutate_population,
    objective_crowding,
    polynomial_mutation,
    round_count,
    sbx_crossover,
    special_crowding_distance,
)
from hapsplan.region import HapsRegion

WALL_STREET = np.array([40.7069, -74.0113, 0.0])
REGION = HapsRegion(WALL_STREET)
BOX = np.array(REGION.box_enu_m)


# ============================================================================ operators
def test_sbx_children_stay_in_bounds_and_copy_uncrossed_genes():
    rng = np.random.default_rng(0)
    lo, hi = np.array([0.0, -5.0, 10.0]), np.array([1.0, 5.0, 11.0])
    y1 = lo + rng.random((20_000, 3)) * (hi - lo)
    y2 = lo + rng.random((20_000, 3)) * (hi - lo)
    y1[:100] = lo  # parents on the bounds
    y2[100:200] = hi
    c1, c2 = sbx_crossover(y1, y2, lo, hi, 20.0, rng)
    assert np.all((c1 >= lo) & (c1 <= hi) & (c2 >= lo) & (c2 <= hi))
    assert np.mean(c1 != y1) > 0.3  # roughly half the variables are crossed
    d1, d2 = sbx_crossover(y1, y2, lo, hi, 20.0, rng, prob_var=0.0)
    np.testing.assert_array_equal(d1, y1)
    np.testing.assert_array_equal(d2, y2)


def test_sbx_preserves_the_pair_sum_exactly():
    """c1 + c2 = y1 + y2 per pair: exactly for the unbounded spread factor (one beta_q for both
    children) and, to rounding, for Deb's bounded form when the parents are far from the bounds
    (beta_L, beta_U >= 5 -> alpha = 2 - 5^-21, identical beta_q to ~1e-15)."""
    rng = np.random.default_rng(1)
    y1 = rng.random((5_000, 4))
    y2 = rng.random((5_000, 4))
    c1, c2 = sbx_crossover(y1, y2, -np.inf, np.inf, 20.0, rng, prob_var=1.0)
    np.testing.assert_allclose(c1 + c2, y1 + y2, rtol=0, atol=1e-14)
    c1, c2 = sbx_crossover(y1, y2, -1e9, 1e9, 5.0, rng, prob_var=1.0, bounded=False)
    np.testing.assert_allclose(c1 + c2, y1 + y2, rtol=0, atol=1e-12)
    z1, z2 = 0.4 + 0.2 * y1, 0.4 + 0.2 * y2
    c1, c2 = sbx_crossover(z1, z2, 0.0, 1.0, 20.0, rng, prob_var=1.0)
    np.testing.assert_allclose(c1 + c2, z1 + z2, rtol=0, atol=1e-12)
    assert np.mean(c1 != z1) > 0.99


def test_sbx_spread_factor_distribution():
    """Unbounded SBX: P(beta_q <= b) = b^(eta+1) / 2 for b <= 1 (Deb & Agrawal)."""
    rng = np.random.default_rng(2)
    n, eta = 200_000, 20.0
    y1, y2 = np.zeros(n), np.ones(n)
    c1, c2 = sbx_crossover(y1, y2, -np.inf, np.inf, eta, rng, prob_var=1.0, prob_swap=0.0)
    beta = c2 - c1  # (c2 - c1) / (y2 - y1)
    for b in (0.9, 0.97, 1.0):
        p = b ** (eta + 1) / 2
        se = np.sqrt(p * (1 - p) / n)
        assert abs(np.mean(beta <= b) - p) < 4 * se
    # Pitfall P2: children stay close to the parents (median deviation ~1.6 % of the gap).
    assert 0.005 < np.median(np.minimum(np.abs(c1), np.abs(c1 - 1))) < 0.03


@pytest.mark.parametrize("operator", ["sbx", "blx"])
def test_crossover_preserves_parent_mean_in_expectation(operator):
    rng = np.random.default_rng(3)
    n = 100_000
    y1, y2 = np.full(n, 0.3), np.full(n, 0.6)
    if operator == "sbx":
        c1, c2 = sbx_crossover(y1, y2, -10.0, 10.0, 20.0, rng, prob_var=1.0)
    else:
        c1, c2 = blx_alpha_crossover(y1, y2, -10.0, 10.0, 0.5, rng)
    for c in (c1, c2):
        se = c.std() / np.sqrt(n)
        assert abs(c.mean() - 0.45) < 4 * se
    if operator == "blx":
        # Each child is uniform on [0.3 - 0.15, 0.6 + 0.15].
        assert c1.min() >= 0.15 and c1.max() <= 0.75
        assert c1.min() < 0.151 and c1.max() > 0.749
        assert abs(c1.std() - 0.6 / np.sqrt(12)) < 0.005
        assert np.corrcoef(c1, c2)[0, 1] < 0.01  # independent children


def test_blx_children_clipped_to_bounds():
    rng = np.random.default_rng(4)
    y1, y2 = rng.random((10_000, 3)), rng.random((10_000, 3))
    c1, c2 = blx_alpha_crossover(y1, y2, 0.0, 1.0, 0.5, rng)
    assert np.all((c1 >= 0) & (c1 <= 1) & (c2 >= 0) & (c2 <= 1))
    assert np.any(c1 == 0.0) and np.any(c2 == 1.0)


def test_polynomial_mutation_distribution_bounds_and_mask():
    rng = np.random.default_rng(5)
    n, eta = 200_000, 20.0
    y = np.full(n, 0.5)
    out = polynomial_mutation(y, 0.0, 1.0, eta, rng)
    # For u <= 0.5 and delta_1 = 0.5: delta_q = (2u + (1-2u) 0.5^21)^(1/21) - 1, so
    # P(delta_q <= -x) = ((1-x)^21 - 0.5^21) / (2 (1 - 0.5^21)).
    for x in (0.02, 0.05, 0.1):
        p = ((1 - x) ** 21 - 0.5**21) / (2 * (1 - 0.5**21))
        se = np.sqrt(p * (1 - p) / n)
        assert abs(np.mean(out - 0.5 <= -x) - p) < 4 * se
    assert np.all((out >= 0) & (out <= 1))
    edge = polynomial_mutation(np.array([0.0, 1.0] * 1000), 0.0, 1.0, eta, rng)
    assert np.all((edge >= 0) & (edge <= 1))
    mask = np.arange(n) % 2 == 0
    masked = polynomial_mutation(y, 0.0, 1.0, eta, rng, mask=mask)
    assert np.all(masked[~mask] == 0.5) and np.mean(masked[mask] != 0.5) > 0.99


def test_round_count_half_up_and_clip():
    x = np.array([0.5, 0.99, 1.49, 1.5, 2.5, 3.5, 7.5, 8.49, 8.5, -3.0, 12.0])
    np.testing.assert_array_equal(round_count(x, 1, 8), [1, 1, 1, 2, 3, 4, 8, 8, 8, 1, 8])
    # Equal rounding mass: uniform on [N_min - 0.5, N_max + 0.5] gives each count 1/8.
    rng = np.random.default_rng(6)
    counts = round_count(rng.uniform(0.5, 8.5, 80_000), 1, 8)
    freq = np.bincount(counts, minlength=9)[1:] / 80_000
    assert np.all(np.abs(freq - 1 / 8) < 4 * np.sqrt(1 / 8 * 7 / 8 / 80_000))


def test_blx_on_the_count_gene_needs_a_gap_of_two():
    """Pitfall P3: BLX-0.5 on counts 3 and 4 only yields {3, 4}; 3 and 5 also yield 2, 4, 6."""
    rng = np.random.default_rng(7)
    n = 20_000
    for (a, b), expected in (((3, 4), {3, 4}), ((3, 5), {2, 3, 4, 5, 6})):
        c1, c2 = blx_alpha_crossover(np.full(n, a), np.full(n, b), 0.5, 8.5, 0.5, rng)
        got = set(round_count(np.concatenate([c1, c2]), 1, 8).tolist())
        assert got == expected


# ============================================================================ alignment
def test_hungarian_alignment_pairs_matched_haps():
    p1, p2, x = np.array([0.1, 0.2, 0.3]), np.array([0.8, 0.7, 0.6]), np.array([0.5, 0.0, 0.9])
    eps = 1e-3
    a = np.stack([p1, p2])
    b = np.stack([p2 + eps, x, p1 - eps])
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(align_positions(a, b, "hungarian", rng), [2, 0, 1])
    np.testing.assert_array_equal(align_positions(a, b, "index", rng), [0, 1, 2])
    # Nearest-neighbour greedy would pair a[0] with b[0] here; Hungarian minimises the total.
    a = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    b = np.array([[0.6, 0, 0], [-1.0, 0, 0]])
    np.testing.assert_array_equal(align_positions(a, b, "hungarian", rng), [1, 0])


def test_hungarian_alignment_minimises_total_distance():
    rng = np.random.default_rng(1)
    for _ in range(20):
        a, b = rng.random((3, 3)), rng.random((5, 3))
        order = align_positions(a, b, "hungarian", rng)
        assert sorted(order.tolist()) == list(range(5))
        cost = np.linalg.norm(a - b[order[:3]], axis=1).sum()
        best = min(
            np.linalg.norm(a - b[list(p)], axis=1).sum()
            for p in itertools.permutations(range(5), 3)
        )
        assert cost == pytest.approx(best, abs=1e-12)


def test_pool_rule_for_children_of_another_count():
    crossed = np.array([[1.0, 0, 0], [2.0, 0, 0]])
    unmatched = np.array([[10.0, 0, 0], [11.0, 0, 0], [12.0, 0, 0]])
    rng = np.random.default_rng(2)
    fresh_calls = []

    def fresh(k):
        fresh_calls.append(k)
        return np.full((k, 3), -7.0)

    one = assemble_child(crossed, unmatched, 1, rng, fresh)
    assert one.shape == (1, 3) and one[0, 0] in (1.0, 2.0)
    np.testing.assert_array_equal(assemble_child(crossed, unmatched, 2, rng, fresh), crossed)
    np.testing.assert_array_equal(
        assemble_child(crossed, unmatched, 4, rng, fresh)[:, 0], [1.0, 2.0, 10.0, 11.0]
    )
    np.testing.assert_array_equal(
        assemble_child(crossed, unmatched, 5, rng, fresh)[:, 0], [1, 2, 10, 11, 12]
    )
    assert fresh_calls == []
    seven = assemble_child(crossed, unmatched, 7, rng, fresh)
    np.testing.assert_array_equal(seven[:, 0], [1, 2, 10, 11, 12, -7, -7])
    assert fresh_calls == [2]
    # The random subset is uniform over the crossed positions.
    picks = [assemble_child(crossed, unmatched, 1, rng, fresh)[0, 0] for _ in range(2_000)]
    assert abs(np.mean(np.array(picks) == 1.0) - 0.5) < 0.05


def _fresh_from_region(rng):
    return lambda k: REGION.sample(rng, k)


def test_crossover_of_aligned_identical_parents_returns_the_same_haps():
    """Same HAPS set, shuffled order: after Hungarian alignment BLX (d = 0) and SBX (skip) copy
    the parents; index-wise pairing instead blends unrelated HAPS (pitfall P14)."""
    rng = np.random.default_rng(3)
    pts = REGION.sample(rng, 4)
    pos_a = np.zeros((1, 8, 3))
    pos_b = np.zeros((1, 8, 3))
    pos_a[0, :4] = pts
    pos_b[0, :4] = pts[[2, 0, 3, 1]]
    counts = np.array([4])
    for sbx in (False, True):
        settings = OptimizerSettings(alignment="hungarian")
        k1, x1, k2, x2 = crossover_pairs(
            counts, pos_a, counts, pos_b, [sbx], [sbx], settings, BOX, rng, _fresh_from_region(rng)
        )
        assert k1[0] == 4 and k2[0] == 4
        for x in (x1[0, :4], x2[0, :4]):
            d = np.linalg.norm(x[:, None, :] - pts[None, :, :], axis=-1).min(axis=1)
            assert np.all(d < 1e-6)
    settings = OptimizerSettings(alignment="index")
    k1, x1, _, _ = crossover_pairs(
        counts, pos_a, counts, pos_b, [False], [False], settings, BOX, rng, _fresh_from_region(rng)
    )
    d = np.linalg.norm(x1[0, :4, None, :] - pts[None, :, :], axis=-1).min(axis=1)
    assert np.any(d > 1_000.0)


def test_crossover_pairs_counts_pool_and_box():
    rng = np.random.default_rng(4)
    n_pairs = 400
    ca = rng.integers(1, 9, n_pairs)
    cb = rng.integers(1, 9, n_pairs)
    pa, pb = np.zeros((n_pairs, 8, 3)), np.zeros((n_pairs, 8, 3))
    for k in range(n_pairs):
        pa[k, : ca[k]] = REGION.sample(rng, ca[k])
        pb[k, : cb[k]] = REGION.sample(rng, cb[k])
    ops_a = rng.random(n_pairs) < 0.5
    ops_b = rng.random(n_pairs) < 0.5
    settings = OptimizerSettings()
    k1, x1, k2, x2 = crossover_pairs(
        ca, pa, cb, pb, ops_a, ops_b, settings, BOX, rng, _fresh_from_region(rng)
    )
    for k_child, x_child in ((k1, x1), (k2, x2)):
        assert np.all((k_child >= 1) & (k_child <= 8))
        active = np.arange(8)[None, :] < k_child[:, None]
        assert np.all(x_child[~active] == 0.0)
        assert np.all((x_child[active] >= BOX[0]) & (x_child[active] <= BOX[1]))
    # Children of equal-count parents under SBX keep the parents' counts (SBX on the count gene
    # with eta = 20 cannot move 0.5 away from equal parents), and swap them at most.
    same = (ca == cb) & ops_a & ops_b
    assert np.all(k1[same] == ca[same]) and np.all(k2[same] == cb[same])
    # A child whose count lies between the parents' keeps the larger parent's unmatched HAPS
    # verbatim (pool rule): every such HAPS equals one of the larger parent's positions.
    small, large = np.minimum(ca, cb), np.maximum(ca, cb)
    big_pos = np.where((ca >= cb)[:, None, None], pa, pb)
    checked = 0
    for k in np.flatnonzero(large - small >= 2):
        if small[k] < k1[k] <= large[k]:
            extra = x1[k, small[k] : k1[k]]
            d = np.linalg.norm(extra[:, None, :] - big_pos[k, None, : large[k]], axis=-1)
            assert np.all(d.min(axis=1) == 0.0)
            checked += 1
    assert checked > 20


def test_mutation_gate_count_changes_and_minimum_one_gene():
    rng = np.random.default_rng(5)
    n = 600
    counts = rng.integers(1, 9, n)
    pos = np.zeros((n, 8, 3))
    for i in range(n):
        pos[i, : counts[i]] = REGION.sample(rng, counts[i])
    settings = OptimizerSettings(mutation="per_pair")
    eligible = np.arange(n) % 2 == 0
    k, x, mutated = mutate_population(
        counts, pos, eligible, settings, BOX, rng, _fresh_from_region(rng)
    )
    np.testing.assert_array_equal(mutated, eligible)  # per_pair: at least one gene when gated
    np.testing.assert_array_equal(k[~eligible], counts[~eligible])
    np.testing.assert_array_equal(x[~eligible], pos[~eligible])
    changed = (k != counts) | np.any(x != pos, axis=(1, 2))
    assert np.mean(changed[eligible]) > 0.9
    for i in np.flatnonzero(k != counts):
        old = pos[i, : counts[i]]
        new = x[i, : k[i]]
        assert np.all(x[i, k[i] :] == 0.0)
        if k[i] < counts[i]:  # deletion keeps a subset of the (possibly mutated) HAPS
            assert k[i] >= 1
        else:  # growth appends feasible fresh HAPS
            assert REGION.contains(new[counts[i] :]).all()
        assert new.shape[0] == k[i] and old.shape[0] == counts[i]
    # per_gene with probability 1/n_genes on average mutates ~1 gene per child
    s2 = OptimizerSettings(mutation="per_gene", mutation_gene_prob=0.0)
    k, x, mutated = mutate_population(
        counts, pos, np.ones(n, bool), s2, BOX, rng, _fresh_from_region(rng)
    )
    assert not mutated.any() and np.array_equal(x, pos)
    s3 = OptimizerSettings(mutation="per_gene", count_step_prob=1.0)
    k, _, mutated = mutate_population(
        counts, pos, np.ones(n, bool), s3, BOX, rng, _fresh_from_region(rng)
    )
    assert mutated.all()
    step = np.abs(k - counts)
    assert np.mean(step == 1) > 0.95  # +-1 steps (rarely cancelled by a count-gene PM move)
    assert np.all(k[counts == 1] >= 1) and np.all(k[counts == 8] <= 8)


# ============================================================================ sorting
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


# ============================================================================ crowding
STAIRCASE_N = np.array([2, 3, 4, 5, 6])
STAIRCASE_F1 = np.array([22.9, 19.5, 17.7, 16.3, 15.8])


def test_objective_crowding_reproduces_the_staircase_example():
    """algorithm.md Sec. 2.5 worked example, by hand.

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
    # Only N3 passes the strict "> 0.5" test; the boundaries sit at exactly 0.5 (pitfall P4).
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
    assert d[0, 1] == 0.0  # A nested in B: ANND(A -> B) = 0 (pitfall P13)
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


# ============================================================================ selection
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
    """Front 1: (10, 2), (9, 3), (8, 4). Front 2: the staircase of algorithm.md Sec. 2.5."""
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


# ============================================================================ engine
TARGETS = REGION.from_lla(
    np.array([[40.95, -74.20, 20_000.0], [40.45, -74.25, 19_500.0], [40.75, -73.55, 20_500.0]])
)
A_M, W_PER_M = 30.0, 1e-3


def coverage_objective(haps_enu_m: np.ndarray, active: np.ndarray) -> np.ndarray:
    """f1 = A / sqrt(N) + W * mean over targets of the distance to the nearest HAPS.

    Like the CRLB it decreases with N, and the per-count optimum is known: for N >= 3 (one HAPS
    on each target) f1* = A / sqrt(N) (17.32 m for N = 3, feasible for tau = 20 m); for N = 2 it
    is A / sqrt(2) + W d_min / 3 > 21.2 m (infeasible), so N* = 3 is the fewest HAPS meeting
    tau. W = 1 m of f1 per km of mean miss distance.
    """
    d = np.linalg.norm(haps_enu_m[:, :, None, :] - TARGETS[None, None, :, :], axis=-1)
    d = np.where(active[:, :, None], d, np.inf).min(axis=1)
    return A_M / np.sqrt(active.sum(axis=1)) + W_PER_M * d.mean(axis=1)


class CountingObjective:
    def __init__(self, fn=coverage_objective):
        self.fn = fn
        self.batch_sizes: list[int] = []

    def __call__(self, haps_enu_m, active):
        assert haps_enu_m.shape[1:] == (8, 3) and active.shape == haps_enu_m.shape[:2]
        assert np.all(haps_enu_m[~active] == 0.0)
        assert np.array_equal(active, np.arange(8)[None, :] < active.sum(axis=1)[:, None])
        self.batch_sizes.append(len(active))
        return self.fn(haps_enu_m, active)


def test_targets_are_feasible_and_the_optimum_is_known():
    assert REGION.contains(TARGETS).all()
    pos = np.zeros((1, 8, 3))
    pos[0, :3] = TARGETS
    act = np.arange(8)[None, :] < 3
    assert coverage_objective(pos, act)[0] == pytest.approx(A_M / np.sqrt(3), abs=1e-12)
    d_min = min(np.linalg.norm(a - b) for a, b in itertools.combinations(TARGETS, 2))
    assert A_M / np.sqrt(2) + W_PER_M * d_min / 3 > 20.0


def test_initialize_stratified_feasible_one_call():
    obj = CountingObjective()
    opt = ASDNSGA2(obj, REGION, OptimizerSettings(), seed=1)
    state = opt.initialize()
    assert obj.batch_sizes == [50]
    assert state.generation == 0 and state.evaluations == 50
    hist = np.bincount(state.counts, minlength=9)[1:]
    assert hist.min() == 6 and hist.max() == 7 and hist.sum() == 50
    active = np.arange(8)[None, :] < state.counts[:, None]
    assert REGION.contains(state.positions[active], tol_m=0.0).all()
    assert np.all(state.positions[~active] == 0.0)
    np.testing.assert_array_equal(state.f1, coverage_objective(state.positions, active))
    assert len(state.history) == 1 and np.isnan(state.history[0].sbx_fraction)


def _elite_keys(history):
    return [
        (0, r.best_count, r.best_f1) if r.best_feasible else (1, r.best_f1, r.best_count)
        for r in history
    ]


@pytest.mark.parametrize("preset", ["paper", "robust"])
def test_finds_the_known_optimum_within_the_default_budget(preset):
    """Default 50 x 100 run. N* = 3 must be found with f1 near 17.32 m: within 1.5 m for the
    paper preset (almost no mutation, P1) and 0.3 m for the robust one, i.e. a mean miss
    distance of 1.5 / 0.3 km in a 237 km wide box, where random 3-HAPS layouts miss by
    tens of km (the initial elite is infeasible)."""
    obj = CountingObjective()
    opt = ASDNSGA2(obj, REGION, OptimizerSettings.preset(preset), seed=0)
    res = opt.run()
    optimum = A_M / np.sqrt(3)
    tol = 1.5 if preset == "paper" else 0.3
    assert res.best_count == 3 and res.best_feasible
    assert optimum - 1e-9 <= res.best_f1 <= optimum + tol
    assert not res.history[0].best_feasible
    # Bookkeeping: one objective call per generation, 50 new individuals each, cache is exact.
    assert obj.batch_sizes == [50] * 101 and res.evaluations == 5_050
    state = res.state
    active = np.arange(8)[None, :] < state.counts[:, None]
    np.testing.assert_array_equal(state.f1, coverage_objective(state.positions, active))
    assert REGION.contains(state.positions[active], tol_m=1e-6).all()
    assert np.all(state.positions[~active] == 0.0)
    np.testing.assert_allclose(
        res.best_positions_enu_m, state.positions[elite_index(state.f1, state.counts, 20.0)[0], :3]
    )
    # Every HAPS of the elite sits near a different target.
    d = np.linalg.norm(res.best_positions_enu_m[:, None, :] - TARGETS[None], axis=-1)
    assert sorted(d.argmin(axis=1).tolist()) == [0, 1, 2]
    # Staircase: every count keeps a member; counts >= 3 are near their optimum A / sqrt(N).
    assert sorted(res.lowest_f1_by_count) == list(range(1, 9))
    for n in range(3, 9):
        assert res.lowest_f1_by_count[n] <= A_M / np.sqrt(n) + tol
    # Elite (P12: the last record is the final population's elite) never gets worse:
    # feasibility is never lost, the count never grows once feasible, f1 never rises at equal
    # count (paper Fig. 3).
    keys = _elite_keys(res.history)
    assert all(a >= b for a, b in itertools.pairwise(keys))
    last = res.history[-1]
    assert (last.best_count, last.best_f1) == (res.best_count, res.best_f1)
    fractions = np.array([r.sbx_fraction for r in res.history[1:]])
    assert np.all((fractions >= 0) & (fractions <= 1))
    assert 0.0 < np.mean(fractions) < 0.2  # SBX is rare with the Yue-mean convention (P4)
    assert all(r.sbx_children <= r.crossover_children for r in res.history)


def test_per_pair_mutation_rate_and_duplicate_elimination():
    paper = ASDNSGA2(coverage_objective, REGION, OptimizerSettings.preset("paper"), seed=3)
    hist = paper.run().history[1:]
    mutated = np.array([r.mutated_children for r in hist])
    assert np.all(mutated % 2 == 0)  # both children of a gated pair
    # 100 generations x 25 pairs x p_m = 0.01: 25 mutated pairs expected (sd 5).
    assert 10 <= mutated.sum() / 2 <= 45
    assert sum(r.duplicates_replaced for r in hist) == 0
    robust = ASDNSGA2(coverage_objective, REGION, OptimizerSettings.preset("robust"), seed=3)
    state = robust.run().state
    rhist = state.history[1:]
    assert sum(r.duplicates_replaced for r in rhist) > 0
    z = (state.positions - BOX[0]) / (BOX[1] - BOX[0])
    # No two survivors are duplicates unless the retries gave up on one.
    assert (
        sum(r.duplicates_kept for r in rhist) > 0
        or not duplicate_mask(state.counts, z, state.counts[:0], z[:0]).any()
    )


@pytest.mark.parametrize(("mode", "fraction"), [("sbx", 1.0), ("blx", 0.0)])
def test_crossover_mode_switch_is_recorded(mode, fraction):
    settings = OptimizerSettings(crossover=mode, generations=3)
    res = ASDNSGA2(coverage_objective, REGION, settings, seed=2).run()
    assert all(r.sbx_fraction == fraction for r in res.history[1:])


def test_same_seed_same_result_and_resume_equals_uninterrupted():
    settings = OptimizerSettings.preset("robust", generations=12)
    full = ASDNSGA2(coverage_objective, REGION, settings, seed=4).run()
    again = ASDNSGA2(coverage_objective, REGION, settings, seed=4).run()
    dump = json.dumps(full.state.to_dict())
    assert json.dumps(again.state.to_dict()) == dump
    other = ASDNSGA2(coverage_objective, REGION, settings, seed=5).run()
    assert json.dumps(other.state.to_dict()) != dump
    # Interrupt after 5 generations, round-trip through JSON text, continue with a new engine.
    saved = []

    def stop_at_5(state):
        saved.append(json.dumps(state.to_dict()))
        return state.generation >= 5

    partial = ASDNSGA2(coverage_objective, REGION, settings, seed=4).run(callback=stop_at_5)
    assert partial.state.generation == 5 and len(saved) == 6
    resumed_state = OptimizerState.from_dict(json.loads(saved[-1]))
    resumed = ASDNSGA2(coverage_objective, REGION, settings, seed=999).run(resumed_state)
    assert json.dumps(resumed.state.to_dict()) == dump
    assert resumed.best_f1 == full.best_f1 and resumed.best_count == full.best_count
    np.testing.assert_array_equal(resumed.best_positions_enu_m, full.best_positions_enu_m)
    # step() is pure: stepping the same state twice gives the same next state.
    opt = ASDNSGA2(coverage_objective, REGION, settings, seed=4)
    s5 = OptimizerState.from_dict(json.loads(saved[-1]))
    assert json.dumps(opt.step(s5).to_dict()) == json.dumps(opt.step(s5).to_dict())
    assert s5.generation == 5


def test_resume_with_other_settings_is_rejected_but_budget_can_grow():
    settings = OptimizerSettings(generations=2)
    short = ASDNSGA2(coverage_objective, REGION, settings, seed=0).run()
    other = ASDNSGA2(coverage_objective, REGION, OptimizerSettings(eta_crossover=15.0), seed=0)
    with pytest.raises(ValueError, match="different optimizer settings"):
        other.step(short.state)
    longer = OptimizerSettings(generations=4)
    extended = ASDNSGA2(coverage_objective, REGION, longer, seed=0).run(short.state)
    direct = ASDNSGA2(coverage_objective, REGION, longer, seed=0).run()
    assert extended.state.generation == 4
    np.testing.assert_array_equal(extended.state.f1, direct.state.f1)


def test_infinite_and_nan_objective_values_are_handled():
    def objective(haps, active):
        f = coverage_objective(haps, active)
        n = active.sum(axis=1)
        return np.where(n == 1, np.inf, np.where(n == 2, np.nan, f))

    res = ASDNSGA2(objective, REGION, OptimizerSettings(generations=5), seed=0).run()
    assert np.all(np.isfinite(res.state.f1) | (res.state.f1 == np.inf))
    keys = _elite_keys(res.history)
    assert all(a >= b for a, b in itertools.pairwise(keys))


def test_presets_and_settings_round_trip():
    paper, robust = OptimizerSettings.preset("paper"), OptimizerSettings.preset("robust")
    assert paper == OptimizerSettings()
    assert (paper.crossover_probability, paper.mutation_probability) == (0.9, 0.01)
    assert (paper.eta_crossover, paper.eta_mutation, paper.population, paper.generations) == (
        20.0,
        20.0,
        50,
        100,
    )
    assert (paper.count_min, paper.count_max, paper.threshold_m) == (1, 8, 20.0)
    assert (paper.d_dec_threshold, paper.d_obj_threshold, paper.blx_alpha) == (0.5, 0.5, 0.5)
    assert paper.mutation == "per_pair" and not paper.eliminate_duplicates
    assert paper.count_step_prob == 0.0
    diff = {k for k, v in robust.to_dict().items() if paper.to_dict()[k] != v}
    assert diff == {"mutation", "eliminate_duplicates", "count_step_prob"}
    assert OptimizerSettings.from_dict(json.loads(json.dumps(robust.to_dict()))) == robust
    assert OptimizerSettings.preset("paper", population=20).population == 20
    with pytest.raises(ValueError):
        OptimizerSettings.preset("fast")
    with pytest.raises(ValueError):
        OptimizerSettings(mutation="sometimes")
