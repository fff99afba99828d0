"""Figures, report.html and view3d.html on a tiny synthetic scenario.

The scenario has four box buildings around a street crossing, eight satellites per epoch
(two epochs) and six receivers; the summary is made by the runner's own
``build_summary``/``_history_csv`` from a stand-in optimiser result, so the report reads
exactly the schema a run writes.
"""

from __future__ import annotations

import base64
import json
import os
import re
import stat
import subprocess
import sys
import tempfile
from datetime import UTC, datetime, timedelta
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

shapely = pytest.importorskip("shapely")

from hapsplan import geodesy, report, runner  # noqa: E402
from hapsplan.city import City  # noqa: E402
from hapsplan.config import RunConfig, to_commented_toml  # noqa: E402
from hapsplan.orbits import SatelliteSet  # noqa: E402
from hapsplan.region import HapsRegion  # noqa: E402
from hapsplan.scenario import Scenario  # noqa: E402

ORIGIN = np.array([40.7066, -74.0098, 0.0])
EPOCH = datetime(2026, 3, 9, 18, 0, tzinfo=UTC)
#: azimuth [deg], elevation [deg] of the test satellites at the first epoch
SKY = [(0, 80), (45, 50), (120, 30), (200, 60), (260, 20), (300, 40), (90, 15), (170, 12)]
PRNS = [5, 9, 12, 17, 22, 25, 30, 31]


def _satellites(epoch: datetime, az_shift_deg: float) -> SatelliteSet:
    az = np.radians([a + az_shift_deg for a, _ in SKY])
    el = np.radians([e for _, e in SKY])
    enu = 20_200e3 * np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], -1)
    return SatelliteSet(
        names=tuple(f"GPS BIIF-{i} (PRN {p:02d})" for i, p in enumerate(PRNS, 1)),
        systems=("GPS",) * len(PRNS),
        ecef_m=geodesy.enu_to_ecef(enu, ORIGIN),
        epoch_utc=epoch,
        source="synthetic",
    )


def _city() -> City:
    boxes = [
        shapely.box(-60, -60, -10, -10),
        shapely.box(10, -60, 60, -10),
        shapely.box(-60, 10, -10, 60),
        shapely.box(10, 10, 60, 60),
    ]
    return City.from_footprints(boxes, [40.0, 80.0, 25.0, 120.0], ORIGIN, source="test boxes")


RECEIVERS = np.array(
    [[0, -35, 1.5], [0, 0, 1.5], [-35, 0, 1.5], [35, 0, 1.5], [0, 35, 1.5], [-5, 30, 1.5]],
    dtype=float,
)
ROI_ENU = [(-45.0, -45.0), (45.0, -45.0), (45.0, 45.0), (-45.0, 45.0)]


def _roi_lla() -> list[tuple[float, float]]:
    lla = geodesy.enu_to_lla([[x, y, 0.0] for x, y in ROI_ENU], ORIGIN)
    return [(float(a), float(b)) for a, b, _ in lla]


def _scenario(epochs: int = 2) -> Scenario:
    sats = tuple(_satellites(EPOCH + timedelta(minutes=30 * e), 7.0 * e) for e in range(epochs))
    return Scenario(
        city=_city(),
        receivers_enu_m=RECEIVERS,
        satellites=sats,
        region=HapsRegion(center_lla=ORIGIN),
        provenance={
            "city": "test boxes",
            "receivers": "hand-placed",
            "orbits": "synthetic",
            "systems": ["GPS"],
        },
    )


def _config() -> RunConfig:
    return RunConfig.model_validate(
        {
            "city": {"roi_lla": _roi_lla()},
            "receivers": {"count": len(RECEIVERS)},
            "haps": {"count_max": 3},
            "optimizer": {"population": 4, "generations": 3},
        }
    )


