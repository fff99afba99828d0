"""The fast paths give bit-identical results to the straightforward formulas they replace.

Each optimisation of a hot path keeps a given seed's run bit-identical; these tests pin that
down against the plain numpy expression (the pre-optimisation code), on adversarial inputs:
clones, shared points, garbage in unused slots, signed zeros, mixed magnitudes.
"""

from __future__ import annotations

import numpy as np
import pytest


def _adversarial(rng, shape):
    a = rng.standard_normal(shape) * 10.0 ** rng.integers(-10, 11, shape)
    a[rng.random(shape) < 0.2] = 0.0
    a[rng.random(shape) < 0.1] = -0.0
    return a


@pytest.mark.parametrize("n", [*range(1, 41), 64, 127, 128, 129, 200])
def test_sum_last_axis_bit_identical_to_numpy(n):
    from hapsplan.crlb import _sum_last_axis

    rng = np.random.default_rng(n)
    a = _adversarial(rng, (64 * n + 17, n))
    a[:5] = -0.0  # rows of negative zeros only
    assert _sum_last_axis(a).tobytes() == a.sum(-1).tobytes()
    b = a.reshape(-1, 1, n)
    assert _sum_last_axis(b).tobytes() == b.sum(-1).tobytes()


def test_sum_last_axis_falls_back_for_other_layouts():
    from hapsplan.crlb import _sum_last_axis

    rng = np.random.default_rng(0)
    a = _adversarial(rng, (12, 3000))
    for view in (a.T, a[:, ::2].T, np.asfortranarray(a.T), a[:0], a[:1, :1]):
        assert _sum_last_axis(view).tobytes() == view.sum(-1).tobytes()


def test_fisher_sums_bit_identical_to_plain_sums():
    from hapsplan.crlb import fisher_sums

    rng = np.random.default_rng(5)
    for shape in [(50, 100, 8), (20, 300, 3), (5000, 31), (7, 9, 1)]:
        u = rng.standard_normal(shape + (3,))
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
        w = np.where(rng.random(shape) < 0.4, 0.0, rng.choice([1 / 49, 1 / 900], shape))
        ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
        wx, wy, wz = w * ux, w * uy, w * uz
        terms = [w, wx, wy, wz, wx * ux, wy * uy, wz * uz, wx * uy, wx * uz, wy * uz]
        ref = np.stack([t.sum(-1) for t in terms], axis=-1)
        assert fisher_sums(u, w).tobytes() == ref.tobytes()


def test_norm_last_axis_bit_identical_to_numpy_norm():
    from hapsplan.scenario import _norm_last_axis

    rng = np.random.default_rng(2)
    d = _adversarial(rng, (40, 50, 8, 3))
    assert _norm_last_axis(d).tobytes() == np.linalg.norm(d, axis=-1).tobytes()
    flat = _adversarial(rng, (100_000, 3))
    assert _norm_last_axis(flat).tobytes() == np.linalg.norm(flat, axis=-1).tobytes()


@pytest.mark.parametrize("threads", [1, 2, 3])
@pytest.mark.parametrize("n", [1, 5, 4096, 10_001, 100_000])
def test_split_over_threads_covers_every_ray_once(n, threads):
    from hapsplan.visibility import split_over_threads

    hits = np.zeros(n, dtype=np.int64)

    def work(s):
        hits[s] += 1

    split_over_threads(n, threads, work)
    assert (hits == 1).all()


def test_split_over_threads_from_a_worker_of_its_own_pool_does_not_hang():
    from hapsplan.visibility import _pool, split_over_threads

    def nested():
        hits = np.zeros(50_000, dtype=np.int64)

        def work(s):
            hits[s] += 1

        split_over_threads(len(hits), 2, work)  # its only helper thread is this one
        return hits

    assert (_pool(1).submit(nested).result(timeout=30) == 1).all()


