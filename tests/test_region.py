"""HAPS feasible region: membership, sampling, operator box and the exact projection.

References: ``docs/theory.md`` §7 (the set, the edge distances and the projection), paper
eqs. (2c)-(2d) and Sec. III-D (10 deg elevation from p_c, 18-22 km altitude, projection).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from hapsplan import geodesy
from hapsplan.region import HapsRegion

WALL_STREET = np.array([40.7069, -74.0113, 0.0])
CENTERS = [WALL_STREET, np.array([0.0, 10.0, 50.0]), np.array([-63.0, 120.0, 1500.0])]


@pytest.fixture(scope="module")
def region() -> HapsRegion:
    return HapsRegion(WALL_STREET)


def _outside_queries(region: HapsRegion, rng: np.random.Generator, n: int) -> np.ndarray:
    """Points in a box 1.6x the operator box (plus some far ones), all outside S."""
    lo, hi = region.box_enu_m
    q = lo - 0.3 * (hi - lo) + rng.random((3 * n, 3)) * 1.6 * (hi - lo)
    far = rng.normal(size=(n // 4, 3)) * np.array([2e5, 2e5, 3e4])
    q = np.concatenate([q, far])
    q = q[~region.contains(q, tol_m=0.0)]
    return q[:n]


# ----------------------------------------------------------------------------- basics
def test_validation_and_value_semantics():
    with pytest.raises(ValueError):
        HapsRegion(WALL_STREET, alt_min_m=22_000.0, alt_max_m=18_000.0)
    with pytest.raises(ValueError):
        HapsRegion(WALL_STREET, min_elevation_deg=0.0)
    with pytest.raises(ValueError):
        HapsRegion(np.array([1.0, 2.0]))
    a = HapsRegion(WALL_STREET.tolist())
    b = HapsRegion(WALL_STREET.copy())
    assert a == b and hash(a) == hash(b)
    assert a != HapsRegion(WALL_STREET, alt_max_m=21_000.0)
    with pytest.raises(ValueError):
        a.center_lla[0] = 0.0  # read-only


def test_contains_uses_true_altitude_not_enu_up(region):
    hc = WALL_STREET[2]
    above = np.array([[0.0, 0.0, 18_000.0 - hc + 1.0], [0.0, 0.0, 22_000.0 - hc - 1.0]])
    assert region.contains(above).all()
    assert not region.contains(np.array([0.0, 0.0, 17_990.0])).item()
    assert not region.contains(np.array([0.0, 0.0, 22_010.0])).item()
    # At the cone edge the ENU up coordinate is ~0.75 km below the altitude (theory §7):
    edge = region.edge_point_enu_m(30.0, 18_000.0)
    assert 17_150.0 < edge[2] < 17_350.0
    assert region.contains(edge)
    assert abs(region.altitude_m(edge) - 18_000.0) < 1e-3
    assert abs(region.elevation_deg(edge) - 10.0) < 1e-9
    # 10 m further out along the same azimuth, elevation drops below 10 deg.
    horiz = edge * np.array([1.0, 1.0, 0.0]) / np.hypot(edge[0], edge[1])
    assert not region.contains(edge + 10.0 * horiz)


def test_to_lla_from_lla_round_trip(region):
    rng = np.random.default_rng(3)
    pts = region.sample(rng, 500)
    lla = region.to_lla(pts)
    np.testing.assert_allclose(lla, geodesy.enu_to_lla(pts, WALL_STREET), atol=1e-9)
    np.testing.assert_allclose(region.from_lla(lla), pts, atol=1e-6)
    assert np.all((lla[:, 2] >= 18_000.0) & (lla[:, 2] <= 22_000.0))


@pytest.mark.parametrize("center", CENTERS, ids=["wall_street", "equator", "south_63"])
def test_sample_is_feasible_deterministic_and_symmetric(center):
    region = HapsRegion(center)
    pts = region.sample(np.random.default_rng(7), 20_000)
    assert pts.shape == (20_000, 3)
    assert region.contains(pts, tol_m=0.0).all()
    h = region.altitude_m(pts)
    assert h.min() >= 18_000.0 and h.max() <= 22_000.0
    assert region.elevation_deg(pts).min() >= 10.0 - 1e-9
    np.testing.assert_array_equal(pts, region.sample(np.random.default_rng(7), 20_000))
    # Uniform in a set symmetric (to < 0.1 %) about the up axis: mean east/north ~ 0 within
    # 4 standard errors.
    se = pts[:, :2].std(axis=0) / np.sqrt(len(pts))
    assert np.all(np.abs(pts[:, :2].mean(axis=0)) < 4 * se)
    # Uniform in volume: a shell between 18-19 km holds more than one between 21-22 km only
    # because the cone is wider there; both must be populated in proportion to their volume,
    # which we estimate independently with plain box rejection sampling.
    lo, hi = region.box_enu_m
    box = lo + np.random.default_rng(8).random((200_000, 3)) * (hi - lo)
    box = box[region.contains(box, tol_m=0.0)]
    hb = region.altitude_m(box)
    for a, b in ((18_000.0, 19_000.0), (21_000.0, 22_000.0)):
        p_ref = np.mean((hb >= a) & (hb < b))
        p = np.mean((h >= a) & (h < b))
        se = np.sqrt(p_ref * (1 - p_ref) * (1 / len(h) + 1 / len(hb)))
        assert abs(p - p_ref) < 4 * se


# ----------------------------------------------------------------------------- box, edges
@pytest.mark.parametrize("center", CENTERS, ids=["wall_street", "equator", "south_63"])
def test_box_covers_region_and_is_tight(center):
    region = HapsRegion(center)
    lo, hi = region.box_enu_m
    az = np.linspace(0.0, 360.0, 3601)
    edges = np.concatenate(
        [
            region.edge_point_enu_m(az, region.alt_min_m),
            region.edge_point_enu_m(az, region.alt_max_m),
        ]
    )
    pts = np.concatenate([edges, region.sample(np.random.default_rng(1), 50_000)])
    assert np.all(pts >= lo) and np.all(pts <= hi)
    # Tight: the extremes are attained to within the 1 cm margin (+ azimuth sampling).
    rho = np.hypot(edges[:, 0], edges[:, 1])
    assert hi[0] - rho.max() < 0.05
    assert edges[:, 2].min() - lo[2] < 0.05
    assert hi[2] == pytest.approx(region.alt_max_m - center[2] + 0.01, abs=1e-9)
    np.testing.assert_allclose(lo[:2], -hi[:2])


def _ground_distance_m(region: HapsRegion, enu: np.ndarray) -> np.ndarray:
    """Surface distance from p_c to the sub-point of ``enu``: WGS-84 chord turned into an arc.

    The chord-to-arc correction uses R = 6371 km; at ~100 km its error is below 1 m.
    """
    sub = region.to_lla(enu)
    sub[..., 2] = 0.0
    foot = np.array([*region.center_lla[:2], 0.0])
    chord = np.linalg.norm(geodesy.lla_to_ecef(sub) - geodesy.lla_to_ecef(foot), axis=-1)
    return 2 * 6_371_000.0 * np.arcsin(chord / (2 * 6_371_000.0))


@pytest.mark.parametrize(
    ("alt_m", "ground_km", "flat_km"),
    [(18_000.0, 97.6, 102.1), (20_000.0, 107.9, 113.4), (22_000.0, 118.1, 124.8)],
)
def test_edge_ground_distance_matches_spherical_formula(region, alt_m, ground_km, flat_km):
    """The 10 deg limit lies 97.6 / 107.9 / 118.1 km away on a sphere of R = 6371 km (§7).

    The WGS-84 normal radius of curvature at 40.7 N varies with azimuth between 6363 km
    (north-south) and 6388 km (east-west), which moves the edge by a few tens of metres; a
    flat-Earth model would be 4.5-6.7 km off.
    """
    az = np.linspace(0.0, 360.0, 73)
    edge = region.edge_point_enu_m(az, alt_m)
    np.testing.assert_allclose(region.altitude_m(edge), alt_m, atol=1e-3)
    np.testing.assert_allclose(region.elevation_deg(edge), 10.0, atol=1e-9)
    ground = _ground_distance_m(region, edge) / 1000.0
    assert np.all(np.abs(ground - ground_km) < 0.1)
    assert np.all(np.abs(ground - flat_km) > 4.0)
    # The ellipsoid's azimuth dependence is real but small; north-south is the nearest.
    assert 0.005 < ground.max() - ground.min() < 0.1
    assert ground[0] == pytest.approx(ground.min(), abs=1e-3)


# ----------------------------------------------------------------------------- projection
def test_projection_hand_cases(region):
    hc = WALL_STREET[2]
    # Below / above p_c on the up axis: straight up/down to the altitude shells.
    np.testing.assert_allclose(
        region.project(np.array([0.0, 0.0, 0.0])), [0.0, 0.0, 18_000.0 - hc], atol=1e-6
    )
    np.testing.assert_allclose(
        region.project(np.array([0.0, 0.0, 30_000.0])), [0.0, 0.0, 22_000.0 - hc], atol=1e-6
    )
    # 110 km out at azimuth 30 deg, 5 km up (below the cone): onto the cone face, along its
    # normal, keeping the azimuth.
    az = np.radians(30.0)
    q = np.array([110e3 * np.sin(az), 110e3 * np.cos(az), 5e3])
    p = region.project(q)
    assert abs(region.elevation_deg(p) - 10.0) < 1e-9
    assert 18_000.0 < region.altitude_m(p) < 22_000.0
    generator = p / np.linalg.norm(p)
    assert abs(np.dot(q - p, generator)) < 1e-6 * np.linalg.norm(q - p)
    assert abs(np.arctan2(p[0], p[1]) - np.arctan2(q[0], q[1])) < 1e-12


@pytest.mark.parametrize("center", CENTERS, ids=["wall_street", "equator", "south_63"])
def test_projection_identity_feasible_idempotent(center):
    region = HapsRegion(center)
    rng = np.random.default_rng(11)
    inside = region.sample(rng, 2_000)
    np.testing.assert_array_equal(region.project(inside), inside)
    q = _outside_queries(region, rng, 2_000)
    p = region.project(q)
    assert region.contains(p, tol_m=1e-6).all()
    np.testing.assert_array_equal(region.project(p), p)
    # Broadcast over leading axes.
    np.testing.assert_array_equal(region.project(q[:12].reshape(3, 4, 3)), p[:12].reshape(3, 4, 3))


def _edge_range_bisection(center: np.ndarray, az: np.ndarray, alt_m: float) -> np.ndarray:
    """Slant range to the 10 deg cone edge at ``alt_m``: plain bisection on the geodetic height.

    Independent of HapsRegion's Newton solver; 60 halvings of [50, 200] km -> ~1e-13 m.
    """
    s, c = np.sin(np.radians(10.0)), np.cos(np.radians(10.0))
    d = np.stack([c * np.sin(az), c * np.cos(az), np.full_like(az, s)], -1)
    lo, hi = np.full(az.shape, 50e3), np.full(az.shape, 200e3)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        below = geodesy.enu_to_lla(mid[:, None] * d, center)[:, 2] < alt_m
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def _boundary_samples(region: HapsRegion, rng: np.random.Generator, n: int) -> np.ndarray:
    """Points on every boundary piece of S, built independently of HapsRegion.project.

    Edge ranges come from bisection on the geodetic altitude along the cone ray (not the
    region's Newton solver); shell points from random latitude/longitude at the shell height.
    """
    s, c = np.sin(np.radians(10.0)), np.cos(np.radians(10.0))
    center = region.center_lla

    def ray(az: np.ndarray) -> np.ndarray:
        return np.stack([c * np.sin(az), c * np.cos(az), np.full_like(az, s)], -1)

    out = []
    # Edge curves: dense in azimuth (n points each, ~750 km / n spacing at the upper edge).
    for alt in (region.alt_min_m, region.alt_max_m):
        az = rng.uniform(0.0, 2 * np.pi, n)
        out.append(_edge_range_bisection(center, az, alt)[:, None] * ray(az))
    # Cone band: random azimuth, slant range between the two edge ranges.
    az = rng.uniform(0.0, 2 * np.pi, n // 2)
    t_lo = _edge_range_bisection(center, az, region.alt_min_m)
    t_hi = _edge_range_bisection(center, az, region.alt_max_m)
    t = t_lo + rng.random(len(az)) * (t_hi - t_lo)
    out.append(t[:, None] * ray(az))
    # Shell caps: random lat/lon near p_c at the shell heights, kept inside the cone.
    lat = center[0] + rng.uniform(-1.2, 1.2, 4 * n)
    lon = center[1] + rng.uniform(-1.6, 1.6, 4 * n) / np.cos(np.radians(center[0]))
    alt = np.where(rng.random(4 * n) < 0.5, region.alt_min_m, region.alt_max_m)
    cap = geodesy.lla_to_enu(np.stack([lat, lon, alt], -1), center)
    cap = cap[region.elevation_deg(cap) >= 10.0]
    out.append(cap)
    return np.concatenate(out)


def test_projection_no_farther_than_any_dense_feasible_point(region):
    """100k uniform + ~140k boundary points of S: none is nearer than the projection.

    The projection is exact to ~1e-4 m (see the SLSQP test), hence the 1 mm slack. Each edge
    curve is sampled every ~15 m, so an edge point taken at the query's own azimuth (which on
    the ellipsoid costs up to ~5 mm of distance) would fail this test.
    """
    rng = np.random.default_rng(5)
    feasible = np.concatenate([region.sample(rng, 100_000), _boundary_samples(region, rng, 50_000)])
    assert region.contains(feasible, tol_m=1e-6).all()
    tree = cKDTree(feasible)
    q = _outside_queries(region, rng, 3_000)
    p = region.project(q)
    d_proj = np.linalg.norm(p - q, axis=1)
    d_best, _ = tree.query(q)
    assert np.all(d_proj <= d_best + 1e-3)
    # The comparison is sharp: for many queries some sample is within 1 m of the optimum.
    assert np.mean(d_best - d_proj < 1.0) > 0.2


@pytest.mark.parametrize("center", CENTERS, ids=["wall_street", "equator", "south_63"])
def test_projection_matches_constrained_minimiser(center):
    """SLSQP on min |x - q|^2 s.t. the true constraints never beats the projection (< 0.1 mm)."""
    region = HapsRegion(center)
    rng = np.random.default_rng(2)
    q_all = _outside_queries(region, rng, 12)
    p_all = region.project(q_all)
    s, c = np.sin(np.radians(10.0)), np.cos(np.radians(10.0))
    rot_c = geodesy.enu_rotation(center[0], center[1])

    def height_km(x_km):
        return region.altitude_m(x_km * 1e3) / 1e3

    def height_grad(x_km):
        lat, lon = np.radians(region.to_lla(x_km * 1e3)[:2])
        up = np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
        return rot_c @ up  # gradient of the geodetic height = ellipsoid normal

    def cone(x_km):
        return x_km[2] * c - np.hypot(x_km[0], x_km[1]) * s

    def cone_grad(x_km):
        rho = max(np.hypot(x_km[0], x_km[1]), 1e-12)
        return np.array([-s * x_km[0] / rho, -s * x_km[1] / rho, c])

    lo_km, hi_km = region.alt_min_m / 1e3, region.alt_max_m / 1e3
    cons = [
        {"type": "ineq", "fun": lambda x: height_km(x) - lo_km, "jac": height_grad},
        {"type": "ineq", "fun": lambda x: hi_km - height_km(x), "jac": lambda x: -height_grad(x)},
        {"type": "ineq", "fun": cone, "jac": cone_grad},
    ]
    checked = 0
    for q, p in zip(q_all, p_all, strict=True):
        d_proj = np.linalg.norm(p - q)
        q_km = q / 1e3
        for x0 in (p + rng.normal(size=3) * 300.0, region.sample(rng, 1)[0]):
            res = minimize(
                lambda x, q_km=q_km: np.sum((x - q_km) ** 2),
                x0 / 1e3,
                jac=lambda x, q_km=q_km: 2 * (x - q_km),
                method="SLSQP",
                constraints=cons,
                options={"ftol": 1e-15, "maxiter": 500},
            )
            x = res.x * 1e3
            if region.contains(x, tol_m=1e-5):
                checked += 1
                assert d_proj <= np.linalg.norm(x - q) + 1e-4
    assert checked >= len(q_all)


def test_inputs_are_stored_as_floats_and_refusals_are_exact_sentences():
    region = HapsRegion([[40, -74, 0]], alt_min_m=18_000, alt_max_m=22_000, min_elevation_deg=10)
    assert region.center_lla.shape == (3,) and region.center_lla.dtype == np.float64
    for value in (region.alt_min_m, region.alt_max_m, region.min_elevation_deg):
        assert type(value) is float
    assert region == HapsRegion(np.array([40.0, -74.0, 0.0]))
    # equal regions hash alike, different ones (almost surely) not
    others = [HapsRegion([40.0, -74.0, 0.0], alt_max_m=h) for h in (21_000.0, 23_000.0)]
    assert len({hash(region), *map(hash, others)}) == 3
    cases = [
        (([40.0, -74.0],), "center_lla must be three finite numbers (deg, deg, m)"),
        (([40.0, np.nan, 0.0],), "center_lla must be three finite numbers (deg, deg, m)"),
    ]
    for lat in (-90.0, 90.0, -90.5, 90.5):
        cases.append(
            (([lat, 0.0, 0.0],), "center latitude must lie strictly between -90 and 90 deg")
        )
    for args, message in cases:
        with pytest.raises(ValueError) as info:
            HapsRegion(*args)
        assert str(info.value) == message
    HapsRegion([89.99, 0.0, 0.0])  # just inside both poles
    HapsRegion([-89.99, 0.0, 0.0])


def test_sample_of_no_points_and_a_negative_count():
    region = HapsRegion([40.7, -74.0, 0.0])
    empty = region.sample(np.random.default_rng(0), 0)
    assert empty.shape == (0, 3) and empty.dtype == np.float64
    with pytest.raises(ValueError) as info:
        region.sample(np.random.default_rng(0), -1)
    assert str(info.value) == "n must be non-negative"


def test_refusals_at_the_limits_of_the_altitude_band_and_the_elevation():
    """Equal band limits, a centre at the lower limit and a 90 deg mask are refused; a
    half-degree mask is a valid region (paper eq. (2c) needs only 0 < theta_min < 90 deg)."""
    band = "need center height < alt_min_m < alt_max_m"
    elevation = "min_elevation_deg must lie strictly between 0 and 90"
    cases = [
        ({"alt_min_m": 20_000.0, "alt_max_m": 20_000.0}, [40.0, -74.0, 0.0], band),
        ({"alt_min_m": 18_000.0}, [40.0, -74.0, 18_000.0], band),
        ({"min_elevation_deg": 0.0}, [40.0, -74.0, 0.0], elevation),
        ({"min_elevation_deg": 90.0}, [40.0, -74.0, 0.0], elevation),
        ({"min_elevation_deg": 90.5}, [40.0, -74.0, 0.0], elevation),
    ]
    for kwargs, center, message in cases:
        with pytest.raises(ValueError) as info:
            HapsRegion(center, **kwargs)
        assert str(info.value) == message
    low = HapsRegion([40.0, -74.0, 0.0], min_elevation_deg=0.5)
    assert low.elevation_deg(low.edge_point_enu_m(0.0, 20_000.0)) == pytest.approx(0.5, abs=1e-9)
    HapsRegion([40.0, -74.0, 17_999.0])  # a centre just below the band


def test_contains_default_tolerance_is_one_millimetre(region):
    """Straight above p_c the ENU up coordinate is the geodetic height (theory §7)."""
    hc = WALL_STREET[2]
    top = 22_000.0 - hc
    assert region.contains(np.array([0.0, 0.0, top + 0.5e-3])).item()
    assert not region.contains(np.array([0.0, 0.0, top + 0.5])).item()
    assert region.contains(np.array([0.0, 0.0, top + 0.5]), tol_m=1.0).item()


def test_projection_of_integer_queries_and_of_feasible_batches_keeps_floats_and_shape(region):
    q_int = np.array([[110_000, 0, 5_000], [0, 0, 30_000]])
    p = region.project(q_int)
    assert p.dtype == np.float64
    np.testing.assert_array_equal(p, region.project(q_int.astype(float)))
    assert abs(region.elevation_deg(p[0]) - 10.0) < 1e-9  # onto the cone face, not truncated
    inside = region.sample(np.random.default_rng(4), 12).reshape(3, 4, 3)
    np.testing.assert_array_equal(region.project(inside), inside)
    assert region.project(np.array([0, 0, 20_000])).dtype == np.float64


def test_sampler_over_several_rounds_of_a_thin_steep_region():
    """A 0.1 m altitude band under an 80 deg mask fills only ~10 % of its box, so rejection
    sampling needs several rounds; every point must lie in the band exactly (no tolerance),
    all ``n`` are returned, and the altitude is uniform over the band (the cone widens by
    only 2e-5 of its radius across 0.1 m)."""
    thin = HapsRegion([40.0, -74.0, 0.0], 20_000.0, 20_000.1, 80.0)
    lo, hi = thin.box_enu_m
    box = lo + np.random.default_rng(9).random((20_000, 3)) * (hi - lo)
    assert np.mean(thin.contains(box, tol_m=0.0)) < 0.3  # one round cannot give n points
    pts = thin.sample(np.random.default_rng(3), 5_000)
    assert pts.shape == (5_000, 3)
    assert len(np.unique(pts, axis=0)) == 5_000
    assert thin.contains(pts, tol_m=0.0).all()
    h = thin.altitude_m(pts)
    assert h.min() >= 20_000.0 and h.max() <= 20_000.1
    # uniform on [0, 0.1] m: mean 0.05, standard error 0.1 / sqrt(12 n)
    assert abs(np.mean(h - 20_000.0) - 0.05) < 4 * 0.1 / np.sqrt(12 * 5_000)
    assert np.all(thin.elevation_deg(pts) >= 80.0 - 1e-9)


def test_projection_refines_the_lower_edge_when_only_the_far_shell_is_valid(region):
    """Queries 2 km below and 100 m outside the lower edge curve: the ``h_min`` shell point
    above them is outside the cone, the ``h_max`` one is inside but 4 km farther, and the
    nearest point of S is on the edge curve, a few centimetres in azimuth from the query's
    own (the edge is not a circle on the ellipsoid). Checked against an independent nearest
    edge point: bisection edge ranges on a 1e-6 rad azimuth grid and a parabola through the
    three grid points nearest to the minimum of the squared distance."""
    az_deg = np.linspace(0.0, 360.0, 24, endpoint=False) + 7.5
    edge = region.edge_point_enu_m(az_deg, 18_000.0)
    radial = edge * np.array([1.0, 1.0, 0.0])
    radial /= np.linalg.norm(radial, axis=1)[:, None]
    q = edge + 100.0 * radial - np.array([0.0, 0.0, 2_000.0])
    p = region.project(q)
    k = np.arange(-200, 201)
    az_q = np.arctan2(q[:, 0], q[:, 1])
    grid = (az_q[:, None] + 1e-6 * k[None, :]).reshape(-1)
    s, c = np.sin(np.radians(10.0)), np.cos(np.radians(10.0))

    def ray(az):
        return np.stack([c * np.sin(az), c * np.cos(az), np.full_like(az, s)], -1)

    pts = _edge_range_bisection(WALL_STREET, grid, 18_000.0)[:, None] * ray(grid)
    phi = np.sum((pts.reshape(len(q), len(k), 3) - q[:, None, :]) ** 2, axis=-1)
    i = np.argmin(phi, axis=1)
    assert np.all((i > 0) & (i < len(k) - 1))  # the minimum lies inside the grid
    rows = np.arange(len(q))
    f0, f1, f2 = phi[rows, i - 1], phi[rows, i], phi[rows, i + 1]
    az_best = az_q + 1e-6 * (k[i] + 0.5 * (f0 - f2) / (f0 - 2.0 * f1 + f2))
    nearest = _edge_range_bisection(WALL_STREET, az_best, 18_000.0)[:, None] * ray(az_best)
    np.testing.assert_allclose(p, nearest, atol=2e-3)
    shift = np.linalg.norm(nearest - region.edge_point_enu_m(np.degrees(az_q), 18_000.0), axis=1)
    assert shift.max() > 0.02  # the query's own azimuth would be centimetres off
