"""The interactive 3D view of a run (``view3d.html``), drawn with plotly.js.

The figure is built as the plain dictionary plotly.js draws (traces and layout, numeric
arrays as base64 typed arrays) and written into one page with the plotly.js bundle that
the plotly package ships, inline: the same page as plotly's ``Figure.to_html``, without
importing plotly or validating the figure through its objects, which cost about 0.1 s of
every run. ``tests/report/test_view3d.py`` checks the figure against plotly's validators.
"""

from __future__ import annotations

import base64
import html
import json
import pkgutil
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan import geodesy
from hapsplan._format import number_text
from hapsplan.report.maps import city_to_region_enu, haps_lla_array, roi_polygon_city, view_box
from hapsplan.report.sky import haps_look, sat_label, worst_receiver
from hapsplan.report.style import HAPS_COLOR, LOS_COLOR, NLOS_COLOR
from hapsplan.rundir import atomic_write_bytes

if TYPE_CHECKING:
    from hapsplan.scenario import Scenario

__all__ = ["write_view3d"]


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


#: The receivers' colour scale: viridis at the ten stops of plotly's named ``"Viridis"``
#: (``plotly.colors.get_colorscale("Viridis")``, checked by the tests), which plotly.js's
#: own ``"Viridis"`` would draw with other stops.
VIRIDIS = [
    [k / 9, c]
    for k, c in enumerate(
        (
            "#440154",
            "#482878",
            "#3e4989",
            "#31688e",
            "#26828e",
            "#1f9e89",
            "#35b779",
            "#6ece58",
            "#b5de2b",
            "#fde725",
        )
    )
]

#: Display height/width ratio of the HAPS-region scene of the 3D view (vertically
#: exaggerated, and labelled so).
_VIEW3D_REGION_Z_ASPECT = 0.3
#: Horizontal size of the HAPS-region scene's box relative to plotly's default.
_VIEW3D_REGION_BOX = 0.8


def _typed(values: ArrayLike) -> dict[str, str]:
    """A numeric array as a plotly.js typed array: its little-endian bytes in base64, with
    its shape when it has more than one axis (the form plotly 6 writes, read by
    plotly.js 2.28 and later)."""
    a = np.asarray(values)
    dtype = "<f8" if a.dtype.kind == "f" else "<i4"
    out = {
        "dtype": dtype[1:],
        "bdata": base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode(),
    }
    if a.ndim > 1:
        out["shape"] = ", ".join(str(n) for n in a.shape)
    return out


def _xyz(points: NDArray[np.float64]) -> dict[str, dict[str, str]]:
    """``x``, ``y`` and ``z`` of a trace from points ``(..., 3)``."""
    return {axis: _typed(points[..., k]) for k, axis in enumerate("xyz")}


def _subplot_domains(widths: tuple[float, ...], spacing: float) -> list[list[float]]:
    """Horizontal domains of subplots side by side, as plotly's ``make_subplots`` lays out
    ``column_widths`` with ``horizontal_spacing``."""
    usable = 1.0 - spacing * (len(widths) - 1)
    total = sum(widths)
    out, x = [], 0.0
    for w in widths:
        out.append([x, x + usable * w / total])
        x = out[-1][1] + spacing
    return out


