"""Figures, the self-contained HTML report and the interactive 3D view of a run.

Everything here reads what a run computed (the scenario, ``summary.json``, ``history.csv``)
and draws it; nothing is re-optimised. The figure functions take plain data (or the
scenario) and return a :class:`matplotlib.figure.Figure`, so they can be called from a
notebook as well as from :func:`write_all`:

================================  ===========================================================
``fig_receivers_map``             paper Fig. 2: receivers, footprints by height, ROI, ``p_c``
``fig_count_over_generations``    paper Fig. 3: HAPS count of the best solution per generation
``fig_crlb_by_count_over_gen...`` paper Fig. 4: lowest average 3D CRLB per count per generation
``fig_crlb_by_count_final``       paper Fig. 5: lowest average 3D CRLB per count, final
``fig_crlb_maps``                 per-receiver CRLB, satellites only vs the chosen HAPS
``fig_skyplot``                   sky of one receiver: satellites, HAPS, building skyline
``fig_haps_plan``                 plan view of the chosen HAPS and the feasible region
``fig_crlb_over_time``            per-epoch average CRLB of a multi-epoch run
================================  ===========================================================

Matplotlib is used without pyplot: every figure is a :class:`~matplotlib.figure.Figure` with
its own Agg canvas attached inside the function, so importing :mod:`hapsplan` never selects
a backend and nothing here touches global pyplot state. Plotly is imported only by
:func:`write_view3d`.

Style: serif (STIX, Times-like) 8 pt text for IEEE figures one column (3.5 in) or two columns
(7.16 in) wide; the Okabe-Ito colour-blind-safe palette for categories and ``viridis`` for
CRLB values; LOS is always bluish green and filled, NLOS vermillion and hollow.
"""

from __future__ import annotations

import base64
import contextlib
import csv
import html
import io
import json
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan import geodesy

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from hapsplan.city import City
    from hapsplan.config import RunConfig
    from hapsplan.scenario import Scenario

__all__ = [
    "COLUMN_WIDTH_IN",
    "PAGE_WIDTH_IN",
    "FIGURES",
    "History",
    "read_history",
    "SKY_GRID",
    "build_figures",
    "figure_captions",
    "sky_mask",
    "fig_receivers_map",
    "fig_count_over_generations",
    "fig_crlb_by_count_over_generations",
    "fig_crlb_by_count_final",
    "fig_crlb_maps",
    "fig_skyplot",
    "fig_haps_plan",
    "fig_crlb_over_time",
    "save_figure",
    "write_view3d",
    "write_report_html",
    "write_all",
    "regenerate",
]

#: Width of one IEEE column [in].
COLUMN_WIDTH_IN = 3.5
#: Width of a two-column IEEE figure [in].
PAGE_WIDTH_IN = 7.16
#: Raster resolution of the PNG figures [dots per inch].
PNG_DPI = 200
#: Ray grid of the skyplot's building mask: azimuths over 360 deg, elevations over 90 deg.
SKY_GRID = (360, 90)

#: Okabe-Ito palette (Wong, Nature Methods 8:441, 2011): safe for all common colour-vision
#: deficiencies.
OKABE_ITO = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky": "#56B4E9",
    "green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "purple": "#CC79A7",
}
LOS_COLOR = OKABE_ITO["green"]
NLOS_COLOR = OKABE_ITO["vermillion"]
HAPS_COLOR = OKABE_ITO["purple"]
RECEIVER_COLOR = OKABE_ITO["blue"]
SAT_ONLY_COLOR = OKABE_ITO["vermillion"]
CHOSEN_COLOR = OKABE_ITO["blue"]
ROI_COLOR = OKABE_ITO["orange"]
BELOW_MASK_COLOR = "#8c8c8c"
CRLB_CMAP = "viridis"

#: Figure files a run writes (stem -> what it shows); ``fig_crlb_over_time`` only with
#: several epochs.
FIGURES = {
    "fig_receivers_map": "Receivers on the streets of the region of interest (paper Fig. 2)",
    "fig_count_over_generations": "Number of HAPS in the best solution per generation "
    "(paper Fig. 3)",
    "fig_crlb_by_count_over_generations": "Lowest average 3D CRLB per HAPS count per "
    "generation (paper Fig. 4)",
    "fig_crlb_by_count_final": "Lowest average 3D CRLB per HAPS count in the final generation "
    "(paper Fig. 5)",
    "fig_crlb_maps": "3D CRLB of every receiver, satellites only and with the chosen HAPS",
    "fig_skyplot": "Sky of the worst satellite-only receiver",
    "fig_haps_plan": "Plan view of the chosen HAPS and the feasible region",
    "fig_crlb_over_time": "Average 3D CRLB over time",
}

_RC = {
    "font.family": "serif",
    "font.serif": ["STIXGeneral", "DejaVu Serif", "Times New Roman", "Times"],
    "mathtext.fontset": "stix",
    "font.size": 8.0,
    "axes.titlesize": 8.0,
    "axes.labelsize": 8.0,
    "legend.fontsize": 7.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "axes.linewidth": 0.6,
    "lines.linewidth": 1.2,
    "lines.markersize": 4.0,
    "grid.linewidth": 0.4,
    "grid.alpha": 0.6,
    "grid.color": "#b0b0b0",
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "xtick.major.size": 3.0,
    "ytick.major.size": 3.0,
    "xtick.direction": "in",
    "ytick.direction": "in",
    "legend.frameon": False,
    "legend.handlelength": 1.8,
    "legend.columnspacing": 1.2,
    "axes.axisbelow": True,
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "savefig.dpi": PNG_DPI,
    "figure.dpi": 100,
    "image.cmap": CRLB_CMAP,
}


@contextlib.contextmanager
def _style() -> Iterator[None]:
    """The report's matplotlib style, applied only inside the block."""
    import matplotlib

    with matplotlib.rc_context(_RC):
        yield


