"""Variation operators against closed forms, a peer library and hand-worked cases.

Bounded SBX near a bound against the closed-form distribution of its spread factor and
against pymoo's ``cross_sbx``; SBX's per-variable and exchange probabilities; polynomial
mutation of a gene on its bound; the per-pair and per-gene mutation rates against the exact
distribution of the number of mutated genes; the count gene's mutation against the closed
form of bounded polynomial mutation followed by half-up rounding; the +-1 count step and the
deletion and growth of HAPS; the alignment's edge cases (docs/search.md Sec. 2).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from hapsplan.optimize import (
    OptimizerSettings,
    align_positions,
    mutate_population,
    polynomial_mutation,
    sbx_crossover,
)
from hapsplan.region import HapsRegion

WALL_STREET = np.array([40.7069, -74.0113, 0.0])
REGION = HapsRegion(WALL_STREET)
BOX = np.array(REGION.box_enu_m)


def _spread_cdf(b, beta, eta):
    """``P(beta_q <= b)`` of Deb and Agrawal's bounded spread factor.

    With ``p = eta + 1`` and ``alpha = 2 - beta^-p``: ``beta_q = (u alpha)^(1/p)`` for
    ``u <= 1/alpha`` and ``(2 - u alpha)^(-1/p)`` otherwise, ``u ~ U(0, 1)``. Inverting each
    branch: ``P(beta_q <= b) = b^p / alpha`` for ``0 <= b <= 1`` and ``(2 - b^-p) / alpha``
    for ``1 < b <= beta`` (1 at ``b = beta``: the child reaches the bound and no further).
    """
    p = eta + 1.0
    alpha = 2.0 - beta**-p
    b = np.clip(np.asarray(b, dtype=float), 1e-300, None)
    inner = np.where(b <= 1.0, b**p, 2.0 - b**-p)
    return np.clip(inner / alpha, 0.0, 1.0)


@pytest.mark.parametrize(("y1", "y2", "eta"), [(0.1, 0.3, 2.0), (0.9, 0.999, 20.0)])
def test_bounded_sbx_near_a_bound_follows_the_closed_form(y1, y2, eta):
    """Parents near a bound, every variable crossed, no exchange: the lower child is
    ``(y1 + y2 - beta_q(beta_L) (y2 - y1)) / 2`` and the upper ``(y1 + y2 + beta_q(beta_U)
    (y2 - y1)) / 2``, with ``beta_L = 1 + 2 (y1 - lower) / (y2 - y1)`` and ``beta_U = 1 + 2
    (upper - y2) / (y2 - y1)``. Kolmogorov-Smirnov tests of both children against the closed
    form (fixed seed); the bound is reached but not crossed."""
    n, lo, hi = 40_000, 0.0, 1.0
    gap, mid = y2 - y1, y1 + y2
    beta_l, beta_u = 1.0 + 2.0 * (y1 - lo) / gap, 1.0 + 2.0 * (hi - y2) / gap
    rng = np.random.default_rng(21)
    c1, c2 = sbx_crossover(np.full(n, y1), np.full(n, y2), lo, hi, eta, rng, 1.0, 0.0)
    low = stats.kstest(c1, lambda t: 1.0 - _spread_cdf((mid - 2.0 * t) / gap, beta_l, eta))
    high = stats.kstest(c2, lambda t: _spread_cdf((2.0 * t - mid) / gap, beta_u, eta))
    assert low.pvalue > 0.01 and high.pvalue > 0.01, (low, high)
    # the child beside the bound, under the unbounded spread factor, is rejected
    free_low = stats.kstest(c1, lambda t: 1.0 - _spread_cdf((mid - 2.0 * t) / gap, np.inf, eta))
    free_high = stats.kstest(c2, lambda t: _spread_cdf((2.0 * t - mid) / gap, np.inf, eta))
    assert min(free_low.pvalue, free_high.pvalue) < 1e-6
    assert np.all(c1 <= c2) and c1.min() >= lo and c2.max() <= hi


def test_bounded_sbx_matches_pymoo():
    """Two-sample Kolmogorov-Smirnov tests against pymoo's ``cross_sbx`` (Deb's bounded
    SBX) on the same parents near the lower bound, every variable crossed, no exchange."""
    from pymoo.operators.crossover.sbx import cross_sbx

    n, eta = 20_000, 3.0
    x = np.zeros((2, n, 1))
    x[0], x[1] = 0.05, 0.25
    q = cross_sbx(
        x,
        np.array([0.0]),
        np.array([1.0]),
        np.full((n, 1), eta),
        np.full((n, 1), 1.0),
        np.zeros((n, 1)),
        random_state=np.random.default_rng(5),
    )
    rng = np.random.default_rng(6)
    c1, c2 = sbx_crossover(np.full(n, 0.05), np.full(n, 0.25), 0.0, 1.0, eta, rng, 1.0, 0.0)
    assert stats.ks_2samp(c1, q[0, :, 0]).pvalue > 0.01
    assert stats.ks_2samp(c2, q[1, :, 0]).pvalue > 0.01


def test_unbounded_sbx_is_clipped_with_the_mass_beyond_the_bound():
    """``bounded=False``: alpha = 2 for both children, so the lower child falls below the
    bound when ``beta_q > beta_L``: probability ``1 - (2 - beta_L^-(eta+1)) / 2 =
    beta_L^-(eta+1) / 2``; those children are clipped onto the bound (here ``beta_L = 2``,
    ``eta = 2``: 1/16). The bounded form (the default) puts no mass there."""
    n, eta = 100_000, 2.0
    y1, y2 = np.full(n, 0.1), np.full(n, 0.3)
    c1, _ = sbx_crossover(y1, y2, 0.0, 1.0, eta, np.random.default_rng(8), 1.0, 0.0, bounded=False)
    p = 2.0 ** -(eta + 1.0) / 2.0
    assert abs(np.mean(c1 == 0.0) - p) < 4.0 * math.sqrt(p * (1.0 - p) / n)
    c1, _ = sbx_crossover(y1, y2, 0.0, 1.0, eta, np.random.default_rng(8), 1.0, 0.0)
    assert np.mean(c1 == 0.0) < 1e-3
    # exchanged (prob_swap = 1), the lower child is the second one, clipped the same way
    _, c2 = sbx_crossover(y1, y2, 0.0, 1.0, eta, np.random.default_rng(8), 1.0, 1.0, bounded=False)
    assert c2.min() == 0.0 and abs(np.mean(c2 == 0.0) - p) < 4.0 * math.sqrt(p * (1.0 - p) / n)


def _binomial_band(k: int, n: int, p: float) -> bool:
    return abs(k / n - p) < 4.0 * math.sqrt(p * (1.0 - p) / n)


def test_sbx_variable_and_exchange_probabilities():
    """Each variable is crossed with ``prob_var`` (else copied exactly) and the two children
    exchanged with ``prob_swap``; without exchange each child stays on its parent's side
    (``c1 <= c2`` where ``y1 < y2``, ``c1 >= c2`` where ``y1 > y2``). Defaults 0.5 and 0.5."""
    n = 40_000
    rng = np.random.default_rng(9)
    y1 = rng.uniform(0.3, 0.7, n)
    y2 = np.where(np.arange(n) % 2 == 0, y1 + 0.1, y1 - 0.1)
    for prob_var in (0.3, 0.8):
        c1, c2 = sbx_crossover(y1, y2, 0.0, 1.0, 10.0, rng, prob_var, 0.0)
        crossed = c1 != y1
        assert _binomial_band(int(np.count_nonzero(crossed)), n, prob_var)
        np.testing.assert_array_equal(c2[~crossed], y2[~crossed])
        side = np.sign(c1 - c2)[crossed]
        np.testing.assert_array_equal(side, np.sign(y1 - y2)[crossed])
    c1, c2 = sbx_crossover(y1, y2, 0.0, 1.0, 10.0, rng, 1.0, 1.0)
    np.testing.assert_array_equal(np.sign(c1 - c2), np.sign(y2 - y1))  # always exchanged
    c1, c2 = sbx_crossover(y1, y2, 0.0, 1.0, 10.0, rng)  # the defaults
    crossed = c1 != y1
    assert _binomial_band(int(np.count_nonzero(crossed)), n, 0.5)
    exchanged = np.sign(c1 - c2)[crossed] == np.sign(y2 - y1)[crossed]
    assert _binomial_band(int(np.count_nonzero(exchanged)), int(crossed.sum()), 0.5)
    # equal parents are copied, whatever the probabilities
    d1, d2 = sbx_crossover(y1, y1, 0.0, 1.0, 10.0, rng, 1.0, 1.0)
    np.testing.assert_array_equal(d1, y1)
    np.testing.assert_array_equal(d2, y1)


def test_polynomial_mutation_of_a_gene_on_its_bound():
    """``y = lower``: ``delta_1 = 0``, so the ``u <= 0.5`` branch gives ``delta_q = 0`` (half
    the genes stay exactly on the bound) and the other half follows the upper side of the
    closed form with ``delta_2 = 1``: ``P(y' - y >= x w) = (1 - x)^(eta+1) / 2``. A fixed
    gene (``lower = upper``) is returned unchanged."""
    n, eta = 100_000, 20.0
    out = polynomial_mutation(np.full(n, 2.0), 2.0, 6.0, eta, np.random.default_rng(12))
    assert _binomial_band(int(np.count_nonzero(out == 2.0)), n, 0.5)
    for x in (0.01, 0.05, 0.1):
        p = (1.0 - x) ** (eta + 1.0) / 2.0
        assert _binomial_band(int(np.count_nonzero(out - 2.0 >= 4.0 * x)), n, p)
    top = polynomial_mutation(np.full(n, 6.0), 2.0, 6.0, eta, np.random.default_rng(13))
    assert _binomial_band(int(np.count_nonzero(top == 6.0)), n, 0.5)
    assert top.max() <= 6.0 and out.min() >= 2.0
    fixed = polynomial_mutation(
        np.array([3.0, 1.0]), [3.0, 0.0], [3.0, 2.0], eta, np.random.default_rng(1)
    )
    assert fixed[0] == 3.0 and 0.0 <= fixed[1] <= 2.0


def _one_haps_population(n: int, rng: np.random.Generator):
    counts = np.ones(n, dtype=np.int64)
    pos = np.zeros((n, 8, 3))
    pos[:, 0] = REGION.sample(rng, n)
    return counts, pos


def _mutated_gene_distribution(q: float, forced: bool) -> np.ndarray:
    """Exact distribution of the number of mutated position genes of a one-HAPS child.

    Its four genes (count, e, n, u) are each selected with probability ``q``; with ``forced``
    (per-pair mode) a child with none selected gets one, uniform over the four.
    """
    k = np.arange(4)
    positions = stats.binom.pmf(k, 3, q)
    if forced:
        none = (1.0 - q) ** 4
        positions = positions - none * (k == 0)  # the none case, moved below
        positions[0] += none * 0.25
        positions[1] += none * 0.75
    return positions


@pytest.mark.parametrize(
    ("mode", "gene_prob", "p_m", "q", "forced"),
    [
        ("per_pair", None, 0.01, 0.25, True),  # default 1 / (1 + 3 N) with N = 1
        ("per_pair", 0.5, 0.01, 0.5, True),
        ("per_gene", None, 0.2, 0.2, False),  # default p_m per gene
        ("per_gene", 0.6, 0.2, 0.6, False),
    ],
)
def test_mutation_selects_genes_with_the_documented_probabilities(mode, gene_prob, p_m, q, forced):
    """The number of position genes that change per eligible one-HAPS child, against its
    exact distribution (chi-square, fixed seed); ineligible children are left alone."""
    n = 8_000
    rng = np.random.default_rng(14)
    counts, pos = _one_haps_population(n, rng)
    settings = OptimizerSettings(
        mutation=mode, mutation_gene_prob=gene_prob, mutation_probability=p_m
    )
    eligible = np.ones(n, dtype=bool)
    eligible[: n // 10] = False
    k, x, mutated = mutate_population(
        counts, pos, eligible, settings, BOX, rng, lambda m: REGION.sample(rng, m)
    )
    np.testing.assert_array_equal(x[~eligible], pos[~eligible])
    assert not mutated[~eligible].any()
    changed = np.count_nonzero(x[eligible, 0] != pos[eligible, 0], axis=1)
    observed = np.bincount(changed, minlength=4)
    expected = _mutated_gene_distribution(q, forced) * eligible.sum()
    assert stats.chisquare(observed, expected).pvalue > 1e-3, (observed, expected)
    # the mutated flag marks the children whose genes were selected
    assert np.all(mutated[eligible][changed > 0])


def test_count_gene_mutation_follows_the_polynomial_mutation_and_rounding():
    """Every gene of one-HAPS children mutated: the real count gene ``1`` on ``[0.5, 8.5]``
    moves by bounded polynomial mutation and is rounded half up, so the new count is ``k``
    with probability ``F(k + 0.5) - F(k - 0.5)`` of the closed-form CDF; the grown children
    keep their first HAPS (mutated) and get ``k - 1`` fresh ones inside the region."""
    n, eta = 20_000, 5.0
    rng = np.random.default_rng(15)
    counts, pos = _one_haps_population(n, rng)
    settings = OptimizerSettings(mutation="per_gene", mutation_gene_prob=1.0, eta_mutation=eta)
    k, x, mutated = mutate_population(
        counts, pos, np.ones(n, bool), settings, BOX, rng, lambda m: REGION.sample(rng, m)
    )
    assert mutated.all()
    p = eta + 1.0
    d2 = 7.5 / 8.0  # (8.5 - 1) / 8; the count cannot go down from 1

    def upper_tail(step):  # P(y' - 1 >= step) for a step in count units
        s = min(step / 8.0, d2)
        return ((1.0 - s) ** p - (1.0 - d2) ** p) / (2.0 * (1.0 - (1.0 - d2) ** p))

    # count j: a step in [j - 1.5, j - 0.5); counts 1 to 5 and "6 or more" (beyond 6 the
    # expected numbers are below one)
    probs = [1.0 - upper_tail(0.5)]
    probs += [upper_tail(j - 1.5) - upper_tail(j - 0.5) for j in range(2, 6)]
    probs += [upper_tail(4.5)]
    observed = np.bincount(np.minimum(k, 6), minlength=7)[1:]
    assert stats.chisquare(observed, np.array(probs) * n).pvalue > 1e-3, (observed, probs)
    active = np.arange(8)[None, :] < k[:, None]
    assert np.all(x[~active] == 0.0)
    # each gene selected with probability 1/2 on its own: the count changes with probability
    # P(count gene selected) P(its step >= 0.5) = upper_tail(0.5) / 2, whatever the others do
    half = OptimizerSettings(mutation="per_gene", mutation_gene_prob=0.5, eta_mutation=eta)
    k, _, _ = mutate_population(
        counts, pos, np.ones(n, bool), half, BOX, rng, lambda m: REGION.sample(rng, m)
    )
    assert _binomial_band(int(np.count_nonzero(k != 1)), n, 0.5 * upper_tail(0.5))
    fresh = active.copy()
    fresh[:, 0] = False
    assert REGION.contains(x[fresh], tol_m=0.0).all()


def test_count_step_directions_and_bounds():
    """Only the +-1 step (no gene selected): interior counts go up and down with probability
    1/2 each, the bounds step inwards, a fixed count range never steps; a step down keeps the
    remaining HAPS in their order, a step up appends one fresh HAPS inside the region."""
    n = 6_000
    rng = np.random.default_rng(16)
    counts = np.repeat(np.array([1, 4, 8]), n // 3)
    pos = np.zeros((n, 8, 3))
    for c in (1, 4, 8):
        rows = np.flatnonzero(counts == c)
        pos[rows, :c] = REGION.sample(rng, len(rows) * c).reshape(len(rows), c, 3)
    settings = OptimizerSettings(mutation="per_gene", mutation_gene_prob=0.0, count_step_prob=1.0)
    k, x, mutated = mutate_population(
        counts, pos, np.ones(n, bool), settings, BOX, rng, lambda m: REGION.sample(rng, m)
    )
    assert mutated.all()
    assert np.all(k[counts == 1] == 2) and np.all(k[counts == 8] == 7)
    mid = counts == 4
    assert set(k[mid].tolist()) == {3, 5}
    assert _binomial_band(int(np.count_nonzero(k[mid] == 5)), int(mid.sum()), 0.5)
    for i in np.flatnonzero(k > counts):
        np.testing.assert_array_equal(x[i, : counts[i]], pos[i, : counts[i]])
        assert REGION.contains(x[i, counts[i] : k[i]], tol_m=0.0).all()
    removed = np.zeros(4)
    for i in np.flatnonzero(mid & (k < counts)):
        # the kept HAPS are the old ones minus one, in their old order
        match = [int(np.flatnonzero(np.all(pos[i, :4] == h, axis=1))[0]) for h in x[i, :3]]
        assert match == sorted(match) and len(set(match)) == 3
        removed[sorted(set(range(4)) - set(match))] += 1
        assert np.all(x[i, 3:] == 0.0)
    # the HAPS removed is uniform over the four
    assert stats.chisquare(removed).pvalue > 1e-3
    # a step probability: about that share steps
    settings = OptimizerSettings(mutation="per_gene", mutation_gene_prob=0.0, count_step_prob=0.3)
    k, _, mutated = mutate_population(
        counts, pos, np.ones(n, bool), settings, BOX, rng, lambda m: REGION.sample(rng, m)
    )
    assert _binomial_band(int(np.count_nonzero(mutated)), n, 0.3)
    np.testing.assert_array_equal(mutated, k != counts)
    # N_min = N_max: no step at all
    fixed = OptimizerSettings(
        mutation="per_gene", mutation_gene_prob=0.0, count_step_prob=1.0, count_min=4, count_max=4
    )
    c4 = np.full(50, 4)
    k, x, mutated = mutate_population(
        c4, pos[mid][:50], np.ones(50, bool), fixed, BOX, rng, lambda m: REGION.sample(rng, m)
    )
    assert not mutated.any() and np.all(k == 4)
    np.testing.assert_array_equal(x, pos[mid][:50])


def test_alignment_edge_cases_and_refusals():
    rng = np.random.default_rng(17)
    # the default method is the Hungarian matching (index-wise pairing differs here)
    a = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    b = np.array([[1.0, 0, 0], [0.1, 0, 0]])
    np.testing.assert_array_equal(align_positions(a, b), [1, 0])
    # one unmatched HAPS needs no shuffle, so no generator
    b3 = np.array([[1.0, 0, 0], [5.0, 5, 5], [0.1, 0, 0]])
    np.testing.assert_array_equal(align_positions(a, b3), [2, 0, 1])
    with pytest.raises(ValueError, match="^rng is required to shuffle the unmatched HAPS$"):
        align_positions(a[:1], b3)
    with pytest.raises(ValueError, match="^a must not have more HAPS than b$"):
        align_positions(b3, a)
    with pytest.raises(ValueError, match="^unknown alignment 'greedy'$"):
        align_positions(a, b, "greedy", rng)
    # nothing to match: Hungarian shuffles all of b (a uniform permutation), index keeps it
    empty = np.zeros((0, 3))
    orders = [tuple(align_positions(empty, b3, "hungarian", rng).tolist()) for _ in range(600)]
    assert all(sorted(o) == [0, 1, 2] for o in orders)
    freq = np.array([orders.count(p) for p in sorted(set(orders))])
    assert len(freq) == 6 and stats.chisquare(freq).pvalue > 1e-3
    np.testing.assert_array_equal(align_positions(empty, b3, "index", rng), [0, 1, 2])
    np.testing.assert_array_equal(align_positions(empty, b3), [0, 1, 2])  # no generator


def test_polynomial_mutation_of_a_gene_just_above_its_lower_bound():
    """``delta_1 = 0.02``: the ``u <= 0.5`` branch moves the gene down by at least ``x w``
    with probability ``((1 - x)^(eta+1) - (1 - delta_1)^(eta+1)) / (2 (1 - (1 - delta_1)^(eta+1)))``
    for ``x <= delta_1`` (inverting ``delta_q`` of Deb's bounded form), and never below the
    bound; near the bound the exponent of ``(1 - delta_1)`` matters (at the centre it is
    ``0.5^21``)."""
    n, eta, lo, hi, d1 = 200_000, 20.0, 2.0, 6.0, 0.02
    y = lo + d1 * (hi - lo)
    out = polynomial_mutation(np.full(n, y), lo, hi, eta, np.random.default_rng(21))
    a = (1.0 - d1) ** (eta + 1.0)
    for x in (0.005, 0.01, 0.015):
        p = ((1.0 - x) ** (eta + 1.0) - a) / (2.0 * (1.0 - a))
        assert _binomial_band(int(np.count_nonzero(y - out >= x * (hi - lo))), n, p)
    assert out.min() >= lo and out.max() <= hi
