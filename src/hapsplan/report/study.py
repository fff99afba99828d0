"""The figures and the page of a study (``hapsplan study``): ``study.html``.

Draws the tables that :func:`hapsplan.study.summarise` computes; imports nothing above the
report layer. Two figures: the bound against the HAPS count for every city on one axis
(:func:`fig_bound_vs_count`), and each method's spread over seeds per count, one panel per
city (:func:`fig_method_spread`).
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hapsplan import __version__
from hapsplan.report.html import _CSS
from hapsplan.report.style import (
    OKABE_ITO,
    PAGE_WIDTH_IN,
    figure_style,
    new_figure,
    write_figure,
)
from hapsplan.rundir import atomic_write_text

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "BOUND_FIGURE",
    "SPREAD_FIGURE",
    "fig_bound_vs_count",
    "fig_method_spread",
    "write_study_report",
]

BOUND_FIGURE = "study_bound_vs_count"
SPREAD_FIGURE = "study_method_spread"
_COLORS = [OKABE_ITO[k] for k in ("black", "blue", "orange", "green", "vermillion", "purple")]
_COLORS += [OKABE_ITO["sky"], "#777777", OKABE_ITO["yellow"]]
_MARKERS = ["o", "s", "^", "D", "v", "P", "X", "*", "<"]


def _summary_by_city(summary: Sequence[Mapping[str, Any]]) -> dict[str, list[Mapping[str, Any]]]:
    out: dict[str, list[Mapping[str, Any]]] = {}
    for row in summary:
        out.setdefault(row["city"], []).append(row)
    return out


def fig_bound_vs_count(
    tables: Mapping[str, Any], *, width_in: float = PAGE_WIDTH_IN / 1.6
) -> Figure:
    """Mean 3D CRLB of the best deployment found against the HAPS count, every city.

    Count 0 is satellites only; a filled marker meets ``tau`` (dotted line, per city if they
    differ), a hollow one misses it; the logarithmic axis shows the relative reductions.

    Parameters
    ----------
    tables : mapping
        :func:`hapsplan.study.summarise` output.
    width_in : float
        Figure width [in].

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.ticker import (
        FixedLocator,
        FormatStrFormatter,
        MaxNLocator,
        NullFormatter,
    )

    fig = new_figure(width_in, width_in * 0.72)
    ax = fig.add_subplot()
    by_city = _summary_by_city(tables["summary"])
    taus = sorted(set(tables["threshold_m"].values()))
    for k, (city, rows) in enumerate(by_city.items()):
        rows = sorted(rows, key=lambda r: r["count"])
        x = np.array([r["count"] for r in rows])
        y = np.array([r["mean_crlb_m"] for r in rows], dtype=float)
        meets = np.array([bool(r["meets_threshold"]) for r in rows])
        color, marker = _COLORS[k % len(_COLORS)], _MARKERS[k % len(_MARKERS)]
        ax.plot(x, y, color=color, lw=1.2, label=city)
        ax.plot(x[meets], y[meets], marker, color=color, ms=4.5, ls="none")
        ax.plot(x[~meets], y[~meets], marker, mfc="white", mec=color, ms=4.5, ls="none")
    for tau in taus:
        ax.axhline(tau, color="#555555", lw=0.8, ls=":")
        ax.annotate(
            f"$\\tau$ = {tau:g} m",
            (1.0, tau),
            xycoords=("axes fraction", "data"),
            ha="right",
            va="bottom",
            fontsize=7,
            color="#555555",
        )
    ax.set_yscale("log")
    # plain numbers on the logarithmic axis (1-2-5 steps), not powers of ten
    lo, hi = ax.get_ylim()
    ticks = [v for v in (1, 2, 3, 5, 7, 10, 12, 15, 20, 25, 30, 40, 50, 70, 100) if lo <= v <= hi]
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("HAPS count (0 = satellites only)")
    ax.set_ylabel("mean 3D CRLB [m]")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax.legend(fontsize=7, frameon=False, ncols=2)
    return fig


