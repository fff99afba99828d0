"""The honest baseline: what a user would write instead of ``hapsplan run``.

A plain script that solves the same problem with the same inputs and budget, written the
straightforward vectorised way: pymoo's NSGA-II (population 50, 100 generations, its default
SBX, polynomial mutation and duplicate elimination) on the 25-gene encoding (a count gene
rounded to 1..8 and eight HAPS positions in the region's ENU box, projected into the region
by a repair), two objectives (average 3D CRLB over the receivers, HAPS count), one
``embreex`` occlusion call per generation for every visible receiver -> HAPS link of the
whole population, the 4 x 4 Fisher matrices of all candidates and receivers built with one
``einsum`` and inverted with one batched ``numpy.linalg.inv``. The inputs are the default
Wall Street scenario's: its receivers, the satellites of its epoch (their LOS cast once with
``embreex`` at the start), its error models (``psi`` of LOS and NLOS links), elevation mask,
HAPS region and city mesh; hapsplan is used only to read them.

``python benchmarks/bench_plain_pymoo.py --solve [--seed S]`` runs the script itself (one
process, imports included) and prints its result; ``python benchmarks/bench_plain_pymoo.py``
(or ``run_all.py --only plain_pymoo``) times it against ``python -m hapsplan run --seed S``
with figures and report off, both as fresh processes, alternately, best of N each.

Goal: hapsplan's wall time at most 0.5 x the plain script's.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

N_MAX = 8
POPULATION = 50
GENERATIONS = 100
THRESHOLD_M = 20.0
NO_FIGURES = "[output]\nfigures = false\nreport = false\n"


def solve(seed: int = 1) -> dict:
    """The plain script: build the inputs, run pymoo NSGA-II, return the best plan."""
    from embreex import mesh_construction, rtcore_scene
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem
    from pymoo.core.repair import Repair
    from pymoo.optimize import minimize

    from hapsplan import geodesy
    from hapsplan.scenario import Scenario

    t0 = time.perf_counter()
    scenario = Scenario.wall_street()  # the default problem's inputs
    city, region = scenario.city, scenario.region
    rx = scenario.receivers_enu_m  # (N, 3) city ENU [m]
    n_rx = len(rx)
    scene = rtcore_scene.EmbreeScene()
    _mesh = mesh_construction.TriangleMesh(  # noqa: F841 - keeps the geometry alive
        scene, city.vertices_enu_m.astype(np.float32), city.faces.astype(np.int32)
    )
    sin_mask = np.sin(np.radians(scenario.elevation_mask_deg))
    # receiver "up" in the city frame: the ellipsoid normal at each receiver
    rx_lla = scenario.receivers_lla
    lat, lon = np.radians(rx_lla[:, 0]), np.radians(rx_lla[:, 1])
    up_ecef = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], -1)
    up = geodesy.ecef_to_enu(up_ecef, city.origin_lla) - geodesy.ecef_to_enu(
        np.zeros(3), city.origin_lla
    )

    def occluded(o, d):
        """One embreex call: True where the segment o -> d is blocked."""
        vec = d - o
        dist = np.linalg.norm(vec, axis=-1)
        u = vec / dist[:, None]
        org = (o + 1e-3 * u).astype(np.float32)
        return (
            scene.run(
                org, u.astype(np.float32), dists=(dist - 1e-3).astype(np.float32), query="OCCLUDED"
            )
            >= 0
        )

    # satellites: visible above the mask, LOS cast once
    sats = geodesy.ecef_to_enu(scenario.satellites[0].ecef_m, city.origin_lla)  # (M, 3)
    d = sats[None] - rx[:, None]
    u_sat = d / np.linalg.norm(d, axis=-1, keepdims=True)
    vis_sat = np.einsum("nmj,nj->nm", u_sat, up) >= sin_mask
    blocked = np.zeros(vis_sat.shape, bool)
    n_i, m_i = np.nonzero(vis_sat)
    blocked[n_i, m_i] = occluded(rx[n_i], sats[m_i])
    se, he = scenario.satellite_errors, scenario.haps_errors
    psi_sat = np.where(vis_sat, np.where(blocked, se.psi_nlos_per_m2, se.psi_los_per_m2), 0.0)
    h_sat = np.concatenate([-u_sat, np.ones(u_sat.shape[:-1] + (1,))], -1)
    fim_sat = np.einsum("nm,nmi,nmj->nij", psi_sat, h_sat, h_sat)  # (N, 4, 4)
    links_sat = vis_sat.sum(axis=1)

    # region ENU -> city ENU (both are local tangent frames)
    def to_city(enu_region):
        ecef = geodesy.enu_to_ecef(enu_region.reshape(-1, 3), region.center_lla)
        return geodesy.ecef_to_enu(ecef, city.origin_lla).reshape(enu_region.shape)

    box = region.box_enu_m  # (2, 3)
    xl = np.concatenate([[0.5], np.tile(box[0], N_MAX)])
    xu = np.concatenate([[N_MAX + 0.499], np.tile(box[1], N_MAX)])

    def decode(x):
        counts = np.clip(np.rint(x[:, 0]), 1, N_MAX).astype(int)
        return counts, x[:, 1:].reshape(-1, N_MAX, 3)

    class ProjectIntoRegion(Repair):
        def _do(self, problem, X, **kwargs):
            X = np.array(X, dtype=float)
            X[:, 1:] = region.project(X[:, 1:].reshape(-1, 3)).reshape(len(X), -1)
            return X

    class HapsProblem(Problem):
        def __init__(self):
            super().__init__(n_var=1 + 3 * N_MAX, n_obj=2, xl=xl, xu=xu)

        def _evaluate(self, x, out, *args, **kwargs):
            counts, pos = decode(x)
            active = np.arange(N_MAX)[None, :] < counts[:, None]  # (C, K)
            haps = to_city(pos)  # (C, K, 3)
            d = haps[:, None] - rx[None, :, None]  # (C, N, K, 3)
            u = d / np.linalg.norm(d, axis=-1, keepdims=True)
            vis = (np.einsum("cnkj,nj->cnk", u, up) >= sin_mask) & active[:, None]
            c_i, n_i, k_i = np.nonzero(vis)
            blocked = np.zeros(vis.shape, bool)
            blocked[c_i, n_i, k_i] = occluded(rx[n_i], haps[c_i, k_i])  # one call
            psi = np.where(vis, np.where(blocked, he.psi_nlos_per_m2, he.psi_los_per_m2), 0.0)
            h = np.concatenate([-u, np.ones(u.shape[:-1] + (1,))], -1)
            fim = fim_sat[None] + np.einsum("cnk,cnki,cnkj->cnij", psi, h, h)
            links = links_sat[None] + vis.sum(axis=-1)
            ok = links >= 4  # fewer links: singular, no bound
            eye = np.broadcast_to(np.eye(4), fim.shape)
            inv = np.linalg.inv(np.where(ok[..., None, None], fim, eye))  # batched
            crlb = np.where(ok, np.sqrt(np.trace(inv[..., :3, :3], axis1=-2, axis2=-1)), np.inf)
            f1 = crlb.mean(axis=-1)
            out["F"] = np.column_stack([np.where(np.isfinite(f1), f1, 1e6), counts])

    t_inputs = time.perf_counter() - t0
    res = minimize(
        HapsProblem(),
        NSGA2(pop_size=POPULATION, repair=ProjectIntoRegion()),
        ("n_gen", GENERATIONS),
        seed=seed,
        verbose=False,
    )
    pop = res.pop
    f = pop.get("F")
    feasible = f[:, 0] <= THRESHOLD_M
    best = (
        np.flatnonzero(feasible)[np.lexsort((f[feasible, 0], f[feasible, 1]))[0]]
        if feasible.any()
        else int(np.argmin(f[:, 0]))
    )
    return {
        "count": int(f[best, 1]),
        "mean_crlb_m": float(f[best, 0]),
        "evaluations": int(res.algorithm.evaluator.n_eval),
        "inputs_s": t_inputs,
        "receivers": n_rx,
    }


def before_env() -> dict | None:
    """Environment that runs the hapsplan of ``HAPSPLAN_BENCH_BEFORE_SRC`` (a ``src`` folder
    of an earlier version), to time before and after in one alternating run; else None."""
    src = os.environ.get("HAPSPLAN_BENCH_BEFORE_SRC")
    if not src:
        return None
    return {**os.environ, "PYTHONPATH": str(Path(src).resolve())}


def run(quick: bool = False, seed: int = 1) -> list[dict]:
    """hapsplan (figures and report off) and the plain script, alternately, best of N.

    Every child compiles its imports to bytecode once, in a scratch cache
    (:func:`_util.child_env`), as an installation does; the first round fills the caches and
    is discarded. Wall and CPU times (user + system of the child) are both reported: on a
    busy machine the CPU ratio is the steadier one. With ``HAPSPLAN_BENCH_BEFORE_SRC`` set, an
    earlier hapsplan is timed in the same alternation (its row says "before").
    """
    from _util import child_env, timed_child

    repeat = 3 if quick else 5
    before = before_env()
    best = {k: [float("inf"), float("inf")] for k in ("now", "before", "plain")}
    summaries: dict[str, dict] = {}
    plain_result = None
    with tempfile.TemporaryDirectory(prefix="hapsplan-bench-") as tmp:
        cfg = Path(tmp) / "nofig.toml"
        cfg.write_text(NO_FIGURES, encoding="utf-8")
        cache = Path(tmp) / "pycache"
        plain_cmd = [sys.executable, __file__, "--solve", "--seed", str(seed)]
        for k in range(repeat):
            versions = [("now", None)] + ([("before", before)] if before else [])
            for name, env in versions:
                out = Path(tmp) / f"{name}{k}"
                cmd = [sys.executable, "-m", "hapsplan", "run", "--seed", str(seed)]
                cmd += ["--out", str(out), "--quiet", "--config", str(cfg)]
                wall, cpu, _ = timed_child(cmd, child_env(env, cache))
                if k:  # the first round compiles the bytecode caches
                    best[name] = [min(best[name][0], wall), min(best[name][1], cpu)]
                summaries[name] = json.loads((out / "summary.json").read_text(encoding="utf-8"))
            wall, cpu, proc = timed_child(plain_cmd, child_env(None, cache))
            if k:
                best["plain"] = [min(best["plain"][0], wall), min(best["plain"][1], cpu)]
            plain_result = json.loads(proc.stdout.strip().splitlines()[-1])
    rows = []
    for name in ("before", "now"):
        if name not in summaries:
            continue
        b = summaries[name]["best"]
        rows.append(
            {
                "version": name,
                "problem": f"Wall Street, {POPULATION} x {GENERATIONS}, seed {seed}",
                "hapsplan_s": best[name][0],
                "plain_pymoo_s": best["plain"][0],
                "ratio": best[name][0] / best["plain"][0],
                "hapsplan_cpu_s": best[name][1],
                "plain_pymoo_cpu_s": best["plain"][1],
                "cpu_ratio": best[name][1] / best["plain"][1],
                "hapsplan_best": f"{b['count']} HAPS, {b['mean_crlb_m']:.2f} m",
                "plain_best": f"{plain_result['count']} HAPS, {plain_result['mean_crlb_m']:.2f} m",
            }
        )
    return rows


def main(quick: bool = False) -> list[dict]:
    from _util import table, write_csv

    rows = run(quick)
    print("\n## Full run against a plain pymoo + embreex script (goal ratio <= 0.5)\n")
    print(table(rows))
    write_csv("plain_pymoo", rows)
    return rows


if __name__ == "__main__":
    if "--solve" in sys.argv:
        s = int(sys.argv[sys.argv.index("--seed") + 1]) if "--seed" in sys.argv else 1
        print(json.dumps(solve(s)))
    else:
        main("--quick" in sys.argv)
