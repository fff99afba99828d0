"""The sky of one receiver: satellites and HAPS, LOS or NLOS, over the building skyline."""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan import geodesy
from hapsplan.report.maps import haps_lla_array
from hapsplan.report.style import (
    BELOW_MASK_COLOR,
    COLUMN_WIDTH_IN,
    LOS_COLOR,
    NLOS_COLOR,
    figure_style,
    new_figure,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from hapsplan.city import City
    from hapsplan.scenario import Scenario

__all__ = ["SKY_GRID", "sky_mask", "fig_skyplot"]

#: Ray grid of the skyplot's building mask: azimuths over 360 deg, elevations over 90 deg.
SKY_GRID = (360, 90)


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


def sat_label(sats: Any, m: int) -> str:
    """Label of satellite ``m`` of a SatelliteSet: its RINEX id, else one from its name."""
    ids = getattr(sats, "ids", ())
    if ids and ids[m]:
        return str(ids[m])
    return _short_name(sats.names[m], sats.systems[m])


def worst_receiver(crlb_m: NDArray[np.float64]) -> int:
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


def haps_look(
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

    haps = haps_lla_array(haps_lla)
    j = worst_receiver(scenario.satellite_only_crlb_m) if receiver is None else int(receiver)
    links = scenario.satellite_links[epoch_index]
    sats = scenario.satellites[epoch_index]
    az_edges, el_edges, blocked, skyline = sky_mask(
        scenario.city, scenario.receivers_enu_m[j], n_azimuth=n_azimuth, n_elevation=n_elevation
    )
    with figure_style():
        fig = new_figure(width_in, 1.18 * width_in)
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
                sat_label(sats, m),
                (np.radians(az[m]), 90.0 - el[m]),
                xytext=(4, 3),
                textcoords="offset points",
                fontsize=6,
                path_effects=halo,
                zorder=6,
            )
        h_angles, h_vis, h_los = haps_look(scenario, haps, j)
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
