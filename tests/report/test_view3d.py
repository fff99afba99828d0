"""view3d.html opens offline."""

from __future__ import annotations

import re

import numpy as np
import pytest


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


def _figure_of_page(text: str) -> tuple[list, dict, dict]:
    import json

    call = text[text.rindex("Plotly.newPlot(") :]
    decoder = json.JSONDecoder()
    rest = call[call.index(",") + 1 :].lstrip()
    data, end = decoder.raw_decode(rest)
    rest = rest[end:].lstrip(", ")
    layout, end = decoder.raw_decode(rest)
    config, _ = decoder.raw_decode(rest[end:].lstrip(", "))
    return data, layout, config


def test_view3d_figure_is_one_plotly_accepts(run):
    """The page's figure, written without plotly's objects, passes plotly's own validators
    property by property (an unknown or misspelt property, a wrong value type raises), with
    plotly's default template and the subplot domains of ``make_subplots``."""
    go = pytest.importorskip("plotly.graph_objects")
    from plotly.subplots import make_subplots

    text = (run.dir / "view3d.html").read_text(encoding="utf-8")
    data, layout, config = _figure_of_page(text)
    fig = go.Figure(data=data, layout=layout)  # raises on anything plotly would refuse
    assert config == {"displaylogo": False, "responsive": True}
    assert {t["type"] for t in data} >= {"mesh3d", "scatter3d", "surface"}
    assert {t["scene"] for t in data} == {"scene", "scene2"}
    assert fig.layout.template == go.Figure().layout.template  # plotly's default
    ref = make_subplots(
        rows=1,
        cols=2,
        specs=[[{"type": "scene"}, {"type": "scene"}]],
        column_widths=[0.58, 0.42],
        horizontal_spacing=0.07,
        subplot_titles=("a", "b"),
    )
    for name in ("scene", "scene2"):
        assert fig.layout[name].domain.x == pytest.approx(ref.layout[name].domain.x, abs=1e-12)
    for ours, theirs in zip(fig.layout.annotations, ref.layout.annotations, strict=True):
        assert (ours.x, ours.y) == pytest.approx((theirs.x, theirs.y), abs=1e-12)
        assert (ours.xanchor, ours.yanchor) == (theirs.xanchor, theirs.yanchor)


def test_view3d_colours_are_plotlys_viridis():
    plotly_colors = pytest.importorskip("plotly.colors")
    from hapsplan.report.view3d import VIRIDIS

    theirs = plotly_colors.get_colorscale("Viridis")
    assert [c for _, c in VIRIDIS] == [c for _, c in theirs]
    assert [s for s, _ in VIRIDIS] == pytest.approx([s for s, _ in theirs], abs=1e-15)


def test_view3d_arrays_round_trip_through_their_typed_form():
    import base64

    from hapsplan.report.view3d import _script_json, _typed

    a = np.array([[1.5, -2.25, 3e300], [0.0, -0.0, 7.0]])
    spec = _typed(a)
    assert spec["dtype"] == "f8" and spec["shape"] == "2, 3"
    back = np.frombuffer(base64.b64decode(spec["bdata"]), dtype="<f8").reshape(2, 3)
    assert np.array_equal(back, a) and np.signbit(back[1, 1])
    ints = _typed(np.array([0, 5, 70000]))
    assert ints["dtype"] == "i4" and "shape" not in ints
    assert np.frombuffer(base64.b64decode(ints["bdata"]), dtype="<i4").tolist() == [0, 5, 70000]
    text = _script_json({"t": "</script><!-- & x/y"})
    assert "<" not in text and ">" not in text and "&" not in text and "/" not in text
