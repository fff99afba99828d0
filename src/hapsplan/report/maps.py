"""Map figures in the city frame and the HAPS plan view.

================================  ===========================================================
``fig_receivers_map``             paper Fig. 2: receivers, footprints by height, ROI, ``p_c``
``fig_crlb_maps``                 per-receiver CRLB, satellites only vs the chosen HAPS
``fig_haps_plan``                 plan view of the chosen HAPS and the feasible region
================================  ===========================================================

Also the helpers the 3D view shares: the ROI polygon, the view box around the receivers and
the change from the city frame to the HAPS-region frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan import geodesy
from hapsplan._format import number_text
from hapsplan.receivers import roi_polygon_enu
from hapsplan.report.style import (
    COLUMN_WIDTH_IN,
    CRLB_CMAP,
    HAPS_COLOR,
    OKABE_ITO,
    PAGE_WIDTH_IN,
    RECEIVER_COLOR,
    ROI_COLOR,
    figure_style,
    new_figure,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from hapsplan.city import City
    from hapsplan.scenario import Scenario

__all__ = ["fig_receivers_map", "fig_crlb_maps", "fig_haps_plan"]


def roi_polygon_city(roi_lla: ArrayLike | None, origin_lla: ArrayLike):
    """The region of interest as a shapely polygon in the city frame, or ``None``."""
    if roi_lla is None:
        return None
    return roi_polygon_enu(np.asarray(roi_lla, dtype=float), origin_lla)


def _center_city_enu(scenario: Scenario) -> NDArray[np.float64]:
    """Region centre ``p_c`` in the city frame [m]."""
    return geodesy.lla_to_enu(scenario.region.center_lla, scenario.city.origin_lla)


def haps_lla_array(haps: Any) -> NDArray[np.float64]:
    """HAPS as a (K, 3) lat [deg], lon [deg], alt [m] array from summary dicts or an array."""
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


def view_box(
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
    """Draw the footprints that meet the view; return the collection (or ``None``).

    One collection of their paths (no patch artist per footprint: a map draws hundreds).
    """
    import shapely
    from matplotlib.collections import PathCollection

    x0, x1, y0, y1 = view
    window = shapely.box(x0, y0, x1, y1)
    polygons = np.empty(len(city.footprints_enu_m), dtype=object)
    polygons[:] = list(city.footprints_enu_m)
    in_view = shapely.intersects(polygons, window)
    paths, heights = [], []
    for poly, h, seen in zip(polygons, city.heights_m, in_view, strict=True):
        path = _polygon_path(poly) if seen else None
        if path is not None:
            paths.append(path)
            heights.append(h)
    if not paths:
        return None
    if by_height:
        coll = PathCollection(paths, cmap=cmap, norm=norm, edgecolor="#404040", linewidth=0.2)
        coll.set_array(np.asarray(heights))
    else:
        coll = PathCollection(paths, facecolor="#d9d9d9", edgecolor="#9a9a9a", linewidth=0.25)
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

    with figure_style():
        city = scenario.city
        rx = scenario.receivers_enu_m
        roi = roi_polygon_city(roi_lla, city.origin_lla)
        pc = _center_city_enu(scenario)
        view = view_box(np.vstack([rx, pc[None]]), roi, city)
        fig = new_figure(width_in, _map_height_in(width_in - 1.2, view, 0.75))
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
    with figure_style():
        city = scenario.city
        rx = scenario.receivers_enu_m
        roi = roi_polygon_city(roi_lla, city.origin_lla)
        view = view_box(rx, roi, city)
        finite = np.concatenate([a[np.isfinite(a)], b[np.isfinite(b)]])
        vmin = float(finite.min()) if finite.size else 1.0
        vmax = float(finite.max()) if finite.size else 2.0
        vmax = max(vmax, vmin * (1 + 1e-6))
        # a log scale when the values span more than a decade keeps both panels readable
        norm = LogNorm(vmin, vmax) if vmax / max(vmin, 1e-9) > 10 else Normalize(vmin, vmax)
        panel_w = width_in * 0.44
        fig = new_figure(width_in, _map_height_in(panel_w, view, 0.7))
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
            ax.set_title(f"{title}: mean {number_text(mean, 1, ' m')}", pad=3)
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
    from matplotlib.patches import Patch, Polygon

    region = scenario.region
    haps = haps_lla_array(haps_lla)
    az = np.linspace(0.0, 360.0, 721)
    lo = region.edge_point_enu_m(az, np.full_like(az, region.alt_min_m)) / 1000.0
    hi = region.edge_point_enu_m(az, np.full_like(az, region.alt_max_m)) / 1000.0
    r_lo = float(np.hypot(lo[:, 0], lo[:, 1]).mean())
    r_hi = float(np.hypot(hi[:, 0], hi[:, 1]).mean())
    with figure_style():
        fig = new_figure(width_in, 1.12 * width_in)
        ax = fig.add_subplot()
        band = np.concatenate([hi[:, :2], lo[::-1, :2]])
        # added as artists, not by ax.fill: the limits are set below, and fill's update of
        # the data limits walks their edges one at a time in Python
        for ring, colour in ((band, "#deebf7"), (lo[:, :2], "#9ecae1")):
            ax.add_artist(Polygon(ring, closed=True, facecolor=colour, edgecolor="none", zorder=0))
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
        corners = city_to_region_enu(scenario, corners_city) / 1000.0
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


def city_to_region_enu(scenario: Scenario, enu_city_m: ArrayLike) -> NDArray[np.float64]:
    """City-frame positions to the HAPS-region frame [m] (through ECEF)."""
    ecef = geodesy.enu_to_ecef(np.asarray(enu_city_m, dtype=float), scenario.city.origin_lla)
    return geodesy.ecef_to_enu(ecef, scenario.region.center_lla)
