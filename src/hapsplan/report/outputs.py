"""A run's outputs put together: its figures, the HTML report and the 3D view.

:func:`build_figures` and :func:`build_figure` draw a run's figures from its scenario,
summary and history, :func:`figure_captions` writes their captions, :func:`write_all`
(called at the end of a run) writes every file and :func:`regenerate` (``hapsplan report``)
rebuilds them for a finished run. The figures themselves come from the modules listed in
:mod:`hapsplan.report`; the run files are read and written through :mod:`hapsplan.rundir`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from hapsplan import rundir
from hapsplan._format import number_text
from hapsplan.receivers import WALL_STREET_ROI_LLA
from hapsplan.report.achieved import fig_achieved_by_count
from hapsplan.report.convergence import (
    fig_count_over_generations,
    fig_crlb_by_count_final,
    fig_crlb_by_count_over_generations,
    fig_crlb_over_time,
)
from hapsplan.report.html import write_report_html
from hapsplan.report.maps import fig_crlb_maps, fig_haps_plan, fig_receivers_map, haps_lla_array
from hapsplan.report.sky import SKY_GRID, fig_skyplot, sky_mask, worst_receiver
from hapsplan.report.style import (
    COLUMN_WIDTH_IN,
    OKABE_ITO,
    PAGE_WIDTH_IN,
    figure_style,
    new_figure,
    render_figure,
    save_figure,
    write_figure,
)
from hapsplan.report.view3d import write_view3d
from hapsplan.rundir import FIGURES, History, read_history, summary_float

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from hapsplan.config import RunConfig
    from hapsplan.report.workers import FigureWorkers
    from hapsplan.scenario import Scenario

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


def _final_lowest_by_count(summary: Mapping[str, Any], history: History | None) -> dict:
    """Lowest average CRLB per count in the final generation (summary, else history)."""
    lowest = summary.get("lowest_mean_crlb_m_by_count")
    if lowest:
        return {int(k): v for k, v in lowest.items()}
    if history is not None:
        return {n: float(v[-1]) for n, v in history.lowest_by_count.items() if np.isfinite(v[-1])}
    return {int(k): v.get("mean_m") for k, v in summary.get("by_count", {}).items()}


def run_roi_lla(scenario: Scenario, config: RunConfig | None) -> Any:
    """The region of interest (lat, lon) [deg] a run's receivers were drawn in: the
    scenario's own (a city file's interior, say), else the configuration's, else Wall
    Street's (as in ``build_scenario``)."""
    roi = scenario.provenance.get("roi_lla")
    if roi is not None and len(roi):
        return roi
    if config is not None and config.city.roi_lla is not None:
        return np.asarray(config.city.roi_lla, dtype=float)
    return np.asarray(WALL_STREET_ROI_LLA, dtype=float)


def figure_stems(
    summary: Mapping[str, Any],
    history: History | None,
    simulation: Mapping[str, Any] | None = None,
) -> list[str]:
    """The file stems of a run's figures, in report order (see :data:`FIGURES`).

    The two per-generation figures need ``history``, ``fig_crlb_over_time`` several epochs
    (``summary["by_epoch"]``) and ``fig_achieved_by_count`` a ``simulate.json``.
    """
    stems = ["fig_receivers_map"]
    if history is not None:
        stems += ["fig_count_over_generations", "fig_crlb_by_count_over_generations"]
    stems += ["fig_crlb_by_count_final", "fig_crlb_maps", "fig_skyplot", "fig_haps_plan"]
    if summary.get("by_epoch"):
        stems.append("fig_crlb_over_time")
    if simulation and simulation.get("results"):
        stems.append("fig_achieved_by_count")
    return stems


def build_figure(
    stem: str,
    scenario: Scenario | None,
    summary: Mapping[str, Any],
    history: History | None,
    *,
    roi_lla: ArrayLike | None = None,
    simulation: Mapping[str, Any] | None = None,
) -> Figure:
    """One figure of a run, by file stem (one of :func:`figure_stems`).

    Parameters are those of :func:`build_figures`; ``scenario`` may be ``None`` for the
    figures drawn from the summary and history alone (the per-generation and per-count ones).
    """
    best = summary.get("best", {})
    threshold = summary_float(summary.get("threshold_m"))
    haps = haps_lla_array(best.get("haps"))
    label = f"With {haps.shape[0]} HAPS"
    if stem == "fig_count_over_generations":
        return fig_count_over_generations(history)
    if stem == "fig_crlb_by_count_over_generations":
        return fig_crlb_by_count_over_generations(history, threshold)
    if stem == "fig_crlb_by_count_final":
        return fig_crlb_by_count_final(
            _final_lowest_by_count(summary, history),
            summary.get("satellite_only_mean_crlb_m"),
            threshold,
            chosen_count=best.get("count"),
        )
    if stem == "fig_crlb_over_time":
        return fig_crlb_over_time(summary["by_epoch"], threshold, chosen_label=label)
    if stem == "fig_achieved_by_count":
        return fig_achieved_by_count(
            simulation["results"], threshold, trials=simulation.get("trials")
        )
    if scenario is None:
        raise ValueError(f"{stem} needs the run's scenario")
    if stem == "fig_receivers_map":
        return fig_receivers_map(scenario, roi_lla=roi_lla)
    if stem == "fig_crlb_maps":
        sat_only = scenario.satellite_only_crlb_m
        chosen = scenario.crlb_m(haps) if haps.shape[0] else sat_only
        return fig_crlb_maps(scenario, sat_only, chosen, chosen_label=label, roi_lla=roi_lla)
    if stem == "fig_skyplot":
        return fig_skyplot(scenario, haps)
    if stem == "fig_haps_plan":
        return fig_haps_plan(scenario, haps)
    raise ValueError(f"unknown figure {stem!r}")


