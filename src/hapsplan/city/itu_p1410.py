"""ITU-R P.1410 built-up environments as seeded synthetic cities (a city loader).

ITU-R P.1410 [1]_ describes a built-up area by three numbers:

* ``alpha``: the ratio of the land area covered by buildings to the total land area [-];
* ``beta``: the mean number of buildings per unit area [km^-2];
* ``gamma``: the scale of the Rayleigh distribution of building heights [m], whose density
  is ``p(h) = h / gamma^2 * exp(-h^2 / (2 gamma^2))`` (mean ``gamma * sqrt(pi / 2)``).

The four standard environments (:data:`ENVIRONMENTS`) are the parameter sets of Al-Hourani
et al. [2]_, [3]_, who also fitted a sigmoid in the elevation angle to the LOS probability of
each. :func:`load_itu_p1410` lays out a seeded city of an environment as a
:class:`~hapsplan.city.records.FootprintSet`: a regular grid of square buildings of width
``W = 1000 sqrt(alpha / beta)`` m on a pitch of ``1000 / sqrt(beta)`` m (streets
``S = 1000 / sqrt(beta) - W`` m wide) with Rayleigh(``gamma``) heights;
:meth:`hapsplan.city.City.itu_p1410` extrudes it. Like every loader this module imports
nothing above the records, so the model can call it (``docs/morphology.md``, Sec. 2).

References
----------
.. [1] ITU-R, "Propagation data and prediction methods required for the design of terrestrial
       broadband radio access systems operating in a frequency range from 3 to 60 GHz",
       Recommendation ITU-R P.1410-5, Feb. 2012, Annex 1, Sec. 2.1 (building blockage).
.. [2] A. Al-Hourani, S. Kandeepan, S. Lardner, "Optimal LAP altitude for maximum coverage",
       IEEE Wireless Commun. Lett., vol. 3, no. 6, pp. 569-572, Dec. 2014.
.. [3] A. Al-Hourani, S. Kandeepan, A. Jamalipour, "Modeling air-to-ground path loss for low
       altitude platforms in urban environments", in Proc. IEEE GLOBECOM, 2014, pp. 2898-2904.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import shapely
from numpy.typing import ArrayLike

from hapsplan.city.errors import CityError
from hapsplan.city.files import check_origin
from hapsplan.city.records import FootprintSet, LoadReport

__all__ = [
    "BuiltUpEnvironment",
    "ENVIRONMENTS",
    "DEFAULT_ORIGIN_LLA",
    "DEFAULT_EXTENT_M",
    "MIN_BUILDING_HEIGHT_M",
    "MAX_EXTENT_M",
    "environment",
    "load_itu_p1410",
]

#: Default frame origin of a synthetic city (lat [deg], lon [deg], h [m]): the Wall Street
#: region of the shipped model, so that a morphology study changes the buildings and keeps
#: the sky (the GNSS and HAPS geometry) of the paper's scenario.
DEFAULT_ORIGIN_LLA: tuple[float, float, float] = (40.7066, -74.0098, 0.0)
#: Floor on drawn building heights [m]. Rayleigh draws are positive with probability one but a
#: draw can be arbitrarily small; extrusion needs a positive height. The floor changes a
#: fraction ``1 - exp(-(1e-3)^2 / (2 gamma^2)) < 1e-8`` of buildings (gamma >= 8 m), all of
#: them lower than the grazing tolerance and so no occluders at all.
MIN_BUILDING_HEIGHT_M = 1.0e-3
#: Default side of a synthetic city [m].
DEFAULT_EXTENT_M = 1000.0
#: Largest accepted extent of a synthetic city [m] (a suburban 20 km square has 300,000
#: buildings).
MAX_EXTENT_M = 20_000.0


@dataclass(frozen=True)
class BuiltUpEnvironment:
    """One ITU-R P.1410 built-up environment and its fitted LOS sigmoid.

    Attributes
    ----------
    name : str
        Environment name, e.g. ``"dense-urban"``.
    alpha : float
        Built-up land area over total land area [-].
    beta_per_km2 : float
        Buildings per square kilometre [km^-2].
    gamma_m : float
        Scale of the Rayleigh height distribution [m].
    sigmoid_a, sigmoid_b : float
        Al-Hourani et al. [2]_ LOS sigmoid ``1 / (1 + a exp(-b (theta - a)))``, theta in
        degrees (``a`` [-] doubles as the offset in degrees, as published; ``b`` [1/deg]).
    """

    name: str
    alpha: float
    beta_per_km2: float
    gamma_m: float
    sigmoid_a: float
    sigmoid_b: float

    @property
    def pitch_m(self) -> float:
        """Grid pitch ``1000 / sqrt(beta)`` [m]: one building per ``pitch^2``."""
        return 1000.0 / math.sqrt(self.beta_per_km2)

    @property
    def building_width_m(self) -> float:
        """Width ``W = 1000 sqrt(alpha / beta)`` of the square buildings [m]."""
        return 1000.0 * math.sqrt(self.alpha / self.beta_per_km2)

    @property
    def street_width_m(self) -> float:
        """Street width ``S = 1000 / sqrt(beta) - W`` [m]."""
        return self.pitch_m - self.building_width_m

    @property
    def mean_height_m(self) -> float:
        """Mean of the Rayleigh height distribution, ``gamma sqrt(pi / 2)`` [m]."""
        return self.gamma_m * math.sqrt(math.pi / 2.0)

    @property
    def crossing_spacing_m(self) -> float:
        """Mean ground distance between buildings crossed by a ray in P.1410,
        ``1000 / sqrt(alpha beta)`` [m] (``r sqrt(alpha beta)`` buildings over ``r`` km)."""
        return 1000.0 / math.sqrt(self.alpha * self.beta_per_km2)


#: The standard environments: (alpha, beta, gamma) of ITU-R P.1410 as used by Al-Hourani
#: et al. [2]_, [3]_, with their fitted sigmoid parameters (a, b) [2]_.
ENVIRONMENTS: Mapping[str, BuiltUpEnvironment] = MappingProxyType(
    {
        e.name: e
        for e in (
            BuiltUpEnvironment("suburban", 0.1, 750.0, 8.0, 4.88, 0.43),
            BuiltUpEnvironment("urban", 0.3, 500.0, 15.0, 9.61, 0.16),
            BuiltUpEnvironment("dense-urban", 0.5, 300.0, 20.0, 12.08, 0.11),
            BuiltUpEnvironment("high-rise-urban", 0.5, 300.0, 50.0, 27.23, 0.08),
        )
    }
)


def environment(name: str | BuiltUpEnvironment) -> BuiltUpEnvironment:
    """The :class:`BuiltUpEnvironment` of a name in :data:`ENVIRONMENTS`.

    Parameters
    ----------
    name : str or BuiltUpEnvironment
        ``"suburban"``, ``"urban"``, ``"dense-urban"`` or ``"high-rise-urban"`` (an
        environment object is returned as it is).

    Returns
    -------
    BuiltUpEnvironment

    Raises
    ------
    CityError
        (a ``ValueError``) for any other name, in one sentence listing the valid names.
    """
    if isinstance(name, BuiltUpEnvironment):
        return name
    env = ENVIRONMENTS.get(name) if isinstance(name, str) else None
    if env is None:
        raise CityError(
            f"unknown ITU-R P.1410 environment {name!r}; choose one of {', '.join(ENVIRONMENTS)}"
        )
    return env


def _check_extent(extent_m: float, env: BuiltUpEnvironment) -> float:
    try:
        extent = float(extent_m)
    except (TypeError, ValueError):
        extent = math.nan
    if not (math.isfinite(extent) and env.pitch_m <= extent <= MAX_EXTENT_M):
        raise CityError(
            f"extent_m of an ITU-R P.1410 {env.name} city must be a number from one grid pitch "
            f"({env.pitch_m:.1f} m) to {MAX_EXTENT_M:g} m, not {extent_m!r}"
        )
    return extent


def _check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise CityError(
            f"seed of an ITU-R P.1410 city must be a non-negative integer, not {seed!r}"
        )
    return int(seed)


def load_itu_p1410(
    environment_name: str | BuiltUpEnvironment,
    *,
    extent_m: float = DEFAULT_EXTENT_M,
    seed: int = 0,
    origin_lla: ArrayLike = DEFAULT_ORIGIN_LLA,
) -> FootprintSet:
    """The buildings of a seeded ITU-R P.1410 city, not yet extruded.

    A square of ``n x n`` cells of side ``pitch = 1000 / sqrt(beta)`` m, ``n =
    round(extent_m / pitch)``, centred on the frame origin; each cell holds one square
    building of width ``W = 1000 sqrt(alpha / beta)`` m at its centre, so the streets between
    buildings are ``S = pitch - W`` wide and the model edge is half a street beyond the outer
    walls. Over the ``n pitch`` square the built-up fraction is ``alpha`` and the density
    ``beta`` exactly. Heights are independent Rayleigh(``gamma``) draws (not truncated; floored
    at :data:`MIN_BUILDING_HEIGHT_M`), in row-major order from the south-west cell, from
    ``numpy.random.default_rng(seed)``.

    Parameters
    ----------
    environment_name : str or BuiltUpEnvironment
        A key of :data:`ENVIRONMENTS`.
    extent_m : float
        Side of the square area [m]; the model side is ``n pitch``, within half a pitch of it.
    seed : int
        Seed of the height draw (>= 0); the same seed gives the same buildings.
    origin_lla : (3,) float
        Frame origin: latitude [deg], longitude [deg], height [m] (default
        :data:`DEFAULT_ORIGIN_LLA`).

    Returns
    -------
    FootprintSet
        ``n^2`` square footprints on flat ground (every base 0 m) with their heights.

    Raises
    ------
    CityError
        (a ``ValueError``, one sentence) Unknown environment, an extent outside one pitch
        ... :data:`MAX_EXTENT_M`, a negative or non-integer seed, or a non-finite origin.
    """
    env = environment(environment_name)
    extent = _check_extent(extent_m, env)
    seed = _check_seed(seed)
    origin = check_origin(origin_lla, f"ITU-R P.1410 {env.name} city")
    pitch, width = env.pitch_m, env.building_width_m
    n = max(1, round(extent / pitch))
    side = n * pitch
    lo = -0.5 * side + 0.5 * (pitch - width) + pitch * np.arange(n)
    x0, y0 = np.meshgrid(lo, lo)  # row-major: rows south to north, west to east in a row
    x0, y0 = x0.reshape(-1), y0.reshape(-1)
    rng = np.random.default_rng(seed)
    heights = np.maximum(rng.rayleigh(scale=env.gamma_m, size=n * n), MIN_BUILDING_HEIGHT_M)
    report = LoadReport(
        loaded=n * n,
        heights_from_tag=n * n,  # every height is the model's own draw, none assumed
        notes=(
            f"alpha={env.alpha:g}, beta={env.beta_per_km2:g}/km^2, gamma={env.gamma_m:g} m; "
            f"W={width:.2f} m, S={env.street_width_m:.2f} m; heights drawn from "
            f"Rayleigh({env.gamma_m:g} m)",
        ),
    )
    return FootprintSet(
        footprints_enu_m=list(shapely.box(x0, y0, x0 + width, y0 + width)),
        heights_m=heights,
        base_m=np.zeros(n * n),
        origin_lla=origin,
        source=f"itu-p1410:{env.name} (seed {seed}, {n}x{n} buildings, {side:.1f} m square)",
        load_report=report,
    )
