"""Receiver placement tests: ROI, seeded street sampling, CSV input/output."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely import box

from hapsplan.city import City
from hapsplan.geodesy import lla_to_enu
from hapsplan.receivers import (
    WALL_STREET_ROI_LLA,
    WALL_STREET_ROI_MARGIN_M,
    ReceiverError,
    load_receivers_csv,
    place_csv_receivers,
    region_center_lla,
    roi_polygon_enu,
    sample_street_receivers,
    save_receivers_csv,
)


@pytest.fixture(scope="module")
def wall_street():
    city = City.wall_street()
    return city, roi_polygon_enu(WALL_STREET_ROI_LLA, city.origin_lla)


def test_default_roi_is_interior_street_canyon(wall_street):
    city, roi = wall_street
    x0, y0, x1, y1 = shapely.total_bounds(np.asarray(city.footprints_enu_m))
    rx0, ry0, rx1, ry1 = roi.bounds
    margin = min(rx0 - x0, ry0 - y0, x1 - rx1, y1 - ry1)
    assert margin == pytest.approx(WALL_STREET_ROI_MARGIN_M, abs=2.0)
    street_share = 1 - roi.intersection(city.footprint_union).area / roi.area
    assert 0.3 < street_share < 0.5
    # Deep canyon: the buildings touching the ROI are tall.
    touching = shapely.intersects(np.asarray(city.footprints_enu_m), roi)
    assert np.median(city.heights_m[touching]) > 80.0
    # p_c lies inside the ROI, on the ground plane of the origin.
    pc = region_center_lla(WALL_STREET_ROI_LLA, city.origin_lla)
    pc_enu = lla_to_enu(pc, city.origin_lla)
    assert roi.contains(shapely.Point(pc_enu[:2]))
    assert abs(pc_enu[2]) < 1e-6
    assert pc[0] == pytest.approx(40.70663, abs=1e-4) and pc[1] == pytest.approx(
        -74.00983, abs=1e-4
    )


def test_sampling_is_seeded_and_on_streets(wall_street):
    city, roi = wall_street
    a = sample_street_receivers(city, 200, roi, seed=7)
    b = sample_street_receivers(city, 200, roi, seed=7)
    c = sample_street_receivers(city, 200, roi, seed=8)
    assert a.shape == (200, 3)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    pts = shapely.points(a[:, :2])
    assert shapely.contains(roi, pts).all()
    dist = shapely.distance(city.footprint_union, pts)
    assert dist.min() >= 2.0
    # Heights: 1.5 m above the base of the nearest footprint.
    nearest = shapely.STRtree(np.asarray(city.footprints_enu_m)).query_nearest(
        pts, all_matches=False
    )[1]
    np.testing.assert_allclose(a[:, 2], city.base_m[nearest] + 1.5)
    # Uniform over the street area: both halves of the ROI (along Wall St) get receivers.
    cx = roi.centroid.x
    assert 0.25 < np.mean(a[:, 0] < cx) < 0.75
    # A larger clearance is honoured too.
    far = sample_street_receivers(city, 50, roi, clearance_m=5.0, height_m=2.0, seed=1)
    assert shapely.distance(city.footprint_union, shapely.points(far[:, :2])).min() >= 5.0


def test_sampling_errors(wall_street):
    city, roi = wall_street
    with pytest.raises(ReceiverError, match="within .* m of the city model's edge"):
        sample_street_receivers(city, 10, roi, margin_m=500.0)
    edge = box(-920, -660, -800, -560)
    with pytest.raises(ReceiverError, match="model's edge"):
        sample_street_receivers(city, 10, edge)
    small = City.from_footprints([box(-50, -50, 50, 50)], [20.0], city.origin_lla)
    with pytest.raises(ReceiverError, match="no street area"):
        sample_street_receivers(small, 5, box(-10, -10, 10, 10), margin_m=0.0)
    ring = City.from_footprints(
        [box(-300, -300, 300, 300).difference(box(-1, -1, 1, 1))], [20.0], city.origin_lla
    )
    # The courtyard of a ring building is not a street.
    with pytest.raises(ReceiverError, match="only 0 of 5"):
        sample_street_receivers(
            ring, 5, box(-2, -2, 2, 2), clearance_m=0.1, margin_m=0.0, max_batches=3
        )
    open_city = City.from_footprints([box(0, 0, 1, 1)], [5.0], city.origin_lla)
    with pytest.raises(ReceiverError, match="model's edge"):
        sample_street_receivers(open_city, 5, box(10, 10, 20, 20))


def test_csv_round_trip(tmp_path, wall_street):
    city, roi = wall_street
    rx = sample_street_receivers(city, 25, roi, seed=3)
    path = tmp_path / "rx.csv"
    save_receivers_csv(path, rx, city.origin_lla)
    header = path.read_text().splitlines()[0]
    assert header == "lat_deg,lon_deg,height_m"
    back = load_receivers_csv(path, city.origin_lla)
    np.testing.assert_allclose(back, rx, atol=1e-3)


def test_csv_height_reference_on_flat_ground(tmp_path, wall_street):
    # Wall Street has no ground triangles: the ground is the base of the nearest
    # footprint, as for sampled receivers, so a CSV of sampled receivers' absolute heights
    # and a CSV of 1.5 m above ground give the same receivers, and the sampler's heights.
    city, roi = wall_street
    rx = sample_street_receivers(city, 25, roi, seed=3)
    absolute, above = tmp_path / "abs.csv", tmp_path / "above.csv"
    save_receivers_csv(absolute, rx, city.origin_lla)
    lines = absolute.read_text().splitlines()
    above.write_text(
        "\n".join([lines[0]] + [",".join(r.split(",")[:2] + ["1.5"]) for r in lines[1:]]) + "\n"
    )
    got_abs = place_csv_receivers(absolute, city, height_reference="ellipsoid").rx_enu_m
    got_above = place_csv_receivers(above, city).rx_enu_m
    np.testing.assert_allclose(got_abs, rx, atol=1e-3)
    np.testing.assert_allclose(got_above, rx, atol=1e-3)
    # Reading the absolute file as heights above ground stacks the file's height on the
    # ground (the NYC bases are 0-12.5 m, so a misread shows where the base is not 0).
    csv_h = np.array([float(r.split(",")[2]) for r in lines[1:]])
    misread = place_csv_receivers(absolute, city).rx_enu_m
    np.testing.assert_allclose(misread[:, 2], rx[:, 2] - 1.5 + csv_h, atol=1e-3)
    assert np.max(misread[:, 2] - rx[:, 2]) > 2.0


def test_csv_receiver_inside_a_building_or_underground(tmp_path, wall_street):
    from hapsplan.geodesy import enu_to_lla

    city, roi = wall_street
    k = int(np.argmax(city.heights_m))
    c = city.footprints_enu_m[k].representative_point()
    lla_in = enu_to_lla(np.array([c.x, c.y, city.base_m[k] + 10.0]), city.origin_lla)
    street = enu_to_lla(sample_street_receivers(city, 1, roi, seed=5)[0], city.origin_lla)
    lat, lon, h = street
    inside_row = f"{lla_in[0]:.9f},{lla_in[1]:.9f}"
    path = tmp_path / "rx.csv"
    path.write_text(f"lat_deg,lon_deg,height_m\n{lat:.9f},{lon:.9f},1.5\n{inside_row},10\n")
    with pytest.raises(ReceiverError, match="rx.csv line 3 is inside a building$"):
        place_csv_receivers(path, city)
    kept = place_csv_receivers(path, city, on_invalid="drop")
    assert kept.dropped == 1 and len(kept.rx_enu_m) == 1
    under = tmp_path / "under.csv"
    under.write_text(f"lat_deg,lon_deg,height_m\n{lat:.9f},{lon:.9f},{h:.4f}\n")
    assert len(place_csv_receivers(under, city, height_reference="ellipsoid").rx_enu_m) == 1
    rows = f"{lat:.9f},{lon:.9f},{h:.4f}\n{lat:.9f},{lon:.9f},{h - 2:.4f}\n"
    under.write_text("lat_deg,lon_deg,height_m\n" + rows)
    with pytest.raises(ReceiverError, match="under.csv line 3 is below the ground surface"):
        place_csv_receivers(under, city, height_reference="ellipsoid")
    under.write_text(f"lat_deg,lon_deg,height_m\n{lat:.9f},{lon:.9f},-0.5\n")
    with pytest.raises(ReceiverError, match="under.csv line 2 is below the ground surface"):
        place_csv_receivers(under, city)  # a negative height above the ground
    path.write_text(f"lat_deg,lon_deg,height_m\n{inside_row},10\n")
    with pytest.raises(ReceiverError, match="has no valid receiver"):
        place_csv_receivers(path, city, on_invalid="drop")


@pytest.mark.parametrize(
    "text,problem",
    [
        ("lat,lon,h\n40.7,-74.0,1.5\n", "lacks the header column"),
        (
            "lat_deg,lon_deg,height_m\n40.7,-74.0,1.5\n40.7,east,1.5\n",
            "line 3 has a non-numeric value",
        ),
        ("lat_deg,lon_deg,height_m\n40.7,-74.0\n", "line 2 has the wrong number of fields"),
        ("lat_deg,lon_deg,height_m\n40.7,-74.0,1.5,9\n", "line 2 has the wrong number of fields"),
        ("lat_deg,lon_deg,height_m\n95,-74.0,1.5\n", "line 2 has an invalid coordinate"),
        ("lat_deg,lon_deg,height_m\nnan,-74.0,1.5\n", "line 2 has an invalid coordinate"),
        ("lat_deg,lon_deg,height_m\n", "has no receivers"),
        ("", "is empty"),
        ("\n \n", "is empty"),
    ],
)
def test_csv_errors(tmp_path, text, problem):
    path = tmp_path / "rx.csv"
    path.write_text(text)
    with pytest.raises(ReceiverError, match=problem) as exc:
        load_receivers_csv(path, [40.7, -74.0, 0.0])
    assert "rx.csv" in str(exc.value)


def test_csv_with_a_byte_order_mark_and_crlf_reads_as_without(tmp_path):
    """A spreadsheet's "CSV UTF-8" (BOM, CRLF line ends) gives the rows of the plain file."""
    rows = "lat_deg,lon_deg,height_m\n40.7,-74.0,1.5\n40.7001,-74.0,2.5\n"
    plain, excel = tmp_path / "plain.csv", tmp_path / "excel.csv"
    plain.write_bytes(rows.encode())
    excel.write_bytes(b"\xef\xbb\xbf" + rows.replace("\n", "\r\n").encode())
    want = load_receivers_csv(plain, [40.7, -74.0, 0.0])
    np.testing.assert_array_equal(load_receivers_csv(excel, [40.7, -74.0, 0.0]), want)