def _new_figure(width_in: float, height_in: float) -> Figure:
    """A pyplot-free figure with its own Agg canvas and constrained layout."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    fig.get_layout_engine().set(w_pad=0.02, h_pad=0.02, wspace=0.02, hspace=0.02)
    return fig


# =========================================================================== data helpers
def _num(value: Any) -> float:
    """A summary number as float; JSON ``null`` (non-finite when written) becomes ``inf``.

    ``runner`` writes non-finite floats as ``null``; the only non-finite values a summary
    holds are unbounded CRLBs (unobservable receivers) and undefined ratios, so ``null``
    is read back as ``inf`` and :func:`_fmt` prints it as "unbounded".
    """
    if value is None:
        return math.inf
    return float(value)


def _fmt(value: Any, digits: int = 2, unit: str = "") -> str:
    """A number for tables and labels; non-finite values are spelled out."""
    v = _num(value)
    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        return "unbounded"
    return f"{v:.{digits}f}{unit}"


@dataclass(frozen=True)
class History:
    """The per-generation record of a run (``history.csv``).

    Attributes
    ----------
    generation, evaluations, best_count : (G,) int
        Generation index, cumulative objective evaluations and HAPS count of the best
        solution after each generation.
    best_mean_crlb_m : (G,) float
        Average 3D CRLB of the best solution [m].
    best_feasible : (G,) bool
        Whether the best solution meets the threshold.
    lowest_by_count : dict of int to (G,) float
        Lowest average 3D CRLB among the members with that HAPS count [m]; NaN in
        generations where no member had that count.
    """

    generation: NDArray[np.int64]
    evaluations: NDArray[np.int64]
    best_count: NDArray[np.int64]
    best_mean_crlb_m: NDArray[np.float64]
    best_feasible: NDArray[np.bool_]
    lowest_by_count: dict[int, NDArray[np.float64]]

    @classmethod
    def from_csv_text(cls, text: str) -> History:
        """Parse the text of a ``history.csv`` written by :mod:`hapsplan.runner`."""
        rows = list(csv.DictReader(io.StringIO(text)))
        if not rows:
            raise ValueError("history.csv has no generations")

        def col(name: str, dtype: type) -> NDArray:
            values = [r.get(name, "") for r in rows]
            if dtype is float:
                return np.array([float(v) if v not in ("", None) else np.nan for v in values])
            return np.array([int(float(v)) if v not in ("", None) else 0 for v in values])

        prefix = "lowest_mean_crlb_m_count_"
        counts = sorted(int(k[len(prefix) :]) for k in rows[0] if k and k.startswith(prefix))
        return cls(
            generation=col("generation", int),
            evaluations=col("evaluations", int),
            best_count=col("best_count", int),
            best_mean_crlb_m=col("best_mean_crlb_m", float),
            best_feasible=col("best_feasible", int).astype(bool),
            lowest_by_count={n: col(f"{prefix}{n}", float) for n in counts},
        )


def read_history(path: str | Path) -> History:
    """Read a run's ``history.csv``.

    Parameters
    ----------
    path : str or Path
        The CSV file.

    Returns
    -------
    History
    """
    return History.from_csv_text(Path(path).read_text(encoding="utf-8"))


def _roi_polygon(roi_lla: ArrayLike | None, origin_lla: ArrayLike):
    """The region of interest as a shapely polygon in the city frame, or ``None``."""
    if roi_lla is None:
        return None
    from hapsplan.receivers import roi_polygon_enu

    return roi_polygon_enu(np.asarray(roi_lla, dtype=float), origin_lla)


def _center_city_enu(scenario: Scenario) -> NDArray[np.float64]:
    """Region centre ``p_c`` in the city frame [m]."""
    return geodesy.lla_to_enu(scenario.region.center_lla, scenario.city.origin_lla)


def _haps_array(haps: Any) -> NDArray[np.float64]:
    """HAPS as a (K, 3) lat/lon/alt array from summary dicts or an array."""
    if haps is None:
        return np.zeros((0, 3))
    if len(haps) and isinstance(haps[0], Mapping):
        return np.array([[h["lat_deg"], h["lon_deg"], h["alt_m"]] for h in haps], dtype=float)
    return np.asarray(haps, dtype=float).reshape(-1, 3)


def _nice_length(span: float, fraction: float = 0.2) -> float:
    """A 1-2-5 round length close to ``fraction`` of ``span``."""
    target = max(span * fraction, 1e-9)
    exp = math.floor(math.log10(target))
    for mult in (5.0, 2.0, 1.0):
        if mult * 10**exp <= target:
            return mult * 10**exp
    return 10**exp


def _view_box(
    points: NDArray[np.float64], roi, city: City, pad_fraction: float = 0.12
) -> tuple[float, float, float, float]:
    """x0, x1, y0, y1 [m]: the receivers, ``p_c`` and the ROI with a margin, inside the city."""
    xy = points[:, :2]
    if roi is not None:
        xy = np.vstack([xy, np.asarray(roi.exterior.coords)[:, :2]])
    x0, y0 = xy.min(axis=0)
    x1, y1 = xy.max(axis=0)
    pad = pad_fraction * max(x1 - x0, y1 - y0, 1.0)
    x0, x1, y0, y1 = x0 - pad, x1 + pad, y0 - pad, y1 + pad
    b = city.bounds_enu_m
    if len(city.vertices_enu_m):
        x0, y0 = max(x0, b[0, 0]), max(y0, b[0, 1])
        x1, y1 = min(x1, b[1, 0]), min(y1, b[1, 1])
        # never crop away the data themselves
        x0, y0 = min(x0, xy[:, 0].min()), min(y0, xy[:, 1].min())
        x1, y1 = max(x1, xy[:, 0].max()), max(y1, xy[:, 1].max())
    return float(x0), float(x1), float(y0), float(y1)


def _polygon_path(poly):
    """A matplotlib Path of a shapely Polygon or MultiPolygon (holes kept)."""
    from matplotlib.path import Path as MplPath

    parts = list(poly.geoms) if hasattr(poly, "geoms") else [poly]
    verts, codes = [], []
    for part in parts:
        for ring in (part.exterior, *part.interiors):
            xy = np.asarray(ring.coords)[:, :2]
            if len(xy) < 3:
                continue
            verts.append(xy)
            codes += [MplPath.MOVETO] + [MplPath.LINETO] * (len(xy) - 2) + [MplPath.CLOSEPOLY]
    if not verts:
        return None
    return MplPath(np.concatenate(verts), codes)


def _footprints(
    ax: Axes,
    city: City,
    view: tuple[float, float, float, float],
    *,
    by_height: bool,
    cmap: Any = None,
    norm: Any = None,
):
    """Draw the footprints that meet the view; return the collection (or ``None``)."""
    import shapely
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import PathPatch

    x0, x1, y0, y1 = view
    window = shapely.box(x0, y0, x1, y1)
    patches, heights = [], []
    for poly, h in zip(city.footprints_enu_m, city.heights_m, strict=True):
        if not poly.intersects(window):
            continue
        path = _polygon_path(poly)
        if path is not None:
            patches.append(PathPatch(path))
            heights.append(h)
    if not patches:
        return None
    if by_height:
        coll = PatchCollection(patches, cmap=cmap, norm=norm, edgecolor="#404040", linewidth=0.2)
        coll.set_array(np.asarray(heights))
    else:
        coll = PatchCollection(patches, facecolor="#d9d9d9", edgecolor="#9a9a9a", linewidth=0.25)
    coll.set_zorder(1)
    ax.add_collection(coll)
    return coll


def _heights_in_view(city: City, view: tuple[float, float, float, float]) -> NDArray[np.float64]:
    """Heights [m] of the footprints that meet the view."""
    import shapely

    window = shapely.box(view[0], view[2], view[1], view[3])
    keep = [poly.intersects(window) for poly in city.footprints_enu_m]
    return np.asarray(city.heights_m)[np.asarray(keep, dtype=bool)]


def _map_decorations(ax: Axes, view: tuple[float, float, float, float]) -> None:
    """Scale bar (lower right) and north arrow (upper right) with white halos."""
    from matplotlib import patheffects
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    x0, x1, _, _ = view
    length = _nice_length(x1 - x0)
    label = f"{length / 1000:g} km" if length >= 1000 else f"{length:g} m"
    bar = AnchoredSizeBar(
        ax.transData,
        length,
        label,
        loc="lower right",
        pad=0.3,
        borderpad=0.4,
        sep=2,
        frameon=True,
        size_vertical=0,
        fontproperties={"size": 7},
    )
    bar.patch.set(facecolor="white", alpha=0.85, edgecolor="none")
    ax.add_artist(bar)
    halo = [patheffects.withStroke(linewidth=2.0, foreground="white")]
    ax.annotate(
        "",
        xy=(0.94, 0.96),
        xytext=(0.94, 0.82),
        xycoords="axes fraction",
        arrowprops={"arrowstyle": "-|>,head_width=0.25,head_length=0.5", "color": "k", "lw": 1.0},
        zorder=6,
    )
    ax.text(
        0.94,
        0.79,
        "N",
        transform=ax.transAxes,
        ha="center",
        va="top",
        fontsize=8,
        fontweight="bold",
        path_effects=halo,
        zorder=6,
    )


def _map_height_in(
    width_in: float, view: tuple[float, float, float, float], extra_in: float
) -> float:
    """Figure height for an equal-aspect map of ``view`` at a width, plus legends/labels."""
    x0, x1, y0, y1 = view
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    return float(np.clip(width_in * aspect + extra_in, 2.2, 1.6 * width_in))


# =========================================================================== Fig. 2
def fig_receivers_map(
    scenario: Scenario,
    *,
    roi_lla: ArrayLike | None = None,
    width_in: float = COLUMN_WIDTH_IN,
) -> Figure:
    """Receiver locations over the building footprints (paper Fig. 2).

    Parameters
    ----------
    scenario : Scenario
        Supplies the city, the receivers and the region centre ``p_c``.
    roi_lla : (V, 2) float, optional
        Region of interest as (lat, lon) vertices [deg]; drawn as an outline when given.
    width_in : float
        Figure width [in].

    Returns
    -------
    matplotlib.figure.Figure
        Axes in metres east/north of the city origin, footprints shaded by building height
        (colour bar), receivers, ROI, ``p_c``, scale bar and north arrow.
    """
    from matplotlib.colors import LinearSegmentedColormap, Normalize

    with _style():
        city = scenario.city
        rx = scenario.receivers_enu_m
        roi = _roi_polygon(roi_lla, city.origin_lla)
        pc = _center_city_enu(scenario)
        view = _view_box(np.vstack([rx, pc[None]]), roi, city)
        fig = _new_figure(width_in, _map_height_in(width_in - 1.2, view, 0.75))
        ax = fig.add_subplot()
        heights = _heights_in_view(city, view)
        cmap = LinearSegmentedColormap.from_list("heights", ["#f0f0f0", "#9e9e9e", "#3a3a3a"])
        norm = Normalize(vmin=0.0, vmax=float(heights.max()) if heights.size else 1.0)
        coll = _footprints(ax, city, view, by_height=True, cmap=cmap, norm=norm)
        if coll is not None:
            cbar = fig.colorbar(coll, ax=ax, shrink=0.9, pad=0.02, aspect=30)
            cbar.set_label("Building height [m]")
            cbar.outline.set_linewidth(0.5)
        handles = []
        if roi is not None:
            (h,) = ax.plot(
                *np.asarray(roi.exterior.coords)[:, :2].T,
                color=ROI_COLOR,
                lw=1.2,
                ls=(0, (4, 1.5)),
                zorder=3,
                label="Region of interest",
            )
            handles.append(h)
        h = ax.scatter(
            rx[:, 0],
            rx[:, 1],
            s=7,
            c=RECEIVER_COLOR,
            edgecolors="white",
            linewidths=0.3,
            zorder=4,
            label=f"Receivers ($N_r$ = {len(rx)})",
        )
        handles.append(h)
        (h,) = ax.plot(
            pc[0],
            pc[1],
            ls="none",
            marker="*",
            ms=9,
            mfc=OKABE_ITO["yellow"],
            mec="k",
            mew=0.6,
            zorder=5,
            label=r"Region centre $\mathbf{p}^{\mathrm{c}}$",
        )
        handles.append(h)
        ax.set_xlim(view[0], view[1])
        ax.set_ylim(view[2], view[3])
        ax.set_aspect("equal")
        ax.set_xlabel("East of city origin [m]")
        ax.set_ylabel("North of city origin [m]")
        ax.tick_params(top=True, right=True)
        _map_decorations(ax, view)
        fig.legend(
            handles=handles,
            loc="outside upper center",
            ncol=len(handles),
            handletextpad=0.4,
            columnspacing=1.0,
        )
    return fig


# =========================================================================== Fig. 3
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

    with _style():
        fig = _new_figure(width_in, 0.62 * width_in)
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


# =========================================================================== Fig. 4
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

    with _style():
        fig = _new_figure(width_in, 0.78 * width_in)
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


# =========================================================================== Fig. 5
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

    with _style():
        fig = _new_figure(width_in, 0.78 * width_in)
        ax = fig.add_subplot()
        items = sorted((int(k), _num(v)) for k, v in lowest_by_count.items())
        counts = np.array([k for k, _ in items], dtype=int)
        values = np.array([v for _, v in items], dtype=float)
        finite = np.isfinite(values)
        handles = []
        sat = _num(satellite_only_mean_m)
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


# =========================================================================== CRLB maps
def fig_crlb_maps(
    scenario: Scenario,
    satellite_only_m: ArrayLike,
    chosen_m: ArrayLike,
    *,
    chosen_label: str = "With the chosen HAPS",
    roi_lla: ArrayLike | None = None,
    width_in: float = PAGE_WIDTH_IN,
) -> Figure:
    """Per-receiver 3D CRLB, satellites only next to the chosen configuration.

    Both panels share one colour scale (``viridis``). Receivers whose CRLB is unbounded
    (fewer than four links or singular geometry) are drawn as black crosses.

    Parameters
    ----------
    scenario : Scenario
        Supplies the city and the receivers.
    satellite_only_m, chosen_m : (N,) float
        3D CRLB of every receiver [m] without and with the HAPS (``inf`` = unbounded).
    chosen_label : str
        Title of the right panel.
    roi_lla : (V, 2) float, optional
        Region of interest (lat, lon) [deg], outlined when given.
    width_in : float
        Figure width [in].

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.lines import Line2D

    a = np.asarray(satellite_only_m, dtype=float)
    b = np.asarray(chosen_m, dtype=float)
    with _style():
        city = scenario.city
        rx = scenario.receivers_enu_m
        roi = _roi_polygon(roi_lla, city.origin_lla)
        view = _view_box(rx, roi, city)
        finite = np.concatenate([a[np.isfinite(a)], b[np.isfinite(b)]])
        vmin = float(finite.min()) if finite.size else 1.0
        vmax = float(finite.max()) if finite.size else 2.0
        vmax = max(vmax, vmin * (1 + 1e-6))
        # a log scale when the values span more than a decade keeps both panels readable
        norm = LogNorm(vmin, vmax) if vmax / max(vmin, 1e-9) > 10 else Normalize(vmin, vmax)
        panel_w = width_in * 0.44
        fig = _new_figure(width_in, _map_height_in(panel_w, view, 0.7))
        axes = fig.subplots(1, 2, sharex=True, sharey=True)
        sc = None
        for ax, values, title in zip(axes, (a, b), ("Satellites only", chosen_label), strict=True):
            _footprints(ax, city, view, by_height=False)
            if roi is not None:
                ax.plot(
                    *np.asarray(roi.exterior.coords)[:, :2].T,
                    color="#404040",
                    lw=0.8,
                    ls=(0, (4, 1.5)),
                    zorder=2,
                )
            ok = np.isfinite(values)
            sc = ax.scatter(
                rx[ok, 0],
                rx[ok, 1],
                c=values[ok],
                cmap=CRLB_CMAP,
                norm=norm,
                s=12,
                edgecolors="k",
                linewidths=0.25,
                zorder=4,
            )
            if (~ok).any():
                ax.scatter(
                    rx[~ok, 0], rx[~ok, 1], marker="x", s=16, c="k", linewidths=0.9, zorder=5
                )
            mean = float(np.mean(values))
            ax.set_title(f"{title}: mean {_fmt(mean, 1, ' m')}", pad=3)
            ax.set_xlim(view[0], view[1])
            ax.set_ylim(view[2], view[3])
            ax.set_aspect("equal")
            ax.set_xlabel("East of city origin [m]")
            ax.tick_params(top=True, right=True)
        axes[0].set_ylabel("North of city origin [m]")
        _map_decorations(axes[1], view)
        if sc is not None:
            cbar = fig.colorbar(sc, ax=list(axes), shrink=0.9, pad=0.015, aspect=30)
            cbar.set_label("3D CRLB [m]")
            cbar.outline.set_linewidth(0.5)
        handles = [
            Line2D(
                [],
                [],
                ls="none",
                marker="o",
                ms=4,
                mfc="#7f7f7f",
                mec="k",
                mew=0.3,
                label="Receiver (colour: 3D CRLB)",
            )
        ]
        n_bad = int((~np.isfinite(a)).sum() + (~np.isfinite(b)).sum())
        if n_bad:
            handles.append(
                Line2D(
                    [],
                    [],
                    ls="none",
                    marker="x",
                    ms=4,
                    color="k",
                    label="Unobservable (CRLB unbounded)",
                )
            )
        if roi is not None:
            handles.append(
                Line2D(
                    [], [], color="#404040", lw=0.8, ls=(0, (4, 1.5)), label="Region of interest"
                )
            )
        fig.legend(handles=handles, loc="outside lower center", ncol=len(handles))
    return fig


