"""Standard urban morphologies: the ITU-R P.1410 statistical built-up model as seeded cities.

ITU-R P.1410 [1]_ describes a built-up area by three numbers:

* ``alpha``: the ratio of the land area covered by buildings to the total land area [-];
* ``beta``: the mean number of buildings per unit area [km^-2];
* ``gamma``: the scale of the Rayleigh distribution of building heights [m], whose density
  is ``p(h) = h / gamma^2 * exp(-h^2 / (2 gamma^2))`` (mean ``gamma * sqrt(pi / 2)``).

The environments (:data:`ENVIRONMENTS`) and the seeded synthetic cities are a city loader,
:mod:`hapsplan.city.itu_p1410` (:meth:`hapsplan.city.City.itu_p1410`: a regular grid of
square buildings of width ``W = 1000 sqrt(alpha / beta)`` m on a pitch of
``1000 / sqrt(beta)`` m, Rayleigh(``gamma``) heights), re-exported here. This module is the
analysis on top of them; it

* builds a city (:func:`itu_p1410_city`, the same as :meth:`hapsplan.city.City.itu_p1410`);
* samples street receivers in it (:func:`street_receivers`);
* computes the LOS probability against elevation four ways: ray-traced on the city with the
  Embree engine (:func:`los_raytraced`), an independent exact 2D computation on the same
  footprints with shapely (:func:`los_footprints_exact`), the analytic model of ITU-R P.1410
  (:func:`p1410_los_probability`) and the sigmoid of Al-Hourani et al.
  (:func:`al_hourani_los_probability`); :func:`los_curves` returns all four as arrays.

Why the ray-traced and the analytic curves differ is explained in ``docs/morphology.md``
(section "Why the analytic model is optimistic").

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
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from hapsplan.city import City
from hapsplan.city.itu_p1410 import (
    DEFAULT_ORIGIN_LLA,
    ENVIRONMENTS,
    MAX_EXTENT_M,
    MIN_BUILDING_HEIGHT_M,
    BuiltUpEnvironment,
    environment,
    load_itu_p1410,
)
from hapsplan.receivers import DEFAULT_CLEARANCE_M, DEFAULT_HEIGHT_M, sample_street_receivers
from hapsplan.visibility import GRAZE_TOLERANCE_M

__all__ = [
    "BuiltUpEnvironment",
    "ENVIRONMENTS",
    "DEFAULT_ORIGIN_LLA",
    "MIN_BUILDING_HEIGHT_M",
    "MAX_EXTENT_M",
    "LosCurves",
    "LosSurvey",
    "environment",
    "load_itu_p1410",
    "itu_p1410_footprints",
    "itu_p1410_city",
    "street_receivers",
    "stratified_azimuths_deg",
    "los_raytraced",
    "los_footprints_exact",
    "p1410_los_probability",
    "al_hourani_los_probability",
    "los_curves",
    "los_survey",
]

#: Height above the receiver of the sources used for LOS-against-elevation rays [m]: any
#: height above the tallest roof gives the same answer.
_SOURCE_UP_M = 20_000.0
#: Elevations of the curves of :func:`los_survey`: 5 to 90 deg in 1 deg steps.
SURVEY_ELEVATIONS_DEG: tuple[float, ...] = tuple(float(e) for e in range(5, 91))
#: Elevations at which :func:`los_survey` checks the ray tracer against the footprints [deg].
CHECK_ELEVATIONS_DEG: tuple[float, ...] = (15.0, 30.0, 45.0, 60.0, 75.0)

#: The buildings of a seeded ITU-R P.1410 city, not yet extruded (the old name of
#: :func:`hapsplan.city.itu_p1410.load_itu_p1410`).
itu_p1410_footprints = load_itu_p1410


def itu_p1410_city(
    environment_name: str | BuiltUpEnvironment,
    *,
    extent_m: float = 1000.0,
    seed: int = 0,
    origin_lla: ArrayLike = DEFAULT_ORIGIN_LLA,
) -> City:
    """A seeded synthetic city of an ITU-R P.1410 environment.

    :meth:`hapsplan.city.City.itu_p1410`: the buildings of
    :func:`hapsplan.city.itu_p1410.load_itu_p1410`, extruded by
    :meth:`hapsplan.city.City.from_footprint_set` (the path of every 2.5D loader).

    Parameters
    ----------
    environment_name : str or BuiltUpEnvironment
        A key of :data:`ENVIRONMENTS`.
    extent_m : float
        Side of the square area [m] (see :func:`~hapsplan.city.itu_p1410.load_itu_p1410`).
    seed : int
        Seed of the height draw (>= 0); the same seed gives the same city.
    origin_lla : (3,) float
        Frame origin: latitude [deg], longitude [deg], height [m].

    Returns
    -------
    City
        A prismatic 2.5D city on flat ground, ``n^2`` buildings.

    Raises
    ------
    CityError
        Unknown environment, bad extent or seed (one sentence), or a bad origin.
    """
    return City.itu_p1410(environment_name, extent_m=extent_m, seed=seed, origin_lla=origin_lla)


def street_receivers(
    city: City,
    n: int,
    *,
    roi_half_width_m: float,
    seed: int | np.random.Generator = 0,
    height_m: float = DEFAULT_HEIGHT_M,
    clearance_m: float = DEFAULT_CLEARANCE_M,
) -> NDArray[np.float64]:
    """Seeded street receivers in a square at the centre of a city.

    Parameters
    ----------
    city : City
        City with footprints (e.g. from :func:`itu_p1410_city`).
    n : int
        Number of receivers.
    roi_half_width_m : float
        Half the side of the square region of interest about the frame origin [m].
    seed : int or Generator
        Seed (or generator) of the draw (:func:`hapsplan.receivers.sample_street_receivers`).
    height_m : float
        Antenna height above the ground [m] (1.5 m, a handheld).
    clearance_m : float
        Minimum distance from any footprint [m].

    Returns
    -------
    (n, 3) float
        Receivers, east/north/up [m], uniform over the street area of the square.
    """
    half = float(roi_half_width_m)
    roi = shapely.box(-half, -half, half, half)
    return sample_street_receivers(
        city, n, roi, clearance_m=clearance_m, height_m=height_m, margin_m=0.0, seed=seed
    )


def stratified_azimuths_deg(
    n_receivers: int, n_azimuths: int, seed: int | np.random.Generator = 0
) -> NDArray[np.float64]:
    """Azimuths uniform on the circle, stratified: ``(k + u_i) 360 / A`` per receiver ``i``.

    A fixed grid of azimuths would give the street-aligned directions (0, 90, 180, 270 deg on
    a P.1410 grid, along which a street ray never meets a wall) a weight ``4 / A`` instead
    of zero; a random offset ``u_i`` per receiver keeps the estimate unbiased.

    Parameters
    ----------
    n_receivers, n_azimuths : int
        Receivers ``N`` and azimuths per receiver ``A``.
    seed : int or Generator
        Seed (or generator) of the offsets.

    Returns
    -------
    (N, A) float
        Azimuths clockwise from north [deg], in [0, 360).
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    u = rng.random(n_receivers)
    return (np.arange(n_azimuths)[None, :] + u[:, None]) * (360.0 / n_azimuths)


