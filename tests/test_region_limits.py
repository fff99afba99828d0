"""The limits of the feasible set are closed: a point exactly at a limit is inside.

``S`` is ``h_min <= h <= h_max`` and ``theta >= theta_min`` (paper eq. (2c)-(2d)), closed
sets. :meth:`HapsRegion.contains` takes a tolerance, so a point just outside a limit can be
put *exactly* at the widened limit: for the altitude band ``tol = h_min - h`` (or
``h - h_max``) is exact and so is ``h_min - tol = h`` (Sterbenz), and for the cone
``tol = -margin``. Such a point must be inside; a limit one ulp tighter leaves it out.
"""

from __future__ import annotations

import numpy as np
import pytest

from hapsplan.region import HapsRegion

CENTERS = [np.array([40.7066, -74.0098, 10.0]), np.array([-63.0, 120.0, 1500.0])]


@pytest.mark.parametrize("center", CENTERS)
def test_a_point_exactly_at_the_widened_altitude_limits_is_inside(center):
    region = HapsRegion(center)
    hc = center[2]
    below = np.array([0.0, 0.0, region.alt_min_m - hc - 0.5])  # straight up: inside the cone
    above = np.array([0.0, 0.0, region.alt_max_m - hc + 0.5])
    h_below = float(region.altitude_m(below))
    h_above = float(region.altitude_m(above))
    assert h_below < region.alt_min_m and h_above > region.alt_max_m
    tol_lo = region.alt_min_m - h_below
    tol_hi = h_above - region.alt_max_m
    assert region.alt_min_m - tol_lo == h_below and region.alt_max_m + tol_hi == h_above
    assert region.contains(below, tol_m=tol_lo)
    assert region.contains(above, tol_m=tol_hi)
    # limits one ulp of the altitude tighter leave them out
    assert not region.contains(below, tol_m=region.alt_min_m - np.nextafter(h_below, np.inf))
    assert not region.contains(above, tol_m=np.nextafter(h_above, -np.inf) - region.alt_max_m)


@pytest.mark.parametrize("center", CENTERS)
def test_a_point_exactly_at_the_widened_cone_is_inside(center):
    region = HapsRegion(center)
    # mid-band on the cone edge at azimuth 30 deg, then 0.5 m further out horizontally
    edge = region.edge_point_enu_m(30.0, 20_000.0)
    out = edge + 0.5 * np.array([np.sin(np.radians(30.0)), np.cos(np.radians(30.0)), 0.0])
    margin = float(region._cone_margin_m(out))  # signed distance to the cone, < 0 outside
    assert -0.2 < margin < -0.01
    assert region.contains(out, tol_m=-margin)
    assert not region.contains(out, tol_m=np.nextafter(-margin, 0.0))
