"""Full run: ``hapsplan run`` on the default problem, from process start to summary.json.

The default Wall Street experiment (population 50, 100 generations, 100 street receivers,
seed 1) runs in a fresh subprocess (``python -m hapsplan run``), once with the figures and
report (the defaults) and once without (``output.figures = false``, ``output.report = false``
from a configuration file). The wall time is measured around the subprocess; its split comes
from ``summary.json``'s ``timing_s``:

* start-up: interpreter start, imports and configuration (wall minus the timed parts);
* scenario: city, receivers, orbits and the satellite LOS;
* optimisation: the generations; within it the objective calls (``evaluation``) and the
  checkpoint and history files written after every generation (``checkpoints``);
* outputs: summary, history and, when enabled, figures and report.

Every child runs from bytecode caches in a scratch folder (``_util.child_env``), filled by
one untimed run of each version first, as an installation does. Peak memory is the child's
maximum resident set size (``os.wait4`` rusage, taken by a small launcher process so that
the benchmark's own memory does not count). A second, in-process profile of the
optimisation alone (no files) gives the share of the wall time spent in ray casting, in the
rest of the objective and in the optimiser itself.

Goals: under 5 s total without figures; peak memory under 500 MB; ray casting the largest
share of the optimisation.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _util import child_env, table, write_csv  # noqa: E402

NO_FIGURES = "[output]\nfigures = false\nreport = false\n"

# A small launcher process runs the command and reports its child's peak RSS: on Linux a
# child's ru_maxrss starts from the RSS of the process it was forked from, so the benchmark
# process itself (hundreds of MB after the other benchmarks) must not be the direct parent.
_LAUNCHER = """
import os, sys, time
t0 = time.perf_counter()
pid = os.fork()
if pid == 0:
    os.execv(sys.executable, [sys.executable] + sys.argv[1:])
