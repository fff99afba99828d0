"""The embedded default city: Lower Manhattan around Wall Street (NYC OTI footprints).

The file ships in ``hapsplan/data/city`` with its attribution (``ATTRIBUTION.md`` there).
"""

from __future__ import annotations

from dataclasses import replace
from importlib import resources

from numpy.typing import ArrayLike

from hapsplan.city.geojson import load_geojson
from hapsplan.city.records import FootprintSet

__all__ = ["WALL_STREET_GEOJSON", "load_wall_street"]

#: File name of the shipped Lower Manhattan model in ``hapsplan/data/city``.
WALL_STREET_GEOJSON = "lower_manhattan_nyc_oti_footprints_tall.geojson"


def load_wall_street(origin_lla: ArrayLike | None = None) -> FootprintSet:
    """The shipped Lower Manhattan model: the 650 tallest NYC OTI footprints.

    Heights are ``height_roof`` [ft -> m] above ``ground_elevation`` [ft -> m, NAVD88].
    Buildings under about 17 m are missing (see ``hapsplan/data/city/ATTRIBUTION.md``).

    Parameters
    ----------
    origin_lla : (3,) float, optional
        ENU frame origin; default the centre of the model's lon/lat bounding box at 0 m.

    Returns
    -------
    FootprintSet
        With a ``source`` that names the embedded data, not the install location.
    """
    ref = resources.files("hapsplan") / "data" / "city" / WALL_STREET_GEOJSON
    with resources.as_file(ref) as path:
        footprints = load_geojson(path, origin_lla)
    source = (
        f"embedded Wall Street model: {WALL_STREET_GEOJSON} "
        f"(NYC OTI / NYC Open Data, {footprints.load_report.loaded} buildings)"
    )
    return replace(footprints, source=source)
