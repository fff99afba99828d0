"""Checks shared by the city loaders: the file exists, XML is safe, the origin is sane.

All XML is parsed with :mod:`defusedxml` (no entity expansion, no external entities).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan.city.errors import CityError

__all__ = ["check_file", "parse_xml", "check_origin", "default_origin"]


def check_file(path: Path) -> None:
    """Raise :class:`CityError` unless ``path`` is an existing regular file."""
    if not path.exists():
        raise CityError(f"city file {path} does not exist")
    if not path.is_file():
        raise CityError(f"city file {path} is not a regular file")


def parse_xml(path: Path):
    """Root element of the XML file ``path``, parsed with defusedxml.

    Raises
    ------
    CityError
        Missing file, forbidden XML constructs (entities, DTD tricks) or malformed XML.
    """
    import defusedxml.ElementTree as DET
    from defusedxml import DefusedXmlException

    check_file(path)
    try:
        return DET.parse(path).getroot()
    except DefusedXmlException as exc:
        raise CityError(
            f"city file {path} was rejected because it uses forbidden XML constructs "
            f"({type(exc).__name__})"
        ) from exc
    except Exception as exc:  # ParseError and friends
        raise CityError(f"city file {path} is not well-formed XML ({exc})") from exc


def default_origin(lat: NDArray[np.float64], lon: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3,) float: centre of the lat/lon bounding box [deg] at height 0 m."""
    return np.array(
        [0.5 * (lat.min() + lat.max()), 0.5 * (lon.min() + lon.max()), 0.0], dtype=np.float64
    )


def check_origin(origin_lla: ArrayLike | None, name: str) -> NDArray[np.float64]:
    """``origin_lla`` as a (3,) float array (lat [deg], lon [deg], h [m]), or CityError."""
    o = np.asarray(origin_lla, dtype=np.float64).reshape(-1)
    if o.shape != (3,) or not np.all(np.isfinite(o)) or abs(o[0]) > 90.0:
        raise CityError(f"{name}: origin_lla must be finite (lat_deg, lon_deg, h_m)")
    return o
