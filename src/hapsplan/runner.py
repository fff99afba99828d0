"""The main job: run the paper's experiment and write its results.

``run_experiment`` builds the scenario of a configuration, runs the modified ASDNSGA-II on
the scenario's average 3D CRLB and writes, into the run folder:

* ``config.toml``: the resolved configuration (reruns with ``hapsplan run --config``);
* ``checkpoint.json``: the optimiser state after the last complete generation (resume);
* ``history.csv``: one row per generation;
* ``summary.json``: the result, the per-count statistics and everything needed to rerun it.

Every file is written atomically (a temporary file in the same folder, flushed to disk, then
renamed over the target), so an interrupted or killed run never leaves a half-written result:
``checkpoint.json`` always holds the last complete generation, and ``run --resume`` continues
from it to exactly the result of an uninterrupted run with the same seed. The optimiser state
is stored by ``json`` as is (floats by ``repr``; ``inf`` and ``nan`` as ``Infinity`` and
``NaN``), which is what makes the resumed run bit-identical.
"""

from __future__ import annotations

import csv
import io
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from hapsplan import __version__
from hapsplan.config import RunConfig, to_commented_toml

__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "optimizer_settings",
    "run_experiment",
    "RunInterrupted",
    "receiver_statistics",
    "default_run_dir",
]

CHECKPOINT = "checkpoint.json"
SUMMARY = "summary.json"
HISTORY = "history.csv"
CONFIG = "config.toml"
#: Least time between two refreshes of history.csv during a run [s].
HISTORY_REFRESH_S = 1.0
_UMASK = os.umask(0)
os.umask(_UMASK)
_TMP_SUFFIX = ".tmp"


