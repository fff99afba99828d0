"""``report.html``: one self-contained page with the numbers, the settings and the figures."""

from __future__ import annotations

import base64
import html
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hapsplan import __version__
from hapsplan._format import number_text
from hapsplan.report.style import PNG_DPI
from hapsplan.rundir import FIGURES, SIMULATE_FIGURES, atomic_write_text, summary_float

__all__ = ["write_report_html"]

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
        number_text(lowest, 2),
        number_text(s.get("rms_m"), 2),
        number_text(s.get("std_m"), 2),
        number_text(s.get("cv"), 3) if unob == 0 and s.get("cv") is not None else "n/a",
        number_text(s.get("median_m"), 2),
        number_text(s.get("p95_m"), 2),
        number_text(s.get("worst_m"), 2),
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
            f" (elevation at least {number_text(haps_cfg.get('min_elevation_deg'), 0)}° from the "
            f"region centre, altitude {summary_float(haps_cfg.get('alt_min_m')) / 1000:g}–"
            f"{summary_float(haps_cfg.get('alt_max_m')) / 1000:g} km, "
            f"{haps_cfg.get('count_min')}–{haps_cfg.get('count_max')} HAPS)"
        )
    return _text(
        f"For each of {receivers.get('count', 'the')} street receivers "
        f"({receivers.get('source', 'n/a')}) in the city model {s.get('city', 'n/a')}, the 3D "
        "Cramér–Rao lower bound sqrt(tr [I^-1]_{1:3,1:3}) of a pseudorange fix (position and "
        f"clock bias) was computed from the {systems} satellites {when} (orbits: "
        f"{s.get('orbits', 'n/a')}) and the HAPS above the "
        f"{number_text(s.get('elevation_mask_deg'), 0)}° elevation mask. "
        "Each link is line of sight "
        "(LOS) or not (NLOS) by ray casting through the city model and contributes the Fisher "
        "information of its LOS Gaussian or NLOS Gaussian-mixture pseudorange error model. "
        "The objective is the average over receivers. The modified ASDNSGA-II (preset "
        f"{s.get('preset', 'n/a')}, population {s.get('population', 'n/a')}, "
        f"{s.get('generations', 'n/a')} generations, seed {s.get('seed', 'n/a')}, "
        f"{summary.get('evaluations', 'n/a')} objective evaluations) searched the number and "
        f"the positions of the HAPS in the feasible region{region}. The result is the best "
        "configuration this search found, not a proven optimum; the CRLB bounds the error "
        "standard deviation of an efficient estimator under these models, it is not a "
        "measured accuracy." + _city_load_text(summary.get("city_load"))
    )


