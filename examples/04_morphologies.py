"""The four ITU-R P.1410 environments: LOS against elevation, and each one's satellite bound.

Writes OUT/morphology_los_vs_elevation.png and .pdf (docs/morphology.md, Sec. 4-5): for street
receivers on seeded synthetic cities, the ray-traced LOS probability, the exact computation
from the footprints, the ITU-R P.1410 analytic model and the Al-Hourani et al. sigmoid. Then
builds a scenario on each environment from its configuration ([city] source =
"itu-p1410:<environment>", the path a TOML file takes) and prints the satellite-only mean
3D CRLB at the default epoch.

Run: python examples/04_morphologies.py [--out runs/morphologies] [--seeds 5]
(about 15 s per seed).
"""

import argparse

import numpy as np

from hapsplan import Scenario
from hapsplan.config import parse_config
from hapsplan.morphology import CHECK_ELEVATIONS_DEG, ENVIRONMENTS, los_survey
from hapsplan.report.morphology import write_los_figure

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", default="runs/morphologies", help="output folder")
parser.add_argument("--seeds", type=int, default=2, help="cities per environment (seeds 0..)")
args = parser.parse_args()
if args.seeds < 1:
    parser.error("--seeds must be at least 1")

surveys = [los_survey(name, seeds=range(args.seeds)) for name in ENVIRONMENTS]
png, pdf = write_los_figure(surveys, args.out)
print(f"wrote {png} and {pdf}")

print(f"\nLOS probability, street receivers at 1.5 m, {args.seeds} cities per environment")
print("environment       elev  ray-traced  (sd)   exact  P.1410  Al-Hourani")
for sv in surveys:
    for k, el in enumerate(CHECK_ELEVATIONS_DEG):
        j = int(np.flatnonzero(sv.elevation_deg == el)[0])
        ray, exact = sv.check_raytraced[:, k], sv.check_exact[:, k]
        sd = f"{ray.std(ddof=1):.3f}" if len(ray) > 1 else "  -  "
        print(
            f"{sv.environment:16s}  {el:4.0f}  {ray.mean():10.3f}  ({sd})  {exact.mean():6.3f}"
            f"  {sv.p1410[j]:6.3f}  {sv.al_hourani[j]:10.3f}"
        )
    print(f"{'':16s}  rays on which the two ray computations differ: {sv.rays_disagreeing}")

print("\nsatellite-only mean 3D CRLB, default configuration on each city (seed 0, 1 km square)")
wall_street = Scenario.from_config(parse_config({})).evaluate()
print(f"  {'Wall Street':16s}  {wall_street.satellite_only_mean_crlb_m:7.2f} m")
for name in ENVIRONMENTS:
    config = parse_config({"city": {"source": f"itu-p1410:{name}", "seed": 0}})
    result = Scenario.from_config(config).evaluate()
    print(f"  {name:16s}  {result.satellite_only_mean_crlb_m:7.2f} m  ({result.city})")
