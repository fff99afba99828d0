"""Number formatting shared by the run files, the report and the command line.

Each function fixes one textual format that a file or a message depends on, so that the
same number reads the same everywhere it appears.
"""

from __future__ import annotations

import json
import math
from typing import Any

__all__ = ["number_text", "metres_text", "csv_cell", "fixed6_or_inf"]


def number_text(value: Any, digits: int = 2, unit: str = "") -> str:
    """A number for tables and labels; non-finite values are spelled out.

    ``None`` (JSON ``null``, how a run folder stores a non-finite number) and ``inf`` read
    "unbounded", NaN reads "n/a". A value that rounds to zero reads without a sign
    (``-0.004`` with two digits is ``"0.00"``, never ``"-0.00"``).

    Parameters
    ----------
    value : float, int or None
        The number.
    digits : int
        Digits after the decimal point.
    unit : str
        Appended verbatim, e.g. ``" m"``.

    Returns
    -------
    str
    """
    v = math.inf if value is None else float(value)
    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        return "unbounded"
    return f"{_fixed(v, digits)}{unit}"


def _fixed(value: float, digits: int) -> str:
    """``f"{value:.{digits}f}"`` of a finite value, without the sign of a negative zero."""
    text = f"{value:.{digits}f}"
    return text[1:] if text.startswith("-") and not any(c in "123456789" for c in text) else text


def metres_text(value: float | None) -> str:
    """A CRLB for a progress line: ``"12.34 m"``; ``None``, inf or NaN read "unbounded"."""
    if value is None or not math.isfinite(value):
        return "unbounded"
    return f"{_fixed(value, 2)} m"


def csv_cell(value: Any) -> str:
    """A parameter or result as one CSV cell that reads back to the same value.

    ``None`` is empty, booleans are ``0``/``1``, floats are their shortest exact ``repr``
    (``inf``/``nan`` when not finite), lists and dicts are JSON, anything else ``str``.
    """
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "nan")
    if isinstance(value, list | dict):
        return json.dumps(value)
    return str(value)


def fixed6_or_inf(value: float | None) -> str:
    """A CRLB [m] with six decimals for a results table; ``None`` is empty, non-finite "inf"."""
    if value is None:
        return ""
    return f"{value:.6f}" if math.isfinite(value) else "inf"