def _city_load_text(city_load: Mapping[str, Any] | None) -> str:
    """The sentence on the buildings of the city model (and the warning), or nothing."""
    if not city_load:
        return ""
    skipped = city_load.get("skipped") or {}
    reasons = "; ".join(f"{n} {why}" for why, n in skipped.items())
    text = (
        f" The city model holds {city_load.get('loaded')} buildings: "
        f"{city_load.get('heights_from_tag')} with a height from the data, "
        f"{city_load.get('heights_from_levels')} from building:levels and "
        f"{city_load.get('heights_assumed')} with an assumed default height; "
        f"{city_load.get('skipped_total')} inputs were skipped"
        + (f" ({reasons})." if reasons else ".")
    )
    notes = [str(note) for note in city_load.get("notes") or ()]
    if notes:  # what the loader noted: e.g. a synthetic city's height draw, a mesh's ground
        text += f" Loader notes: {'; '.join(notes)}."
    if city_load.get("warning"):
        text += f" {str(city_load['warning'])[:1].upper()}{str(city_load['warning'])[1:]}."
    return text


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
        ["Elevation mask", number_text(s.get("elevation_mask_deg"), 1, "°")],
        ["Receivers", f"{receivers.get('count', 'n/a')} ({receivers.get('source', 'n/a')})"],
        ["Receiver seed", receivers.get("seed", "n/a")],
        ["Optimiser seed", s.get("seed", "n/a")],
        ["Preset", s.get("preset", "n/a")],
        ["Population N_pop", s.get("population", "n/a")],
        ["Generations N_g", s.get("generations", "n/a")],
        ["Threshold τ", number_text(summary.get("threshold_m"), 2, " m")],
    ]
    if haps_cfg:
        rows += [
            ["HAPS count range", f"{haps_cfg.get('count_min')}–{haps_cfg.get('count_max')}"],
            [
                "HAPS altitude band",
                f"{summary_float(haps_cfg.get('alt_min_m')) / 1000:g}–"
                f"{summary_float(haps_cfg.get('alt_max_m')) / 1000:g} km",
            ],
            [
                "HAPS elevation from p_c",
                f"≥ {number_text(haps_cfg.get('min_elevation_deg'), 1, '°')}",
            ],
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


def _achievable_parts(
    summary: Mapping[str, Any], simulation: Mapping[str, Any] | None
) -> list[str]:
    """'Beyond the bound': the closed forms per count and, if simulated, the Monte Carlo."""
    by_count = summary.get("by_count", {})
    rows = []
    for label, entry in [("0 (satellites only)", _satellite_only_entry(summary))] + [
        (int(k), v) for k, v in sorted(by_count.items(), key=lambda kv: int(kv[0]))
    ]:
        if not entry or "wls_rms" not in entry:
            continue
        crlb = entry.get("mean_m")
        wls = entry["wls_rms"].get("mean_m")
        rows.append(
            [
                label,
                number_text(crlb, 2),
                number_text(wls, 2),
                number_text(summary_float(wls) / summary_float(crlb), 2),
                number_text(entry["naive_rms"].get("mean_m"), 2),
                number_text(entry["naive_bias"].get("mean_m"), 2),
            ]
        )
    if not rows:
        return []
    parts = [
        "<h2>Beyond the bound: what receivers achieve</h2>",
        '<p class="small">The bound is what an efficient estimator reaches. Closed forms for '
        "the same links (means over receivers, metres; docs/achievable.md): the RMS error "
        "of a weighted least squares that knows which links are NLOS, subtracts their "
        "mixture mean and weights by the mixture variance (WLS), and the RMS error and bias "
        "of a naive least squares that does not know which links are NLOS (weights of the "
        "nominal LOS variance, no mean subtracted). Planned for: "
        f"{_text(summary.get('metric', 'crlb'))}.</p>",
        _table(["HAPS", "CRLB", "WLS", "WLS / CRLB", "Naive RMS", "Naive bias"], rows),
    ]
    results = (simulation or {}).get("results") or []
    if results:
        sim_rows = [
            [
                r["count"],
                number_text(r.get("crlb_mean_m"), 2),
                number_text(r.get("ml_rmse_mean_m"), 2),
                number_text(r.get("wls_rmse_mean_m"), 2),
                number_text(r.get("naive_rmse_mean_m"), 2),
                number_text(r.get("ml_p95_m"), 2),
                number_text(r.get("ml_ratio_mean"), 2),
                number_text(r.get("wls_ratio_mean"), 2),
                number_text(r.get("naive_ratio_mean"), 2),
            ]
            for r in results
        ]
        parts += [
            f'<p class="small">Monte Carlo (hapsplan simulate, {_text(simulation.get("trials"))}'
            f" trials per receiver, seed {_text(simulation.get('seed'))}, epoch "
            f"{_text(simulation.get('epoch_utc'))}): RMS error of maximum likelihood on the "
            "exact mixture likelihood (ML), the WLS and the naive least squares, means over "
            "receivers; ML p95 over all receivers and trials; ratios: per-receiver RMS error "
            "over the bound, averaged.</p>",
            _table(
                [
                    "HAPS",
                    "CRLB",
                    "ML",
                    "WLS",
                    "Naive",
                    "ML p95",
                    "ML / CRLB",
                    "WLS / CRLB",
                    "Naive / CRLB",
                ],
                sim_rows,
            ),  # fmt: skip
        ]
    return parts


def _satellite_only_entry(summary: Mapping[str, Any]) -> dict[str, Any] | None:
    if "satellite_only_wls_rms" not in summary:
        return None
    return {
        "mean_m": summary.get("satellite_only_mean_crlb_m"),
        "wls_rms": summary["satellite_only_wls_rms"],
        "naive_rms": summary["satellite_only_naive_rms"],
        "naive_bias": summary["satellite_only_naive_bias"],
    }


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
    simulation: Mapping[str, Any] | None = None,
    formats: Sequence[str] = ("png",),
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
    simulation : mapping, optional
        ``simulate.json`` of the run (``hapsplan simulate``), tabulated when given.
    formats : sequence of str
        The figure files in the run folder (``[output] formats``), named under each figure;
        empty when no figure files were written.

    Returns
    -------
    Path
        The file written.
    """
    best = summary.get("best", {})
    threshold = summary_float(summary.get("threshold_m"))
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
                    number_text(summary.get("satellite_only_mean_crlb_m"), 2, " m"),
                ],
                ["Chosen number of HAPS", str(best.get("count", "n/a"))],
                [
                    "Average 3D CRLB with the chosen HAPS",
                    number_text(best.get("mean_crlb_m"), 2, " m"),
                ],
                ["Threshold τ", number_text(threshold, 2, " m")],
                ["Meets the threshold", "yes" if feasible else "no"],
                [
                    "Share of satellite links in line of sight",
                    number_text(100 * summary_float(summary.get("los_share_satellites")), 1, " %"),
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
    parts += _achievable_parts(summary, simulation)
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
            f"{_text(view3d_name)}</a>."
            + (
                " Each figure is also in the run folder as "
                + " and ".join(f.upper() for f in formats)
                + "."
                if formats
                else ""
            )
            + "</p>"
        )
    for n, (stem, png) in enumerate(figures.items(), start=1):
        data = base64.b64encode(png).decode("ascii")
        caption = (captions or {}).get(stem) or {**FIGURES, **SIMULATE_FIGURES}.get(stem, stem)
        # show figures at a print-like size: 1 in of figure = _CSS_PX_PER_IN CSS pixels
        width = round(_png_width_px(png) / PNG_DPI * _CSS_PX_PER_IN)
        size = f' width="{width}"' if width else ""
        names = ", ".join(f"<code>{_text(stem)}.{_text(f)}</code>" for f in formats)
        files = f" ({names})" if names else ""
        parts.append(
            f'<figure><img src="data:image/png;base64,{data}"{size} '
            f'alt="{_text({**FIGURES, **SIMULATE_FIGURES}.get(stem, stem))}">'
            f"<figcaption>Figure {n}. {_text(caption)}{files}</figcaption></figure>"
        )
    parts.append("</body></html>\n")
    path = Path(path)
    atomic_write_text(path, "\n".join(parts), durable=False)
    return path