#: Figures drawn from the summary and history alone (no scenario needed).
SCENARIO_FREE_FIGURES = frozenset(
    {
        "fig_count_over_generations",
        "fig_crlb_by_count_over_generations",
        "fig_crlb_by_count_final",
        "fig_crlb_over_time",
        "fig_achieved_by_count",
    }
)


def build_figures(
    scenario: Scenario,
    summary: Mapping[str, Any],
    history: History | None,
    *,
    roi_lla: ArrayLike | None = None,
    simulation: Mapping[str, Any] | None = None,
) -> dict[str, Figure]:
    """All figures of a run, by file stem (see :data:`FIGURES`).

    Parameters
    ----------
    scenario : Scenario
        The run's scenario.
    summary : mapping
        The run summary.
    history : History or None
        The per-generation record; without it the two per-generation figures are left out.
    roi_lla : (V, 2) float, optional
        Region of interest (lat, lon) [deg].
    simulation : mapping, optional
        ``simulate.json`` of the run; with it, ``fig_achieved_by_count`` is drawn.

    Returns
    -------
    dict of str to Figure
    """
    return {
        stem: build_figure(stem, scenario, summary, history, roi_lla=roi_lla, simulation=simulation)
        for stem in figure_stems(summary, history, simulation)
    }


def figure_captions(scenario: Scenario, summary: Mapping[str, Any]) -> dict[str, str]:
    """Captions for the report, with the numbers each figure shows.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario.
    summary : mapping
        The run summary.

    Returns
    -------
    dict of str to str
        Figure stem -> caption.
    """
    best = summary.get("best", {})
    k = int(best.get("count", 0) or 0)
    tau = number_text(
        summary.get("threshold_m"), 2 if summary_float(summary.get("threshold_m")) % 1 else 0, " m"
    )
    sat_mean = number_text(summary.get("satellite_only_mean_crlb_m"), 2, " m")
    sat = scenario.satellite_only_crlb_m
    j = worst_receiver(sat)
    epoch = scenario.epochs_utc[0].strftime("%Y-%m-%d %H:%M UTC")
    region = scenario.region
    return {
        "fig_receivers_map": f"{scenario.n_receivers} receivers on the streets of the region of "
        f"interest (dashed) over the {len(scenario.city.footprints_enu_m)} building footprints "
        "of the city model, shaded by building height; star: region centre p_c (paper Fig. 2)",
        "fig_count_over_generations": "Number of HAPS in the best solution per generation "
        f"(paper Fig. 3); the final best has {k} HAPS",
        "fig_crlb_by_count_over_generations": "Lowest average 3D CRLB of each HAPS count in "
        f"each generation; dashed: threshold τ = {tau} (paper Fig. 4)",
        "fig_crlb_by_count_final": "Lowest average 3D CRLB of each HAPS count in the final "
        f"generation (dots); solid line: satellites only ({sat_mean}); dashed: τ = {tau}; "
        "ringed: the chosen configuration (paper Fig. 5)",
        "fig_crlb_maps": "3D CRLB of every receiver with satellites only (left, mean "
        f"{sat_mean}) and with the chosen {k} HAPS (right, mean "
        f"{number_text(best.get('mean_crlb_m'), 2, ' m')}), on one colour scale",
        "fig_skyplot": f"Sky of receiver {j}, the worst receiver with satellites only "
        f"({number_text(sat[j], 2, ' m')}), at {epoch}; grey: sky blocked by buildings "
        "(ray casting "
        f"on a {360 / SKY_GRID[0]:g}° × {90 / SKY_GRID[1]:g}° grid); circles: satellites, "
        "triangles: the chosen HAPS; filled: line of "
        "sight, hollow: not in line of sight",
        "fig_haps_plan": f"The chosen {k} HAPS in km east/north of p_c, labelled with their "
        f"altitudes; shaded: where a HAPS sees p_c at ≥ {region.min_elevation_deg:g}° "
        f"elevation, at {region.alt_min_m / 1000:g} km (dark) and up to "
        f"{region.alt_max_m / 1000:g} km (light)",
        "fig_crlb_over_time": f"Average 3D CRLB at each epoch, satellites only and with the "
        f"chosen {k} HAPS; dashed: τ = {tau}",
        "fig_achieved_by_count": "Mean over receivers of the 3D CRLB and of the RMS error that "
        "receivers achieve (Monte Carlo of 'hapsplan simulate', first epoch), satellites only "
        "(0) and with each count's best configuration: maximum likelihood on the exact "
        "mixture likelihood, the mean-corrected WLS (rings: its closed form) and a naive "
        f"least squares that does not know which links are NLOS; dashed: τ = {tau}",
    }