# =========================================================================== skyplot
def sky_mask(
    city: City,
    receiver_enu_m: ArrayLike,
    *,
    n_azimuth: int = SKY_GRID[0],
    n_elevation: int = SKY_GRID[1],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]:
    """Which parts of a receiver's sky the buildings block, by ray casting.

    One ray per cell centre of an azimuth x elevation grid is cast with ``city.los`` to a
    point beyond every building (twice the model's horizontal diagonal away).

    Parameters
    ----------
    city : City
        The buildings (its ``los`` does the ray casting).
    receiver_enu_m : (3,) float
        Receiver position in the city frame [m].
    n_azimuth, n_elevation : int
        Grid size over 0-360 deg azimuth and 0-90 deg elevation.

    Returns
    -------
    az_edges_deg : (n_azimuth + 1,) float
        Azimuth cell edges, clockwise from north [deg].
    el_edges_deg : (n_elevation + 1,) float
        Elevation cell edges [deg].
    blocked : (n_elevation, n_azimuth) bool
        True where the ray through the cell centre hits a building.
    skyline_deg : (n_azimuth,) float
        Per azimuth, the top edge of the highest blocked cell [deg] (0 where none is).
    """
    rx = np.asarray(receiver_enu_m, dtype=float).reshape(3)
    az_edges = np.linspace(0.0, 360.0, n_azimuth + 1)
    el_edges = np.linspace(0.0, 90.0, n_elevation + 1)
    az = np.radians(0.5 * (az_edges[:-1] + az_edges[1:]))
    el = np.radians(0.5 * (el_edges[:-1] + el_edges[1:]))
    ee, aa = np.meshgrid(el, az, indexing="ij")  # (n_el, n_az)
    dirs = np.stack(
        [np.cos(ee) * np.sin(aa), np.cos(ee) * np.cos(aa), np.sin(ee)], axis=-1
    ).reshape(-1, 3)
    b = city.bounds_enu_m
    reach = 2.0 * float(np.linalg.norm(b[1] - b[0])) + 2.0 * float(
        np.max(np.abs(rx[:2] - 0.5 * (b[0, :2] + b[1, :2])))
    )
    reach = max(reach, 1.0)
    los = np.asarray(city.los(rx[None], rx + reach * dirs)).reshape(n_elevation, n_azimuth)
    blocked = ~los
    top = np.where(blocked, el_edges[1:, None], 0.0)
    return az_edges, el_edges, blocked, top.max(axis=0)


_SYSTEM_LETTER = {"GPS": "G", "GAL": "E", "BDS": "C", "GLO": "R", "QZS": "J", "IRN": "I"}


def _short_name(name: str, system: str) -> str:
    """A compact satellite label such as ``G13`` from a TLE name."""
    letter = _SYSTEM_LETTER.get(str(system).upper(), str(system)[:1].upper())
    m = re.search(r"PRN\s*([A-Z]?)\s*0*(\d+)", name, flags=re.IGNORECASE)
    if m:
        return f"{m.group(1).upper() or letter}{int(m.group(2)):02d}"
    m = re.search(r"\(([A-Z])?0*(\d+)\)", name)
    if m:
        return f"{m.group(1) or letter}{int(m.group(2)):02d}"
    m = re.fullmatch(r"([A-Z])0*(\d+)", name.strip())
    if m:
        return f"{m.group(1)}{int(m.group(2)):02d}"
    return name.strip().split()[-1][:6] if name.strip() else letter


def _sat_label(sats: Any, m: int) -> str:
    """Label of satellite ``m`` of a SatelliteSet: its RINEX id, else one from its name."""
    ids = getattr(sats, "ids", ())
    if ids and ids[m]:
        return str(ids[m])
    return _short_name(sats.names[m], sats.systems[m])


def _worst_receiver(crlb_m: NDArray[np.float64]) -> int:
    """Index of the largest CRLB (unbounded counts as largest)."""
    x = np.where(np.isnan(crlb_m), -np.inf, crlb_m)
    return int(np.argmax(x))


def _emptiest_azimuth(azimuths_deg: ArrayLike, step_deg: float = 7.5) -> float:
    """The azimuth [deg] farthest from every plotted source, for the elevation labels."""
    az = np.asarray(azimuths_deg, dtype=float).reshape(-1)
    candidates = np.arange(0.0, 360.0, step_deg)
    # keep the labels off the cardinal directions, where the N/E/S/W labels and grid sit
    candidates = candidates[np.abs(((candidates + 45.0) % 90.0) - 45.0) >= 15.0]
    if az.size == 0:
        return float(candidates[0])
    diff = np.abs(((candidates[:, None] - az[None, :]) + 180.0) % 360.0 - 180.0)
    return float(candidates[np.argmax(diff.min(axis=1))])


