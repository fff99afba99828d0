"""How the search went: the per-generation figures (paper Figs. 3-5) and the CRLB over time.

================================  ===========================================================
``fig_count_over_generations``    paper Fig. 3: HAPS count of the best solution per generation
``fig_crlb_by_count_over_gen...`` paper Fig. 4: lowest average 3D CRLB per count per generation
``fig_crlb_by_count_final``       paper Fig. 5: lowest average 3D CRLB per count, final
``fig_crlb_over_time``            per-epoch average 3D CRLB of a multi-epoch run
================================  ===========================================================
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from datetime import datetime
from typing import TYPE_CHECKING, Any

import numpy as np

from hapsplan.report.style import (
    CHOSEN_COLOR,
    COLUMN_WIDTH_IN,
    SAT_ONLY_COLOR,
    figure_style,
    new_figure,
)
from hapsplan.rundir import History, summary_float

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "fig_count_over_generations",
    "fig_crlb_by_count_over_generations",
    "fig_crlb_by_count_final",
    "fig_crlb_over_time",
]


def fig_count_over_generations(history: History, *, width_in: float = COLUMN_WIDTH_IN) -> Figure:
    """Number of HAPS in the best solution over generations (paper Fig. 3).

    Parameters
    ----------
    history : History
        The run's per-generation record.
    width_in : float
        Figure width [in].

    Returns
    -------
    matplotlib.figure.Figure
        A step plot with integer y ticks; generations whose best solution does not yet meet
        the threshold are shaded.
    """
    from matplotlib.patches import Patch
    from matplotlib.ticker import MaxNLocator

    with figure_style():
        fig = new_figure(width_in, 0.62 * width_in)
        ax = fig.add_subplot()
        gen = history.generation
        ax.step(
            gen, history.best_count, where="post", color=CHOSEN_COLOR, lw=1.4, label="Best solution"
        )
        handles = [ax.lines[-1]]
        infeasible = ~history.best_feasible
        if infeasible.any():
            step = np.diff(gen).min() if gen.size > 1 else 1
            for g, bad in zip(gen, infeasible, strict=True):
                if bad:
                    ax.axvspan(g, g + step, color="#e6e6e6", lw=0, zorder=0)
            handles.append(Patch(color="#e6e6e6", label="Best does not meet the threshold"))
        lo = int(history.best_count.min())
        hi = int(history.best_count.max())
        if hi - lo < 2:  # show the neighbouring counts so a flat line reads as a count
            lo, hi = max(lo - 1, 0), hi + 1
        ax.set_ylim(lo - 0.5, hi + 0.5)
        ax.set_xlim(gen.min(), gen.max() + (np.diff(gen).min() if gen.size > 1 else 1))
        ax.yaxis.set_major_locator(MaxNLocator(integer=True, steps=[1, 2, 5, 10]))
        ax.xaxis.set_major_locator(MaxNLocator(integer=True, steps=[1, 2, 5, 10]))
        ax.set_xlabel("Generation")
        ax.set_ylabel("Number of HAPS in best solution")
        ax.grid(True, axis="y")
        ax.tick_params(top=True, right=True)
        fig.legend(handles=handles, loc="outside upper center", ncol=len(handles))
    return fig


#: Marker cycle of the per-count lines.
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">", "h", "p")


def _count_colors(counts: Sequence[int]) -> dict[int, Any]:
    """One colour per HAPS count from ``viridis`` (ordered, colour-blind safe)."""
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    n = len(counts)
    return {c: cmap(0.05 + 0.85 * i / max(n - 1, 1)) for i, c in enumerate(counts)}


def fig_crlb_by_count_over_generations(
    history: History,
    threshold_m: float,
    *,
    width_in: float = COLUMN_WIDTH_IN,
) -> Figure:
    """Lowest average 3D CRLB per HAPS count over generations (paper Fig. 4).

    Parameters
    ----------
    history : History
        The run's per-generation record (columns ``lowest_mean_crlb_m_count_N``).
    threshold_m : float
        CRLB threshold ``tau`` [m], drawn dashed.
    width_in : float
        Figure width [in].

    Returns
    -------
    matplotlib.figure.Figure
        One line per count present in the run; gaps where a count was absent.
    """
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    with figure_style():
        fig = new_figure(width_in, 0.78 * width_in)
        ax = fig.add_subplot()
        gen = history.generation
        counts = [n for n, v in sorted(history.lowest_by_count.items()) if np.any(np.isfinite(v))]
        colors = _count_colors(counts)
        handles = []
        # markers as well as colours, so neighbouring counts stay apart in grey print too;
        # staggered so that markers of different lines do not sit on the same generation
        every = max(1, len(gen) // 8)
        for i, n in enumerate(counts):
            values = history.lowest_by_count[n]
            (line,) = ax.plot(
                gen,
                values,
                color=colors[n],
                lw=1.1,
                marker=_MARKERS[i % len(_MARKERS)],
                ms=2.8,
                markevery=(i * every // max(len(counts), 1) % every, every),
                label=f"{n} HAPS",
            )
            if np.count_nonzero(np.isfinite(values)) == 1:  # a lone point draws no line
                line.set(markevery=None)
            handles.append(line)
        ax.axhline(threshold_m, color="k", ls="--", lw=0.9, zorder=1)
        handles.append(
            Line2D([], [], color="k", ls="--", lw=0.9, label=rf"$\tau$ = {threshold_m:g} m")
        )
        ax.set_xlim(gen.min(), gen.max())
        ax.xaxis.set_major_locator(MaxNLocator(integer=True, steps=[1, 2, 5, 10]))
        ax.set_xlabel("Generation")
        ax.set_ylabel("Lowest average 3D CRLB [m]")
        ax.grid(True)
        ax.tick_params(top=True, right=True)
        fig.legend(
            handles=handles,
            loc="outside upper center",
            ncol=min(len(handles), 5),
            handlelength=1.5,
            columnspacing=0.9,
        )
    return fig


def fig_crlb_by_count_final(
    lowest_by_count: Mapping[int | str, float | None],
    satellite_only_mean_m: float | None,
    threshold_m: float,
    *,
    chosen_count: int | None = None,
    width_in: float = COLUMN_WIDTH_IN,
) -> Figure:
    """Lowest average 3D CRLB per HAPS count in the final generation (paper Fig. 5).

    Parameters
    ----------
    lowest_by_count : mapping of count to float
        Lowest average 3D CRLB of each HAPS count [m] (``None``/``inf`` = unbounded).
    satellite_only_mean_m : float or None
        Average 3D CRLB with satellites only [m], drawn as a horizontal line when finite.
    threshold_m : float
        CRLB threshold ``tau`` [m], drawn dashed.
    chosen_count : int, optional
        The count of the chosen configuration, ringed.
    width_in : float
        Figure width [in].

    Returns
    -------
    matplotlib.figure.Figure
        Dots annotated with their values.
    """
    from matplotlib import patheffects
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    with figure_style():
        fig = new_figure(width_in, 0.78 * width_in)
        ax = fig.add_subplot()
        items = sorted((int(k), summary_float(v)) for k, v in lowest_by_count.items())
        counts = np.array([k for k, _ in items], dtype=int)
        values = np.array([v for _, v in items], dtype=float)
        finite = np.isfinite(values)
        handles = []
        sat = summary_float(satellite_only_mean_m)
        if np.isfinite(sat):
            ax.axhline(sat, color=SAT_ONLY_COLOR, lw=1.2, zorder=2)
            handles.append(
                Line2D([], [], color=SAT_ONLY_COLOR, lw=1.2, label=f"Satellites only ({sat:.1f} m)")
            )
        ax.axhline(threshold_m, color="k", ls="--", lw=0.9, zorder=2)
        handles.append(
            Line2D([], [], color="k", ls="--", lw=0.9, label=rf"$\tau$ = {threshold_m:g} m")
        )
        ax.plot(
            counts[finite],
            values[finite],
            ls="none",
            marker="o",
            ms=5,
            color=CHOSEN_COLOR,
            zorder=4,
        )
        handles.insert(
            0,
            Line2D(
                [],
                [],
                ls="none",
                marker="o",
                ms=5,
                color=CHOSEN_COLOR,
                label="Lowest average 3D CRLB",
            ),
        )
        if chosen_count is not None and chosen_count in set(counts[finite].tolist()):
            v = values[counts == chosen_count][0]
            ax.plot(
                [chosen_count],
                [v],
                ls="none",
                marker="o",
                ms=10,
                mfc="none",
                mec="k",
                mew=0.9,
                zorder=5,
            )
            handles.append(
                Line2D(
                    [],
                    [],
                    ls="none",
                    marker="o",
                    ms=8,
                    mfc="none",
                    mec="k",
                    mew=0.9,
                    label="Chosen",
                )
            )
        halo = [patheffects.withStroke(linewidth=2.2, foreground="white")]
        shown = [*values[finite].tolist(), threshold_m] + ([sat] if np.isfinite(sat) else [])
        lo, hi = min(shown), max(shown)
        span = max(hi - lo, 1e-6)
        lines_y = [threshold_m] + ([sat] if np.isfinite(sat) else [])
        for k, v in zip(counts[finite], values[finite], strict=True):
            # the label takes about a tenth of the span above the dot; flip it below when a
            # reference line runs through that band (and the band below is clear)
            above_hit = any(v < y <= v + 0.12 * span for y in lines_y)
            below_hit = any(v - 0.12 * span <= y < v for y in lines_y)
            up = not above_hit or below_hit
            ax.annotate(
                f"{v:.1f}",
                (k, v),
                xytext=(0, 6 if up else -6),
                textcoords="offset points",
                ha="center",
                va="bottom" if up else "top",
                fontsize=6.5,
                path_effects=halo,
                zorder=6,
            )
        for k in counts[~finite]:
            ax.annotate(
                "unbounded",
                (k, 1.0),
                xycoords=("data", "axes fraction"),
                xytext=(0, -4),
                textcoords="offset points",
                ha="center",
                va="top",
                fontsize=6.5,
                rotation=90,
            )
        ax.set_ylim(lo - 0.12 * span, hi + 0.16 * span)
        if counts.size:
            ax.set_xlim(counts.min() - 0.6, counts.max() + 0.6)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.yaxis.set_major_locator(MaxNLocator(nbins=7, steps=[1, 2, 5, 10]))
        ax.set_xlabel("Number of HAPS")
        ax.set_ylabel("Lowest average 3D CRLB [m]")
        ax.grid(True)
        ax.tick_params(top=True, right=True)
        fig.legend(handles=handles, loc="outside upper center", ncol=2, columnspacing=1.0)
    return fig


def fig_crlb_over_time(
    by_epoch: Sequence[Mapping[str, Any]],
    threshold_m: float,
    *,
    chosen_label: str = "With the chosen HAPS",
    width_in: float = COLUMN_WIDTH_IN,
) -> Figure:
    """Average 3D CRLB at each epoch, satellites only and with the chosen HAPS.

    Parameters
    ----------
    by_epoch : sequence of dict
        ``summary["by_epoch"]``: ``epoch_utc`` (ISO 8601), ``best_mean_crlb_m`` and
        ``satellite_only_mean_crlb_m`` [m].
    threshold_m : float
        CRLB threshold ``tau`` [m], drawn dashed.
    chosen_label : str
        Legend entry of the HAPS line.
    width_in : float
        Figure width [in].

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.dates as mdates

    times = [_parse_time(e["epoch_utc"]) for e in by_epoch]
    best = np.array([summary_float(e["best_mean_crlb_m"]) for e in by_epoch])
    sat = np.array([summary_float(e["satellite_only_mean_crlb_m"]) for e in by_epoch])
    with figure_style():
        fig = new_figure(width_in, 0.72 * width_in)
        ax = fig.add_subplot()
        marker = "o" if len(times) <= 30 else None
        ax.plot(
            times,
            np.where(np.isfinite(sat), sat, np.nan),
            color=SAT_ONLY_COLOR,
            marker=marker,
            ms=3,
            label="Satellites only",
        )
        ax.plot(
            times,
            np.where(np.isfinite(best), best, np.nan),
            color=CHOSEN_COLOR,
            marker=marker,
            ms=3,
            label=chosen_label,
        )
        ax.axhline(threshold_m, color="k", ls="--", lw=0.9, label=rf"$\tau$ = {threshold_m:g} m")
        locator = mdates.AutoDateLocator(minticks=3, maxticks=6)
        ax.xaxis.set_major_locator(locator)
        ax.xaxis.set_major_formatter(mdates.ConciseDateFormatter(locator))
        ax.set_xlabel("Epoch [UTC]")
        ax.set_ylabel("Average 3D CRLB [m]")
        ax.grid(True)
        ax.tick_params(top=True, right=True)
        fig.legend(loc="outside upper center", ncol=3)
    return fig


def _parse_time(text: str) -> datetime:
    """An ISO 8601 UTC time (``Z`` suffix allowed)."""
    return datetime.fromisoformat(str(text).replace("Z", "+00:00"))
