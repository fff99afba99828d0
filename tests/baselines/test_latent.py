"""The latent-slot encoding and its pymoo adapters."""

from __future__ import annotations

import numpy as np

from hapsplan import baselines as B
from hapsplan.optimize import OptimizerSettings
from hapsplan.region import HapsRegion


def test_latent_encoding_round_trips(region: HapsRegion) -> None:
    s = OptimizerSettings.preset("paper")
    rng = np.random.default_rng(0)
    counts = rng.integers(s.count_min, s.count_max + 1, size=40)
    pos = region.sample(rng, 40 * s.count_max).reshape(40, s.count_max, 3)
    x = B.encode_latent(counts, pos, region)
    assert x.shape == (40, 1 + 3 * s.count_max)
    assert np.all((x[:, 1:] >= 0.0) & (x[:, 1:] <= 1.0))
    c, p, active = B.decode_latent(x, region, s)
    np.testing.assert_array_equal(c, counts)
    np.testing.assert_allclose(p, pos, atol=1e-6)
    np.testing.assert_array_equal(active, np.arange(s.count_max)[None] < counts[:, None])


def test_count_gene_decodes_half_up_and_clips(region: HapsRegion) -> None:
    s = OptimizerSettings.preset("paper")
    lo, hi = s.count_bounds
    x0 = np.array([lo, 1.4999, 1.5, 2.5, 3.49, 7.5, hi - 1e-9, hi])
    x = np.zeros((len(x0), 1 + 3 * s.count_max))
    x[:, 0] = x0
    counts, _, active = B.decode_latent(x, region, s)
    np.testing.assert_array_equal(counts, [1, 1, 2, 3, 3, 8, 8, 8])
    np.testing.assert_array_equal(active.sum(axis=1), counts)


def test_repair_projects_every_slot_and_is_idempotent(region: HapsRegion) -> None:
    s = OptimizerSettings.preset("paper")
    rng = np.random.default_rng(1)
    x = rng.random((60, 1 + 3 * s.count_max))
    x[:, 0] = rng.uniform(s.count_min - 1.0, s.count_max + 1.0, 60)  # also outside the bounds
    repair = B.LatentSlotRepair(region, s)
    y = repair._do(None, x)
    assert np.all((y[:, 0] >= s.count_bounds[0]) & (y[:, 0] <= s.count_bounds[1]))
    _, pos, _ = B.decode_latent(y, region, s)
    assert region.contains(pos.reshape(-1, 3)).all()  # every slot, active or not
    _, raw, _ = B.decode_latent(x, region, s)
    np.testing.assert_allclose(
        pos, region.project(raw.reshape(-1, 3)).reshape(pos.shape), atol=1e-6
    )
    np.testing.assert_array_equal(repair._do(None, y), y)  # idempotent, bit-identical
    # a feasible vector passes unchanged
    feasible = B.encode_latent(
        np.full(5, 3), region.sample(rng, 5 * s.count_max).reshape(5, -1, 3), region
    )
    np.testing.assert_array_equal(repair._do(None, feasible), feasible)


def test_sampling_is_stratified_and_feasible(region: HapsRegion) -> None:
    s = OptimizerSettings.preset("paper")
    x = B.LatentSlotSampling(region, s)._do(None, 48, random_state=np.random.default_rng(2))
    counts, pos, _ = B.decode_latent(x, region, s)
    np.testing.assert_array_equal(np.bincount(counts, minlength=9)[1:], np.full(8, 6))
    assert region.contains(pos.reshape(-1, 3), tol_m=0.0).all()


def test_canonical_key_identifies_the_same_deployment(region: HapsRegion) -> None:
    s = OptimizerSettings.preset("paper")
    rng = np.random.default_rng(4)
    pos = region.sample(rng, s.count_max).reshape(1, s.count_max, 3)
    x = B.encode_latent([3], pos, region)
    other_inactive = x.copy()
    other_inactive[0, 1 + 9 :] = rng.random(3 * (s.count_max - 3))
    permuted = x.copy()
    permuted[0, 1:10] = x[0, 1:10].reshape(3, 3)[[2, 0, 1]].ravel()
    other_count = x.copy()
    other_count[0, 0] = 4.0
    keys = B.canonical_latent(np.concatenate([x, other_inactive, permuted, other_count]), s)
    np.testing.assert_array_equal(keys[0], keys[1])
    np.testing.assert_array_equal(keys[0], keys[2])
    assert not np.array_equal(keys[0], keys[3])