def fig_method_spread(
    tables: Mapping[str, Any],
    methods: Sequence[str],
    names: Mapping[str, str],
    *,
    width_in: float = PAGE_WIDTH_IN,
) -> Figure:
    """Each method's lowest mean 3D CRLB per HAPS count over seeds, one panel per city.

    Values are shown relative to the best value any run found for that city and count
    [%], so that every count shares one scale: the marker is the median over seeds and the
    bar the range; methods are set side by side within each count.

    Parameters
    ----------
    tables : mapping
        :func:`hapsplan.study.summarise` output.
    methods : sequence of str
        Method keys, in legend order.
    names : mapping
        Display names.
    width_in : float

    Returns
    -------
    matplotlib.figure.Figure
    """
    rows = tables["rows"]
    cities = list(dict.fromkeys(r["city"] for r in rows))
    ncols = 2 if len(cities) > 1 else 1
    nrows = math.ceil(len(cities) / ncols)
    fig = new_figure(width_in, 2.0 * nrows + 0.5)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    width = 0.8 / max(len(methods), 1)
    for ax, city in zip(axes, cities, strict=False):
        city_rows = [r for r in rows if r["city"] == city]
        counts = sorted({r["count"] for r in city_rows})
        best = {n: min(r["mean_crlb_m"] for r in city_rows if r["count"] == n) for n in counts}
        for j, method in enumerate(methods):
            xs, med, lo, hi = [], [], [], []
            for n in counts:
                vals = [
                    100.0 * (r["mean_crlb_m"] / best[n] - 1.0)
                    for r in city_rows
                    if r["count"] == n and r["method"] == method
                ]
                if vals:
                    xs.append(n - 0.4 + width * (j + 0.5))
                    med.append(float(np.median(vals)))
                    lo.append(float(np.min(vals)))
                    hi.append(float(np.max(vals)))
            if not xs:
                continue
            med_a = np.array(med)
            color, marker = _COLORS[j % len(_COLORS)], _MARKERS[j % len(_MARKERS)]
            ax.errorbar(
                xs,
                med_a,
                yerr=[med_a - np.array(lo), np.array(hi) - med_a],
                fmt=marker,
                ms=3,
                color=color,
                elinewidth=0.8,
                capsize=0,
                label=names.get(method, method),
            )
        ax.set_title(city, fontsize=8)
        ax.set_xticks(counts)
        ax.set_xlabel("HAPS count")
        ax.set_ylabel("above best found [%]")
        ax.grid(True, axis="y", lw=0.3, alpha=0.5)
        for n in counts[:-1]:
            ax.axvline(n + 0.5, color="#dddddd", lw=0.5)
    for ax in axes[len(cities) :]:
        ax.set_axis_off()
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 7), fontsize=7)
    return fig


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None or value == "":
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        if math.isinf(value):
            return "unbounded"
        return f"{value:.{digits}f}"
    return str(value)


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]], left: int = 1) -> str:
    def cls(i: int) -> str:
        return ' class="l"' if i < left else ""

    out = ["<table><thead><tr>"]
    out += [f"<th{cls(i)}>{html.escape(str(h))}</th>" for i, h in enumerate(header)]
    out.append("</tr></thead><tbody>")
    for row in rows:
        out.append(
            "<tr>"
            + "".join(f"<td{cls(i)}>{html.escape(v)}</td>" for i, v in enumerate(row))
            + "</tr>"
        )
    out.append("</tbody></table>")
    return "".join(out)


_STAT_LABELS = {
    "mean_crlb_m": "mean [m]",
    "rms_crlb_m": "RMS [m]",
    "std_crlb_m": "std [m]",
    "cv_crlb": "CV",
    "median_crlb_m": "median [m]",
    "p95_crlb_m": "p95 [m]",
    "worst_crlb_m": "worst [m]",
}


def _img(png: bytes, alt: str, caption: str, max_px: int | None = None) -> str:
    data = base64.b64encode(png).decode("ascii")
    style = f' style="max-width:{max_px}px"' if max_px else ""
    return (
        f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(alt)}"{style}>'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
    )


