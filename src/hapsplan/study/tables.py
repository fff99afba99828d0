"""The tables of a study: ``study.csv``, its summaries and pairwise tests, and the page.

:func:`summarise` computes every table from the cells' results; :func:`write_study` writes
them with the figures and ``study.html`` (:mod:`hapsplan.report.study`).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hapsplan._format import csv_cell
from hapsplan.baselines import DISPLAY_NAMES
from hapsplan.baselines.pairwise import PairwiseTest, elite_rank_keys, pairwise_tests
from hapsplan.rundir import atomic_write_text
from hapsplan.study.cell import STATISTICS, _float
from hapsplan.study.plan import Study

__all__ = ["METHODS_CSV", "PAIRWISE_CSV", "STUDY_CSV", "SUMMARY_CSV", "summarise", "write_study"]

STUDY_CSV = "study.csv"
SUMMARY_CSV = "study_summary.csv"
METHODS_CSV = "study_methods.csv"
PAIRWISE_CSV = "study_pairwise.csv"


def _rows(results: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for r in results:
        for n, stats in sorted(r["counts"].items(), key=lambda kv: int(kv[0])):
            mean = _float(stats["mean_crlb_m"])
            rows.append(
                {
                    "city": r["city"],
                    "method": r["method"],
                    "seed": r["seed"],
                    "count": int(n),
                    **{c: _float(stats[c]) for c in STATISTICS},
                    "evaluations": r["evaluations"],
                    "meets_threshold": bool(mean <= _float(r["threshold_m"])),
                    "elite": int(n) == int(r["best_count"]),
                    "elapsed_s": _float(r["elapsed_s"]),
                    "haps_lla": "; ".join(
                        " ".join(f"{v:.7f}" for v in p) for p in stats["haps_lla"]
                    ),
                }
            )
    return rows


def _csv(header: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow([_cell(row.get(h)) for h in header])
    return buf.getvalue()


def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        return "inf" if math.isinf(value) else f"{value:.6f}"
    return csv_cell(value) if value is not None else ""


def _pct(new: float, old: float) -> float:
    return 100.0 * (1.0 - new / old) if math.isfinite(old) and old > 0 else float("nan")


def summarise(study: Study, results: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Every table of the study from the cells' results (what :func:`write_study` writes).

    Returns
    -------
    dict
        ``rows`` (study.csv), ``summary`` (study_summary.csv), ``methods``
        (study_methods.csv), ``pairwise`` (list of :class:`PairwiseTest` with a ``city``),
        ``fewest`` (city -> fewest HAPS meeting tau, or None) and ``threshold_m``
        (city -> tau).
    """
    rows = _rows(results)
    by_city: dict[str, list[Mapping[str, Any]]] = {}
    for r in results:
        by_city.setdefault(r["city"], []).append(r)
    summary, method_rows, tests, fewest, taus = [], [], [], {}, {}
    for city in study.cities:
        cell_results = by_city.get(city, [])
        if not cell_results:
            continue
        tau = _float(cell_results[0]["threshold_m"])
        taus[city] = tau
        sat = {c: _float(cell_results[0]["satellite_only"][c]) for c in STATISTICS}
        city_rows = [r for r in rows if r["city"] == city]
        counts = sorted({r["count"] for r in city_rows})
        best_rows = {}
        for n in counts:
            candidates = [r for r in city_rows if r["count"] == n]
            best_rows[n] = min(candidates, key=lambda r: (r["mean_crlb_m"], r["method"]))
        meeting = [n for n in counts if best_rows[n]["meets_threshold"]]
        fewest[city] = min(meeting) if meeting else None
        summary.append(
            {
                "city": city,
                "count": 0,
                "method": "satellites only",
                **sat,
                "meets_threshold": (sat["mean_crlb_m"] <= tau),
                "fewest_haps_meeting_tau": fewest[city],
                "receivers": cell_results[0]["receivers"],
            }
        )
        for n in counts:
            b = best_rows[n]
            summary.append(
                {
                    "city": city,
                    "count": n,
                    "method": b["method"],
                    "seed": b["seed"],
                    **{c: b[c] for c in STATISTICS},
                    **{f"{c}_reduction_pct": _pct(b[c], sat[c]) for c in STATISTICS},
                    "meets_threshold": b["meets_threshold"],
                    "fewest_haps_meeting_tau": fewest[city],
                    "receivers": cell_results[0]["receivers"],
                    "haps_lla": b["haps_lla"],
                }
            )
        for method in study.methods:
            runs = [r for r in cell_results if r["method"] == method]
            if not runs:
                continue
            feasible = [int(r["best_count"]) for r in runs if r["best_feasible"]]
            for n in counts:
                vals = [
                    r["mean_crlb_m"] for r in city_rows if r["method"] == method and r["count"] == n
                ]
                if not vals:
                    continue
                method_rows.append(
                    {
                        "city": city,
                        "method": method,
                        "count": n,
                        "runs": len(vals),
                        "median_mean_crlb_m": float(np.median(vals)),
                        "min_mean_crlb_m": float(np.min(vals)),
                        "max_mean_crlb_m": float(np.max(vals)),
                        "feasible_runs": len(feasible),
                        "elite_count_median": float(np.median(feasible)) if feasible else None,
                    }
                )
        tests += [(city, t) for t in _city_tests(study, city_rows, cell_results, counts)]
    return {
        "rows": rows,
        "summary": summary,
        "methods": method_rows,
        "pairwise": tests,
        "fewest": fewest,
        "threshold_m": taus,
    }


