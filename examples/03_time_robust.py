"""A HAPS plan that holds over a day: the single-epoch optimum against time-robust optima.

The default Wall Street run (full budget: population 50, 100 generations, seed 1) is
optimised at the pinned epoch only, and over 48 epochs (every 30 min for 24 h) with the
per-epoch average CRLBs combined by their mean and by their maximum. Every plan (the chosen
one, and the best of 3, 4 and 5 HAPS) is then evaluated at each epoch of the window.
Takes about 20 s.

Run: python examples/03_time_robust.py
"""

import tempfile
from datetime import timedelta
from pathlib import Path

import numpy as np

from hapsplan.config import parse_config
from hapsplan.orbits import DEFAULT_EPOCH_UTC as T0
from hapsplan.runner import run_experiment
from hapsplan.scenario import Scenario

END = T0 + timedelta(hours=23.5)
WINDOW = {"window_start_utc": T0, "window_end_utc": END, "window_step_s": 1800.0}
window = Scenario.from_config(parse_config({"orbits": WINDOW}))


def optimise(orbits: dict) -> dict:
    config = parse_config({"orbits": orbits, "output": {"figures": False, "report": False}})
    with tempfile.TemporaryDirectory() as tmp:
        return run_experiment(config, Path(tmp) / "run", progress=False)


def over_window(haps: list) -> np.ndarray:
    """Average 3D CRLB over the receivers at each epoch of the window [m]."""
    lla = np.array([[h["lat_deg"], h["lon_deg"], h["alt_m"]] for h in haps]).reshape(-1, 3)
    return window.crlb_batch_m(window.haps_lla_to_region_enu(lla)[None])[:, 0].mean(axis=-1)


def show(name: str, crlb: np.ndarray, tau: float = 20.0) -> None:
    print(
        f"{name:<28} mean {crlb.mean():6.2f}  max {crlb.max():6.2f}  "
        f"p95 {np.percentile(crlb, 95):6.2f} m, above tau at {np.sum(crlb > tau):2d}/{crlb.size}"
    )


print(
    f"{window.n_receivers} receivers, {len(window.epochs_utc)} epochs, {T0:%Y-%m-%d %H:%M}Z +24 h"
)
show("satellites only", over_window([]))
plans = {
    "single epoch": optimise({}),
    "window, mean": optimise({**WINDOW, "time_aggregate": "mean"}),
    "window, max": optimise({**WINDOW, "time_aggregate": "max"}),
}
for name, summary in plans.items():
    best = summary["best"]
    show(f"{name}: chosen {best['count']} HAPS", over_window(best["haps"]), summary["threshold_m"])
for count in ("3", "4", "5"):
    for name, summary in plans.items():
        if count in summary["by_count"]:
            show(f"{name}: best {count} HAPS", over_window(summary["by_count"][count]["haps"]))
