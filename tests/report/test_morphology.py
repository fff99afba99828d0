"""The LOS-against-elevation figure of the ITU-R P.1410 environments."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from hapsplan.morphology import ENVIRONMENTS, los_survey  # noqa: E402
from hapsplan.report.morphology import (  # noqa: E402
    FIGURE_STEM,
    fig_los_vs_elevation,
    write_los_figure,
)


@pytest.fixture(scope="module")
def surveys():
    small = {"extent_m": 600.0, "n_receivers": 8, "n_azimuths": 8, "roi_half_width_m": 50.0}
    return [
        los_survey(
            name,
            seeds=(0, 1),
            elevation_deg=[10.0, 30.0, 50.0, 70.0, 90.0],
            check_elevation_deg=[30.0, 70.0],
            **small,
        )
        for name in ENVIRONMENTS
    ]


def test_one_panel_per_environment_with_the_survey_data(surveys):
    fig = fig_los_vs_elevation(surveys)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 4
    for ax, sv in zip(axes, surveys, strict=True):
        assert ax.get_title().startswith(
            {
                "suburban": "Suburban",
                "urban": "Urban",
                "dense-urban": "Dense urban",
                "high-rise-urban": "High-rise urban",
            }[sv.environment]
        )
        lines = {line.get_label(): line for line in ax.get_lines()}
        np.testing.assert_allclose(lines["ray-traced"].get_ydata(), sv.raytraced.mean(axis=0))
        np.testing.assert_allclose(lines["exact from footprints"].get_xdata(), [30.0, 70.0])
        np.testing.assert_allclose(
            lines["exact from footprints"].get_ydata(), sv.check_exact.mean(axis=0)
        )
        np.testing.assert_allclose(lines["ITU-R P.1410"].get_ydata(), sv.p1410)
        np.testing.assert_allclose(lines["Al-Hourani et al."].get_ydata(), sv.al_hourani)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == [
        "ray-traced",
        "ray-traced, range over 2 cities",
        "exact from footprints",
        "ITU-R P.1410",
        "Al-Hourani et al.",
    ]


def test_fewer_panels_than_the_grid_hides_the_rest(surveys):
    fig = fig_los_vs_elevation(surveys[:3])
    assert sum(ax.get_visible() for ax in fig.axes) == 3
    with pytest.raises(ValueError):
        fig_los_vs_elevation([])


def test_writes_png_and_pdf(tmp_path, surveys):
    png, pdf = write_los_figure(surveys, tmp_path / "out")
    assert png == tmp_path / "out" / f"{FIGURE_STEM}.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert pdf.read_bytes()[:5] == b"%PDF-"
