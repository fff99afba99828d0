"""The summary figure of a sweep: the HAPS count each run needs against its threshold."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hapsplan._format import csv_cell
from hapsplan.report import style as report_style
from hapsplan.sweep.plan import Sweep

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["FIGURE_STEM", "fig_min_count_vs_threshold", "write_summary_figure"]

FIGURE_STEM = "sweep_min_count_vs_threshold"
_THRESHOLD_KEY = "optimizer.threshold_m"


def _is_spread_key(key: str) -> bool:
    """Grid keys whose values are repetitions of one design (their spread is plotted)."""
    last = key.rsplit(".", 1)[-1]
    return last == "seed" or "epoch" in last


def fig_min_count_vs_threshold(
    sweep: Sweep, rows: Mapping[str, Mapping[str, Any]], *, width_in: float | None = None
) -> Figure:
    """HAPS count each completed run needs against its CRLB threshold.

    Runs are grouped by threshold and by the grid keys that are not seeds or epochs (one
    colour each); within a group every run is a dot (seeds, epochs), with the median as a
    bar and the min–max range as a line. Runs that meet no threshold up to ``N_max`` are
    hollow dots above ``N_max``.

    Parameters
    ----------
    sweep : Sweep
        The sweep.
    rows : mapping of run id to dict
        The ``sweep.csv`` rows; only ``done`` runs are drawn.
    width_in : float, optional
        Figure width [in] (default: one IEEE column).

    Returns
    -------
    matplotlib.figure.Figure
    """
    # matplotlib is imported when a figure is drawn: the workers import this module too
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    width_in = width_in or report_style.COLUMN_WIDTH_IN
    varied = [k for k in sweep.keys if len({csv_cell(r.params[k]) for r in sweep.runs}) > 1]
    design_keys = [k for k in varied if k != _THRESHOLD_KEY and not _is_spread_key(k)]
    done = [
        (run, rows[run.run_id])
        for run in sweep.runs
        if rows.get(run.run_id, {}).get("status") == "done"
    ]
    n_max = max((run.config.haps.count_max for run in sweep.runs), default=8)
    groups: dict[tuple, list[tuple[float, int, bool]]] = {}
    for run, row in done:
        label = tuple(csv_cell(run.params[k]) for k in design_keys)
        groups.setdefault(label, []).append(
            (run.config.optimizer.threshold_m, int(row["count"]), bool(row["feasible"]))
        )
    thresholds = sorted({t for pts in groups.values() for t, _, _ in pts})
    step = float(np.min(np.diff(thresholds))) if len(thresholds) > 1 else 1.0
    palette = report_style.OKABE_ITO
    colors = [palette[c] for c in ("blue", "orange", "green", "vermillion", "purple", "sky")]
    rng = np.random.default_rng(0)  # jitter only; fixed so the figure is reproducible
    with report_style.figure_style():
        fig = report_style.new_figure(width_in, 0.75 * width_in)
        ax = fig.add_subplot()
        handles = []
        n_groups = max(len(groups), 1)
        width = 0.5 * step / n_groups  # horizontal slot of one group at one threshold
        for g, (label, pts) in enumerate(sorted(groups.items())):
            color = colors[g % len(colors)]
            offset = (g - (n_groups - 1) / 2) * width
            for tau in thresholds:
                here = [(c, ok) for t, c, ok in pts if t == tau]
                if not here:
                    continue
                y = np.array([c if ok else n_max + 1 for c, ok in here], dtype=float)
                ok = np.array([k for _, k in here], dtype=bool)
                x = tau + offset + rng.uniform(-0.2, 0.2, len(y)) * width
                ax.plot(x[ok], y[ok], ls="none", marker="o", ms=3.5, color=color, alpha=0.7)
                ax.plot(x[~ok], y[~ok], ls="none", marker="o", ms=3.5, mfc="none", color=color)
                ax.vlines(tau + offset, y.min(), y.max(), color=color, lw=1.0)
                ax.hlines(
                    np.median(y),
                    tau + offset - 0.3 * width,
                    tau + offset + 0.3 * width,
                    color=color,
                    lw=1.8,
                )
            name = ", ".join(
                f"{k.rsplit('.', 1)[-1]}={v}" for k, v in zip(design_keys, label, strict=True)
            )
            handles.append(
                Line2D(
                    [],
                    [],
                    color=color,
                    marker="o",
                    ms=3.5,
                    lw=1.8,
                    label=f"{name or 'runs'} (n = {len(pts)})",
                )
            )
        if any(not ok for pts in groups.values() for _, _, ok in pts):
            ax.axhline(n_max + 0.5, color="k", lw=0.5, ls=":")
            handles.append(
                Line2D(
                    [],
                    [],
                    ls="none",
                    marker="o",
                    mfc="none",
                    color="k",
                    label=f"none up to {n_max} HAPS",
                )
            )
        ax.set_xlabel(r"CRLB threshold $\tau$ [m]")
        ax.set_ylabel("HAPS needed (median, min–max)")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        if thresholds:
            ax.set_xticks(thresholds)
            ax.set_xlim(thresholds[0] - 0.6 * step, thresholds[-1] + 0.6 * step)
        ax.grid(True, axis="y")
        if handles:
            ax.legend(handles=handles, loc="best", fontsize=6.5)
    return fig


def write_summary_figure(sweep: Sweep, rows: Mapping[str, Mapping[str, Any]]) -> list[Path]:
    """Write ``OUT/sweep_min_count_vs_threshold.png`` and ``.pdf`` (none without results)."""
    if not any(row.get("status") == "done" for row in rows.values()):
        return []
    png, pdf, _ = report_style.save_figure(
        fig_min_count_vs_threshold(sweep, rows), sweep.out / FIGURE_STEM
    )
    return [png, pdf]
