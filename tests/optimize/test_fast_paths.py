"""The optimiser's fast paths give bit-identical results to the plain formulas they replace.

Each optimisation of a hot path keeps a given seed's run bit-identical; these tests pin that
down against the plain numpy expression (the pre-optimisation code), on adversarial inputs:
clones, ties, infinities and NaN, large fronts.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from hapsplan.optimize import annd_matrix


def _annd_reference(z, c, aggregation="mean"):
    """The original all-slot-pairs formula of :func:`annd_matrix`."""
    n_max = z.shape[1]
    active = np.arange(n_max)[None, :] < c[:, None]
    dist = np.linalg.norm(z[:, None, :, None, :] - z[None, :, None, :, :], axis=-1)
    dist = np.where(active[None, :, None, :], dist, np.inf)
    nearest = dist.min(axis=3)
    nearest = np.where(active[:, None, :], nearest, 0.0)
    total = nearest.sum(axis=2)
    directed = total / c[:, None] if aggregation == "mean" else total
    ci, cj = c[:, None], c[None, :]
    d = np.where(ci < cj, directed, np.where(ci > cj, directed.T, 0.5 * (directed + directed.T)))
    np.fill_diagonal(d, 0.0)
    return d


@pytest.mark.parametrize("aggregation", ["mean", "sum"])
def test_annd_matrix_bit_identical_to_all_pairs_formula(aggregation):
    rng = np.random.default_rng(7)
    for trial in range(400):
        m, n_max = int(rng.integers(1, 30)), int(rng.integers(1, 10))
        if trial % 40 == 0:  # a large front (repeated points are collapsed first)
            m, n_max = int(rng.integers(70, 120)), 8
        c = rng.integers(1, n_max + 1, m)
        z = rng.random((m, n_max, 3)) * 10.0 ** rng.integers(-3, 4)
        if trial % 3 == 0:  # a front full of clones
            pick = rng.integers(0, m, m)
            z, c = z[pick], c[pick]
        if trial % 5 == 0:  # HAPS shared between different individuals
            z = np.round(z, 1)
        active = np.arange(n_max)[None, :] < c[:, None]
        if trial % 2:
            z = np.where(active[..., None], z, 0.0)
        ref = _annd_reference(z, c, aggregation)
        got = annd_matrix(z, c, aggregation)
        assert got.tobytes() == ref.tobytes()


@pytest.mark.parametrize("aggregation", ["mean", "sum"])
def test_annd_matrix_of_many_shared_haps_collapses_them_with_the_same_floats(aggregation):
    """More than 512 active HAPS, of distinct individuals that share HAPS from a small pool
    (a converged front): the repeated points are collapsed before the distances, and the
    matrix is the all-slot-pairs formula's, bit for bit."""
    from hapsplan.optimize import selection

    rng = np.random.default_rng(17)
    m, n_max = 90, 8
    pool = rng.random((40, 3))
    z = pool[rng.integers(0, len(pool), (m, n_max))]
    c = rng.integers(6, n_max + 1, m)
    assert (np.arange(n_max)[None, :] < c[:, None]).sum() > selection._ANND_UNIQUE_MIN
    assert len(np.unique(z.reshape(m, -1), axis=0)) == m  # no clones: every row computed
    ref = _annd_reference(z, c, aggregation)
    assert annd_matrix(z, c, aggregation).tobytes() == ref.tobytes()


def _nds_reference(f):
    f = np.where(np.isnan(f), np.inf, f)
    le = np.all(f[:, None, :] <= f[None, :, :], axis=2)
    lt = np.any(f[:, None, :] < f[None, :, :], axis=2)
    dominates = le & lt
    n_dominators = dominates.sum(axis=0)
    ranks = np.zeros(len(f), dtype=np.int64)
    current = np.flatnonzero(n_dominators == 0)
    rank = 1
    while current.size:
        ranks[current] = rank
        n_dominators = n_dominators - dominates[current].sum(axis=0)
        n_dominators[ranks > 0] = -1
        current = np.flatnonzero(n_dominators == 0)
        rank += 1
    return ranks


def test_fast_non_dominated_sort_matches_reduction_formula():
    from hapsplan.optimize import fast_non_dominated_sort

    rng = np.random.default_rng(1)
    for _ in range(200):
        n, m = int(rng.integers(1, 120)), int(rng.integers(1, 4))
        f = np.round(rng.random((n, m)) * 5.0, int(rng.integers(0, 3)))  # many ties
        f[rng.random((n, m)) < 0.05] = np.inf
        f[rng.random((n, m)) < 0.05] = np.nan
        np.testing.assert_array_equal(fast_non_dominated_sort(f), _nds_reference(f))