def _summary_and_history(scenario: Scenario, config: RunConfig) -> tuple[dict, str]:
    """A run summary from the runner's own ``build_summary`` and a stand-in result."""
    rng = np.random.default_rng(7)
    counts = np.array([1, 2, 3, 3])
    positions = scenario.region.sample(rng, 4 * 3).reshape(4, 3, 3)
    active = np.arange(3)[None, :] < counts[:, None]
    f1 = scenario.mean_crlb_m(positions, active)
    best = int(np.argmin(f1))
    lowest = {int(c): float(f1[counts == c].min()) for c in np.unique(counts)}
    history = [
        SimpleNamespace(
            generation=g,
            evaluations=4 * (g + 1),
            best_count=int(counts[best]),
            best_f1=float(f1[best]) + (3 - g),
            best_feasible=g >= 2,
            sbx_fraction=0.5 if g else float("nan"),
            lowest_f1_by_count={c: v + (3 - g) for c, v in lowest.items() if g or c < 3},
        )
        for g in range(4)
    ]
    result = SimpleNamespace(
        best_positions_enu_m=positions[best, : counts[best]],
        best_f1=float(f1[best]),
        best_count=int(counts[best]),
        best_feasible=bool(f1[best] <= config.optimizer.threshold_m),
        lowest_f1_by_count=lowest,
        evaluations=16,
        settings=SimpleNamespace(population=4, generations=3, to_dict=lambda: {"population": 4}),
        state=SimpleNamespace(counts=counts, f1=f1, positions=positions),
        history=history,
    )
    summary = runner.build_summary(config, scenario, result, {}, scenario.satellite_only_crlb_m)
    return summary, runner._history_csv(history, config.haps.count_max)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A written run folder: config.toml, summary.json, history.csv and write_all's files."""
    scenario = _scenario()
    config = _config()
    summary, history_csv = _summary_and_history(scenario, config)
    out = tmp_path_factory.mktemp("run")
    (out / "config.toml").write_text(to_commented_toml(config), encoding="utf-8")
    (out / "history.csv").write_text(history_csv, encoding="utf-8")
    (out / "summary.json").write_text(json.dumps(runner._json_ready(summary)), encoding="utf-8")
    written = report.write_all(out, scenario=scenario, summary=summary, config=config)
    return SimpleNamespace(
        dir=out,
        written=written,
        scenario=scenario,
        summary=summary,
        history=report.read_history(out / "history.csv"),
    )


def _check_png_pdf(fig, tmp_path: Path, name: str) -> None:
    png_path, pdf_path, png = report.save_figure(fig, tmp_path / name)
    assert png_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png == png_path.read_bytes()
    assert png_path.stat().st_size > 5_000
    assert pdf_path.read_bytes()[:5] == b"%PDF-"
    assert pdf_path.stat().st_size > 2_000
    assert not list(tmp_path.glob(".*.tmp")), "a temporary file was left behind"


# ----------------------------------------------------------------------------- figures
def test_receivers_map(run, tmp_path):
    fig = report.fig_receivers_map(run.scenario, roi_lla=_roi_lla())
    ax = fig.axes[0]
    assert ax.get_xlabel().endswith("[m]") and ax.get_ylabel().endswith("[m]")
    assert any("height" in a.get_ylabel().lower() for a in fig.axes[1:]), "no height colour bar"
    _check_png_pdf(fig, tmp_path, "map")


def test_count_over_generations(run, tmp_path):
    fig = report.fig_count_over_generations(run.history)
    ticks = fig.axes[0].get_yticks()
    assert np.allclose(ticks, np.round(ticks)), "count ticks must be integers"
    _check_png_pdf(fig, tmp_path, "count")


def test_crlb_by_count_over_generations(run, tmp_path):
    fig = report.fig_crlb_by_count_over_generations(run.history, 20.0)
    ax = fig.axes[0]
    assert len(ax.lines) == len(run.history.lowest_by_count) + 1  # one per count, and tau
    legend_text = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("20 m" in t for t in legend_text)
    _check_png_pdf(fig, tmp_path, "by_count")


def test_crlb_by_count_final(run, tmp_path):
    s = run.summary
    fig = report.fig_crlb_by_count_final(
        s["lowest_mean_crlb_m_by_count"],
        s["satellite_only_mean_crlb_m"],
        s["threshold_m"],
        chosen_count=s["best"]["count"],
    )
    labels = {t.get_text() for t in fig.axes[0].texts}
    for value in s["lowest_mean_crlb_m_by_count"].values():
        assert f"{value:.1f}" in labels
    _check_png_pdf(fig, tmp_path, "final")


def test_crlb_by_count_final_unbounded_and_missing_baseline(tmp_path):
    fig = report.fig_crlb_by_count_final({"1": None, "2": 25.0}, None, 20.0)
    assert any(t.get_text() == "unbounded" for t in fig.axes[0].texts)
    _check_png_pdf(fig, tmp_path, "final_unbounded")