class RunInterrupted(Exception):
    """The run was stopped (Ctrl-C) after writing its last complete generation."""

    def __init__(self, run_dir: Path, generation: int) -> None:
        super().__init__(
            f"interrupted after generation {generation}; continue with "
            f"'hapsplan run --resume {run_dir}'"
        )
        self.run_dir = run_dir
        self.generation = generation


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically.

    The data go to a temporary file in the same folder, are flushed to disk, and the file
    is renamed over ``path`` (``os.replace``, atomic on POSIX and Windows); the folder entry
    is then flushed too where the platform allows. A crash or signal at any point leaves
    either the old file or the new one, never a mix; on an exception the temporary file is
    removed (a killed process may leave it behind: ``--resume`` deletes such leftovers).
    The file gets the permissions of any new file under the umask (``mkstemp`` makes 0600).

    Parameters
    ----------
    path : Path
        Target file; its folder is created if needed.
    data : bytes
        Contents.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=_TMP_SUFFIX, dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` as UTF-8 (no newline translation) with :func:`atomic_write_bytes`."""
    atomic_write_bytes(path, text.encode("utf-8"))


def _fsync_dir(folder: Path) -> None:
    """Flush a folder's entries (makes a rename durable); a no-op where unsupported."""
    if os.name != "posix":
        return
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _remove_stale_temporaries(run_dir: Path) -> None:
    """Delete the temporary files a killed writer left in a run folder.

    They are named ``.<target>.<random>.tmp`` (here and in :mod:`hapsplan.report`); the
    targets themselves are never touched.
    """
    for tmp in run_dir.glob(f".*.*{_TMP_SUFFIX}"):
        if tmp.is_file():
            tmp.unlink(missing_ok=True)


def _absolute_paths(config: RunConfig) -> RunConfig:
    """The configuration with its input file paths made absolute.

    ``config.toml`` in the run folder is read back relative to that folder (``--resume``,
    ``hapsplan report``), so a relative input path would name the wrong file there.
    """
    updates = {}
    for section, key in (("city", "source"), ("receivers", "csv"), ("orbits", "path")):
        sub = getattr(config, section)
        value = getattr(sub, key)
        if value is not None and not Path(value).is_absolute():
            updates[section] = sub.model_copy(update={key: Path(value).resolve()})
    return config.model_copy(update=updates) if updates else config


def default_run_dir() -> Path:
    """``runs/<UTC timestamp>`` in the working directory."""
    return Path("runs") / datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")


def optimizer_settings(config: RunConfig):
    """The :class:`hapsplan.optimize.OptimizerSettings` a configuration asks for."""
    from dataclasses import replace

    from hapsplan.optimize import OptimizerSettings

    oc = config.optimizer
    settings = OptimizerSettings.preset(oc.preset)
    fields = {
        "population": oc.population,
        "generations": oc.generations,
        "crossover_probability": oc.crossover_probability,
        "mutation_probability": oc.mutation_probability,
        "eta_crossover": oc.eta_crossover,
        "eta_mutation": oc.eta_mutation,
        "d_dec_threshold": oc.d_dec_threshold,
        "d_obj_threshold": oc.d_obj_threshold,
        "blx_alpha": oc.blx_alpha,
        "mutation": oc.mutation,
        "eliminate_duplicates": oc.eliminate_duplicates,
        "count_step_prob": oc.count_step_prob,
    }
    changes = {k: v for k, v in fields.items() if v is not None}
    changes["threshold_m"] = oc.threshold_m
    changes["count_min"] = config.haps.count_min
    changes["count_max"] = config.haps.count_max
    return replace(settings, **changes)


def receiver_statistics(crlb_m: np.ndarray) -> dict[str, float]:
    """Distribution of per-receiver 3D CRLBs [m]: what a planner reads besides the mean."""
    x = np.asarray(crlb_m, dtype=float)
    finite = x[np.isfinite(x)]
    with np.errstate(invalid="ignore", over="ignore"):  # inf (unobservable) spreads as inf/nan
        return _statistics(x, finite)


def _statistics(x: np.ndarray, finite: np.ndarray) -> dict[str, float]:
    mean = float(np.mean(x))
    out = {
        "mean_m": mean,
        "rms_m": float(np.sqrt(np.mean(x**2))),
        "std_m": float(np.std(x)),
        "cv": float(np.std(x) / mean) if np.isfinite(mean) and mean > 0 else float("nan"),
        "median_m": float(np.median(x)),
        # linear interpolation, except next to inf, where the conservative sample is taken
        "p95_m": float(
            np.percentile(x, 95, method="linear" if finite.size == x.size else "higher")
        ),
        "worst_m": float(np.max(x)),
        "worst_receiver": int(np.argmax(x)),
        "unobservable_receivers": int(x.size - finite.size),
    }
    return out


def _json_ready(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_ready(value.tolist())
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if np.isfinite(v) else None  # JSON has no inf; null means unobservable
    return value


def _history_csv(history: list, count_max: int) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    counts = list(range(1, count_max + 1))
    writer.writerow(
        [
            "generation",
            "evaluations",
            "best_count",
            "best_mean_crlb_m",
            "best_feasible",
            "sbx_fraction",
        ]
        + [f"lowest_mean_crlb_m_count_{n}" for n in counts]
    )
    for rec in history:
        row = [
            rec.generation,
            rec.evaluations,
            rec.best_count,
            f"{rec.best_f1:.6f}",
            int(bool(rec.best_feasible)),
            f"{rec.sbx_fraction:.4f}" if rec.sbx_fraction == rec.sbx_fraction else "",
        ]
        row += [
            f"{rec.lowest_f1_by_count[n]:.6f}" if n in rec.lowest_f1_by_count else ""
            for n in counts
        ]
        writer.writerow(row)
    return buf.getvalue()


@dataclass
class _Progress:
    total: int
    enabled: bool
    start_generation: int = 0

    def __post_init__(self) -> None:
        self._bar = None
        if self.enabled and sys.stderr.isatty():
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.total, initial=self.start_generation, unit="gen", file=sys.stderr
            )

    def update(self, rec) -> None:
        if not self.enabled:
            return
        text = f"N={rec.best_count} CRLB={rec.best_f1:.2f} m" + (
            "" if rec.best_feasible else " (infeasible)"
        )
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)
            self._bar.update(1)
        else:
            print(
                f"generation {rec.generation}/{self.total}: {text}, {rec.evaluations} evaluations",
                file=sys.stderr,
                flush=True,
            )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def run_experiment(
    config: RunConfig,
    run_dir: Path | None = None,
    *,
    resume: bool = False,
    progress: bool = True,
    overrides: dict[str, Any] | None = None,
    on_generation: Callable[[Any], None] | None = None,
    scenario_factory: Callable[[RunConfig], Any] | None = None,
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
    progress : bool
        Show a progress bar (one line per generation when stderr is not a terminal).
    overrides : dict, optional
        Command-line overrides to record in ``summary.json``.
    on_generation : callable, optional
        Called with the optimiser state after each generation, once its checkpoint is
        written (tests use it; raising ``KeyboardInterrupt`` there acts like Ctrl-C).
    scenario_factory : callable, optional
        ``scenario_factory(config) -> Scenario``, used instead of
        :meth:`Scenario.from_config` (a sweep worker passes one that reuses the city and
        orbits it has already loaded); it must build the same scenario.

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
        _remove_stale_temporaries(run_dir)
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
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / CONFIG, to_commented_toml(config))

    t0 = time.perf_counter()
    scenario = (scenario_factory or Scenario.from_config)(config)
    satellite_only = scenario.satellite_only_crlb_m
    t_scenario = time.perf_counter() - t0

    settings = optimizer_settings(config)
    spent = {"evaluation": 0.0, "checkpoints": 0.0}  # parts of the optimisation time [s]

    def objective(haps_enu_m, active):
        t = time.perf_counter()
        try:
            return scenario.mean_crlb_m(haps_enu_m, active)
        finally:
            spent["evaluation"] += time.perf_counter() - t

    optimizer = ASDNSGA2(objective, scenario.region, settings, config.optimizer.seed)
    t0 = time.perf_counter()
    state = OptimizerState.from_dict(saved["state"]) if resume else optimizer.initialize()
    bar = _Progress(settings.generations, progress, start_generation=state.generation)

    def checkpoint(st) -> None:
        # The state goes to json as is: floats round-trip exactly and inf/nan become
        # Infinity/NaN. _json_ready would turn them into null, which does not read back.
        t = time.perf_counter()
        payload = {
            "format": "hapsplan-checkpoint-1",
            "version": __version__,
            "overrides": _json_ready(overrides or {}),
            "elapsed_s": elapsed_before + time.perf_counter() - t_start,
            "state": st.to_dict(),
        }
        atomic_write_text(run_dir / CHECKPOINT, json.dumps(payload))
        # history.csv is for watching a run: refreshed at most every HISTORY_REFRESH_S
        # (and always at the end or on Ctrl-C); the checkpoint holds the history anyway
        if t - last_history[0] >= HISTORY_REFRESH_S:
            write_history(st)
            last_history[0] = t
        spent["checkpoints"] += time.perf_counter() - t

    def write_history(st) -> None:
        atomic_write_text(run_dir / HISTORY, _history_csv(st.history, settings.count_max))

    last_history = [-float("inf")]

    if not resume:
        checkpoint(state)
    try:
        while state.generation < settings.generations:
            state = optimizer.step(state)
            checkpoint(state)
            bar.update(state.history[-1])
            if on_generation is not None:
                on_generation(state)
        bar.close()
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
        atomic_write_text(run_dir / HISTORY, _history_csv(result.history, settings.count_max))
        atomic_write_text(run_dir / SUMMARY, json.dumps(_json_ready(summary), indent=2) + "\n")
        if config.output.figures or config.output.report:
            from hapsplan import report

            report.write_all(run_dir, scenario=scenario, summary=summary, config=config)
        summary["timing_s"]["outputs"] = time.perf_counter() - t0
        atomic_write_text(run_dir / SUMMARY, json.dumps(_json_ready(summary), indent=2) + "\n")
    except KeyboardInterrupt:
        bar.close()
        saved = json.loads((run_dir / CHECKPOINT).read_text(encoding="utf-8"))
        write_history(OptimizerState.from_dict(saved["state"]))  # as far as the checkpoint
        raise RunInterrupted(run_dir, int(saved["state"]["generation"])) from None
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
    for count, enu in sorted(best_configurations_by_count(scenario, result).items()):
        lla = scenario.region.to_lla(enu.reshape(-1, 3))
        crlb = scenario.crlb_m(lla)
        per_count[str(count)] = {
            "haps": [_haps_dict(p) for p in lla],
            **receiver_statistics(crlb),
        }
    epochs = [e.isoformat().replace("+00:00", "Z") for e in scenario.epochs_utc]
    best_crlb = scenario.crlb_m(best_lla)
    summary = {
        "hapsplan_version": __version__,
        "best": {
            "count": int(result.best_count),
            "mean_crlb_m": float(result.best_f1),
            "feasible": bool(result.best_feasible),
            "haps": [_haps_dict(p) for p in best_lla],
            "receivers": receiver_statistics(best_crlb),
        },
        "outcome": (
            f"{result.best_count} HAPS meet the {config.optimizer.threshold_m:g} m threshold"
            if result.best_feasible
            else f"no HAPS count up to {config.haps.count_max} meets the "
            f"{config.optimizer.threshold_m:g} m threshold; the best mean 3D CRLB found is reported"
        ),
        # on the objective's footing: over several epochs, time_aggregate of per-epoch means
        "satellite_only_mean_crlb_m": float(scenario.mean_crlb_m(np.zeros((1, 0, 3)))[0]),
        "satellite_only": receiver_statistics(satellite_only),
        "lowest_mean_crlb_m_by_count": {
            str(k): float(v) for k, v in sorted(result.lowest_f1_by_count.items())
        },
        "by_count": per_count,
        "threshold_m": config.optimizer.threshold_m,
        "evaluations": int(result.evaluations),
        "los_share_satellites": scenario.satellite_los_share(),
        "settings": {
            "seed": config.optimizer.seed,
            "preset": config.optimizer.preset,
            "population": result.settings.population,
            "generations": result.settings.generations,
            "optimizer": result.settings.to_dict(),
            "epoch_utc": epochs[0],
            "epochs_utc": epochs,
            "time_aggregate": scenario.time_aggregate,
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


def _haps_dict(lla) -> dict[str, float]:
    return {"lat_deg": float(lla[0]), "lon_deg": float(lla[1]), "alt_m": float(lla[2])}
