"""The report's figure style: IEEE sizes, serif 8 pt type, colour-blind-safe colours.

Matplotlib is used without pyplot: :func:`new_figure` gives a
:class:`~matplotlib.figure.Figure` with its own Agg canvas, so importing :mod:`hapsplan`
never selects a backend and nothing here touches global pyplot state. Every figure of the
run report and of a sweep is drawn inside :func:`figure_style` on a :func:`new_figure` and written
by :func:`save_figure`.

Style: serif (STIX, Times-like) 8 pt text for IEEE figures one column (3.5 in) or two columns
(7.16 in) wide; the Okabe-Ito colour-blind-safe palette for categories and ``viridis`` for
CRLB values; LOS is always bluish green and filled, NLOS vermillion and hollow.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from hapsplan import __version__
from hapsplan.rundir import atomic_write_bytes

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "COLUMN_WIDTH_IN",
    "PAGE_WIDTH_IN",
    "PNG_DPI",
    "OKABE_ITO",
    "figure_style",
    "laid_out",
    "new_figure",
    "render_figure",
    "save_figure",
    "write_figure",
]

#: Width of one IEEE column [in].
COLUMN_WIDTH_IN = 3.5
#: Width of a two-column IEEE figure [in].
PAGE_WIDTH_IN = 7.16
#: Raster resolution of the PNG figures [dots per inch].
PNG_DPI = 200

#: Okabe-Ito palette (Wong, Nature Methods 8:441, 2011): safe for all common colour-vision
#: deficiencies.
OKABE_ITO = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky": "#56B4E9",
    "green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "purple": "#CC79A7",
}
LOS_COLOR = OKABE_ITO["green"]
NLOS_COLOR = OKABE_ITO["vermillion"]
HAPS_COLOR = OKABE_ITO["purple"]
RECEIVER_COLOR = OKABE_ITO["blue"]
SAT_ONLY_COLOR = OKABE_ITO["vermillion"]
CHOSEN_COLOR = OKABE_ITO["blue"]
ROI_COLOR = OKABE_ITO["orange"]
BELOW_MASK_COLOR = "#8c8c8c"
CRLB_CMAP = "viridis"

_RC = {
    "font.family": "serif",
    # a fixed list of the two serif families matplotlib ships (STIX for the text, DejaVu
    # for any glyph it lacks): resolved the same everywhere, with no system-font lookups
    "font.serif": ["STIXGeneral", "DejaVu Serif"],
    "mathtext.fontset": "stix",
    "font.size": 8.0,
    "axes.titlesize": 8.0,
    "axes.labelsize": 8.0,
    "legend.fontsize": 7.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "axes.linewidth": 0.6,
    "lines.linewidth": 1.2,
    "lines.markersize": 4.0,
    "grid.linewidth": 0.4,
    "grid.alpha": 0.6,
    "grid.color": "#b0b0b0",
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "xtick.major.size": 3.0,
    "ytick.major.size": 3.0,
    "xtick.direction": "in",
    "ytick.direction": "in",
    "legend.frameon": False,
    "legend.handlelength": 1.8,
    "legend.columnspacing": 1.2,
    "axes.axisbelow": True,
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "savefig.dpi": PNG_DPI,
    "figure.dpi": 100,
    "image.cmap": CRLB_CMAP,
    # matplotlib's defaults "C0" spelled out (the first colour of its default cycle): the
    # "Cn" form is looked up in the colour cycle on every use, for every tick and patch
    "lines.color": "#1f77b4",
    "patch.facecolor": "#1f77b4",
}


@contextlib.contextmanager
def figure_style() -> Iterator[None]:
    """The report's matplotlib style (fonts, sizes, line widths), applied only inside the block.

    Draw and save a figure inside it; outside, matplotlib's settings are as they were.
    """
    import matplotlib

    with matplotlib.rc_context(_RC):
        yield


def new_figure(width_in: float, height_in: float) -> Figure:
    """A pyplot-free figure with its own Agg canvas and constrained layout.

    Parameters
    ----------
    width_in, height_in : float
        Figure size [in].

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    fig.get_layout_engine().set(w_pad=0.02, h_pad=0.02, wspace=0.02, hspace=0.02)
    return fig


