"""A hand-made street canyon: how a HAPS overhead changes the bound across the street.

Run: python examples/02_street_canyon.py
"""

from datetime import UTC, datetime

import numpy as np
import shapely

from hapsplan import City, HapsRegion, Scenario
from hapsplan.orbits import NominalConstellation

origin_lla = [40.7060, -74.0090, 0.0]
# two 100 m slabs along north with a 20 m street between them
city = City.from_footprints(
    [shapely.box(-60, -400, -10, 400), shapely.box(10, -400, 60, 400)], [100.0, 100.0], origin_lla
)
receivers_enu_m = np.column_stack(
    [np.linspace(-8, 8, 9), np.zeros(9), np.full(9, 1.5)]
)  # a line across the street
scenario = Scenario(
    city=city,
    receivers_enu_m=receivers_enu_m,
    satellites=(NominalConstellation.gps24().at(datetime(2026, 3, 9, 18, tzinfo=UTC)),),
    region=HapsRegion(center_lla=origin_lla),
)
overhead = scenario.crlb_m([[40.7060, -74.0090, 20_000.0]])
for x, s, h in zip(receivers_enu_m[:, 0], scenario.satellite_only_crlb_m, overhead, strict=True):
    print(f"x = {x:+5.1f} m: satellites only {s:7.2f} m, with one HAPS overhead {h:6.2f} m")
