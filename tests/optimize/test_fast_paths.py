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
