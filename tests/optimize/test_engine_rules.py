"""The engine's switches and bookkeeping on small runs (paper Alg. 1; docs/search.md Sec. 4-6).

Initial counts (uniform and stratified, away from N_min = 1); the crossover probability and
the crossover-type switches with their pair semantics, against the shares they imply; an odd
population; duplicate retries that give up; the fresh positions drawn in batches; a callback
that stops at initialisation; each refusal's sentence.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats

from hapsplan.optimize import ASDNSGA2, OptimizerSettings, OptimizerState
from hapsplan.optimize.engine import _FreshPositions
from hapsplan.region import HapsRegion

REGION = HapsRegion(np.array([40.7069, -74.0113, 0.0]))


def _objective(haps, active):
    """Decreases with the count; a small term in the positions breaks ties."""
    n = active.sum(axis=1)
    return 40.0 / np.sqrt(n) + np.abs(haps[..., :2]).sum(axis=(1, 2)) / (1e5 * n)


def _band(k: int, n: int, p: float) -> bool:
    return abs(k / n - p) < 4.0 * math.sqrt(p * (1.0 - p) / n)


@pytest.mark.parametrize("mode", ["uniform", "stratified"])
def test_initial_counts_cover_the_count_range(mode):
    """Stratified: each of the counts 2..6 exactly 40 times in 200; uniform: i.i.d. over
    2..6 inclusive (chi-square), both bounds present."""
    s = OptimizerSettings(population=200, count_min=2, count_max=6, init_counts=mode)
    state = ASDNSGA2(_objective, REGION, s, seed=3).initialize()
    freq = np.bincount(state.counts, minlength=8)
    assert freq[:2].sum() == 0 and freq[7:].sum() == 0
    if mode == "stratified":
        np.testing.assert_array_equal(freq[2:7], [40] * 5)
    else:
        assert np.all(freq[2:7] > 0) and stats.chisquare(freq[2:7]).pvalue > 1e-3
    active = np.arange(6)[None, :] < state.counts[:, None]
    assert REGION.contains(state.positions[active], tol_m=0.0).all()


@pytest.mark.parametrize(("p_c", "share"), [(0.0, 0.0), (1.0, 1.0), (0.5, 0.5)])
def test_crossover_probability_is_the_share_of_crossed_pairs(p_c, share):
    s = OptimizerSettings(population=40, generations=8, crossover_probability=p_c)
    hist = ASDNSGA2(_objective, REGION, s, seed=4).run().history[1:]
    crossed = sum(r.crossover_children for r in hist) // 2
    pairs = 20 * len(hist)
    if share in (0.0, 1.0):
        assert crossed == share * pairs
    else:
        assert _band(crossed, pairs, share)


@pytest.mark.parametrize(
    ("semantics", "share"), [("per_parent", 0.5), ("both", 0.25), ("either", 0.75)]
)
def test_random_crossover_types_combine_by_the_pair_semantics(semantics, share):
    """A fair coin per parent: each child SBX with probability 1/2 (its own parent's coin),
    both children with 1/4 (both coins), or with 3/4 (either coin); with "both" and "either"
    the two children of a pair share the operator, so SBX children come in pairs (with
    "per_parent" a generation of 20 pairs has an even number of them with probability 1/2)."""
    s = OptimizerSettings(
        population=40,
        generations=10,
        crossover="random",
        pair_semantics=semantics,
        crossover_probability=1.0,
    )
    hist = ASDNSGA2(_objective, REGION, s, seed=5).run().history[1:]
    sbx = sum(r.sbx_children for r in hist)
    children = sum(r.crossover_children for r in hist)
    assert children == 40 * len(hist)
    if semantics == "per_parent":
        assert _band(sbx, children, share)
        # the two children of a pair draw their own coins: some pairs have one SBX child
        assert any(r.sbx_children % 2 for r in hist)
    else:
        assert all(r.sbx_children % 2 == 0 for r in hist)
        assert _band(sbx // 2, children // 2, share)
    assert all(r.sbx_fraction == r.sbx_children / r.crossover_children for r in hist)


def test_an_odd_population_makes_as_many_children_as_members():
    s = OptimizerSettings(population=7, generations=4, crossover_probability=1.0)
    calls = []

    def objective(haps, active):
        calls.append(len(active))
        return _objective(haps, active)

    res = ASDNSGA2(objective, REGION, s, seed=6).run()
    assert calls == [7] * 5 and res.evaluations == 35
    assert res.state.counts.shape == (7,) and res.state.positions.shape == (7, 8, 3)
    assert all(r.crossover_children == 8 for r in res.history[1:])  # four pairs crossed
    # no duplicate elimination: nothing replaced or kept
    assert all(r.duplicates_replaced == r.duplicates_kept == 0 for r in res.history)


def test_duplicates_kept_when_there_are_no_retries():
    """Identical parents (the count range is one count, every HAPS on the same point) and no
    crossover or mutation: every child is a clone; with zero retries all are kept, with
    retries they are re-mated (and remain clones) until the retries run out."""

    def clones_objective(haps, active):
        return np.full(len(active), 30.0)

    s = OptimizerSettings(
        population=6,
        generations=1,
        count_min=2,
        count_max=2,
        crossover_probability=0.0,
        mutation_probability=0.0,
        eliminate_duplicates=True,
        duplicate_retries=0,
    )
    opt = ASDNSGA2(clones_objective, REGION, s, seed=7)
    state = opt.initialize()
    state.positions[:] = state.positions[0, 0]
    record = opt.step(state).history[-1]
    assert (record.duplicates_replaced, record.duplicates_kept) == (0, 6)
    s2 = OptimizerSettings(**{**s.to_dict(), "duplicate_retries": 3})
    opt2 = ASDNSGA2(clones_objective, REGION, s2, seed=7)
    state2 = opt2.initialize()
    state2.positions[:] = state2.positions[0, 0]
    record = opt2.step(state2).history[-1]
    assert (record.duplicates_replaced, record.duplicates_kept) == (18, 6)


def test_fresh_positions_come_in_batches_and_are_never_reused():
    rng = np.random.default_rng(8)
    fresh = _FreshPositions(REGION, rng, batch=8)
    parts = [fresh(3), fresh(20), fresh(0), fresh(5)]
    assert [len(p) for p in parts] == [3, 20, 0, 5]
    pts = np.concatenate(parts)
    assert REGION.contains(pts, tol_m=0.0).all()
    assert len(np.unique(pts, axis=0)) == len(pts)


def test_a_callback_can_stop_at_initialisation():
    s = OptimizerSettings(population=6, generations=5)
    seen = []
    res = ASDNSGA2(_objective, REGION, s, seed=9).run(callback=lambda st: seen.append(st) or True)
    assert len(seen) == 1 and res.state.generation == 0 and len(res.history) == 1
    # a finished state runs no further generation
    done = ASDNSGA2(_objective, REGION, OptimizerSettings(population=6, generations=0), seed=9)
    assert done.run().state.generation == 0


def test_engine_refusals():
    s = OptimizerSettings(population=6, generations=2)
    bad = ASDNSGA2(lambda haps, active: np.zeros(3), REGION, s, seed=0)
    with pytest.raises(ValueError, match=r"^objective returned shape \(3,\), expected \(6,\)$"):
        bad.initialize()
    opt = ASDNSGA2(_objective, REGION, s, seed=0)
    state = opt.initialize()
    other = ASDNSGA2(_objective, REGION, OptimizerSettings(population=6, generations=9), seed=0)
    assert other.step(state).generation == 1  # only the budget differs: accepted
    short = ASDNSGA2(_objective, REGION, OptimizerSettings(population=8, generations=2), seed=0)
    with pytest.raises(ValueError, match="^state was produced with different optimizer settings$"):
        short.step(state)
    wrong = opt.initialize()
    wrong.positions = wrong.positions[:, :4]
    with pytest.raises(ValueError, match="^state population does not match the settings' shapes$"):
        opt.step(wrong)
    wrong = opt.initialize()
    wrong.f1 = wrong.f1[:5]
    with pytest.raises(ValueError, match="^state f1 does not match the population size$"):
        opt.step(wrong)


def test_heuristic_thresholds_gate_sbx_on_their_own_distances():
    """SBX iff rank 1 and ``d_dec > d_dec_threshold`` and ``d_obj > d_obj_threshold``; the
    crowding distances are non-negative, so a threshold of -1 lets every parent through on
    that distance and a threshold of 10 none."""
    fractions = {}
    for th_dec, th_obj in ((-1.0, -1.0), (10.0, -1.0), (-1.0, 10.0)):
        s = OptimizerSettings(
            population=30,
            generations=6,
            crossover_probability=1.0,
            d_dec_threshold=th_dec,
            d_obj_threshold=th_obj,
        )
        hist = ASDNSGA2(_objective, REGION, s, seed=10).run().history[1:]
        fractions[th_dec, th_obj] = sum(r.sbx_children for r in hist)
    assert fractions[-1.0, -1.0] > 0
    assert fractions[10.0, -1.0] == 0 and fractions[-1.0, 10.0] == 0


def test_result_lowest_f1_per_count_is_the_minimum_of_each_count():
    """The result's and the last record's lowest f1 per count and the record's histogram,
    against a plain loop over the final population; evaluations add N_pop per generation."""
    s = OptimizerSettings(population=24, generations=2)
    res = ASDNSGA2(_objective, REGION, s, seed=11).run()
    counts, f1 = res.state.counts, res.state.f1
    expected, number = {}, {}
    for c, f in zip(counts.tolist(), f1.tolist(), strict=True):
        expected[c] = min(expected.get(c, np.inf), f)
        number[c] = number.get(c, 0) + 1
    assert res.lowest_f1_by_count == dict(sorted(expected.items()))
    assert res.history[-1].lowest_f1_by_count == dict(sorted(expected.items()))
    assert res.history[-1].count_histogram == dict(sorted(number.items()))
    assert [r.evaluations for r in res.history] == [24, 48, 72]


def test_the_initial_record_has_no_offspring_counters():
    """Generation 0 made no children: every counter is zero, no rescue, SBX share NaN."""
    state = ASDNSGA2(_objective, REGION, OptimizerSettings(population=12), seed=16).initialize()
    r = state.history[0]
    assert (r.crossover_children, r.sbx_children, r.mutated_children) == (0, 0, 0)
    assert (r.projected_positions, r.duplicates_replaced, r.duplicates_kept) == (0, 0, 0)
    assert r.elite_rescued is False and math.isnan(r.sbx_fraction)
    number = np.bincount(state.counts)
    assert r.count_histogram == {c: int(number[c]) for c in np.flatnonzero(number)}


def test_engine_defaults_are_the_paper_preset_and_seed_zero():
    opt = ASDNSGA2(_objective, REGION)
    assert opt.settings == OptimizerSettings.preset("paper") and opt.seed == 0
    # the same initial population as seed 0 (JSON text: the records hold NaN)
    ours = json.dumps(opt.initialize().to_dict())
    assert ours == json.dumps(ASDNSGA2(_objective, REGION, seed=0).initialize().to_dict())


def test_projection_counts_the_haps_it_moves():
    """Two individuals, three active HAPS: one inside the region, two beyond its upper
    altitude; the projection moves those two (not the one row that holds them)."""
    s = OptimizerSettings(population=2, count_max=2)
    opt = ASDNSGA2(_objective, REGION, s, seed=12)
    inside = REGION.sample(np.random.default_rng(0), 2)
    pos = np.zeros((2, 2, 3))
    pos[0, 0] = inside[0]
    pos[0, 1] = inside[1] + [0.0, 0.0, 50_000.0]
    pos[1, 0] = inside[1] + [0.0, 0.0, 60_000.0]
    pos[1, 1] = [1.0, 2.0, 3.0]  # an unused slot: not projected, set to zero
    out, moved = opt._project(np.array([2, 1]), pos)
    assert moved == 2
    np.testing.assert_array_equal(out[0, 0], inside[0])
    assert REGION.contains(out[[0, 1], [1, 0]], tol_m=1e-6).all()
    np.testing.assert_array_equal(out[1, 1], [0.0, 0.0, 0.0])


@pytest.mark.parametrize("mode", ["sbx", "blx"])
def test_the_crossover_type_switch_picks_the_operator(mode):
    """Every pair crossed, no mutation, two HAPS each: SBX crosses each gene with probability
    1/2 and copies the others, so about half of the offspring's coordinates are parents'
    coordinates exactly; BLX-alpha draws every gene afresh, so only the children of a pair
    whose two parents are the same individual (a few of 20 pairs) copy them."""
    s = OptimizerSettings(
        population=40,
        count_min=2,
        count_max=2,
        crossover=mode,
        crossover_probability=1.0,
        mutation_probability=0.0,
    )
    batches = []

    def objective(haps, active):
        batches.append(haps.copy())
        return _objective(haps, active)

    opt = ASDNSGA2(objective, REGION, s, seed=13)
    opt.step(opt.initialize())
    parents, children = batches[0][:, :2], batches[1][:, :2]
    copied = np.mean([np.isin(children[..., k], parents[..., k]) for k in range(3)])
    if mode == "sbx":
        assert 0.35 < copied < 0.75
    else:
        assert copied < 0.25


def _step_from_clones(seed: int, *, one_front: bool = False, **changes):
    """One step from six clones (two HAPS each, on one point above the region) with
    duplicates eliminated and one retry, ``changes`` to the settings: the step's record."""
    s = OptimizerSettings(
        population=6,
        count_min=2,
        count_max=2,
        eliminate_duplicates=True,
        duplicate_retries=1,
        **changes,
    )
    opt = ASDNSGA2(_objective, REGION, s, seed=seed)
    state = opt.initialize()
    state.positions[:] = state.positions[0, 0] + [0.0, 0.0, 50_000.0]
    if one_front:
        state.f1[:] = state.f1[0]  # clones: one front
    return opt.step(state).history[-1]


#: No crossover, every gene of every child mutated.
_MUTATE_EVERY_GENE = {
    "crossover_probability": 0.0,
    "mutation": "per_gene",
    "mutation_gene_prob": 1.0,
}


def test_records_add_up_over_duplicate_re_matings():
    """Clones on one point above the region, every pair crossed by SBX (the heuristic with
    thresholds of -1 assigns it to every parent of the single front; equal parents: the
    children are copies), no mutation: the first 6 children are projected onto one feasible
    point (12 HAPS moved); 5 of them duplicate the first and are re-mated once (3 more pairs
    by SBX, 12 more HAPS moved), after which the retry budget of 1 is spent and 5 are kept."""
    r = _step_from_clones(
        14,
        one_front=True,
        d_dec_threshold=-1.0,
        d_obj_threshold=-1.0,
        crossover_probability=1.0,
        mutation_probability=0.0,
    )
    assert (r.duplicates_replaced, r.duplicates_kept) == (5, 5)
    assert (r.crossover_children, r.sbx_children, r.projected_positions) == (12, 12, 24)


def test_mutated_children_add_up_over_duplicate_re_matings():
    """As above but with no crossover (the children are unprojected copies) and every gene
    mutated by a vanishing step (eta_m = 1e12: about 1e-12 of the box), which changes every
    child but keeps the clones within the duplicate tolerance: 6 children mutated and their
    12 HAPS projected, 5 re-mated (3 more pairs: 6 more mutated, 12 more HAPS), 5 kept."""
    r = _step_from_clones(15, eta_mutation=1e12, **_MUTATE_EVERY_GENE)
    assert (r.duplicates_replaced, r.duplicates_kept, r.mutated_children) == (5, 5, 12)
    assert (r.crossover_children, r.projected_positions) == (0, 24)


@pytest.mark.parametrize(("tol", "expected"), [(1e-3, (5, 5, 12)), (None, (0, 0, 6))])
def test_the_duplicate_tolerance_is_the_settings(tol, expected):
    """As above with a small mutation step (eta_m = 1e6: about 1e-6 of the box, metres on
    the ground): the children are duplicates within a tolerance of 1e-3 (box-normalised) but
    not within the default 1e-9."""
    extra = {} if tol is None else {"duplicate_tol": tol}
    r = _step_from_clones(15, eta_mutation=1e6, **_MUTATE_EVERY_GENE, **extra)
    assert (r.duplicates_replaced, r.duplicates_kept, r.mutated_children) == expected


def test_records_number_the_generations_and_report_elite_rescues():
    """Every record carries its generation. Small paper-preset runs fill front 1 with clones,
    so the elite guard has to step in now and then (generation 17 of this seed); with the
    guard off no record reports a rescue."""
    s = OptimizerSettings.preset("paper", population=10, generations=30)
    res = ASDNSGA2(_objective, REGION, s, seed=0).run()
    assert [r.generation for r in res.history] == list(range(31))
    assert any(r.elite_rescued for r in res.history)
    assert res.settings == s
    off = OptimizerSettings.preset("paper", population=10, generations=30, keep_elite=False)
    assert not any(r.elite_rescued for r in ASDNSGA2(_objective, REGION, off, seed=0).run().history)


def test_tied_members_are_selected_equally_often():
    """Members 0-2 tie at (f1, N) = (1, 3) and sit symmetrically (their HAPS on the corners of
    a small triangle, box-normalised), member 3 is (3, 1): one front. The tied members'
    objective crowding depends on their random order (one gets 1, one 0.5, one 0, so SCD 1,
    0.05 or 0), so over many generations each is chosen as a parent equally often; an order
    fixed by index would favour member 0. No crossover or mutation: the offspring are
    copies of the parents the tournaments chose."""
    s = OptimizerSettings(
        population=4, count_max=3, crossover_probability=0.0, mutation_probability=0.0
    )
    box = np.array(REGION.box_enu_m)
    angles = 2.0 * np.pi * np.arange(3) / 3.0
    z = np.zeros((4, 3, 3))
    z[:3] = np.stack([0.5 + 0.01 * np.cos(angles), 0.5 + 0.01 * np.sin(angles), [0.2] * 3], 1)[
        :, None, :
    ]
    z[3, 0] = [0.5, 0.5, 0.9]
    pos = box[0] + z * (box[1] - box[0])
    pos[3, 1:] = 0.0
    counts = np.array([3, 3, 3, 1])
    chosen = []

    def objective(haps, active):
        chosen.extend(int(np.argmin(np.abs(pos[:, 0] - h[0]).sum(axis=1))) for h in haps)
        return np.where(active.sum(axis=1) == 3, 1.0, 3.0)

    opt = ASDNSGA2(objective, REGION, s, seed=0)
    for seed in range(150):
        state = OptimizerState(
            generation=0,
            counts=counts,
            positions=pos,
            f1=np.array([1.0, 1.0, 1.0, 3.0]),
            rng_state=np.random.default_rng(seed).bit_generator.state,
            evaluations=4,
            history=[],
            seed=seed,
            settings=s.to_dict(),
        )
        before = len(chosen)
        opt.step(state)
        assert len(chosen) == before + 4
    chosen = np.array(chosen)
    # member 3 (the largest SCD) wins every tournament it enters; the tied ones share the rest
    tied = np.bincount(chosen[chosen < 3], minlength=3)
    assert stats.chisquare(tied).pvalue > 1e-3, tied


def test_remembered_fronts_are_used_only_for_the_same_f1_and_counts():
    """The fronts the last selection found are reused only for exactly that population:
    with the same ``f1`` and other counts (or the same counts and other ``f1``) the
    fronts are sorted anew."""
    from hapsplan.optimize import fast_non_dominated_sort

    opt = ASDNSGA2(_objective, REGION, OptimizerSettings(population=4, count_max=4), seed=1)
    f1 = np.array([10.0, 20.0, 30.0, 40.0])
    counts = np.array([4, 3, 2, 1], dtype=np.int64)
    known = fast_non_dominated_sort(np.column_stack([f1, counts.astype(float)]))
    assert known.tolist() == [1, 1, 1, 1]
    opt._known_ranks = (f1.copy(), counts.copy(), known)
    np.testing.assert_array_equal(opt._ranks(f1, counts), known)
    other_counts = np.array([1, 2, 3, 4], dtype=np.int64)  # now the first dominates all
    np.testing.assert_array_equal(opt._ranks(f1, other_counts), [1, 2, 3, 4])
    other_f1 = np.array([40.0, 30.0, 20.0, 10.0])
    np.testing.assert_array_equal(opt._ranks(other_f1, counts), [4, 3, 2, 1])
