"""The figure style kit: pyplot-free figures, saved as PNG and PDF."""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path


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


def test_style_applies_only_inside_the_block_and_new_figure_has_the_asked_size(tmp_path):
    import matplotlib

    from hapsplan.report import style as report_style

    before = matplotlib.rcParams["font.size"], matplotlib.rcParams["font.family"]
    with report_style.figure_style():
        assert matplotlib.rcParams["font.size"] == 8.0
        assert matplotlib.rcParams["font.family"] == ["serif"]
        fig = report_style.new_figure(report_style.COLUMN_WIDTH_IN, 2.0)
        fig.add_subplot().plot([0, 1], [0, 1])
    assert (matplotlib.rcParams["font.size"], matplotlib.rcParams["font.family"]) == before
    assert tuple(fig.get_size_inches()) == (3.5, 2.0)
    png_path, pdf_path, png = report_style.save_figure(fig, tmp_path / "f")
    width_px = int.from_bytes(png[16:20], "big")  # PNG header: width at 200 dpi
    assert width_px == round(3.5 * report_style.PNG_DPI)
    assert pdf_path.read_bytes()[:5] == b"%PDF-" and png_path.read_bytes() == png


def test_one_layout_pass_gives_the_png_of_savefig_with_its_constrained_layout(run):
    """``laid_out`` runs the constrained layout once at the PNG resolution: the PNG is pixel
    for pixel the one ``savefig`` draws with the layout engine on (which lays the figure out
    in a draw of its own first), and the engine is back afterwards."""
    import io

    import numpy as np
    from matplotlib.layout_engine import ConstrainedLayoutEngine
    from PIL import Image

    from hapsplan import report
    from hapsplan.report import style as report_style

    def pixels(data: bytes) -> np.ndarray:
        return np.asarray(Image.open(io.BytesIO(data)))

    for stem in ("fig_crlb_maps", "fig_skyplot"):  # a colour bar and shared axes; polar axes
        fig = report.build_figure(stem, run.scenario, run.summary, run.history)
        buf = io.BytesIO()
        with report_style.figure_style():
            fig.savefig(buf, format="png", dpi=report_style.PNG_DPI)
        fresh = report.build_figure(stem, run.scenario, run.summary, run.history)
        engine = fresh.get_layout_engine()
        with report_style.laid_out(fresh):
            assert fresh.get_layout_engine() is None
            png = report_style.render_figure(fresh, "png")
        assert fresh.get_layout_engine() is engine
        assert isinstance(engine, ConstrainedLayoutEngine)
        np.testing.assert_array_equal(pixels(png), pixels(buf.getvalue()))
