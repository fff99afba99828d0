"""Street receivers: the region of interest (ROI), seeded sampling and CSV input/output.

The paper places ``N_r`` receivers at random on the streets of the "Wall Street area" and
keeps them "well within the interior of the model" to avoid edge effects (missing
buildings beyond the model's edge would make HAPS links look LOS). This module provides

* :data:`WALL_STREET_ROI_LLA`, the default ROI: the Wall Street canyon from Broadway to
  Pearl Street with the blocks either side, from Pine Street (north) to Exchange Place
  (south);
* :func:`sample_street_receivers`, seeded uniform sampling of street points inside the ROI,
  at least ``clearance_m`` from every footprint and inside a margin from the model edge;
* :func:`load_receivers_csv` / :func:`save_receivers_csv` for user-given receivers.

The sampling rule and the edge margin are explained in ``docs/theory.md`` §8.

Receiver height
---------------
A receiver stands ``height_m`` (1.5 m, a handheld) above the local ground. In a city
without ground triangles that is the base of the nearest building footprint (NYC bases
range 0-12.5 m over the embedded model). In a city with a ground (a DEM terrain, a mesh
scene's ground or terrain shapes, :mod:`hapsplan.city.terrain`) it is the ground surface
straight under the receiver, and street points are those on the ground, not under any
roof and at least ``clearance_m`` from every building (``docs/city.md`` §4). Heights in a
receiver CSV mean the same (``height_reference="ground"``) unless they are declared
absolute heights in the city's vertical datum (``"ellipsoid"``); a CSV receiver inside a
building or below the ground is refused, or dropped and counted when asked
(:func:`place_csv_receivers`).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from hapsplan.city import City
from hapsplan.geodesy import enu_to_lla, lla_to_enu
from hapsplan.validate import position_problem

__all__ = [
    "ReceiverError",
    "WALL_STREET_ROI_LLA",
    "WALL_STREET_ROI_MARGIN_M",
    "DEFAULT_MARGIN_M",
    "DEFAULT_CLEARANCE_M",
    "DEFAULT_HEIGHT_M",
    "roi_polygon_enu",
    "region_center_lla",
    "sample_street_receivers",
    "load_receivers_csv",
    "save_receivers_csv",
    "read_receivers_csv",
    "place_csv_receivers",
    "CsvReceivers",
    "ground_height_m",
    "HEIGHT_REFERENCES",
    "ON_INVALID",
]

#: Default ROI: (lat [deg], lon [deg]) vertices of the Wall Street corridor.
#:
#: A rectangle aligned with Wall Street (bearing about 127 deg). Along the street it runs
#: from the centre line of Broadway (Trinity Church, 1 Wall St) to Pearl Street, about 415 m;
#: across it from 90 m south of the Wall Street centre line (beyond Exchange Place) to 85 m
#: north (beyond the north kerb of Pine Street). It contains the canyons of Wall St, Pine
#: St, Exchange Pl, Broad/Nassau St, William St and the east side of Broadway, lined by the
#: NYSE, 40 Wall (246 m) and the south side of 1 Chase Manhattan Plaza's block: 44
#: buildings of 18-249 m (median 98 m) intersect it, and 39 % of its 7.3 ha is street.
#: These are the deep canyons of the paper's "Wall Street area".
#:
#: Margin from the edge of the shipped model's footprint bounding box (lon -74.01792 ...
#: -73.99603, lat 40.70305 ... 40.71499): west 467 m, south 200 m, east 949 m, north 731 m,
#: so **200 m** at the least (towards the model's southern cut at 40.703 N). A 200-290 m
#: building blocks a 10 deg source out to 1.1-1.6 km (``docs/theory.md`` §8), so a margin of
#: that size would be needed to rule out edge effects for the lowest HAPS; this model (1.85 x
#: 1.33 km) cannot give it anywhere, and 200 m is what it gives. Edge effects therefore
#: remain possible for sources below about 45 deg seen towards the south.
WALL_STREET_ROI_LLA: tuple[tuple[float, float], ...] = (
    (40.70841, -74.01111),
    (40.70609, -74.00726),
    (40.70485, -74.00855),
    (40.70717, -74.01240),
)
#: Smallest distance of :data:`WALL_STREET_ROI_LLA` from the shipped model's footprint
#: bounding box [m] (measured in the model's ENU frame; the south side).
WALL_STREET_ROI_MARGIN_M = 200.0
#: Default minimum distance of the ROI from the model's footprint bounding box [m]: about
#: one city block, so that every receiver's own canyon and the blocks around it are modelled.
DEFAULT_MARGIN_M = 150.0
#: Default minimum distance of a receiver from any footprint [m] (a pedestrian on the
#: sidewalk, and clear of footprint simplification errors of about 1 m).
DEFAULT_CLEARANCE_M = 2.0
#: Default antenna height above the local ground [m] (handheld receiver).
DEFAULT_HEIGHT_M = 1.5

_CSV_COLUMNS = ("lat_deg", "lon_deg", "height_m")
#: What a receiver CSV's ``height_m`` is measured from: the ground surface under the point
#: (an antenna height, as ``[receivers] height_m``), or the city's vertical datum (absolute).
HEIGHT_REFERENCES = ("ground", "ellipsoid")
#: What to do with a CSV receiver inside a building or below the ground.
ON_INVALID = ("error", "drop")
#: A CSV receiver lower than the ground under it by more than this is below the ground [m]
#: (the CSV files hapsplan writes round heights to 0.1 mm).
_BELOW_GROUND_TOL_M = 1e-3
#: Ground-surface street points are tested for a roof from this far above the ground [m].
_ROOF_TEST_LIFT_M = 1e-2


class ReceiverError(ValueError):
    """Receivers cannot be placed or read as asked."""


def _roi_array(roi_lla: ArrayLike) -> NDArray[np.float64]:
    roi = np.asarray(roi_lla, dtype=np.float64)
    if roi.ndim != 2 or roi.shape[1] not in (2, 3) or len(roi) < 3:
        raise ReceiverError("roi_lla must be at least 3 (lat_deg, lon_deg) vertices")
    if not np.all(np.isfinite(roi)) or np.any(np.abs(roi[:, 0]) > 90.0):
        raise ReceiverError("roi_lla must hold finite latitudes within +-90 deg")
    return roi[:, :2]


def roi_polygon_enu(roi_lla: ArrayLike, origin_lla: ArrayLike) -> shapely.Polygon:
    """ROI polygon in the ENU plane of a city.

    Parameters
    ----------
    roi_lla : (K, 2) float
        Vertices: latitude [deg], longitude [deg] (a third column is ignored).
    origin_lla : (3,) float
        ENU origin (deg, deg, m), usually ``city.origin_lla``.

    Returns
    -------
    shapely.Polygon
        East/north vertices [m], valid and counter-clockwise.
    """
    roi = _roi_array(roi_lla)
    origin = np.asarray(origin_lla, dtype=np.float64)
    lla = np.column_stack([roi, np.full(len(roi), origin[2])])
    poly = shapely.Polygon(lla_to_enu(lla, origin)[:, :2])
    if not poly.is_valid or poly.area <= 0.0:
        raise ReceiverError("roi_lla does not describe a simple polygon with positive area")
    return shapely.orient_polygons(poly, exterior_cw=False)


def region_center_lla(roi_lla: ArrayLike, origin_lla: ArrayLike) -> NDArray[np.float64]:
    """The region centre ``p_c`` of the paper: the ROI centroid at ground height.

    Parameters
    ----------
    roi_lla : (K, 2) float
        ROI vertices (lat [deg], lon [deg]).
    origin_lla : (3,) float
        ENU origin of the city (deg, deg, m); its ground plane gives the height.

    Returns
    -------
    (3,) float
        Latitude [deg], longitude [deg], height [m] of the centroid of the ROI polygon (area
        centroid in the ENU plane) on the origin's ground plane (ENU up = 0).
    """
    poly = roi_polygon_enu(roi_lla, origin_lla)
    c = poly.centroid
    return enu_to_lla(np.array([c.x, c.y, 0.0]), origin_lla)


def interior_roi_lla(city: City, margin_m: float = DEFAULT_MARGIN_M) -> NDArray[np.float64]:
    """The default ROI of a city other than Wall Street: its model box less ``margin_m``.

    Parameters
    ----------
    city : City
        City model.
    margin_m : float
        Distance kept from the edge of the model's footprint bounding box [m].

    Returns
    -------
    (4, 2) float
        Vertices (latitude [deg], longitude [deg]) of the shrunk box.

    Raises
    ------
    ReceiverError
        If the model is not larger than twice the margin in both directions.
    """
    x0, y0, x1, y1 = _model_box(city)
    x0, y0, x1, y1 = x0 + margin_m, y0 + margin_m, x1 - margin_m, y1 - margin_m
    if x1 <= x0 or y1 <= y0:
        raise ReceiverError(
            f"the city model ({city.source}) is too small to keep a {margin_m:g} m margin "
            "around a region of interest; give city.roi_lla or a smaller city.margin_m"
        )
    corners = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
    return enu_to_lla(corners, city.origin_lla)[:, :2]


def _model_box(city: City) -> tuple[float, float, float, float]:
    if city.footprints_enu_m:
        return tuple(float(x) for x in shapely.total_bounds(np.asarray(city.footprints_enu_m)))
    b = city.bounds_enu_m
    return float(b[0, 0]), float(b[0, 1]), float(b[1, 0]), float(b[1, 1])


def _street_batch(
    footprints: NDArray[np.object_],
    roi_enu_m: shapely.Geometry,
    clearance_m: float,
    n: int,
    settle_within: float = 1e-6,
) -> tuple[float, int]:
    """Street area of the ROI [m^2] and the number of candidates drawn per sampling batch.

    The street is the ROI less every footprint grown by ``clearance_m``; the batch is twice
    ``n`` times the ROI's bounding-box share of street, within [256, 10^6]. Only the
    footprints within ``clearance_m`` of the ROI reach into it once grown, so their union
    gives the street at a fraction of the cost of the union of the whole city (otherwise the
    costliest step of building a scenario). The two areas agree to rounding (GEOS nodes
    overlapping grown footprints a little differently, up to ~1e-9 relative); the batch is the
    integer part of a quotient, so where that quotient lies within ``settle_within``
    (relative) of an integer, or there is no street, the union of every footprint settles it
    and the batch is the one that union gives.
    """
    envelope_m2 = roi_enu_m.envelope.area
    near = footprints[shapely.dwithin(footprints, roi_enu_m, clearance_m)]
    area = roi_enu_m.difference(shapely.union_all(near).buffer(clearance_m)).area
    quotient = 2.0 * n * envelope_m2 / area if area > 0.0 else 0.0
    if area <= 0.0 or abs(quotient - round(quotient)) <= settle_within * quotient:
        area = roi_enu_m.difference(shapely.union_all(footprints).buffer(clearance_m)).area
    if area <= 0.0:
        return area, 0
    return area, int(min(max(2.0 * n * envelope_m2 / area, 256), 1_000_000))


def sample_street_receivers(
    city: City,
    n: int,
    roi_enu_m: shapely.Polygon,
    *,
    clearance_m: float = DEFAULT_CLEARANCE_M,
    height_m: float = DEFAULT_HEIGHT_M,
    margin_m: float = DEFAULT_MARGIN_M,
    seed: int | np.random.Generator | None = 0,
    max_batches: int = 200,
) -> NDArray[np.float64]:
    """Seeded uniform street receivers inside a region of interest.

    Candidates are drawn uniformly over the ROI's bounding box in batches (one
    ``numpy.random.Generator``), kept if inside the ROI and at least ``clearance_m`` from
    every footprint (exact distance via an STRtree), until ``n`` are found.

    Parameters
    ----------
    city : City
        City model with footprints.
    n : int
        Number of receivers.
    roi_enu_m : shapely.Polygon
        ROI in the city's ENU plane [m] (see :func:`roi_polygon_enu`).
    clearance_m : float
        Minimum horizontal distance from any footprint [m].
    height_m : float
        Antenna height above the local ground [m]; the local ground is the base of the
        nearest footprint.
    margin_m : float
        Minimum distance of the whole ROI from the edge of the model's footprint bounding
        box [m].
    seed : int, Generator or None
        Seed (or generator) of the draw; the same seed gives the same receivers.
    max_batches : int
        Give up after this many batches.

    Returns
    -------
    (n, 3) float
        Receiver positions, east/north/up [m] in the city frame.

    Raises
    ------
    ReceiverError
        The city has no footprints, the ROI leaves the margin, the ROI has no street area,
        or ``n`` receivers cannot be found.
    """
    if n < 0:
        raise ReceiverError(f"n must be non-negative, got {n}")
    if not city.footprints_enu_m and not city.has_ground:
        raise ReceiverError(f"city {city.source} has no footprints to tell streets from buildings")
    if not isinstance(roi_enu_m, shapely.Polygon | shapely.MultiPolygon) or roi_enu_m.area <= 0:
        raise ReceiverError("roi_enu_m must be a polygon with positive area")
    x0, y0, x1, y1 = _model_box(city)
    rx0, ry0, rx1, ry1 = roi_enu_m.bounds
    margin = min(rx0 - x0, ry0 - y0, x1 - rx1, y1 - ry1)
    if margin < margin_m:
        raise ReceiverError(
            f"the ROI comes within {margin:.0f} m of the city model's edge, "
            f"closer than margin_m = {margin_m:g} m"
        )
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    if city.has_ground:
        return _sample_on_ground(city, n, roi_enu_m, clearance_m, height_m, rng, max_batches)
    fps = np.asarray(city.footprints_enu_m, dtype=object)
    # (A lower bound on the street area is enough here; holes count as street.)
    street_m2, batch = _street_batch(fps, roi_enu_m, clearance_m, n)
    if street_m2 <= 0.0:
        raise ReceiverError(f"the ROI has no street area {clearance_m:g} m clear of buildings")
    shapely.prepare(roi_enu_m)
    # Courtyards (footprint holes) are not streets: test against the filled footprints.
    filled = shapely.polygons(shapely.get_exterior_ring(fps))
    tree = shapely.STRtree(filled)
    found: list[NDArray[np.float64]] = []
    got = 0
    for _ in range(max_batches):
        if got >= n:
            break
        xy = np.column_stack([rng.uniform(rx0, rx1, batch), rng.uniform(ry0, ry1, batch)])
        xy = xy[shapely.contains_xy(roi_enu_m, xy[:, 0], xy[:, 1])]
        if len(xy) == 0:
            continue
        (_, nearest), dist = tree.query_nearest(
            shapely.points(xy), return_distance=True, all_matches=False
        )
        ok = dist >= clearance_m
        z = city.base_m[nearest[ok]] + height_m
        found.append(np.column_stack([xy[ok], z]))
        got += int(ok.sum())
    if got < n:
        raise ReceiverError(
            f"only {got} of {n} street receivers were found in the ROI after {max_batches} batches"
        )
    return np.vstack(found)[:n] if found else np.zeros((0, 3))


def ground_height_m(city: City, xy_enu_m: ArrayLike) -> NDArray[np.float64]:
    """ENU up of the ground surface under each point [m].

    Parameters
    ----------
    city : City
        City model.
    xy_enu_m : (N, 2) float
        East, north [m] in the city frame.

    Returns
    -------
    (N,) float
        With ground triangles: the highest ground surface under the point, NaN where none
        lies under it. Without: the base of the nearest footprint (the flat-ground rule of
        :func:`sample_street_receivers`).

    Raises
    ------
    ReceiverError
        The city has neither ground triangles nor footprints.
    """
    xy = np.asarray(xy_enu_m, dtype=np.float64).reshape(-1, 2)
    if city.has_ground:
        return city.ground.ground_height_m(xy)
    if not city.footprints_enu_m:
        raise ReceiverError(
            f"city {city.source} has neither ground triangles nor footprints to measure "
            "receiver heights from; give absolute heights (height_reference = 'ellipsoid')"
        )
    filled = shapely.polygons(shapely.get_exterior_ring(np.asarray(city.footprints_enu_m)))
    (_, nearest) = shapely.STRtree(filled).query_nearest(shapely.points(xy), all_matches=False)
    return city.base_m[nearest]


def _wall_tree(city: City) -> shapely.STRtree:
    """STRtree of what receivers keep ``clearance_m`` from, in the ENU plane.

    The filled footprints (courtyards are not streets) when the city has footprints;
    otherwise (a mesh too large for derived footprints) the outline of every building
    (non-ground) triangle's vertical projection, whose union is the building shadow the
    footprints of :mod:`hapsplan.city.shadow` are made of.
    """
    if city.footprints_enu_m:
        geoms = shapely.polygons(shapely.get_exterior_ring(np.asarray(city.footprints_enu_m)))
    else:
        tri = city.vertices_enu_m[city.faces[~city.ground_face]][:, :, :2]
        geoms = shapely.linestrings(tri[:, [0, 1, 2, 0], :])
    return shapely.STRtree(geoms)


def _sample_on_ground(
    city: City,
    n: int,
    roi: shapely.Polygon,
    clearance_m: float,
    height_m: float,
    rng: np.random.Generator,
    max_batches: int,
) -> NDArray[np.float64]:
    """Street points on a city's ground surface (see :func:`sample_street_receivers`).

    Candidates uniform over the ROI's box, in batches; kept when inside the ROI, over a
    ground triangle, with no building straight above the ground point (an upward ray
    cast), and at least ``clearance_m`` horizontally from every building (an STRtree
    nearest query); placed ``height_m`` above the ground.
    """
    rx0, ry0, rx1, ry1 = roi.bounds
    shapely.prepare(roi)
    tree = _wall_tree(city)
    batch = int(min(max(4 * n, 256), 1_000_000))
    found: list[NDArray[np.float64]] = []
    got = 0
    for _ in range(max_batches):
        if got >= n:
            break
        xy = np.column_stack([rng.uniform(rx0, rx1, batch), rng.uniform(ry0, ry1, batch)])
        xy = xy[shapely.contains_xy(roi, xy[:, 0], xy[:, 1])]
        z = city.ground.ground_height_m(xy)
        xy, z = xy[np.isfinite(z)], z[np.isfinite(z)]
        open_sky = ~city.ground.building_above(np.column_stack([xy, z + _ROOF_TEST_LIFT_M]))
        xy, z = xy[open_sky], z[open_sky]
        if len(xy) == 0:
            continue
        near = tree.query_nearest(
            shapely.points(xy), max_distance=max(clearance_m, 1e-9), all_matches=False
        )
        ok = np.ones(len(xy), dtype=bool)
        ok[near[0]] = False  # (input, tree) index pairs closer than the clearance
        found.append(np.column_stack([xy[ok], z[ok] + height_m]))
        got += int(ok.sum())
    if got < n:
        raise ReceiverError(
            f"only {got} of {n} street receivers were found on the ground of the ROI "
            f"after {max_batches} batches"
        )
    return np.vstack(found)[:n] if found else np.zeros((0, 3))


def load_receivers_csv(path: str | Path, origin_lla: ArrayLike) -> NDArray[np.float64]:
    """Read receivers with absolute heights from a CSV file ``lat_deg,lon_deg,height_m``.

    The ``height_reference = "ellipsoid"`` reading; :func:`place_csv_receivers` reads
    heights above the ground and checks the receivers against a city.

    Parameters
    ----------
    path : str or Path
        CSV file; other columns are ignored, blank lines skipped.
    origin_lla : (3,) float
        City ENU origin (deg, deg, m).

    Returns
    -------
    (n, 3) float
        Receiver positions, east/north/up [m] in the city frame. ``height_m`` is in the
        city's vertical datum (ENU up = ``height_m - origin height`` up to Earth curvature;
        for the shipped NYC model that is ground elevation NAVD88 plus antenna height).

    Raises
    ------
    ReceiverError
        Missing file, missing header columns, or a malformed row (naming the line).
    """
    lla, _ = read_receivers_csv(path)
    return lla_to_enu(lla, origin_lla)


def read_receivers_csv(path: str | Path) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The rows of a receiver CSV file with header ``lat_deg,lon_deg,height_m``.

    Parameters
    ----------
    path : str or Path
        CSV file; other columns are ignored, blank lines skipped.

    Returns
    -------
    lla : (n, 3) float
        ``lat_deg`` [deg], ``lon_deg`` [deg], ``height_m`` [m] as written.
    lines : (n,) int
        The file line of each row (1 is the header).

    Raises
    ------
    ReceiverError
        Missing file, missing header columns, or a malformed row (naming the line).
    """
    path = Path(path)
    if not path.is_file():
        raise ReceiverError(f"receiver file {path} does not exist")
    rows: list[tuple[float, float, float]] = []
    lines: list[int] = []
    try:  # utf-8-sig: a spreadsheet's "CSV UTF-8" starts with a byte-order mark
        with path.open(newline="", encoding="utf-8-sig") as fh:
            text = fh.read()
    except UnicodeDecodeError as exc:
        raise ReceiverError(
            f"receiver file {path} is not UTF-8 text (byte {exc.object[exc.start]:#04x} "
            f"at offset {exc.start}); save it as UTF-8"
        ) from exc
    if not text.strip():
        raise ReceiverError(
            f"receiver file {path} is empty (need a header line lat_deg,lon_deg,height_m)"
        )
    with io.StringIO(text, newline="") as fh:
        reader = csv.DictReader(fh)
        header = [h.strip() for h in (reader.fieldnames or [])]
        missing = [c for c in _CSV_COLUMNS if c not in header]
        if missing:
            separated = (
                "; its header is separated by ';', not commas"
                if len(header) == 1 and ";" in header[0]
                else ""
            )
            raise ReceiverError(
                f"receiver file {path} lacks the header column(s) {', '.join(missing)} "
                f"(need {','.join(_CSV_COLUMNS)}){separated}"
            )
        reader.fieldnames = header
        for row in reader:
            line = reader.line_num
            if all((v or "").strip() == "" for k, v in row.items() if k is not None):
                continue
            if None in row or any(row.get(c) is None for c in _CSV_COLUMNS):
                raise ReceiverError(
                    f"receiver file {path} line {line} has the wrong number of fields"
                )
            try:
                lat, lon, h = (float(row[c]) for c in _CSV_COLUMNS)
            except ValueError as exc:
                raise ReceiverError(
                    f"receiver file {path} line {line} has a non-numeric value"
                ) from exc
            problem = position_problem((lat, lon, h), kind="ground")
            if problem is not None:
                raise ReceiverError(
                    f"receiver file {path} line {line} has an invalid coordinate: {problem}"
                )
            rows.append((lat, lon, h))
            lines.append(line)
    if not rows:
        raise ReceiverError(f"receiver file {path} has no receivers")
    return np.asarray(rows, dtype=np.float64), np.asarray(lines, dtype=np.int64)


