"""ITU-R P.1410 synthetic cities and their LOS probability against elevation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from scipy import stats

from hapsplan import build, cli
from hapsplan.city import City, load_itu_p1410
from hapsplan.config import ITU_P1410_ENVIRONMENTS, ConfigError, load_config, parse_config
from hapsplan.morphology import (
    CHECK_ELEVATIONS_DEG,
    ENVIRONMENTS,
    MIN_BUILDING_HEIGHT_M,
    al_hourani_los_probability,
    environment,
    itu_p1410_city,
    itu_p1410_footprints,
    los_curves,
    los_footprints_exact,
    los_raytraced,
    los_survey,
    p1410_los_probability,
    stratified_azimuths_deg,
    street_receivers,
)
from hapsplan.visibility import GRAZE_TOLERANCE_M

ORIGIN = (40.7066, -74.0098, 0.0)
NAMES = list(ENVIRONMENTS)


# ------------------------------------------------------------------ environments


def test_environment_table_is_the_published_one():
    # ITU-R P.1410 parameter sets and sigmoid (a, b) of Al-Hourani et al. (2014).
    table = {
        name: (e.alpha, e.beta_per_km2, e.gamma_m, e.sigmoid_a, e.sigmoid_b)
        for name, e in ENVIRONMENTS.items()
    }
    assert table == {
        "suburban": (0.1, 750.0, 8.0, 4.88, 0.43),
        "urban": (0.3, 500.0, 15.0, 9.61, 0.16),
        "dense-urban": (0.5, 300.0, 20.0, 12.08, 0.11),
        "high-rise-urban": (0.5, 300.0, 50.0, 27.23, 0.08),
    }


def test_grid_geometry_of_dense_urban():
    e = environment("dense-urban")
    assert e.pitch_m == pytest.approx(1000.0 / math.sqrt(300.0))  # 57.735 m
    assert e.building_width_m == pytest.approx(40.8248, abs=1e-4)
    assert e.street_width_m == pytest.approx(16.9102, abs=1e-4)
    assert e.building_width_m**2 / e.pitch_m**2 == pytest.approx(e.alpha)


@pytest.mark.parametrize("bad", ["dense urban", "Urban", "", None, 3])
def test_unknown_environment_is_one_sentence_naming_the_valid_ones(bad):
    with pytest.raises(ValueError) as exc:
        itu_p1410_city(bad, extent_m=500.0, seed=0, origin_lla=ORIGIN)
    msg = str(exc.value)
    assert "\n" not in msg and ". " not in msg, msg
    for name in NAMES:
        assert name in msg


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"extent_m": 10.0}, "extent_m"),
        ({"extent_m": float("nan")}, "extent_m"),
        ({"extent_m": 1e6}, "extent_m"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
    ],
)
def test_bad_extent_or_seed_is_one_sentence(kwargs, word):
    args = {"extent_m": 500.0, "seed": 0, "origin_lla": ORIGIN} | kwargs
    with pytest.raises(ValueError) as exc:
        itu_p1410_city("urban", **args)
    msg = str(exc.value)
    assert word in msg and "\n" not in msg and ". " not in msg, msg


# ------------------------------------------------------------------ generated city


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("extent_m", [600.0, 1000.0])
def test_city_has_the_environments_alpha_and_beta(name, extent_m):
    env = ENVIRONMENTS[name]
    city = itu_p1410_city(name, extent_m=extent_m, seed=1, origin_lla=ORIGIN)
    assert isinstance(city, City) and city.prismatic
    fps = np.asarray(city.footprints_enu_m, dtype=object)
    n = round(math.sqrt(len(fps)))
    assert n * n == len(fps) == city.n_buildings
    side = n * env.pitch_m
    assert abs(side - extent_m) <= 0.5 * env.pitch_m
    # Over the model's own n x n cells: alpha and beta exactly.
    cells = shapely.box(-side / 2, -side / 2, side / 2, side / 2)
    assert shapely.area(city.footprint_union) / cells.area == pytest.approx(env.alpha, rel=1e-9)
    assert len(fps) / (side / 1000.0) ** 2 == pytest.approx(env.beta_per_km2, rel=1e-9)
    assert shapely.contains(cells, city.footprint_union)
    # Over the nominal extent: within the boundary effect of a partial row of cells,
    # |ratio - 1| <= pitch / extent (the square side is within half a pitch of the extent).
    area = shapely.box(-extent_m / 2, -extent_m / 2, extent_m / 2, extent_m / 2)
    tol = env.pitch_m / extent_m
    built = shapely.area(shapely.intersection(city.footprint_union, area)) / area.area
    assert abs(built / env.alpha - 1.0) <= tol
    centres = shapely.centroid(fps)
    count = int(np.count_nonzero(shapely.contains(area, centres)))
    assert abs(count / (extent_m / 1000.0) ** 2 / env.beta_per_km2 - 1.0) <= tol
    # Square buildings of width W with streets of width S between them.
    bounds = shapely.bounds(fps)
    np.testing.assert_allclose(bounds[:, 2] - bounds[:, 0], env.building_width_m, rtol=1e-12)
    xs = np.sort(bounds[:, 0]).reshape(n, n)[:, 0]  # one west wall per column
    np.testing.assert_allclose(np.diff(xs), env.pitch_m, rtol=1e-9)
    np.testing.assert_allclose(np.diff(xs) - env.building_width_m, env.street_width_m, rtol=1e-9)
    np.testing.assert_array_equal(city.base_m, 0.0)


@pytest.mark.parametrize("name", NAMES)
def test_heights_follow_the_rayleigh_distribution(name):
    env = ENVIRONMENTS[name]
    city = itu_p1410_city(name, extent_m=1500.0, seed=7, origin_lla=ORIGIN)
    h = city.heights_m
    assert len(h) >= 500
    assert np.all(h >= MIN_BUILDING_HEIGHT_M)
    assert stats.kstest(h, stats.rayleigh(scale=env.gamma_m).cdf).pvalue > 0.01
    # ... and the test has power: a 15 % wrong scale is rejected.
    assert stats.kstest(h, stats.rayleigh(scale=1.15 * env.gamma_m).cdf).pvalue < 0.01
    se = env.gamma_m * math.sqrt((4.0 - math.pi) / 2.0) / math.sqrt(len(h))
    assert abs(h.mean() - env.gamma_m * math.sqrt(math.pi / 2.0)) < 4.0 * se
    # The city's roofs are these heights.
    assert city.bounds_enu_m[1, 2] == pytest.approx(h.max())


def test_same_seed_same_city_other_seed_other_heights():
    a = itu_p1410_city("urban", extent_m=500.0, seed=3, origin_lla=ORIGIN)
    b = itu_p1410_city("urban", extent_m=500.0, seed=3, origin_lla=ORIGIN)
    c = itu_p1410_city("urban", extent_m=500.0, seed=4, origin_lla=ORIGIN)
    np.testing.assert_array_equal(a.heights_m, b.heights_m)
    np.testing.assert_array_equal(a.vertices_enu_m, b.vertices_enu_m)
    np.testing.assert_array_equal(a.faces, b.faces)
    assert a.source == b.source and "itu-p1410:urban" in a.source
    assert not np.array_equal(a.heights_m, c.heights_m)
    np.testing.assert_array_equal(
        shapely.get_coordinates(np.asarray(a.footprints_enu_m)),
        shapely.get_coordinates(np.asarray(c.footprints_enu_m)),
    )


def test_city_is_the_extrusion_of_the_footprint_set():
    fs = itu_p1410_footprints("high-rise-urban", extent_m=400.0, seed=9, origin_lla=ORIGIN)
    city = itu_p1410_city("high-rise-urban", extent_m=400.0, seed=9, origin_lla=ORIGIN)
    direct = City.from_footprint_set(fs)
    np.testing.assert_array_equal(city.vertices_enu_m, direct.vertices_enu_m)
    np.testing.assert_array_equal(city.heights_m, fs.heights_m)
    np.testing.assert_array_equal(fs.base_m, 0.0)
    assert len(fs.footprints_enu_m) == fs.load_report.loaded == city.n_buildings
    np.testing.assert_array_equal(city.origin_lla, ORIGIN)


def test_street_receivers_are_in_the_streets_of_the_square():
    city = itu_p1410_city("dense-urban", extent_m=800.0, seed=0, origin_lla=ORIGIN)
    rx = street_receivers(city, 300, roi_half_width_m=150.0, seed=2)
    assert rx.shape == (300, 3)
    assert np.all(np.abs(rx[:, :2]) <= 150.0)
    np.testing.assert_array_equal(rx[:, 2], 1.5)
    d = shapely.distance(city.footprint_union, shapely.points(rx[:, :2]))
    assert np.all(d >= 2.0)
    # Uniform over the street area: the street fraction of the square is 1 - alpha, and
    # receivers spread over both street directions.
    np.testing.assert_array_equal(rx, street_receivers(city, 300, roi_half_width_m=150.0, seed=2))


def test_stratified_azimuths_are_shifted_grids():
    az = stratified_azimuths_deg(5, 8, seed=1)
    assert az.shape == (5, 8)
    assert np.all((az >= 0.0) & (az < 360.0))
    np.testing.assert_allclose(np.diff(az, axis=1), 45.0)
    assert len(np.unique(az[:, 0])) == 5


# ------------------------------------------------------------------ LOS against elevation


def test_both_ray_computations_match_a_hand_case():
    # One 10 m x 10 m building, 10 m tall, its west wall 10 m east of the receiver. With the
    # grazing rule it is the box [10.01, 19.99] x [-4.99, 4.99], 9.99 m tall.
    tol = GRAZE_TOLERANCE_M
    city = City.from_footprints([shapely.box(10.0, -5.0, 20.0, 5.0)], [10.0], ORIGIN)
    rx = np.array([[0.0, 0.0, 1.5]])
    edge = math.degrees(math.atan((10.0 - 2 * tol - 1.5) / (10.0 + tol)))  # 40.30 deg
    el = np.array([20.0, edge - 0.05, edge + 0.05, 60.0])
    slant = math.degrees(math.atan2(4.9, 10.0))  # towards (10, -4.9), inside the west wall
    az = np.array([90.0, 0.0, 270.0, 90.0 + slant])
    # Horizontal distance to the (eroded) west wall along each azimuth; north/west: none.
    wall = np.array([10.0 + tol, np.inf, np.inf, (10.0 + tol) * math.hypot(10.0, 4.9) / 10.0])
    ray_up = 1.5 + wall[None, :] * np.tan(np.radians(el))[:, None]
    expect = (ray_up >= 10.0 - tol)[None]
    assert expect[0, :, 0].tolist() == [False, False, True, True]
    assert expect[0, :, 3].tolist() == [False, True, True, True]
    np.testing.assert_array_equal(los_footprints_exact(city, rx, az, el), expect)
    np.testing.assert_array_equal(los_raytraced(city, rx, az, el), expect)


@pytest.mark.parametrize("name", NAMES)
def test_raytraced_los_equals_the_exact_footprint_computation(name):
    city = itu_p1410_city(name, extent_m=700.0, seed=5, origin_lla=ORIGIN)
    rx = street_receivers(city, 25, roi_half_width_m=60.0, seed=5)
    az = stratified_azimuths_deg(25, 24, seed=5)
    el = np.array([10.0, 20.0, 35.0, 50.0, 70.0, 90.0])
    ray = los_raytraced(city, rx, az, el)
    exact = los_footprints_exact(city, rx, az, el)
    assert ray.shape == exact.shape == (25, 6, 24)
    np.testing.assert_array_equal(ray, exact)
    p = ray.mean(axis=(0, 2))
    assert np.any((p > 0.05) & (p < 0.95))  # a real mix of LOS and NLOS rays
    assert np.all(np.diff(p) >= -0.02)  # higher is clearer, up to sampling noise
    assert p[-1] == 1.0  # straight up from a street


def test_exact_footprint_computation_rejects_sloped_ground():
    city = City.from_footprints(
        [shapely.box(0, 0, 5, 5), shapely.box(10, 0, 15, 5)], [5.0, 5.0], ORIGIN, base_m=[0, 1]
    )
    with pytest.raises(ValueError, match="flat ground"):
        los_footprints_exact(city, [[-5.0, 0.0, 1.5]], [90.0], [30.0])


def test_p1410_limit_matches_a_hand_computation_for_dense_urban_at_45_deg():
    # D = 1000 / sqrt(0.5 * 300) = 81.65 m; crossed buildings at D/2, 3D/2, ...
    d = 1000.0 / math.sqrt(150.0)
    expect = math.prod(1.0 - math.exp(-((1.5 + (k + 0.5) * d) ** 2) / 800.0) for k in range(10))
    assert expect == pytest.approx(0.8934, abs=1e-4)
    assert p1410_los_probability([45.0], "dense-urban")[0] == pytest.approx(expect, rel=1e-12)


def _p1410_literal(r_m, h_tx, h_rx, alpha, beta, gamma):
    """ITU-R P.1410 building blockage written out term by term, one path at a time."""
    n = math.floor(r_m / 1000.0 * math.sqrt(alpha * beta))
    p = 1.0
    for i in range(n):
        d_i = (i + 0.5) * r_m / n
        h_i = h_tx - d_i * (h_tx - h_rx) / r_m
        p *= 1.0 - math.exp(-(h_i**2) / (2.0 * gamma**2))
    return p


@pytest.mark.parametrize("name", NAMES)
def test_p1410_finite_transmitter_matches_the_literal_formula(name):
    env = ENVIRONMENTS[name]
    el = np.array([5.0, 15.0, 30.0, 45.0, 60.0, 89.0])
    got = p1410_los_probability(el, name, rx_height_m=1.5, tx_height_m=300.0)
    for e, g in zip(el, got, strict=True):
        r = (300.0 - 1.5) / math.tan(math.radians(e))
        lit = _p1410_literal(r, 300.0, 1.5, env.alpha, env.beta_per_km2, env.gamma_m)
        assert g == pytest.approx(lit, rel=1e-12, abs=1e-300)


@pytest.mark.parametrize("name", NAMES)
def test_p1410_limit_is_the_far_transmitter_limit(name):
    el = np.array([10.0, 20.0, 40.0, 60.0, 80.0])
    far = p1410_los_probability(el, name, tx_height_m=2.0e6)
    lim = p1410_los_probability(el, name)
    np.testing.assert_allclose(far, lim, atol=2e-4)
    assert np.all(np.diff(lim) >= 0) and np.all((lim > 0) & (lim <= 1))
    assert np.all(np.diff(lim)[lim[:-1] < 0.999] > 0)


def test_p1410_monte_carlo_over_rayleigh_buildings():
    # Draw the crossed buildings' heights and count clear rays: the product is their law.
    env = ENVIRONMENTS["urban"]
    rng = np.random.default_rng(11)
    d = env.crossing_spacing_m
    h_ray = 1.5 + (np.arange(60) + 0.5) * d * math.tan(math.radians(25.0))
    heights = rng.rayleigh(env.gamma_m, size=(200_000, 60))
    clear = np.all(heights < h_ray, axis=1).mean()
    p = p1410_los_probability([25.0], "urban")[0]
    assert abs(clear - p) < 4.0 * math.sqrt(p * (1 - p) / 200_000)


def test_al_hourani_sigmoid_values():
    for name, e in ENVIRONMENTS.items():
        # At theta = a the sigmoid is 1 / (1 + a).
        assert al_hourani_los_probability(e.sigmoid_a, name) == pytest.approx(1 / (1 + e.sigmoid_a))
    # Urban at 45 deg: 1 / (1 + 9.61 exp(-0.16 * 35.39)) = 0.96769.
    assert al_hourani_los_probability([45.0], "urban")[0] == pytest.approx(0.96769, abs=1e-5)
    p = al_hourani_los_probability(np.arange(1.0, 90.0), "high-rise-urban")
    assert np.all(np.diff(p) > 0)


def test_los_curves_returns_the_four_curves():
    c = los_curves(
        "dense-urban",
        [20.0, 45.0, 70.0],
        extent_m=700.0,
        n_receivers=20,
        n_azimuths=12,
        roi_half_width_m=60.0,
    )
    assert c.environment == "dense-urban" and c.n_rays_per_elevation == 240
    assert c.rays_disagreeing == 0
    np.testing.assert_array_equal(c.raytraced, c.footprints_exact)
    np.testing.assert_allclose(c.p1410, p1410_los_probability([20.0, 45.0, 70.0], "dense-urban"))
    np.testing.assert_allclose(
        c.al_hourani, al_hourani_los_probability([20.0, 45.0, 70.0], "dense-urban")
    )
    # The street the receiver stands in: ray tracing is far below the analytic model.
    assert c.raytraced[1] < c.p1410[1] - 0.2


def test_los_survey_is_los_curves_over_seeds_on_a_fine_grid():
    kwargs = {"extent_m": 700.0, "n_receivers": 15, "n_azimuths": 12, "roi_half_width_m": 60.0}
    check = [20.0, 45.0, 70.0]
    sv = los_survey(
        "urban",
        seeds=(3, 4),
        elevation_deg=[10.0, 20.0, 45.0, 70.0, 85.0],
        check_elevation_deg=check,
        **kwargs,
    )
    assert sv.seeds == (3, 4) and sv.raytraced.shape == (2, 5) and sv.check_exact.shape == (2, 3)
    assert sv.rays_disagreeing == 0 and sv.n_rays_per_elevation == 180
    for row, seed in enumerate(sv.seeds):
        # The same city, receivers and azimuths as los_curves draws for that seed.
        c = los_curves("urban", check, seed=seed, **kwargs)
        np.testing.assert_array_equal(sv.check_raytraced[row], c.raytraced)
        np.testing.assert_array_equal(sv.check_exact[row], c.footprints_exact)
        np.testing.assert_array_equal(sv.raytraced[row, [1, 2, 3]], c.raytraced)
    assert not np.array_equal(sv.raytraced[0], sv.raytraced[1])
    np.testing.assert_allclose(sv.p1410, p1410_los_probability(sv.elevation_deg, "urban"))
    np.testing.assert_allclose(sv.al_hourani, al_hourani_los_probability(sv.elevation_deg, "urban"))
    assert CHECK_ELEVATIONS_DEG == (15.0, 30.0, 45.0, 60.0, 75.0)


# ------------------------------------------------------------------ City.itu_p1410 and [city]


def _toml(tmp_path, city: dict, receivers: int = 30) -> str:
    lines = ["[city]"]
    for key, value in city.items():
        lines.append(f"{key} = {value!r}".replace("'", '"'))
    lines += ["[receivers]", f"count = {receivers}"]
    path = tmp_path / "city.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_the_schema_lists_the_loaders_environments():
    assert ITU_P1410_ENVIRONMENTS == tuple(ENVIRONMENTS)


def test_classmethod_is_the_loader_extruded_and_the_old_name():
    city = City.itu_p1410("urban", extent_m=500.0, seed=4, origin_lla=ORIGIN)
    direct = City.from_footprint_set(load_itu_p1410("urban", extent_m=500.0, seed=4))
    old = itu_p1410_city("urban", extent_m=500.0, seed=4, origin_lla=ORIGIN)
    for other in (direct, old):
        np.testing.assert_array_equal(city.vertices_enu_m, other.vertices_enu_m)
        np.testing.assert_array_equal(city.faces, other.faces)
        np.testing.assert_array_equal(city.heights_m, other.heights_m)
        assert city.source == other.source
    assert itu_p1410_footprints is load_itu_p1410
    # Defaults of the contract: a 1 km square, seed 0, the Wall Street origin.
    default = City.itu_p1410("dense-urban")
    assert default.n_buildings == 17 * 17  # round(1000 / 57.735) = 17 cells a side
    np.testing.assert_array_equal(default.origin_lla, ORIGIN)
    np.testing.assert_array_equal(
        default.heights_m, City.itu_p1410("dense-urban", extent_m=1000.0, seed=0).heights_m
    )


@pytest.mark.parametrize(
    ("keys", "kwargs"),
    [
        ({}, {}),
        ({"seed": 7, "extent_m": 600.0}, {"seed": 7, "extent_m": 600.0}),
        (
            {"seed": 3, "origin_lla": [48.85, 2.35, 35.0]},
            {"seed": 3, "origin_lla": (48.85, 2.35, 35.0)},
        ),
    ],
)
def test_config_source_builds_the_same_city_as_the_classmethod(tmp_path, keys, kwargs):
    config = load_config(_toml(tmp_path, {"source": "itu-p1410:high-rise-urban"} | keys))
    assert config.city.source == "itu-p1410:high-rise-urban"  # kept, not read as a file
    city = build.load_city(config.city)
    expected = City.itu_p1410("high-rise-urban", **kwargs)
    np.testing.assert_array_equal(city.vertices_enu_m, expected.vertices_enu_m)
    np.testing.assert_array_equal(city.faces, expected.faces)
    np.testing.assert_array_equal(city.heights_m, expected.heights_m)
    np.testing.assert_array_equal(city.origin_lla, expected.origin_lla)
    assert city.source == expected.source


@pytest.mark.parametrize("name", NAMES)
def test_a_scenario_on_each_environment_evaluates(tmp_path, name):
    from hapsplan.scenario import Scenario

    scenario = Scenario.from_toml(_toml(tmp_path, {"source": f"itu-p1410:{name}", "seed": 1}))
    result = scenario.evaluate()
    assert result.city.startswith(f"itu-p1410:{name} (seed 1,")
    assert np.isfinite(result.satellite_only_mean_crlb_m)
    assert result.satellite_only_mean_crlb_m > 0.0
    # Street receivers of the normal path: 30 of them, in the streets, 2 m from every wall.
    rx = scenario.receivers_enu_m
    assert rx.shape == (30, 3)
    city = scenario.city
    d = shapely.distance(city.footprint_union, shapely.points(rx[:, :2]))
    assert np.all(d >= 2.0 - 1e-9)


def test_unknown_environment_in_config_is_one_sentence_and_exit_2(tmp_path, capsys):
    path = _toml(tmp_path, {"source": "itu-p1410:downtown"})
    assert cli.main(["evaluate", "--config", path]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "downtown" in err and "city.source" in err, err
    for name in NAMES:
        assert f"itu-p1410:{name}" in err


@pytest.mark.parametrize(
    "city",
    [{"seed": 1}, {"extent_m": 500.0}, {"source": "itu-p1410:urban", "extent_m": float("inf")}],
)
def test_seed_and_extent_belong_to_an_itu_p1410_source(city):
    with pytest.raises(ConfigError) as exc:
        parse_config({"city": city})
    msg = str(exc.value)
    assert "\n" not in msg and ("seed" in msg or "extent_m" in msg), msg


def test_sweep_keeps_the_source_and_builds_one_city_per_seed(tmp_path):
    from hapsplan.sweep.plan import load_sweep
    from hapsplan.sweep.worker import _shared_scenario

    sweep_file = tmp_path / "sweep.toml"
    sweep_file.write_text(
        '[grid]\n"city.source" = ["itu-p1410:urban"]\n"city.seed" = [0, 1]\n'
        '"receivers.count" = [5]\n'
    )
    sweep = load_sweep(sweep_file)
    assert [r.config.city.source for r in sweep.runs] == ["itu-p1410:urban"] * 2
    cities = [_shared_scenario(r.config).city for r in sweep.runs]
    for city, seed in zip(cities, (0, 1), strict=True):
        np.testing.assert_array_equal(city.heights_m, City.itu_p1410("urban", seed=seed).heights_m)


def test_a_run_report_draws_the_roi_its_receivers_were_drawn_in(tmp_path, monkeypatch):
    from hapsplan import report
    from hapsplan.receivers import WALL_STREET_ROI_LLA
    from hapsplan.scenario import Scenario

    config = parse_config({"city": {"source": "itu-p1410:urban"}, "receivers": {"count": 5}})
    scenario = Scenario.from_config(config)
    seen = {}

    class Drawn(Exception):
        pass

    def capture(*args, roi_lla=None, **kwargs):
        seen["roi_lla"] = roi_lla
        raise Drawn

    monkeypatch.setattr(report.outputs, "build_figures", capture)  # where write_all finds it
    with pytest.raises(Drawn):
        report.write_all(tmp_path, scenario=scenario, summary={}, config=config)
    # The model's interior less the margin, not the Wall Street corridor.
    np.testing.assert_array_equal(seen["roi_lla"], scenario.provenance["roi_lla"])
    assert len(seen["roi_lla"]) != len(WALL_STREET_ROI_LLA) or not np.allclose(
        seen["roi_lla"], WALL_STREET_ROI_LLA
    )
