"""Mesh cities: the objective and a whole run on a Mitsuba scene against the footprint city.

The mesh scene is ``bench_mitsuba_load``'s generated one (3,000 binary PLY files in a
Mitsuba XML: 2,999 box buildings on a 2 km square and a sloped terrain, about 37,000
triangles), loaded by ``[city] source = scene.xml``; 100 receivers are drawn on its ground.
The footprint city is the default Wall Street one (650 extruded footprints, 100 street
receivers).

* objective per ray: one objective call on the same 50 random candidates (counts 1-8, in
  each scenario's HAPS region), memo and LOS cache emptied, divided by the receiver -> HAPS
  rays it casts (counted at ``OcclusionEngine.occluded``), best of N, alternately;
* whole run: ``hapsplan run --seed 1`` (50 x 100, figures off) as fresh processes,
  alternately, best of N.

Goals: per ray, mesh <= 1.5 x footprint; the mesh run <= 2 x the Wall Street run.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import random_candidates, table, write_csv  # noqa: E402
from bench_mitsuba_load import ORIGIN_LLA, generate_scene  # noqa: E402

NO_FIGURES = "[output]\nfigures = false\nreport = false\n"


def _per_ray(scenario, repeat: int) -> tuple[float, int]:
    """Best seconds per cast ray of one objective call on 50 new candidates, and the rays.

    Every call starts from an empty objective memo and LOS cache, so that it casts every
    ray of its visible receiver -> HAPS links; the rays are counted where every Embree query
    goes (``OcclusionEngine.occluded``).
    """
    haps, active = random_candidates(scenario.region, 50, 8, seed=0)
    counted = {"rays": 0}
    engine_cls = type(scenario.city.engine)
    occluded = engine_cls.occluded

    def counting(self, origins, *args, **kwargs):
        counted["rays"] += len(origins)
        return occluded(self, origins, *args, **kwargs)

    best = float("inf")
    engine_cls.occluded = counting
    try:
        for k in range(repeat + 1):  # the first call warms the cached geometry
            scenario.__dict__.pop("_objective_memo", None)
            cache, lock = scenario._los_cache
            with lock:
                cache.clear()
            counted["rays"] = 0
            t0 = time.perf_counter()
            scenario.mean_crlb_m(haps, active)
            if k:
                best = min(best, time.perf_counter() - t0)
    finally:
        engine_cls.occluded = occluded
    return best / counted["rays"], counted["rays"]


def run(quick: bool = False) -> list[dict]:
    from hapsplan.config import RunConfig
    from hapsplan.scenario import Scenario

    repeat = 2 if quick else 3
    with tempfile.TemporaryDirectory(prefix="hapsplan-bench-") as tmp:
        tmp = Path(tmp)
        xml = generate_scene(tmp / "scene")
        mesh_cfg = tmp / "mesh.toml"
        mesh_cfg.write_text(
            NO_FIGURES + f'[city]\nsource = "{xml.as_posix()}"\n'
            f"origin_lla = [{ORIGIN_LLA[0]}, {ORIGIN_LLA[1]}, {ORIGIN_LLA[2]}]\n",
            encoding="utf-8",
        )
        footprint_cfg = tmp / "footprint.toml"
        footprint_cfg.write_text(NO_FIGURES, encoding="utf-8")
        scen = {
            "footprint": Scenario.from_config(RunConfig()),
            "mesh": Scenario.from_config(
                RunConfig.model_validate(
                    {"city": {"source": str(xml), "origin_lla": list(ORIGIN_LLA)}}
                )
            ),
        }
        per_ray = {name: (float("inf"), 0) for name in scen}
        for _ in range(repeat):
            for name, sc in scen.items():
                t, rays = _per_ray(sc, 1)
                per_ray[name] = min(per_ray[name], (t, rays))
        wall = {"footprint": float("inf"), "mesh": float("inf")}
        for k in range(repeat):
            for name, cfg in (("footprint", footprint_cfg), ("mesh", mesh_cfg)):
                out = tmp / f"{name}{k}"
                cmd = [sys.executable, "-m", "hapsplan", "run", "--seed", "1", "--quiet"]
                cmd += ["--out", str(out), "--config", str(cfg)]
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True, text=True)
                wall[name] = min(wall[name], time.perf_counter() - t0)
        triangles = {name: sc.city.engine.n_triangles for name, sc in scen.items()}
    return [
        {
            "measure": "objective per ray",
            "footprint_city": f"{per_ray['footprint'][0] * 1e6:.2f} us "
            f"({per_ray['footprint'][1]:,} rays, {triangles['footprint']:,} triangles)",
            "mesh_scene": f"{per_ray['mesh'][0] * 1e6:.2f} us "
            f"({per_ray['mesh'][1]:,} rays, {triangles['mesh']:,} triangles)",
            "ratio": per_ray["mesh"][0] / per_ray["footprint"][0],
            "goal": "<= 1.5",
        },
        {
            "measure": "hapsplan run, 50 x 100, figures off",
            "footprint_city": f"{wall['footprint']:.2f} s",
            "mesh_scene": f"{wall['mesh']:.2f} s",
            "ratio": wall["mesh"] / wall["footprint"],
            "goal": "<= 2",
        },
    ]


def main(quick: bool = False) -> list[dict]:
    rows = run(quick)
    print("\n## Mesh city (generated Mitsuba scene) against the footprint city\n")
    print(table(rows))
    write_csv("mesh_city", rows)
    return rows


if __name__ == "__main__":
    main("--quick" in sys.argv)
