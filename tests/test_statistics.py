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


def test_cv_of_sub_metre_values_and_undefined_for_a_negative_mean():
    s = receiver_statistics(np.array([0.2, 0.4]))  # mean 0.3 m, population std 0.1 m
    assert s["mean_m"] == pytest.approx(0.3) and s["std_m"] == pytest.approx(0.1)
    assert s["cv"] == pytest.approx(1 / 3)
    # the CV is only defined for a positive mean (not a CRLB, but the documented rule)
    s = receiver_statistics(np.array([-1.0, -3.0]))
    assert s["std_m"] == pytest.approx(1.0) and math.isnan(s["cv"])


def test_integer_input_is_treated_as_metres_without_integer_overflow():
    # 1e10 m squared is 1e20, beyond int64: the statistics are of the values as floats
    x = [10**10, 3 * 10**10]
    s = receiver_statistics(x)
    assert s["rms_m"] == pytest.approx(math.sqrt((1e20 + 9e20) / 2))
    assert s["std_m"] == pytest.approx(1e10) and s["worst_m"] == 3e10


def test_unobservable_and_huge_values_raise_no_floating_point_warnings():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an inf - inf or an overflow would warn
        s = receiver_statistics(np.array([1.0, np.inf, np.inf, 2.0]))
        assert s["unobservable_receivers"] == 2 and s["median_m"] == math.inf
        assert math.isnan(s["std_m"])
        # squares beyond the float range overflow quietly (no CRLB is that large)
        big = receiver_statistics(np.array([1e200, 2e200]))
        assert big["mean_m"] == pytest.approx(1.5e200) and big["worst_receiver"] == 1