def test_csv_not_utf8_or_not_comma_separated_is_named(tmp_path):
    path = tmp_path / "rx.csv"
    path.write_bytes(b"lat_deg,lon_deg,height_m,name\n40.7,-74.0,1.5,caf\xe9\n")
    with pytest.raises(ReceiverError, match=r"rx.csv is not UTF-8 text \(byte 0xe9 at offset 48\)"):
        load_receivers_csv(path, [40.7, -74.0, 0.0])
    path.write_text("lat_deg;lon_deg;height_m\n40.7;-74.0;1.5\n")
    with pytest.raises(ReceiverError, match="separated by ';', not commas"):
        load_receivers_csv(path, [40.7, -74.0, 0.0])


def test_csv_extra_columns_and_blank_lines(tmp_path):
    path = tmp_path / "rx.csv"
    path.write_text("name,lat_deg,lon_deg,height_m\na,40.7,-74.0,1.5\n\nb,40.7001,-74.0,2.5\n")
    rx = load_receivers_csv(path, [40.7, -74.0, 0.0])
    assert rx.shape == (2, 3)
    assert rx[1, 1] == pytest.approx(11.1, abs=0.1)
    assert rx[1, 2] == pytest.approx(2.5, abs=0.01)
    with pytest.raises(ReceiverError, match="does not exist"):
        load_receivers_csv(tmp_path / "missing.csv", [40.7, -74.0, 0.0])


