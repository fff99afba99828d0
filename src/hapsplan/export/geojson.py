"""``plan.geojson``: a run's plan as an RFC 7946 GeoJSON FeatureCollection.

RFC 7946 [1]_ fixes the coordinate reference system to WGS 84 longitude, latitude (in that
order, decimal degrees) with an optional third coordinate, the height [m] (Sec. 3.1.1,
4); this module writes ellipsoidal heights there. Polygon exterior rings are closed and
counter-clockwise (Sec. 3.1.6). Non-finite numbers, which JSON cannot hold, are ``null``.

Features, each with a ``kind`` property:

``haps``
    One Point ``[lon, lat, alt_m]`` per HAPS of the best configuration of each count, with
    properties ``count``, ``index`` (1-based within the configuration), ``alt_m``,
    ``best`` (whether this is the chosen plan's count) and ``mean_crlb_m``.
``receiver``
    One Point ``[lon, lat, h]`` per receiver, with ``index`` and ``crlb_m_count_0``
    (satellites only), ``crlb_m_count_1`` ... one per count in the run's ``by_count``: the
    receiver's 3D CRLB [m] with that count's configuration.
``region_of_interest``
    The ROI polygon ``[lon, lat]``.
``feasible_region``
    The outline of the feasible HAPS region (its upper edge, at ``alt_max_m``) as a Polygon
    ``[lon, lat, alt_m]``, with ``alt_min_m``, ``alt_max_m``, ``min_elevation_deg`` and
    the region centre.

References
----------
.. [1] H. Butler, M. Daly, A. Doyle, S. Gillies, S. Hagen, T. Schaub, "The GeoJSON Format,"
   IETF RFC 7946, Aug. 2016.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike

from hapsplan.export.plan import Plan

__all__ = ["plan_geojson", "plan_geojson_text", "crlb_property"]


def crlb_property(count: int) -> str:
    """The receiver property holding the 3D CRLB [m] with ``count`` HAPS (0: satellites)."""
    return f"crlb_m_count_{int(count)}"


def _num(value: float) -> float | None:
    v = float(value)
    return v if math.isfinite(v) else None


def _ring(lonlat: ArrayLike) -> list[list[float]]:
    """A closed, counter-clockwise linear ring (RFC 7946 Sec. 3.1.6) of ``(M, 2|3)`` points."""
    pts = np.asarray(lonlat, dtype=float)
    if not bool(shapely.is_ccw(shapely.linearrings(pts[:, :2]))):
        pts = pts[::-1]
    ring = [[float(v) for v in p] for p in pts]
    if ring[0] != ring[-1]:
        ring.append(list(ring[0]))
    return ring


def _feature(geometry: dict[str, Any], properties: dict[str, Any]) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": properties}


def plan_geojson(plan: Plan) -> dict[str, Any]:
    """The GeoJSON FeatureCollection of a plan (see the module notes for its features).

    Parameters
    ----------
    plan : Plan
        The run's plan.

    Returns
    -------
    dict
        An RFC 7946 FeatureCollection, ready for :func:`json.dumps` (strict JSON).
    """
    features = []
    for count, lla in plan.haps_lla_by_count.items():
        for index, (lat, lon, alt) in enumerate(lla, 1):
            features.append(
                _feature(
                    {"type": "Point", "coordinates": [float(lon), float(lat), float(alt)]},
                    {
                        "kind": "haps",
                        "count": int(count),
                        "index": index,
                        "alt_m": float(alt),
                        "best": int(count) == plan.best_count,
                        "mean_crlb_m": _num(plan.mean_crlb_m_by_count[count]),
                    },
                )
            )
    counts = plan.counts
    for i, (lat, lon, h) in enumerate(plan.receivers_lla):
        props: dict[str, Any] = {"kind": "receiver", "index": i}
        props.update({crlb_property(c): _num(plan.crlb_m_by_count[c][i]) for c in counts})
        features.append(
            _feature({"type": "Point", "coordinates": [float(lon), float(lat), float(h)]}, props)
        )
    roi = plan.roi_lla[:, [1, 0]]
    features.append(
        _feature({"type": "Polygon", "coordinates": [_ring(roi)]}, {"kind": "region_of_interest"})
    )
    outline = plan.outline_lla[:, [1, 0, 2]]
    lat_c, lon_c, h_c = (float(v) for v in plan.region_center_lla)
    features.append(
        _feature(
            {"type": "Polygon", "coordinates": [_ring(outline)]},
            {
                "kind": "feasible_region",
                "alt_min_m": plan.alt_min_m,
                "alt_max_m": plan.alt_max_m,
                "min_elevation_deg": plan.min_elevation_deg,
                "center_lat_deg": lat_c,
                "center_lon_deg": lon_c,
                "center_height_m": h_c,
            },
        )
    )
    return {"type": "FeatureCollection", "features": features}


def plan_geojson_text(plan: Plan) -> str:
    """The text of ``plan.geojson``: strict JSON (no NaN or Infinity), newline-terminated."""
    return json.dumps(plan_geojson(plan), allow_nan=False) + "\n"