@dataclass(frozen=True)
class CsvReceivers:
    """Receivers read from a CSV file and checked against a city.

    Attributes
    ----------
    rx_enu_m : (n, 3) float
        Receiver positions in the city frame [m].
    dropped : int
        Rows dropped as inside a building or below the ground (``on_invalid="drop"``).
    first_dropped : str or None
        Why the first dropped row was dropped (its line and the reason).
    """

    rx_enu_m: NDArray[np.float64]
    dropped: int = 0
    first_dropped: str | None = None


def place_csv_receivers(
    path: str | Path,
    city: City,
    *,
    height_reference: str = "ground",
    on_invalid: str = "error",
) -> CsvReceivers:
    """Receivers from a CSV file, placed in a city and checked against its buildings.

    ``height_m`` is the antenna height above the ground surface under the point
    (``height_reference="ground"``, :func:`ground_height_m`), as ``[receivers]
    height_m`` is for sampled receivers, or the absolute height in the city's vertical
    datum (``"ellipsoid"``, as :func:`load_receivers_csv`). A receiver is invalid when it
    is inside a building (in a prismatic city: inside a footprint below its roof; in a
    mesh city: a building triangle straight above it), more than 1 mm below the ground
    surface, or, in a city with ground triangles, not over the ground.

    Parameters
    ----------
    path : str or Path
        CSV file ``lat_deg,lon_deg,height_m``.
    city : City
        The city the receivers stand in.
    height_reference : {"ground", "ellipsoid"}
        What ``height_m`` is measured from.
    on_invalid : {"error", "drop"}
        Refuse the file at the first invalid row, or drop invalid rows and count them.

    Returns
    -------
    CsvReceivers

    Raises
    ------
    ReceiverError
        A malformed file, the first invalid row (naming its line, with ``"error"``), or
        no valid row left (with ``"drop"``).
    """
    if height_reference not in HEIGHT_REFERENCES:
        raise ReceiverError(f"height_reference must be one of {', '.join(HEIGHT_REFERENCES)}")
    if on_invalid not in ON_INVALID:
        raise ReceiverError(f"on_invalid must be one of {', '.join(ON_INVALID)}")
    lla, lines = read_receivers_csv(path)
    if height_reference == "ellipsoid":
        rx = lla_to_enu(lla, city.origin_lla)
        ground = _ground_or_nan(city, rx[:, :2])
    else:
        flat = np.column_stack([lla[:, :2], np.full(len(lla), city.origin_lla[2])])
        xy = lla_to_enu(flat, city.origin_lla)[:, :2]
        ground = ground_height_m(city, xy)
        rx = np.column_stack([xy, ground + lla[:, 2]])
    why = _invalid_reasons(city, rx, ground)
    bad = np.flatnonzero(why != "")
    if len(bad) == 0:
        return CsvReceivers(rx)
    first = f"receiver file {path} line {lines[bad[0]]} {why[bad[0]]}"
    if on_invalid == "error":
        raise ReceiverError(first)
    if len(bad) == len(rx):
        raise ReceiverError(f"receiver file {path} has no valid receiver (first: {first})")
    keep = np.ones(len(rx), dtype=bool)
    keep[bad] = False
    return CsvReceivers(rx[keep], dropped=len(bad), first_dropped=first)


