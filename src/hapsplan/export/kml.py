"""``plan.kml``: a run's plan as KML 2.2 for virtual globes, written with simplekml.

The document (OGC KML 2.2 [1]_) has

* a folder ``Region`` with the region of interest (a polygon on the ground) and the
  outline of the feasible HAPS region at its upper altitude ``alt_max_m``;
* one folder per HAPS count, ``Satellites only`` (count 0) first: the count's best HAPS as
  placemarks extruded to their altitude (``altitudeMode`` absolute, a line down to the
  ground), and its receivers coloured by their 3D CRLB with that configuration. Only the
  chosen plan's folder is visible when the file opens.

Receiver colours follow the 5-class RdYlGn scheme of ColorBrewer [2]_ on a scale relative
to the threshold tau, stated in :data:`COLOUR_SCALE` and in the document's description:
up to tau/2, tau/2 to tau, tau to 1.5 tau, 1.5 tau to 2 tau, above 2 tau; grey for an
unobservable receiver (unbounded CRLB). Receivers are clamped to the ground.

Heights: KML's absolute altitude is above mean sea level, while hapsplan's heights are above
the WGS-84 ellipsoid; the two differ by the geoid undulation (tens of metres; about -33 m
in New York), which this file does not correct, so a HAPS shows that much off in height.

The document is written compactly, without indentation (simplekml's ``kml(format=False)``
behind an XML declaration): pretty-printing it through ``xml.dom.minidom`` took about twice
as long as building it, for a file that virtual globes read the same either way.

References
----------
.. [1] Open Geospatial Consortium, "OGC KML," version 2.2.0, OGC 07-147r2, 2008.
.. [2] M. Harrower, C. A. Brewer, "ColorBrewer.org: an online tool for selecting colour
   schemes for maps," *The Cartographic Journal*, vol. 40, no. 1, pp. 27-37, 2003.
"""

from __future__ import annotations

import math

import simplekml

from hapsplan._format import number_text
from hapsplan.export.plan import Plan

__all__ = ["COLOUR_SCALE", "UNBOUNDED_COLOUR", "crlb_class", "plan_kml_text"]

#: The first line of ``plan.kml``.
_XML_DECLARATION = '<?xml version="1.0" encoding="UTF-8"?>\n'

#: Receiver colour classes: (upper bound as a multiple of tau, RGB hex, label).
COLOUR_SCALE: tuple[tuple[float, str, str], ...] = (
    (0.5, "1a9850", "at most tau/2"),
    (1.0, "91cf60", "tau/2 to tau"),
    (1.5, "fee08b", "tau to 1.5 tau"),
    (2.0, "fc8d59", "1.5 tau to 2 tau"),
    (math.inf, "d73027", "above 2 tau"),
)
#: RGB hex of an unobservable receiver (unbounded CRLB).
UNBOUNDED_COLOUR = "808080"


def crlb_class(crlb_m: float, threshold_m: float) -> int:
    """Index into :data:`COLOUR_SCALE` of a 3D CRLB [m]; ``-1`` when unbounded."""
    if not math.isfinite(crlb_m):
        return -1
    for i, (upper, _, _) in enumerate(COLOUR_SCALE):
        if crlb_m <= upper * threshold_m:
            return i
    return len(COLOUR_SCALE) - 1  # pragma: no cover - the last class has no upper bound


def _closed(ring: list[tuple[float, ...]]) -> list[tuple[float, ...]]:
    """A ring whose last point repeats the first (KML 2.2 LinearRing)."""
    return ring if ring[0] == ring[-1] else [*ring, ring[0]]


def _kml_colour(rgb: str) -> str:
    """KML's ``aabbggrr`` of an opaque ``rrggbb``."""
    return f"ff{rgb[4:6]}{rgb[2:4]}{rgb[0:2]}"


