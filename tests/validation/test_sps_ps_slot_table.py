"""The nominal 24-slot GPS constellation against the GPS SPS Performance Standard (2001).

Table 3-1 of the SPS PS gives each slot's right ascension of the node and argument of
latitude at 1993-07-01 00:00 UTC (GHA 279.060 deg, a = 26 559.7 km, i = 55 deg). The
expected ECEF position of slot A1 and the azimuths/elevations from Wall Street were computed
separately from that table with the circular-orbit equations of ``docs/orbits.md``, section
"Nominal constellations", independently of the package.
"""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np

from hapsplan.geodesy import look_angles
from hapsplan.orbits import NominalConstellation
from orbits.orbit_data import WALL_ST_ECEF


def test_nominal_gps24_test_vector_and_visible_slots():
    gps = NominalConstellation.gps24()
    sats = gps.at(datetime(1993, 7, 1, tzinfo=UTC))
    assert len(sats) == 24
    a1 = sats.ecef_m[sats.names.index("GPS slot A1")]
    np.testing.assert_allclose(a1 / 1e3, [-2511.263, -15042.442, -21744.796], atol=1e-3)
    expected = {
        "B2": (250.66, 15.57),
        "C1": (301.24, 46.64),
        "D1": (87.81, 50.99),
        "D4": (101.85, 15.64),
        "E3": (0.30, 79.73),
        "F2": (180.99, 24.66),
    }
    angles = look_angles(WALL_ST_ECEF, sats.ecef_m)[0]
    visible = {sats.names[k][-2:]: angles[k, :2] for k in np.where(angles[:, 1] >= 10.0)[0]}
    assert set(visible) == set(expected)
    for slot, (az, el) in expected.items():
        assert abs(visible[slot][0] - az) < 0.01 and abs(visible[slot][1] - el) < 0.01, slot