@pytest.mark.parametrize("preset", ["paper", "robust"])
def test_projecting_only_changed_children_gives_the_same_run(preset):
    from hapsplan.optimize import ASDNSGA2, OptimizerSettings
    from hapsplan.region import HapsRegion

    class ProjectAll(ASDNSGA2):
        def _project(self, counts, pos, rows=None):
            return super()._project(counts, pos, None)

    def objective(haps, active):
        n = active.sum(axis=1)
        return 60.0 / (1.0 + n) + np.abs(haps[..., :2]).sum(axis=(1, 2)) / (1e5 * n)

    region = HapsRegion(np.array([40.7069, -74.0113, 0.0]))
    settings = OptimizerSettings.preset(preset, population=20, generations=6)
    states = []
    for cls in (ASDNSGA2, ProjectAll):
        opt = cls(objective, region, settings, seed=3)
        states.append(json.dumps(opt.run().state.to_dict()))  # NaN-safe comparison
    assert states[0] == states[1]


def test_generation_record_to_dict_matches_asdict():
    import dataclasses

    from hapsplan.optimize import GenerationRecord

    rec = GenerationRecord(
        generation=3,
        best_count=2,
        best_f1=17.5,
        best_feasible=True,
        lowest_f1_by_count={1: 30.0, 2: 17.5},
        sbx_fraction=float("nan"),
        evaluations=200,
        crossover_children=44,
        sbx_children=3,
        mutated_children=1,
        projected_positions=12,
        elite_rescued=False,
        count_histogram={1: 20, 2: 30},
    )
    ref = dataclasses.asdict(rec)
    ref["lowest_f1_by_count"] = {"1": 30.0, "2": 17.5}
    ref["count_histogram"] = {"1": 20, "2": 30}
    assert json.dumps(rec.to_dict()) == json.dumps(ref)
    assert GenerationRecord.from_dict(rec.to_dict()).to_dict().keys() == ref.keys()


def _crossover_pairs_reference(ca, xa, cb, xb, sa, sb, settings, box, rng, fresh):
    """The pair-by-pair loop of :func:`crossover_pairs` before its batched alignment."""
    from hapsplan.optimize.operators import (
        _gene_bounds,
        align_positions,
        assemble_child,
        blx_alpha_crossover,
        normalise_to_box,
        round_count,
        sbx_crossover,
    )

    k_pairs, n_max = xa.shape[0], xa.shape[1]
    swap = ca > cb
    c_s, c_l = np.where(swap, cb, ca), np.where(swap, ca, cb)
    x_s = np.where(swap[:, None, None], xb, xa)
    x_l = np.where(swap[:, None, None], xa, xb)
    op_s, op_l = np.where(swap, sb, sa), np.where(swap, sa, sb)
    x_l_al = np.zeros_like(x_l)
    z_s, z_l = normalise_to_box(x_s, box), normalise_to_box(x_l, box)
    for k in range(k_pairs):
        order = align_positions(z_s[k, : c_s[k]], z_l[k, : c_l[k]], settings.alignment, rng)
        x_l_al[k, : c_l[k]] = x_l[k, order]
    centre = 0.5 * (box[0] + box[1])
    slots = np.arange(n_max)[None, :]
    x_s = np.where((slots < c_s[:, None])[..., None], x_s, centre)
    x_l_al = np.where((slots < c_l[:, None])[..., None], x_l_al, centre)
    g_s = np.concatenate([c_s[:, None].astype(float), x_s.reshape(k_pairs, -1)], axis=1)
    g_l = np.concatenate([c_l[:, None].astype(float), x_l_al.reshape(k_pairs, -1)], axis=1)
    lower, upper = _gene_bounds(settings, box, n_max)
    child_s, child_l = np.empty_like(g_s), np.empty_like(g_l)
    use_sbx = op_s | op_l
    if np.any(use_sbx):
        s1, s2 = sbx_crossover(
            g_s[use_sbx],
            g_l[use_sbx],
            lower,
            upper,
            settings.eta_crossover,
            rng,
            settings.sbx_prob_var,
            settings.sbx_prob_swap,
            settings.sbx_bounded,
        )
        sbx_s, sbx_l = np.zeros_like(g_s), np.zeros_like(g_l)
        sbx_s[use_sbx], sbx_l[use_sbx] = s1, s2
        child_s[op_s], child_l[op_l] = sbx_s[op_s], sbx_l[op_l]
    use_blx = ~op_s | ~op_l
    if np.any(use_blx):
        b1, b2 = blx_alpha_crossover(
            g_s[use_blx], g_l[use_blx], lower, upper, settings.blx_alpha, rng
        )
        blx_s, blx_l = np.zeros_like(g_s), np.zeros_like(g_l)
        blx_s[use_blx], blx_l[use_blx] = b1, b2
        child_s[~op_s], child_l[~op_l] = blx_s[~op_s], blx_l[~op_l]
    n_s = round_count(child_s[:, 0], settings.count_min, settings.count_max)
    n_l = round_count(child_l[:, 0], settings.count_min, settings.count_max)
    p_s = child_s[:, 1:].reshape(k_pairs, n_max, 3)
    p_l = child_l[:, 1:].reshape(k_pairs, n_max, 3)
    out_s, out_l = np.zeros_like(xa), np.zeros_like(xa)
    for k in range(k_pairs):
        unmatched = x_l_al[k, c_s[k] : c_l[k]]
        out_s[k, : n_s[k]] = assemble_child(p_s[k, : c_s[k]], unmatched, n_s[k], rng, fresh)
        out_l[k, : n_l[k]] = assemble_child(p_l[k, : c_s[k]], unmatched, n_l[k], rng, fresh)
    return (
        np.where(swap, n_l, n_s),
        np.where(swap[:, None, None], out_l, out_s),
        np.where(swap, n_s, n_l),
        np.where(swap[:, None, None], out_s, out_l),
    )