def _scale_text(threshold_m: float) -> str:
    """The colour scale in words, with the class limits in metres for this threshold."""
    parts, lower = [], None
    for upper, rgb, label in COLOUR_SCALE:
        hi = number_text(upper * threshold_m, 1)
        if lower is None:
            span = f"up to {hi} m"
        elif math.isfinite(upper):
            span = f"{lower}-{hi} m"
        else:
            span = f"above {lower} m"
        parts.append(f"{span} ({label}) #{rgb}")
        lower = hi
    return (
        f"Receivers coloured by 3D CRLB, tau = {number_text(threshold_m, 1, ' m')}: "
        + "; ".join(parts)
        + f"; unobservable #{UNBOUNDED_COLOUR}."
    )


def plan_kml_text(plan: Plan) -> str:
    """The text of ``plan.kml`` (see the module notes for its layout).

    Parameters
    ----------
    plan : Plan
        The run's plan.

    Returns
    -------
    str
        A KML 2.2 document.
    """
    scale = _scale_text(plan.threshold_m)
    kml = simplekml.Kml(name="hapsplan plan")
    kml.document.description = (
        f"{scale} HAPS altitudes are ellipsoidal heights shown as absolute altitudes "
        "(not corrected for the geoid)."
    )
    styles = {}
    for i, (_, rgb, _) in enumerate((*COLOUR_SCALE, (0.0, UNBOUNDED_COLOUR, ""))):
        style = simplekml.Style()
        style.iconstyle.color = _kml_colour(rgb)
        style.iconstyle.scale = 0.6
        style.labelstyle.scale = 0.0
        styles[i if i < len(COLOUR_SCALE) else -1] = style

    region = kml.newfolder(name="Region")
    roi = region.newpolygon(
        name="Region of interest",
        outerboundaryis=_closed([(float(lon), float(lat)) for lat, lon in plan.roi_lla]),
    )
    roi.altitudemode = simplekml.AltitudeMode.clamptoground
    roi.style.polystyle.fill = 0
    roi.style.linestyle.width = 2
    ring = [(float(lon), float(lat), float(h)) for lat, lon, h in plan.outline_lla]
    outline = region.newlinestring(name="Feasible HAPS region (upper edge)", coords=_closed(ring))
    outline.altitudemode = simplekml.AltitudeMode.absolute
    outline.description = (
        f"Altitude {number_text(plan.alt_min_m, 0)}-{number_text(plan.alt_max_m, 0)} m, "
        f"elevation at least {number_text(plan.min_elevation_deg, 1)} deg from the region "
        "centre; the outline is the region's edge at its highest altitude."
    )

    for count in plan.counts:
        mean = number_text(plan.mean_crlb_m_by_count[count], 2, " m")
        chosen = count == plan.best_count
        name = "Satellites only" if count == 0 else f"{count} HAPS"
        folder = kml.newfolder(name=name + (" (chosen plan)" if chosen else ""))
        folder.description = f"Mean 3D CRLB {mean}. {scale}"
        folder.visibility = 1 if chosen else 0
        for index, (lat, lon, alt) in enumerate(plan.haps_lla_by_count.get(count, ()), 1):
            point = folder.newpoint(
                name=f"HAPS {index} of {count}",
                coords=[(float(lon), float(lat), float(alt))],
            )
            point.altitudemode = simplekml.AltitudeMode.absolute
            point.extrude = 1
            point.visibility = folder.visibility
            point.description = (
                f"{number_text(lat, 6)} deg, {number_text(lon, 6)} deg, "
                f"altitude {number_text(alt, 1)} m (ellipsoidal)"
            )
        receivers = folder.newfolder(name="Receivers")
        receivers.visibility = folder.visibility
        crlb = plan.crlb_m_by_count[count]
        for i, ((lat, lon, _), value) in enumerate(zip(plan.receivers_lla, crlb, strict=True)):
            point = receivers.newpoint(name=f"receiver {i}", coords=[(float(lon), float(lat))])
            point.altitudemode = simplekml.AltitudeMode.clamptoground
            point.style = styles[crlb_class(float(value), plan.threshold_m)]
            point.visibility = folder.visibility
            point.description = f"3D CRLB {number_text(value, 2, ' m')}"
    return _XML_DECLARATION + kml.kml(format=False) + "\n"
