"""``hapsplan simulate``: what receivers achieve with a run's plans, by Monte Carlo.

For satellites only (count 0) and for the best configuration of every HAPS count of a finished
run (``summary.json`` ``by_count``), pseudorange errors are drawn from the configured models
and each receiver's fix is solved by the three estimators of :mod:`hapsplan.positioning`
(``docs/achievable.md`` Sec. 4): maximum likelihood on the exact mixture likelihood (``ml``),
the mean-corrected WLS (``wls``) and the naive receiver (``naive``), which does not know which
links are NLOS, weights every link by its source type's nominal LOS ``1 / sigma^2`` and
subtracts no error mean. Beside them stand the bound and the closed forms of
:mod:`hapsplan.achievable` for the same links, so the Monte-Carlo and the closed forms check
each other.

The result is ``simulate.json`` in the run folder (written atomically through
:mod:`hapsplan.rundir`); :mod:`hapsplan.report.achieved` draws it and the report includes it.

The simulation is at the scenario's first epoch (a multi-epoch run's bound per epoch is in
its summary); receivers are simulated in blocks of :data:`RECEIVERS_PER_BLOCK`, each block of
each count with its own random stream spawned from the seed, so the result depends only on the
run, ``trials`` and ``seed``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan import geodesy, rundir
from hapsplan.achievable import error_moments
from hapsplan.positioning import ESTIMATORS, simulate_positioning

if TYPE_CHECKING:
    from hapsplan.scenario import Scenario

__all__ = [
    "SIMULATE",
    "RECEIVERS_PER_BLOCK",
    "PositioningLinks",
    "positioning_links",
    "simulate_count",
    "simulate_run",
]

#: File name of the result in the run folder.
SIMULATE = rundir.SIMULATE
#: Receivers simulated together (bounds memory to about ``trials x 10 x links x 15`` doubles).
RECEIVERS_PER_BLOCK = 10


class PositioningLinks:
    """The links of every receiver for one HAPS configuration, as the Monte Carlo needs them.

    Attributes
    ----------
    receivers_m : (N, 3) float
        Receiver positions in the city ENU frame [m].
    sources_m : (N, L, 3) float
        Satellites, then HAPS, in the same frame [m].
    model_index : (N, L) int
        Index into :attr:`models`: 0 satellite LOS, 1 satellite NLOS, 2 HAPS LOS, 3 HAPS
        NLOS; -1 below the elevation mask (or an inactive HAPS).
    system_index : (N, L) int
        Receiver clock of each link (:attr:`hapsplan.scenario.Scenario.clock_groups`).
    naive_weight_per_m2 : (N, L) float
        The naive receiver's weights: each source type's nominal LOS ``1 / sigma^2``.
    models : list
        The four error models.
    """

    def __init__(self, receivers_m, sources_m, model_index, system_index, naive_w, models):
        self.receivers_m = receivers_m
        self.sources_m = sources_m
        self.model_index = model_index
        self.system_index = system_index
        self.naive_weight_per_m2 = naive_w
        self.models = models


def positioning_links(
    scenario: Scenario, haps_lla: ArrayLike = (), epoch_index: int = 0
) -> PositioningLinks:
    """Receivers, sources, error models and clocks of a configuration at one epoch.

    Parameters
    ----------
    scenario : Scenario
        The scenario (its cached satellite visibility and LOS are reused).
    haps_lla : (K, 3) float
        HAPS latitude [deg], longitude [deg], altitude [m]; ``K`` may be 0.
    epoch_index : int
        Which satellite epoch.

    Returns
    -------
    PositioningLinks
    """
    lla = np.asarray(haps_lla, dtype=float).reshape(-1, 3)
    lk = scenario.satellite_links[epoch_index]
    sats = scenario.satellites[epoch_index]
    n_rx = scenario.n_receivers
    sat_city = geodesy.ecef_to_enu(sats.ecef_m, scenario.city.origin_lla)  # (M, 3)
    sat_clock, haps_clock, _ = scenario.clock_groups
    sat_idx = np.where(lk["visible"], np.where(lk["los"], 0, 1), -1)
    sources = [np.broadcast_to(sat_city, (n_rx,) + sat_city.shape)]
    index = [sat_idx]
    clocks = [np.broadcast_to(sat_clock[epoch_index], sat_idx.shape)]
    if lla.shape[0]:
        enu = scenario.haps_lla_to_region_enu(lla)
        links = scenario.haps_links(enu[None])
        haps_city = scenario.region_to_city_enu(enu)
        sources.append(np.broadcast_to(haps_city, (n_rx,) + haps_city.shape))
        index.append(np.where(links["visible"][0], np.where(links["los"][0], 2, 3), -1))
        clocks.append(np.full((n_rx, lla.shape[0]), haps_clock, dtype=np.int64))
    model_index = np.concatenate(index, axis=1)
    sat_w = 1.0 / error_moments(scenario.satellite_errors.los)[1]
    haps_w = 1.0 / error_moments(scenario.haps_errors.los)[1]
    n_sat = sat_idx.shape[1]
    naive_w = np.where(np.arange(model_index.shape[1]) < n_sat, sat_w, haps_w)
    models = [
        scenario.satellite_errors.los,
        scenario.satellite_errors.nlos,
        scenario.haps_errors.los,
        scenario.haps_errors.nlos,
    ]
    return PositioningLinks(
        np.asarray(scenario.receivers_enu_m),
        np.concatenate(sources, axis=1),
        model_index,
        np.concatenate(clocks, axis=1),
        np.broadcast_to(naive_w, model_index.shape),
        models,
    )


def _finite_mean(x: NDArray[np.float64]) -> float:
    return float(np.mean(x))  # inf (an unobservable receiver) spreads, as in summary.json


def simulate_count(
    scenario: Scenario,
    haps_lla: ArrayLike,
    n_trials: int,
    seed_sequence: np.random.SeedSequence,
) -> dict[str, Any]:
    """Monte-Carlo and closed-form errors of one HAPS configuration (one ``results`` row).

    Parameters
    ----------
    scenario : Scenario
        The run's scenario.
    haps_lla : (K, 3) float
        The configuration; ``K = 0`` for satellites only.
    n_trials : int
        Trials (independent error draws) per receiver.
    seed_sequence : numpy.random.SeedSequence
        The configuration's stream; one child per block of receivers.

    Returns
    -------
    dict
        ``count``, the bound and closed forms (means over receivers), per estimator the mean
        over receivers of its RMSE, bias norm, median and p95, the same percentiles pooled
        over receivers and trials (``ml_p95_m``), the mean per-receiver ratio to the bound,
        and the per-receiver arrays under ``receivers``.
    """
    lla = np.asarray(haps_lla, dtype=float).reshape(-1, 3)
    links = positioning_links(scenario, lla)
    enu = scenario.haps_lla_to_region_enu(lla)[None]
    crlb = scenario.crlb_batch_m(enu)[0, 0]
    wls_cf = scenario.wls_batch_m(enu)[0, 0]
    naive_rms, naive_bias = (a[0, 0] for a in scenario.naive_batch_m(enu))
    n_rx = scenario.n_receivers
    blocks = range(0, n_rx, RECEIVERS_PER_BLOCK)
    streams = seed_sequence.spawn(len(blocks))
    per: dict[str, dict[str, list]] = {
        e: {"rmse": [], "bias": [], "med": [], "p95": [], "norm": []} for e in ESTIMATORS
    }
    for start, stream in zip(blocks, streams, strict=True):
        sl = slice(start, start + RECEIVERS_PER_BLOCK)
        stats = simulate_positioning(
            links.receivers_m[sl],
            links.sources_m[sl],
            links.model_index[sl],
            links.models,
            np.random.default_rng(stream),
            n_trials,
            system_index=links.system_index[sl],
            naive_weight_per_m2=links.naive_weight_per_m2[sl],
        )
        for name, st in stats.items():
            per[name]["rmse"].append(st.rmse_m)
            per[name]["bias"].append(st.bias_norm_m)
            per[name]["med"].append(st.median_m)
            per[name]["p95"].append(st.p95_m)
            per[name]["norm"].append(np.sqrt(np.sum(st.error_m**2, axis=-1)))
    row: dict[str, Any] = {
        "count": int(lla.shape[0]),
        "haps": [{"lat_deg": float(a), "lon_deg": float(b), "alt_m": float(c)} for a, b, c in lla],
        "crlb_mean_m": _finite_mean(crlb),
        "wls_closed_form_mean_m": _finite_mean(wls_cf),
        "naive_closed_form_mean_m": _finite_mean(naive_rms),
        "naive_closed_form_bias_mean_m": _finite_mean(naive_bias),
        "unobservable_receivers": int(np.count_nonzero(~np.isfinite(crlb))),
    }
    arrays: dict[str, list] = {
        "crlb_m": crlb.tolist(),
        "wls_closed_form_m": wls_cf.tolist(),
        "naive_closed_form_m": naive_rms.tolist(),
        "naive_closed_form_bias_m": naive_bias.tolist(),
    }
    with np.errstate(invalid="ignore", divide="ignore"):
        for name in ESTIMATORS:
            rmse = np.concatenate(per[name]["rmse"])
            bias = np.concatenate(per[name]["bias"])
            med = np.concatenate(per[name]["med"])
            p95 = np.concatenate(per[name]["p95"])
            norms = np.concatenate(per[name]["norm"], axis=1)
            pooled = norms[:, np.isfinite(rmse)]
            ratio = rmse / crlb
            row[f"{name}_rmse_mean_m"] = _finite_mean(rmse)
            row[f"{name}_bias_mean_m"] = _finite_mean(bias)
            row[f"{name}_median_mean_m"] = _finite_mean(med)
            row[f"{name}_p95_mean_m"] = _finite_mean(p95)
            row[f"{name}_median_m"] = float(np.median(pooled)) if pooled.size else float("inf")
            row[f"{name}_p95_m"] = float(np.percentile(pooled, 95)) if pooled.size else float("inf")
            finite = np.isfinite(ratio)
            row[f"{name}_ratio_mean"] = float(np.mean(ratio[finite])) if finite.any() else None
            arrays[f"{name}_rmse_m"] = rmse.tolist()
            arrays[f"{name}_bias_m"] = bias.tolist()
            arrays[f"{name}_median_m"] = med.tolist()
            arrays[f"{name}_p95_m"] = p95.tolist()
    row["receivers"] = arrays
    return row


def _positive_trials(trials: Any) -> int:
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)):
        raise ValueError(f"--trials must be a whole number of at least 1, got {trials!r}")
    if trials < 1:
        raise ValueError(f"--trials must be at least 1, got {trials}")
    return int(trials)


def simulate_run(
    run_dir: str | Path,
    trials: int = 2000,
    seed: int = 1,
    *,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Simulate satellites only and every count's best configuration of a finished run.

    Parameters
    ----------
    run_dir : str or Path
        A run folder written by ``hapsplan run`` (``summary.json`` and ``config.toml``).
    trials : int
        Trials per receiver and configuration, >= 1.
    seed : int
        Seed of the error draws, >= 0.
    log : callable, optional
        Called with one line per configuration simulated.

    Returns
    -------
    dict
        The contents of ``simulate.json``: ``{"trials", "seed", "epoch_utc", "estimators",
        "elapsed_s", "receiver_trials_per_s", "results": [row per count, count 0 first]}``
        (rows of :func:`simulate_count`).

    Raises
    ------
    ValueError
        When the folder is not a finished run, or ``trials`` or ``seed`` is not allowed.
    """
    from hapsplan.config import load_config
    from hapsplan.scenario import Scenario

    trials = _positive_trials(trials)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"--seed must be a whole number of at least 0, got {seed!r}")
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ValueError(f"{run_dir} is not a folder (give the folder of a 'hapsplan run')")
    rundir.finished_run(run_dir)
    summary = rundir.read_summary(run_dir / rundir.SUMMARY)
    scenario = Scenario.from_config(load_config(run_dir / rundir.CONFIG))
    configurations = [(0, np.zeros((0, 3)))]
    for key, entry in sorted((summary.get("by_count") or {}).items(), key=lambda kv: int(kv[0])):
        haps = [[h["lat_deg"], h["lon_deg"], h["alt_m"]] for h in entry["haps"]]
        configurations.append((int(key), np.asarray(haps, dtype=float).reshape(-1, 3)))
    streams = np.random.SeedSequence(seed).spawn(len(configurations))
    t0 = time.perf_counter()
    results = []
    for (count, lla), stream in zip(configurations, streams, strict=True):
        t = time.perf_counter()
        results.append(simulate_count(scenario, lla, trials, stream))
        if log is not None:
            r = results[-1]
            log(
                f"{count} HAPS: CRLB {r['crlb_mean_m']:.2f} m, ML {r['ml_rmse_mean_m']:.2f} m, "
                f"WLS {r['wls_rmse_mean_m']:.2f} m, naive {r['naive_rmse_mean_m']:.2f} m "
                f"({time.perf_counter() - t:.1f} s)"
            )
    elapsed = time.perf_counter() - t0
    out = {
        "trials": trials,
        "seed": int(seed),
        "epoch_utc": scenario.epochs_utc[0].isoformat().replace("+00:00", "Z"),
        "estimators": list(ESTIMATORS),
        "naive_weighting": "nominal LOS variance per source type, no NLOS mean subtracted",
        "receivers": scenario.n_receivers,
        "elapsed_s": elapsed,
        "receiver_trials_per_s": trials * scenario.n_receivers * len(results) / elapsed,
        "results": results,
    }
    rundir.atomic_write_text(run_dir / SIMULATE, rundir.summary_json_text(out))
    return out


def read_simulation(run_dir: str | Path) -> dict[str, Any] | None:
    """``simulate.json`` of a run folder, or ``None`` when the run was not simulated."""
    path = Path(run_dir) / SIMULATE
    return rundir.read_summary(path) if path.is_file() else None