@contextlib.contextmanager
def laid_out(fig: Figure) -> Iterator[Figure]:
    """The figure with its layout computed once, at the PNG resolution, inside the block.

    ``savefig`` of a figure with a layout engine draws it twice: once, without painting,
    to lay it out, and once for the file. Here the layout engine runs once at
    :data:`PNG_DPI` (the resolution ``savefig`` would lay out the PNG at, so the PNG is the
    same) and is then switched off, so that every render inside the block (the PNG, the
    PDF) draws the figure once with that layout. The engine is restored on leaving the block.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.

    Yields
    ------
    matplotlib.figure.Figure
        ``fig``, without a layout engine inside the block.
    """
    engine = fig.get_layout_engine()
    if engine is None:
        yield fig
        return
    dpi = fig.dpi
    with figure_style():
        fig.dpi = PNG_DPI
        try:
            engine.execute(fig)
        finally:
            fig.dpi = dpi
    import matplotlib

    # None means "no engine" unless the rc asks for one: make sure it does not
    no_engine = {"figure.autolayout": False, "figure.constrained_layout.use": False}
    with matplotlib.rc_context(no_engine):
        fig.set_layout_engine(None)
    try:
        yield fig
    finally:
        fig.set_layout_engine(engine)


def render_figure(fig: Figure, fmt: str) -> bytes:
    """The figure as PNG (:data:`PNG_DPI`) or PDF bytes, with hapsplan as the creator.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    fmt : {"png", "pdf"}
        Output format.

    Returns
    -------
    bytes
    """
    buf = io.BytesIO()
    extra = {}
    if fmt == "png":
        metadata = {"Software": f"hapsplan {__version__} (matplotlib)"}
        # zlib level 1: a fraction of the encoding time of the default 6, and files about
        # as large for these flat-colour figures
        extra["pil_kwargs"] = {"compress_level": 1}
    else:
        metadata = {"Creator": f"hapsplan {__version__} (matplotlib)", "CreationDate": None}
    with laid_out(fig), figure_style():
        fig.savefig(buf, format=fmt, dpi=PNG_DPI, metadata=metadata, **extra)
    return buf.getvalue()


def write_figure(
    fig: Figure, stem: Path, formats: Sequence[str] = ("png",)
) -> tuple[list[Path], bytes]:
    """Write a figure as ``stem.<format>`` for each of ``formats``, each atomically.

    PNG is rendered once and also returned (the report embeds it); PDF only when asked for,
    as its font subsetting costs about as much as the PNG itself.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    stem : Path
        Output path without suffix.
    formats : sequence of {"png", "pdf"}
        The files to write (``[output] formats``).

    Returns
    -------
    paths : list of Path
        The files written, in the order of ``formats``.
    png_bytes : bytes
        The PNG (rendered even when ``"png"`` is not among ``formats``).
    """
    stem = Path(stem)
    paths = []
    with laid_out(fig):  # one layout for the PNG and the PDF
        png = render_figure(fig, "png")
        for fmt in formats:
            path = stem.with_name(f"{stem.name}.{fmt}")
            atomic_write_bytes(
                path, png if fmt == "png" else render_figure(fig, fmt), durable=False
            )
            paths.append(path)
    return paths, png


def save_figure(fig: Figure, stem: Path) -> tuple[Path, Path, bytes]:
    """Write a figure as ``stem.png`` (200 dpi) and ``stem.pdf``, each atomically.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    stem : Path
        Output path without suffix.

    Returns
    -------
    png_path, pdf_path : Path
        The files written.
    png_bytes : bytes
        The PNG, for embedding.
    """
    stem = Path(stem)
    with laid_out(fig):  # one layout for the PNG and the PDF
        png = render_figure(fig, "png")
        pdf = render_figure(fig, "pdf")
    png_path = stem.with_name(stem.name + ".png")
    pdf_path = stem.with_name(stem.name + ".pdf")
    atomic_write_bytes(png_path, png, durable=False)
    atomic_write_bytes(pdf_path, pdf, durable=False)
    return png_path, pdf_path, png