def test_crlb_maps_same_scale_and_unobservable(run, tmp_path):
    sat = run.scenario.satellite_only_crlb_m.copy()
    sat[0] = np.inf  # one unobservable receiver
    chosen = run.scenario.crlb_m(report._haps_array(run.summary["best"]["haps"]))
    fig = report.fig_crlb_maps(run.scenario, sat, chosen, roi_lla=_roi_lla())
    left, right = fig.axes[0], fig.axes[1]
    norms = [c.norm for ax in (left, right) for c in ax.collections if c.get_array() is not None]
    norms = [n for n in norms if n is not None and getattr(n, "vmin", None) is not None]
    crlb_norms = {(n.vmin, n.vmax) for n in norms if n.vmin > 0}
    assert len(crlb_norms) == 1, "both panels must share one colour scale"
    markers = [c for c in left.collections if c.get_offsets().shape[0] == 1]
    assert markers, "the unobservable receiver is not drawn"
    _check_png_pdf(fig, tmp_path, "maps")


def test_skyplot(run, tmp_path):
    haps = run.summary["best"]["haps"]
    fig = report.fig_skyplot(run.scenario, haps, n_azimuth=72, n_elevation=18)
    ax = fig.axes[0]
    assert ax.name == "polar"
    assert ax.get_theta_direction() == -1  # azimuth clockwise
    assert np.isclose(ax.get_theta_offset(), np.pi / 2)  # north up
    texts = {t.get_text() for t in ax.texts}
    assert {"G05", "G09"} <= texts, texts
    assert {f"H{k + 1}" for k in range(len(haps))} <= texts
    _check_png_pdf(fig, tmp_path, "sky")


def test_haps_plan(run, tmp_path):
    fig = report.fig_haps_plan(run.scenario, run.summary["best"]["haps"])
    ax = fig.axes[0]
    assert "[km]" in ax.get_xlabel()
    labels = [t.get_text() for t in ax.texts]
    for k, h in enumerate(run.summary["best"]["haps"]):
        assert f"H{k + 1}: {h['alt_m'] / 1000:.1f} km" in labels
    _check_png_pdf(fig, tmp_path, "plan")


def test_crlb_over_time(run, tmp_path):
    assert len(run.summary["by_epoch"]) == 2
    fig = report.fig_crlb_over_time(run.summary["by_epoch"], 20.0)
    assert len(fig.axes[0].lines) == 3
    _check_png_pdf(fig, tmp_path, "time")


# ----------------------------------------------------------------------------- geometry
def test_sky_mask_matches_the_building_edge():
    city = _city()
    rx = np.array([0.0, -35.0, 1.5])  # in the north-south street, 10 m from both walls
    az_edges, el_edges, blocked, skyline = report.sky_mask(city, rx)
    assert blocked.shape == (90, 360) and skyline.shape == (360,)
    # east: the 80 m building's wall is 10 m away -> blocked up to atan(78.5 / 10)
    east = int(np.searchsorted(az_edges, 90.0, side="right") - 1)
    assert abs(skyline[east] - np.degrees(np.arctan2(78.5, 10.0))) < 1.5
    # west: the 40 m building -> atan(38.5 / 10)
    west = int(np.searchsorted(az_edges, 270.0, side="right") - 1)
    assert abs(skyline[west] - np.degrees(np.arctan2(38.5, 10.0))) < 1.5
    # along the street (north) the horizon is open, and the zenith is open everywhere
    assert not blocked[0, 0]
    assert not blocked[-1].any()


def test_short_satellite_names():
    assert report._short_name("GPS BIIF-7 (PRN 09)", "GPS") == "G09"
    assert report._short_name("GSAT0101 (PRN E11)", "GAL") == "E11"
    assert report._short_name("BEIDOU-3 M1 (C19)", "BDS") == "C19"


def test_history_roundtrip(run):
    h = run.history
    assert list(h.generation) == [0, 1, 2, 3]
    assert set(h.lowest_by_count) == {1, 2, 3}
    assert np.isnan(h.lowest_by_count[3][0]) and np.isfinite(h.lowest_by_count[3][1])
    assert h.best_feasible.dtype == bool and not h.best_feasible[0] and h.best_feasible[-1]


# ----------------------------------------------------------------------------- run outputs
def test_write_all_writes_the_expected_files(run):
    stems = [*report.FIGURES]  # two epochs: fig_crlb_over_time included
    expected = {f"{s}.{ext}" for s in stems for ext in ("png", "pdf")}
    expected |= {"report.html", "view3d.html"}
    assert {p.name for p in run.written} == expected
    assert all(p.parent == run.dir and p.stat().st_size > 0 for p in run.written)
    # readable like any file the user creates (temporary files of mkstemp are 0600)
    umask = os.umask(0)
    os.umask(umask)
    assert {stat.S_IMODE(p.stat().st_mode) for p in run.written} == {0o666 & ~umask}
    assert not list(run.dir.glob(".*.tmp"))


