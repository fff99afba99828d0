"""Map figures: receivers, CRLB maps and the HAPS plan."""

from __future__ import annotations

import numpy as np

from hapsplan import report
from hapsplan.report.maps import haps_lla_array


# ----------------------------------------------------------------------------- figures
def test_receivers_map(run, tmp_path, check_png_pdf, roi_lla):
    fig = report.fig_receivers_map(run.scenario, roi_lla=roi_lla)
    ax = fig.axes[0]
    assert ax.get_xlabel().endswith("[m]") and ax.get_ylabel().endswith("[m]")
    assert any("height" in a.get_ylabel().lower() for a in fig.axes[1:]), "no height colour bar"
    check_png_pdf(fig, tmp_path, "map")


def test_crlb_maps_same_scale_and_unobservable(run, tmp_path, check_png_pdf, roi_lla):
    sat = run.scenario.satellite_only_crlb_m.copy()
    sat[0] = np.inf  # one unobservable receiver
    chosen = run.scenario.crlb_m(haps_lla_array(run.summary["best"]["haps"]))
    fig = report.fig_crlb_maps(run.scenario, sat, chosen, roi_lla=roi_lla)
    left, right = fig.axes[0], fig.axes[1]
    norms = [c.norm for ax in (left, right) for c in ax.collections if c.get_array() is not None]
    norms = [n for n in norms if n is not None and getattr(n, "vmin", None) is not None]
    crlb_norms = {(n.vmin, n.vmax) for n in norms if n.vmin > 0}
    assert len(crlb_norms) == 1, "both panels must share one colour scale"
    markers = [c for c in left.collections if c.get_offsets().shape[0] == 1]
    assert markers, "the unobservable receiver is not drawn"
    check_png_pdf(fig, tmp_path, "maps")


def test_haps_plan(run, tmp_path, check_png_pdf):
    fig = report.fig_haps_plan(run.scenario, run.summary["best"]["haps"])
    ax = fig.axes[0]
    assert "[km]" in ax.get_xlabel()
    labels = [t.get_text() for t in ax.texts]
    for k, h in enumerate(run.summary["best"]["haps"]):
        assert f"H{k + 1}: {h['alt_m'] / 1000:.1f} km" in labels
    check_png_pdf(fig, tmp_path, "plan")