def write_all(
    run_dir: str | Path,
    *,
    scenario: Scenario,
    summary: Mapping[str, Any],
    config: RunConfig | None = None,
    workers: FigureWorkers | None = None,
    meanwhile: Callable[[], Any] | None = None,
) -> list[Path]:
    """Write every figure (``[output] formats``: PNG 200 dpi, PDF), the report and 3D view.

    Called by :func:`hapsplan.runner.run_experiment` at the end of a run. Every file is
    written atomically. ``config.output.figures`` and ``config.output.report`` choose the
    figure files and the two HTML pages respectively.

    Parameters
    ----------
    run_dir : str or Path
        The run folder; its ``history.csv`` (if present) feeds the per-generation figures.
    scenario : Scenario
        The run's scenario.
    summary : mapping
        The run summary (in memory or as read from ``summary.json``).
    config : RunConfig, optional
        The run configuration (ROI, output switches and figure formats); default: all
        outputs, PNG figures, the Wall Street ROI.
    workers : FigureWorkers, optional
        Worker processes for this run folder (:func:`hapsplan.report.workers.
        start_figure_workers`): the figures are shared between them and this process
        (:class:`~hapsplan.report.workers.FigureShare`): a ready worker draws them from the
        front, from the folder's files, while this process writes the 3D view, calls
        ``meanwhile`` and then draws them from the back; default: every figure drawn here.
    meanwhile : callable, optional
        Called once the 3D view is written: with ``workers`` before this process draws a
        figure, while a ready worker draws (the run writes its plan files there).

    Returns
    -------
    list of Path
        The files written.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    want_figures = config is None or config.output.figures
    want_report = config is None or config.output.report
    history_path = run_dir / rundir.HISTORY
    history = read_history(history_path) if history_path.exists() else None
    # the ROI the scenario's receivers were drawn in (a city file's interior, say), if known
    roi = run_roi_lla(scenario, config)
    simulate_path = run_dir / rundir.SIMULATE
    simulation = rundir.read_summary(simulate_path) if simulate_path.is_file() else None
    written: list[Path] = []
    formats = ("png",) if config is None else tuple(config.output.formats)

    def draw(stem: str, fig: Figure) -> tuple[list[Path], bytes]:
        if want_figures:
            return write_figure(fig, run_dir / stem, formats)
        return [], render_figure(fig, "png")

    def pages_first() -> Path | None:
        view3d = (
            write_view3d(run_dir / rundir.VIEW3D, scenario, summary, roi_lla=roi)
            if want_report
            else None
        )
        if meanwhile is not None:
            meanwhile()
        return view3d

    if workers is None:
        figures = build_figures(scenario, summary, history, roi_lla=roi, simulation=simulation)
        drawn = {stem: draw(stem, fig) for stem, fig in figures.items()}
        view3d = pages_first()
    else:
        # the workers read the run folder: summary.json and history.csv are written by now
        stems = figure_stems(summary, history, simulation)
        share = workers.share(stems, formats, bool(want_figures))
        view3d = pages_first()  # what needs no figure first, while a ready worker draws
        drawn = {}
        while (stem := share.take()) is not None:
            drawn[stem] = draw(
                stem,
                build_figure(stem, scenario, summary, history, roi_lla=roi, simulation=simulation),
            )
        for stem, (paths, png) in share.wait().items():
            drawn[stem] = ([Path(p) for p in paths], png)
        drawn = {stem: drawn[stem] for stem in stems}  # report order
    for paths, _ in drawn.values():
        written += paths
    pngs = {stem: png for stem, (_, png) in drawn.items()}
    if want_report:
        written.append(view3d)
        written.append(
            write_report_html(
                run_dir / rundir.REPORT,
                summary,
                pngs,
                captions=figure_captions(scenario, summary),
                simulation=simulation,
                formats=formats if want_figures else (),
            )
        )
    return written


def regenerate(run_dir: str | Path) -> list[Path]:
    """Rebuild the figures and HTML pages of a finished run (``hapsplan report RUN_DIR``).

    The scenario is rebuilt from ``run_dir/config.toml``; ``summary.json`` and
    ``history.csv`` are read back. Nothing is re-optimised.

    Parameters
    ----------
    run_dir : str or Path
        A run folder written by ``hapsplan run``.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    ValueError
        When the folder lacks ``summary.json`` or ``config.toml``.
    """
    from hapsplan.config import load_config
    from hapsplan.scenario import Scenario

    run_dir = rundir.finished_run(run_dir)
    summary = rundir.read_summary(run_dir / rundir.SUMMARY)
    config = load_config(run_dir / rundir.CONFIG)
    scenario = Scenario.from_config(config)
    return write_all(run_dir, scenario=scenario, summary=summary, config=config)