def _view3d_figure(
    scenario: Scenario, summary: Mapping[str, Any], roi_lla: Any = None
) -> dict[str, Any]:
    """The plotly figure of :func:`write_view3d`, as the figure dictionary plotly.js draws
    (``data``, ``layout``; plotly's default template included)."""
    city = scenario.city
    rx = scenario.receivers_enu_m
    haps = haps_lla_array(summary.get("best", {}).get("haps"))
    sat_only = scenario.satellite_only_crlb_m
    chosen = scenario.crlb_m(haps) if haps.shape[0] else sat_only
    j = worst_receiver(sat_only)
    roi = roi_polygon_city(roi_lla, city.origin_lla)
    view = view_box(rx, roi, city, pad_fraction=0.25)
    span = max(view[1] - view[0], view[3] - view[2])
    ray_len = 0.45 * span

    # the feasible region is ~10x wider than high: exaggerate its vertical axis (labelled)
    # so that the cone and the altitude band can be seen at all
    region = scenario.region
    half_width_km = float(region.box_enu_m[1, 0]) / 1000.0
    height_km = float(region.box_enu_m[1, 2]) / 1000.0
    z_exaggeration = max(1.0, _VIEW3D_REGION_Z_ASPECT / (height_km / (2.0 * half_width_km)))
    domains = _subplot_domains((0.58, 0.42), 0.07)
    cbar_x = domains[0][1] + 0.005
    city_traces: list[dict[str, Any]] = []
    region_traces: list[dict[str, Any]] = []
    v, f = _crop_mesh(np.asarray(city.vertices_enu_m), np.asarray(city.faces), view)
    if f.size:
        city_traces.append(
            {
                "type": "mesh3d",
                **_xyz(v),
                "i": _typed(f[:, 0]),
                "j": _typed(f[:, 1]),
                "k": _typed(f[:, 2]),
                "color": "#c8c8c8",
                "opacity": 1.0,
                "flatshading": True,
                "name": "Buildings",
                "hoverinfo": "skip",
                "showlegend": True,
                "lighting": {"ambient": 0.55, "diffuse": 0.7, "specular": 0.05},
            }
        )
    ok = np.isfinite(chosen)
    finite_vals = chosen[ok]
    hover = [
        f"receiver {i}<br>3D CRLB {number_text(chosen[i], 2, ' m')} "
        f"(satellites only {number_text(sat_only[i], 2, ' m')})"
        for i in range(len(rx))
    ]
    city_traces.append(
        {
            "type": "scatter3d",
            **_xyz(rx[ok]),
            "mode": "markers",
            "marker": {
                "size": 4,
                "color": _typed(finite_vals),
                "colorscale": VIRIDIS,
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
            "text": [hover[i] for i in np.flatnonzero(ok)],
            "hoverinfo": "text",
            "name": f"Receivers (colour: 3D CRLB with {haps.shape[0]} HAPS)",
        }
    )
    if (~ok).any():
        city_traces.append(
            {
                "type": "scatter3d",
                **_xyz(rx[~ok]),
                "mode": "markers",
                "marker": {"size": 4, "color": "black", "symbol": "x"},
                "text": [hover[i] for i in np.flatnonzero(~ok)],
                "hoverinfo": "text",
                "name": "Unobservable receivers (CRLB unbounded)",
            }
        )
    city_traces.append(
        {
            "type": "scatter3d",
            **_xyz(rx[j : j + 1]),
            "mode": "markers",
            "marker": {"size": 7, "color": "white", "line": {"color": "black", "width": 3}},
            "name": f"Receiver {j} (worst with satellites only)",
            "hoverinfo": "name",
        }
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
        rays.setdefault(key, []).append((rx[j], rx[j] + ray_len * u, sat_label(sats, m)))
    h_angles, h_vis, h_los = haps_look(scenario, haps, j)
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
            xs += [float(a[0]), float(b[0]), None]
            ys += [float(a[1]), float(b[1]), None]
            zs += [float(a[2]), float(b[2]), None]
            texts += [name, name, None]
        city_traces.append(
            {
                "type": "scatter3d",
                "x": xs,
                "y": ys,
                "z": zs,
                "mode": "lines",
                "line": {
                    "color": LOS_COLOR if is_los else NLOS_COLOR,
                    "width": 5 if kind == "HAPS" else 3,
                    "dash": "solid" if kind == "Satellite" else "dash",
                },
                "text": texts,
                "hoverinfo": "text",
                "name": f"{kind} {'LOS' if is_los else 'NLOS'} from receiver {j} ({len(segs)})",
            }
        )
    # region scene: feasible shell, HAPS, city box, true-scale links
    for surf in _cone_shell_surfaces(scenario):
        region_traces.append(
            {
                "type": "surface",
                **_xyz(surf["xyz"]),
                "opacity": 0.25,
                "showscale": False,
                "colorscale": [[0, "#3182bd"], [1, "#3182bd"]],
                "name": f"Feasible region: {surf['name']}",
                "hoverinfo": "name",
                "showlegend": True,
            }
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
    box = city_to_region_enu(scenario, box_city) / 1000.0
    region_traces.append(
        {
            "type": "scatter3d",
            **_xyz(box),
            "mode": "lines",
            "line": {"color": "black", "width": 4},
            "name": "City model extent",
        }
    )
    if haps.shape[0]:
        hk = haps_region / 1000.0
        region_traces.append(
            {
                "type": "scatter3d",
                **_xyz(hk),
                "mode": "markers+text",
                "marker": {
                    "size": 6,
                    "color": HAPS_COLOR,
                    "symbol": "diamond",
                    "line": {"color": "black", "width": 1},
                },
                "text": [f"H{k + 1} {lla[2] / 1000:.1f} km" for k, lla in enumerate(haps)],
                "textposition": "top center",
                "name": "HAPS (label: altitude)",
                "hoverinfo": "text",
            }
        )
        rx_region = city_to_region_enu(scenario, rx[j]) / 1000.0
        for is_los in (True, False):
            sel = np.flatnonzero(h_vis & (h_los == is_los))
            if not sel.size:
                continue
            xs, ys, zs = [], [], []
            for k in sel:
                xs += [float(rx_region[0]), float(hk[k, 0]), None]
                ys += [float(rx_region[1]), float(hk[k, 1]), None]
                zs += [float(rx_region[2]), float(hk[k, 2]), None]
            region_traces.append(
                {
                    "type": "scatter3d",
                    "x": xs,
                    "y": ys,
                    "z": zs,
                    "mode": "lines",
                    "line": {"color": LOS_COLOR if is_los else NLOS_COLOR, "width": 3},
                    "name": f"HAPS {'LOS' if is_los else 'NLOS'} from receiver {j} (true scale)",
                }
            )
    titles = (
        "City frame [m], true scale; link rays show directions (fixed length "
        f"{ray_len:.0f} m), not distances",
        f"HAPS region frame [km] about p_c; vertical exaggeration ×{z_exaggeration:.1f}",
    )
    settings = summary.get("settings", {})
    layout = {
        "template": _plotly_template(),
        "title": {
            "text": (
                f"hapsplan 3D view: {haps.shape[0]} HAPS, mean 3D CRLB "
                f"{number_text(np.mean(chosen), 2, ' m')} (satellites only "
                f"{number_text(np.mean(sat_only), 2, ' m')}); epoch {settings.get('epoch_utc', '')}"
            ),
            "x": 0.01,
            "font": {"size": 14},
        },
        "scene": {
            "domain": {"x": domains[0], "y": [0.0, 1.0]},
            "aspectmode": "data",
            # plotly's default eye (1.25, 1.25, 1.25) moved back a fifth, so that the vertical
            # axis's labels and title stay inside the scene's domain
            "camera": {"eye": {"x": 1.5, "y": 1.5, "z": 1.5}},
            "xaxis": {"title": {"text": "East [m]"}},
            "yaxis": {"title": {"text": "North [m]"}},
            "zaxis": {"title": {"text": "Up [m]"}},
        },
        "scene2": {
            "domain": {"x": domains[1], "y": [0.0, 1.0]},
            "aspectmode": "manual",
            # 0.8 of the scene's box: at full size the vertical axis's labels and title fall
            # outside the scene's domain, where WebGL clips them
            "aspectratio": {
                "x": _VIEW3D_REGION_BOX,
                "y": _VIEW3D_REGION_BOX,
                "z": _VIEW3D_REGION_BOX * height_km / (2 * half_width_km) * z_exaggeration,
            },
            "xaxis": {"title": {"text": "East of p_c [km]"}},
            "yaxis": {"title": {"text": "North of p_c [km]"}},
            "zaxis": {"title": {"text": "Up [km]"}},
        },
        # the subplot titles, placed as make_subplots places them
        "annotations": [
            {
                "text": text,
                "font": {"size": 12},
                "showarrow": False,
                "x": (lo + hi) / 2.0,
                "xanchor": "center",
                "xref": "paper",
                "y": 1.0,
                "yanchor": "bottom",
                "yref": "paper",
            }
            for text, (lo, hi) in zip(titles, domains, strict=True)
        ],
        "legend": {
            "x": 0.0,
            "y": -0.02,
            "yanchor": "top",
            "orientation": "h",
            "font": {"size": 11},
        },
        "margin": {"l": 0, "r": 0, "t": 70, "b": 10},
        "height": 780,
        "font": {"family": "Georgia, 'Times New Roman', serif"},
    }
    data = [{**t, "scene": "scene"} for t in city_traces]
    data += [{**t, "scene": "scene2"} for t in region_traces]
    return {"data": data, "layout": layout}


def _plotly_template() -> dict[str, Any]:
    """Plotly's default template (``"plotly"``), as plotly's own figures embed it: read
    from its package data, as plotly reads it, without building its validated objects."""
    return json.loads(pkgutil.get_data("plotly", "package_data/templates/plotly.json"))


def _plotly_js() -> bytes:
    """The plotly.js bundle shipped with plotly (what ``plotly.offline.get_plotlyjs``
    reads)."""
    return pkgutil.get_data("plotly", "package_data/plotly.min.js")


def _script_json(value: Any) -> str:
    """JSON safe inside an HTML ``<script>``: ASCII, and ``<``, ``>``, ``&`` and ``/``
    escaped (no ``</script>`` or comment can end the script early)."""
    text = json.dumps(value, ensure_ascii=True, separators=(",", ":"), allow_nan=False)
    for char, escape in (("<", "\\u003c"), (">", "\\u003e"), ("&", "\\u0026"), ("/", "\\u002f")):
        text = text.replace(char, escape)
    return text


#: The page around the figure: the library inline, one div, the figure drawn into it.
_PAGE = (
    '<!doctype html>\n<html>\n<head>\n<meta charset="utf-8" />\n'
    "<title>{title}</title>\n"
    "<style>html, body {{height: 100%;}}</style>\n</head>\n<body>\n"
    '<div style="height:{height}px; width:100%;">\n<script>'
)
_PAGE_END = (
    "</script>\n"
    '<div id="view3d" class="plotly-graph-div" style="height:100%; width:100%;"></div>\n'
    '<script>Plotly.newPlot("view3d", {data}, {layout}, {config});</script>\n'
    "</div>\n</body>\n</html>\n"
)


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
    fig = _view3d_figure(scenario, summary, roi_lla)
    layout = fig["layout"]
    head = _PAGE.format(title=html.escape(layout["title"]["text"]), height=layout["height"])
    tail = _PAGE_END.format(
        data=_script_json(fig["data"]),
        layout=_script_json(layout),
        config=_script_json({"displaylogo": False, "responsive": True}),
    )
    path = Path(path)
    body = head.encode() + _plotly_js() + tail.encode()
    atomic_write_bytes(path, body, durable=False)  # rebuilt by hapsplan report
    return path