def test_objective_memo_returns_the_same_bits():
    from hapsplan.scenario import Scenario

    sc = Scenario.wall_street(receivers={"count": 30})
    rng = np.random.default_rng(4)
    active = np.arange(8)[None, :] < rng.integers(1, 9, size=40)[:, None]
    haps = np.zeros((40, 8, 3))
    haps[active] = sc.region.sample(rng, int(active.sum()))
    fresh = sc.aggregate_over_epochs(sc.crlb_batch_m(haps, active).mean(axis=-1))
    first = sc.mean_crlb_m(haps[:25], active[:25])  # fills the memo
    # repeats inside a batch, across batches, mixed with new candidates, and alone
    pick = np.array([3, 30, 3, 0, 39, 24, 31, 12])
    again = sc.mean_crlb_m(haps[pick], active[pick])
    lone = sc.mean_crlb_m(haps[35:36], active[35:36])
    assert first.tobytes() == fresh[:25].tobytes()
    assert again.tobytes() == fresh[pick].tobytes()
    assert lone.tobytes() == fresh[35:36].tobytes()
    assert len(sc._objective_memo) == 25 + 3 + 1


def test_haps_links_unit_vectors_bit_identical_to_plain_formula():
    from hapsplan import geodesy
    from hapsplan.scenario import Scenario

    sc = Scenario.wall_street(receivers={"count": 30})
    rng = np.random.default_rng(5)
    haps = sc.region.sample(rng, 40 * 8).reshape(40, 8, 3)
    haps[3, 2] = haps[3, 1]  # a repeated HAPS
    got = sc.haps_links(haps)
    d = sc.region_to_city_enu(haps)[:, None, :, :] - sc.receivers_enu_m[None, :, None, :]
    r = np.linalg.norm(d, axis=-1)
    unit = d / np.where(r > 0, r, 1.0)[..., None]
    assert got["unit"].tobytes() == unit.tobytes()
    visible = geodesy.above_elevation_mask(unit, sc._receiver_up_city, sc.elevation_mask_deg)
    assert np.array_equal(got["visible"], visible)


def test_run_reports_evaluation_and_checkpoint_time(tmp_path):
    from hapsplan.config import parse_config
    from hapsplan.runner import run_experiment

    config = parse_config(
        {
            "receivers": {"count": 12},
            "optimizer": {"population": 6, "generations": 2},
            "output": {"figures": False, "report": False},
        }
    )
    timing = run_experiment(config, tmp_path / "run", progress=False)["timing_s"]
    assert 0.0 < timing["evaluation"] < timing["optimisation"]
    assert 0.0 < timing["checkpoints"] < timing["optimisation"]


