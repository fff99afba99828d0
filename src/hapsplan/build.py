"""From a validated configuration to the parts of a scenario.

:mod:`hapsplan.config` is the schema alone (what a TOML file may say); this module turns
a :class:`~hapsplan.config.RunConfig` into physics objects: the city, the constellation at
its epochs, the region of interest, the receivers, the HAPS region and the error models.
:func:`scenario_parts` returns them as the keyword arguments of
:class:`hapsplan.scenario.Scenario`, which assembles them in
:meth:`~hapsplan.scenario.Scenario.from_config`. This module imports only the schema and
the physics modules, so the data-model layer has no cycle (``docs/design.md``, "Layers").
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan import orbits, receivers
from hapsplan.city import City, is_cityjson
from hapsplan.city.terrain import load_dem
from hapsplan.config import (
    ITU_P1410_PREFIX,
    CityConfig,
    ConfigError,
    ErrorModelConfig,
    HapsConfig,
    LinkModelsConfig,
    OrbitsConfig,
    ReceiversConfig,
    RunConfig,
)
from hapsplan.errors import Gaussian, GaussianMixture, LinkErrorModels
from hapsplan.region import HapsRegion

__all__ = [
    "city_format",
    "error_model",
    "haps_region",
    "link_error_models",
    "load_city",
    "load_city_file",
    "load_orbits",
    "region_of_interest_lla",
    "scenario_parts",
    "street_receivers",
]


def load_city(cc: CityConfig) -> City:
    """Load the :class:`hapsplan.city.City` a ``[city]`` section names, on its terrain.

    The city file (:func:`load_city_file`), standing on the ``terrain`` DEM when one is
    given (:meth:`hapsplan.city.City.on_terrain`); the DEM is read over the city's extent
    and 200 m beyond it.

    Raises
    ------
    ConfigError
        For a mesh or Mitsuba scene without ``origin_lla``.
    CityError
        For a terrain file that cannot be read or does not reach under every building.
    """
    city = load_city_file(cc)
    if cc.terrain is None:
        return city
    b = city.bounds_enu_m
    box = (b[0, 0] - 200.0, b[0, 1] - 200.0, b[1, 0] + 200.0, b[1, 1] + 200.0)
    return city.on_terrain(load_dem(cc.terrain, city.origin_lla, bounds_enu_m=box))


def load_city_file(cc: CityConfig) -> City:
    """Load the :class:`hapsplan.city.City` a ``[city]`` section's ``source`` names.

    Parameters
    ----------
    cc : CityConfig
        The ``[city]`` section; no ``source`` means the embedded Wall Street model, and
        ``"itu-p1410:<environment>"`` a seeded synthetic city
        (:meth:`hapsplan.city.City.itu_p1410` with ``seed``, ``extent_m`` and ``origin_lla``
        when given).

    Returns
    -------
    City

    Raises
    ------
    ConfigError
        For a mesh or Mitsuba scene without ``origin_lla``.
    """
    if cc.source is None:
        return City.wall_street()
    if isinstance(cc.source, str):  # "itu-p1410:<environment>", checked by the schema
        given = {"seed": cc.seed, "extent_m": cc.extent_m, "origin_lla": cc.origin_lla}
        return City.itu_p1410(
            cc.source.removeprefix(ITU_P1410_PREFIX),
            **{key: value for key, value in given.items() if value is not None},
        )
    fmt = cc.format if cc.format != "auto" else city_format(cc.source)
    origin = None if cc.origin_lla is None else list(cc.origin_lla)
    if fmt == "geojson":
        return City.from_geojson(
            cc.source,
            origin,
            height_property=cc.height_property,
            ground_property=cc.ground_property,
            units=cc.height_units,
            **_height_rule(cc),
        )
    if fmt == "osm":
        return City.from_osm(cc.source, origin, **_height_rule(cc))
    if fmt == "cityjson":
        return City.from_cityjson(cc.source, origin, crs=cc.crs)
    if origin is None:
        raise ConfigError(f"city.origin_lla is required for the {fmt} city {cc.source}.")
    if fmt == "mitsuba":
        return City.from_mitsuba(cc.source, origin)
    return City.from_mesh(cc.source, origin)


def _height_rule(cc: CityConfig) -> dict[str, Any]:
    """The height-chain arguments of the OSM and GeoJSON loaders (``docs/city.md``, s. 3)."""
    return {
        "metres_per_level": cc.metres_per_level,
        "default_height_m": cc.default_height_m,
        "levels_by_type": None if cc.default_height_by_type else {},
    }


#: City file suffixes and the format each means (``city.format = "auto"``).
CITY_SUFFIXES = {".geojson": "geojson", ".json": "geojson", ".osm": "osm", ".xml": "mitsuba"}
#: Mesh suffixes trimesh reads.
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf", ".dxf")
_ACCEPTED = (
    "GeoJSON (.geojson, .json), CityJSON (.json, .city.json), OpenStreetMap XML (.osm), "
    "a Mitsuba scene (.xml) or a mesh "
    f"({', '.join(MESH_SUFFIXES)})"
)


def city_format(path: Path) -> str:
    """The format of a city file for ``city.format = "auto"``: by suffix, else by content.

    A known suffix (:data:`CITY_SUFFIXES`, :data:`MESH_SUFFIXES`) decides, except that a
    ``.json`` file whose first 4 kB say ``"type": "CityJSON"`` is CityJSON. A file with any
    other suffix is recognised by its first bytes: a JSON object whose ``type`` is
    ``FeatureCollection`` or ``Feature`` is GeoJSON, ``CityJSON`` is CityJSON, XML with an
    ``<osm`` root is OpenStreetMap, with a ``<scene`` root a Mitsuba scene.

    Raises
    ------
    ConfigError
        When neither suffix nor content names a format; the sentence lists the accepted
        types.
    """
    suffix = path.suffix.lower()
    if suffix == ".json" and is_cityjson(path):
        return "cityjson"
    if suffix in CITY_SUFFIXES:
        return CITY_SUFFIXES[suffix]
    if suffix in MESH_SUFFIXES:
        return "mesh"
    try:
        with Path(path).open("rb") as fh:
            head = fh.read(4096).decode("utf-8", errors="replace").lstrip("\ufeff \t\r\n")
    except OSError as exc:
        raise ConfigError(f"city file {path} cannot be read ({exc.strerror}).") from None
    if head.startswith("{") and re.search(r'"type"\s*:\s*"(FeatureCollection|Feature)"', head):
        return "geojson"
    if head.startswith("{") and is_cityjson(path):
        return "cityjson"
    if head.startswith("<"):
        root = re.search(r"<(?![?!])([A-Za-z_][\w.-]*)", head)
        if root and root.group(1) == "osm":
            return "osm"
        if root and root.group(1) == "scene":
            return "mitsuba"
    raise ConfigError(
        f"city file {path} is of no type hapsplan reads: the accepted types are {_ACCEPTED}; "
        "set city.format if the suffix misleads."
    )


def load_orbits(oc: OrbitsConfig) -> orbits.Constellation:
    """Load the constellation an ``[orbits]`` section names (not yet at any epoch)."""
    if oc.source == "tle" and oc.path is None:
        return orbits.default_constellation()
    return orbits.load_constellation(oc.source, oc.path, systems=oc.systems)


def error_model(ec: ErrorModelConfig) -> Gaussian | GaussianMixture:
    """The :mod:`hapsplan.errors` model of one ``[errors.*.los]`` or ``.nlos`` section."""
    if ec.kind == "gaussian":
        return Gaussian(ec.sigma_m)
    return GaussianMixture(tuple(ec.means_m), tuple(ec.sigmas_m), tuple(ec.weights))


def link_error_models(lc: LinkModelsConfig) -> LinkErrorModels:
    """The LOS and NLOS error models of one source type (satellites or HAPS)."""
    return LinkErrorModels(error_model(lc.los), error_model(lc.nlos))


def region_of_interest_lla(cc: CityConfig, city: City) -> NDArray[np.float64]:
    """The ROI vertices (lat [deg], lon [deg]), (V, 2), a ``[city]`` section gives.

    ``roi_lla`` when set; else the Wall Street corridor for the embedded model, else the
    model's interior less ``margin_m`` (:func:`hapsplan.receivers.interior_roi_lla`).
    """
    if cc.roi_lla is not None:
        return np.asarray(cc.roi_lla, dtype=float)
    if cc.source is None:
        return np.asarray(receivers.WALL_STREET_ROI_LLA, dtype=float)
    return receivers.interior_roi_lla(city, cc.margin_m)


def street_receivers(
    rc: ReceiversConfig, city: City, roi_enu, margin_m: float
) -> tuple[NDArray[np.float64], str]:
    """The receivers a ``[receivers]`` section asks for, in the city frame.

    Parameters
    ----------
    rc : ReceiversConfig
        The ``[receivers]`` section (a CSV file, or street sampling with its seed).
    city : City
        The city the receivers stand in.
    roi_enu : shapely.Polygon
        The region of interest in the city frame [m].
    margin_m : float
        Least distance from the ROI to the model's edge [m].

    Returns
    -------
    receivers_enu_m : (N, 3) float
        Antenna positions in the city ENU frame [m].
    source : str
        Where they came from, for the provenance.
    """
    if rc.csv is not None:
        placed = receivers.place_csv_receivers(
            rc.csv, city, height_reference=rc.height_reference, on_invalid=rc.on_invalid
        )
        source = f"csv:{rc.csv} (heights above the {rc.height_reference})"
        if placed.dropped:
            source += f", {placed.dropped} dropped as invalid, the first: {placed.first_dropped}"
        return placed.rx_enu_m, source
    rx_enu = receivers.sample_street_receivers(
        city,
        rc.count,
        roi_enu,
        clearance_m=rc.clearance_m,
        height_m=rc.height_m,
        margin_m=margin_m,
        seed=rc.seed,
    )
    return rx_enu, f"sampled: {rc.count} street points, seed {rc.seed}"


def haps_region(hc: HapsConfig, center_lla: ArrayLike) -> HapsRegion:
    """The feasible HAPS region (paper Section II) of a ``[haps]`` section about ``p_c``."""
    return HapsRegion(
        center_lla=np.asarray(center_lla, dtype=float),
        alt_min_m=hc.alt_min_m,
        alt_max_m=hc.alt_max_m,
        min_elevation_deg=hc.min_elevation_deg,
    )


def scenario_parts(
    config: RunConfig,
    *,
    city: City | None = None,
    constellation: orbits.Constellation | None = None,
) -> dict[str, Any]:
    """The keyword arguments of :class:`hapsplan.scenario.Scenario` a configuration describes.

    Parameters
    ----------
    config : RunConfig
        The validated configuration.
    city : City, optional
        The city ``config.city`` names, already loaded (:func:`load_city`); a sweep worker
        passes the one it keeps, so its mesh and Embree scene are built once per worker.
    constellation : Constellation, optional
        The orbits ``config.orbits`` names, already loaded (:func:`load_orbits`).

    Returns
    -------
    dict
        ``city``, ``receivers_enu_m``, ``satellites``, ``region``, ``satellite_errors``,
        ``haps_errors``, ``elevation_mask_deg``, ``time_aggregate``, ``clock_per_system``,
        ``haps_time_reference`` and ``provenance``.
    """
    cc = config.city
    city = load_city(cc) if city is None else city
    roi_lla = region_of_interest_lla(cc, city)
    roi_enu = receivers.roi_polygon_enu(roi_lla, city.origin_lla)
    center_lla = receivers.region_center_lla(roi_lla, city.origin_lla)
    rx_enu, rx_source = street_receivers(config.receivers, city, roi_enu, cc.margin_m)

    oc = config.orbits
    constellation = load_orbits(oc) if constellation is None else constellation
    epochs = oc.resolved_epochs_utc(orbits.DEFAULT_EPOCH_UTC)
    sat_sets = tuple(s.select(oc.systems) for s in constellation.at_many(epochs))

    ec = config.errors
    return {
        "city": city,
        "receivers_enu_m": rx_enu,
        "satellites": sat_sets,
        "region": haps_region(config.haps, center_lla),
        "satellite_errors": link_error_models(ec.satellite),
        "haps_errors": link_error_models(ec.haps),
        "elevation_mask_deg": oc.elevation_mask_deg,
        "time_aggregate": oc.time_aggregate,
        "clock_per_system": oc.clock_per_system,
        "haps_time_reference": (
            "own" if config.haps.time_reference == "own" else config.haps.time_reference.upper()
        ),
        "provenance": {
            "city": city.source,
            "receivers": rx_source,
            "orbits": constellation.source,
            "systems": list(oc.systems),
            "epochs_utc": [e.isoformat() for e in epochs],
            "roi_lla": roi_lla.tolist(),
        },
    }
