"""Beyond the bound: the bound and what receivers achieve, against the HAPS count.

``fig_achieved_by_count`` draws the rows of ``simulate.json`` (``hapsplan simulate``,
:mod:`hapsplan.simulate`): for satellites only (count 0) and each count's best configuration,
the mean over receivers of the 3D CRLB and of the Monte-Carlo RMS error of each estimator
(``docs/achievable.md`` Sec. 4), with the closed-form WLS error (eq. (2)) as hollow markers on
the WLS line and the threshold dashed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from hapsplan.report.style import COLUMN_WIDTH_IN, OKABE_ITO, figure_style, new_figure
from hapsplan.rundir import summary_float

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["fig_achieved_by_count", "ACHIEVED_SERIES"]

#: (key in a simulate.json row, legend label, colour, marker) of each line, in drawing order.
ACHIEVED_SERIES = (
    ("crlb_mean_m", "CRLB (the bound)", OKABE_ITO["black"], "o"),
    ("ml_rmse_mean_m", "ML, Monte Carlo", OKABE_ITO["blue"], "s"),
    ("wls_rmse_mean_m", "Mean-corrected WLS, Monte Carlo", OKABE_ITO["green"], "^"),
    ("naive_rmse_mean_m", "Naive LS (NLOS not known)", OKABE_ITO["vermillion"], "v"),
)


def fig_achieved_by_count(
    results: Sequence[Mapping[str, Any]],
    threshold_m: float | None,
    *,
    trials: int | None = None,
    width_in: float = COLUMN_WIDTH_IN,
) -> Figure:
    """Bound and achieved errors (means over receivers) against the number of HAPS.

    Parameters
    ----------
    results : sequence of mapping
        The ``results`` rows of ``simulate.json`` (``count``, ``crlb_mean_m``,
        ``ml_rmse_mean_m``, ``wls_rmse_mean_m``, ``naive_rmse_mean_m`` and
        ``wls_closed_form_mean_m`` [m]; ``None`` for unbounded).
    threshold_m : float or None
        The run's threshold ``tau`` [m], drawn dashed when given.
    trials : int, optional
        Trials per receiver, for the legend.
    width_in : float
        Figure width [in].

    Returns
    -------
    matplotlib.figure.Figure
        One line per series of :data:`ACHIEVED_SERIES`; unbounded values are left out.
    """
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    rows = sorted(results, key=lambda r: int(r["count"]))
    counts = np.array([int(r["count"]) for r in rows], dtype=int)
    with figure_style():
        fig = new_figure(width_in, 0.8 * width_in)
        ax = fig.add_subplot()
        handles = []
        for key, label, color, marker in ACHIEVED_SERIES:
            values = np.array([summary_float(r.get(key)) for r in rows], dtype=float)
            ok = np.isfinite(values)
            ax.plot(counts[ok], values[ok], color=color, marker=marker, ms=4, lw=1.2, zorder=3)
            handles.append(Line2D([], [], color=color, marker=marker, ms=4, lw=1.2, label=label))
        closed = np.array(
            [summary_float(r.get("wls_closed_form_mean_m")) for r in rows], dtype=float
        )
        ok = np.isfinite(closed)
        ax.plot(
            counts[ok], closed[ok], ls="none", marker="o", ms=7, mfc="none",
            color=OKABE_ITO["green"], zorder=4,
        )  # fmt: skip
        handles.append(
            Line2D([], [], ls="none", marker="o", ms=7, mfc="none", color=OKABE_ITO["green"],
                   label="WLS, closed form")
        )  # fmt: skip
        if threshold_m is not None and np.isfinite(summary_float(threshold_m)):
            tau = summary_float(threshold_m)
            ax.axhline(tau, color="k", ls="--", lw=0.9, zorder=2)
            handles.append(Line2D([], [], color="k", ls="--", lw=0.9, label=rf"$\tau$ = {tau:g} m"))
        ax.set_xlabel("Number of HAPS (0: satellites only)")
        ax.set_ylabel("Mean 3D error over receivers [m]")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylim(bottom=0)
        ax.grid(True, lw=0.4, alpha=0.5)
        title = f"{trials} trials per receiver" if trials else None
        ax.legend(handles=handles, fontsize="small", title=title, title_fontsize="small")
    return fig
