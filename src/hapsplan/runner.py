"""The main job: run the paper's experiment and write its results.

``run_experiment`` builds the scenario of a configuration, runs the modified ASDNSGA-II on
the scenario's average 3D CRLB and writes, into the run folder (file names and formats in
:mod:`hapsplan.rundir`):

* ``config.toml``: the resolved configuration (reruns with ``hapsplan run --config``);
* ``checkpoint.json``: the optimiser state after a complete generation (resume), written at
  most every ``[output] checkpoint_interval_s`` seconds, after the last generation and on
  Ctrl-C, so that checkpoints cost a few per cent of the optimisation;
* ``history.csv``: one row per generation;
* ``summary.json``: the result, the per-count statistics and everything needed to rerun it.

Every file is written atomically, so an interrupted or killed run never leaves a
half-written result: ``checkpoint.json`` always holds a complete generation, and
``run --resume`` continues from it to exactly the result of an uninterrupted run with the
same seed. The optimiser state is stored by ``json`` as is (floats by ``repr``; ``inf`` and
``nan`` as ``Infinity`` and ``NaN``), which is what makes the resumed run bit-identical.

Nothing here prints: a caller that wants to watch the run passes a ``progress`` callback.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hapsplan import __version__
from hapsplan.config import RunConfig, is_synthetic_city, to_commented_toml
from hapsplan.optimize import OptimizerSettings
from hapsplan.rundir import (
    CHECKPOINT,
    CONFIG,
    HISTORY,
    SUMMARY,
    atomic_write_text,
    history_csv_text,
    json_ready,
    remove_stale_temporaries,
    summary_json_text,
)
from hapsplan.statistics import receiver_statistics

if TYPE_CHECKING:
    from hapsplan.report.workers import FigureWorkers

__all__ = [
    "CHECKPOINT",
    "CONFIG",
    "HISTORY",
    "SUMMARY",
    "ProgressCallback",
    "run_experiment",
    "RunInterrupted",
    "default_run_dir",
]

#: Least time between two refreshes of history.csv during a run [s].
HISTORY_REFRESH_S = 1.0

#: ``progress(record, total_generations)``, called after each generation with that
#: generation's :class:`hapsplan.optimize.GenerationRecord` and the number of generations
#: the run will have.
ProgressCallback = Callable[[Any, int], None]


class RunInterrupted(Exception):
    """The run was stopped (Ctrl-C) after writing its last complete generation."""

    def __init__(self, run_dir: Path, generation: int) -> None:
        super().__init__(
            f"interrupted after generation {generation}; continue with "
            f"'hapsplan run --resume {run_dir}'"
        )
        self.run_dir = run_dir
        self.generation = generation


def _absolute_paths(config: RunConfig) -> RunConfig:
    """The configuration with its input file paths made absolute.

    ``config.toml`` in the run folder is read back relative to that folder (``--resume``,
    ``hapsplan report``), so a relative input path would name the wrong file there.
    """
    updates = {}
    inputs = (("city", "source"), ("city", "terrain"), ("receivers", "csv"), ("orbits", "path"))
    for section, key in inputs:
        sub = updates.get(section, getattr(config, section))
        value = getattr(sub, key)
        if is_synthetic_city(value):  # "itu-p1410:<environment>" names no file
            continue
        if value is not None and not Path(value).is_absolute():
            updates[section] = sub.model_copy(update={key: Path(value).resolve()})
    return config.model_copy(update=updates) if updates else config


def default_run_dir() -> Path:
    """``runs/<UTC timestamp>`` in the working directory."""
    return Path("runs") / datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")


def run_experiment(
    config: RunConfig,
    run_dir: Path | None = None,
    *,
    resume: bool = False,
    progress: ProgressCallback | None = None,
    overrides: dict[str, Any] | None = None,
    on_generation: Callable[[Any], None] | None = None,
    scenario_factory: Callable[[RunConfig], Any] | None = None,
    on_summary: Callable[[dict[str, Any]], None] | None = None,
    figure_processes: int | None = None,
    figure_workers: FigureWorkers | None = None,
) -> dict[str, Any]:
    """Run the optimisation a configuration describes and write its results.

    Parameters
    ----------
    config : RunConfig
        The validated configuration. With ``resume`` it is read from ``run_dir`` instead.
    run_dir : Path, optional
        Output folder (default ``config.output.dir`` or ``runs/<timestamp>``).
    resume : bool
        Continue the interrupted run in ``run_dir`` from its checkpoint; the result equals
        the uninterrupted run's.
    progress : callable, optional
        ``progress(record, total_generations)`` after each generation (see
        :data:`ProgressCallback`); the command line passes one that draws a progress bar.
    overrides : dict, optional
        Command-line overrides to record in ``summary.json``.
    on_generation : callable, optional
        Called with the optimiser state after each generation (tests use it; raising
        ``KeyboardInterrupt`` there acts like Ctrl-C, which writes that generation's
        checkpoint).
    scenario_factory : callable, optional
        ``scenario_factory(config) -> Scenario``, used instead of
        :meth:`Scenario.from_config` (a sweep worker passes one that reuses the city and
        orbits it has already loaded); it must build the same scenario.
    on_summary : callable, optional
        Called with the summary as soon as ``summary.json`` is written, before the figures,
        report and plan files (the command line prints the result line there).
    figure_processes : int, optional
        Worker processes that draw the figures (:mod:`hapsplan.report.workers`), started
        before the scenario at the lowest CPU priority so that their start-up runs on what
        the scenario and the optimisation leave idle; the figures are shared between them
        and this process (which draws them all while no worker is ready, see
        :class:`hapsplan.report.workers.FigureShare`); 0 draws them in this process;
        default: one with two or three CPUs, one per CPU (at most 4) with more, none with
        one CPU or inside a daemonic process (a sweep's pool worker); see
        :func:`hapsplan.report.workers.default_figure_workers`.
    figure_workers : FigureWorkers, optional
        Figure workers the caller has already started from this configuration
        (:func:`hapsplan.report.workers.start_figure_workers`; the command line starts
        them before it imports the run's modules), used instead of ``figure_processes``;
        their run folder is set here, and the caller closes them.

    Returns
    -------
    dict
        The summary written to ``summary.json``.

    Raises
    ------
    RunInterrupted
        On ``KeyboardInterrupt`` (Ctrl-C, SIGINT) once the first checkpoint exists; the run
        folder then holds the last complete generation.
    ValueError
        When ``run_dir`` already holds a run (and ``resume`` is false), or holds nothing to
        resume.
    """
    from hapsplan.config import load_config
    from hapsplan.optimize import ASDNSGA2, OptimizerState
    from hapsplan.scenario import Scenario

    t_start = time.perf_counter()
    if resume:
        if run_dir is None:
            raise ValueError("--resume needs the folder of the run to continue")
        run_dir = Path(run_dir)
        if not (run_dir / CHECKPOINT).exists():
            raise ValueError(f"{run_dir} has no {CHECKPOINT} to resume from")
        remove_stale_temporaries(run_dir)
        config = load_config(run_dir / CONFIG)
        saved = json.loads((run_dir / CHECKPOINT).read_text(encoding="utf-8"))
        overrides = saved.get("overrides", {})
        elapsed_before = float(saved.get("elapsed_s", 0.0))
    else:
        run_dir = Path(run_dir or config.output.dir or default_run_dir())
        if (run_dir / CHECKPOINT).exists() or (run_dir / SUMMARY).exists():
            raise ValueError(f"{run_dir} already holds a run; choose another --out or use --resume")
        config = _absolute_paths(config)
        elapsed_before = 0.0
    workers = own_workers = None
    draws = config.output.figures or config.output.report
    if draws and figure_workers is not None:
        workers = figure_workers
        workers.run_dir = run_dir
    elif draws:
        from hapsplan.report.workers import start_figure_workers

        # started first, from the configuration itself: their start-up (imports, their own
        # scenario, the early figure) overlaps this process's scenario and optimisation
        workers = own_workers = start_figure_workers(run_dir, figure_processes, config)
    try:
        t0 = time.perf_counter()
        # the scenario first: an input it refuses (a bad receiver file, city or orbit file)
        # ends the run before anything is written
        scenario = (scenario_factory or Scenario.from_config)(config)
        satellite_only = scenario.satellite_only_crlb_m
        t_scenario = time.perf_counter() - t0
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(run_dir / CONFIG, to_commented_toml(config))
    except BaseException:
        if own_workers is not None:
            own_workers.close()  # asked for no figure: ended at once
        raise

    settings = OptimizerSettings.from_config(config)
    spent = {"evaluation": 0.0, "checkpoints": 0.0}  # parts of the optimisation time [s]

    metric_objective = scenario.objective(config.optimizer.metric)

    def objective(haps_enu_m, active):
        t = time.perf_counter()
        try:
            return metric_objective(haps_enu_m, active)
        finally:
            spent["evaluation"] += time.perf_counter() - t

    optimizer = ASDNSGA2(objective, scenario.region, settings, config.optimizer.seed)
    t0 = time.perf_counter()
    state = OptimizerState.from_dict(saved["state"]) if resume else optimizer.initialize()

    interval_s = config.output.checkpoint_interval_s
    last_checkpoint = [-float("inf")]  # when the last checkpoint was written [perf_counter s]
    saved_generation = [-1]  # the generation checkpoint.json holds

    def checkpoint(st, *, force: bool = False) -> None:
        # By time: a checkpoint costs a json dump of the state and two fsyncs, so it is
        # written once checkpoint_interval_s has passed since the optimisation started or the
        # last one was written, and always after the last generation and on Ctrl-C (a
        # process killed within the first interval leaves nothing to resume: under
        # checkpoint_interval_s of work).
        # The state goes to json as is: floats round-trip exactly and inf/nan become
        # Infinity/NaN. json_ready would turn them into null, which does not read back.
        t = time.perf_counter()
        if not force and t - last_checkpoint[0] < interval_s:
            return
        payload = {
            "format": "hapsplan-checkpoint-1",
            "version": __version__,
            "overrides": json_ready(overrides or {}),
            "elapsed_s": elapsed_before + time.perf_counter() - t_start,
            "state": st.to_dict(),
        }
        atomic_write_text(run_dir / CHECKPOINT, json.dumps(payload))
        saved_generation[0] = st.generation
        last_checkpoint[0] = time.perf_counter()
        # history.csv is for watching a run: refreshed at most every HISTORY_REFRESH_S and
        # not flushed to disk (the checkpoint holds the history anyway); the last one, at
        # the end or on Ctrl-C, is written and flushed like every result file
        if t - last_history[0] >= HISTORY_REFRESH_S:
            write_history(st, durable=False)
            last_history[0] = t
        spent["checkpoints"] += time.perf_counter() - t

    def write_history(st, durable: bool = True) -> None:
        text = history_csv_text(st.history, settings.count_max)
        atomic_write_text(run_dir / HISTORY, text, durable=durable)

    last_history = [-float("inf")]

    saved_generation[0] = state.generation if resume else -1
    last_checkpoint[0] = time.perf_counter()
    in_checkpoint = [False]  # Ctrl-C while a checkpoint is written keeps the previous one
    try:
        while state.generation < settings.generations:
            state = optimizer.step(state)
            in_checkpoint[0] = True
            checkpoint(state, force=state.generation >= settings.generations)
            in_checkpoint[0] = False
            if progress:
                progress(state.history[-1], settings.generations)
            if on_generation is not None:
                on_generation(state)
        if saved_generation[0] != state.generation:
            in_checkpoint[0] = True
            checkpoint(state, force=True)  # a resumed run that had nothing left to do
            in_checkpoint[0] = False
        result = optimizer.finalize(state)
        t_opt = time.perf_counter() - t0

        t0 = time.perf_counter()
        summary = build_summary(config, scenario, result, overrides or {}, satellite_only)
        summary["run_dir"] = str(run_dir)
        summary["elapsed_s"] = elapsed_before + time.perf_counter() - t_start
        summary["timing_s"] = {
            "scenario": t_scenario,
            "optimisation": t_opt,
            **spent,  # within the optimisation: objective calls, checkpoint files
            "resumed": bool(resume),
        }
        atomic_write_text(run_dir / HISTORY, history_csv_text(result.history, settings.count_max))
        atomic_write_text(run_dir / SUMMARY, summary_json_text(summary))
        if on_summary is not None:
            on_summary(summary)  # the answer first; the files below only draw and export it

        # the output modules (the report's libraries; shapely and simplekml) are imported
        # once the answer is written, the report's only when it is drawn, and the plan
        # files' once the figures are under way
        def plan_files() -> None:
            from hapsplan import export

            export.write_plan_files(run_dir, export.plan_from_scenario(scenario, summary))

        if config.output.figures or config.output.report:
            from hapsplan import report

            # the plan files are written while a worker draws (before this process draws)
            report.write_all(
                run_dir,
                scenario=scenario,
                summary=summary,
                config=config,
                workers=workers,
                meanwhile=plan_files,
            )
        else:
            plan_files()
        summary["timing_s"]["outputs"] = time.perf_counter() - t0
        atomic_write_text(run_dir / SUMMARY, summary_json_text(summary))
    except KeyboardInterrupt:
        # ``state`` is the last complete generation (a step returns a new state and leaves
        # the old one as it was); it is written unless Ctrl-C came while writing a checkpoint
        first = not (run_dir / CHECKPOINT).exists()  # Ctrl-C within the first interval
        if first or (not in_checkpoint[0] and state.generation > saved_generation[0]):
            checkpoint(state, force=True)
        saved = json.loads((run_dir / CHECKPOINT).read_text(encoding="utf-8"))
        write_history(OptimizerState.from_dict(saved["state"]))  # as far as the checkpoint
        raise RunInterrupted(run_dir, int(saved["state"]["generation"])) from None
    finally:
        if own_workers is not None:
            own_workers.close()
    return summary


def best_configurations_by_count(scenario, result) -> dict[int, np.ndarray]:
    """Best HAPS positions (region ENU [m]) of each count in the final population."""
    state = result.state
    out: dict[int, np.ndarray] = {}
    for count in np.unique(state.counts):
        members = np.flatnonzero(state.counts == count)
        best = members[np.argmin(state.f1[members])]
        out[int(count)] = np.asarray(state.positions[best, :count])
    return out


def build_summary(config, scenario, result, overrides, satellite_only) -> dict[str, Any]:
    """The contents of ``summary.json``."""
    region = scenario.region
    best_lla = region.to_lla(np.asarray(result.best_positions_enu_m).reshape(-1, 3))
    per_count = {}
    metric = config.optimizer.metric
    for count, enu in sorted(best_configurations_by_count(scenario, result).items()):
        lla = scenario.region.to_lla(enu.reshape(-1, 3))
        crlb = scenario.crlb_m(lla)
        per_count[str(count)] = {
            "haps": [_haps_dict(p) for p in lla],
            **receiver_statistics(crlb),
            **achievable_statistics(scenario, lla),
        }
    epochs = [e.isoformat().replace("+00:00", "Z") for e in scenario.epochs_utc]
    best_crlb = scenario.crlb_m(best_lla)
    # on the objective's footing: over several epochs, time_aggregate of per-epoch means
    satellite_only_mean = float(scenario.mean_crlb_m(np.zeros((1, 0, 3)))[0])
    satellite_only_objective = float(scenario.objective(metric)(np.zeros((1, 0, 3)))[0])
    threshold = config.optimizer.threshold_m
    satellites_suffice = satellite_only_objective <= threshold
    on_metric = "" if metric == "crlb" else " on the WLS RMS error"
    lowest_by_count = {str(k): float(v) for k, v in sorted(result.lowest_f1_by_count.items())}
    if metric == "crlb":
        best_mean_crlb, lowest_crlb_by_count = float(result.best_f1), lowest_by_count
    else:  # the bound of the configurations planned for the WLS, on the objective's footing
        best_mean_crlb = float(
            scenario.mean_crlb_m(scenario.haps_lla_to_region_enu(best_lla)[None])[0]
        )
        lowest_crlb_by_count = {
            str(k): float(
                scenario.mean_crlb_m(
                    scenario.haps_lla_to_region_enu(
                        np.array([[h["lat_deg"], h["lon_deg"], h["alt_m"]] for h in v["haps"]])
                    )[None]
                )[0]
            )
            for k, v in per_count.items()
        }
    summary = {
        "hapsplan_version": __version__,
        "best": {
            "count": int(result.best_count),
            "mean_crlb_m": best_mean_crlb,
            "feasible": bool(result.best_feasible),
            "haps": [_haps_dict(p) for p in best_lla],
            "receivers": receiver_statistics(best_crlb),
            "mean_objective_m": float(result.best_f1),
            **achievable_statistics(scenario, best_lla),
        },
        "outcome": (
            f"satellites alone meet τ{on_metric} ({satellite_only_objective:.2f} m ≤ "
            f"{threshold:g} m); no HAPS needed"
            if satellites_suffice
            else f"{result.best_count} HAPS meet the {config.optimizer.threshold_m:g} m "
            f"threshold{on_metric}"
            if result.best_feasible
            else f"no HAPS count up to {config.haps.count_max} meets the "
            f"{config.optimizer.threshold_m:g} m threshold{on_metric}; the best "
            + ("mean 3D CRLB" if metric == "crlb" else "mean WLS RMS error")
            + " found is reported"
        ),
        "metric": metric,
        "satellite_only_mean_objective_m": satellite_only_objective,
        "lowest_mean_objective_m_by_count": lowest_by_count,
        **{f"satellite_only_{k}": v for k, v in achievable_statistics(scenario, ()).items()},
        "satellite_only_mean_crlb_m": satellite_only_mean,
        "satellite_only": receiver_statistics(satellite_only),
        "lowest_mean_crlb_m_by_count": lowest_crlb_by_count,
        "by_count": per_count,
        "threshold_m": config.optimizer.threshold_m,
        "evaluations": int(result.evaluations),
        "los_share_satellites": scenario.satellite_los_share(),
        "city_load": scenario.city.load_report.to_dict(),
        "settings": {
            "seed": config.optimizer.seed,
            "preset": config.optimizer.preset,
            "population": result.settings.population,
            "generations": result.settings.generations,
            "optimizer": result.settings.to_dict(),
            "epoch_utc": epochs[0],
            "epochs_utc": epochs,
            "time_aggregate": scenario.time_aggregate,
            "metric": metric,
            "clock_per_system": scenario.clock_per_system,
            "haps_time_reference": scenario.haps_time_reference,
            "constellation": scenario.provenance.get("systems"),
            "orbits": scenario.provenance.get("orbits"),
            "elevation_mask_deg": scenario.elevation_mask_deg,
            "receivers": {
                "count": scenario.n_receivers,
                "source": scenario.provenance.get("receivers"),
                "seed": config.receivers.seed,
            },
            "city": scenario.provenance.get("city"),
            "region_center_lla": [float(v) for v in region.center_lla],
            "package_version": __version__,
            "overrides": overrides,
            "config": config.model_dump(mode="json"),
        },
    }
    if len(scenario.epochs_utc) > 1:
        per_epoch = scenario.crlb_batch_m(scenario.haps_lla_to_region_enu(best_lla)[None])[
            :, 0
        ].mean(axis=-1)
        sat_epoch = scenario.crlb_batch_m(np.zeros((1, 0, 3)))[:, 0].mean(axis=-1)
        summary["by_epoch"] = [
            {"epoch_utc": e, "best_mean_crlb_m": float(b), "satellite_only_mean_crlb_m": float(s)}
            for e, b, s in zip(epochs, per_epoch, sat_epoch, strict=True)
        ]
    return summary


def achievable_statistics(scenario, haps_lla) -> dict[str, dict[str, float]]:
    """What receivers achieve beside the bound, for one HAPS configuration (``summary.json``).

    Returns
    -------
    dict
        ``wls_rms`` (the mean-corrected WLS, ``docs/achievable.md`` eq. (2)), ``naive_rms``
        and ``naive_bias`` (RMS error and bias norm of a receiver that weights links by
        their source's nominal LOS variance and ignores NLOS means, eq. (3)), each the
        :func:`hapsplan.statistics.receiver_statistics` of the per-receiver values [m].
    """
    naive_rms, naive_bias = scenario.naive_error_m(haps_lla)
    return {
        "wls_rms": receiver_statistics(scenario.wls_rms_m(haps_lla)),
        "naive_rms": receiver_statistics(naive_rms),
        "naive_bias": receiver_statistics(naive_bias),
    }


def _haps_dict(lla) -> dict[str, float]:
    return {"lat_deg": float(lla[0]), "lon_deg": float(lla[1]), "alt_m": float(lla[2])}
