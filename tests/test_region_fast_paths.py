"""The projection's batched iterations give the floats of the plain one-call-per-piece code.

:meth:`HapsRegion.project` runs the two edge ranges, the two altitude shells and the two edge
refinements of a batch as groups of one call (``hapsplan.region._Groups``); each group must
get exactly the floats of a call of its own, as before, so that a seed's run stays
bit-identical. The reference below is the projection as it was written before, piece by
piece, on the same private building blocks used one call at a time.
"""

from __future__ import annotations

import numpy as np
import pytest

from hapsplan import geodesy
from hapsplan.region import (
    _EDGE_TOL_M,
    _PROJECT_TOL_M,
    HapsRegion,
    _ecef_to_lla_groups,
    _matmul_groups,
)

CENTERS = [
    np.array([40.7069, -74.0113, 0.0]),
    np.array([0.0, 10.0, 50.0]),
    np.array([-63.0, 120.0, 1500.0]),
]


def _edge_range_plain(region, az, alt):
    s, _ = region._sin_cos_el
    m_rad, n_rad = region._radii_m
    r_az = 1.0 / (np.cos(az) ** 2 / m_rad + np.sin(az) ** 2 / n_rad)
    rc = r_az + region.center_lla[2]
    t = -rc * s + np.sqrt((rc * s) ** 2 + (r_az + alt) ** 2 - rc**2)
    d = region._ray_dir(az)
    for _ in range(20):
        p = t[..., None] * d
        lla = geodesy.ecef_to_lla(p @ region._rot + region._origin_ecef)
        err = lla[..., 2] - alt
        if (np.abs(err) < _EDGE_TOL_M).all():
            break
        lat, lon = np.radians(lla[..., 0]), np.radians(lla[..., 1])
        up = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], -1)
        t = t - err / np.sum((up @ region._rot.T) * d, axis=-1)
    return t


def _nearest_on_edge_plain(region, q, az0, alt):
    az = np.array(az0, dtype=float)
    delta = 1e-4
    for _ in range(6):
        trial = az[None, :] + np.array([-delta, 0.0, delta])[:, None]
        pts = _edge_range_plain(region, trial, np.full_like(trial, alt))[..., None]
        pts = pts * region._ray_dir(trial)
        phi = np.sum((pts - q[None, :, :]) ** 2, axis=-1)
        num, den = phi[2] - phi[0], phi[2] - 2.0 * phi[1] + phi[0]
        step = np.zeros_like(az)
        ok = den > 0.0
        step[ok] = -0.5 * delta * num[ok] / den[ok]
        step = np.clip(step, -0.05, 0.05)
        az = az + step
        if (np.abs(step) < 1e-11).all():
            break
    return _edge_range_plain(region, az, np.full_like(az, alt))[:, None] * region._ray_dir(az)