def test_float32_segments_are_the_float64_segments_rounded_once():
    from hapsplan.visibility import RAY_START_OFFSET_M, _segments, _segments_f32

    rng = np.random.default_rng(9)
    rx = rng.uniform(-2000.0, 2000.0, (50_000, 3))
    src = rx + rng.standard_normal((50_000, 3)) * 10.0 ** rng.integers(-4, 8, (50_000, 1))
    src[:100] = rx[:100]  # zero-length segments
    u = rng.standard_normal((200, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    src[100:300] = rx[100:300] + u * (RAY_START_OFFSET_M + rng.normal(0, 1e-15, (200, 1)))
    o64, u64, l64 = _segments(rx, src, RAY_START_OFFSET_M)
    o32, u32, l32 = _segments_f32(rx, src, RAY_START_OFFSET_M)
    for a64, a32 in ((o64, o32), (u64, u32), (l64, l32)):
        assert a32.dtype == np.float32 and a32.flags.c_contiguous and a32.flags.writeable
        assert a32.tobytes() == a64.astype(np.float32).tobytes()
    np.testing.assert_array_equal(l32 > 0.0, l64 > 0.0)


def test_objective_memo_is_exact_over_several_epochs():
    from datetime import timedelta

    from hapsplan.orbits import DEFAULT_EPOCH_UTC
    from hapsplan.scenario import Scenario

    epochs = [DEFAULT_EPOCH_UTC + timedelta(hours=h) for h in (0, 2, 5)]
    for aggregate in ("mean", "max", "p95"):
        sc = Scenario.wall_street(
            receivers={"count": 20}, orbits={"epochs_utc": epochs, "time_aggregate": aggregate}
        )
        rng = np.random.default_rng(5)
        haps = sc.region.sample(rng, 30 * 3).reshape(30, 3, 3)
        fresh = sc.aggregate_over_epochs(sc.crlb_batch_m(haps).mean(axis=-1))
        sc.mean_crlb_m(haps[:20])  # fills the memo
        pick = np.array([7, 25, 7, 19, 0])
        assert sc.mean_crlb_m(haps[pick]).tobytes() == fresh[pick].tobytes()
        assert sc.mean_crlb_m(haps[29:30]).tobytes() == fresh[29:30].tobytes()


@pytest.mark.parametrize("n", [*range(1, 20), 24, 64, 127, 128, 129, 200])
def test_sum_in_numpy_order_is_numpys_sum_of_the_stacked_parts(n):
    from hapsplan.crlb import sum_in_numpy_order

    rng = np.random.default_rng(100 + n)
    a = _adversarial(rng, (300, 7, n))
    a[:5] = -0.0  # rows of negative zeros only
    parts = [a[..., i] for i in range(n)]
    assert sum_in_numpy_order(parts).tobytes() == a.sum(-1).tobytes()
    # parts left out (None) are exact zeros: as +0.0 or -0.0 terms, the same sums
    gone = rng.random(n) < 0.4
    gone[rng.integers(n)] = False  # at least one part stays
    kept = [None if g else p for g, p in zip(gone, parts, strict=True)]
    for zero in (0.0, -0.0):
        b = a.copy()
        b[..., gone] = zero
        assert sum_in_numpy_order(kept).tobytes() == b.sum(-1).tobytes()


def test_fisher_terms_into_out_are_the_terms():
    from hapsplan.crlb import fisher_terms

    rng = np.random.default_rng(11)
    ux, uy, uz, w = _adversarial(rng, (4, 60, 70))
    out = np.empty((10, 60, 70))
    got = fisher_terms(ux, uy, uz, w, out=out)
    ref = fisher_terms(ux, uy, uz, w)
    assert all(np.shares_memory(g, o) for g, o in zip(got, out, strict=True))
    assert out.tobytes() == np.stack(ref).tobytes()


def test_elevation_mask_planes_are_the_einsum_dot_product():
    from hapsplan import geodesy

    rng = np.random.default_rng(12)
    for shape in [(37, 100, 8), (100, 31), (5, 100, 1)]:
        u = rng.standard_normal(shape + (3,))
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
        up = rng.standard_normal((shape[-2], 3))
        up /= np.linalg.norm(up, axis=-1, keepdims=True)
        sin_el = np.einsum("...nmj,nj->...nm", u, up)  # the formula the rule was written with
        upb = up[:, None, :]
        got = geodesy.sin_elevation(u[..., 0], u[..., 1], u[..., 2], *np.moveaxis(upb, -1, 0))
        assert got.tobytes() == sin_el.tobytes()
        for mask in (0.0, 10.0, 37.5):
            # sources right on the mask stay above it, as before
            on = np.sin(np.radians(mask))
            u2 = u.copy()
            u2[..., 0, :] = 0.0
            u2[..., 0, 2] = on / up[0, 2]
            ref = np.einsum("...nmj,nj->...nm", u2, up) >= on
            assert np.array_equal(geodesy.above_elevation_mask(u2, up, mask), ref)


def test_los_segments_are_los_pairs():
    from hapsplan.scenario import Scenario
    from hapsplan.visibility import los_pairs, los_segments

    sc = Scenario.wall_street(receivers={"count": 40})
    rng = np.random.default_rng(13)
    rx = sc.receivers_enu_m[rng.integers(0, 40, 30_000)]
    src = rx + rng.standard_normal((30_000, 3)) * [300.0, 300.0, 80.0]
    src[:50] = rx[:50]  # zero-length segments
    for threads in (1, 2):
        ref = los_pairs(sc.city.engine, rx, src, n_threads=threads)
        got = los_segments(sc.city.engine, rx, src - rx, n_threads=threads)
        assert np.array_equal(got, ref)
    assert 0.05 < ref.mean() < 0.95  # both verdicts occur


def _plain_crlb_batch(sc, haps, active):
    """The objective's per-receiver CRLB as first written: every slot, plain sums."""
    from hapsplan.crlb import crlb_3d_from_sums

    rx = sc.receivers_enu_m
    city = sc.region_to_city_enu(haps)  # (C, K, 3)
    d = city[:, None, :, :] - rx[None, :, None, :]
    r = np.linalg.norm(d, axis=-1)
    unit = d / np.where(r > 0, r, 1.0)[..., None]
    sin_el = np.einsum("...nmj,nj->...nm", unit, sc._receiver_up_city)
    visible = (sin_el >= np.sin(np.radians(sc.elevation_mask_deg))) & active[:, None, :]
    los = np.zeros_like(visible)
    c, n, k = np.nonzero(visible)
    los[c, n, k] = sc.city.los_pairs(rx[n], city[c, k])
    e = sc.haps_errors
    psi = np.where(visible, np.where(los, e.psi_los_per_m2, e.psi_nlos_per_m2), 0.0)
    ux, uy, uz = unit[..., 0], unit[..., 1], unit[..., 2]
    wx, wy, wz = psi * ux, psi * uy, psi * uz
    terms = [psi, wx, wy, wz, wx * ux, wy * uy, wz * uz, wx * uy, wx * uz, wy * uz]
    sums = np.stack([t.sum(-1) for t in terms], axis=-1)  # (C, N, 10)
    sat_sums, sat_links = sc._satellite_sums
    return crlb_3d_from_sums(
        sat_sums[:, None] + sums[None], sat_links[:, None] + visible.sum(-1)[None]
    )


def test_crlb_batch_is_the_plain_formula_over_every_slot():
    from hapsplan.scenario import Scenario

    sc = Scenario.wall_street(receivers={"count": 35})
    rng = np.random.default_rng(14)
    n_cand, n_slots = 60, 8
    haps = sc.region.sample(rng, n_cand * n_slots).reshape(n_cand, n_slots, 3)
    counts = rng.integers(0, n_slots + 1, n_cand)
    active = np.arange(n_slots)[None, :] < counts[:, None]  # prefixes, some empty
    active[:10] = rng.random((10, n_slots)) < 0.5  # and any pattern
    active[10] = True
    haps[~active] += rng.standard_normal((int((~active).sum()), 3)) * 1e5  # garbage slots
    haps[3, 2] = haps[3, 1]  # one HAPS twice in a candidate
    haps[20] = haps[40]  # one candidate twice
    active[20] = active[40]
    haps[30, 0] = haps[31, 4]  # one HAPS in two candidates
    first = sc.crlb_batch_m(haps[:35], active[:35])  # fills the LOS cache
    got = sc.crlb_batch_m(haps, active)  # partly from it; any patterns
    ref = _plain_crlb_batch(sc, haps, active)
    assert got.tobytes() == ref.tobytes()
    assert first.tobytes() == ref[:, :35].tobytes()
    # only the count encoding's patterns (the first slots active), some repeated, some empty
    sc._los_cache[0].clear()
    assert sc.crlb_batch_m(haps[11:], active[11:]).tobytes() == ref[:, 11:].tobytes()
    assert np.isfinite(ref).mean() > 0.5
    # one candidate alone, a batch without any HAPS, and the public links of the batch
    assert sc.crlb_batch_m(haps[17:18], active[17:18]).tobytes() == ref[:, 17:18].tobytes()
    none = np.zeros((3, n_slots), dtype=bool)
    plain_none = _plain_crlb_batch(sc, haps[:3], none)
    assert sc.crlb_batch_m(haps[:3], none).tobytes() == plain_none.tobytes()
    assert sc.mean_crlb_m(haps[:3], none).tobytes() == plain_none[0].mean(-1).tobytes()
    links = sc.haps_links(haps, active)
    rx = sc.receivers_enu_m
    c, n, k = np.nonzero(links["visible"])
    los = np.zeros_like(links["visible"])
    los[c, n, k] = sc.city.los_pairs(rx[n], sc.region_to_city_enu(haps)[c, k])
    assert np.array_equal(links["los"], los)
