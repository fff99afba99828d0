"""Run the whole benchmark suite and write ``benchmarks/results/``.

Usage::

    python benchmarks/run_all.py            # full suite (about 3 minutes on 2 cores)
    python benchmarks/run_all.py --quick    # fewer repetitions and sizes (about 1 minute)
    python benchmarks/run_all.py --only los,crlb

Benchmarks: ``los``, ``crlb``, ``optimizer``, ``full_run``, ``plain_pymoo``, ``scaling``,
``positioning``, ``footprint_load``, ``mitsuba_load``, ``mesh_city`` (see each
``bench_*.py``). Every benchmark prints its table; the headline figures are collected in
``results/summary.md`` (the table the main README quotes), next to one CSV per benchmark and
``results/scaling.png``.
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_crlb  # noqa: E402
import bench_footprint_load  # noqa: E402
import bench_full_run  # noqa: E402
import bench_los  # noqa: E402
import bench_mesh_city  # noqa: E402
import bench_mitsuba_load  # noqa: E402
import bench_optimizer  # noqa: E402
import bench_plain_pymoo  # noqa: E402
import bench_positioning  # noqa: E402
import bench_scaling  # noqa: E402
from _util import RESULTS_DIR, fmt, machine, table  # noqa: E402

BENCHMARKS = (
    "los",
    "crlb",
    "optimizer",
    "full_run",
    "plain_pymoo",
    "scaling",
    "positioning",
    "footprint_load",
    "mitsuba_load",
    "mesh_city",
)


def summary_rows(results: dict) -> list[dict]:
    """One line per headline figure: what, value, goal."""
    rows = []
    for r in results.get("los", []):
        rows.append(
            {
                "benchmark": f"LOS, {r['rays']:,} rays, {r['threads']} thread(s)",
                "hapsplan": f"{r['hapsplan_Mrays_s']:.2f} Mrays/s",
                "baseline": f"raw embreex {r['raw_embreex_Mrays_s']:.2f} Mrays/s",
                "ratio": fmt(r["ratio"]),
                "goal": ">= 0.7",
            }
        )
    for r in results.get("crlb", []):
        rows.append(
            {
                "benchmark": f"CRLB {r['stage']}, {r['links']} links",
                "hapsplan": f"{r['hapsplan_Mevals_s']:.2f} M receiver-evals/s",
                "baseline": f"numpy.linalg.inv {r['numpy_inv_Mevals_s']:.2f} M/s",
                "ratio": fmt(r["ratio"]),
                "goal": "> 1",
            }
        )
    for r in results.get("positioning", []):
        rows.append(
            {
                "benchmark": f"positioning Monte-Carlo, {r['estimator']}, {r['links']} links",
                "hapsplan": f"{r['hapsplan_rx_trials_s']:,.0f} receiver-trials/s",
                "baseline": f"{r['baseline']} {r['baseline_rx_trials_s']:,.1f}/s",
                "ratio": fmt(r["ratio"]),
                "goal": "> 1",
            }
        )
    for r in results.get("optimizer", []):
        rows.append(
            {
                "benchmark": f"optimiser bookkeeping, population {r['population']}",
                "hapsplan": f"{r['hapsplan_ms_per_gen']:.2f} ms/generation",
                "baseline": f"pymoo NSGA-II {r['pymoo_nsga2_ms_per_gen']:.2f} ms/generation",
                "ratio": fmt(r["ratio"]),
                "goal": ">= 1",
            }
        )
    for r in results.get("footprint_load", []):
        rows.append(
            {
                "benchmark": f"load {r['buildings']:,} {r['format']} buildings + Embree scene",
                "hapsplan": f"{r['hapsplan_s']:.2f} s",
                "baseline": f"shapely + trimesh extrude_polygon {r['baseline_s']:.2f} s",
                "ratio": fmt(r["ratio"]),
                "goal": "a few s, > 1",
            }
        )
    for r in results.get("mitsuba_load", []):
        rows.append(
            {
                "benchmark": f"load Mitsuba {r['scene']} ({r['ply_files']:,} PLY files, "
                f"{r['triangles']:,} triangles) + Embree scene",
                "hapsplan": f"{r['hapsplan_s']:.2f} s",
                "baseline": f"trimesh per file {r['trimesh_per_file_s']:.2f} s",
                "ratio": fmt(r["ratio"]),
                "goal": "about 1 s, > 1",
            }
        )
    for r in results.get("plain_pymoo", []):
        rows.append(
            {
                "benchmark": f"hapsplan run, figures off ({r['version']}), against a plain "
                "pymoo NSGA-II + embreex + numpy.linalg.inv script",
                "hapsplan": f"{r['hapsplan_s']:.2f} s ({r['hapsplan_best']})",
                "baseline": f"{r['plain_pymoo_s']:.2f} s ({r['plain_best']})",
                "ratio": fmt(r["ratio"]),
                "goal": "<= 0.5",
            }
        )
    for r in results.get("mesh_city", []):
        rows.append(
            {
                "benchmark": f"mesh city (generated Mitsuba scene): {r['measure']}",
                "hapsplan": r["mesh_scene"],
                "baseline": f"footprint city {r['footprint_city']}",
                "ratio": fmt(r["ratio"]),
                "goal": r["goal"],
            }
        )
    full = results.get("full_run")
    if full:
        runs, profiles = full
        profile = profiles[0]
        parts = ("startup_s", "scenario_s", "optimisation_s", "  checkpoints_s", "outputs_s")
        for r in runs:
            split = ", ".join(f"{k.strip().removesuffix('_s')} {r[k]:.2f}" for k in parts if k in r)
            which = f"figures {r['figures']} ({r.get('version', 'now')})"
            rows.append(
                {
                    "benchmark": f"hapsplan run, {which}",
                    "hapsplan": f"{r['wall_s']:.2f} s ({split}); {r['peak_rss_MB']:.0f} MB",
                    "baseline": "",
                    "ratio": "",
                    "goal": "< 500 MB",
                }
            )
            if "checkpoints_share" in r:
                rows.append(
                    {
                        "benchmark": f"checkpoints / optimisation, {which}",
                        "hapsplan": f"{r['  checkpoints_s']:.3f} s / {r['optimisation_s']:.2f} s",
                        "baseline": "",
                        "ratio": fmt(r["checkpoints_share"]),
                        "goal": "<= 0.05",
                    }
                )
            if r["figures"] != "off":
                rows.append(
                    {
                        "benchmark": f"outputs / optimisation, {which}",
                        "hapsplan": f"{r['outputs_s']:.2f} s / {r['optimisation_s']:.2f} s"
                        + (
                            f"; median {r['outputs_over_optimisation_median']:.2f} of "
                            f"{r['rounds']} rounds ({r['outputs_over_optimisation_min']:.2f}-"
                            f"{r['outputs_over_optimisation_max']:.2f})"
                            if r.get("rounds", 1) > 1
                            else ""
                        ),
                        "baseline": "",
                        "ratio": fmt(r["outputs_over_optimisation"]),
                        "goal": "<= 1",
                    }
                )
            if r["figures"] == "off" and "startup_cli_s" in r:
                rows.append(
                    {
                        "benchmark": f"start-up: python, import hapsplan.cli, read a "
                        f"configuration ({r.get('version', 'now')})",
                        "hapsplan": f"{r['startup_cli_s']:.2f} s",
                        "baseline": "",
                        "ratio": "",
                        "goal": "<= 0.3 s",
                    }
                )
        rows.append(
            {
                "benchmark": "optimisation alone, 1 thread (in-process, no files)",
                "hapsplan": (
                    f"{profile['optimisation_s']:.2f} s: ray casting "
                    f"{profile['ray_casting_s']:.2f} s ({profile['ray_casting_share'] * 100:.0f}%),"
                    f" rest of objective {profile['rest_of_objective_s']:.2f} s, "
                    f"optimiser {profile['optimiser_s']:.2f} s"
                ),
                "baseline": f"{profile['Mrays_s_in_run']:.1f} Mrays/s in the run",
                "ratio": "",
                "goal": "",
            }
        )
        for p in profiles[1:]:
            rows.append(
                {
                    "benchmark": f"optimisation alone, {p['threads']} threads",
                    "hapsplan": f"{p['optimisation_s']:.2f} s",
                    "baseline": "",
                    "ratio": "",
                    "goal": "",
                }
            )
    scaling = results.get("scaling")
    if scaling:
        scaled, exps = scaling
        for r in (r for r in scaled if r["series"] == "run: receivers"):
            rows.append(
                {
                    "benchmark": f"scale: hapsplan run, {r['size']:,} receivers, 50 x "
                    f"{r['generations']}, figures off",
                    "hapsplan": f"{r['wall_s']:.1f} s: optimisation {r['per_generation_s']:.3f} "
                    f"s/generation, outputs {r['outputs_s']:.1f} s; {r['peak_rss_MB']:.0f} MB",
                    "baseline": f"x 100 generations: {r['per_generation_s'] * 100:.0f} s",
                    "ratio": "",
                    "goal": "linear; < 2 GB",
                }
            )
        for e in exps:
            rows.append(
                {
                    "benchmark": f"scaling: {e['measure'][:-2]} vs {e['series']}",
                    "hapsplan": f"exponent {e['exponent']:.2f}",
                    "baseline": f"{e['from']} -> {e['to']}",
                    "ratio": "",
                    "goal": "",
                }
            )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions and sizes")
    parser.add_argument("--only", help="comma-separated subset of " + ", ".join(BENCHMARKS))
    args = parser.parse_args(argv)
    chosen = BENCHMARKS if not args.only else tuple(args.only.split(","))
    unknown = set(chosen) - set(BENCHMARKS)
    if unknown:
        parser.error(f"unknown benchmark(s): {', '.join(sorted(unknown))}")
    modules = {
        "los": bench_los,
        "crlb": bench_crlb,
        "optimizer": bench_optimizer,
        "full_run": bench_full_run,
        "plain_pymoo": bench_plain_pymoo,
        "scaling": bench_scaling,
        "positioning": bench_positioning,
        "footprint_load": bench_footprint_load,
        "mitsuba_load": bench_mitsuba_load,
        "mesh_city": bench_mesh_city,
    }
    t0 = time.perf_counter()
    results = {name: modules[name].main(args.quick) for name in chosen}
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    header = (
        f"# hapsplan benchmarks\n\n{stamp}; {machine()}; "
        f"`python benchmarks/run_all.py{' --quick' if args.quick else ''}` "
        f"({time.perf_counter() - t0:.0f} s)\n\n"
    )
    text = header + table(summary_rows(results)) + "\n"
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    (RESULTS_DIR / "summary.md").write_text(text, encoding="utf-8")
    print("\n" + text)
    print(f"results in {RESULTS_DIR}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