def _rays(
    rx_enu_m: ArrayLike, azimuth_deg: ArrayLike, elevation_deg: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Receivers (N, 3), azimuths (N, A) [rad], elevations (E,) [rad], checked."""
    rx = np.asarray(rx_enu_m, dtype=np.float64).reshape(-1, 3)
    az = np.asarray(azimuth_deg, dtype=np.float64)
    az = np.broadcast_to(az if az.ndim == 2 else az.reshape(1, -1), (len(rx), az.shape[-1]))
    el = np.asarray(elevation_deg, dtype=np.float64).reshape(-1)
    if not (np.all(np.isfinite(rx)) and np.all(np.isfinite(az)) and np.all(np.isfinite(el))):
        raise ValueError("receivers, azimuths and elevations must be finite")
    if np.any(el <= 0.0) or np.any(el > 90.0):
        raise ValueError("elevations must lie in (0, 90] deg")
    return rx, np.radians(az), np.radians(el), el


def los_raytraced(
    city: City, rx_enu_m: ArrayLike, azimuth_deg: ArrayLike, elevation_deg: ArrayLike
) -> NDArray[np.bool_]:
    """LOS towards sky directions, ray-traced on the city mesh (:meth:`City.los_pairs`).

    Each ray ends at a source :data:`_SOURCE_UP_M` (20 km) above its receiver, above every
    roof, so the answer is that of a source at infinity in that direction.

    Parameters
    ----------
    city : City
        City model.
    rx_enu_m : (N, 3) float
        Receivers [m].
    azimuth_deg : (A,) or (N, A) float
        Azimuths clockwise from north [deg], shared or per receiver.
    elevation_deg : (E,) float
        Elevations in (0, 90] [deg].

    Returns
    -------
    (N, E, A) bool
        True = line of sight, with the grazing rule of :mod:`hapsplan.visibility`.
    """
    rx, az, el, _ = _rays(rx_enu_m, azimuth_deg, elevation_deg)
    n, a, e = len(rx), az.shape[1], len(el)
    ce, se = np.cos(el)[None, :, None], np.sin(el)[None, :, None]
    u = np.stack(
        np.broadcast_arrays(np.sin(az)[:, None, :] * ce, np.cos(az)[:, None, :] * ce, se), axis=-1
    )  # (N, E, A, 3)
    src = rx[:, None, None, :] + (_SOURCE_UP_M / se)[..., None] * u
    rr = np.broadcast_to(rx[:, None, None, :], src.shape)
    return city.los_pairs(rr.reshape(-1, 3), src.reshape(-1, 3)).reshape(n, e, a)


def los_footprints_exact(
    city: City,
    rx_enu_m: ArrayLike,
    azimuth_deg: ArrayLike,
    elevation_deg: ArrayLike,
    *,
    tolerance_m: float = GRAZE_TOLERANCE_M,
) -> NDArray[np.bool_]:
    """LOS towards sky directions from the 2.5D footprints, in float64, without the mesh.

    An independent reference for :func:`los_raytraced` on flat-ground prismatic cities.
    The horizontal trace of each ray is a segment from the receiver out to where the ray
    climbs above the tallest roof; shapely finds the footprints it crosses and the part of
    the segment inside each. A ray rises monotonically, so it passes through a building
    exactly when its height at the first point of that part (the point nearest the receiver)
    is below the roof. Footprints are eroded and roofs lowered by ``tolerance_m`` first, the
    grazing rule of :mod:`hapsplan.visibility`, so both answer the same question.

    Parameters
    ----------
    city : City
        City with footprints on flat ground (its ``base_m`` is the ground, 0 for P.1410
        cities), e.g. from :func:`itu_p1410_city`.
    rx_enu_m : (N, 3) float
        Receivers [m], outside every footprint.
    azimuth_deg : (A,) or (N, A) float
        Azimuths clockwise from north [deg].
    elevation_deg : (E,) float
        Elevations in (0, 90] [deg].
    tolerance_m : float
        Grazing tolerance [m].

    Returns
    -------
    (N, E, A) bool
        True = line of sight.
    """
    rx, az, el, _ = _rays(rx_enu_m, azimuth_deg, elevation_deg)
    n, a, e = len(rx), az.shape[1], len(el)
    base = np.asarray(city.base_m, dtype=np.float64)
    if len(base) and np.ptp(base) > 0.0:
        raise ValueError("los_footprints_exact needs a city on flat ground (one base height)")
    ground = float(base[0]) if len(base) else 0.0
    fps = shapely.buffer(
        np.asarray(city.footprints_enu_m, dtype=object), -tolerance_m, join_style="mitre"
    )
    parts, index = shapely.get_parts(fps, return_index=True)
    roof = ground + np.asarray(city.heights_m, dtype=np.float64)[index] - tolerance_m
    keep = (shapely.area(parts) > 0.0) & (roof > rx[:, 2].min())
    parts, roof = parts[keep], roof[keep]
    blocked = np.zeros(n * e * a, dtype=bool)
    if len(parts) == 0:
        return ~blocked.reshape(n, e, a)
    tan_el = np.tan(el)
    # Horizontal reach of each ray before it clears the tallest roof, plus 1 m [m].
    reach = np.maximum(roof.max() - rx[:, 2], 0.0)[:, None] / tan_el[None, :] + 1.0  # (N, E)
    dx = np.broadcast_to(np.sin(az)[:, None, :], (n, e, a))
    dy = np.broadcast_to(np.cos(az)[:, None, :], (n, e, a))
    x0 = np.broadcast_to(rx[:, None, None, 0], (n, e, a)).reshape(-1)
    y0 = np.broadcast_to(rx[:, None, None, 1], (n, e, a)).reshape(-1)
    z0 = np.broadcast_to(rx[:, None, None, 2], (n, e, a)).reshape(-1)
    t = np.broadcast_to(tan_el[None, :, None], (n, e, a)).reshape(-1)
    length = np.broadcast_to(reach[:, :, None], (n, e, a)).reshape(-1)
    x1 = x0 + length * dx.reshape(-1)
    y1 = y0 + length * dy.reshape(-1)
    lines = shapely.linestrings(np.stack([np.c_[x0, y0], np.c_[x1, y1]], axis=1))
    tree = shapely.STRtree(parts)
    ray, bld = tree.query(lines, predicate="intersects")
    if len(ray):
        inside = shapely.intersection(lines[ray], parts[bld])
        xy, pair = shapely.get_coordinates(inside, return_index=True)
        d = np.hypot(xy[:, 0] - x0[ray[pair]], xy[:, 1] - y0[ray[pair]])
        first = np.full(len(ray), np.inf)
        np.minimum.at(first, pair, d)
        hit = z0[ray] + first * t[ray] < roof[bld]
        blocked[ray[hit]] = True
    return ~blocked.reshape(n, e, a)


def p1410_los_probability(
    elevation_deg: ArrayLike,
    environment_name: str | BuiltUpEnvironment,
    *,
    rx_height_m: float = DEFAULT_HEIGHT_M,
    tx_height_m: float | None = None,
) -> NDArray[np.float64]:
    """Analytic LOS probability of ITU-R P.1410 [1]_ against elevation.

    Over a ground distance ``r`` [km] a ray crosses ``N = floor(r sqrt(alpha beta))``
    buildings, taken at the distances ``d_i = (i + 1/2) r / N`` from the transmitter,
    ``i = 0 ... N-1``. The ray's height there is ``h_i = h_tx - d_i (h_tx - h_rx) / r`` and
    the building is lower than that with the Rayleigh probability
    ``1 - exp(-h_i^2 / (2 gamma^2))``, so

        ``P_LOS = prod_i [1 - exp(-h_i^2 / (2 gamma^2))]``

    (also Al-Hourani et al. [2]_, with ``m + 1 = N``). For a transmitter at height
    ``h_tx`` and elevation ``theta``, ``r = (h_tx - h_rx) / tan(theta)``. Without ``h_tx``
    (a source far above the roofs: GNSS satellites, HAPS at 20 km), ``r -> inf``, the spacing
    ``r / N -> 1000 / sqrt(alpha beta)`` m and, counting buildings from the receiver,

        ``P_LOS = prod_{k >= 0} [1 - exp(-(h_rx + (k + 1/2) D tan(theta))^2 / (2 gamma^2))]``,
        ``D = 1000 / sqrt(alpha beta)`` m,

    evaluated until the factors equal 1 in double precision (ray heights above 9 gamma).

    Parameters
    ----------
    elevation_deg : (E,) float
        Elevations in (0, 90] [deg].
    environment_name : str or BuiltUpEnvironment
        A key of :data:`ENVIRONMENTS`.
    rx_height_m : float
        Receiver height above the ground [m].
    tx_height_m : float, optional
        Transmitter height above the ground [m], > ``rx_height_m``; None = far above.

    Returns
    -------
    (E,) float
        LOS probability [-].
    """
    env = environment(environment_name)
    el = np.asarray(elevation_deg, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(el)) or np.any(el <= 0.0) or np.any(el > 90.0):
        raise ValueError("elevations must lie in (0, 90] deg")
    gamma = env.gamma_m
    tan_el = np.tan(np.radians(el))
    if tx_height_m is None:
        spacing = env.crossing_spacing_m
        n_terms = np.ceil(np.maximum(9.0 * gamma - rx_height_m, 0.0) / (spacing * tan_el)) + 1
        k = np.arange(int(n_terms.max()))[None, :]
        h = rx_height_m + (k + 0.5) * spacing * tan_el[:, None]
    else:
        if not tx_height_m > rx_height_m:
            raise ValueError("tx_height_m must be above rx_height_m")
        r_km = (tx_height_m - rx_height_m) / tan_el / 1000.0
        n_b = np.floor(r_km * math.sqrt(env.alpha * env.beta_per_km2))
        i = np.arange(max(int(n_b.max()), 1))[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = (i + 0.5) / n_b[:, None]  # d_i / r
        h = np.where(i < n_b[:, None], tx_height_m - frac * (tx_height_m - rx_height_m), np.inf)
    return np.prod(-np.expm1(-(h**2) / (2.0 * gamma**2)), axis=1)


def al_hourani_los_probability(
    elevation_deg: ArrayLike, environment_name: str | BuiltUpEnvironment
) -> NDArray[np.float64]:
    """The fitted LOS sigmoid of Al-Hourani et al. [2]_.

    ``P_LOS(theta) = 1 / (1 + a exp(-b (theta - a)))``, theta in degrees, with the (a, b)
    of :data:`ENVIRONMENTS`.

    Parameters
    ----------
    elevation_deg : (E,) float
        Elevations [deg].
    environment_name : str or BuiltUpEnvironment
        A key of :data:`ENVIRONMENTS`.

    Returns
    -------
    (E,) float
        LOS probability [-].
    """
    env = environment(environment_name)
    theta = np.asarray(elevation_deg, dtype=np.float64)
    a, b = env.sigmoid_a, env.sigmoid_b
    return 1.0 / (1.0 + a * np.exp(-b * (theta - a)))


@dataclass(frozen=True)
class LosCurves:
    """LOS probability against elevation of one environment, four ways.

    Attributes
    ----------
    environment : str
        Environment name.
    elevation_deg : (E,) float
        Elevations [deg].
    raytraced : (E,) float
        Fraction of LOS rays, Embree on the synthetic city (:func:`los_raytraced`).
    footprints_exact : (E,) float
        The same from the footprints (:func:`los_footprints_exact`).
    p1410 : (E,) float
        ITU-R P.1410 analytic model, source far above the roofs.
    al_hourani : (E,) float
        Al-Hourani et al. sigmoid.
    n_rays_per_elevation : int
        Rays behind each ray-traced value (receivers x azimuths).
    rays_disagreeing : int
        Rays (over all elevations) on which the two ray computations differ.
    """

    environment: str
    elevation_deg: NDArray[np.float64]
    raytraced: NDArray[np.float64]
    footprints_exact: NDArray[np.float64]
    p1410: NDArray[np.float64]
    al_hourani: NDArray[np.float64]
    n_rays_per_elevation: int
    rays_disagreeing: int


def _seeded_rays(
    env: BuiltUpEnvironment,
    seed: int,
    extent_m: float,
    n_receivers: int,
    n_azimuths: int,
    roi_half_width_m: float,
    rx_height_m: float,
    origin_lla: ArrayLike,
) -> tuple[City, NDArray[np.float64], NDArray[np.float64]]:
    """The city of ``seed``, its street receivers (N, 3) [m] and their azimuths (N, A) [deg]."""
    city = itu_p1410_city(env, extent_m=extent_m, seed=seed, origin_lla=origin_lla)
    # Independent streams for the receivers and the azimuths (the city uses ``seed`` itself).
    rx_rng, az_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    rx = street_receivers(
        city, n_receivers, roi_half_width_m=roi_half_width_m, seed=rx_rng, height_m=rx_height_m
    )
    return city, rx, stratified_azimuths_deg(n_receivers, n_azimuths, seed=az_rng)


def los_curves(
    environment_name: str | BuiltUpEnvironment,
    elevation_deg: ArrayLike,
    *,
    extent_m: float = 2000.0,
    seed: int = 0,
    n_receivers: int = 200,
    n_azimuths: int = 72,
    roi_half_width_m: float = 200.0,
    rx_height_m: float = DEFAULT_HEIGHT_M,
    origin_lla: ArrayLike = DEFAULT_ORIGIN_LLA,
) -> LosCurves:
    """Ray-traced, exact-footprint, P.1410 analytic and sigmoid LOS curves of an environment.

    Street receivers are drawn in a central square of half-side ``roi_half_width_m``; each
    looks at ``n_azimuths`` stratified azimuths (:func:`stratified_azimuths_deg`) at every
    elevation. The city must reach far enough beyond the square that rays leaving it are
    above the tallest roofs; with the defaults (2 km square, 200 m region) a ray at 15 deg
    leaves the city 216 m up, above all but 1 in 10,000 high-rise buildings.

    Parameters
    ----------
    environment_name : str or BuiltUpEnvironment
        A key of :data:`ENVIRONMENTS`.
    elevation_deg : (E,) float
        Elevations in (0, 90] [deg].
    extent_m, seed, origin_lla
        City (:func:`itu_p1410_city`); receivers and azimuths come from two streams spawned
        from ``numpy.random.SeedSequence(seed)``.
    n_receivers, n_azimuths : int
        Receivers and azimuths per receiver.
    roi_half_width_m : float
        Half-side of the receiver square [m].
    rx_height_m : float
        Receiver antenna height [m].

    Returns
    -------
    LosCurves
    """
    env = environment(environment_name)
    el = np.asarray(elevation_deg, dtype=np.float64).reshape(-1)
    city, rx, az = _seeded_rays(
        env, seed, extent_m, n_receivers, n_azimuths, roi_half_width_m, rx_height_m, origin_lla
    )
    ray = los_raytraced(city, rx, az, el)
    exact = los_footprints_exact(city, rx, az, el)
    return LosCurves(
        environment=env.name,
        elevation_deg=el,
        raytraced=ray.mean(axis=(0, 2)),
        footprints_exact=exact.mean(axis=(0, 2)),
        p1410=p1410_los_probability(el, env, rx_height_m=rx_height_m),
        al_hourani=al_hourani_los_probability(el, env),
        n_rays_per_elevation=n_receivers * n_azimuths,
        rays_disagreeing=int(np.count_nonzero(ray != exact)),
    )


@dataclass(frozen=True)
class LosSurvey:
    """LOS probability against elevation of one environment over several seeded cities.

    The ray-traced curve on a fine elevation grid, and at a few check elevations both ray
    computations (:func:`los_raytraced`, :func:`los_footprints_exact`); the analytic curves
    on the fine grid. Row ``s`` of every per-seed array is the city, receivers and azimuths
    :func:`los_curves` draws for ``seeds[s]``.

    Attributes
    ----------
    environment : str
        Environment name.
    seeds : tuple of int
        Seeds of the cities, (S,).
    elevation_deg : (E,) float
        Fine elevation grid [deg].
    raytraced : (S, E) float
        Fraction of LOS rays per city, Embree.
    check_elevation_deg : (C,) float
        Check elevations [deg].
    check_raytraced, check_exact : (S, C) float
        Fraction of LOS rays per city at the check elevations, Embree and from the footprints.
    p1410, al_hourani : (E,) float
        ITU-R P.1410 analytic model (source far above the roofs) and Al-Hourani et al. sigmoid.
    n_rays_per_elevation : int
        Rays behind each per-city value (receivers x azimuths).
    rays_disagreeing : int
        Rays (over all cities and check elevations) on which the two ray computations differ.
    """

    environment: str
    seeds: tuple[int, ...]
    elevation_deg: NDArray[np.float64]
    raytraced: NDArray[np.float64]
    check_elevation_deg: NDArray[np.float64]
    check_raytraced: NDArray[np.float64]
    check_exact: NDArray[np.float64]
    p1410: NDArray[np.float64]
    al_hourani: NDArray[np.float64]
    n_rays_per_elevation: int
    rays_disagreeing: int


def los_survey(
    environment_name: str | BuiltUpEnvironment,
    *,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    elevation_deg: ArrayLike = SURVEY_ELEVATIONS_DEG,
    check_elevation_deg: ArrayLike = CHECK_ELEVATIONS_DEG,
    extent_m: float = 3000.0,
    n_receivers: int = 200,
    n_azimuths: int = 72,
    roi_half_width_m: float = 300.0,
    rx_height_m: float = DEFAULT_HEIGHT_M,
    origin_lla: ArrayLike = DEFAULT_ORIGIN_LLA,
) -> LosSurvey:
    """Ray-traced LOS against elevation over seeded cities, checked by the footprints.

    The data of ``docs/morphology.md`` Sec. 4 and of
    :func:`hapsplan.report.morphology.fig_los_vs_elevation`. The exact-footprint computation
    is the slow one, so it runs at the check elevations only; at those the two ray
    computations are compared ray by ray.

    Parameters
    ----------
    environment_name : str or BuiltUpEnvironment
        A key of :data:`ENVIRONMENTS`.
    seeds : sequence of int
        One city (and its receivers and azimuths, as in :func:`los_curves`) per seed.
    elevation_deg : (E,) float
        Elevations of the ray-traced and analytic curves, in (0, 90] [deg].
    check_elevation_deg : (C,) float
        Elevations of the two-way check, in (0, 90] [deg].
    extent_m, n_receivers, n_azimuths, roi_half_width_m, rx_height_m, origin_lla
        As in :func:`los_curves`, with a 3 km city and a 600 m receiver square by default:
        a ray leaving the square at elevation ``theta`` is ``1200 tan(theta)`` m up where it
        leaves the city, above all but 1 in 10,000 high-rise roofs from 10 deg up and 1 in 10
        at 5 deg, where the curve of that environment is slightly optimistic.

    Returns
    -------
    LosSurvey
    """
    env = environment(environment_name)
    el = np.asarray(elevation_deg, dtype=np.float64).reshape(-1)
    check = np.asarray(check_elevation_deg, dtype=np.float64).reshape(-1)
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("los_survey needs at least one seed")
    fine, ray_check, exact_check, disagree = [], [], [], 0
    for seed in seeds:
        city, rx, az = _seeded_rays(
            env, seed, extent_m, n_receivers, n_azimuths, roi_half_width_m, rx_height_m, origin_lla
        )
        fine.append(los_raytraced(city, rx, az, el).mean(axis=(0, 2)))
        ray = los_raytraced(city, rx, az, check)
        exact = los_footprints_exact(city, rx, az, check)
        ray_check.append(ray.mean(axis=(0, 2)))
        exact_check.append(exact.mean(axis=(0, 2)))
        disagree += int(np.count_nonzero(ray != exact))
    return LosSurvey(
        environment=env.name,
        seeds=seeds,
        elevation_deg=el,
        raytraced=np.array(fine),
        check_elevation_deg=check,
        check_raytraced=np.array(ray_check),
        check_exact=np.array(exact_check),
        p1410=p1410_los_probability(el, env, rx_height_m=rx_height_m),
        al_hourani=al_hourani_los_probability(el, env),
        n_rays_per_elevation=n_receivers * n_azimuths,
        rays_disagreeing=disagree,
    )
