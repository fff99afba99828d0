"""The TLE source against Skyfield's SGP4 and ITRS transformation of the same elements."""

from __future__ import annotations

import numpy as np
import pytest

from hapsplan.orbits import DEFAULT_EPOCH_UTC, TleConstellation, default_constellation

#: Earth rotation rate relative to the mean equinox per UT1 second [rad/s] (GMST rate).
GMST_RATE_RAD_S = 7.2921158553e-5


def test_tle_matches_skyfield_itrs_at_default_epoch():
    """SGP4 + GMST82 rotation equals Skyfield's ITRS position of the same TLE.

    Skyfield computes TEME -> GCRS with GMST82 - GAST and the IAU 2000/2006 matrix, and
    GCRS -> ITRS with the inverse, so with the same UT1 both give R3(GMST82(UT1)) r_TEME and
    differ only by rounding: assert < 1 cm. With DUT1 = 0 (the default) the difference must be
    exactly a rotation by GMST_rate * DUT1 about the pole: |d| = rho * rate * |DUT1|.
    """
    skyfield_api = pytest.importorskip("skyfield.api")
    framelib = pytest.importorskip("skyfield.framelib")
    ts = skyfield_api.load.timescale(builtin=True)
    t = ts.from_datetime(DEFAULT_EPOCH_UTC)
    dut1_s = float(t.dut1)
    shipped = default_constellation()
    ref = np.array(
        [
            skyfield_api.EarthSatellite(l1, l2, name, ts).at(t).frame_xyz(framelib.itrs).m
            for (l1, l2), name in zip(shipped.lines, shipped.names, strict=True)
        ]
    )
    with_dut1 = TleConstellation(
        shipped.names, shipped.systems, shipped.lines, "test", dut1_s=dut1_s
    ).at(DEFAULT_EPOCH_UTC)
    err_m = np.linalg.norm(with_dut1.ecef_m - ref, axis=1)
    print(f"\nTLE vs Skyfield ITRS, same DUT1 ({dut1_s:.4f} s): max {err_m.max():.2e} m")
    assert len(with_dut1) == 32
    assert err_m.max() < 0.01

    plain = shipped.at(DEFAULT_EPOCH_UTC)
    err0_m = np.linalg.norm(plain.ecef_m - ref, axis=1)
    rho_m = np.hypot(ref[:, 0], ref[:, 1])
    expected_m = rho_m * GMST_RATE_RAD_S * abs(dut1_s)
    print(f"TLE (DUT1 = 0) vs Skyfield: max {err0_m.max():.1f} m (rotation by DUT1)")
    np.testing.assert_allclose(err0_m, expected_m, atol=1e-3)
    assert err0_m.max() < 200.0  # |DUT1| < 0.11 s in 2026; far below TLE accuracy (~1 km)