def _ground_or_nan(city: City, xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """The ground under each point, NaN where the city has no way to tell."""
    if not city.has_ground and not city.footprints_enu_m:
        return np.full(len(xy), np.nan)
    return ground_height_m(city, xy)


def _invalid_reasons(city: City, rx: NDArray[np.float64], ground: NDArray[np.float64]):
    """Per receiver: why it is invalid, or ``""`` ((n,) str)."""
    why = np.full(len(rx), "", dtype=object)
    if city.has_ground:
        why[np.isnan(ground)] = "is not over the ground surface of the city"
    with np.errstate(invalid="ignore"):
        below = rx[:, 2] < ground - _BELOW_GROUND_TOL_M
    why[(why == "") & below] = "is below the ground surface"
    inside = np.zeros(len(rx), dtype=bool)
    if city.prismatic and city.footprints_enu_m:
        filled = shapely.polygons(shapely.get_exterior_ring(np.asarray(city.footprints_enu_m)))
        rx_i, fp_i = shapely.STRtree(filled).query(shapely.points(rx[:, :2]), predicate="within")
        z, base = rx[rx_i, 2], city.base_m[fp_i]
        hit = (z < base + city.heights_m[fp_i]) & (z >= base - _BELOW_GROUND_TOL_M)
        inside[rx_i[hit]] = True
    elif not city.prismatic:
        inside = city.ground.building_above(rx)
    why[(why == "") & inside] = "is inside a building"
    return np.asarray(why, dtype=str)


def save_receivers_csv(path: str | Path, rx_enu_m: ArrayLike, origin_lla: ArrayLike) -> None:
    """Write receivers as ``lat_deg,lon_deg,height_m`` (inverse of :func:`load_receivers_csv`).

    Parameters
    ----------
    path : str or Path
        Output CSV file.
    rx_enu_m : (n, 3) float
        Receiver positions in the city frame [m].
    origin_lla : (3,) float
        City ENU origin (deg, deg, m).
    """
    lla = enu_to_lla(np.asarray(rx_enu_m, dtype=np.float64).reshape(-1, 3), origin_lla)
    with Path(path).open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(_CSV_COLUMNS)
        for lat, lon, h in lla:
            w.writerow([f"{lat:.10f}", f"{lon:.10f}", f"{h:.4f}"])
