"""The ITU-R P.1410 loader by hand: grid, widths, heights, order, report and refusals.

The environment numbers are ITU-R P.1410's (alpha, beta, gamma) as Al-Hourani et al. use
them; the grid is the one ``docs/morphology.md`` §2 states: ``n = round(extent / pitch)``
cells of side ``pitch = 1000 / sqrt(beta)`` m centred on the origin, one square building of
width ``W = 1000 sqrt(alpha / beta)`` m in the middle of each. Heights are Rayleigh(gamma)
draws: ``gamma sqrt(2 E)`` for a standard exponential ``E`` is Rayleigh(gamma) distributed,
which fixes the draw of ``numpy.random.default_rng(seed)`` cell by cell.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hapsplan.city import CityError
from hapsplan.city.itu_p1410 import (
    DEFAULT_EXTENT_M,
    DEFAULT_ORIGIN_LLA,
    ENVIRONMENTS,
    MAX_EXTENT_M,
    MIN_BUILDING_HEIGHT_M,
    BuiltUpEnvironment,
    environment,
    load_itu_p1410,
)


def test_derived_lengths_of_each_environment_by_hand():
    # (pitch, W, S, mean height, crossing spacing) [m] worked out from (alpha, beta, gamma)
    expected = {
        "suburban": (36.514837, 11.547005, 24.967831, 10.026513, 115.470054),
        "urban": (44.721360, 24.494897, 20.226463, 18.799712, 81.649658),
        "dense-urban": (57.735027, 40.824829, 16.910198, 25.066283, 81.649658),
        "high-rise-urban": (57.735027, 40.824829, 16.910198, 62.665707, 81.649658),
    }
    for name, (pitch, width, street, mean_h, spacing) in expected.items():
        env = ENVIRONMENTS[name]
        got = (
            env.pitch_m,
            env.building_width_m,
            env.street_width_m,
            env.mean_height_m,
            env.crossing_spacing_m,
        )
        np.testing.assert_allclose(got, (pitch, width, street, mean_h, spacing), atol=2e-6)
    assert list(ENVIRONMENTS) == ["suburban", "urban", "dense-urban", "high-rise-urban"]
    assert DEFAULT_EXTENT_M == 1000.0 and MAX_EXTENT_M == 20_000.0
    assert MIN_BUILDING_HEIGHT_M == 1e-3
    assert DEFAULT_ORIGIN_LLA == (40.7066, -74.0098, 0.0)


def test_an_urban_city_of_200_m_cell_by_cell():
    env = ENVIRONMENTS["urban"]
    fs = load_itu_p1410("urban", extent_m=200.0, seed=3)
    pitch, width = 1000 / math.sqrt(500), 1000 * math.sqrt(0.3 / 500)
    n = 4  # 200 / 44.72 = 4.47
    side = n * pitch
    assert len(fs.footprints_enu_m) == n * n
    for k, poly in enumerate(fs.footprints_enu_m):
        row, col = divmod(k, n)  # row-major from the south-west cell
        cx, cy = -side / 2 + (col + 0.5) * pitch, -side / 2 + (row + 0.5) * pitch
        x0, y0, x1, y1 = poly.bounds
        np.testing.assert_allclose(
            [x0, y0, x1, y1],
            [cx - width / 2, cy - width / 2, cx + width / 2, cy + width / 2],
            rtol=0,
            atol=1e-9,
        )
        assert poly.area == pytest.approx(width**2, rel=1e-12)
    heights = env.gamma_m * np.sqrt(2.0 * np.random.default_rng(3).standard_exponential(n * n))
    np.testing.assert_allclose(fs.heights_m, heights, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(fs.base_m, np.zeros(n * n))
    np.testing.assert_array_equal(fs.origin_lla, [40.7066, -74.0098, 0.0])
    assert fs.source == "itu-p1410:urban (seed 3, 4x4 buildings, 178.9 m square)"
    rep = fs.load_report
    assert (rep.loaded, rep.heights_from_tag, rep.heights_from_levels, rep.heights_assumed) == (
        16,
        16,
        0,
        0,
    )
    assert rep.skipped == {} and rep.warning() is None
    assert rep.notes == (
        "alpha=0.3, beta=500/km^2, gamma=15 m; W=24.49 m, S=20.23 m; heights drawn from "
        "Rayleigh(15 m)",
    )


def test_the_cell_count_rounds_the_extent_over_the_pitch():
    pitch = ENVIRONMENTS["dense-urban"].pitch_m
    for extent, n in ((pitch, 1), (1.49 * pitch, 1), (1.51 * pitch, 2), (3.4 * pitch, 3)):
        fs = load_itu_p1410("dense-urban", extent_m=extent, seed=0)
        assert len(fs.footprints_enu_m) == n * n, extent
        assert fs.load_report.loaded == n * n
        # the model is centred on the origin: its outer walls lie half a street inside n pitch
        xs = [p.bounds[0] for p in fs.footprints_enu_m]
        street = pitch - ENVIRONMENTS["dense-urban"].building_width_m
        assert min(xs) == pytest.approx(-n * pitch / 2 + street / 2, abs=1e-9)


def test_the_height_floor_and_an_environment_object():
    tiny = BuiltUpEnvironment("tiny", 0.25, 100.0, 1e-6, 1.0, 1.0)
    assert environment(tiny) is tiny
    fs = load_itu_p1410(tiny, extent_m=300.0, seed=1)  # pitch 100 m: 3 x 3
    np.testing.assert_array_equal(fs.heights_m, np.full(9, MIN_BUILDING_HEIGHT_M))
    assert fs.source == "itu-p1410:tiny (seed 1, 3x3 buildings, 300.0 m square)"
    tall = BuiltUpEnvironment("tall", 0.25, 100.0, 30.0, 1.0, 1.0)
    h = load_itu_p1410(tall, extent_m=300.0, seed=1).heights_m
    np.testing.assert_allclose(
        h, 30.0 * np.sqrt(2.0 * np.random.default_rng(1).standard_exponential(9)), rtol=1e-12
    )


def test_extent_limits_are_inclusive_and_their_sentence_exact():
    sparse = BuiltUpEnvironment("sparse", 0.01, 1.0, 10.0, 1.0, 1.0)  # pitch 1000 m
    assert len(load_itu_p1410(sparse, extent_m=MAX_EXTENT_M).footprints_enu_m) == 400
    assert len(load_itu_p1410(sparse, extent_m=1000.0).footprints_enu_m) == 1
    assert len(load_itu_p1410("urban", extent_m="200").footprints_enu_m) == 16
    for bad in (MAX_EXTENT_M * 1.0001, 999.9, math.inf, math.nan, "wide", None):
        with pytest.raises(CityError) as exc:
            load_itu_p1410(sparse, extent_m=bad)
        assert str(exc.value) == (
            "extent_m of an ITU-R P.1410 sparse city must be a number from one grid pitch "
            f"(1000.0 m) to 20000 m, not {bad!r}"
        )


def test_seed_rules_and_their_sentence():
    a = load_itu_p1410("suburban", extent_m=200.0, seed=np.int64(5)).heights_m
    b = load_itu_p1410("suburban", extent_m=200.0, seed=5).heights_m
    np.testing.assert_array_equal(a, b)
    assert "(seed 0," in load_itu_p1410("suburban", extent_m=200.0).source
    for bad in (-1, 1.0, True, "3", None):
        with pytest.raises(CityError) as exc:
            load_itu_p1410("suburban", extent_m=200.0, seed=bad)
        assert str(exc.value) == (
            f"seed of an ITU-R P.1410 city must be a non-negative integer, not {bad!r}"
        )


def test_unknown_environment_and_bad_origin_sentences():
    for bad in ("Urban", "", 3, None):
        with pytest.raises(CityError) as exc:
            environment(bad)
        assert str(exc.value) == (
            f"unknown ITU-R P.1410 environment {bad!r}; choose one of suburban, urban, "
            "dense-urban, high-rise-urban"
        )
    assert environment("urban") is ENVIRONMENTS["urban"]
    for origin in ((91.0, 0.0, 0.0), (0.0, math.nan, 0.0), (0.0, 0.0)):
        with pytest.raises(CityError) as exc:
            load_itu_p1410("urban", extent_m=200.0, origin_lla=origin)
        assert str(exc.value) == (
            "ITU-R P.1410 urban city: origin_lla must be finite (lat_deg, lon_deg, h_m)"
        )
    pole = load_itu_p1410("urban", extent_m=200.0, origin_lla=(-90.0, 10.0, 5.0))
    np.testing.assert_array_equal(pole.origin_lla, [-90.0, 10.0, 5.0])