def _project_plain(region, q):
    """The projection before its batched groups: one call per shell, edge range and edge."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    out = q.copy()
    lla = region.to_lla(q)
    h, margin = lla[:, 2], region._cone_margin_m(q)
    feasible = (
        (h >= region.alt_min_m - _PROJECT_TOL_M)
        & (h <= region.alt_max_m + _PROJECT_TOL_M)
        & (margin >= -_PROJECT_TOL_M)
    )
    bad = np.flatnonzero(~feasible)
    if bad.size == 0:
        return out
    qb = q[bad]
    candidates = []
    for alt in (region.alt_min_m, region.alt_max_m):
        shell_lla = lla[bad].copy()
        shell_lla[:, 2] = alt
        cand = region.from_lla(shell_lla)
        valid = region._cone_margin_m(cand) >= -_PROJECT_TOL_M
        candidates.append((cand, np.where(valid, np.linalg.norm(cand - qb, axis=1), np.inf)))
    az = np.arctan2(qb[:, 0], qb[:, 1])
    d = region._ray_dir(az)
    t0 = np.sum(qb * d, axis=1)
    t_lo = _edge_range_plain(region, az, np.full_like(az, region.alt_min_m))
    t_hi = _edge_range_plain(region, az, np.full_like(az, region.alt_max_m))
    cand = np.clip(t0, t_lo, t_hi)[:, None] * d
    shell_best = np.minimum(candidates[0][1], candidates[1][1])
    competitive = np.linalg.norm(cand - qb, axis=1) < shell_best + 1.0
    for at_edge, alt in ((t0 < t_lo, region.alt_min_m), (t0 > t_hi, region.alt_max_m)):
        sel = at_edge & competitive
        if np.any(sel):
            cand[sel] = _nearest_on_edge_plain(region, qb[sel], az[sel], alt)
    candidates.append((cand, np.linalg.norm(cand - qb, axis=1)))
    best = np.argmin(np.stack([c[1] for c in candidates]), axis=0)
    out[bad] = np.stack([c[0] for c in candidates])[best, np.arange(bad.size)]
    return out


def _queries(region, rng, n):
    """A mix of feasible points, points beyond each shell and the cone, and near the edges."""
    lo, hi = region.box_enu_m
    kind = rng.integers(0, 4, n)
    q = lo - 0.3 * (hi - lo) + rng.random((n, 3)) * 1.6 * (hi - lo)
    az = rng.random(n) * 2.0 * np.pi
    alt = np.where(rng.random(n) < 0.5, region.alt_min_m, region.alt_max_m)
    edge = region.edge_point_enu_m(np.degrees(az), alt)
    near = edge + rng.normal(size=(n, 3)) * 10.0 ** rng.integers(-2, 4, (n, 1))
    q = np.where((kind == 1)[:, None], near, q)
    q = np.where((kind == 2)[:, None], region.sample(rng, n), q)
    return q


@pytest.mark.parametrize("center", CENTERS)
def test_projection_bit_identical_to_one_call_per_piece(center):
    region = HapsRegion(center)
    rng = np.random.default_rng(5)
    moved_single = both_edges = 0
    for trial in range(120):
        n = int(rng.integers(1, 40)) if trial % 4 else 1  # one point: products of one row
        q = _queries(region, rng, n)
        got, ref = region.project(q), _project_plain(region, q)
        assert got.tobytes() == ref.tobytes()
        moved = np.any(ref != q, axis=1)
        moved_single += int(n == 1 and moved.all())
        both_edges += int(moved.sum() >= 2)
    assert moved_single > 3 and both_edges > 30  # the cases the groups must keep apart


def test_grouped_geodetic_iteration_is_one_call_per_group():
    region = HapsRegion(CENTERS[0])
    rng = np.random.default_rng(9)
    for _ in range(100):
        sizes = rng.integers(1, 6, int(rng.integers(1, 4)))
        lead = (3,) if rng.random() < 0.5 else ()
        n = int(sizes.sum())
        # heights from the ground to far above, so that groups converge after different counts
        enu = rng.normal(size=(*lead, n, 3)) * 10.0 ** rng.integers(2, 6, (n, 1))
        ecef = enu @ region._rot + region._origin_ecef
        bounds = np.concatenate([[0], np.cumsum(sizes)])
        groups = tuple(zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True))
        got = _ecef_to_lla_groups(ecef, groups)
        prod = _matmul_groups(enu, region._rot.T, groups)
        for a, b in groups:
            ref = geodesy.ecef_to_lla(ecef[..., a:b, :])
            assert got[..., a:b, :].tobytes() == ref.tobytes()
            own = enu[..., a:b, :] @ region._rot.T
            assert prod[..., a:b, :].tobytes() == own.tobytes()


def _random_groups(rng, max_groups, max_size):
    sizes = rng.integers(1, max_size + 1, int(rng.integers(2, max_groups + 1)))
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    return tuple(zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True))


def test_grouped_geodetic_iteration_with_groups_of_different_counts():
    """Groups over the globe and from the ground to far out: each stops on its own count."""
    rng = np.random.default_rng(21)
    counts_differ = 0
    for _ in range(60):
        groups = _random_groups(rng, 4, 20)
        n = groups[-1][1]
        lla = np.empty((n, 3))
        for a, b in groups:  # one latitude band and height scale per group
            lat0 = rng.uniform(-89.0, 89.0)
            lla[a:b, 0] = np.clip(lat0 + rng.normal(size=b - a), -89.9, 89.9)
            lla[a:b, 1] = rng.uniform(-180.0, 180.0, b - a)
            lla[a:b, 2] = 10.0 ** rng.uniform(0.0, 7.5) * rng.random(b - a)
        ecef = geodesy.lla_to_ecef(lla)
        got = _ecef_to_lla_groups(ecef, groups)
        per_group = []
        for a, b in groups:
            ref = geodesy.ecef_to_lla(ecef[a:b])
            assert got[a:b].tobytes() == ref.tobytes()
            per_group.append(geodesy.ecef_to_lla(ecef)[a:b].tobytes() == ref.tobytes())
        counts_differ += not all(per_group)  # one call for all would change some group
    assert counts_differ > 10


@pytest.mark.parametrize("center", CENTERS)
def test_grouped_edge_range_and_refinement_are_one_call_per_group(center):
    """Edge ranges and edge refinements of groups at altitudes far apart, of any size."""
    region = HapsRegion(center)
    rng = np.random.default_rng(33)
    differ_range = differ_edge = 0
    for _ in range(25):
        groups = _random_groups(rng, 3, 12)
        n = groups[-1][1]
        az = rng.uniform(0.0, 2.0 * np.pi, n)
        alt = np.empty(n)
        for a, b in groups:
            alt[a:b] = rng.choice([0.0, region.alt_min_m, region.alt_max_m, 3e5, 2e6])
        got = region._edge_range(az, alt, groups)
        whole = _edge_range_plain(region, az, alt)
        for a, b in groups:
            ref = _edge_range_plain(region, az[a:b], alt[a:b])
            assert got[a:b].tobytes() == ref.tobytes()
        differ_range += got.tobytes() != whole.tobytes()
        # refinement: queries off the edge curves, one altitude per group
        edge = got[:, None] * region._ray_dir(az)
        q = edge + rng.normal(size=(n, 3)) * 10.0 ** rng.integers(0, 4, (n, 1))
        az_q = np.arctan2(q[:, 0], q[:, 1])
        refined = region._nearest_on_edge(q, az_q, alt, groups)
        for a, b in groups:
            ref = _nearest_on_edge_plain(region, q[a:b], az_q[a:b], alt[a])
            assert refined[a:b].tobytes() == ref.tobytes()
            differ_edge += (
                _nearest_on_edge_plain(region, q, az_q, alt)[a:b].tobytes() != ref.tobytes()
            )
    assert differ_range > 5 and differ_edge > 5


def test_grouped_edge_range_one_point_group_far_out():
    """A one-point group whose Newton slope must come from a product of its own.

    Found by a search over random batches: at 10,000 km the first steps are large enough that
    the last bit of the slope of the one-point group (``gemv`` against ``gemm``, see
    ``_matmul_groups``) reaches the edge range.
    """
    region = HapsRegion(np.array([43.25601439239222, -118.48884530860542, 1541.8756071690173]))
    groups = ((0, 1), (1, 3), (3, 6))
    az = np.array([4.603902600015508, 2.8542441059605013, 4.808486750612521])
    az = np.concatenate([az, [1.0596071941332337, 5.892944648595434, 1.474284851031672]])
    alt = np.array([1e7, 22000.0, 22000.0, 18000.0, 18000.0, 18000.0])
    got = region._edge_range(az, alt, groups)
    for a, b in groups:
        assert got[a:b].tobytes() == _edge_range_plain(region, az[a:b], alt[a:b]).tobytes()
