"""The engine end to end, on a cheap synthetic objective whose optimum per count is known.

Also the state round trip and resumption (docs/search.md Sec. 6).
"""

from __future__ import annotations

import itertools
import json
from dataclasses import replace as dataclasses_replace

import numpy as np
import pytest

from hapsplan.optimize import (
    ASDNSGA2,
    OptimizerSettings,
    OptimizerState,
    duplicate_mask,
    elite_index,
)
from hapsplan.region import HapsRegion

WALL_STREET = np.array([40.7069, -74.0113, 0.0])
REGION = HapsRegion(WALL_STREET)
BOX = np.array(REGION.box_enu_m)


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


def test_settings_from_a_run_configuration() -> None:
    from hapsplan.config import RunConfig

    config = RunConfig.model_validate(
        {
            "haps": {"count_min": 2, "count_max": 5},
            "optimizer": {"preset": "robust", "population": 16, "threshold_m": 18.0},
        }
    )
    s = OptimizerSettings.from_config(config)
    # unset optimiser fields keep the preset's values; set ones replace them
    expected = OptimizerSettings.preset(
        "robust", population=16, threshold_m=18.0, count_min=2, count_max=5
    )
    assert s.generations == RunConfig().optimizer.generations
    assert s == dataclasses_replace(expected, generations=s.generations)
    # an empty configuration gives the paper preset with the configured threshold and counts
    assert OptimizerSettings.from_config(RunConfig()) == OptimizerSettings.preset(
        "paper",
        generations=RunConfig().optimizer.generations,
        population=RunConfig().optimizer.population,
        threshold_m=RunConfig().optimizer.threshold_m,
        count_min=RunConfig().haps.count_min,
        count_max=RunConfig().haps.count_max,
    )
