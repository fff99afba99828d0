"""LOS stage: hapsplan's visibility throughput against raw embreex on the same rays and mesh.

Rays are the receiver -> HAPS segments the optimiser really casts: the visible links of random
candidate batches (counts 1-8, HAPS drawn in the paper's region) from the default Wall Street
scenario's receivers. hapsplan is timed through ``City.los_pairs`` (validation, float64
segment set-up, float32 cast, threads, Embree); the baseline is
``EmbreeScene.run(origins, dirs, dists=L, query='OCCLUDED')`` on the same float32 rays,
prepared in advance, in one Python thread or split in halves over two.

Goal: ratio (hapsplan rays/s over raw rays/s) >= 0.7 with 1 and with 2 threads.
"""

from __future__ import annotations

import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import best_of_pair, random_candidates, table, write_csv  # noqa: E402


def realistic_rays(scenario, n_rays: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Receiver and HAPS end points (city frame) of ``n_rays`` visible receiver-HAPS links."""
    rx_all, src_all, have, k = [], [], 0, 0
    while have < n_rays:
        haps, active = random_candidates(scenario.region, 50, 8, seed=seed + k)
        links = scenario.haps_links(haps, active)
        c, n, s = np.nonzero(links["visible"])
        city_haps = scenario.region_to_city_enu(haps)
        rx_all.append(scenario.receivers_enu_m[n])
        src_all.append(city_haps[c, s])
        have += len(n)
        k += 1
    return np.vstack(rx_all)[:n_rays], np.vstack(src_all)[:n_rays]


def raw_inputs(rx: np.ndarray, src: np.ndarray, offset_m: float = 1e-3):
    """float32 origins, unit directions and lengths of the segments (what Embree is fed)."""
    d = src - rx
    dist = np.linalg.norm(d, axis=1)
    u = d / dist[:, None]
    o = rx + offset_m * u
    return (
        np.ascontiguousarray(o, dtype=np.float32),
        np.ascontiguousarray(u, dtype=np.float32),
        np.ascontiguousarray(dist - offset_m, dtype=np.float32),
    )


def run(quick: bool = False) -> list[dict]:
    from hapsplan.scenario import Scenario

    scenario = Scenario.wall_street()
    city = scenario.city
    engine = city.engine
    scene = engine._scene
    threads_before = engine.n_threads
    pool = ThreadPoolExecutor(2)
    repeat = 5 if quick else 9
    rows = []
    sizes = (21_000, 200_000) if not quick else (21_000, 100_000)
    rx_all, src_all = realistic_rays(scenario, max(sizes))
    for n_rays in sizes:
        rx, src = rx_all[:n_rays], src_all[:n_rays]
        o, u, L = raw_inputs(rx, src)
        half = n_rays // 2

        def raw1(o=o, u=u, L=L):
            return scene.run(o, u, dists=L, query="OCCLUDED")

        def raw2(o=o, u=u, L=L, half=half):
            f = pool.submit(scene.run, o[half:], u[half:], dists=L[half:], query="OCCLUDED")
            a = scene.run(o[:half], u[:half], dists=L[:half], query="OCCLUDED")
            return a, f.result()

        # same answers first (the comparison is meaningless otherwise)
        los = city.los_pairs(rx, src)
        agree = float(np.mean(los == (raw1() < 0)))
        for threads, raw in ((1, raw1), (2, raw2)):
            engine.n_threads = threads
            t_hp, t_raw = best_of_pair(lambda rx=rx, src=src: city.los_pairs(rx, src), raw, repeat)
            rows.append(
                {
                    "rays": n_rays,
                    "threads": threads,
                    "hapsplan_Mrays_s": n_rays / t_hp / 1e6,
                    "raw_embreex_Mrays_s": n_rays / t_raw / 1e6,
                    "ratio": t_raw / t_hp,
                    "los_share": float(los.mean()),
                    "agreement": agree,
                }
            )
    engine.n_threads = threads_before
    pool.shutdown()
    return rows


def main(quick: bool = False) -> list[dict]:
    rows = run(quick)
    print("\n## LOS stage: City.los_pairs vs raw embreex OCCLUDED (goal ratio >= 0.7)\n")
    print(table(rows))
    write_csv("los", rows)
    return rows


if __name__ == "__main__":
    main("--quick" in sys.argv)
