"""Runs the optimiser and the baselines over seeds with equal budgets, and tabulates them."""

from __future__ import annotations

import csv
import io
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hapsplan._format import fixed6_or_inf
from hapsplan.baselines.base import BaselineResult, resolve_budget
from hapsplan.baselines.exhaustive import exhaustive_single
from hapsplan.baselines.grid import cone_grid_cell
from hapsplan.baselines.pairwise import PairwiseTest, elite_rank_keys, pairwise_tests
from hapsplan.baselines.registry import BUDGETED, DISPLAY_NAMES, METHODS
from hapsplan.optimize import OptimizerSettings
from hapsplan.region import HapsRegion
from hapsplan.rundir import atomic_write_text
from hapsplan.scenario import Scenario

if TYPE_CHECKING:
    from hapsplan.config import RunConfig


#: File names written by :func:`compare_command`.
COMPARE_CSV = "compare.csv"
SUMMARY_CSV = "compare_summary.csv"


def _spread(values: Sequence[float]) -> tuple[float, float, float]:
    return float(statistics.median(values)), float(min(values)), float(max(values))


@dataclass
class ComparisonTable:
    """Runs of every method and seed plus the single-HAPS reference, with summaries.

    Attributes
    ----------
    runs : list of BaselineResult
        One per method and seed, in :data:`METHODS` order within each seed.
    reference : BaselineResult or None
        The single-HAPS exhaustive grid.
    budget : int
        Unique evaluations every budgeted run was given.
    seeds : tuple of int
    settings : OptimizerSettings
        Settings of the comparison (count range, ``tau``, population, ...).
    info : dict
        Context for the printed header (receivers, satellite-only CRLB, grid, ...).
    """

    runs: list[BaselineResult]
    reference: BaselineResult | None
    budget: int
    seeds: tuple[int, ...]
    settings: OptimizerSettings
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def methods(self) -> list[str]:
        """Methods present in :attr:`runs`, in table order."""
        present = {r.method for r in self.runs}
        return [m for m in METHODS if m in present] + sorted(present - set(METHODS))

    @property
    def counts(self) -> list[int]:
        """HAPS counts of the table, ``N_min .. N_max``."""
        return list(range(self.settings.count_min, self.settings.count_max + 1))

    def _gap_pct(self, run: BaselineResult) -> float | None:
        if self.reference is None or 1 not in run.lowest_f1_by_count:
            return None
        ref = self.reference.best_f1
        return 100.0 * (run.lowest_f1_by_count[1] / ref - 1.0) if ref > 0 else None

    def summary(self) -> list[dict[str, Any]]:
        """Per-method statistics over seeds (plus the reference), as dicts.

        Keys: ``method``, ``runs``, ``feasible_runs``, ``best_count_mode`` (mode of the
        feasible runs' elite count, ties to the smaller count; None when no run is feasible),
        ``best_count_min``, ``best_count_max``, ``evaluations_median``, ``elapsed_s_median``,
        ``elapsed_s_total``, ``lowest_f1_by_count`` (count -> (median, min, max, runs)) and
        ``count1_gap_pct`` ((median, min, max) of the count-1 best relative to the reference,
        or None).
        """
        out = []
        for method in self.methods:
            runs = [r for r in self.runs if r.method == method]
            out.append(self._summarise(method, runs))
        if self.reference is not None:
            out.append(self._summarise(self.reference.method, [self.reference]))
        return out

    def _summarise(self, method: str, runs: list[BaselineResult]) -> dict[str, Any]:
        feasible = [r.best_count for r in runs if r.best_feasible]
        mode = min(statistics.multimode(feasible)) if feasible else None
        per_count = {}
        for n in self.counts:
            vals = [r.lowest_f1_by_count[n] for r in runs if n in r.lowest_f1_by_count]
            if vals:
                per_count[n] = (*_spread(vals), len(vals))
        gaps = [g for r in runs if (g := self._gap_pct(r)) is not None]
        return {
            "method": method,
            "runs": len(runs),
            "feasible_runs": len(feasible),
            "best_count_mode": mode,
            "best_count_min": min(feasible) if feasible else None,
            "best_count_max": max(feasible) if feasible else None,
            "evaluations_median": float(statistics.median(r.evaluations for r in runs)),
            "elapsed_s_median": float(statistics.median(r.elapsed_s for r in runs)),
            "elapsed_s_total": float(sum(r.elapsed_s for r in runs)),
            "lowest_f1_by_count": per_count,
            "count1_gap_pct": _spread(gaps) if gaps and method != "exhaustive_single" else None,
        }

    def pairwise(self) -> list[PairwiseTest]:
        """Pairwise Mann-Whitney U tests over seeds (:mod:`hapsplan.baselines.pairwise`).

        One family for the elites (ranked by the lexicographic rule of eqs. (1)-(2)), then
        one per HAPS count (the lowest ``f1`` each run found for that count), each
        Holm-corrected over its pairs of methods.
        """
        runs = {m: [r for r in self.runs if r.method == m] for m in self.methods}
        pooled = [r for m in self.methods for r in runs[m]]
        keys = elite_rank_keys(
            [r.best_feasible for r in pooled],
            [r.best_count for r in pooled],
            [r.best_f1 for r in pooled],
        )
        rank = {id(r): k for r, k in zip(pooled, keys, strict=True)}
        out = pairwise_tests(
            {m: [rank[id(r)] for r in rs] for m, rs in runs.items()},
            "elite",
            medians={m: float(np.median([r.best_f1 for r in rs])) for m, rs in runs.items()},
        )
        for n in self.counts:
            out += pairwise_tests(
                {
                    m: [r.lowest_f1_by_count[n] for r in rs if n in r.lowest_f1_by_count]
                    for m, rs in runs.items()
                },
                f"count_{n}",
            )
        return out

    # ------------------------------------------------------------------ CSV
    def to_csv(self, region: HapsRegion | None = None) -> str:
        """``compare.csv``: one row per method and seed, then the reference row.

        Parameters
        ----------
        region : HapsRegion, optional
            When given, the elite positions are written as ``lat lon alt`` triples.
        """
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        header = [
            "method",
            "seed",
            "budget",
            "evaluations",
            "elapsed_s",
            "best_count",
            "best_feasible",
            "best_mean_crlb_m",
            "count1_gap_to_grid_pct",
        ]
        header += [f"lowest_mean_crlb_m_count_{n}" for n in self.counts]
        header += ["best_haps_lla" if region is not None else "best_haps_enu_m"]
        writer.writerow(header)
        rows = list(self.runs) + ([self.reference] if self.reference is not None else [])
        for r in rows:
            gap = self._gap_pct(r) if r.method != "exhaustive_single" else None
            pos = region.to_lla(r.best_positions_enu_m) if region is not None else None
            pts = pos if pos is not None else r.best_positions_enu_m
            writer.writerow(
                [
                    r.method,
                    "" if r.seed is None else r.seed,
                    "" if r.budget is None else r.budget,
                    r.evaluations,
                    f"{r.elapsed_s:.3f}",
                    r.best_count,
                    int(r.best_feasible),
                    fixed6_or_inf(r.best_f1),
                    "" if gap is None else f"{gap:.4f}",
                ]
                + [fixed6_or_inf(r.lowest_f1_by_count.get(n)) for n in self.counts]
                + ["; ".join(" ".join(f"{v:.7f}" for v in p) for p in np.atleast_2d(pts))]
            )
        return buf.getvalue()

    def summary_csv(self) -> str:
        """``compare_summary.csv``: one row per method (and the reference)."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        header = [
            "method",
            "runs",
            "feasible_runs",
            "best_count_mode",
            "best_count_min",
            "best_count_max",
            "evaluations_median",
            "elapsed_s_median",
            "elapsed_s_total",
            "count1_gap_to_grid_pct_median",
            "count1_gap_to_grid_pct_min",
            "count1_gap_to_grid_pct_max",
        ]
        for n in self.counts:
            header += [
                f"lowest_mean_crlb_m_count_{n}_{stat}" for stat in ("median", "min", "max", "runs")
            ]
        writer.writerow(header)
        for row in self.summary():
            gap = row["count1_gap_pct"] or (None, None, None)
            line = [
                row["method"],
                row["runs"],
                row["feasible_runs"],
                _blank(row["best_count_mode"]),
                _blank(row["best_count_min"]),
                _blank(row["best_count_max"]),
                f"{row['evaluations_median']:g}",
                f"{row['elapsed_s_median']:.3f}",
                f"{row['elapsed_s_total']:.3f}",
            ] + [("" if g is None else f"{g:.4f}") for g in gap]
            for n in self.counts:
                stats = row["lowest_f1_by_count"].get(n)
                line += (
                    ["", "", "", 0]
                    if stats is None
                    else [
                        fixed6_or_inf(stats[0]),
                        fixed6_or_inf(stats[1]),
                        fixed6_or_inf(stats[2]),
                        stats[3],
                    ]
                )
            writer.writerow(line)
        return buf.getvalue()

    # ------------------------------------------------------------------ text
    def format(self) -> str:
        """The readable table ``hapsplan compare`` prints."""
        s = self.settings
        info = self.info
        seeds = (
            f"{self.seeds[0]}-{self.seeds[-1]}"
            if list(self.seeds) == list(range(self.seeds[0], self.seeds[0] + len(self.seeds)))
            else ", ".join(map(str, self.seeds))
        )
        lines = [
            f"budget {self.budget} unique evaluations per run, seeds {seeds} "
            f"({len(self.seeds)} runs per method), tau {s.threshold_m:g} m, "
            f"counts {s.count_min}-{s.count_max}, N_pop {s.population}"
        ]
        if "receivers" in info:
            lines.append(
                f"scenario: {info['receivers']} receivers, satellite-only mean 3D CRLB "
                f"{info['satellite_only_m']:.3f} m; optimiser preset {info.get('preset', '?')}"
            )
        if self.reference is not None:
            grid = info.get("grid")
            lines.append(
                f"single-HAPS reference (exhaustive grid{' ' + grid if grid else ''}): "
                f"{self.reference.best_f1:.3f} m, {self.reference.evaluations} evaluations, "
                f"{self.reference.elapsed_s:.1f} s"
            )
        lines.append("")
        head = (
            f"{'method':<16}  {'feasible':<8}  {'best count: mode [range]':<24}  "
            f"{'evaluations':>11}  {'time/run':>8}  count-1 gap to grid: median [min, max]"
        )
        lines += [head, "-" * len(head)]
        summaries = self.summary()
        for row in summaries:
            if row["method"] == "exhaustive_single":
                continue
            mode = row["best_count_mode"]
            count = (
                "none feasible"
                if mode is None
                else f"{mode} [{row['best_count_min']}-{row['best_count_max']}]"
            )
            gap = row["count1_gap_pct"]
            gap_text = "" if gap is None else f"{gap[0]:+.2f} % [{gap[1]:+.2f}, {gap[2]:+.2f}]"
            feasible = f"{row['feasible_runs']}/{row['runs']}"
            lines.append(
                f"{DISPLAY_NAMES.get(row['method'], row['method']):<16}  {feasible:<8}  "
                f"{count:<24}  {row['evaluations_median']:>11g}  "
                f"{row['elapsed_s_median']:>6.1f} s  {gap_text}"
            )
        lines.append("")
        lines.append("lowest mean 3D CRLB [m] by HAPS count: median [min, max] over seeds")
        names = [DISPLAY_NAMES.get(r["method"], r["method"]) for r in summaries]
        grid_cells = []
        for n in self.counts:
            cells = []
            for row in summaries:
                stats = row["lowest_f1_by_count"].get(n)
                if stats is None:
                    cells.append("-")
                elif row["runs"] == 1:
                    cells.append(f"{stats[0]:.3f}")
                else:
                    cells.append(f"{stats[0]:.3f} [{stats[1]:.3f}, {stats[2]:.3f}]")
            grid_cells.append(cells)
        widths = [max(len(names[k]), *(len(c[k]) for c in grid_cells)) for k in range(len(names))]
        lines.append(
            f"{'count':>5}  " + "  ".join(f"{n:<{w}}" for n, w in zip(names, widths, strict=True))
        )
        for n, cells in zip(self.counts, grid_cells, strict=True):
            lines.append(
                f"{n:>5}  " + "  ".join(f"{c:<{w}}" for c, w in zip(cells, widths, strict=True))
            )
        tests = [t for t in self.pairwise() if t.measure == "elite"]
        if len(self.seeds) > 1 and tests:
            lines.append("")
            lines.append(
                "pairwise two-sided Mann-Whitney U tests of the elites over seeds (fewest HAPS "
                "meeting tau, then lowest f1), Holm-corrected; A12 = P(first better)"
            )
            for t in tests:
                name_a = DISPLAY_NAMES.get(t.method_a, t.method_a)
                name_b = DISPLAY_NAMES.get(t.method_b, t.method_b)
                p_text = "-" if not np.isfinite(t.p_value) else f"{t.p_value:.4f}"
                holm_text = "-" if not np.isfinite(t.p_holm) else f"{t.p_holm:.4f}"
                lines.append(
                    f"  {name_a:<16} vs {name_b:<16}  p {p_text:>6}  Holm {holm_text:>6}  "
                    f"A12 {t.a12:.2f}"
                )
        return "\n".join(line.rstrip() for line in lines) + "\n"


def _blank(value: Any) -> Any:
    return "" if value is None else value


def compare(
    scenario: Scenario,
    settings: OptimizerSettings,
    seeds: Sequence[int],
    budget: int | None = None,
    *,
    methods: Sequence[str] = METHODS,
    grid: tuple[int, int, int] = (180, 80, 4),
    refine_levels: int = 6,
    refine_top: int = 8,
    reference: bool = True,
    log: Callable[[str], None] | None = None,
) -> ComparisonTable:
    """Run the ASDNSGA-II and the budgeted baselines over seeds with equal budgets.

    Every method gets the same budget of unique evaluations on ``scenario.mean_crlb_m`` and
    the same settings (count range, ``tau``, population and operator parameters where a
    method has them). The budget is rounded down to a multiple of ``N_pop`` (what the
    generational ASDNSGA-II can spend exactly) so that all budgets are equal. The single-HAPS
    exhaustive grid runs once, outside the budget.

    Parameters
    ----------
    scenario : Scenario
    settings : OptimizerSettings
        The ASDNSGA-II's settings (its preset); also the others' count range, ``tau``,
        population and operator parameters.
    seeds : sequence of int
        Independent seeds; each method runs once per seed.
    budget : int, optional
        Unique evaluations per run (default :func:`default_budget` of ``settings``).
    methods : sequence of str
        Subset of :data:`METHODS`.
    grid : (int, int, int)
        Cells ``(n_az, n_el, n_alt)`` of the exhaustive grid.
    refine_levels, refine_top : int
        Refinement of the exhaustive grid (:func:`exhaustive_single`).
    reference : bool
        Run the single-HAPS exhaustive grid (False: no reference, no count-1 gaps).
    log : callable, optional
        Receives one progress line per run.

    Returns
    -------
    ComparisonTable
    """
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("compare needs at least one seed")
    unknown = [m for m in methods if m not in BUDGETED]
    if unknown:
        raise ValueError(f"unknown methods {unknown}; choose from {list(BUDGETED)}")
    requested = resolve_budget(budget, settings)
    pop = settings.population
    if requested < pop:
        raise ValueError(f"the budget ({requested}) must be at least one population ({pop})")
    effective = pop * (requested // pop)
    say = log if log is not None else (lambda _msg: None)
    if effective != requested:
        say(
            f"budget {requested} rounded down to {effective}, a multiple of N_pop = {pop}, "
            "so that every method gets the same number of evaluations"
        )
    satellite_only = float(np.mean(scenario.satellite_only_crlb_m))  # warms the link cache
    objective = scenario.mean_crlb_m
    region = scenario.region
    runs: list[BaselineResult] = []
    total = len(seeds) * len(methods)
    for i, seed in enumerate(seeds):
        for j, method in enumerate(methods):
            res = BUDGETED[method](objective, region, settings, seed, effective)
            runs.append(res)
            say(
                f"[{i * len(methods) + j + 1}/{total}] {method} seed {seed}: "
                f"{res.best_count} HAPS, mean 3D CRLB {res.best_f1:.3f} m"
                f"{'' if res.best_feasible else ' (infeasible)'}, "
                f"{res.evaluations} evaluations, {res.elapsed_s:.1f} s"
            )
    ref = None
    if reference:
        ref = exhaustive_single(
            objective,
            region,
            *grid,
            refine_levels=refine_levels,
            refine_top=refine_top,
            settings=settings,
        )
        say(
            f"exhaustive single-HAPS grid: mean 3D CRLB {ref.best_f1:.3f} m, "
            f"{ref.evaluations} evaluations, {ref.elapsed_s:.1f} s"
        )
    n_az, n_el, n_alt = grid
    cell = cone_grid_cell(region, n_az, n_el, n_alt)
    return ComparisonTable(
        runs=runs,
        reference=ref,
        budget=effective,
        seeds=seeds,
        settings=settings,
        info={
            "receivers": scenario.n_receivers,
            "satellite_only_m": satellite_only,
            "grid": (
                f"{n_az} az x {n_el} el x {n_alt} alt cells of {cell[0]:g} deg x "
                f"{cell[1]:g} deg x {cell[2] / 1000:g} km, {refine_levels} refinement levels "
                f"of the best {refine_top}"
            ),
        },
    )


@dataclass(frozen=True)
class ComparisonOutcome:
    """What :func:`compare_command` did.

    Attributes
    ----------
    table : ComparisonTable
        Every run and the reference; ``table.runs`` are the rows of ``compare.csv`` and
        ``table.summary()`` those of ``compare_summary.csv``; ``table.format()`` is the
        readable table.
    paths : dict[str, Path]
        Files written, by name (``COMPARE_CSV``, ``SUMMARY_CSV``).
    out_dir : Path
        Folder they were written to.
    elapsed_s : float
        Wall time of scenario building, runs and writing [s].
    """

    table: ComparisonTable
    paths: dict[str, Path]
    out_dir: Path
    elapsed_s: float


def compare_command(
    config: RunConfig,
    seeds: int = 5,
    budget: int | None = None,
    out: str | Path | None = None,
    *,
    log: Callable[[str], None] | None = None,
) -> ComparisonOutcome:
    """Compare the methods on the scenario of a run configuration and write the CSV files.

    Builds the scenario and optimiser settings of ``config``, runs :func:`compare` over the
    seeds ``config.optimizer.seed, ..., config.optimizer.seed + seeds - 1`` and writes
    ``compare.csv`` (one row per method and seed, plus the reference) and
    ``compare_summary.csv`` (one row per method) atomically into ``out``. Prints nothing: the
    ``hapsplan compare`` sub-command prints the result.

    Parameters
    ----------
    config : RunConfig
    seeds : int
        Independent seeds per method (at least 1).
    budget : int, optional
        Unique evaluations per run (default ``N_pop + N_g N_pop`` of the configuration).
    out : path, optional
        Output folder (default ``runs/compare-<UTC timestamp>``).
    log : callable, optional
        Receives one progress line per step and run.

    Returns
    -------
    ComparisonOutcome

    Raises
    ------
    ValueError
        If ``seeds`` or ``budget`` is below 1.
    """
    if int(seeds) < 1:
        raise ValueError(f"--seeds must be at least 1, got {seeds}")
    if budget is not None and int(budget) < 1:
        raise ValueError(f"--budget must be at least 1, got {budget}")
    out_dir = Path(
        out
        if out is not None
        else Path("runs") / f"compare-{datetime.now(UTC).strftime('%Y%m%dT%H%M%SZ')}"
    )
    say = log if log is not None else (lambda _msg: None)
    t0 = time.perf_counter()
    scenario = Scenario.from_config(config)
    settings = OptimizerSettings.from_config(config)
    first = config.optimizer.seed
    say(
        f"scenario built in {time.perf_counter() - t0:.1f} s "
        f"({scenario.n_receivers} receivers); running {len(METHODS)} methods x {seeds} seeds"
    )
    table = compare(scenario, settings, range(first, first + int(seeds)), budget, log=say)
    table.info["preset"] = config.optimizer.preset
    elapsed = time.perf_counter() - t0
    paths = {COMPARE_CSV: out_dir / COMPARE_CSV, SUMMARY_CSV: out_dir / SUMMARY_CSV}
    atomic_write_text(paths[COMPARE_CSV], table.to_csv(scenario.region))
    atomic_write_text(paths[SUMMARY_CSV], table.summary_csv())
    return ComparisonOutcome(table=table, paths=paths, out_dir=out_dir, elapsed_s=elapsed)
