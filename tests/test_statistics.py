"""Per-receiver CRLB statistics against values worked out by hand and the standard library."""

from __future__ import annotations

import math
import statistics as stdlib_statistics

import numpy as np
import pytest

from hapsplan.statistics import receiver_statistics


def test_statistics_of_finite_values_match_hand_and_stdlib_values():
    x = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0]
    s = receiver_statistics(np.array(x))
    assert s["mean_m"] == pytest.approx(31 / 8)
    assert s["rms_m"] == pytest.approx(math.sqrt(sum(v * v for v in x) / 8))
    assert s["std_m"] == pytest.approx(stdlib_statistics.pstdev(x))  # population std
    assert s["cv"] == pytest.approx(stdlib_statistics.pstdev(x) / (31 / 8))
    assert s["median_m"] == pytest.approx(stdlib_statistics.median(x))  # 3.5
    # linear interpolation between order statistics: rank 0.95 * (8 - 1) = 6.65
    ordered = sorted(x)
    assert s["p95_m"] == pytest.approx(ordered[6] + 0.65 * (ordered[7] - ordered[6]))
    assert s["worst_m"] == 9.0 and s["worst_receiver"] == 5
    assert s["unobservable_receivers"] == 0


def test_an_unobservable_receiver_makes_the_spread_unbounded_and_p95_conservative():
    x = np.array([2.0, 4.0, np.inf, 3.0])
    s = receiver_statistics(x)
    assert s["mean_m"] == math.inf and s["rms_m"] == math.inf and s["worst_m"] == math.inf
    assert math.isnan(s["std_m"]) and math.isnan(s["cv"])
    assert s["median_m"] == pytest.approx(3.5)
    assert s["p95_m"] == math.inf  # the next larger sample, not an interpolation with inf
    assert s["worst_receiver"] == 2 and s["unobservable_receivers"] == 1


def test_p95_with_inf_takes_the_next_larger_finite_sample_when_inf_is_beyond_it():
    x = np.array([float(v) for v in range(1, 40)] + [np.inf])  # 40 values, one unbounded
    s = receiver_statistics(x)
    # rank 0.95 * 39 = 37.05 -> the sample of rank 38 in the ordered list: 39.0
    assert s["p95_m"] == 39.0
    assert s["unobservable_receivers"] == 1


def test_cv_is_undefined_for_a_zero_mean():
    s = receiver_statistics(np.zeros(3))
    assert math.isnan(s["cv"]) and s["std_m"] == 0.0 and s["worst_receiver"] == 0
