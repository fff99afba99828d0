"""The run state's dict form and the settings a run configuration gives (docs/search.md Sec. 6).

A state loaded from (or written to) a dict shares nothing with it that could change under it;
a record written before the count histogram existed still loads; a dict of another format is
refused with its sentence; the preset switches a configuration sets override the preset's.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from hapsplan.optimize import ASDNSGA2, GenerationRecord, OptimizerSettings, OptimizerState
from hapsplan.region import HapsRegion

REGION = HapsRegion(np.array([40.7069, -74.0113, 0.0]))


def _objective(haps, active):
    n = active.sum(axis=1)
    return 40.0 / n + np.abs(haps[..., 0]).sum(axis=1) / (1e5 * n)


def _state() -> OptimizerState:
    settings = OptimizerSettings(population=6, count_max=3, generations=1)
    return ASDNSGA2(_objective, REGION, settings, seed=2).initialize()


def test_state_dict_round_trip_shares_no_mutable_rng_state():
    state = _state()
    data = state.to_dict()
    before = json.dumps(state.to_dict())
    # changing the written dict's generator state leaves the state alone ...
    data["rng_state"]["state"]["state"] += 1
    assert json.dumps(state.to_dict()) == before
    # ... and a state loaded from a dict does not follow later changes of that dict
    data = json.loads(before)
    loaded = OptimizerState.from_dict(data)
    data["rng_state"]["state"]["state"] += 1
    assert json.dumps(loaded.to_dict()) == before


def test_state_from_a_dict_of_another_format_is_refused():
    data = _state().to_dict()
    data["format"] = "hapsplan.optimizer_state/0"
    with pytest.raises(
        ValueError, match="^not an optimizer state of format hapsplan.optimizer_state/1$"
    ):
        OptimizerState.from_dict(data)


def test_a_record_without_a_count_histogram_loads_with_an_empty_one():
    data = _state().history[0].to_dict()
    del data["count_histogram"]
    record = GenerationRecord.from_dict(data)
    assert record.count_histogram == {}
    assert record.lowest_f1_by_count == _state().history[0].lowest_f1_by_count


@pytest.mark.parametrize(
    ("preset", "switches"),
    [
        ("paper", {"mutation": "per_gene", "eliminate_duplicates": True, "count_step_prob": 0.25}),
        ("robust", {"mutation": "per_pair", "eliminate_duplicates": False, "count_step_prob": 0.0}),
    ],
)
def test_configured_preset_switches_override_the_preset(preset, switches):
    from hapsplan.config import RunConfig

    config = RunConfig.model_validate({"optimizer": {"preset": preset, **switches}})
    s = OptimizerSettings.from_config(config)
    assert (s.mutation, s.eliminate_duplicates, s.count_step_prob) == tuple(switches.values())


_PROBABILITIES = (
    "crossover_probability",
    "mutation_probability",
    "sbx_prob_var",
    "sbx_prob_swap",
    "count_step_prob",
)


@pytest.mark.parametrize("name", _PROBABILITIES)
def test_a_probability_setting_is_refused_outside_zero_to_one(name):
    for value in (0.0, 1.0):
        OptimizerSettings(**{name: value})  # the closed interval
    for value in (-1e-12, 1.0 + 1e-12, 1.5):
        with pytest.raises(ValueError, match=rf"^{name} must lie in \[0, 1\]$"):
            OptimizerSettings(**{name: value})


@pytest.mark.parametrize(
    ("changes", "sentence"),
    [
        ({"mutation_gene_prob": 1.5}, "mutation_gene_prob must lie in [0, 1] or be None"),
        ({"mutation_gene_prob": -0.1}, "mutation_gene_prob must lie in [0, 1] or be None"),
        ({"count_min": 0}, "need 1 <= count_min <= count_max"),
        ({"count_min": 5, "count_max": 4}, "need 1 <= count_min <= count_max"),
        ({"population": 1}, "population must be at least 2"),
        ({"generations": -1}, "generations and duplicate_retries must be non-negative"),
        ({"duplicate_retries": -1}, "generations and duplicate_retries must be non-negative"),
        ({"eta_crossover": -0.5}, "eta_crossover, eta_mutation and blx_alpha must be non-negative"),
        ({"eta_mutation": -0.5}, "eta_crossover, eta_mutation and blx_alpha must be non-negative"),
        ({"blx_alpha": -0.5}, "eta_crossover, eta_mutation and blx_alpha must be non-negative"),
        (
            {"mutation": "per_child"},
            "mutation must be one of ('per_pair', 'per_gene'), got 'per_child'",
        ),
    ],
)
def test_each_impossible_setting_is_refused_with_its_sentence(changes, sentence):
    with pytest.raises(ValueError) as err:
        OptimizerSettings(**changes)
    assert str(err.value) == sentence


def test_the_limits_of_the_settings_are_allowed():
    """Each limit is inclusive: the refusals above start just past it."""
    OptimizerSettings(mutation_gene_prob=1.0)
    OptimizerSettings(mutation_gene_prob=0.0)
    OptimizerSettings(count_min=1, count_max=1)
    OptimizerSettings(population=2, generations=0, duplicate_retries=0)
    OptimizerSettings(eta_crossover=0.0, eta_mutation=0.0, blx_alpha=0.0)
    OptimizerSettings(eta_crossover=0.5, eta_mutation=0.5, blx_alpha=0.5)


def test_an_unknown_preset_is_refused_with_its_sentence():
    with pytest.raises(ValueError) as err:
        OptimizerSettings.preset("fast")
    assert str(err.value) == "unknown preset 'fast' (use 'paper' or 'robust')"