def test_report_html_is_self_contained(run):
    text = (run.dir / "report.html").read_text(encoding="utf-8")
    for needle in ("http://", "https://", "//cdn", 'src="http', "<script", "<link", "@import"):
        assert needle not in text, needle
    images = re.findall(r"<img\b[^>]*>", text)
    assert len(images) == len(report.FIGURES)
    for tag in images:
        src = re.search(r'src="([^"]*)"', tag).group(1)
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert 'href="view3d.html"' in text
    s = run.summary
    assert f"{s['satellite_only_mean_crlb_m']:.2f} m" in text
    assert f"{s['best']['mean_crlb_m']:.2f} m" in text
    assert s["outcome"] in text
    assert s["settings"]["epoch_utc"] in text
    for count in s["by_count"]:
        assert f'<td class="l">{count}</td>' in text


def test_view3d_is_offline(run):
    text = (run.dir / "view3d.html").read_text(encoding="utf-8")
    assert not re.search(r"<script[^>]*\bsrc\s*=", text), "a script is loaded from elsewhere"
    assert not re.search(r"<link\b", text)
    scripts = re.findall(r"<script[^>]*>(.*?)</script>", text, flags=re.S)
    library = [s for s in scripts if "plotly.js" in s and len(s) > 1_000_000]
    assert len(library) == 1, "the plotly library must be inline"
    # apart from the library's own code (its map tile defaults, licence comments), the page
    # names no URL at all
    rest = text.replace(library[0], "")
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", rest)
    assert "http://" not in rest and "https://" not in rest and "//cdn" not in rest
    assert "Mesh3d" in rest or "mesh3d" in rest
    assert "Feasible region" in rest


def test_report_from_json_summary_with_unbounded_values(run, tmp_path):
    summary = json.loads(json.dumps(runner._json_ready(run.summary)))
    summary["satellite_only"]["worst_m"] = None
    summary["satellite_only"]["unobservable_receivers"] = 1
    summary["satellite_only_mean_crlb_m"] = None
    png = (run.dir / "fig_receivers_map.png").read_bytes()
    path = report.write_report_html(tmp_path / "report.html", summary, {"fig_receivers_map": png})
    text = path.read_text(encoding="utf-8")
    assert "unbounded" in text
    assert "http" not in text.replace("data:image/png", "")


def test_regenerate_needs_a_run_folder(tmp_path):
    with pytest.raises(ValueError, match=r"no summary\.json and no config\.toml"):
        report.regenerate(tmp_path)
    (tmp_path / "summary.json").write_text("{}", encoding="utf-8")
    with pytest.raises(ValueError, match=r"is not a finished hapsplan run: it has no config\.toml"):
        report.regenerate(tmp_path)


def test_report_uses_no_pyplot_and_selects_no_backend():
    code = (
        "import sys, numpy as np, hapsplan, hapsplan.report as r\n"
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported at import time'\n"
        "assert 'plotly' not in sys.modules\n"
        "g = np.arange(3)\n"
        "h = r.History(g, g, np.array([3, 2, 2]), np.array([25.0, 21, 19]),\n"
        "              np.array([False, False, True]), {2: np.array([np.nan, 21, 19])})\n"
        "r.save_figure(r.fig_count_over_generations(h), __import__('pathlib').Path(sys.argv[1]))\n"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot was imported'\n"
    )
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-c", code, str(Path(tmp) / "f")], check=True)
        assert (Path(tmp) / "f.png").stat().st_size > 0


@pytest.mark.slow
def test_regenerate_wall_street(tmp_path):
    """End to end on the embedded Wall Street model: a tiny run, then ``regenerate``."""
    config = RunConfig.model_validate(
        {"receivers": {"count": 12}, "optimizer": {"population": 8, "generations": 2}}
    )
    summary = runner.run_experiment(config, tmp_path / "run", progress=False)
    first = {p.name for p in (tmp_path / "run").iterdir()}
    written = report.regenerate(tmp_path / "run")
    assert {p.name for p in written} <= first
    assert "report.html" in first and "view3d.html" in first
    assert summary["best"]["count"] >= 1
