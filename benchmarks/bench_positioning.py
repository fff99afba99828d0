"""Monte-Carlo positioning: receiver-trials per second of each estimator of hapsplan.positioning.

A "receiver-trial" is one receiver's fix from one draw of its pseudorange errors. The workload
is like the default Wall Street scene with satellites only: 20 receivers, 9 GPS satellites above
the mask each (about 20,000 km away), 86 % of the links NLOS with the paper's Table I models.
Rows:

* ``ml``, ``wls``, ``naive``: :func:`hapsplan.positioning.simulate_positioning` with that one
  estimator (``ml`` includes the least-squares fits it starts from), error draws included;
* ``simulate``: one configuration of ``hapsplan simulate`` (:func:`hapsplan.simulate.
  simulate_count`: links from the scenario, all three estimators, closed forms), on the default
  scene with 20 receivers and three HAPS;
* baselines, on a subset of the same draws, in a Python loop over receiver-trials: for ``wls``
  and ``naive`` the mean-corrected WLS by Gauss-Newton with one ``numpy.linalg.lstsq`` per
  receiver-trial and iteration; for ``ml`` ``scipy.optimize.minimize`` (BFGS) of the exact
  negative log-likelihood per receiver-trial from the mean-corrected WLS fix. The ``ratio``
  column is the speed-up of each estimator over its baseline, measured alternately in the
  same process.

Before timing, the vectorised WLS is checked to agree with the loop to 1e-6 m, and the
vectorised ML likelihood to be at least the BFGS one (to 1e-6) in 99 % of the fixes.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import best_of, best_of_pair, table, write_csv  # noqa: E402


def workload(n_rx: int = 20, n_links: int = 9, seed: int = 0):
    """Receivers, satellites, model indices (0 LOS, 1 NLOS) and the two error models."""
    from hapsplan.errors import PAPER_TABLE_I

    rng = np.random.default_rng(seed)
    az = rng.uniform(0.0, 2 * np.pi, (n_rx, n_links))
    el = np.arcsin(rng.uniform(np.sin(np.radians(10.0)), 1.0, (n_rx, n_links)))
    u = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=-1)
    rx = rng.uniform(-200.0, 200.0, (n_rx, 3))
    src = rx[:, None, :] + 2.2e7 * u
    idx = (rng.uniform(size=(n_rx, n_links)) < 0.86).astype(int)
    sat = PAPER_TABLE_I["satellite"]
    return rx, src, idx, [sat.los, sat.nlos]


def lstsq_loop(rho, src, rx, weight, offset, iterations):
    """Gauss-Newton WLS, one ``numpy.linalg.lstsq`` per receiver-trial and iteration."""
    n_trials, n_rx, _ = rho.shape
    out = np.empty((n_trials, n_rx, 3))
    sw = np.sqrt(weight)
    for t in range(n_trials):
        for r in range(n_rx):
            pos, clock = rx[r].copy(), 0.0
            for _ in range(iterations):
                d = src[r] - pos
                rng = np.linalg.norm(d, axis=1)
                res = rho[t, r] - offset[r] - rng - clock
                h = np.column_stack([-d / rng[:, None], np.ones(len(rng))])
                step = np.linalg.lstsq(h * sw[r][:, None], res * sw[r], rcond=None)[0]
                pos, clock = pos + step[:3], clock + step[3]
            out[t, r] = pos
    return out


def bfgs_loop(rho, src, idx, models, wls_pos, wls_clock):
    """Per receiver-trial BFGS of the exact negative log-likelihood; the likelihoods."""
    from scipy.optimize import minimize

    n_trials, n_rx, _ = rho.shape
    mixtures = [m.as_mixture() if hasattr(m, "as_mixture") else m for m in models]
    out = np.empty((n_trials, n_rx))
    for t in range(n_trials):
        for r in range(n_rx):
            nlos = idx[r] == 1

            def nll(x, t=t, r=r, nlos=nlos):
                res = rho[t, r] - np.linalg.norm(src[r] - x[:3], axis=1) - x[3]
                lp = np.where(nlos, mixtures[1].log_pdf(res), mixtures[0].log_pdf(res))
                return -float(lp.sum())

            x0 = np.append(wls_pos[t, r], wls_clock[t, r, 0])
            out[t, r] = -minimize(nll, x0, method="BFGS", options={"gtol": 1e-8}).fun
    return out


def run(quick: bool = False) -> list[dict]:
    from hapsplan import positioning

    rx, src, idx, models = workload()
    n_trials = 200 if quick else 1000
    n_loop = 20 if quick else 50  # trials of the baseline loop (all receivers)
    repeat = 2 if quick else 3
    table_ = positioning.LinkModelTable.from_models(models)
    weight, offset = 1.0 / table_.variance_m2[idx], table_.mean_m[idx]
    eps = positioning.draw_errors(models, idx, np.random.default_rng(1), n_loop)
    rho = np.linalg.norm(src - rx[:, None], axis=-1)[None] + eps
    ours, _ = positioning.solve_wls(
        rho, src, np.ones(idx.shape, bool), weight, offset, rx, None, positioning.GN_ITERATIONS
    )
    ref = lstsq_loop(rho, src, rx, weight, offset, positioning.GN_ITERATIONS)
    diff = float(np.max(np.abs(ours - ref)))
    assert diff < 1e-6, diff

    n_bfgs = 5  # trials of the ML baseline loop (all receivers)
    wls_clock = positioning.solve_wls(
        rho[:n_bfgs], src, np.ones(idx.shape, bool), weight, offset, rx
    )[1]
    ml_table = positioning.LinkModelTable.from_models(models)
    _, _, ml_ll = positioning.solve_ml_multistart(rho[:n_bfgs], src, idx, ml_table, rx)
    bfgs_ll = bfgs_loop(rho[:n_bfgs], src, idx, models, ours[:n_bfgs], wls_clock)
    ml_not_worse = float(np.mean(ml_ll >= bfgs_ll - 1e-6))
    assert ml_not_worse >= 0.99, ml_not_worse

    def baseline():
        lstsq_loop(rho, src, rx, weight, offset, positioning.GN_ITERATIONS)

    def ml_baseline():
        bfgs_loop(rho[:n_bfgs], src, idx, models, ours[:n_bfgs], wls_clock)

    rows = []
    for est in positioning.ESTIMATORS:

        def ours_fn(est=est):
            positioning.simulate_positioning(
                rx, src, idx, models, np.random.default_rng(2), n_trials, estimators=(est,)
            )

        is_ml = est == "ml"
        t_ours, t_base = best_of_pair(ours_fn, ml_baseline if is_ml else baseline, repeat)
        rate = n_trials * len(rx) / t_ours
        base_rate = (n_bfgs if is_ml else n_loop) * len(rx) / t_base
        rows.append(
            {
                "estimator": est,
                "receivers": len(rx),
                "trials": n_trials,
                "links": idx.shape[1],
                "hapsplan_rx_trials_s": rate,
                "baseline": "scipy BFGS loop" if is_ml else "lstsq GN loop",
                "baseline_rx_trials_s": base_rate,
                "ratio": rate / base_rate,
                "check": f"ll >= BFGS in {ml_not_worse:.1%}" if is_ml else f"max diff {diff:.1e} m",
            }
        )
    rows.append(simulate_row(n_trials, repeat))
    return rows


def simulate_row(n_trials: int, repeat: int) -> dict:
    """``hapsplan simulate`` for one configuration: the default Wall Street scene (20
    receivers) with three HAPS, all three estimators, links built from the scenario."""
    from hapsplan.scenario import Scenario
    from hapsplan.simulate import simulate_count

    sc = Scenario.wall_street(receivers={"count": 20})
    haps = [[40.707, -74.009, 20_000.0], [40.70, -74.0, 19_000.0], [40.712, -74.02, 21_000.0]]
    simulate_count(sc, haps, 2, np.random.SeedSequence(0))  # caches the scenario's geometry
    row = {}

    def fn():
        row.update(simulate_count(sc, haps, n_trials, np.random.SeedSequence(1)))

    t = best_of(fn, repeat)
    return {
        "estimator": "simulate (ml+wls+naive)",
        "receivers": sc.n_receivers,
        "trials": n_trials,
        "links": "9-10 sat + 3 HAPS",
        "hapsplan_rx_trials_s": n_trials * sc.n_receivers / t,
        "baseline": "-",
        "baseline_rx_trials_s": float("nan"),
        "ratio": float("nan"),
        "check": f"WLS MC/closed form {row['wls_rmse_mean_m'] / row['wls_closed_form_mean_m']:.3f}",
    }


def main(quick: bool = False) -> list[dict]:
    rows = run(quick)
    print(
        "\n## Positioning Monte-Carlo: receiver-trials/s (ratio = speed-up over a per-fix loop)\n"
    )
    print(table(rows))
    write_csv("positioning", rows)
    return rows


if __name__ == "__main__":
    main("--quick" in sys.argv)