_, status, usage = os.wait4(pid, 0)
print(time.perf_counter() - t0, os.waitstatus_to_exitcode(status), usage.ru_maxrss)
"""


# ``hapsplan run`` with the figures drawn by two worker processes whatever the CPU count
# (by default one below report.workers.MANY_CPUS CPUs, and none below MIN_CPUS).
_WITH_WORKERS = (
    "import sys, hapsplan.report.workers as w; w.default_figure_workers = lambda: 2; "
    "from hapsplan.cli import main; raise SystemExit(main(sys.argv[1:]))"
)


#: Rounds of the alternating runs (every variant once per round); the table gives the round
#: with the shortest wall time of each variant, and the spread of outputs / optimisation.
ROUNDS = 5

#: Bytecode cache of the children (``_util.child_env``), set by :func:`run` for its duration.
_PYCACHE: str | None = None


def one_run(
    figures: bool, seed: int = 1, env: dict | None = None, workers: bool = False, pdf: bool = False
) -> dict:
    """Run ``hapsplan run`` once in a subprocess; wall time, split and peak memory.

    ``env``: the environment (an earlier version through ``PYTHONPATH``, see
    :func:`bench_plain_pymoo.before_env`); ``workers``: figures drawn by worker processes;
    ``pdf``: ``[output] formats = ["png", "pdf"]``.
    """
    with tempfile.TemporaryDirectory(prefix="hapsplan-bench-") as tmp:
        out = Path(tmp) / "run"
        entry = ["-c", _WITH_WORKERS] if workers else ["-m", "hapsplan"]
        cmd = [sys.executable, *entry, "run", "--seed", str(seed), "--out", str(out)]
        cmd.append("--quiet")
        if not figures or pdf:
            cfg = Path(tmp) / "output.toml"
            text = NO_FIGURES if not figures else '[output]\nformats = ["png", "pdf"]\n'
            cfg.write_text(text, encoding="utf-8")
            cmd += ["--config", str(cfg)]
        proc = subprocess.run(
            [sys.executable, "-c", _LAUNCHER, *cmd[1:]],
            capture_output=True,
            text=True,
            env=child_env(env, _PYCACHE),
        )
        wall_s, code, maxrss_kb = proc.stdout.strip().splitlines()[-1].split()
        if int(code) != 0:
            raise RuntimeError(f"hapsplan run failed ({code}): {proc.stderr[-2000:]}")
        wall = float(wall_s)
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    timing = summary.get("timing_s", {})
    scen = float(timing.get("scenario", 0.0))
    opt = float(timing.get("optimisation", 0.0))
    outs = float(timing.get("outputs", 0.0))
    label = "off"
    if figures:
        label = "on" + (", PNG + PDF" if pdf else "") + (", 2 worker processes" if workers else "")
    row = {
        "version": "before" if env else "now",
        "figures": label,
        "wall_s": wall,
        "startup_s": wall - scen - opt - outs,
        "scenario_s": scen,
        "optimisation_s": opt,
    }
    for key in ("evaluation", "checkpoints"):
        if key in timing:
            row[f"  {key}_s"] = float(timing[key])
    row["outputs_s"] = outs
    row["checkpoints_share"] = float(timing.get("checkpoints", float("nan"))) / opt
    row["outputs_over_optimisation"] = outs / opt
    row["peak_rss_MB"] = int(maxrss_kb) / 1024.0  # kB on Linux
    row["best_mean_crlb_m"] = summary["best"]["mean_crlb_m"]
    return row


def import_time() -> float:
    """Wall time of a subprocess that only imports what ``hapsplan run`` imports."""
    code = (
        "import hapsplan.cli, hapsplan.runner, hapsplan.config, hapsplan.optimize, "
        "hapsplan.scenario, hapsplan.city, hapsplan.orbits, hapsplan.receivers"
    )
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True)
        best = min(best, time.perf_counter() - t0)
    return best


def in_process_profile(generations: int = 100, seed: int = 1, threads: int = 1) -> dict:
    """Optimisation alone, in this process: ray casting, rest of the objective, optimiser.

    With ``threads=1`` every part runs on the calling thread, so the parts add up to the wall
    time and the shares are exact; with 2 threads the objective's chunks overlap and only the
    total is meaningful.
    """
    from hapsplan.config import RunConfig
    from hapsplan.optimize import ASDNSGA2, OptimizerSettings
    from hapsplan.scenario import Scenario

    config = RunConfig.model_validate({"optimizer": {"seed": seed, "generations": generations}})
    scenario = Scenario.from_config(config)
    _ = scenario.satellite_only_crlb_m
    scenario.city.engine.n_threads = threads
    acc = {"los": 0.0, "rays": 0, "objective": 0.0}
    engine_cls = type(scenario.city.engine)
    occluded = engine_cls.occluded  # every Embree query of the objective goes through it

    def timed_occluded(self, origins, *args, **kwargs):
        t0 = time.perf_counter()
        out = occluded(self, origins, *args, **kwargs)
        acc["los"] += time.perf_counter() - t0
        acc["rays"] += len(origins)
        return out

    def objective(haps, active):
        t0 = time.perf_counter()
        out = scenario.mean_crlb_m(haps, active)
        acc["objective"] += time.perf_counter() - t0
        return out

    engine_cls.occluded = timed_occluded
    try:
        opt = ASDNSGA2(objective, scenario.region, OptimizerSettings.from_config(config), seed)
        t0 = time.perf_counter()
        state = opt.initialize()
        while state.generation < generations:
            state = opt.step(state)
        total = time.perf_counter() - t0
    finally:
        engine_cls.occluded = occluded
    return {
        "threads": threads,
        "optimisation_s": total,
        "ray_casting_s": acc["los"],
        "rest_of_objective_s": acc["objective"] - acc["los"],
        "optimiser_s": total - acc["objective"],
        "ray_casting_share": acc["los"] / total,
        "rays": acc["rays"],
        "Mrays_s_in_run": acc["rays"] / acc["los"] / 1e6 if acc["los"] else float("nan"),
    }


def startup_time(env: dict | None = None, repeat: int = 5) -> float:
    """Interpreter, ``import hapsplan.cli`` and a configuration file read: best of N [s]."""
    with tempfile.TemporaryDirectory(prefix="hapsplan-bench-") as tmp:
        cfg = Path(tmp) / "c.toml"
        cfg.write_text(NO_FIGURES, encoding="utf-8")
        code = "import hapsplan.cli; from hapsplan.config import load_config; "
        code += f"load_config({str(cfg)!r})"
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], check=True, env=child_env(env, _PYCACHE))
            best = min(best, time.perf_counter() - t0)
    return best


def run(quick: bool = False) -> tuple[list[dict], list[dict], float]:
    from bench_plain_pymoo import before_env

    repeat = 1 if quick else ROUNDS
    before = before_env()
    variants = [
        (False, None, False, False),
        (True, None, False, False),
        (True, None, True, False),
        (True, None, False, True),
    ]
    if before:
        variants += [(False, before, False, False), (True, before, False, False)]
    best: dict[int, dict] = {}
    ratios: dict[int, list[float]] = {}  # outputs / optimisation of every round
    global _PYCACHE
    with tempfile.TemporaryDirectory(prefix="hapsplan-bench-pycache-") as cache:
        _PYCACHE = cache
        try:
            for env in (None, before) if before else (None,):  # fill the bytecode caches
                one_run(True, env=env)
            for _ in range(repeat):  # alternating: every variant once per round, best of rounds
                for k, (figures, env, workers, pdf) in enumerate(variants):
                    r = one_run(figures, env=env, workers=workers, pdf=pdf)
                    ratios.setdefault(k, []).append(r["outputs_over_optimisation"])
                    if k not in best or r["wall_s"] < best[k]["wall_s"]:
                        best[k] = r
            rows = [best[k] for k in range(len(variants))]
            for k, r in enumerate(rows):  # the spread over the rounds, beside the best one
                r["rounds"] = len(ratios[k])
                r["outputs_over_optimisation_median"] = statistics.median(ratios[k])
                r["outputs_over_optimisation_min"] = min(ratios[k])
                r["outputs_over_optimisation_max"] = max(ratios[k])
            for r, (_, env, _, _) in zip(rows, variants, strict=True):
                r["startup_cli_s"] = startup_time(env)
        finally:
            _PYCACHE = None
    profiles = [
        min(
            (in_process_profile(threads=t) for _ in range(repeat)),
            key=lambda r: r["optimisation_s"],
        )
        for t in (1, 2)
    ]
    return rows, profiles, import_time()


def main(quick: bool = False) -> tuple[list[dict], list[dict]]:
    rows, profiles, imports = run(quick)
    profile = profiles[0]
    for r in rows:
        if "  checkpoints_s" not in r:  # a runner without the split: estimate it
            # Checkpoint and history files after every generation: subprocess optimisation
            # minus the same optimisation in-process without files (noisy by ~0.1 s).
            r["checkpoints_est_s"] = max(0.0, r["optimisation_s"] - profile["optimisation_s"])
    print("\n## Full run: hapsplan run (default 50 x 100, seed 1), subprocess, best of N\n")
    print(table(rows))
    print(f"\nimports alone (subprocess, incl. interpreter start): {imports:.2f} s")
    print("\nOptimisation in-process (no files), where the time goes (1 thread: exact shares):\n")
    for p in profiles[1:]:  # with threads the parts overlap: only the total is meaningful
        for key in ("ray_casting_s", "rest_of_objective_s", "optimiser_s", "ray_casting_share"):
            p[key] = float("nan")
    print(table(profiles))
    for r in rows:
        r["imports_only_s"] = imports
    write_csv("full_run", rows)
    write_csv("full_run_profile", profiles)
    return rows, profiles


if __name__ == "__main__":
    main("--quick" in sys.argv)
