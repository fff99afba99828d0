"""The LOS probability of the ITU-R P.1410 environments against elevation, four ways.

One panel per environment: the ray-traced fraction of LOS rays from street receivers on the
seeded synthetic cities (mean over the cities, with their range), the independent
exact-footprint computation at the check elevations, the ITU-R P.1410 analytic model and
the fitted sigmoid of Al-Hourani et al. (``docs/morphology.md``, Sec. 3-5). The data come
from :func:`hapsplan.morphology.los_survey`; this module only draws them.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hapsplan.morphology import LosSurvey, environment
from hapsplan.report.style import OKABE_ITO, PAGE_WIDTH_IN, figure_style, new_figure, save_figure

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["FIGURE_STEM", "fig_los_vs_elevation", "write_los_figure"]

#: File stem of the figure (``.png`` and ``.pdf``).
FIGURE_STEM = "morphology_los_vs_elevation"

_RAY_COLOR = OKABE_ITO["blue"]
_EXACT_COLOR = OKABE_ITO["orange"]
_P1410_COLOR = OKABE_ITO["vermillion"]
_SIGMOID_COLOR = OKABE_ITO["green"]


def _title(name: str) -> str:
    env = environment(name)
    head, _, tail = name.rpartition("-urban")  # "high-rise-urban" -> "High-rise urban"
    label = f"{head.capitalize()} urban" if head and not tail else name.capitalize()
    return (
        f"{label}: $\\alpha$ = {env.alpha:g}, $\\beta$ = {env.beta_per_km2:g} km$^{{-2}}$, "
        f"$\\gamma$ = {env.gamma_m:g} m"
    )


def fig_los_vs_elevation(
    surveys: Sequence[LosSurvey], *, width_in: float = PAGE_WIDTH_IN, ncols: int = 2
) -> Figure:
    """LOS probability against elevation, one panel per environment.

    Parameters
    ----------
    surveys : sequence of LosSurvey
        One per environment (:func:`hapsplan.morphology.los_survey`), in panel order.
    width_in : float
        Figure width [in] (default: two IEEE columns).
    ncols : int
        Panels per row.

    Returns
    -------
    matplotlib.figure.Figure
        Ray-traced mean over the seeded cities (line) and their min-max range (band); the
        exact-footprint computation at the check elevations (open circles); ITU-R P.1410
        analytic (dashed); Al-Hourani et al. sigmoid (dash-dot).
    """
    if not surveys:
        raise ValueError("fig_los_vs_elevation needs at least one survey")
    nrows = -(-len(surveys) // ncols)
    with figure_style():
        fig = new_figure(width_in, 0.36 * width_in * nrows + 0.35)
        axes = fig.subplots(nrows, ncols, sharex=True, sharey=True, squeeze=False)
        for ax in axes.flat[len(surveys) :]:
            ax.set_visible(False)
        for ax, sv in zip(axes.flat, surveys, strict=False):
            el = sv.elevation_deg
            ax.fill_between(
                el,
                sv.raytraced.min(axis=0),
                sv.raytraced.max(axis=0),
                color=_RAY_COLOR,
                alpha=0.22,
                lw=0,
                label=f"ray-traced, range over {len(sv.seeds)} cities",
            )
            ax.plot(el, sv.raytraced.mean(axis=0), color=_RAY_COLOR, lw=1.4, label="ray-traced")
            ax.plot(
                sv.check_elevation_deg,
                sv.check_exact.mean(axis=0),
                ls="none",
                marker="o",
                ms=4.5,
                mfc="none",
                mew=1.0,
                color=_EXACT_COLOR,
                label="exact from footprints",
            )
            ax.plot(el, sv.p1410, color=_P1410_COLOR, ls="--", lw=1.2, label="ITU-R P.1410")
            ax.plot(
                el, sv.al_hourani, color=_SIGMOID_COLOR, ls="-.", lw=1.2, label="Al-Hourani et al."
            )
            ax.set_title(_title(sv.environment), fontsize=7.5)
            ax.set_xlim(0.0, 90.0)
            ax.set_ylim(0.0, 1.02)
            ax.set_xticks(np.arange(0, 91, 15))
            ax.set_yticks(np.linspace(0.0, 1.0, 6))
            ax.grid(True)
        for ax in axes[-1, :]:
            ax.set_xlabel("elevation [deg]")
        for ax in axes[:, 0]:
            ax.set_ylabel("LOS probability")
        handles, labels = axes.flat[0].get_legend_handles_labels()
        order = [1, 0, 2, 3, 4]  # line before its band
        fig.legend(
            [handles[i] for i in order],
            [labels[i] for i in order],
            loc="outside lower center",
            ncols=len(order),
        )
    return fig


def write_los_figure(surveys: Sequence[LosSurvey], out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``OUT/morphology_los_vs_elevation.png`` (200 dpi) and ``.pdf``, atomically.

    Parameters
    ----------
    surveys : sequence of LosSurvey
        One per environment.
    out_dir : str or Path
        Folder (created if missing).

    Returns
    -------
    png_path, pdf_path : Path
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    png, pdf, _ = save_figure(fig_los_vs_elevation(surveys), out / FIGURE_STEM)
    return png, pdf
