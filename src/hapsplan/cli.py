"""The ``hapsplan`` command line: a thin layer over the Python API.

Only this module prints and turns outcomes into exit statuses; the commands' modules
(scenario, runner, report, baselines, sweep) return data. Those modules are imported when
their command runs, since they pull in scipy, trimesh, matplotlib, pymoo or Dask.

Bad input (files, values, configuration keys) ends with one sentence on stderr and exit
status 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import functools
import gc
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeVar

from hapsplan import __version__
from hapsplan._format import number_text
from hapsplan.config import RunConfig, load_config, parse_config, to_commented_toml
from hapsplan.validate import check_haps_in_region, position_problem

_T = TypeVar("_T")

EXIT_BAD_INPUT = 2
_n = number_text  # every number printed goes through it: no "-0.0", inf "unbounded"


def _haps_arg(text: str) -> tuple[float, float, float]:
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--haps takes LAT,LON,ALT_M (degrees, degrees, metres), got {text!r}"
        ) from None
    problem = position_problem((lat, lon, alt), kind="haps")
    if problem is not None:
        raise argparse.ArgumentTypeError(f"HAPS {text!r} is impossible: {problem}")
    return lat, lon, alt


def _load_run_config(args: argparse.Namespace):
    config = load_config(args.config) if args.config else RunConfig()
    overrides = {}
    if getattr(args, "receivers", None) is not None:
        overrides[("receivers", "count")] = args.receivers
    if getattr(args, "seed", None) is not None:
        overrides[("optimizer", "seed")] = args.seed
    if getattr(args, "population", None) is not None:
        overrides[("optimizer", "population")] = args.population
    if getattr(args, "generations", None) is not None:
        overrides[("optimizer", "generations")] = args.generations
    if getattr(args, "preset", None) is not None:
        overrides[("optimizer", "preset")] = args.preset
    if getattr(args, "out", None) is not None:
        overrides[("output", "dir")] = str(args.out)
    if not overrides:
        return config, {}
    data = config.model_dump(mode="json", exclude_none=True)
    for (section, key), value in overrides.items():
        data.setdefault(section, {})[key] = value
    where = f"{args.config} with command-line overrides" if args.config else "command line"
    return parse_config(data, where=where), {f"{s}.{k}": v for (s, k), v in overrides.items()}


def _cmd_config(args: argparse.Namespace) -> int:
    sys.stdout.write(to_commented_toml(RunConfig()))
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    # scenario pulls in scipy, trimesh and Embree: imported when the command runs, so that
    # ``hapsplan --help`` and ``hapsplan config`` start at once
    from hapsplan.scenario import Scenario

    config, _ = _load_run_config(args)
    scenario = Scenario.from_config(config)
    if args.haps:
        # a HAPS outside the feasible region is refused, or evaluated with one warning each
        for warning in check_haps_in_region(
            args.haps, scenario.region, allow_outside=args.allow_outside
        ):
            print(f"hapsplan: warning: {warning}", file=sys.stderr)
    evaluation = scenario.evaluate(args.haps)
    result = evaluation.to_dict()
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    lat, lon, h = result["region_center_lla"]
    lines = [
        f"city           {result['city']}",
        *_city_load_lines(result.get("city_load")),
        f"epoch (UTC)    {result['epoch_utc']}"
        + (f"  (+{len(result['epochs_utc']) - 1} more)" if len(result["epochs_utc"]) > 1 else ""),
        f"orbits         {result['orbits']}  systems {', '.join(result['constellation'])}",
        f"receivers      {result['receivers']}  ({result['receivers_source']})",
        f"ROI            {_roi_text(result['roi_lla'], evaluation.roi_area_m2)}",
        f"region centre  {_n(lat, 6)} deg, {_n(lon, 6)} deg, {_n(h, 1)} m",
        f"mask           {result['elevation_mask_deg']:g} deg",
        f"satellites     {len(result['satellites'])} above the mask from the region centre:",
    ]
    lines += [
        f"  {s['name']:<28} az {_n(s['az_deg'], 1):>6} deg  el {_n(s['el_deg'], 1):>5} deg"
        for s in result["satellites"]
    ]
    lines += [
        f"LOS share      {_n(100 * result['los_share'], 1)} % of {result['satellite_links']} "
        "receiver-satellite links above the mask",
        f"satellite-only mean 3D CRLB  {_n(result['satellite_only_mean_crlb_m'], 2, ' m')}"
        f"  ({result['satellite_only_unobservable_receivers']} receivers unobservable)",
    ]
    lines += _achievable_lines(result, "satellite_only", "satellite-only")
    if args.haps:
        lines.append(
            f"with {len(args.haps)} HAPS mean 3D CRLB  "
            f"{_n(result['with_haps_mean_crlb_m'], 2, ' m')}"
            f"  ({result['with_haps_unobservable_receivers']} receivers unobservable)"
        )
        lines += _achievable_lines(result, "with_haps", f"with {len(args.haps)} HAPS")
    print("\n".join(lines))


def _achievable_lines(result: dict, prefix: str, label: str) -> list[str]:
    """What receivers achieve beside the bound (docs/achievable.md), as evaluate prints it."""
    if f"{prefix}_mean_wls_rms_m" not in result:
        return []
    return [
        f"{label} mean WLS RMS error  {_n(result[f'{prefix}_mean_wls_rms_m'], 2, ' m')}"
        "  (mean-corrected weighted least squares)",
        f"{label} mean naive RMS error  {_n(result[f'{prefix}_mean_naive_rms_m'], 2, ' m')}"
        f"  (bias {_n(result[f'{prefix}_mean_naive_bias_m'], 2, ' m')}; NLOS not known)",
    ]
    return 0


def _city_load_lines(city_load: dict | None) -> list[str]:
    """The load report as 'hapsplan evaluate' and 'hapsplan run' print it (one line, and
    the warning line when too much of the city was assumed or skipped)."""
    if not city_load:
        return []
    skipped = city_load["skipped"]
    reasons = "; ".join(f"{n} {why}" for why, n in skipped.items())
    line = (
        f"buildings      {city_load['loaded']} loaded: {city_load['heights_from_tag']} heights "
        f"from the data, {city_load['heights_from_levels']} from building:levels, "
        f"{city_load['heights_assumed']} assumed; {city_load['skipped_total']} skipped"
        + (f" ({reasons})" if reasons else "")
    )
    notes = [f"               note: {note}" for note in city_load.get("notes") or ()]
    warning = [f"               {city_load['warning']}"] if city_load["warning"] else []
    return [line, *warning, *notes]


def _roi_text(roi_lla, area_m2: float | None) -> str:
    if not roi_lla:
        return "not recorded"
    corners = ", ".join(f"({_n(lat, 5)}, {_n(lon, 5)})" for lat, lon in roi_lla)
    return f"{len(roi_lla)} vertices, {_n(area_m2 / 1e4, 2)} ha: {corners}"


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line, like every other input error."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: {message} (see '{self.prog} --help').\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``hapsplan`` command."""
    parser = _Parser(
        prog="hapsplan",
        description="Plan HAPS deployments that make GNSS positioning work in dense cities.",
    )
    parser.add_argument("--version", action="version", version=f"hapsplan {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("evaluate", help="evaluate the scenario (satellite-only, or given HAPS)")
    p.add_argument("--config", type=Path, help="TOML configuration (default: Wall Street)")
    p.add_argument(
        "--haps", type=_haps_arg, nargs="+", metavar="LAT,LON,ALT_M", help="HAPS positions"
    )
    p.add_argument("--receivers", type=int, help="number of street receivers")
    p.add_argument(
        "--allow-outside",
        action="store_true",
        help="evaluate HAPS outside the feasible region (with a warning) instead of refusing",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("config", help="print the full default configuration as TOML")
    p.set_defaults(func=_cmd_config)

    p = sub.add_parser("run", help="run the paper's optimisation and write a run folder")
    p.add_argument("--config", type=Path, help="TOML configuration (default: Wall Street)")
    p.add_argument("--out", type=Path, help="run folder (default: runs/<timestamp>)")
    p.add_argument("--seed", type=int, help="optimiser seed")
    p.add_argument("--population", type=int, help="population size N_pop")
    p.add_argument("--generations", type=int, help="number of generations N_g")
    p.add_argument("--receivers", type=int, help="number of street receivers")
    p.add_argument("--preset", choices=["paper", "robust"], help="optimiser preset")
    p.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue an interrupted run")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("report", help="regenerate figures and report.html of a finished run")
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser(
        "simulate", help="Monte-Carlo positioning of a finished run's plans (simulate.json)"
    )
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    p.add_argument(
        "--trials",
        type=_count_arg("--trials", 1),
        default=2000,
        help="trials per receiver (default: 2000)",
    )
    p.add_argument(
        "--seed", type=_count_arg("--seed", 0), default=1, help="seed of the draws (default: 1)"
    )
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("export", help="write the plan of a finished run as GeoJSON or KML")
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR")
    p.add_argument("--format", required=True, choices=["geojson", "kml"], dest="fmt")
    p.add_argument("--out", type=Path, metavar="FILE", help="default: RUN_DIR/plan.<format>")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser("compare", help="compare the optimiser with baselines on equal budgets")
    p.add_argument("--config", type=Path, help="TOML configuration (default: Wall Street)")
    p.add_argument("--seeds", type=int, default=5, help="independent seeds per method")
    p.add_argument("--budget", type=int, help="unique evaluations per run (default: the preset's)")
    p.add_argument("--receivers", type=int, help="number of street receivers")
    p.add_argument("--preset", choices=["paper", "robust"], help="optimiser preset")
    p.add_argument("--out", type=Path, help="folder for compare.csv (default: runs/compare-<ts>)")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("sweep", help="run a grid of configurations on Dask")
    p.add_argument("sweep_file", type=Path, metavar="SWEEP.toml")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://HOST:PORT)")
    p.add_argument(
        "--workers", type=int, help="local workers (default: one per core; 0: serial, in-process)"
    )
    p.add_argument("--out", type=Path, help="sweep folder")
    p.add_argument("--resume", action="store_true", help="skip runs that already completed")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("study", help="cities x search methods x seeds on equal budgets, on Dask")
    p.add_argument("study_file", type=Path, metavar="STUDY.toml")
    p.add_argument("--scheduler", metavar="ADDR", help="Dask scheduler (default: local cluster)")
    p.add_argument("--workers", type=int, help="local worker processes (0: in this process)")
    p.add_argument("--out", type=Path, help="study folder")
    p.add_argument("--resume", action="store_true", help="skip the cells already finished")
    p.set_defaults(func=_cmd_study)
    return parser


class _GenerationProgress:
    """The ``run`` command's progress: a bar on a terminal, else one line per generation.

    Passed to :func:`hapsplan.runner.run_experiment` as its ``progress`` callback; the bar
    starts at the first generation reported (later than 1 on ``--resume``).
    """

    def __init__(self) -> None:
        self._bar = None

    def __call__(self, rec, total: int) -> None:
        text = f"N={rec.best_count} CRLB={rec.best_f1:.2f} m" + (
            "" if rec.best_feasible else " (infeasible)"
        )
        if self._bar is None and sys.stderr.isatty():
            from tqdm import tqdm  # only for a terminal; logs get plain lines

            self._bar = tqdm(total=total, initial=rec.generation - 1, unit="gen", file=sys.stderr)
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)
            self._bar.update(1)
            if rec.generation >= total:
                self.close()
        else:
            print(
                f"generation {rec.generation}/{total}: {text}, {rec.evaluations} evaluations",
                file=sys.stderr,
                flush=True,
            )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


@functools.cache
def _import_run_modules():
    """The modules of a run, imported with the cyclic garbage collector paused, then frozen.

    Their tens of thousands of objects live as long as the process; a full collection that
    walks them all (one comes during the scenario build) costs tens of milliseconds and
    frees nothing. ``gc.freeze`` leaves them out of every later collection. Once per process
    (a caller that runs ``main`` again keeps its later garbage collectable).
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        import hapsplan.optimize
        import hapsplan.runner
        import hapsplan.scenario  # noqa: F401  (run_experiment imports it when it starts)
    finally:
        if enabled:
            gc.enable()
    gc.freeze()
    return hapsplan.runner


def _start_figure_workers(config: RunConfig | None):
    """The run's figure workers, started before the run's modules are imported (this process
    then has one thread and no numpy, so on Linux they are forked in milliseconds:
    :mod:`hapsplan.report.workers`); ``None`` when the run draws no figure, for a resumed
    run (its configuration is read by the run) and where no processes are to be used."""
    if config is None or not (config.output.figures or config.output.report):
        return None
    from hapsplan.report.workers import start_figure_workers

    return start_figure_workers(None, None, config)


def _cmd_run(args: argparse.Namespace) -> int:
    if args.resume is not None:
        config, overrides = None, {}
    else:
        config, overrides = _load_run_config(args)
    workers = _start_figure_workers(config)
    try:
        return _run(args, config, overrides, workers)
    finally:
        if workers is not None:
            workers.close()


def _run(args: argparse.Namespace, config: RunConfig | None, overrides: dict, workers) -> int:
    # numpy, shapely and Embree: imported when the command runs
    runner = _import_run_modules()
    progress = None if args.quiet else _GenerationProgress()

    def answer(summary: dict) -> None:
        # the result line comes as soon as summary.json is written; figures follow
        if progress is not None:
            progress.close()
        _print_run_result(summary)
        sys.stdout.flush()

    try:
        runner.run_experiment(
            config,
            args.resume if args.resume is not None else None,
            resume=args.resume is not None,
            progress=progress,
            overrides=overrides,
            on_summary=answer,
            figure_workers=workers,
        )
    except runner.RunInterrupted as exc:
        print(f"hapsplan: {exc}", file=sys.stderr)
        return 130
    finally:
        if progress is not None:
            progress.close()
    return 0


def _print_run_result(summary: dict) -> None:
    """The ``run`` command's result: the city load lines and one line with the answer."""
    for line in _city_load_lines(summary.get("city_load")):
        print(" ".join(line.split()))  # one line each, without the evaluate column padding
    best = summary["best"]
    with_haps = (
        f"mean 3D CRLB {number_text(best['mean_crlb_m'], 2, ' m')} with {best['count']} HAPS"
    )
    if summary.get("metric", "crlb") != "crlb":  # planned for the WLS error: say it first
        with_haps = (
            f"mean WLS RMS error {number_text(best['mean_objective_m'], 2, ' m')}, {with_haps}"
        )
    satellites = number_text(summary["satellite_only_mean_crlb_m"], 2, " m")
    if summary["outcome"].startswith("satellites alone"):
        # the outcome states the satellite-only bound; the best plan per count is still there
        print(f"{summary['outcome']}; best found {with_haps}; results in {summary['run_dir']}")
    else:
        print(
            f"{summary['outcome']}: {with_haps} (satellite-only {satellites}); "
            f"results in {summary['run_dir']}"
        )


def _cmd_report(args: argparse.Namespace) -> int:
    from hapsplan import report  # matplotlib and plotly: imported when the command runs

    written = report.regenerate(args.run_dir)
    print(f"wrote {len(written)} files to {args.run_dir}")
    return 0


def _count_arg(name: str, least: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} takes a whole number, got {text!r}") from None
        if value < least:
            raise argparse.ArgumentTypeError(f"{name} must be at least {least}, got {value}")
        return value

    return parse


def _cmd_simulate(args: argparse.Namespace) -> int:
    from hapsplan import simulate  # rebuilds the scenario: imported when the command runs

    def progress(msg: str) -> None:
        print(f"simulate: {msg}", file=sys.stderr, flush=True)

    out = simulate.simulate_run(args.run_dir, args.trials, args.seed, log=progress)
    print(
        f"{'HAPS':>4}  {'CRLB':>8}  {'ML':>8}  {'WLS':>8}  {'naive':>8}  {'ML p95':>8}  "
        f"{'ML/CRLB':>7}  {'WLS/CRLB':>8}  {'naive/CRLB':>10}   (means over receivers, m)"
    )
    for r in out["results"]:
        print(
            f"{r['count']:>4}  {_n(r['crlb_mean_m'], 2):>8}  {_n(r['ml_rmse_mean_m'], 2):>8}  "
            f"{_n(r['wls_rmse_mean_m'], 2):>8}  {_n(r['naive_rmse_mean_m'], 2):>8}  "
            f"{_n(r['ml_p95_m'], 2):>8}  {_n(r['ml_ratio_mean'], 3):>7}  "
            f"{_n(r['wls_ratio_mean'], 3):>8}  {_n(r['naive_ratio_mean'], 3):>10}"
        )
    print(
        f"{out['trials']} trials x {out['receivers']} receivers x {len(out['results'])} "
        f"configurations in {out['elapsed_s']:.1f} s "
        f"({out['receiver_trials_per_s']:.0f} receiver-trials/s); wrote "
        f"{Path(args.run_dir) / simulate.SIMULATE} (figure: 'hapsplan report {args.run_dir}')"
    )
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from hapsplan import export  # rebuilds the scenario: imported when the command runs

    if args.out is not None and args.out.is_dir():
        raise ValueError(
            f"--out {args.out} is a folder; give the file to write, e.g. "
            f"{args.out / ('plan.' + args.fmt)}"
        )
    path = export.export_run(args.run_dir, args.fmt, args.out)
    print(f"wrote {path}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from hapsplan import baselines

    config, _ = _load_run_config(args)

    def progress(msg: str) -> None:
        print(f"compare: {msg}", file=sys.stderr, flush=True)

    outcome = baselines.compare_command(
        config, seeds=args.seeds, budget=args.budget, out=args.out, log=progress
    )
    sys.stdout.write(outcome.table.format())
    names = " and ".join(outcome.paths)
    print(f"total wall time {outcome.elapsed_s:.1f} s; wrote {names} to {outcome.out_dir}")
    return 0


def _resumable(
    command: str, path: Path, execute: Callable[..., _T], args: argparse.Namespace
) -> _T | None:
    """``execute(path, ...)`` with the scheduler options of ``args``; None after Ctrl-C.

    On an interrupt it prints how to continue (``hapsplan COMMAND --resume PATH``, with the
    same ``--out``) instead of a traceback; the caller then exits 130.
    """
    try:
        return execute(
            path,
            scheduler=args.scheduler,
            workers=args.workers,
            out=args.out,
            resume=args.resume,
        )
    except KeyboardInterrupt:
        again = f"hapsplan {command} --resume {path}" + (f" --out {args.out}" if args.out else "")
        print(f"hapsplan: {command} interrupted; continue with '{again}'", file=sys.stderr)
        return None


def _cmd_sweep(args: argparse.Namespace) -> int:
    from hapsplan import sweep  # Dask and matplotlib: imported when the command runs

    rows = _resumable("sweep", args.sweep_file, sweep.execute_sweep, args)
    if rows is None:
        return 130
    return 1 if any(row["status"] == "failed" for row in rows.values()) else 0


def _cmd_study(args: argparse.Namespace) -> int:
    from hapsplan import study  # Dask, pymoo and matplotlib: imported when the command runs

    outcome = _resumable("study", args.study_file, study.execute_study, args)
    if outcome is None:
        return 130
    for city, fewest in outcome["fewest"].items():
        print(f"{city}: " + ("no HAPS count" if fewest is None else f"{fewest} HAPS") + " meet tau")
    if "study.html" in outcome["paths"]:
        print(f"report: {outcome['paths']['study.html']}")
    return 1 if outcome["failed"] else 0


def main(argv: Sequence[str] | None = None) -> int:
    """The ``hapsplan`` command line: parse ``argv`` (default: ``sys.argv``), run the
    command, return its exit status (:func:`entry` is the console script)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("hapsplan: interrupted.", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away ('hapsplan evaluate | head'): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes stdout
        return 1
    except (ValueError, OSError) as exc:
        if args.debug:
            raise
        message = " ".join((str(exc).strip() or exc.__class__.__name__).split())
        if not message.endswith((".", "?", "!")):
            message += "."  # every error is one whole sentence
        print(f"hapsplan: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT


def entry() -> int:
    """Entry point of the ``hapsplan`` console script and of ``python -m hapsplan``.

    :func:`main`, after which the process ends without its interpreter's final garbage
    collections: ``gc.freeze`` leaves everything it holds to the operating system. Those
    collections walk every object of numpy, matplotlib and the run's arrays, about 0.1 s of a
    run with figures; every file is written and closed by then, and the ``atexit`` handlers
    still run.
    """
    code = main()
    gc.freeze()
    return code


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(entry())
