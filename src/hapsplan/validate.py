"""Checks of the positions a user gives: HAPS, receivers, origins and regions of interest.

Two kinds of check, each ending in one sentence that names the bound a position breaks
(``docs/design.md``, "Input checks"):

* **physical ranges**, never waived: every coordinate finite, latitude in [-90, 90] deg,
  longitude in [-180, 180] deg, and an ellipsoidal height within :data:`GROUND_HEIGHT_M`
  for points on or near the ground (receivers, city origins) or within
  :data:`HAPS_HEIGHT_M` for a HAPS (an aerial platform flies below the Karman line);
* **the feasible HAPS region** of paper Sec. II, as :class:`hapsplan.region.HapsRegion`
  defines it: the geodetic altitude band ``[h_min, h_max]``, the horizontal extent of the
  region (the half-width of :attr:`~hapsplan.region.HapsRegion.box_enu_m`) and the minimum
  elevation ``theta_min`` seen from the region centre ``p_c``. A HAPS outside it is refused
  unless the caller allows it (``hapsplan evaluate --allow-outside``), in which case each
  breach is one warning; a HAPS at or below the ground height of ``p_c`` is refused always.

The functions return the sentences or raise :class:`PositionError` (a ``ValueError``, which
the command line prints as one line with exit status 2); they print nothing.

References
----------
.. [1] N. K. Pavlis, S. A. Holmes, S. C. Kenyon, J. K. Factor, "The development and
   evaluation of the Earth Gravitational Model 2008 (EGM2008)," *J. Geophys. Res.*,
   vol. 117, B04406, 2012.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from hapsplan._format import number_text

if TYPE_CHECKING:  # the command line imports this module at start-up: no numpy before a run
    from numpy.typing import ArrayLike

    from hapsplan.region import HapsRegion

__all__ = [
    "GROUND_HEIGHT_M",
    "HAPS_HEIGHT_M",
    "PositionError",
    "check_position",
    "position_problem",
    "position_text",
    "region_breaches",
    "check_haps_in_region",
]

#: Ellipsoidal heights [m] accepted for points on or near the ground (receivers, city
#: origins): from below the lowest dry land (the Dead Sea shore, about -430 m orthometric,
#: with geoid undulations within -107..+86 m of EGM2008 [1]_) to above the highest summit
#: (Everest, 8849 m orthometric).
GROUND_HEIGHT_M = (-500.0, 9_000.0)
#: Ellipsoidal heights [m] accepted for a HAPS before any region check: from the ground
#: range's floor to the Karman line (100 km), above which nothing is an aerial platform.
HAPS_HEIGHT_M = (GROUND_HEIGHT_M[0], 100_000.0)


class PositionError(ValueError):
    """A position is not finite, out of physical range, or outside the HAPS region.

    The message is one sentence naming the position and the bound it breaks.
    """


def _num(value: float, digits: int = 1) -> str:
    return number_text(value, digits)


def position_text(lla: Sequence[float]) -> str:
    """``(lat, lon, h m)`` of a position, six decimals in degrees, metres to 0.1."""
    lat, lon, h = (float(v) for v in lla)
    if not all(math.isfinite(v) for v in (lat, lon, h)):
        return f"({lat:g}, {lon:g}, {h:g} m)"
    return f"({_num(lat, 6)}, {_num(lon, 6)}, {_num(h)} m)"


def position_problem(lla: Sequence[float], kind: str = "ground") -> str | None:
    """What is physically wrong with one position, or ``None``.

    Parameters
    ----------
    lla : (3,) float
        Latitude [deg], longitude [deg], ellipsoidal height [m].
    kind : {"ground", "haps"}
        Which height range applies: :data:`GROUND_HEIGHT_M` or :data:`HAPS_HEIGHT_M`.

    Returns
    -------
    str or None
        A clause such as ``"its longitude 200 deg is outside [-180, 180] deg"``.
    """
    if kind not in ("ground", "haps"):
        raise ValueError(f"kind must be 'ground' or 'haps', got {kind!r}")
    values = [float(v) for v in lla]
    if len(values) != 3:
        return f"it has {len(values)} coordinates instead of latitude, longitude and height"
    names = ("latitude", "longitude", "height")
    for name, value in zip(names, values, strict=True):
        if not math.isfinite(value):
            return f"its {name} is {value!r}, not a finite number"
    lat, lon, h = values
    if not -90.0 <= lat <= 90.0:
        return f"its latitude {lat:g} deg is outside [-90, 90] deg"
    if not -180.0 <= lon <= 180.0:
        return f"its longitude {lon:g} deg is outside [-180, 180] deg"
    lo, hi = GROUND_HEIGHT_M if kind == "ground" else HAPS_HEIGHT_M
    if not lo <= h <= hi:
        span = "the ground heights of the Earth" if kind == "ground" else "the ground to 100 km"
        return f"its height {h:g} m is outside [{lo:g}, {hi:g}] m ({span})"
    return None


def check_position(lla: Sequence[float], what: str, kind: str = "ground") -> None:
    """Raise :class:`PositionError` naming ``what`` when ``lla`` is physically impossible.

    Parameters
    ----------
    lla : (3,) float
        Latitude [deg], longitude [deg], ellipsoidal height [m].
    what : str
        How the message names the position, e.g. ``"HAPS 2"`` or ``"city.origin_lla"``.
    kind : {"ground", "haps"}
        The height range (see :func:`position_problem`).
    """
    problem = position_problem(lla, kind)
    if problem is not None:
        raise PositionError(f"{what} {position_text(lla)} is impossible: {problem}.")


def region_breaches(haps_lla: ArrayLike, region: HapsRegion) -> list[tuple[int, str, bool]]:
    """The bounds of the feasible region each HAPS breaks.

    Parameters
    ----------
    haps_lla : (K, 3) float
        HAPS latitude [deg], longitude [deg], ellipsoidal height [m].
    region : HapsRegion
        The feasible region (paper Sec. II).

    Returns
    -------
    list of (index, sentence, waivable)
        One entry per HAPS outside the region (``index`` counts from 1), naming the first
        bound it breaks in the order ground, altitude band, horizontal extent, minimum
        elevation; ``waivable`` is false for a HAPS at or below the ground of ``p_c``.
        The sentence has no final full stop.
    """
    import numpy as np  # a region check comes with a scenario, which loads numpy anyway

    lla = np.asarray(haps_lla, dtype=float).reshape(-1, 3)
    enu = region.from_lla(lla)
    elevation_deg = region.elevation_deg(enu)
    horizontal_m = np.hypot(enu[:, 0], enu[:, 1])
    # the region's horizontal half-width, less the 1 cm margin of the operator box
    extent_m = float(region.box_enu_m[1, 0]) - 1e-2
    ground_m = float(region.center_lla[2])
    out: list[tuple[int, str, bool]] = []
    for i, (p, el, rho) in enumerate(zip(lla, elevation_deg, horizontal_m, strict=True), 1):
        where = f"HAPS {i} {position_text(p)}"
        h = float(p[2])
        if h <= ground_m:
            out.append(
                (
                    i,
                    f"{where} is not above the ground: the region centre is at {_num(ground_m)} m",
                    False,
                )
            )
        elif h < region.alt_min_m:
            out.append(
                (i, f"{where} is below the lowest HAPS altitude {region.alt_min_m:g} m", True)
            )
        elif h > region.alt_max_m:
            out.append(
                (i, f"{where} is above the highest HAPS altitude {region.alt_max_m:g} m", True)
            )
        elif rho > extent_m:
            out.append(
                (
                    i,
                    f"{where} lies {rho / 1e3:.1f} km from the region centre, beyond the "
                    f"feasible region's horizontal extent of {extent_m / 1e3:.1f} km",
                    True,
                )
            )
        elif not bool(region.contains(enu[i - 1])):
            out.append(
                (
                    i,
                    f"{where} is seen at {_num(float(el))} deg elevation from the region centre, "
                    f"below the minimum elevation {region.min_elevation_deg:g} deg",
                    True,
                )
            )
    return out


def check_haps_in_region(
    haps_lla: ArrayLike, region: HapsRegion, *, allow_outside: bool = False
) -> list[str]:
    """Refuse HAPS outside the feasible region, or return one warning for each.

    Parameters
    ----------
    haps_lla : (K, 3) float
        HAPS latitude [deg], longitude [deg], ellipsoidal height [m].
    region : HapsRegion
        The feasible region (paper Sec. II).
    allow_outside : bool
        Evaluate HAPS outside the altitude band, extent or elevation bound anyway.

    Returns
    -------
    list of str
        One warning sentence per HAPS outside the region (empty when all are inside).

    Raises
    ------
    PositionError
        For the first HAPS outside the region (unless ``allow_outside``), and always for a
        HAPS not above the ground.
    """
    warnings = []
    for _, sentence, waivable in region_breaches(haps_lla, region):
        if not waivable:
            raise PositionError(f"{sentence}.")
        if not allow_outside:
            raise PositionError(
                f"{sentence}; pass --allow-outside to evaluate it outside the feasible region."
            )
        warnings.append(f"{sentence}; evaluated outside the feasible region as asked.")
    return warnings
