"""The skyplot and its building mask."""

from __future__ import annotations

import numpy as np

from hapsplan import report
from hapsplan.report.sky import _short_name


def test_skyplot(run, tmp_path, check_png_pdf):
    haps = run.summary["best"]["haps"]
    fig = report.fig_skyplot(run.scenario, haps, n_azimuth=72, n_elevation=18)
    ax = fig.axes[0]
    assert ax.name == "polar"
    assert ax.get_theta_direction() == -1  # azimuth clockwise
    assert np.isclose(ax.get_theta_offset(), np.pi / 2)  # north up
    texts = {t.get_text() for t in ax.texts}
    assert {"G05", "G09"} <= texts, texts
    assert {f"H{k + 1}" for k in range(len(haps))} <= texts
    check_png_pdf(fig, tmp_path, "sky")


# ----------------------------------------------------------------------------- geometry
def test_sky_mask_matches_the_building_edge(box_city):
    city = box_city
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
    assert _short_name("GPS BIIF-7 (PRN 09)", "GPS") == "G09"
    assert _short_name("GSAT0101 (PRN E11)", "GAL") == "E11"
    assert _short_name("BEIDOU-3 M1 (C19)", "BDS") == "C19"
