"""The per-generation figures (paper Figs. 3-5) and the CRLB over time."""

from __future__ import annotations

import numpy as np

from hapsplan import report


def test_count_over_generations(run, tmp_path, check_png_pdf):
    fig = report.fig_count_over_generations(run.history)
    ticks = fig.axes[0].get_yticks()
    assert np.allclose(ticks, np.round(ticks)), "count ticks must be integers"
    check_png_pdf(fig, tmp_path, "count")


def test_crlb_by_count_over_generations(run, tmp_path, check_png_pdf):
    fig = report.fig_crlb_by_count_over_generations(run.history, 20.0)
    ax = fig.axes[0]
    assert len(ax.lines) == len(run.history.lowest_by_count) + 1  # one per count, and tau
    legend_text = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("20 m" in t for t in legend_text)
    check_png_pdf(fig, tmp_path, "by_count")


def test_crlb_by_count_final(run, tmp_path, check_png_pdf):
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
    check_png_pdf(fig, tmp_path, "final")


def test_crlb_by_count_final_unbounded_and_missing_baseline(tmp_path, check_png_pdf):
    fig = report.fig_crlb_by_count_final({"1": None, "2": 25.0}, None, 20.0)
    assert any(t.get_text() == "unbounded" for t in fig.axes[0].texts)
    check_png_pdf(fig, tmp_path, "final_unbounded")


def test_crlb_over_time(run, tmp_path, check_png_pdf):
    assert len(run.summary["by_epoch"]) == 2
    fig = report.fig_crlb_over_time(run.summary["by_epoch"], 20.0)
    assert len(fig.axes[0].lines) == 3
    check_png_pdf(fig, tmp_path, "time")