def test_crossover_pairs_bit_identical_to_pair_by_pair_loop():
    from hapsplan.optimize import OptimizerSettings
    from hapsplan.optimize.engine import _FreshPositions
    from hapsplan.optimize.operators import crossover_pairs
    from hapsplan.region import HapsRegion

    region = HapsRegion(np.array([40.7069, -74.0113, 0.0]))
    box = np.array(region.box_enu_m)
    settings = OptimizerSettings.preset("paper", population=50, generations=10)
    assert settings.alignment == "hungarian" and settings.normalize_distances
    gen = np.random.default_rng(11)
    for trial in range(150):
        k, n_max = int(gen.integers(1, 30)), settings.count_max
        ca, cb = gen.integers(1, n_max + 1, k), gen.integers(1, n_max + 1, k)
        if trial % 5 == 0:  # equal counts: no unmatched HAPS
            cb = ca.copy()
        xa = box[0] + gen.random((k, n_max, 3)) * (box[1] - box[0])
        xb = box[0] + gen.random((k, n_max, 3)) * (box[1] - box[0])
        if trial % 7 == 0:  # shared HAPS: tied costs in the assignment
            xb[:, :3] = xa[:, :3]
        if trial % 3 == 1:  # one-HAPS parents, with equally near HAPS in the other parent
            ca[gen.random(k) < 0.7] = 1
            xb[:, 1], xa[:, 2] = xb[:, 0], xa[:, 1]
        sa, sb = gen.random(k) < 0.5, gen.random(k) < 0.5
        outs = []
        for fn in (crossover_pairs, _crossover_pairs_reference):
            rng = np.random.default_rng(trial)
            got = fn(ca, xa, cb, xb, sa, sb, settings, box, rng, _FreshPositions(region, rng))
            outs.append((got, rng.random()))
        for new, ref in zip(outs[0][0], outs[1][0], strict=True):
            assert new.dtype == ref.dtype and new.tobytes() == ref.tobytes()
        assert outs[0][1] == outs[1][1]  # the same random draws, in the same order


def test_record_counts_match_the_per_count_formulas():
    from hapsplan.optimize.engine import _by_count

    gen = np.random.default_rng(2)
    for trial in range(200):
        n = int(gen.integers(1, 60))
        counts = gen.integers(1, 9, n)
        f1 = np.round(gen.random(n) * 30.0, int(gen.integers(0, 3)))
        f1[gen.random(n) < 0.1] = np.inf
        if trial % 4 == 0:
            f1[gen.random(n) < 0.1] = np.nan
        lowest, hist = _by_count(f1, counts)
        ref_lowest = {int(k): float(np.min(f1[counts == k])) for k in np.unique(counts)}
        ref_hist = {int(k): int(np.count_nonzero(counts == k)) for k in np.unique(counts)}
        assert json.dumps(lowest) == json.dumps(ref_lowest)  # NaN-safe, order-sensitive
        assert json.dumps(hist) == json.dumps(ref_hist)