def write_study_report(
    out: Path, tables: Mapping[str, Any], info: Mapping[str, Any]
) -> dict[str, Path]:
    """Write the two figures (PNG and PDF) and ``study.html`` into ``out``.

    Parameters
    ----------
    out : Path
        Study folder.
    tables : mapping
        :func:`hapsplan.study.summarise` output.
    info : mapping
        ``cities``, ``methods``, ``display_names``, ``seeds``, ``budget``, ``statistics``.

    Returns
    -------
    dict[str, Path]
        Files written, by name.
    """
    out = Path(out)
    names = info["display_names"]
    methods = list(info["methods"])
    paths: dict[str, Path] = {}
    with figure_style():
        fig = fig_bound_vs_count(tables)
        written, bound_png = write_figure(fig, out / BOUND_FIGURE, ("png", "pdf"))
        paths.update({p.name: p for p in written})
        fig = fig_method_spread(tables, methods, names)
        written, spread_png = write_figure(fig, out / SPREAD_FIGURE, ("png", "pdf"))
        paths.update({p.name: p for p in written})
    stats = list(info["statistics"])
    seeds = info["seeds"]
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        "<title>hapsplan study</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>Study: cities and search methods on equal budgets</h1>",
        f'<p class="small">hapsplan {html.escape(__version__)}; {len(info["cities"])} cities, '
        f"{len(methods)} methods, {len(seeds)} seeds ({html.escape(', '.join(map(str, seeds)))})"
        f", {info['budget']} unique evaluations per run.</p>",
        "<h2>Fewest HAPS meeting the threshold</h2>",
    ]
    by_city = _summary_by_city(tables["summary"])
    counts = sorted({r["count"] for rows in by_city.values() for r in rows})
    head = ["city", "tau [m]", "fewest HAPS", *[str(n) if n else "sats" for n in counts]]
    body = []
    for city, rows in by_city.items():
        mean = {r["count"]: r["mean_crlb_m"] for r in rows}
        fewest = tables["fewest"].get(city)
        body.append(
            [
                city,
                _fmt(tables["threshold_m"][city], 0),
                "none" if fewest is None else str(fewest),
                *[_fmt(mean.get(n)) for n in counts],
            ]
        )
    parts.append(
        '<p class="small">Mean 3D CRLB [m] of the best deployment any method and seed found '
        "for each HAPS count (sats: satellites only).</p>"
    )
    parts.append(_table(head, body))
    parts.append(
        _img(
            bound_png,
            "mean bound against HAPS count for every city",
            "Mean 3D CRLB of the best deployment found against the HAPS count, every city "
            "(filled: meets tau; hollow: misses it).",
            max_px=720,
        )
    )
    parts.append("<h2>Per city: satellites only and per count</h2>")
    for city, rows in by_city.items():
        rows = sorted(rows, key=lambda r: r["count"])
        head = [
            "HAPS",
            "found by",
            *[_STAT_LABELS[s] for s in stats],
            "meets tau",
            "mean / RMS / std / CV reduction [%]",
        ]
        body = []
        for r in rows:
            red = (
                "-"
                if r["count"] == 0
                else " / ".join(
                    _fmt(r.get(f"{s}_reduction_pct"), 1)
                    for s in ("mean_crlb_m", "rms_crlb_m", "std_crlb_m", "cv_crlb")
                )
            )
            found = (
                "-"
                if r["count"] == 0
                else f"{names.get(r['method'], r['method'])} seed {r['seed']}"
            )
            body.append(
                [
                    "sats only" if r["count"] == 0 else str(r["count"]),
                    found,
                    *[_fmt(r[s], 3 if s == "cv_crlb" else 2) for s in stats],
                    _fmt(bool(r["meets_threshold"])),
                    red,
                ]
            )
        receivers = rows[0].get("receivers", "")
        parts.append(f"<h3>{html.escape(city)}</h3>")
        parts.append(f'<p class="small">{receivers} receivers.</p>')
        parts.append(_table(head, body, left=2))
    parts.append("<h2>Methods</h2>")
    parts.append(
        '<p class="small">Lowest mean 3D CRLB [m] per HAPS count found by each method: '
        "median [min, max] over seeds.</p>"
    )
    for city in by_city:
        mrows = [r for r in tables["methods"] if r["city"] == city]
        cc = sorted({r["count"] for r in mrows})
        head = ["method", "elite meets tau", *[str(n) for n in cc]]
        body = []
        for m in methods:
            cells = {r["count"]: r for r in mrows if r["method"] == m}
            if not cells:
                continue
            first = next(iter(cells.values()))
            body.append(
                [
                    names.get(m, m),
                    f"{first['feasible_runs']}/{first['runs']}",
                    *[
                        "-"
                        if n not in cells
                        else f"{cells[n]['median_mean_crlb_m']:.2f} "
                        f"[{cells[n]['min_mean_crlb_m']:.2f}, {cells[n]['max_mean_crlb_m']:.2f}]"
                        for n in cc
                    ],
                ]
            )
        parts.append(f"<h3>{html.escape(city)}</h3>")
        parts.append(_table(head, body))
        elite_n = {r["method"]: r["elite_count_median"] for r in mrows}
        tests = [t for c, t in tables["pairwise"] if c == city and t.measure == "elite"]
        if tests:
            parts.append(
                '<p class="small">Elites (fewest HAPS meeting tau, then lowest mean) compared '
                "by two-sided Mann-Whitney U tests over seeds, Holm-corrected over the pairs; "
                "A12 is the probability that a run of the first method is better.</p>"
            )
            parts.append(
                _table(
                    [
                        "first",
                        "second",
                        "median elite HAPS",
                        "median elite f1 [m]",
                        "p",
                        "p (Holm)",
                        "A12",
                        "better",
                    ],
                    [
                        [
                            names.get(t.method_a, t.method_a),
                            names.get(t.method_b, t.method_b),
                            f"{_fmt(elite_n.get(t.method_a), 1)} / "
                            f"{_fmt(elite_n.get(t.method_b), 1)}",
                            f"{t.median_a:.2f} / {t.median_b:.2f}",
                            _fmt(t.p_value, 4),
                            _fmt(t.p_holm, 4),
                            f"{t.a12:.2f}",
                            names.get(t.better, t.better) if t.better else "-",
                        ]
                        for t in tests
                    ],
                    left=2,
                )
            )
    parts.append(
        _img(
            spread_png,
            "methods' spread per count",
            "Each method's lowest mean 3D CRLB per HAPS count relative to the best any run "
            "found for that city and count: median over seeds (marker) and range (bar).",
        )
    )
    parts.append(
        '<p class="small">Every row of every table is in study.csv, study_summary.csv, '
        "study_methods.csv and study_pairwise.csv (all counts' tests).</p>"
    )
    parts.append("</body></html>\n")
    paths["study.html"] = out / "study.html"
    atomic_write_text(paths["study.html"], "\n".join(parts), durable=False)
    return paths