def _haps_look(
    scenario: Scenario, haps_lla: NDArray[np.float64], receiver: int
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
    """Azimuth/elevation [deg] of each HAPS from a receiver, its visibility and LOS."""
    if haps_lla.shape[0] == 0:
        return np.zeros((0, 3)), np.zeros(0, bool), np.zeros(0, bool)
    angles = geodesy.look_angles(
        scenario.receivers_ecef_m[receiver][None], geodesy.lla_to_ecef(haps_lla)
    )[0]
    links = scenario.haps_links(scenario.haps_lla_to_region_enu(haps_lla)[None])
    return angles, links["visible"][0, receiver], links["los"][0, receiver]


def fig_skyplot(
    scenario: Scenario,
    haps_lla: Any = (),
    *,
    receiver: int | None = None,
    epoch_index: int = 0,
    n_azimuth: int = SKY_GRID[0],
    n_elevation: int = SKY_GRID[1],
    width_in: float = COLUMN_WIDTH_IN,
) -> Figure:
    """Skyplot of one receiver: satellites and HAPS (LOS/NLOS) over the building skyline.

    Polar plot with north up, azimuth clockwise and 90 deg elevation at the centre. The
    blocked sky is found by ray casting from the receiver with :func:`sky_mask`; a source is
    marked LOS or NLOS by the scenario's own per-link verdict.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    haps_lla : (K, 3) float or list of dict
        The HAPS (lat [deg], lon [deg], alt [m]), or the ``haps`` list of a summary.
    receiver : int, optional
        Receiver index; default the worst receiver of the satellite-only case.
    epoch_index : int
        Which epoch's satellites to show.
    n_azimuth, n_elevation : int
        Ray grid of the skyline.
    width_in : float
        Figure width [in].

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib import patheffects
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    haps = _haps_array(haps_lla)
    j = _worst_receiver(scenario.satellite_only_crlb_m) if receiver is None else int(receiver)
    links = scenario.satellite_links[epoch_index]
    sats = scenario.satellites[epoch_index]
    az_edges, el_edges, blocked, skyline = sky_mask(
        scenario.city, scenario.receivers_enu_m[j], n_azimuth=n_azimuth, n_elevation=n_elevation
    )
    with _style():
        fig = _new_figure(width_in, 1.18 * width_in)
        ax = fig.add_subplot(projection="polar")
        ax.set_axisbelow(False)  # grid and elevation labels over the shaded sky
        ax.set_theta_zero_location("N")
        ax.set_theta_direction(-1)
        theta_e, r_e = np.meshgrid(np.radians(az_edges), 90.0 - el_edges)
        ax.pcolormesh(
            theta_e,
            r_e,
            np.ma.masked_where(~blocked, np.ones(blocked.shape)),
            cmap=ListedColormap(["#bdbdbd"]),
            vmin=0,
            vmax=1,
            shading="flat",
            zorder=1,
            rasterized=True,
        )
        theta_c = np.radians(
            np.append(
                0.5 * (az_edges[:-1] + az_edges[1:]),
                az_edges[0] + 0.5 * (az_edges[1] - az_edges[0]) + 360.0,
            )
        )
        ax.plot(theta_c, 90.0 - np.append(skyline, skyline[0]), color="#4d4d4d", lw=0.6, zorder=2)
        mask = scenario.elevation_mask_deg
        ax.plot(
            np.linspace(0, 2 * np.pi, 361),
            np.full(361, 90.0 - mask),
            color="k",
            ls=":",
            lw=0.8,
            zorder=2,
        )
        halo = [patheffects.withStroke(linewidth=1.8, foreground="white")]
        vis = links["visible"][j]
        los = links["los"][j]
        az = links["azimuth_deg"][j]
        el = links["elevation_deg"][j]
        for sel, is_los in ((vis & los, True), (vis & ~los, False)):
            color = LOS_COLOR if is_los else NLOS_COLOR
            ax.plot(
                np.radians(az[sel]),
                90.0 - el[sel],
                ls="none",
                marker="o",
                ms=5.5,
                mfc=color if is_los else "white",
                mec=color,
                mew=1.1,
                zorder=4,
            )
        for m in np.flatnonzero(vis):
            ax.annotate(
                _sat_label(sats, m),
                (np.radians(az[m]), 90.0 - el[m]),
                xytext=(4, 3),
                textcoords="offset points",
                fontsize=6,
                path_effects=halo,
                zorder=6,
            )
        h_angles, h_vis, h_los = _haps_look(scenario, haps, j)
        below = BELOW_MASK_COLOR
        for k in range(haps.shape[0]):
            color = (LOS_COLOR if h_los[k] else NLOS_COLOR) if h_vis[k] else below
            ax.plot(
                np.radians(h_angles[k, 0]),
                90.0 - max(h_angles[k, 1], 0.0),
                ls="none",
                marker="^",
                ms=6.5,
                mfc=color if h_los[k] else "white",
                mec=color,
                mew=1.1,
                zorder=5,
            )
            ax.annotate(
                f"H{k + 1}",
                (np.radians(h_angles[k, 0]), 90.0 - max(h_angles[k, 1], 0.0)),
                xytext=(4, -8),
                textcoords="offset points",
                fontsize=6,
                path_effects=halo,
                zorder=6,
            )
        ax.set_rlim(0.0, 90.0)
        el_ticks = [e for e in (15, 30, 45, 60, 75) if e != mask]
        ax.set_rticks([90.0 - e for e in el_ticks])
        ax.set_yticklabels(
            [f"{e}°" for e in el_ticks],
            fontsize=6,
            path_effects=[patheffects.withStroke(linewidth=1.8, foreground="white")],
        )
        ax.set_rlabel_position(_emptiest_azimuth(np.concatenate([az[vis], h_angles[:, 0]])))
        ax.set_thetagrids(
            range(0, 360, 30),
            [{0: "N", 90: "E", 180: "S", 270: "W"}.get(a, f"{a}°") for a in range(0, 360, 30)],
        )
        ax.tick_params(axis="x", pad=0)
        ax.grid(True, lw=0.4, color="#6e6e6e", alpha=0.7)
        n_sat = int(vis.sum())
        n_los = int((vis & los).sum())
        epoch = scenario.epochs_utc[epoch_index].strftime("%Y-%m-%d %H:%M UTC")
        fig.suptitle(f"Receiver {j}: {n_los} of {n_sat} satellites in LOS, {epoch}", fontsize=8)
        handles = [
            Line2D(
                [],
                [],
                ls="none",
                marker="o",
                ms=5,
                mfc=LOS_COLOR,
                mec=LOS_COLOR,
                label="Satellite, LOS",
            ),
            Line2D(
                [],
                [],
                ls="none",
                marker="o",
                ms=5,
                mfc="white",
                mec=NLOS_COLOR,
                mew=1.1,
                label="Satellite, NLOS",
            ),
        ]
        if haps.shape[0]:
            handles += [
                Line2D(
                    [],
                    [],
                    ls="none",
                    marker="^",
                    ms=6,
                    mfc=LOS_COLOR,
                    mec=LOS_COLOR,
                    label="HAPS, LOS",
                ),
                Line2D(
                    [],
                    [],
                    ls="none",
                    marker="^",
                    ms=6,
                    mfc="white",
                    mec=NLOS_COLOR,
                    mew=1.1,
                    label="HAPS, NLOS",
                ),
            ]
        if haps.shape[0] and not np.all(h_vis):
            handles.append(
                Line2D(
                    [],
                    [],
                    ls="none",
                    marker="^",
                    ms=6,
                    mfc="white",
                    mec=BELOW_MASK_COLOR,
                    mew=1.1,
                    label="HAPS below the mask (unused)",
                )
            )
        handles += [
            Patch(facecolor="#bdbdbd", edgecolor="#4d4d4d", lw=0.6, label="Blocked by buildings"),
            Line2D([], [], color="k", ls=":", lw=0.8, label=f"Elevation mask {mask:g}°"),
        ]
        fig.legend(handles=handles, loc="outside lower center", ncol=2, columnspacing=1.0)
    return fig


# =========================================================================== HAPS plan
def fig_haps_plan(
    scenario: Scenario,
    haps_lla: Any,
    *,
    width_in: float = COLUMN_WIDTH_IN,
) -> Figure:
    """Plan view of the HAPS around the city, with the feasible region.

    A HAPS at altitude ``h`` is feasible inside the disc where its elevation from ``p_c`` is
    at least ``min_elevation_deg`` (the region has no inner radius: straight overhead is
    feasible). The disc's radius grows with altitude, so the plot shows the disc reachable
    at ``alt_min`` and the band added up to ``alt_max`` (exact WGS-84 edge, per azimuth).

    Parameters
    ----------
    scenario : Scenario
        Supplies the region and the city.
    haps_lla : (K, 3) float or list of dict
        The HAPS (lat [deg], lon [deg], alt [m]) or a summary's ``haps`` list.
    width_in : float
        Figure width [in].

    Returns
    -------
    matplotlib.figure.Figure
        Axes in km east/north of ``p_c``.
    """
    from matplotlib import patheffects
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    region = scenario.region
    haps = _haps_array(haps_lla)
    az = np.linspace(0.0, 360.0, 721)
    lo = region.edge_point_enu_m(az, np.full_like(az, region.alt_min_m)) / 1000.0
    hi = region.edge_point_enu_m(az, np.full_like(az, region.alt_max_m)) / 1000.0
    r_lo = float(np.hypot(lo[:, 0], lo[:, 1]).mean())
    r_hi = float(np.hypot(hi[:, 0], hi[:, 1]).mean())
    with _style():
        fig = _new_figure(width_in, 1.12 * width_in)
        ax = fig.add_subplot()
        band = np.concatenate([hi[:, :2], lo[::-1, :2]])
        ax.fill(band[:, 0], band[:, 1], facecolor="#deebf7", edgecolor="none", zorder=0)
        ax.fill(lo[:, 0], lo[:, 1], facecolor="#9ecae1", edgecolor="none", zorder=0)
        ax.plot(hi[:, 0], hi[:, 1], color="#3182bd", lw=0.6)
        ax.plot(lo[:, 0], lo[:, 1], color="#3182bd", lw=0.6, ls="--")
        # city extent: the model's bounding box, mapped into the region frame
        b = scenario.city.bounds_enu_m
        corners_city = np.array(
            [
                [b[0, 0], b[0, 1], 0.0],
                [b[1, 0], b[0, 1], 0.0],
                [b[1, 0], b[1, 1], 0.0],
                [b[0, 0], b[1, 1], 0.0],
                [b[0, 0], b[0, 1], 0.0],
            ]
        )
        corners = _city_to_region_enu(scenario, corners_city) / 1000.0
        ax.fill(corners[:, 0], corners[:, 1], facecolor="k", edgecolor="k", lw=0.6, zorder=3)
        halo = [patheffects.withStroke(linewidth=2.0, foreground="white")]
        if haps.shape[0]:
            enu = scenario.haps_lla_to_region_enu(haps) / 1000.0
            ax.plot(
                enu[:, 0],
                enu[:, 1],
                ls="none",
                marker="^",
                ms=7,
                mfc=HAPS_COLOR,
                mec="k",
                mew=0.6,
                zorder=5,
            )
            lim_guess = float(np.abs(hi[:, :2]).max())
            for k, (p, lla) in enumerate(zip(enu, haps, strict=True)):
                rad = math.hypot(p[0], p[1])
                ux, uy = (p[0] / rad, p[1] / rad) if rad > 1e-9 else (0.0, 1.0)
                if abs(p[0]) > 0.55 * lim_guess:  # near the left/right edge: label inwards
                    ux = -ux
                ax.annotate(
                    f"H{k + 1}: {lla[2] / 1000:.1f} km",
                    (p[0], p[1]),
                    xytext=(9 * ux, 9 * uy),
                    textcoords="offset points",
                    ha="left" if ux >= 0 else "right",
                    va="bottom" if uy >= 0 else "top",
                    fontsize=6.5,
                    path_effects=halo,
                    zorder=6,
                )
        lim = 1.06 * float(np.abs(hi[:, :2]).max())
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_xlabel(r"East of $\mathbf{p}^{\mathrm{c}}$ [km]")
        ax.set_ylabel(r"North of $\mathbf{p}^{\mathrm{c}}$ [km]")
        ax.tick_params(top=True, right=True)
        ax.grid(True, lw=0.3)
        size = np.ptp(corners[:, :2], axis=0)
        el = region.min_elevation_deg
        a_lo, a_hi = region.alt_min_m / 1000, region.alt_max_m / 1000
        handles = [
            Patch(
                facecolor="#9ecae1",
                edgecolor="#3182bd",
                lw=0.6,
                ls="--",
                label=f"Feasible at every altitude {a_lo:g}–{a_hi:g} km (r ≤ {r_lo:.0f} km)",
            ),
            Patch(
                facecolor="#deebf7",
                edgecolor="#3182bd",
                lw=0.6,
                label=rf"Feasible only above the $\theta$ = {el:g}° cone "
                f"({r_lo:.0f}–{r_hi:.0f} km)",
            ),
            Line2D(
                [],
                [],
                ls="none",
                marker="s",
                ms=4,
                color="k",
                label=rf"City model around $\mathbf{{p}}^{{\mathrm{{c}}}}$ "
                f"({size[0]:.1f} km × {size[1]:.1f} km)",
            ),
        ]
        if haps.shape[0]:
            handles.append(
                Line2D(
                    [],
                    [],
                    ls="none",
                    marker="^",
                    ms=6,
                    mfc=HAPS_COLOR,
                    mec="k",
                    mew=0.6,
                    label="HAPS (label: altitude)",
                )
            )
        fig.legend(handles=handles, loc="outside lower center", ncol=1)
    return fig


def _city_to_region_enu(scenario: Scenario, enu_city_m: ArrayLike) -> NDArray[np.float64]:
    """City-frame positions to the HAPS-region frame [m] (through ECEF)."""
    ecef = geodesy.enu_to_ecef(np.asarray(enu_city_m, dtype=float), scenario.city.origin_lla)
    return geodesy.ecef_to_enu(ecef, scenario.region.center_lla)


# =========================================================================== over time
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
    best = np.array([_num(e["best_mean_crlb_m"]) for e in by_epoch])
    sat = np.array([_num(e["satellite_only_mean_crlb_m"]) for e in by_epoch])
    with _style():
        fig = _new_figure(width_in, 0.72 * width_in)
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


# =========================================================================== saving
def _render(fig: Figure, fmt: str) -> bytes:
    """The figure as PNG (``PNG_DPI``) or PDF bytes, with hapsplan as the creator."""
    from hapsplan import __version__

    buf = io.BytesIO()
    if fmt == "png":
        metadata = {"Software": f"hapsplan {__version__} (matplotlib)"}
    else:
        metadata = {"Creator": f"hapsplan {__version__} (matplotlib)", "CreationDate": None}
    with _style():
        fig.savefig(buf, format=fmt, dpi=PNG_DPI, metadata=metadata)
    return buf.getvalue()


def save_figure(fig: Figure, stem: Path) -> tuple[Path, Path, bytes]:
    """Write a figure as ``stem.png`` (200 dpi) and ``stem.pdf``, each atomically.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    stem : Path
        Output path without suffix.

    Returns
    -------
    png_path, pdf_path : Path
        The files written.
    png_bytes : bytes
        The PNG, for embedding.
    """
    from hapsplan.runner import atomic_write_bytes

    stem = Path(stem)
    png = _render(fig, "png")
    pdf = _render(fig, "pdf")
    png_path = stem.with_name(stem.name + ".png")
    pdf_path = stem.with_name(stem.name + ".pdf")
    atomic_write_bytes(png_path, png)
    atomic_write_bytes(pdf_path, pdf)
    return png_path, pdf_path, png


# =========================================================================== 3D view
def _crop_mesh(
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    view: tuple[float, float, float, float],
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Triangles whose centroid lies in the horizontal view box, reindexed."""
    if faces.size == 0:
        return vertices[:0], faces
    x0, x1, y0, y1 = view
    cen = vertices[faces].mean(axis=1)
    keep = (cen[:, 0] >= x0) & (cen[:, 0] <= x1) & (cen[:, 1] >= y0) & (cen[:, 1] <= y1)
    sub = faces[keep]
    used, inverse = np.unique(sub.reshape(-1), return_inverse=True)
    return vertices[used], inverse.reshape(-1, 3)


def _cone_shell_surfaces(scenario: Scenario, n_az: int = 73, n_r: int = 12) -> list[dict]:
    """Boundary of the feasible region in km of the region frame: cone band and the caps."""
    region = scenario.region
    az = np.linspace(0.0, 360.0, n_az)
    lo = region.edge_point_enu_m(az, np.full_like(az, region.alt_min_m))
    hi = region.edge_point_enu_m(az, np.full_like(az, region.alt_max_m))
    frac = np.linspace(0.0, 1.0, 2)[:, None, None]
    band = lo[None] + frac * (hi - lo)[None]  # (2, n_az, 3): straight cone generators
    out = [{"name": f"cone θ = {region.min_elevation_deg:g}°", "xyz": band / 1000.0}]
    for alt, edge in ((region.alt_min_m, lo), (region.alt_max_m, hi)):
        s = np.linspace(0.0, 1.0, n_r)[:, None]
        ground = np.zeros((n_r, n_az, 3))
        ground[..., 0] = s * edge[None, :, 0]
        ground[..., 1] = s * edge[None, :, 1]
        lla = region.to_lla(ground)
        lla[..., 2] = alt
        cap = region.from_lla(lla)
        cap[-1] = edge  # the rim is the exact cone edge
        out.append({"name": f"altitude {alt / 1000:g} km", "xyz": cap / 1000.0})
    return out


#: Display height/width ratio of the HAPS-region scene of the 3D view (vertically
#: exaggerated, and labelled so).
_VIEW3D_REGION_Z_ASPECT = 0.3


def _view3d_figure(scenario: Scenario, summary: Mapping[str, Any], roi_lla: Any = None):
    """The plotly figure of :func:`write_view3d`."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    city = scenario.city
    rx = scenario.receivers_enu_m
    haps = _haps_array(summary.get("best", {}).get("haps"))
    sat_only = scenario.satellite_only_crlb_m
    chosen = scenario.crlb_m(haps) if haps.shape[0] else sat_only
    j = _worst_receiver(sat_only)
    roi = _roi_polygon(roi_lla, city.origin_lla)
    view = _view_box(rx, roi, city, pad_fraction=0.25)
    span = max(view[1] - view[0], view[3] - view[2])
    ray_len = 0.45 * span

    # the feasible region is ~10x wider than high: exaggerate its vertical axis (labelled)
    # so that the cone and the altitude band can be seen at all
    region = scenario.region
    half_width_km = float(region.box_enu_m[1, 0]) / 1000.0
    height_km = float(region.box_enu_m[1, 2]) / 1000.0
    z_exaggeration = max(1.0, _VIEW3D_REGION_Z_ASPECT / (height_km / (2.0 * half_width_km)))
    fig = make_subplots(
        rows=1,
        cols=2,
        specs=[[{"type": "scene"}, {"type": "scene"}]],
        column_widths=[0.58, 0.42],
        horizontal_spacing=0.07,
        subplot_titles=(
            "City frame [m], true scale; link rays show directions (fixed length "
            f"{ray_len:.0f} m), not distances",
            f"HAPS region frame [km] about p_c; vertical exaggeration ×{z_exaggeration:.1f}",
        ),
    )
    cbar_x = float(fig.layout.scene.domain.x[1]) + 0.005
    v, f = _crop_mesh(np.asarray(city.vertices_enu_m), np.asarray(city.faces), view)
    if f.size:
        fig.add_trace(
            go.Mesh3d(
                x=v[:, 0],
                y=v[:, 1],
                z=v[:, 2],
                i=f[:, 0],
                j=f[:, 1],
                k=f[:, 2],
                color="#c8c8c8",
                opacity=1.0,
                flatshading=True,
                name="Buildings",
                hoverinfo="skip",
                showlegend=True,
                lighting={"ambient": 0.55, "diffuse": 0.7, "specular": 0.05},
            ),
            row=1,
            col=1,
        )
    ok = np.isfinite(chosen)
    finite_vals = chosen[ok]
    hover = [
        f"receiver {i}<br>3D CRLB {_fmt(chosen[i], 2, ' m')} "
        f"(satellites only {_fmt(sat_only[i], 2, ' m')})"
        for i in range(len(rx))
    ]
    fig.add_trace(
        go.Scatter3d(
            x=rx[ok, 0],
            y=rx[ok, 1],
            z=rx[ok, 2],
            mode="markers",
            marker={
                "size": 4,
                "color": finite_vals,
                "colorscale": "Viridis",
                "cmin": float(finite_vals.min()) if finite_vals.size else 0.0,
                "cmax": float(finite_vals.max()) if finite_vals.size else 1.0,
                "colorbar": {
                    "title": {"text": "3D CRLB [m]"},
                    "x": cbar_x,
                    "xanchor": "left",
                    "len": 0.6,
                    "thickness": 14,
                },
                "line": {"width": 0},
            },
            text=[hover[i] for i in np.flatnonzero(ok)],
            hoverinfo="text",
            name=f"Receivers (colour: 3D CRLB with {haps.shape[0]} HAPS)",
        ),
        row=1,
        col=1,
    )
    if (~ok).any():
        fig.add_trace(
            go.Scatter3d(
                x=rx[~ok, 0],
                y=rx[~ok, 1],
                z=rx[~ok, 2],
                mode="markers",
                marker={"size": 4, "color": "black", "symbol": "x"},
                text=[hover[i] for i in np.flatnonzero(~ok)],
                hoverinfo="text",
                name="Unobservable receivers (CRLB unbounded)",
            ),
            row=1,
            col=1,
        )
    fig.add_trace(
        go.Scatter3d(
            x=[rx[j, 0]],
            y=[rx[j, 1]],
            z=[rx[j, 2]],
            mode="markers",
            marker={"size": 7, "color": "white", "line": {"color": "black", "width": 3}},
            name=f"Receiver {j} (worst with satellites only)",
            hoverinfo="name",
        ),
        row=1,
        col=1,
    )
    # links of the selected receiver, as direction rays
    links = scenario.satellite_links[0]
    sats = scenario.satellites[0]
    sat_city = geodesy.ecef_to_enu(sats.ecef_m, city.origin_lla)
    rays: dict[tuple[str, bool], list] = {}
    for m in np.flatnonzero(links["visible"][j]):
        u = sat_city[m] - rx[j]
        u = u / np.linalg.norm(u)
        key = ("Satellite", bool(links["los"][j, m]))
        rays.setdefault(key, []).append((rx[j], rx[j] + ray_len * u, _sat_label(sats, m)))
    h_angles, h_vis, h_los = _haps_look(scenario, haps, j)
    haps_region = scenario.haps_lla_to_region_enu(haps) if haps.shape[0] else np.zeros((0, 3))
    haps_city = scenario.region_to_city_enu(haps_region) if haps.shape[0] else haps_region
    for k in range(haps.shape[0]):
        if not h_vis[k]:
            continue
        u = haps_city[k] - rx[j]
        u = u / np.linalg.norm(u)
        rays.setdefault(("HAPS", bool(h_los[k])), []).append(
            (rx[j], rx[j] + ray_len * u, f"H{k + 1}")
        )
    for (kind, is_los), segs in sorted(rays.items()):
        xs, ys, zs, texts = [], [], [], []
        for a, b, name in segs:
            xs += [a[0], b[0], None]
            ys += [a[1], b[1], None]
            zs += [a[2], b[2], None]
            texts += [name, name, None]
        fig.add_trace(
            go.Scatter3d(
                x=xs,
                y=ys,
                z=zs,
                mode="lines",
                line={
                    "color": LOS_COLOR if is_los else NLOS_COLOR,
                    "width": 5 if kind == "HAPS" else 3,
                    "dash": "solid" if kind == "Satellite" else "dash",
                },
                text=texts,
                hoverinfo="text",
                name=f"{kind} {'LOS' if is_los else 'NLOS'} from receiver {j} ({len(segs)})",
            ),
            row=1,
            col=1,
        )
    # region scene: feasible shell, HAPS, city box, true-scale links
    for surf in _cone_shell_surfaces(scenario):
        xyz = surf["xyz"]
        fig.add_trace(
            go.Surface(
                x=xyz[..., 0],
                y=xyz[..., 1],
                z=xyz[..., 2],
                opacity=0.25,
                showscale=False,
                colorscale=[[0, "#3182bd"], [1, "#3182bd"]],
                name=f"Feasible region: {surf['name']}",
                hoverinfo="name",
                showlegend=True,
            ),
            row=1,
            col=2,
        )
    b = city.bounds_enu_m
    box_city = np.array(
        [
            [x, y, 0.0]
            for x, y in (
                (b[0, 0], b[0, 1]),
                (b[1, 0], b[0, 1]),
                (b[1, 0], b[1, 1]),
                (b[0, 0], b[1, 1]),
                (b[0, 0], b[0, 1]),
            )
        ]
    )
    box = _city_to_region_enu(scenario, box_city) / 1000.0
    fig.add_trace(
        go.Scatter3d(
            x=box[:, 0],
            y=box[:, 1],
            z=box[:, 2],
            mode="lines",
            line={"color": "black", "width": 4},
            name="City model extent",
        ),
        row=1,
        col=2,
    )
    if haps.shape[0]:
        hk = haps_region / 1000.0
        fig.add_trace(
            go.Scatter3d(
                x=hk[:, 0],
                y=hk[:, 1],
                z=hk[:, 2],
                mode="markers+text",
                marker={
                    "size": 6,
                    "color": HAPS_COLOR,
                    "symbol": "diamond",
                    "line": {"color": "black", "width": 1},
                },
                text=[f"H{k + 1} {lla[2] / 1000:.1f} km" for k, lla in enumerate(haps)],
                textposition="top center",
                name="HAPS (label: altitude)",
                hoverinfo="text",
            ),
            row=1,
            col=2,
        )
        rx_region = _city_to_region_enu(scenario, rx[j]) / 1000.0
        for is_los in (True, False):
            sel = np.flatnonzero(h_vis & (h_los == is_los))
            if not sel.size:
                continue
            xs, ys, zs = [], [], []
            for k in sel:
                xs += [rx_region[0], hk[k, 0], None]
                ys += [rx_region[1], hk[k, 1], None]
                zs += [rx_region[2], hk[k, 2], None]
            fig.add_trace(
                go.Scatter3d(
                    x=xs,
                    y=ys,
                    z=zs,
                    mode="lines",
                    line={"color": LOS_COLOR if is_los else NLOS_COLOR, "width": 3},
                    name=f"HAPS {'LOS' if is_los else 'NLOS'} from receiver {j} (true scale)",
                ),
                row=1,
                col=2,
            )
    settings = summary.get("settings", {})
    fig.update_layout(
        title={
            "text": (
                f"hapsplan 3D view: {haps.shape[0]} HAPS, mean 3D CRLB "
                f"{_fmt(np.mean(chosen), 2, ' m')} (satellites only "
                f"{_fmt(np.mean(sat_only), 2, ' m')}); epoch {settings.get('epoch_utc', '')}"
            ),
            "x": 0.01,
            "font": {"size": 14},
        },
        scene={
            "aspectmode": "data",
            "xaxis_title": "East [m]",
            "yaxis_title": "North [m]",
            "zaxis_title": "Up [m]",
        },
        scene2={
            "aspectmode": "manual",
            "aspectratio": {
                "x": 1.0,
                "y": 1.0,
                "z": height_km / (2 * half_width_km) * z_exaggeration,
            },
            "xaxis_title": "East of p_c [km]",
            "yaxis_title": "North of p_c [km]",
            "zaxis_title": "Up [km]",
        },
        legend={"x": 0.0, "y": -0.02, "yanchor": "top", "orientation": "h", "font": {"size": 11}},
        margin={"l": 0, "r": 0, "t": 70, "b": 10},
        height=780,
        font={"family": "Georgia, 'Times New Roman', serif"},
    )
    for ann in fig.layout.annotations:
        ann.font.size = 12
    return fig


def write_view3d(
    path: str | Path,
    scenario: Scenario,
    summary: Mapping[str, Any],
    *,
    roi_lla: ArrayLike | None = None,
) -> Path:
    """Write the interactive 3D view as one self-contained HTML file (plotly inline).

    Two scenes side by side, because the HAPS are about a hundred kilometres from buildings
    a few hundred metres tall:

    * the city frame [m]: extruded buildings around the receivers, receivers coloured by
      their 3D CRLB with the chosen HAPS, and the links of the worst satellite-only receiver
      to satellites and HAPS as direction rays of one fixed display length (LOS bluish green,
      NLOS vermillion; HAPS rays dashed);
    * the HAPS region frame [km] centred on ``p_c``: the boundary of the feasible region
      (elevation cone and the two altitude caps), the HAPS with their altitudes, the city
      model's extent, and the selected receiver's HAPS links, drawn to their true end points;
      the vertical axis is exaggerated (the factor is in the scene's title), because the
      region is about ten times wider than high.

    The plotly library is embedded (no CDN), so the page opens offline.

    Parameters
    ----------
    path : str or Path
        Output HTML file (written atomically).
    scenario : Scenario
        The scenario of the run.
    summary : mapping
        The run summary (``summary["best"]["haps"]`` gives the HAPS).
    roi_lla : (V, 2) float, optional
        Region of interest (lat, lon) [deg], used to frame the city scene.

    Returns
    -------
    Path
        The file written.
    """
    from hapsplan.runner import atomic_write_text

    fig = _view3d_figure(scenario, summary, roi_lla)
    text = fig.to_html(
        include_plotlyjs=True,
        full_html=True,
        include_mathjax=False,
        config={"displaylogo": False, "responsive": True},
    )
    path = Path(path)
    atomic_write_text(path, text)
    return path


# =========================================================================== report.html
#: Display size of the embedded figures [CSS px per figure inch].
_CSS_PX_PER_IN = 130

_CSS = """
body{font-family:Georgia,'Times New Roman',serif;max-width:62rem;margin:2rem auto;padding:0 1rem;
color:#1a1a1a;line-height:1.45}
h1{font-size:1.6rem;margin-bottom:.2rem}h2{font-size:1.2rem;margin-top:2rem;
border-bottom:1px solid #ccc;padding-bottom:.2rem}
.outcome{font-size:1.1rem;padding:.6rem .8rem;border-left:4px solid #0072B2;background:#f3f7fb}
.outcome.fail{border-left-color:#D55E00;background:#fbf4ef}
table{border-collapse:collapse;margin:.6rem 0;font-size:.9rem}
th,td{padding:.25rem .6rem;border-bottom:1px solid #e0e0e0;text-align:right}
th{background:#f4f4f4}td.l,th.l{text-align:left}tr.chosen td{font-weight:bold;background:#eef5fb}
figure{margin:1.4rem 0}figure img{max-width:100%;height:auto;display:block}
figcaption{font-size:.9rem;color:#444;margin-top:.3rem}
.small{font-size:.85rem;color:#555}code{font-size:.9em}
"""


def _text(value: Any) -> str:
    """Plain text for HTML: escaped, and with '//' encoded so no text reads as a URL.

    Provenance strings (e.g. a data source's web address) are shown as text, never as
    links; encoding the slashes keeps the page free of anything a browser or checker could
    take for an external resource while it still displays the address unchanged.
    """
    return html.escape(str(value)).replace("//", "&#47;&#47;")


def _table(
    header: Sequence[str],
    rows: Sequence[Sequence[Any]],
    *,
    left: int = 1,
    highlight: int | None = None,
) -> str:
    cls = lambda i: ' class="l"' if i < left else ""  # noqa: E731
    out = ["<table><thead><tr>"]
    out += [f"<th{cls(i)}>{_text(h)}</th>" for i, h in enumerate(header)]
    out.append("</tr></thead><tbody>")
    for r, row in enumerate(rows):
        out.append('<tr class="chosen">' if r == highlight else "<tr>")
        out += [f"<td{cls(i)}>{_text(v)}</td>" for i, v in enumerate(row)]
        out.append("</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _stats_row(label: Any, stats: Mapping[str, Any] | None, lowest: Any) -> list[str]:
    s = stats or {}
    unob = int(s.get("unobservable_receivers", 0) or 0)
    return [
        str(label),
        _fmt(lowest, 2),
        _fmt(s.get("rms_m"), 2),
        _fmt(s.get("std_m"), 2),
        _fmt(s.get("cv"), 3) if unob == 0 and s.get("cv") is not None else "n/a",
        _fmt(s.get("median_m"), 2),
        _fmt(s.get("p95_m"), 2),
        _fmt(s.get("worst_m"), 2),
        str(unob),
    ]


def _what_was_computed(summary: Mapping[str, Any]) -> str:
    """The paragraph that says what the numbers are, from what data, epoch and seeds."""
    s = summary.get("settings", {})
    cfg = s.get("config") or {}
    haps_cfg = cfg.get("haps") or {}
    receivers = s.get("receivers") or {}
    epochs = [e for e in (s.get("epochs_utc") or [s.get("epoch_utc")]) if e]
    when = (
        f"at {epochs[0]}"
        if len(epochs) == 1
        else f"at {len(epochs)} epochs from {epochs[0]} to {epochs[-1]}, combined by their "
        f"{s.get('time_aggregate', 'mean')}"
    )
    systems = ", ".join(s.get("constellation") or []) or "GNSS"
    region = ""
    if haps_cfg:
        region = (
            f" (elevation at least {_fmt(haps_cfg.get('min_elevation_deg'), 0)}° from the "
            f"region centre, altitude {_num(haps_cfg.get('alt_min_m')) / 1000:g}–"
            f"{_num(haps_cfg.get('alt_max_m')) / 1000:g} km, "
            f"{haps_cfg.get('count_min')}–{haps_cfg.get('count_max')} HAPS)"
        )
    return _text(
        f"For each of {receivers.get('count', 'the')} street receivers "
        f"({receivers.get('source', 'n/a')}) in the city model {s.get('city', 'n/a')}, the 3D "
        "Cramér–Rao lower bound sqrt(tr [I^-1]_{1:3,1:3}) of a pseudorange fix (position and "
        f"clock bias) was computed from the {systems} satellites {when} (orbits: "
        f"{s.get('orbits', 'n/a')}) and the HAPS above the "
        f"{_fmt(s.get('elevation_mask_deg'), 0)}° elevation mask. Each link is line of sight "
        "(LOS) or not (NLOS) by ray casting through the city model and contributes the Fisher "
        "information of its LOS Gaussian or NLOS Gaussian-mixture pseudorange error model. "
        "The objective is the average over receivers. The modified ASDNSGA-II (preset "
        f"{s.get('preset', 'n/a')}, population {s.get('population', 'n/a')}, "
        f"{s.get('generations', 'n/a')} generations, seed {s.get('seed', 'n/a')}, "
        f"{summary.get('evaluations', 'n/a')} objective evaluations) searched the number and "
        f"the positions of the HAPS in the feasible region{region}. The result is the best "
        "configuration this search found, not a proven optimum; the CRLB bounds the error "
        "standard deviation of an efficient estimator under these models, it is not a "
        "measured accuracy."
    )


def _settings_rows(summary: Mapping[str, Any]) -> list[list[Any]]:
    """Rows of the settings table."""
    s = summary.get("settings", {})
    cfg = s.get("config") or {}
    haps_cfg = cfg.get("haps") or {}
    receivers = s.get("receivers") or {}
    epochs = [e for e in (s.get("epochs_utc") or [s.get("epoch_utc")]) if e]
    centre = s.get("region_center_lla") or []
    rows = [
        ["City model", s.get("city", "n/a")],
        [
            "Epoch(s) (UTC)",
            ", ".join(str(e) for e in epochs)
            + (f" (combined by {s.get('time_aggregate')})" if len(epochs) > 1 else ""),
        ],
        ["Constellation(s)", ", ".join(s.get("constellation") or []) or "n/a"],
        ["Orbits", s.get("orbits", "n/a")],
        ["Elevation mask", _fmt(s.get("elevation_mask_deg"), 1, "°")],
        ["Receivers", f"{receivers.get('count', 'n/a')} ({receivers.get('source', 'n/a')})"],
        ["Receiver seed", receivers.get("seed", "n/a")],
        ["Optimiser seed", s.get("seed", "n/a")],
        ["Preset", s.get("preset", "n/a")],
        ["Population N_pop", s.get("population", "n/a")],
        ["Generations N_g", s.get("generations", "n/a")],
        ["Threshold τ", _fmt(summary.get("threshold_m"), 2, " m")],
    ]
    if haps_cfg:
        rows += [
            ["HAPS count range", f"{haps_cfg.get('count_min')}–{haps_cfg.get('count_max')}"],
            [
                "HAPS altitude band",
                f"{_num(haps_cfg.get('alt_min_m')) / 1000:g}–"
                f"{_num(haps_cfg.get('alt_max_m')) / 1000:g} km",
            ],
            ["HAPS elevation from p_c", f"≥ {_fmt(haps_cfg.get('min_elevation_deg'), 1, '°')}"],
        ]
    if len(centre) == 3:
        rows.append(
            [
                "Region centre p_c (lat, lon, h)",
                f"{centre[0]:.6f}°, {centre[1]:.6f}°, {centre[2]:.1f} m",
            ]
        )
    rows += [
        [
            "Command-line overrides",
            ", ".join(f"{k}={v}" for k, v in (s.get("overrides") or {}).items()) or "none",
        ],
        ["Package version", s.get("package_version", summary.get("hapsplan_version", "n/a"))],
    ]
    return rows


def _png_width_px(png: bytes) -> int:
    """Pixel width from a PNG header (0 when the bytes are not a PNG)."""
    if len(png) < 24 or png[:8] != b"\x89PNG\r\n\x1a\n":
        return 0
    return int.from_bytes(png[16:20], "big")


def write_report_html(
    path: str | Path,
    summary: Mapping[str, Any],
    figures: Mapping[str, bytes],
    *,
    captions: Mapping[str, str] | None = None,
    view3d_name: str | None = "view3d.html",
) -> Path:
    """Write ``report.html``: one self-contained page (figures inlined, CSS inline).

    Parameters
    ----------
    path : str or Path
        Output file (written atomically).
    summary : mapping
        The run summary (``summary.json``).
    figures : mapping of str to bytes
        Figure stem -> PNG bytes (``PNG_DPI``), embedded as ``data:`` URIs in this order.
    captions : mapping of str to str, optional
        Figure stem -> caption (default: the titles in :data:`FIGURES`).
    view3d_name : str or None
        Relative link to the 3D view, or ``None`` for no link.

    Returns
    -------
    Path
        The file written.
    """
    from hapsplan import __version__
    from hapsplan.runner import atomic_write_text

    best = summary.get("best", {})
    threshold = _num(summary.get("threshold_m"))
    sat_stats = summary.get("satellite_only", {})
    by_count = summary.get("by_count", {})
    lowest = summary.get("lowest_mean_crlb_m_by_count", {})
    feasible = bool(best.get("feasible"))
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>hapsplan report: {_text(summary.get('outcome', ''))}</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>HAPS deployment for GNSS positioning</h1>",
        f'<p class="small">hapsplan {_text(summary.get("hapsplan_version", __version__))}'
        + (
            f", run folder <code>{_text(summary['run_dir'])}</code>"
            if summary.get("run_dir")
            else ""
        )
        + "</p>",
        f'<p class="outcome{"" if feasible else " fail"}">{_text(summary.get("outcome", ""))}.</p>',
        "<h2>Headline numbers</h2>",
        _table(
            ["Quantity", "Value"],
            [
                [
                    "Average 3D CRLB, satellites only",
                    _fmt(summary.get("satellite_only_mean_crlb_m"), 2, " m"),
                ],
                ["Chosen number of HAPS", str(best.get("count", "n/a"))],
                ["Average 3D CRLB with the chosen HAPS", _fmt(best.get("mean_crlb_m"), 2, " m")],
                ["Threshold τ", _fmt(threshold, 2, " m")],
                ["Meets the threshold", "yes" if feasible else "no"],
                [
                    "Share of satellite links in line of sight",
                    _fmt(100 * _num(summary.get("los_share_satellites")), 1, " %"),
                ],
                [
                    "Receivers with unbounded CRLB (satellites only / chosen)",
                    f"{int(sat_stats.get('unobservable_receivers', 0) or 0)} / "
                    f"{int((best.get('receivers') or {}).get('unobservable_receivers', 0) or 0)}",
                ],
                ["Objective evaluations", str(summary.get("evaluations", "n/a"))],
            ],
        ),
        "<h2>What was computed</h2>",
        f"<p>{_what_was_computed(summary)}</p>",
        "<h2>Settings</h2>",
        _table(["Setting", "Value"], _settings_rows(summary)),
        "<h2>Per-count results</h2>",
        '<p class="small">Lowest average 3D CRLB per HAPS count (the optimiser\'s objective) '
        "and the distribution over receivers of the best configuration of that count in the "
        "final population; count 0 is satellites only. All values in metres except the "
        "coefficient of variation (CV = std / mean). Unbounded: receivers with fewer than "
        "four links or singular geometry.</p>",
    ]
    rows = [_stats_row("0 (satellites only)", sat_stats, summary.get("satellite_only_mean_crlb_m"))]
    counts = sorted({int(k) for k in by_count} | {int(k) for k in lowest})
    for c in counts:
        stats = by_count.get(str(c), by_count.get(c))
        low = lowest.get(str(c), lowest.get(c, (stats or {}).get("mean_m")))
        rows.append(_stats_row(c, stats, low))
    chosen_row = next((i + 1 for i, c in enumerate(counts) if c == best.get("count")), None)
    parts.append(
        _table(
            ["HAPS", "Lowest mean", "RMS", "Std", "CV", "Median", "p95", "Worst", "Unbounded"],
            rows,
            highlight=chosen_row,
        )
    )
    haps = best.get("haps") or []
    if haps:
        parts.append("<h2>Chosen HAPS</h2>")
        parts.append(
            _table(
                ["HAPS", "Latitude [deg]", "Longitude [deg]", "Altitude [km]"],
                [
                    [
                        f"H{k + 1}",
                        f"{h['lat_deg']:.5f}",
                        f"{h['lon_deg']:.5f}",
                        f"{h['alt_m'] / 1000:.3f}",
                    ]
                    for k, h in enumerate(haps)
                ],
            )
        )
    parts.append("<h2>Figures</h2>")
    if view3d_name:
        parts.append(
            f'<p>Interactive 3D view (opens offline): <a href="{_text(view3d_name)}">'
            f"{_text(view3d_name)}</a>. Each figure is also in the run folder as PNG and "
            "PDF.</p>"
        )
    for n, (stem, png) in enumerate(figures.items(), start=1):
        data = base64.b64encode(png).decode("ascii")
        caption = (captions or {}).get(stem) or FIGURES.get(stem, stem)
        # show figures at a print-like size: 1 in of figure = _CSS_PX_PER_IN CSS pixels
        width = round(_png_width_px(png) / PNG_DPI * _CSS_PX_PER_IN)
        size = f' width="{width}"' if width else ""
        parts.append(
            f'<figure><img src="data:image/png;base64,{data}"{size} '
            f'alt="{_text(FIGURES.get(stem, stem))}">'
            f"<figcaption>Figure {n}. {_text(caption)} (<code>{_text(stem)}.png</code>, "
            f"<code>{_text(stem)}.pdf</code>)</figcaption></figure>"
        )
    parts.append("</body></html>\n")
    path = Path(path)
    atomic_write_text(path, "\n".join(parts))
    return path


# =========================================================================== run outputs
def _final_lowest_by_count(summary: Mapping[str, Any], history: History | None) -> dict:
    """Lowest average CRLB per count in the final generation (summary, else history)."""
    lowest = summary.get("lowest_mean_crlb_m_by_count")
    if lowest:
        return {int(k): v for k, v in lowest.items()}
    if history is not None:
        return {n: float(v[-1]) for n, v in history.lowest_by_count.items() if np.isfinite(v[-1])}
    return {int(k): v.get("mean_m") for k, v in summary.get("by_count", {}).items()}


def _roi_of(config: RunConfig | None) -> Any:
    """The ROI a configuration's scenario was built with (as in ``build_scenario``)."""
    from hapsplan.receivers import WALL_STREET_ROI_LLA

    if config is not None and config.city.roi_lla is not None:
        return np.asarray(config.city.roi_lla, dtype=float)
    return np.asarray(WALL_STREET_ROI_LLA, dtype=float)


def build_figures(
    scenario: Scenario,
    summary: Mapping[str, Any],
    history: History | None,
    *,
    roi_lla: ArrayLike | None = None,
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

    Returns
    -------
    dict of str to Figure
    """
    best = summary.get("best", {})
    haps = _haps_array(best.get("haps"))
    threshold = _num(summary.get("threshold_m"))
    sat_only = scenario.satellite_only_crlb_m
    chosen = scenario.crlb_m(haps) if haps.shape[0] else sat_only
    label = f"With {haps.shape[0]} HAPS"
    figs: dict[str, Figure] = {"fig_receivers_map": fig_receivers_map(scenario, roi_lla=roi_lla)}
    if history is not None:
        figs["fig_count_over_generations"] = fig_count_over_generations(history)
        figs["fig_crlb_by_count_over_generations"] = fig_crlb_by_count_over_generations(
            history, threshold
        )
    figs["fig_crlb_by_count_final"] = fig_crlb_by_count_final(
        _final_lowest_by_count(summary, history),
        summary.get("satellite_only_mean_crlb_m"),
        threshold,
        chosen_count=best.get("count"),
    )
    figs["fig_crlb_maps"] = fig_crlb_maps(
        scenario, sat_only, chosen, chosen_label=label, roi_lla=roi_lla
    )
    figs["fig_skyplot"] = fig_skyplot(scenario, haps)
    figs["fig_haps_plan"] = fig_haps_plan(scenario, haps)
    if summary.get("by_epoch"):
        figs["fig_crlb_over_time"] = fig_crlb_over_time(
            summary["by_epoch"], threshold, chosen_label=label
        )
    return figs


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
    tau = _fmt(summary.get("threshold_m"), 2 if _num(summary.get("threshold_m")) % 1 else 0, " m")
    sat_mean = _fmt(summary.get("satellite_only_mean_crlb_m"), 2, " m")
    sat = scenario.satellite_only_crlb_m
    j = _worst_receiver(sat)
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
        f"{_fmt(best.get('mean_crlb_m'), 2, ' m')}), on one colour scale",
        "fig_skyplot": f"Sky of receiver {j}, the worst receiver with satellites only "
        f"({_fmt(sat[j], 2, ' m')}), at {epoch}; grey: sky blocked by buildings (ray casting "
        f"on a {360 / SKY_GRID[0]:g}° × {90 / SKY_GRID[1]:g}° grid); circles: satellites, "
        "triangles: the chosen HAPS; filled: line of "
        "sight, hollow: not in line of sight",
        "fig_haps_plan": f"The chosen {k} HAPS in km east/north of p_c, labelled with their "
        f"altitudes; shaded: where a HAPS sees p_c at ≥ {region.min_elevation_deg:g}° "
        f"elevation, at {region.alt_min_m / 1000:g} km (dark) and up to "
        f"{region.alt_max_m / 1000:g} km (light)",
        "fig_crlb_over_time": f"Average 3D CRLB at each epoch, satellites only and with the "
        f"chosen {k} HAPS; dashed: τ = {tau}",
    }


def write_all(
    run_dir: str | Path,
    *,
    scenario: Scenario,
    summary: Mapping[str, Any],
    config: RunConfig | None = None,
) -> list[Path]:
    """Write every figure (PNG 200 dpi and PDF), ``report.html`` and ``view3d.html``.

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
        The run configuration (ROI and output switches); default: all outputs, the Wall
        Street ROI.

    Returns
    -------
    list of Path
        The files written.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    want_figures = config is None or config.output.figures
    want_report = config is None or config.output.report
    history_path = run_dir / "history.csv"
    history = read_history(history_path) if history_path.exists() else None
    roi = _roi_of(config)
    written: list[Path] = []
    pngs: dict[str, bytes] = {}
    for stem, fig in build_figures(scenario, summary, history, roi_lla=roi).items():
        if want_figures:
            png_path, pdf_path, png = save_figure(fig, run_dir / stem)
            written += [png_path, pdf_path]
        else:
            png = _render(fig, "png")
        pngs[stem] = png
    if want_report:
        written.append(write_view3d(run_dir / "view3d.html", scenario, summary, roi_lla=roi))
        written.append(
            write_report_html(
                run_dir / "report.html",
                summary,
                pngs,
                captions=figure_captions(scenario, summary),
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

    run_dir = Path(run_dir)
    missing = [n for n in ("summary.json", "config.toml") if not (run_dir / n).is_file()]
    if missing:
        raise ValueError(
            f"{run_dir} is not a finished hapsplan run: it has no {' and no '.join(missing)} "
            "(run 'hapsplan run --out DIR' first)"
        )
    summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    config = load_config(run_dir / "config.toml")
    scenario = Scenario.from_config(config)
    return write_all(run_dir, scenario=scenario, summary=summary, config=config)