def test_roi_validation():
    with pytest.raises(ReceiverError, match="at least 3"):
        roi_polygon_enu([(40.7, -74.0), (40.71, -74.0)], [40.7, -74.0, 0.0])
    with pytest.raises(ReceiverError, match="simple polygon"):
        roi_polygon_enu(
            [(40.70, -74.0), (40.71, -73.99), (40.70, -73.99), (40.71, -74.0)], [40.7, -74.0, 0.0]
        )


def _cities_for_street_polygon():
    from hapsplan.build import load_city
    from hapsplan.config import CityConfig
    from hapsplan.receivers import interior_roi_lla

    city = City.wall_street()
    yield "wall-street", city, roi_polygon_enu(WALL_STREET_ROI_LLA, city.origin_lla)
    for env in ("suburban", "high-rise-urban"):
        city = load_city(CityConfig(source=f"itu-p1410:{env}", seed=3))
        yield env, city, roi_polygon_enu(interior_roi_lla(city, 150.0), city.origin_lla)


@pytest.mark.parametrize("clearance_m", [0.0, 2.0, 7.5, 10.0])
def test_street_batch_from_the_nearby_footprints_is_that_of_all_footprints(clearance_m):
    """The sampling batch (which the receivers of a seed depend on) and the street area are
    those the union of every footprint gives; the area to rounding, exactly when settled."""
    from hapsplan.receivers import _street_batch

    for name, city, roi in _cities_for_street_polygon():
        fps = np.asarray(city.footprints_enu_m, dtype=object)
        every_m2 = roi.difference(shapely.union_all(fps).buffer(clearance_m)).area
        for n in (1, 100, 10_000):
            every = int(min(max(2.0 * n * roi.envelope.area / every_m2, 256), 1_000_000))
            area_m2, batch = _street_batch(fps, roi, clearance_m, n)
            assert batch == every, (name, n)
            assert area_m2 == pytest.approx(every_m2, rel=1e-8), (name, n)
            # settled by the union of every footprint: the same floats
            assert _street_batch(fps, roi, clearance_m, n, settle_within=1.0) == (every_m2, every)
        # the far footprints are left out
        assert shapely.dwithin(fps, roi, clearance_m).sum() < len(fps), name


def test_street_batch_of_a_roi_without_street_is_zero():
    from hapsplan.receivers import _street_batch

    fps = np.asarray([box(0.0, 0.0, 100.0, 100.0), box(300.0, 0.0, 400.0, 100.0)], dtype=object)
    assert _street_batch(fps, box(10.0, 10.0, 90.0, 90.0), 2.0, 100) == (0.0, 0)
    area_m2, batch = _street_batch(fps, box(10.0, 10.0, 200.0, 90.0), 2.0, 100)
    assert area_m2 == pytest.approx((200.0 - 102.0) * 80.0)
    assert batch == int(2.0 * 100 * 190.0 * 80.0 / area_m2)
