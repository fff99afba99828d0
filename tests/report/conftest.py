"""A tiny synthetic run shared by the report tests.

The scenario has four box buildings around a street crossing, eight satellites per epoch
(two epochs) and six receivers; the summary is made by the runner's own ``build_summary``
and :func:`hapsplan.rundir.history_csv_text` from a stand-in optimiser result, so the report
reads exactly the schema a run writes.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

shapely = pytest.importorskip("shapely")

from hapsplan import geodesy, report, rundir  # noqa: E402
from hapsplan.city import City  # noqa: E402
from hapsplan.config import RunConfig, to_commented_toml  # noqa: E402
from hapsplan.orbits import SatelliteSet  # noqa: E402
from hapsplan.region import HapsRegion  # noqa: E402
from hapsplan.runner import build_summary  # noqa: E402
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
    summary = build_summary(config, scenario, result, {}, scenario.satellite_only_crlb_m)
    return summary, rundir.history_csv_text(history, config.haps.count_max)


@pytest.fixture(scope="package")
def run(tmp_path_factory):
    """A written run folder: config.toml, summary.json, history.csv and write_all's files."""
    scenario = _scenario()
    config = _config()
    summary, history_csv = _summary_and_history(scenario, config)
    out = tmp_path_factory.mktemp("run")
    (out / "config.toml").write_text(to_commented_toml(config), encoding="utf-8")
    (out / "history.csv").write_text(history_csv, encoding="utf-8")
    (out / "summary.json").write_text(rundir.summary_json_text(summary), encoding="utf-8")
    written = report.write_all(out, scenario=scenario, summary=summary, config=config)
    return SimpleNamespace(
        dir=out,
        written=written,
        scenario=scenario,
        scenario_config=config,
        summary=summary,
        history=report.read_history(out / "history.csv"),
    )


def _check_png_pdf(fig, tmp_path: Path, name: str) -> None:
    """``save_figure`` writes a real PNG and PDF, atomically, and returns the PNG's bytes."""
    png_path, pdf_path, png = report.save_figure(fig, tmp_path / name)
    assert png_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png == png_path.read_bytes()
    assert png_path.stat().st_size > 5_000
    assert pdf_path.read_bytes()[:5] == b"%PDF-"
    assert pdf_path.stat().st_size > 2_000
    assert not list(tmp_path.glob(".*.tmp")), "a temporary file was left behind"


@pytest.fixture
def check_png_pdf():
    """:func:`_check_png_pdf`: save a figure and check both files."""
    return _check_png_pdf


@pytest.fixture
def roi_lla():
    """The region of interest (lat, lon) [deg] around the street crossing."""
    return _roi_lla()


@pytest.fixture
def box_city():
    """The four box buildings."""
    return _city()
