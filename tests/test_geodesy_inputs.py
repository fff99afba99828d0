"""Geodesy on float32 and integer input: computed in float64, as for float64 input.

A float32 coordinate converts to float64 exactly, so a function that computes in float64
gives, for float32 input, the very floats it gives for that input converted first; one that
computed in the input's precision would be off by about 1e-7 relative (metres at the Earth's
radius, around 1e-6 deg in the angles), which these comparisons would show.
"""

from __future__ import annotations

import numpy as np

from hapsplan.geodesy import ecef_to_lla, enu_look_angles, enu_rotation, lla_to_ecef

LLA = np.array([[40.7066, -74.0098, 12.5], [-33.8688, 151.2093, 20_000.0], [0.5, 0.25, 3.0]])


def _same_floats(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == np.float64 and b.dtype == np.float64
    assert a.tobytes() == b.tobytes()


def test_lla_to_ecef_of_float32_input_is_computed_in_float64():
    lla32 = LLA.astype(np.float32)
    _same_floats(lla_to_ecef(lla32), lla_to_ecef(lla32.astype(np.float64)))


def test_ecef_to_lla_of_float32_input_is_computed_in_float64():
    ecef32 = lla_to_ecef(LLA).astype(np.float32)
    _same_floats(ecef_to_lla(ecef32), ecef_to_lla(ecef32.astype(np.float64)))


def test_enu_rotation_of_float32_angles_is_computed_in_float64():
    lat32, lon32 = np.float32(40.7066), np.float32(-74.0098)
    _same_floats(enu_rotation(lat32, lon32), enu_rotation(float(lat32), float(lon32)))
    lats32 = LLA[:, 0].astype(np.float32)
    lons32 = LLA[:, 1].astype(np.float32)
    _same_floats(
        enu_rotation(lats32, lons32),
        enu_rotation(lats32.astype(np.float64), lons32.astype(np.float64)),
    )


def test_enu_look_angles_of_float32_and_integer_displacements_are_computed_in_float64():
    d32 = np.array([[1234.5, -987.25, 20_000.125], [3.0, 4.0, 0.1]], dtype=np.float32)
    _same_floats(enu_look_angles(d32), enu_look_angles(d32.astype(np.float64)))
    d_int = np.array([[3, 4, 12], [-5, 0, 0]])
    _same_floats(enu_look_angles(d_int), enu_look_angles(d_int.astype(np.float64)))
    # 3-4-12: range 13, elevation asin(12/13), azimuth atan2(3, 4) from north
    az, el, rng = enu_look_angles(d_int)[0]
    assert rng == 13.0
    assert np.isclose(el, np.degrees(np.arcsin(12 / 13)), rtol=0, atol=1e-12)
    assert np.isclose(az, np.degrees(np.arctan2(3, 4)), rtol=0, atol=1e-12)
