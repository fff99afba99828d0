"""Variation operators: SBX, BLX-alpha, polynomial mutation, count genes, alignment.

Reference values follow the definitions of docs/search.md Sec. 1-2 and are worked out by
hand in the comments.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hapsplan.optimize import (
    OptimizerSettings,
    align_positions,
    assemble_child,
    blx_alpha_crossover,
    crossover_pairs,
    mutate_population,
    polynomial_mutation,
    round_count,
    sbx_crossover,
)
from hapsplan.region import HapsRegion

WALL_STREET = np.array([40.7069, -74.0113, 0.0])
REGION = HapsRegion(WALL_STREET)
BOX = np.array(REGION.box_enu_m)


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


def _pm_cdf(t, y, lower, upper, eta):
    """Closed-form CDF of Deb and Agrawal's bounded polynomial mutation of gene ``y``.

    With ``d1 = (y - lower) / w`` and ``d2 = (upper - y) / w`` (``w = upper - lower``),
    inverting ``delta_q(u)`` of each branch gives, for a step ``x >= 0`` [w],
    ``P(delta_q <= -x) = ((1 - x)^(eta+1) - (1 - d1)^(eta+1)) / (2 (1 - (1 - d1)^(eta+1)))``
    and ``P(delta_q >= x)`` the same with ``d2``: the step is bounded by ``-d1`` below and
    ``d2`` above, and each side carries half of the mass.
    """
    w = upper - lower
    d1, d2 = (y - lower) / w, (upper - y) / w
    p = eta + 1.0
    x = np.asarray(t, dtype=float) - y
    below = np.clip(-x / w, 0.0, d1)
    above = np.clip(x / w, 0.0, d2)
    left = ((1.0 - below) ** p - (1.0 - d1) ** p) / (2.0 * (1.0 - (1.0 - d1) ** p))
    right = ((1.0 - above) ** p - (1.0 - d2) ** p) / (2.0 * (1.0 - (1.0 - d2) ** p))
    return np.where(x < 0.0, left, 1.0 - right)


@pytest.mark.parametrize(("y", "eta"), [(10.6, 20.0), (13.5, 5.0)])
def test_polynomial_mutation_off_centre_follows_the_closed_form_distribution(y, eta):
    """At an off-centre gene the two bound distances differ, so the two sides of the
    distribution differ: a Kolmogorov-Smirnov test against the closed form (fixed seed), and
    each side's share of mass and largest step, checked against the bounds."""
    from scipy import stats

    lower, upper = 10.0, 14.0  # gene at 15 % or 87.5 % of its range
    out = polynomial_mutation(np.full(40_000, y), lower, upper, eta, np.random.default_rng(11))
    ks = stats.kstest(out, lambda t: _pm_cdf(t, y, lower, upper, eta))
    assert ks.pvalue > 0.01, ks
    # the CDF of the mirrored gene (bound distances swapped) is rejected by the same sample
    y_swapped = lower + upper - y
    swapped = stats.kstest(out, lambda t: _pm_cdf(t - y + y_swapped, y_swapped, lower, upper, eta))
    assert swapped.pvalue < 1e-6
    assert np.mean(out < y) == pytest.approx(0.5, abs=0.01)
    assert out.min() >= lower and out.max() <= upper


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
    the parents; index-wise pairing instead blends unrelated HAPS (docs/search.md Sec. 2.4)."""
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


def test_crossover_pairs_crosses_with_the_configured_sbx_form():
    """``sbx_bounded`` reaches SBX: the unbounded form gives both children of a gene one
    spread factor, so their sum is the parents' sum wherever neither child is clipped,
    while Deb's bounded form narrows the spread on the side of a nearby bound, which moves
    the sum (docs/search.md Sec. 2.1)."""
    n_pairs = 300
    lo, hi = BOX
    span = hi - lo
    pa, pb = np.zeros((n_pairs, 8, 3)), np.zeros((n_pairs, 8, 3))
    pa[:, 0] = lo + 0.02 * span  # one HAPS each, both near the lower corner of the box
    pb[:, 0] = lo + 0.30 * span
    ones = np.ones(n_pairs, dtype=np.int64)
    sbx = np.ones(n_pairs, dtype=bool)
    sums = {}
    for bounded in (False, True):
        settings = OptimizerSettings(sbx_bounded=bounded, sbx_prob_var=1.0, sbx_prob_swap=0.0)
        rng = np.random.default_rng(11)
        k1, x1, k2, x2 = crossover_pairs(
            ones, pa, ones, pb, sbx, sbx, settings, BOX, rng, _fresh_from_region(rng)
        )
        assert np.all(k1 == 1) and np.all(k2 == 1)
        inside = np.all((x1[:, 0] > lo) & (x1[:, 0] < hi) & (x2[:, 0] > lo) & (x2[:, 0] < hi), 1)
        assert inside.sum() > n_pairs // 2
        sums[bounded] = np.abs(x1[inside, 0] + x2[inside, 0] - pa[inside, 0] - pb[inside, 0])
    assert np.all(sums[False] <= 1e-9 * np.abs(span).max())
    assert np.mean(sums[True] > 1.0) > 0.5  # metres off the parents' sum
