"""Optimiser bookkeeping: time per generation without the objective, against pymoo's NSGA-II.

Both optimisers get a trivial vectorised numpy objective, timed separately and subtracted, so
what remains is selection, variation, sorting, crowding and survival:

* hapsplan: :class:`hapsplan.optimize.ASDNSGA2` with the paper preset (count 1-8, positions
  in the paper's HAPS region, projection onto the region included), ``f1`` a cheap function
  of count and positions;
* pymoo 0.6: ``NSGA2(pop_size=P)`` (its defaults: SBX, PM, duplicate elimination, rank and
  crowding survival) on a 25-variable (1 + 3 x 8), 2-objective box problem.

Goal: hapsplan no slower per generation (ratio = pymoo / hapsplan >= 1). The projection of
every new HAPS position onto the feasible region (``HapsRegion.project``, exact on the
ellipsoid), which a box problem does not need, is reported on its own.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import table, write_csv  # noqa: E402


class _Timed:
    """Wrap an objective and accumulate the time spent in it."""

    def __init__(self, fn):
        self.fn = fn
        self.seconds = 0.0
        self.calls = 0

    def __call__(self, *args):
        t0 = time.perf_counter()
        out = self.fn(*args)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        return out


def _trivial_objective(haps_enu_m: np.ndarray, active: np.ndarray) -> np.ndarray:
    count = active.sum(axis=1)
    spread = np.abs(haps_enu_m[..., :2]).sum(axis=(1, 2)) / (1e5 * np.maximum(count, 1))
    return 60.0 / (1.0 + count) + spread


def paper_region():
    from hapsplan.region import HapsRegion

    return HapsRegion(
        center_lla=np.array([40.7069, -74.0113, 0.0]),
        alt_min_m=18_000.0,
        alt_max_m=22_000.0,
        min_elevation_deg=10.0,
    )


def hapsplan_per_generation(population: int, generations: int, seed: int = 1) -> dict:
    from hapsplan.optimize import ASDNSGA2, OptimizerSettings

    settings = OptimizerSettings.preset("paper", population=population, generations=generations)
    objective = _Timed(_trivial_objective)
    region = paper_region()
    project = _Timed(region.project)
    object.__setattr__(region, "project", project)  # frozen dataclass: time its projection
    opt = ASDNSGA2(objective, region, settings, seed)
    state = opt.initialize()
    objective.seconds = project.seconds = 0.0
    t0 = time.perf_counter()
    while state.generation < generations:
        state = opt.step(state)
    total = time.perf_counter() - t0
    return {"total_s": total, "objective_s": objective.seconds, "projection_s": project.seconds}


def pymoo_per_generation(population: int, generations: int, seed: int = 1) -> dict:
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize

    n_max = 8
    timer = {"s": 0.0}

    class Trivial(Problem):
        def __init__(self):
            lo = np.concatenate([[0.5], np.tile([-1.2e5, -1.2e5, 1.7e4], n_max)])
            hi = np.concatenate([[n_max + 0.5], np.tile([1.2e5, 1.2e5, 2.2e4], n_max)])
            super().__init__(n_var=1 + 3 * n_max, n_obj=2, xl=lo, xu=hi)

        def _evaluate(self, x, out, *args, **kwargs):
            t0 = time.perf_counter()
            count = np.clip(np.floor(x[:, 0] + 0.5), 1, n_max)
            active = np.arange(n_max)[None, :] < count[:, None]
            f1 = _trivial_objective(x[:, 1:].reshape(-1, n_max, 3), active)
            out["F"] = np.column_stack([f1, count])
            timer["s"] += time.perf_counter() - t0

    algo = NSGA2(pop_size=population)
    t0 = time.perf_counter()
    minimize(Trivial(), algo, ("n_gen", generations + 1), seed=seed, verbose=False)
    total = time.perf_counter() - t0
    return {"total_s": total, "objective_s": timer["s"]}


def run(quick: bool = False) -> list[dict]:
    import pymoo.algorithms.moo.nsga2  # noqa: F401  (import cost is not bookkeeping)

    generations = 30 if quick else 100
    repeat = 2 if quick else 3
    rows = []
    for population in (50, 200) if not quick else (50,):
        best_h = best_p = np.inf
        proj = np.nan
        for _ in range(repeat):  # interleaved, best of
            h = hapsplan_per_generation(population, generations)
            p = pymoo_per_generation(population, generations)
            if (h["total_s"] - h["objective_s"]) / generations < best_h:
                best_h = (h["total_s"] - h["objective_s"]) / generations
                proj = h["projection_s"] / generations
            best_p = min(best_p, (p["total_s"] - p["objective_s"]) / generations)
        rows.append(
            {
                "population": population,
                "generations": generations,
                "hapsplan_ms_per_gen": best_h * 1e3,
                "of_which_projection_ms": proj * 1e3,
                "pymoo_nsga2_ms_per_gen": best_p * 1e3,
                "ratio": best_p / best_h,
                "ratio_without_projection": best_p / (best_h - proj),
            }
        )
    return rows


def main(quick: bool = False) -> list[dict]:
    rows = run(quick)
    print(
        "\n## Optimiser bookkeeping per generation, objective excluded (ratio = pymoo/hapsplan)\n"
    )
    print(table(rows))
    write_csv("optimizer", rows)
    return rows


if __name__ == "__main__":
    main("--quick" in sys.argv)