def _city_tests(
    study: Study,
    city_rows: Sequence[Mapping[str, Any]],
    cell_results: Sequence[Mapping[str, Any]],
    counts: Sequence[int],
) -> list[PairwiseTest]:
    runs = {m: [r for r in cell_results if r["method"] == m] for m in study.methods}
    pooled = [r for m in study.methods for r in runs[m]]
    keys = elite_rank_keys(
        [bool(r["best_feasible"]) for r in pooled],
        [int(r["best_count"]) for r in pooled],
        [_float(r["best_f1_m"]) for r in pooled],
    )
    rank = {(r["method"], r["seed"]): k for r, k in zip(pooled, keys, strict=True)}
    out = pairwise_tests(
        {m: [rank[(r["method"], r["seed"])] for r in rs] for m, rs in runs.items()},
        "elite",
        medians={
            m: float(np.median([_float(r["best_f1_m"]) for r in rs]))
            for m, rs in runs.items()
            if rs
        },
    )
    for n in counts:
        out += pairwise_tests(
            {
                m: [r["mean_crlb_m"] for r in city_rows if r["method"] == m and r["count"] == n]
                for m in study.methods
            },
            f"count_{n}",
        )
    return out


_ROW_HEADER = [
    "city",
    "method",
    "seed",
    "count",
    *STATISTICS,
    "evaluations",
    "meets_threshold",
    "elite",
    "haps_lla",
]
_SUMMARY_HEADER = [
    "city",
    "count",
    "method",
    "seed",
    *STATISTICS,
    *(f"{c}_reduction_pct" for c in STATISTICS),
    "meets_threshold",
    "fewest_haps_meeting_tau",
    "receivers",
    "haps_lla",
]
_METHODS_HEADER = [
    "city",
    "method",
    "count",
    "runs",
    "median_mean_crlb_m",
    "min_mean_crlb_m",
    "max_mean_crlb_m",
    "feasible_runs",
    "elite_count_median",
]
_PAIRWISE_HEADER = [
    "city",
    "measure",
    "method_a",
    "method_b",
    "n_a",
    "n_b",
    "median_a",
    "median_b",
    "u",
    "p_value",
    "p_holm",
    "a12",
    "better",
]


def write_study(study: Study, results: Sequence[Mapping[str, Any]]) -> dict[str, Path]:
    """Write the study's CSV files, figures and ``study.html`` into ``study.out``.

    Returns
    -------
    dict[str, Path]
        The files written, by name.
    """
    from hapsplan.report.study import write_study_report

    tables = summarise(study, results)
    out = study.out
    paths = {}
    pair_rows = [
        {
            "city": city,
            **{k: getattr(t, k) for k in _PAIRWISE_HEADER if k not in ("city", "better")},
            "better": t.better or "",
        }
        for city, t in tables["pairwise"]
    ]
    for name, header, rows in (
        (STUDY_CSV, _ROW_HEADER, tables["rows"]),
        (SUMMARY_CSV, _SUMMARY_HEADER, tables["summary"]),
        (METHODS_CSV, _METHODS_HEADER, tables["methods"]),
        (PAIRWISE_CSV, _PAIRWISE_HEADER, pair_rows),
    ):
        paths[name] = out / name
        atomic_write_text(paths[name], _csv(header, rows))
    info = {
        "cities": list(study.cities),
        "methods": list(study.methods),
        "display_names": {m: DISPLAY_NAMES.get(m, m) for m in study.methods},
        "seeds": list(study.seeds),
        "budget": study.budget,
        "statistics": list(STATISTICS),
    }
    paths.update(write_study_report(out, tables, info))
    return paths