def test_survivors_front_indices_are_their_sort_among_themselves():
    from hapsplan.optimize import OptimizerSettings, fast_non_dominated_sort
    from hapsplan.optimize.selection import environmental_selection, survivors_and_fronts

    settings = OptimizerSettings.preset("paper", population=20, generations=5)
    gen = np.random.default_rng(4)
    rescued_seen = 0
    for trial in range(300):
        q = int(gen.integers(2, 60))
        n_survive = int(gen.integers(1, q + 1))
        counts = gen.integers(1, 9, q)
        f1 = np.round(gen.random(q) * 40.0, int(gen.integers(0, 2)))  # ties
        f1[gen.random(q) < 0.1] = np.inf
        if trial % 5 == 0:
            f1[gen.random(q) < 0.1] = np.nan
        z = gen.random((q, 8, 3))
        seed = int(gen.integers(0, 2**31))
        keep, rescued, ranks = survivors_and_fronts(
            f1, counts, z, n_survive, settings, np.random.default_rng(seed)
        )
        rescued_seen += rescued
        own = fast_non_dominated_sort(np.column_stack([f1[keep], counts[keep].astype(float)]))
        np.testing.assert_array_equal(ranks, own)
        ref_keep, ref_rescued = environmental_selection(
            f1, counts, z, n_survive, settings, np.random.default_rng(seed)
        )
        np.testing.assert_array_equal(keep, ref_keep)
        assert rescued == ref_rescued
    assert rescued_seen > 0  # the elite guard's case is among them


def _toy_objective(haps, active):
    n = active.sum(axis=1)
    return 60.0 / (1.0 + n) + np.abs(haps[..., :2]).sum(axis=(1, 2)) / (1e5 * n)


def test_reused_ranks_give_the_run_of_a_fresh_engine_per_step():
    from hapsplan.optimize import ASDNSGA2, OptimizerSettings, OptimizerState
    from hapsplan.region import HapsRegion

    region = HapsRegion(np.array([40.7069, -74.0113, 0.0]))
    settings = OptimizerSettings.preset("paper", population=16, generations=6)
    # one engine stepping two runs in turn (the ranks it remembers belong to the
    # other run at every step) against a new engine, from the state's JSON, for every step
    shared = ASDNSGA2(_toy_objective, region, settings, seed=0)
    runs = [ASDNSGA2(_toy_objective, region, settings, seed=s).initialize() for s in (1, 2)]
    fresh = list(runs)
    for _ in range(settings.generations):
        runs = [shared.step(r) for r in runs]
        fresh = [
            ASDNSGA2(_toy_objective, region, settings, seed=0).step(
                OptimizerState.from_dict(json.loads(json.dumps(r.to_dict())))
            )
            for r in fresh
        ]
    for a, b in zip(runs, fresh, strict=True):
        assert json.dumps(a.to_dict()) == json.dumps(b.to_dict())


def _population_crowding_reference(ranks, z, counts, f1, settings, rng):
    """:func:`population_crowding` as it was: :func:`_front_crowding` front by front."""
    from hapsplan.optimize.selection import _front_crowding, nan_to_inf

    f = nan_to_inf(f1)
    out = np.zeros((3, len(ranks)))
    for rank in np.unique(ranks):
        idx = np.flatnonzero(ranks == rank)
        for k, part in enumerate(_front_crowding(z[idx], counts[idx], f[idx], settings, rng)):
            out[k, idx] = part
    return tuple(out)


