"""Cell-centred cone grids."""

from __future__ import annotations

import numpy as np
import pytest

from hapsplan import baselines as B
from hapsplan.region import HapsRegion


def test_cone_point_has_the_requested_angles_and_altitude(region: HapsRegion) -> None:
    rng = np.random.default_rng(3)
    az = rng.uniform(0, 360, 200)
    el = rng.uniform(region.min_elevation_deg, 90, 200)
    alt = rng.uniform(region.alt_min_m, region.alt_max_m, 200)
    p = B.cone_point_enu_m(region, az, el, alt)
    np.testing.assert_allclose(region.altitude_m(p), alt, atol=1e-5)
    np.testing.assert_allclose(region.elevation_deg(p), el, atol=1e-9)
    az_back = np.degrees(np.arctan2(p[:, 0], p[:, 1])) % 360
    np.testing.assert_allclose(np.cos(np.radians(az_back - az)), 1.0, atol=1e-12)
    assert region.contains(p).all()


def test_cone_grid_is_cell_centred_and_feasible(region: HapsRegion) -> None:
    pts, angles, cell = B.cone_grid(region, 12, 8, 2)
    assert pts.shape == (12 * 8 * 2, 3) and angles.shape == pts.shape
    np.testing.assert_allclose(cell, [30.0, 10.0, 2000.0])
    assert region.contains(pts, tol_m=0.0).all()
    assert np.isclose(angles[:, 1].min(), region.min_elevation_deg + 5.0)
    assert np.isclose(angles[:, 1].max(), 85.0)
    assert set(np.round(angles[:, 2])) == {19_000.0, 21_000.0}
    assert np.isclose(angles[:, 0].min(), 15.0)
    rotated = B.cone_grid(region, 12, 8, 2, az_phase=0.0)[1]
    assert np.isclose(rotated[:, 0].min(), 0.0)
    with pytest.raises(ValueError):
        B.cone_grid(region, 12, 8, 2, az_phase=1.0)
