"""Satellite-only and one-HAPS 3D CRLB on the embedded Wall Street scenario.

Run: python examples/01_wall_street_baseline.py
"""

import numpy as np

from hapsplan import Scenario

scenario = Scenario.wall_street()
print(f"epoch {scenario.epochs_utc[0]:%Y-%m-%d %H:%M} UTC, {scenario.n_receivers} receivers")
print(f"satellite LOS share: {100 * scenario.satellite_los_share():.1f} %")

sat_only = scenario.satellite_only_crlb_m
print(f"satellite-only mean 3D CRLB: {np.mean(sat_only):.2f} m (worst {np.max(sat_only):.1f} m)")

# one HAPS 20 km above the region centre, and one at the 10 deg edge of the cone to the south
lat, lon, _ = scenario.region.center_lla
for haps_lla in ([lat, lon, 20_000.0], [lat - 0.95, lon, 20_000.0]):
    crlb = scenario.crlb_m([haps_lla])
    print(f"HAPS at {haps_lla[0]:.3f}, {haps_lla[1]:.3f}: mean 3D CRLB {np.mean(crlb):.2f} m")
