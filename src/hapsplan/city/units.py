"""Lengths as building tags and properties write them (``"12 m"``, ``"40 ft"``, ``10'6"``)."""

from __future__ import annotations

import math
import re
from typing import Any

from hapsplan.constants import FOOT_M

__all__ = ["METRES_PER_LEVEL_M", "UNIT_M", "parse_length_m"]

#: Storey height [m] used for OSM ``building:levels`` when ``height`` is missing (the
#: common OSM 3D convention, e.g. OSM Buildings and Blosm use about 3 m per level).
METRES_PER_LEVEL_M = 3.0
#: Metres per unit of a bare number, by unit name.
UNIT_M = {"m": 1.0, "ft": FOOT_M}

_LENGTH = re.compile(
    r"^\s*(?P<num>[+-]?(?:\d+(?:[.,]\d*)?|[.,]\d+))\s*"
    r"(?P<unit>m|meters?|metres?|ft|feet|foot|'|)\s*$",
    re.IGNORECASE,
)
_FEET_INCHES = re.compile(r"^\s*(?P<ft>\d+)\s*'\s*(?P<inch>\d+(?:\.\d*)?)\s*(?:\"|'')\s*$")


def parse_length_m(value: Any, default_unit: str = "m") -> float | None:
    """Parse an OSM/GeoJSON length into metres.

    Accepts numbers and strings such as ``"12"``, ``"12 m"``, ``"12,5"``, ``"40 ft"``,
    ``"40'"`` and ``"10'6\\""`` (feet and inches).

    Parameters
    ----------
    value : str or float
        The tag or property value.
    default_unit : {"m", "ft"}
        Unit of a bare number.

    Returns
    -------
    float or None
        Length [m], or None when the value is missing or cannot be parsed.
    """
    if value is None or isinstance(value, bool):
        return None
    if isinstance(value, int | float):
        v = float(value)
        return v * UNIT_M[default_unit] if math.isfinite(v) else None
    text = str(value).strip()
    m = _FEET_INCHES.match(text)
    if m:
        return (float(m["ft"]) + float(m["inch"]) / 12.0) * FOOT_M
    m = _LENGTH.match(text)
    if not m:
        return None
    v = float(m["num"].replace(",", "."))
    unit = m["unit"].lower()
    if unit in ("ft", "feet", "foot", "'"):
        scale = FOOT_M
    elif unit:
        scale = 1.0
    else:
        scale = UNIT_M[default_unit]
    return v * scale if math.isfinite(v) else None
