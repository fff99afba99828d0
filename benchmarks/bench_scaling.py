"""Scaling: how the cost grows with receivers, buildings, N_max and the population.

* receivers (Wall Street, 50 -> 5,000): scenario build (city, receivers, orbits, satellite
  LOS) and one objective call on 50 random candidates (counts 1-8);
* buildings (synthetic rotated grid of random-height boxes, 650 -> 20,000; 100 receivers):
  Embree scene build and one objective call;
* N_max (8 -> 32) and population (50 -> 500) on the default scenario: time per generation of
  the optimiser (objective included, split into objective and bookkeeping), over a few
  generations after the initial population.
* whole runs (``hapsplan run``, figures off, population 50, 10 generations) with 100, 1,000
  and 10,000 receivers: wall time, optimisation per generation, outputs, peak memory.

Each figure is a best-of-N wall time. The growth exponent of each series is the least-squares
slope of log(time) against log(size). Results: ``results/scaling.csv`` and a log-log plot
``results/scaling.png``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import (  # noqa: E402
    RESULTS_DIR,
    best_of,
    loglog_slope,
    random_candidates,
    synthetic_scenario,
    table,
    write_csv,
)


def _objective_time(scenario, n_max: int = 8, repeat: int = 5) -> float:
    """Best time of one objective call on 50 new candidates (the memo is emptied each time)."""
    haps, active = random_candidates(scenario.region, 50, n_max, seed=0)

    def call():
        scenario.__dict__.pop("_objective_memo", None)  # every candidate is new
        scenario.mean_crlb_m(haps, active)

    call()  # warm: engine, satellite sums
    return best_of(call, repeat)


def receivers_series(sizes, repeat: int) -> list[dict]:
    from hapsplan.scenario import Scenario

    rows = []
    for n in sizes:
        build = np.inf
        for _ in range(max(1, repeat // 2)):
            t0 = time.perf_counter()
            sc = Scenario.wall_street(receivers={"count": n})
            _ = sc.satellite_only_crlb_m
            build = min(build, time.perf_counter() - t0)
        rows.append(
            {
                "series": "receivers",
                "size": n,
                "scenario_build_s": build,
                "objective_call_s": _objective_time(sc, repeat=repeat),
            }
        )
    return rows


def buildings_series(sizes, repeat: int) -> list[dict]:
    from hapsplan.city import extrude_prisms
    from hapsplan.visibility import OcclusionEngine, graze_shrunk_prisms

    rows = []
    for n in sizes:
        sc = synthetic_scenario(n, 100)
        city = sc.city
        fps, base, height = graze_shrunk_prisms(city.footprints_enu_m, city.base_m, city.heights_m)
        v, f = extrude_prisms(fps, base, height)
        bvh = best_of(lambda v=v, f=f: OcclusionEngine(v, f), max(1, repeat // 2))
        rows.append(
            {
                "series": "buildings",
                "size": n,
                "triangles": len(city.faces),
                "bvh_build_s": bvh,
                "objective_call_s": _objective_time(sc, repeat=repeat),
                "sat_los_share": sc.satellite_los_share(),
            }
        )
    return rows


def _per_generation(scenario, population: int, n_max: int, generations: int) -> dict:
    from hapsplan.optimize import ASDNSGA2, OptimizerSettings

    acc = {"s": 0.0}

    def objective(haps, active):
        t0 = time.perf_counter()
        out = scenario.mean_crlb_m(haps, active)
        acc["s"] += time.perf_counter() - t0
        return out

    scenario.__dict__.pop("_objective_memo", None)  # a repeated run must not reuse the last
    settings = OptimizerSettings.preset(
        "paper", population=population, generations=generations, count_max=n_max
    )
    opt = ASDNSGA2(objective, scenario.region, settings, seed=1)
    state = opt.initialize()
    acc["s"] = 0.0
    t0 = time.perf_counter()
    while state.generation < generations:
        state = opt.step(state)
    total = (time.perf_counter() - t0) / generations
    return {"generation_s": total, "objective_s": acc["s"] / generations}


def optimiser_series(scenario, what: str, sizes, generations: int, repeat: int) -> list[dict]:
    rows = []
    for n in sizes:
        kw = (
            {"population": n, "n_max": 8}
            if what == "population"
            else {"population": 50, "n_max": n}
        )
        runs = [_per_generation(scenario, generations=generations, **kw) for _ in range(repeat)]
        best = min(runs, key=lambda r: r["generation_s"])
        rows.append(
            {
                "series": what,
                "size": n,
                "generation_s": best["generation_s"],
                "objective_s": best["objective_s"],
                "bookkeeping_s": best["generation_s"] - best["objective_s"],
            }
        )
    return rows


def receivers_run_series(sizes, generations: int) -> list[dict]:
    """``hapsplan run`` (figures off, population 50) as a fresh process per receiver count:
    wall time, its split and peak memory (as in ``bench_full_run``)."""
    import json
    import subprocess
    import tempfile

    from bench_full_run import _LAUNCHER

    rows = []
    for n in sizes:
        with tempfile.TemporaryDirectory(prefix="hapsplan-bench-") as tmp:
            cfg = Path(tmp) / "scale.toml"
            cfg.write_text(
                "[output]\nfigures = false\nreport = false\n"
                f"[receivers]\ncount = {n}\n[optimizer]\ngenerations = {generations}\n",
                encoding="utf-8",
            )
            out = Path(tmp) / "run"
            cmd = ["-m", "hapsplan", "run", "--seed", "1", "--quiet", "--out", str(out)]
            proc = subprocess.run(
                [sys.executable, "-c", _LAUNCHER, *cmd, "--config", str(cfg)],
                capture_output=True,
                text=True,
                check=True,
            )
            wall, code, maxrss_kb = proc.stdout.strip().splitlines()[-1].split()
            if int(code) != 0:
                raise RuntimeError(f"hapsplan run failed: {proc.stderr[-2000:]}")
            timing = json.loads((out / "summary.json").read_text(encoding="utf-8"))["timing_s"]
        rows.append(
            {
                "series": "run: receivers",
                "size": n,
                "generations": generations,
                "wall_s": float(wall),
                "scenario_s": timing["scenario"],
                "optimisation_s": timing["optimisation"],
                "per_generation_s": timing["optimisation"] / generations,
                "outputs_s": timing["outputs"],
                "peak_rss_MB": int(maxrss_kb) / 1024.0,
            }
        )
    return rows


def slopes(rows: list[dict]) -> list[dict]:
    """Growth exponent of every timed column of every series."""
    out = []
    for series in dict.fromkeys(r["series"] for r in rows):
        sub = [r for r in rows if r["series"] == series]
        for col in sub[0]:
            if not col.endswith("_s") or len(sub) < 2:
                continue
            x = [r["size"] for r in sub]
            y = [max(r[col], 1e-9) for r in sub]
            out.append(
                {
                    "series": series,
                    "measure": col,
                    "from": f"{x[0]:,}",
                    "to": f"{x[-1]:,}",
                    "exponent": loglog_slope(x, y),
                }
            )
    return out


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    panels = [
        ("receivers", "receivers N", ["scenario_build_s", "objective_call_s"]),
        ("buildings", "buildings", ["bvh_build_s", "objective_call_s"]),
        ("n_max", "N_max (HAPS slots)", ["generation_s", "objective_s", "bookkeeping_s"]),
        ("population", "population N_pop", ["generation_s", "objective_s", "bookkeeping_s"]),
    ]
    fig, axes = plt.subplots(2, 2, figsize=(10, 8))
    for ax, (series, xlabel, cols) in zip(axes.flat, panels, strict=True):
        sub = [r for r in rows if r["series"] == series]
        if not sub:
            ax.set_visible(False)
            continue
        x = np.array([r["size"] for r in sub], float)
        for col in cols:
            y = np.array([r[col] for r in sub], float)
            k = loglog_slope(x, np.maximum(y, 1e-9))
            ax.loglog(x, y, "o-", label=f"{col[:-2].replace('_', ' ')} (slope {k:.2f})")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xticks(x, [f"{int(v):,}" for v in x])
        ax.set_xlabel(xlabel)
        ax.set_ylabel("wall time [s]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("hapsplan scaling (best-of-N wall times, log-log)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run(quick: bool = False) -> list[dict]:
    from hapsplan.scenario import Scenario

    repeat = 2 if quick else 3
    gens = 5 if quick else 10
    rows = []
    rows += receivers_series((50, 500, 5000) if quick else (50, 150, 500, 1500, 5000), repeat)
    rows += buildings_series((650, 5000, 20000) if quick else (650, 2000, 6500, 20000), repeat)
    default = Scenario.wall_street()
    rows += optimiser_series(default, "n_max", (8, 16, 32), gens, repeat)
    pops = (50, 200, 500) if quick else (50, 100, 200, 500)
    rows += optimiser_series(default, "population", pops, gens, repeat)
    return rows


def main(quick: bool = False) -> tuple[list[dict], list[dict]]:
    rows = run(quick)
    # whole runs up to 10,000 receivers (population 50, a tenth of the generations: the time
    # per generation is what grows; memory does not grow with the generations)
    run_rows = receivers_run_series((100, 1000) if quick else (100, 1000, 10_000), 10)
    exps = slopes(rows + run_rows)
    print("\n## Scaling (best-of-N wall times)\n")
    for series in dict.fromkeys(r["series"] for r in rows):
        print(table([r for r in rows if r["series"] == series]))
        print()
    print("Growth exponents (log-log slope):\n")
    print(table(exps))
    print("\nWhole runs (figures off, population 50, 10 generations):\n")
    print(table(run_rows))
    write_csv("scaling", rows)
    write_csv("scaling_run", run_rows)
    write_csv("scaling_exponents", exps)
    plot(rows, RESULTS_DIR / "scaling.png")
    print(f"\nplot: {RESULTS_DIR / 'scaling.png'}")
    return rows + run_rows, exps


if __name__ == "__main__":
    main("--quick" in sys.argv)
