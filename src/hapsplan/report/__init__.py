"""Figures, the self-contained HTML report and the interactive 3D view of a run.

Everything here reads what a run computed (the scenario, ``summary.json``, ``history.csv``)
and draws it; nothing is re-optimised. The figure functions take plain data (or the
scenario) and return a :class:`matplotlib.figure.Figure`, so they can be called from a
notebook as well as from :func:`write_all`. One module per kind of figure:

==============================  ============================================================
:mod:`~hapsplan.report.style`   sizes, fonts, colours; ``new_figure``, ``save_figure``
:mod:`~hapsplan.report.maps`    ``fig_receivers_map`` (paper Fig. 2), ``fig_crlb_maps``,
                                ``fig_haps_plan``
:mod:`~.convergence`            ``fig_count_over_generations`` (Fig. 3),
                                ``fig_crlb_by_count_over_generations`` (Fig. 4),
                                ``fig_crlb_by_count_final`` (Fig. 5), ``fig_crlb_over_time``
:mod:`~hapsplan.report.sky`     ``fig_skyplot``, ``sky_mask``
:mod:`~.achieved`               ``fig_achieved_by_count`` (with ``simulate.json``)
:mod:`~hapsplan.report.view3d`  ``write_view3d`` (plotly)
:mod:`~.morphology`             ``fig_los_vs_elevation``: LOS of the ITU-R P.1410 cities
                                (not part of a run's report)
:mod:`~hapsplan.report.html`    ``write_report_html``
==============================  ============================================================

The run's outputs are put together by :mod:`~hapsplan.report.outputs`:
:func:`build_figures`, :func:`figure_captions`, :func:`write_all` (called at the end of a
run) and :func:`regenerate` (``hapsplan report``); :mod:`~hapsplan.report.workers` draws
them in parallel processes. The names below are loaded on first use (the lazy loading of
the Scientific Python ecosystem's SPEC 1), so that importing this package, or
:mod:`~hapsplan.report.workers`, imports neither numpy nor matplotlib: the command line
starts its figure workers before it imports the run's modules.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hapsplan.report.outputs import (
        COLUMN_WIDTH_IN,
        FIGURES,
        OKABE_ITO,
        PAGE_WIDTH_IN,
        SCENARIO_FREE_FIGURES,
        SKY_GRID,
        History,
        build_figure,
        build_figures,
        fig_achieved_by_count,
        fig_count_over_generations,
        fig_crlb_by_count_final,
        fig_crlb_by_count_over_generations,
        fig_crlb_maps,
        fig_crlb_over_time,
        fig_haps_plan,
        fig_receivers_map,
        fig_skyplot,
        figure_captions,
        figure_stems,
        figure_style,
        new_figure,
        read_history,
        regenerate,
        render_figure,
        run_roi_lla,
        save_figure,
        sky_mask,
        write_all,
        write_figure,
        write_report_html,
        write_view3d,
    )

__all__ = [
    "COLUMN_WIDTH_IN",
    "PAGE_WIDTH_IN",
    "OKABE_ITO",
    "FIGURES",
    "History",
    "read_history",
    "SKY_GRID",
    "build_figures",
    "build_figure",
    "figure_stems",
    "SCENARIO_FREE_FIGURES",
    "figure_captions",
    "run_roi_lla",
    "sky_mask",
    "fig_receivers_map",
    "fig_count_over_generations",
    "fig_crlb_by_count_over_generations",
    "fig_crlb_by_count_final",
    "fig_crlb_maps",
    "fig_skyplot",
    "fig_haps_plan",
    "fig_crlb_over_time",
    "fig_achieved_by_count",
    "new_figure",
    "render_figure",
    "save_figure",
    "write_figure",
    "figure_style",
    "write_view3d",
    "write_report_html",
    "write_all",
    "regenerate",
]

#: The package's modules, imported on first access as attributes of the package.
_SUBMODULES = frozenset(
    {
        "achieved",
        "convergence",
        "html",
        "maps",
        "morphology",
        "outputs",
        "sky",
        "study",
        "style",
        "view3d",
        "workers",
    }
)


def __getattr__(name: str) -> Any:
    """A name of :data:`__all__` from :mod:`~hapsplan.report.outputs`, or a submodule, on
    first use (PEP 562)."""
    if name in _SUBMODULES:
        return importlib.import_module(f"{__name__}.{name}")
    if name in __all__:
        value = getattr(importlib.import_module(f"{__name__}.outputs"), name)
        globals()[name] = value  # later lookups find it without this function
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__, *_SUBMODULES})