@pytest.mark.parametrize("variant", ["paper", "sum", "nearest"])
def test_population_crowding_bit_identical_to_front_by_front(variant):
    import dataclasses

    from hapsplan.optimize import OptimizerSettings, fast_non_dominated_sort, population_crowding

    settings = OptimizerSettings.preset("paper", population=20, generations=5)
    if variant == "sum":
        settings = dataclasses.replace(settings, cd_aggregation="sum", annd_aggregation="sum")
    elif variant == "nearest":
        settings = dataclasses.replace(settings, d_dec_rule="nearest")
    gen = np.random.default_rng(21)
    for trial in range(300):
        p = int(gen.integers(1, 80))
        counts = gen.integers(1, 9, p)
        f1 = np.round(gen.random(p) * 40.0, int(gen.integers(0, 3)))  # tied values
        if trial % 3 == 0:
            f1[gen.random(p) < 0.2] = np.inf
        if trial % 7 == 0:
            f1[gen.random(p) < 0.1] = np.nan
        if trial % 11 == 0:
            f1[:] = np.inf  # fronts without a finite value
        z = gen.random((p, 8, 3))
        if trial % 4 == 0:  # clones
            pick = gen.integers(0, p, p)
            z, counts, f1 = z[pick], counts[pick], f1[pick]
        ranks = fast_non_dominated_sort(np.column_stack([f1, counts.astype(float)]))
        if trial % 5 == 0:  # fronts in an order of their own
            ranks = gen.integers(1, 6, p)
        seed = int(gen.integers(0, 2**31))
        rngs = np.random.default_rng(seed), np.random.default_rng(seed)
        got = population_crowding(ranks, z, counts, f1, settings, rngs[0])
        ref = _population_crowding_reference(ranks, z, counts, f1, settings, rngs[1])
        for a, b in zip(got, ref, strict=True):
            assert a.tobytes() == b.tobytes()
        assert rngs[0].random() == rngs[1].random()  # the same draws


def _environmental_selection_reference(f1, counts, z, n_survive, settings, rng):
    """The survivor selection as it was written: a loop over the fronts."""
    from hapsplan.optimize import elite_index, fast_non_dominated_sort
    from hapsplan.optimize.selection import _front_crowding, nan_to_inf

    f = nan_to_inf(f1)
    ranks = fast_non_dominated_sort(np.column_stack([f, counts.astype(float)]))
    chosen, n_chosen, partial = [], 0, None
    for rank in range(1, int(ranks.max()) + 1):
        front = np.flatnonzero(ranks == rank)
        if n_chosen + front.size <= n_survive:
            chosen.append(front)
            n_chosen += front.size
            if n_chosen == n_survive:
                break
            continue
        _, _, scd = _front_crowding(z[front], counts[front], f[front], settings, rng)
        perm = rng.permutation(front.size)
        partial = front[perm[np.argsort(-scd[perm], kind="stable")][: n_survive - n_chosen]]
        chosen.append(partial)
        break
    selected = np.concatenate(chosen).astype(np.int64)
    rescued = False
    if settings.keep_elite and partial is not None and partial.size:
        e, _ = elite_index(f, counts, settings.threshold_m)
        if not ((counts[selected] == counts[e]) & (f[selected] == f[e])).any():
            selected[-1], rescued = e, True
    return selected, rescued


def test_environmental_selection_matches_the_loop_over_fronts():
    from hapsplan.optimize import OptimizerSettings, environmental_selection

    settings = OptimizerSettings.preset("paper", population=20, generations=5)
    gen = np.random.default_rng(8)
    for trial in range(300):
        q = int(gen.integers(1, 70))
        n_survive = int(gen.integers(0, q + 3))  # also none, all and more than the pool
        counts = gen.integers(1, 9, q)
        f1 = np.round(gen.random(q) * 40.0, int(gen.integers(0, 2)))
        f1[gen.random(q) < 0.1] = np.inf
        if trial % 4 == 0:
            f1[gen.random(q) < 0.1] = np.nan
        z = gen.random((q, 8, 3))
        seed = int(gen.integers(0, 2**31))
        rngs = np.random.default_rng(seed), np.random.default_rng(seed)
        got = environmental_selection(f1, counts, z, n_survive, settings, rngs[0])
        ref = _environmental_selection_reference(f1, counts, z, n_survive, settings, rngs[1])
        np.testing.assert_array_equal(got[0], ref[0])
        assert got[1] == ref[1] and rngs[0].random() == rngs[1].random()


def test_assignment_is_scipys_function_without_importing_scipy_optimize():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from hapsplan.optimize.operators import _linear_sum_assignment\n"
        "lsa = _linear_sum_assignment()\n"
        "assert 'scipy.optimize' not in sys.modules, 'the whole package was imported'\n"
        "import scipy.optimize\n"
        "assert lsa is scipy.optimize.linear_sum_assignment\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
