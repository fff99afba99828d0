"""Sorting, crowding and selection on hand-worked cases (docs/search.md Sec. 3-5).

The objective-space crowding of fronts with infinite or NaN values and with ties; crowding
computed front by front; the defaults of the crossover-type assignment; duplicates whose HAPS
share coordinates, at a zero tolerance and either side of a tolerance; each refusal's
sentence.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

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
    population_crowding,
)


def test_objective_crowding_replaces_infinite_values_after_the_finite_maximum():
    """``+inf`` (and NaN, treated as ``+inf``) becomes ``max_finite + max(range, 1)``.

    f1 = (inf, 10, 8, 6): 6 -> 1 (minimum), 8 -> (10 - 6) / 8 = 0.5, 10 -> (14 - 8) / 8 =
    0.75 (inf -> 10 + 4 = 14, span 8), inf -> 0; N = (1, 2, 3, 4): 1, 2/3, 2/3, 0.
    A range below one: f1 = (inf, 1.2, 1.0, 1.1): inf -> 1.2 + 1 = 2.2, span 1.2, so 1.2 ->
    (2.2 - 1.1) / 1.2 = 11/12 and 1.1 -> (1.2 - 1.0) / 1.2 = 1/6.
    """
    f = np.array([[np.inf, 1.0], [10.0, 2.0], [8.0, 3.0], [6.0, 4.0]])
    expected = [(0.0 + 1.0) / 2, (0.75 + 2 / 3) / 2, (0.5 + 2 / 3) / 2, (1.0 + 0.0) / 2]
    np.testing.assert_allclose(objective_crowding(f), expected, rtol=0, atol=1e-15)
    small = np.array([[np.inf], [1.2], [1.0], [1.1]])
    np.testing.assert_allclose(objective_crowding(small), [0.0, 11 / 12, 1.0, 1 / 6], atol=1e-15)
    small[0, 0] = np.nan
    np.testing.assert_allclose(objective_crowding(small), [0.0, 11 / 12, 1.0, 1 / 6], atol=1e-15)
    # every value infinite: a zero range, so 1 for every member
    np.testing.assert_array_equal(objective_crowding(np.full((3, 1), np.inf)), [1.0, 1.0, 1.0])


def test_objective_crowding_orders_ties_by_input_or_at_random():
    """f1 = (1, 1, 1, 3): in sorted order the first gets 1, the second (1 - 1) / 2 = 0, the
    third (3 - 1) / 2 = 1, the maximum 0. Without a generator the tied members keep their
    input order; with one, each of them is the middle one (0) a third of the time."""
    f = np.array([[1.0], [1.0], [1.0], [3.0]])
    np.testing.assert_array_equal(objective_crowding(f), [1.0, 0.0, 1.0, 0.0])
    middle = np.zeros(3)
    for seed in range(600):
        d = objective_crowding(f, np.random.default_rng(seed))
        assert sorted(d[:3].tolist()) == [0.0, 1.0, 1.0] and d[3] == 0.0
        middle[np.flatnonzero(d[:3] == 0.0)] += 1
    assert stats.chisquare(middle).pvalue > 1e-3


def _crowding_reference(v):
    """Yue's crowding of one objective by a plain loop over Python's stable sort."""
    m = len(v)
    order = sorted(range(m), key=lambda i: v[i])
    span = v[order[-1]] - v[order[0]]
    out = [1.0] * m
    if m > 1 and span > 0:
        out[order[0]], out[order[-1]] = 1.0, 0.0
        for k in range(1, m - 1):
            out[order[k]] = (v[order[k + 1]] - v[order[k - 1]]) / span
    return out


def test_objective_crowding_without_a_generator_keeps_the_input_order_of_ties():
    """A large front with many ties (100 members on four values): without a generator the
    ties keep their input order, as a stable sort does."""
    v = np.round(np.random.default_rng(3).random(100) * 3.0)
    np.testing.assert_array_equal(objective_crowding(v[:, None]), _crowding_reference(v.tolist()))


def test_tournaments_draw_uniform_distinct_pairs():
    """Four members of strictly increasing rank: the lower rank wins, so with uniform distinct
    pairs member k wins the (3 - k) of the 6 pairs it has with worse members: 1/2, 1/3, 1/6,
    0 (one call, so the pairs of different tournaments are independent). A population of one
    gives that member every slot."""
    sel = ibts(np.array([1, 2, 3, 4]), np.zeros(4), 6_000, np.random.default_rng(4))
    freq = np.bincount(sel, minlength=4)
    assert freq[3] == 0
    assert stats.chisquare(freq[:3], 6_000 * np.array([1 / 2, 1 / 3, 1 / 6])).pvalue > 1e-3
    one = ibts(np.array([1]), np.array([0.5]), 5, np.random.default_rng(0))
    assert one.dtype == np.int64 and one.tolist() == [0, 0, 0, 0, 0]


def test_population_crowding_is_computed_front_by_front():
    """Three fronts, interleaved in the population; each front's HAPS coincide (``D_max = 0``,
    so ``d_dec = 0``) but for the single member of front 3 (``d_dec = d_obj = 1``).

    Front 1 (10, 2), (9, 3), (8, 4): d_obj = 0.5, 1, 0.5 (mean 2/3), so SCD = 0, 1, 0.
    Front 2 (12, 3), (11, 4): d_obj = 0.5, 0.5, neither above the mean: SCD = 0, 0.
    Front 3 (20, 8): 1, 1, 1.
    """
    f1 = np.array([12.0, 10.0, 9.0, 11.0, 20.0, 8.0])
    counts = np.array([3, 2, 3, 4, 8, 4])
    ranks = fast_non_dominated_sort(np.column_stack([f1, counts]))
    np.testing.assert_array_equal(ranks, [2, 1, 1, 2, 3, 1])
    pos = np.zeros((6, 8, 3))
    pos[[0, 3]] = 0.3
    pos[[1, 2, 5]] = 0.7
    pos[4] = np.linspace(0.0, 1.0, 24).reshape(8, 3)
    d_dec, d_obj, scd = population_crowding(
        ranks, pos, counts, f1, OptimizerSettings(), np.random.default_rng(0)
    )
    np.testing.assert_array_equal(d_dec, [0.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    np.testing.assert_array_equal(d_obj, [0.5, 0.5, 1.0, 0.5, 1.0, 0.5])
    np.testing.assert_array_equal(scd, [0.0, 0.0, 1.0, 0.0, 1.0, 0.0])


def test_population_crowding_orders_ties_with_the_generator_it_is_given():
    """One front (1, 3), (1, 3), (1, 3), (3, 1): the tied members' crowding depends on their
    random order, so different generators give different values (the same one the same)."""
    f1 = np.array([1.0, 1.0, 1.0, 3.0])
    counts = np.array([3, 3, 3, 1])
    ranks = np.ones(4, dtype=np.int64)
    pos = np.zeros((4, 3, 3))
    s = OptimizerSettings()
    seen = set()
    for seed in range(40):
        d_obj = population_crowding(ranks, pos, counts, f1, s, np.random.default_rng(seed))[1]
        again = population_crowding(ranks, pos, counts, f1, s, np.random.default_rng(seed))[1]
        np.testing.assert_array_equal(d_obj, again)
        seen.add(tuple(d_obj.tolist()))
    assert len(seen) > 1


@pytest.mark.parametrize(
    ("switch", "d_dec", "d_obj"),
    [
        ({}, [4 / 3, 0.275 / 0.3, 0.475 / 0.3], [0.5, 1.0, 0.5]),
        ({"annd_aggregation": "sum"}, [8 / 7, 9 / 7, 13 / 7], [0.5, 1.0, 0.5]),
        ({"d_dec_rule": "nearest"}, [1 / 3, 1 / 3, 0.175 / 0.3], [0.5, 1.0, 0.5]),
        ({"cd_aggregation": "sum"}, [4 / 3, 0.275 / 0.3, 0.475 / 0.3], [1.0, 2.0, 1.0]),
    ],
)
def test_population_crowding_follows_the_crowding_switches(switch, d_dec, d_obj):
    """One front (ranks given): A = {0}, B = {0.1, 0.5}, C = {0.3, 0.35, 0.35} on a line
    (box-normalised), f1 = 3, 2, 1 with N = 1, 2, 3.

    ANND, mean: D(A, B) = 0.1, D(A, C) = 0.3, D(B, C) = ANND(B -> C) = (0.2 + 0.15) / 2 =
    0.175, D_max = 0.3; two nearest: A (0.1 + 0.3) / 0.3, B (0.1 + 0.175) / 0.3, C (0.175 +
    0.3) / 0.3; nearest: 0.1 / 0.3, 0.1 / 0.3, 0.175 / 0.3. ANND, sum: D(B, C) = 0.35 = D_max:
    (0.1 + 0.3), (0.1 + 0.35), (0.3 + 0.35) over 0.35. Objective crowding: f1 gives 0, 1, 1
    and N gives 1, 1, 0: mean 0.5, 1, 0.5; sum twice that.
    """
    pos = np.zeros((3, 3, 3))
    pos[0, :1, 0] = [0.0]
    pos[1, :2, 0] = [0.1, 0.5]
    pos[2, :3, 0] = [0.3, 0.35, 0.35]
    got_dec, got_obj, _ = population_crowding(
        np.ones(3, dtype=np.int64),
        pos,
        np.array([1, 2, 3]),
        np.array([3.0, 2.0, 1.0]),
        OptimizerSettings(**switch),
        np.random.default_rng(0),
    )
    np.testing.assert_allclose(got_dec, d_dec, rtol=1e-12)
    np.testing.assert_allclose(got_obj, d_obj, rtol=1e-12)


def test_truncation_of_a_front_with_tied_members_picks_one_of_them_at_random():
    """Members 0-2 tie at (f1, N) = (1, 3) and sit symmetrically (box-normalised corners of a
    small triangle), member 3 is (3, 1); one front of four, two survive. Member 3 has the
    largest SCD (2) and always survives; of the tied ones the one whose random place in the
    objective sort gives it d_obj = 1 (SCD 1) survives, each with probability 1/3."""
    angles = 2.0 * np.pi * np.arange(3) / 3.0
    z = np.zeros((4, 3, 3))
    z[:3] = np.stack([0.5 + 0.01 * np.cos(angles), 0.5 + 0.01 * np.sin(angles), [0.2] * 3], 1)[
        :, None, :
    ]
    z[3, 0] = [0.5, 0.5, 0.9]
    f1, counts = np.array([1.0, 1.0, 1.0, 3.0]), np.array([3, 3, 3, 1])
    settings = OptimizerSettings(keep_elite=False)
    kept = np.zeros(3)
    for seed in range(300):
        keep, rescued = environmental_selection(
            f1, counts, z, 2, settings, np.random.default_rng(seed)
        )
        assert keep[0] == 3 and keep[1] < 3
        assert rescued is False  # the guard is off
        kept[keep[1]] += 1
    assert stats.chisquare(kept).pvalue > 1e-3, kept


def test_the_elite_guard_replaces_the_last_survivor_and_only_when_needed():
    """Front 1 is the staircase E (10, N2), B (9, N3), C (8, N4), D (7, N5); E's HAPS are
    two of B's, so E is the least crowded-apart member and three survivors by SCD leave it
    out. The guard keeps the other survivors and their order and puts the elite (E, the
    fewest HAPS meeting tau) in place of the last, lowest-SCD one. When the elite survives
    on its own (its HAPS far from the others), nothing is replaced or duplicated."""
    f1 = np.array([10.0, 9.0, 8.0, 7.0])
    counts = np.array([2, 3, 4, 5])
    pos = np.zeros((4, 5, 3))
    pos[0, :2] = [[0, 0, 0], [0.1, 0, 0]]
    pos[1, :3] = [[0, 0, 0], [0.1, 0, 0], [0.05, 0.1, 0]]
    pos[2, :4] = [[0.9, 0.9, 0.9], [0.8, 0.9, 0.9], [0.9, 0.8, 0.9], [0.9, 0.9, 0.8]]
    pos[3, :5] = [
        [0.2, 0.9, 0.1],
        [0.3, 0.9, 0.1],
        [0.2, 0.8, 0.1],
        [0.2, 0.9, 0.2],
        [0.25, 0.85, 0.15],
    ]
    assert elite_index(f1, counts, 20.0) == (0, True)
    for seed in range(3):
        off, rescued_off = environmental_selection(
            f1, counts, pos, 3, OptimizerSettings(keep_elite=False), np.random.default_rng(seed)
        )
        on, rescued_on = environmental_selection(
            f1, counts, pos, 3, OptimizerSettings(keep_elite=True), np.random.default_rng(seed)
        )
        assert 0 not in off and rescued_off is False
        assert on.tolist() == [*off[:-1].tolist(), 0] and rescued_on is True
    far = np.zeros((3, 4, 3))
    far[0, :2] = [[0, 0, 1.0], [0, 0.1, 1.0]]
    far[1, :3] = [[0.9, 0.9, 0], [0.8, 0.9, 0], [0.9, 0.8, 0]]
    far[2, :4] = [[0.9, 0.9, 0], [0.8, 0.9, 0], [0.9, 0.8, 0], [0.85, 0.85, 0]]
    keep, rescued = environmental_selection(
        f1[:3], counts[:3], far, 2, OptimizerSettings(), np.random.default_rng(0)
    )
    assert 0 in keep and len(set(keep.tolist())) == 2 and rescued is False


def test_crossover_assignment_default_thresholds_are_one_half():
    ranks = np.array([1, 1, 1, 1])
    d_dec = np.array([0.6, 0.5, 0.6, 0.51])
    d_obj = np.array([0.6, 0.6, 0.5, 0.51])
    np.testing.assert_array_equal(
        crossover_assignment(ranks, d_dec, d_obj), [True, False, False, True]
    )


def test_duplicates_with_shared_coordinates_and_tolerances():
    """Sets whose HAPS share an x or a y coordinate, in another order, are duplicates (the
    canonical order sorts by x, then y, then z); a zero tolerance still finds exact clones;
    a difference of half the tolerance is a duplicate, of three times it is not."""
    a = np.array([[0.1, 0.2, 0.3], [0.1, 0.5, 0.3], [0.4, 0.2, 0.3]])
    ref = a[None]
    new = a[[2, 1, 0]][None]
    np.testing.assert_array_equal(duplicate_mask([3], new, [3], ref), [True])
    np.testing.assert_array_equal(duplicate_mask([3], new, [3], ref, tol=0.0), [True])
    # the same against an earlier new individual, with no reference at all
    twice = np.concatenate([ref, new])
    np.testing.assert_array_equal(
        duplicate_mask([3, 3], twice, [], np.zeros((0, 3, 3)), tol=0.0), [False, True]
    )
    tol = 1e-6
    near = new.copy()
    near[0, 0, 1] += 0.5 * tol
    far = new.copy()
    far[0, 0, 1] += 3.0 * tol
    np.testing.assert_array_equal(
        duplicate_mask([3, 3], np.concatenate([near, far]), [3], ref, tol=tol), [True, False]
    )
    # the default tolerance is tight: a micrometre in normalised units is not a duplicate
    np.testing.assert_array_equal(duplicate_mask([3], far, [3], ref), [False])


def test_refusals_name_the_bad_argument():
    with pytest.raises(ValueError, match=r"^objectives must be \(P, M\)$"):
        fast_non_dominated_sort(np.array([1.0, 2.0]))
    pos, counts = np.zeros((2, 1, 3)), np.array([1, 1])
    with pytest.raises(ValueError, match="^unknown aggregation 'median'$"):
        annd_matrix(pos, counts, "median")
    with pytest.raises(ValueError, match="^unknown aggregation 'median'$"):
        objective_crowding(np.array([[1.0, 2.0], [2.0, 1.0]]), None, "median")
    d = np.array([[0.0, 1.0, 2.0], [1.0, 0.0, 1.5], [2.0, 1.5, 0.0]])
    with pytest.raises(ValueError, match="^unknown rule 'furthest'$"):
        decision_crowding(d, "furthest")
    with pytest.raises(ValueError, match="^empty population$"):
        elite_index(np.array([]), np.array([], dtype=int), 20.0)


def test_population_crowding_of_an_empty_population_is_three_empty_arrays():
    out = population_crowding(
        np.zeros(0, dtype=np.int64),
        np.zeros((0, 8, 3)),
        np.zeros(0, dtype=np.int64),
        np.zeros(0),
        OptimizerSettings(),
        np.random.default_rng(0),
    )
    assert [a.shape for a in out] == [(0,), (0,), (0,)]
