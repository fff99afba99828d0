"""LOS engine tests: analytic scenes, the grazing rule, and Embree vs the exact oracle.

The rule and its tolerances are in ``docs/theory.md`` §6; both engines are hapsplan's own, so
this is a unit test (the oracle is float64 code independent of Embree, not an outside reference).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely import Polygon, box

from hapsplan import visibility as vis
from hapsplan.city import City
from hapsplan.geodesy import enu_to_ecef, look_angles
from hapsplan.visibility import (
    GRAZE_TOLERANCE_M,
    OcclusionEngine,
    elevation_mask,
    graze_shrunk_prisms,
    segment_blocked_by_prisms_exact,
)

ORIGIN = np.array([40.7066, -74.0098, 0.0])
RX_H = 1.5


def city_of(polys, heights, base=None) -> City:
    return City.from_footprints(polys, heights, ORIGIN, base_m=base)


def los_both(city: City, rx, src) -> tuple[np.ndarray, np.ndarray]:
    """LOS of pairs from Embree and from the exact oracle."""
    rx = np.atleast_2d(rx).astype(float)
    src = np.atleast_2d(src).astype(float)
    emb = city.los_pairs(rx, src)
    ora = ~segment_blocked_by_prisms_exact(
        rx, src, city.footprints_enu_m, city.base_m, city.heights_m
    )
    return emb, ora


def far_source(rx, az_deg, el_deg, range_m):
    az, el = np.radians(az_deg), np.radians(el_deg)
    u = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=-1)
    return np.asarray(rx) + range_m * u


# ------------------------------------------------------------------ analytic scenes


@pytest.mark.parametrize("range_m", [20e3, 2.02e7])  # a HAPS and a GNSS satellite
@pytest.mark.parametrize("d_m,height_m", [(10.0, 20.0), (25.0, 120.0)])
def test_single_box_elevation_threshold(range_m, d_m, height_m):
    """A receiver d m in front of a wall of height H sees sources above atan((H-h)/d)."""
    city = city_of([box(d_m, -200, d_m + 30, 200)], [height_m])
    rx = np.array([0.0, 0.0, RX_H])
    el_thr = math.degrees(math.atan((height_m - RX_H) / d_m))
    el = np.arange(0.25, 90.0, 0.25)
    el = el[np.abs(el - el_thr) > 0.2]
    src = far_source(rx, 90.0, el, range_m)
    emb, ora = los_both(city, np.repeat(rx[None], len(el), 0), src)
    expected = el > el_thr
    assert expected.any() and (~expected).any()
    np.testing.assert_array_equal(emb, expected)
    np.testing.assert_array_equal(ora, expected)
    # Facing away from the wall: everything is visible.
    src_w = far_source(rx, 270.0, el, range_m)
    assert city.los_pairs(np.repeat(rx[None], len(el), 0), src_w).all()


def test_street_canyon_masks():
    """Symmetric canyon of width w and height H, receiver offset from the centre line."""
    w, height, offset = 20.0, 60.0, 3.0
    west = box(-w / 2 - 40, -1000, -w / 2, 1000)
    east = box(w / 2, -1000, w / 2 + 40, 1000)
    city = city_of([west, east], [height, height])
    rx = np.array([offset, 0.0, RX_H])
    rng = np.random.default_rng(3)
    az = rng.uniform(0, 360, 4000)
    el = rng.uniform(0.5, 89.5, 4000)
    src = far_source(rx, az, el, 20e3)
    s = np.sin(np.radians(az))
    # The wall plane is reached at horizontal distance dx / |sin az| (dx to the east or west
    # wall); the hit is at y <= 1000 for every direction kept below.
    dx = np.where(s > 0, w / 2 - offset, w / 2 + offset)
    tan_mask = (height - RX_H) * np.abs(s) / dx
    el_mask = np.degrees(np.arctan(tan_mask))
    keep = (np.abs(el - el_mask) > 0.3) & (
        dx / np.maximum(np.abs(s), 1e-9) * np.abs(np.cos(np.radians(az))) < 900
    )
    emb, ora = los_both(city, np.repeat(rx[None], keep.sum(), 0), src[keep])
    expected = el[keep] > el_mask[keep]
    np.testing.assert_array_equal(emb, expected)
    np.testing.assert_array_equal(ora, expected)
    # Cross-street masks: atan(H / (w/2 -+ offset)).
    for az_deg, half in ((90.0, w / 2 - offset), (270.0, w / 2 + offset)):
        thr = math.degrees(math.atan((height - RX_H) / half))
        src2 = far_source(rx, az_deg, np.array([thr - 0.3, thr + 0.3]), 20e3)
        np.testing.assert_array_equal(city.los_pairs(np.stack([rx, rx]), src2), [False, True])
    # Along the street: LOS at every elevation, even 0.5 deg.
    el_a = np.linspace(0.5, 89.0, 50)
    for az_deg in (0.0, 180.0):
        src3 = far_source(rx, az_deg, el_a, 20e3)
        emb3, ora3 = los_both(city, np.repeat(rx[None], 50, 0), src3)
        assert emb3.all() and ora3.all()


def test_finite_segments_to_point_sources():
    """A point source in front of a wall is LOS; behind it or inside the building is NLOS."""
    city = city_of([box(10, -50, 12, 50)], [30.0])
    rx = np.array([0.0, 0.0, RX_H])
    src = np.array(
        [
            [5.0, 0.0, 5.0],  # in front: LOS
            [9.0, 0.0, 25.0],  # in front, high: LOS
            [20.0, 0.0, 5.0],  # behind the wall: NLOS
            [11.0, 0.0, 5.0],  # inside the building: NLOS
            [20.0, 0.0, 200.0],  # behind, but the segment clears the roof: LOS
            [-30.0, 0.0, 10.0],  # the other way: LOS
        ]
    )
    expected = [True, True, False, False, True, True]
    emb, ora = los_both(city, np.repeat(rx[None], len(src), 0), src)
    np.testing.assert_array_equal(emb, expected)
    np.testing.assert_array_equal(ora, expected)
    # A segment that enters through the roof (from a high start to a point inside) is NLOS:
    # only the oracle's roof test and Embree's roof triangles can see it.
    high = np.array([[0.0, 0.0, 100.0], [0.0, 0.0, 100.0]])
    inside = np.array([[11.5, 0.0, 25.0], [11.5, 0.0, 40.0]])  # (the roof is at 30 m)
    emb, ora = los_both(city, high, inside)
    np.testing.assert_array_equal(emb, [False, True])
    np.testing.assert_array_equal(ora, [False, True])
    # The receiver itself as source, and a source 0.5 mm away: LOS (within the start offset).
    assert city.los_pairs(rx[None], rx[None]).all()
    assert city.los_pairs(rx[None], rx[None] + [0.0005, 0.0, 0.0]).all()


def test_los_matrix_matches_pairs():
    city = city_of([box(10, -50, 12, 50), box(-40, 5, -20, 30)], [30.0, 80.0])
    rng = np.random.default_rng(0)
    rx = np.column_stack([rng.uniform(-15, 5, 7), rng.uniform(-40, 0, 7), np.full(7, RX_H)])
    src = far_source(np.zeros(3), rng.uniform(0, 360, 9), rng.uniform(5, 85, 9), 20e3)
    m = city.los(rx, src)
    assert m.shape == (7, 9)
    pairs = city.los_pairs(np.repeat(rx, 9, 0), np.tile(src, (7, 1))).reshape(7, 9)
    np.testing.assert_array_equal(m, pairs)


# ------------------------------------------------------------------ grazing rule


def test_grazing_rule_edges_faces_corners():
    """Rays that only touch a building are LOS; rays entering it by > 1 cm are NLOS."""
    height = 20.0
    city = city_of([box(10, -50, 30, 50)], [height])
    rx = np.array([0.0, 0.0, RX_H])
    edge = np.array([10.0, 0.0, height])  # a point on the near roof edge
    u = (edge - rx) / np.linalg.norm(edge - rx)
    cases = {
        # exactly through the roof edge, to a far source: LOS by the rule
        "roof edge": (rx, rx + 20e3 * u, True),
        # 5 cm below that edge: the segment enters the wall by > 1 cm
        "below edge": (
            rx,
            rx + 20e3 * (edge - [0, 0, 0.05] - rx) / np.linalg.norm(edge - [0, 0, 0.05] - rx),
            False,
        ),
        # along the wall face x = 10, outside the building's y-range at both ends
        "along face": (np.array([10.0, -60.0, RX_H]), np.array([10.0, 60.0, 15.0]), True),
        # 5 cm inside the wall face
        "into face": (np.array([10.05, -60.0, RX_H]), np.array([10.05, 60.0, 15.0]), False),
        # through the vertical corner edge (10, -50) only, horizontally
        "corner": (np.array([0.0, -40.0, 5.0]), np.array([20.0, -60.0, 5.0]), True),
        # the same line shifted 5 cm into the building cuts the corner
        "cut corner": (np.array([0.05, -39.95, 5.0]), np.array([20.05, -59.95, 5.0]), False),
        # along the roof plane, exactly at roof height
        "roof plane": (np.array([0.0, 0.0, height]), np.array([40.0, 0.0, height]), True),
        # 5 cm below the roof plane
        "below roof": (
            np.array([0.0, 0.0, height - 0.05]),
            np.array([40.0, 0.0, height - 0.05]),
            False,
        ),
    }
    rx_a = np.array([c[0] for c in cases.values()])
    src_a = np.array([c[1] for c in cases.values()])
    expected = np.array([c[2] for c in cases.values()])
    emb, ora = los_both(city, rx_a, src_a)
    for name, e, o, want in zip(cases, emb, ora, expected, strict=True):
        assert e == want, f"embree, {name}"
        assert o == want, f"oracle, {name}"
    # Deterministic: the same answer every time, threads or not.
    for _ in range(5):
        np.testing.assert_array_equal(city.los_pairs(rx_a, src_a), emb)
    many_rx = np.tile(rx_a, (5000, 1))
    many_src = np.tile(src_a, (5000, 1))
    one = vis.los_pairs(city.engine, many_rx, many_src, n_threads=1)
    two = vis.los_pairs(city.engine, many_rx, many_src, n_threads=2)
    np.testing.assert_array_equal(one, np.tile(expected, 5000))
    np.testing.assert_array_equal(two, one)


def test_start_offset_lets_receivers_on_surfaces_see_away():
    """On a raw (un-eroded) mesh, a receiver on a wall or roof sees the open side (rule 1)."""
    ref = city_of([box(10, -50, 30, 50)], [20.0])
    eng = OcclusionEngine(ref.vertices_enu_m, ref.faces)
    rx = np.array([[10.0, 0.3, 5.0], [10.0, 0.0, 20.0], [20.0, 0.1, 20.0]])  # face, edge, roof
    src = np.array([[-100.0, 0.0, 50.0], [-100.0, 0.0, 50.0], [20.0, 0.0, 500.0]])
    assert vis.los_pairs(eng, rx, src).all()
    # ... but not through the building.
    assert not vis.los_pairs(eng, rx[:1], [[100.0, 0.0, 6.0]]).any()


def test_graze_shrunk_prisms_keeps_tolerance():
    rng = np.random.default_rng(5)
    polys = [
        Polygon([(0, 0), (10, 0), (10, 10), (5, 10), (5, 5), (0, 5)]),  # L-shape (reflex)
        Polygon([(0, 0), (20, 0), (20, 20), (0, 20)], [[(5, 5), (15, 5), (15, 15), (5, 15)]]),
        Polygon([(0, 0), (30, 0), (30, 0.015), (0, 0.015)]),  # thinner than 2 cm: vanishes
        shapely.affinity.rotate(Polygon([(0, 0), (8, 1), (9, 9), (4, 6), (1, 9)]), 17),
    ]
    polys += [
        shapely.convex_hull(shapely.multipoints(rng.uniform(0, 30, (12, 2)))) for _ in range(5)
    ]
    base = np.arange(len(polys), dtype=float)
    heights = np.full(len(polys), 10.0)
    fps, b, h = graze_shrunk_prisms(polys, base, heights)
    assert len(fps) == len(polys) - 1
    np.testing.assert_allclose(h, 10.0 - GRAZE_TOLERANCE_M)
    kept = [p for p in polys if p.area > 0.5]
    for orig, shrunk in zip(kept, fps, strict=True):
        assert orig.contains(shrunk)
        assert orig.boundary.distance(shrunk.boundary) >= GRAZE_TOLERANCE_M * (1 - 1e-9)
    np.testing.assert_array_equal(b, np.delete(base, 2))


# ------------------------------------------------------------------ random city vs oracle


def random_city(n_boxes: int, seed: int) -> City:
    rng = np.random.default_rng(seed)
    polys, heights = [], []
    while len(polys) < n_boxes:
        cx, cy = rng.uniform(-500, 500, 2)
        w, d = rng.uniform(8, 45, 2)
        p = shapely.affinity.rotate(
            box(cx - w / 2, cy - d / 2, cx + w / 2, cy + d / 2), rng.uniform(0, 90)
        )
        if any(p.buffer(3.0).intersects(q) for q in polys):
            continue
        polys.append(p)
        heights.append(float(np.clip(rng.lognormal(np.log(35), 0.7), 8, 250)))
    base = rng.uniform(0, 4, n_boxes)
    return city_of(polys, heights, base)


def street_points(city: City, n: int, seed: int, extent=450.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    grown = city.footprint_union.buffer(0.5)
    out = []
    while len(out) < n:
        xy = rng.uniform(-extent, extent, 2)
        if not grown.contains(shapely.Point(xy)):
            out.append([*xy, rng.uniform(1.0, 3.0)])
    return np.array(out)


def test_embree_matches_exact_oracle_on_random_city():
    city = random_city(200, seed=11)
    rx = street_points(city, 200, seed=12)
    rng = np.random.default_rng(13)
    sats = far_source(np.zeros(3), rng.uniform(0, 360, 20), rng.uniform(5, 90, 20), 2.02e7)
    haps_az = rng.uniform(0, 360, 30)
    haps_d = rng.uniform(0, 100e3, 30)
    haps = np.column_stack(
        [
            haps_d * np.sin(np.radians(haps_az)),
            haps_d * np.cos(np.radians(haps_az)),
            rng.uniform(18e3, 22e3, 30),
        ]
    )
    drones = np.column_stack(
        [rng.uniform(-400, 400, 10), rng.uniform(-400, 400, 10), rng.uniform(20, 300, 10)]
    )
    src = np.vstack([sats, haps, drones])
    n, m = len(rx), len(src)
    emb = city.los(rx, src)
    ora = ~segment_blocked_by_prisms_exact(
        np.repeat(rx, m, 0),
        np.tile(src, (n, 1)),
        city.footprints_enu_m,
        city.base_m,
        city.heights_m,
    ).reshape(n, m)
    disagreements = int(np.sum(emb != ora))
    assert disagreements == 0, f"{disagreements} of {n * m} rays disagree"
    # The scene is a real test: a good share of both answers.
    assert 0.2 < emb.mean() < 0.9
    assert 0.05 < emb[:, 20:50].mean() < 0.95  # HAPS


def test_threads_do_not_change_answers():
    city = random_city(60, seed=2)
    rx = street_points(city, 300, seed=3)
    rng = np.random.default_rng(4)
    src = far_source(np.zeros(3), rng.uniform(0, 360, 100), rng.uniform(5, 90, 100), 20e3)
    rr = np.repeat(rx, 100, 0)
    ss = np.tile(src, (300, 1))  # 30,000 pairs: above PARALLEL_MIN_RAYS
    assert len(rr) >= vis.PARALLEL_MIN_RAYS
    a = vis.los_pairs(city.engine, rr, ss, n_threads=1)
    b = vis.los_pairs(city.engine, rr, ss, n_threads=2)
    c = vis.los_pairs(city.engine, rr, ss, n_threads=3)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)
    o, u, L = vis._segments(rr, ss, vis.RAY_START_OFFSET_M)
    np.testing.assert_array_equal(
        city.engine.occluded(o, u, L, n_threads=1), city.engine.occluded(o, u, L, n_threads=2)
    )
    assert 0.1 < a.mean() < 0.95


def test_engine_on_empty_mesh_and_bad_input():
    eng = OcclusionEngine(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    assert not eng.occluded(np.zeros((3, 3)), np.tile([0, 0, 1.0], (3, 1)), np.ones(3)).any()
    with pytest.raises(ValueError, match="non-finite"):
        OcclusionEngine(np.array([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]]), [[0, 1, 2]])
    with pytest.raises(ValueError, match="outside"):
        OcclusionEngine(np.eye(3), [[0, 1, 3]])
    city = city_of([box(0, 0, 1, 1)], [1.0])
    with pytest.raises(ValueError, match="shape"):
        city.los(np.zeros((2, 2)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="must match"):
        city.los_pairs(np.zeros((2, 3)), np.zeros((3, 3)))


# ------------------------------------------------------------------ elevation mask


def test_elevation_mask_against_geodesy():
    rx_lla = np.array([[40.7066, -74.0098, 5.0], [40.71, -74.0, 30.0], [-33.9, 151.2, 10.0]])
    rx_ecef = np.array([enu_to_ecef([0, 0, 0], o) for o in rx_lla])
    # Sources placed in each receiver's own ENU frame just above / below 10 deg, plus a
    # common far satellite.
    src = []
    for o in rx_lla:
        for el in (10.01, 9.99):
            src.append(enu_to_ecef(far_source(np.zeros(3), 45.0, el, 20e3), o))
    src.append(enu_to_ecef([0.0, 0.0, 2.02e7], rx_lla[0]))
    src = np.array(src)
    mask = elevation_mask(rx_ecef, src, 10.0)
    el = look_angles(rx_ecef, src)[..., 1]
    np.testing.assert_array_equal(mask, el >= 10.0)
    for i in range(3):
        assert mask[i, 2 * i] and not mask[i, 2 * i + 1]
    assert mask[0, -1] and mask[1, -1] and not mask[2, -1]


def test_sources_within_the_start_offset_mixed_with_ordinary_links():
    """A source closer than RAY_START_OFFSET_M is LOS (no segment is left to test); the other
    links of the same batch are still traced: short ones into a wall and long ones past it,
    by Embree and the exact oracle alike, one pair at a time or as a matrix."""
    city = city_of([box(0.0, -20.0, 10.0, 20.0)], [15.0])
    rx = np.array([[-0.5, 0.0, 1.5]] * 5)
    src = np.array(
        [
            [-0.5, 0.0, 1.5 + 0.4e-3],  # 0.4 mm away: LOS by rule 1
            [0.3, 0.0, 1.5],  # 0.8 m away, 0.3 m inside the wall: blocked
            [-0.5, 0.0, 2.1],  # 0.6 m straight up: free
            [30.0, 0.0, 1.5],  # through the building
            [-0.5, -300.0, 40.0],  # along the street, above nothing
        ]
    )
    expected = np.array([True, False, True, False, True])
    emb, ora = los_both(city, rx, src)
    np.testing.assert_array_equal(emb, expected)
    np.testing.assert_array_equal(ora, expected)
    matrix = vis.los_matrix(city.engine, rx[:1], src)
    np.testing.assert_array_equal(matrix, expected[None, :])


def test_bad_point_arrays_are_named_in_the_refusal():
    city = city_of([box(0.0, 0.0, 1.0, 1.0)], [1.0])
    for fn in (
        lambda r, s: vis.los_matrix(city.engine, r, s),
        lambda r, s: vis.los_pairs(city.engine, r, s),
        lambda r, s: segment_blocked_by_prisms_exact(r, s, city.footprints_enu_m, [0.0], [1.0]),
    ):
        with pytest.raises(ValueError) as info:
            fn(np.zeros((2, 2)), np.zeros((2, 3)))
        assert str(info.value) == "rx_enu_m must have shape (N, 3), got (2, 2)"
        with pytest.raises(ValueError) as info:
            fn(np.zeros((2, 3)), [[0.0, 0.0, np.inf]] * 2)
        assert str(info.value) == "src_enu_m has non-finite coordinates"
    with pytest.raises(ValueError) as info:
        segment_blocked_by_prisms_exact(
            np.zeros((2, 3)), np.zeros((3, 3)), city.footprints_enu_m, [0.0], [1.0]
        )
    assert str(info.value) == "rx_enu_m (2, 3) and src_enu_m (3, 3) must match"


# ------------------------------------------------------------------ engine arguments


def _cube_mesh(lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """The 12 triangles of the cube [lo, hi]^3."""
    v = np.array([[x, y, z] for x in (lo, hi) for y in (lo, hi) for z in (lo, hi)], dtype=float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    return v, f


def test_engine_thread_count_triangle_count_and_refusal_sentences():
    v, f = _cube_mesh(0.0, 10.0)
    assert OcclusionEngine(v, f, n_threads=3).n_threads == 3
    assert OcclusionEngine(v, f, n_threads=0).n_threads == 1  # at least one thread
    assert OcclusionEngine(v, f).n_threads == vis.DEFAULT_THREADS
    assert OcclusionEngine(v, f).n_triangles == 12
    with pytest.raises(ValueError) as info:
        OcclusionEngine(np.array([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]]), [[0, 1, 2]])
    assert str(info.value) == "occlusion mesh has non-finite vertex coordinates"
    with pytest.raises(ValueError) as info:
        OcclusionEngine(np.eye(3), [[0, 1, 3]])
    assert str(info.value) == "occlusion mesh has face indices outside the vertex array"


@pytest.mark.parametrize("n_threads", [None, 1, 2])
def test_occluded_honours_the_segment_length_on_every_path(n_threads):
    """Rays along +x towards the cube [0, 10]^3 from x = -5: a segment of 4 m stops 1 m short
    of the face, one of 6 m reaches 1 m into it, a half-line (inf) hits it; rays at y = 20
    miss. The batch is large enough (PARALLEL_MIN_RAYS) for the threaded path."""
    eng = OcclusionEngine(*_cube_mesh(0.0, 10.0), n_threads=2)
    n = vis.PARALLEL_MIN_RAYS + 4
    kind = np.arange(n) % 4
    origins = np.zeros((n, 3))
    origins[:, 0] = -5.0
    origins[:, 1] = np.where(kind == 3, 20.0, 5.0)
    origins[:, 2] = 5.0
    u = np.tile([1.0, 0.0, 0.0], (n, 1))
    length = np.choose(kind, [4.0, 6.0, np.inf, np.inf])
    got = eng.occluded(origins, u, length, n_threads=n_threads)
    assert got.dtype == np.bool_
    np.testing.assert_array_equal(got, (kind == 1) | (kind == 2))
    empty = eng.occluded(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    assert empty.shape == (0,) and empty.dtype == np.bool_
    bare = OcclusionEngine(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    none = bare.occluded(origins[:3], u[:3], length[:3])
    assert none.dtype == np.bool_ and not none.any()


def test_los_pairs_threaded_path_returns_booleans():
    city = city_of([box(0.0, -20.0, 10.0, 20.0)], [15.0])
    n = vis.PARALLEL_MIN_RAYS + 2
    rx = np.tile([-5.0, 0.0, 1.5], (n, 1))
    src = np.where((np.arange(n) % 2 == 0)[:, None], [[30.0, 0.0, 1.5]], [[-5.0, 0.0, 40.0]])
    los = vis.los_pairs(city.engine, rx, src, n_threads=2)
    assert los.dtype == np.bool_
    np.testing.assert_array_equal(los, np.arange(n) % 2 == 1)
    # a small batch with a source on the receiver (no segment left): still booleans
    mixed = vis.los_pairs(city.engine, rx[:3], np.array([rx[0], src[0], src[1]]))
    assert mixed.dtype == np.bool_
    np.testing.assert_array_equal(mixed, [True, False, True])
    # integer coordinates are metres like any others
    ints = vis.los_pairs(city.engine, [[-5, 0, 2], [-5, 0, 2]], [[30, 0, 2], [-5, 0, 40]])
    np.testing.assert_array_equal(ints, [False, True])
    blocked = segment_blocked_by_prisms_exact(
        [[-5, 0, 2], [-5, 0, 2]], [[30, 0, 2], [-5, 0, 40]], city.footprints_enu_m, [0], [15]
    )
    np.testing.assert_array_equal(blocked, [True, False])
    # a single point may be given as a (3,) array
    one = vis.los_pairs(city.engine, rx[0], src[0])
    assert one.shape == (1,) and not one[0]
    fps, h = city.footprints_enu_m, city.heights_m
    assert segment_blocked_by_prisms_exact(rx[0], src[0], fps, city.base_m, h).tolist() == [True]


# ------------------------------------------------------------------ erosion


def test_graze_shrunk_prisms_by_one_metre_drops_thin_and_low_parts():
    """A 10 m square eroded by 1 m is 8 m wide (64 m^2) and 1 m lower; a 2.5 m square keeps
    a 0.5 m one (0.25 m^2); a 1 m tall prism is gone (roof at its base), a 1.5 m one is 0.5 m
    tall; with zero tolerance the prisms come back unchanged."""
    fps = [box(0, 0, 10, 10), box(20, 0, 22.5, 2.5), box(40, 0, 50, 10), box(60, 0, 70, 10)]
    base = [0.0, 0.0, 3.0, 0.0]
    heights = [5.0, 5.0, 1.0, 1.5]
    out, b, h = graze_shrunk_prisms(fps, base, heights, 1.0)
    np.testing.assert_allclose([p.area for p in out], [64.0, 0.25, 64.0], rtol=1e-12)
    np.testing.assert_allclose(h, [4.0, 4.0, 0.5])
    np.testing.assert_array_equal(b, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(out[2].bounds, (61.0, 1.0, 69.0, 9.0))
    same, b0, h0 = graze_shrunk_prisms(fps, base, heights, 0.0)
    assert len(same) == 4 and all(p.equals(q) for p, q in zip(same, fps, strict=True))
    np.testing.assert_array_equal(b0, base)
    np.testing.assert_array_equal(h0, heights)
    _, b_int, h_int = graze_shrunk_prisms(fps[:1], [0], [5], 0.0)  # integers in, floats out
    assert b_int.dtype == np.float64 and h_int.dtype == np.float64


# ------------------------------------------------------------------ exact oracle, exact cases


def _oracle(rx, src, fps, base, heights, **kw):
    return segment_blocked_by_prisms_exact(
        np.asarray(rx, dtype=float), np.asarray(src, dtype=float), fps, base, heights, **kw
    )


def test_oracle_uses_the_graze_tolerance_it_is_given():
    """A street-level segment 5 mm inside the south wall of [0, 10]^2: blocked by the
    un-eroded prism, free once the prism is eroded by 1 cm (the default)."""
    fps, base, heights = [box(0.0, 0.0, 10.0, 10.0)], [0.0], [10.0]
    rx, src = [[-5.0, 0.005, 5.0]], [[15.0, 0.005, 5.0]]
    assert _oracle(rx, src, fps, base, heights, graze_tolerance_m=0.0).item()
    assert not _oracle(rx, src, fps, base, heights).item()


def test_oracle_roof_crossing_number_on_hand_built_footprints():
    """Vertical segments from 30 m down to 5 m through the roof plane (10 m) of hand-built
    footprints, inside and outside, checked against shapely's point-in-polygon and Embree.

    * left of a square: the crossing ray to +x meets two edges (even: outside);
    * a pentagon whose vertex (12, 5) lies on the crossing ray from (5, 5) (counted once);
    * a triangle with edges of exactly unit height (dy = 1);
    * a U whose left prong's crossing ray meets three edges."""
    shapes = {
        "square": (box(0.0, 0.0, 10.0, 10.0), [(-5.0, 5.0), (5.0, 5.0), (15.0, 5.0)]),
        "pentagon": (
            Polygon([(0, 0), (10, 0), (12, 5), (10, 10), (0, 10)]),
            [(5.0, 5.0), (11.0, 5.0), (-3.0, 5.0), (13.0, 5.0)],
        ),
        "triangle": (
            Polygon([(0, 0), (4, 0), (2, 1)]),
            [(3.5, 0.5), (0.5, 0.5), (2.0, 0.5), (3.2, 0.5), (0.8, 0.5)],
        ),
        # a U open to the north: from the left prong the ray crosses three edges (odd)
        "u_shape": (
            Polygon([(0, 0), (10, 0), (10, 10), (6, 10), (6, 4), (4, 4), (4, 10), (0, 10)]),
            [(2.0, 7.0), (5.0, 7.0), (8.0, 7.0), (5.0, 2.0), (-2.0, 7.0)],
        ),
    }
    for name, (poly, xy) in shapes.items():
        xy = np.array(xy)
        rx = np.column_stack([xy, np.full(len(xy), 30.0)])
        src = np.column_stack([xy, np.full(len(xy), 5.0)])
        expected = shapely.contains_xy(poly, xy[:, 0], xy[:, 1])
        assert expected.any() and not expected.all(), name
        got = _oracle(rx, src, [poly], [0.0], [10.0], graze_tolerance_m=0.0)
        np.testing.assert_array_equal(got, expected, err_msg=name)
        if name != "triangle":  # the triangle is too thin for the default erosion to be moot
            emb, ora = los_both(city_of([poly], [10.0]), rx, src)
            np.testing.assert_array_equal(emb, ~expected, err_msg=name)
            np.testing.assert_array_equal(ora, ~expected, err_msg=name)


def test_oracle_unit_length_crossings_of_a_wall_and_of_a_roof():
    """Segments of exactly 1 m (no start offset, no erosion): into a 1 m square through its
    north wall (clockwise ring, the wall's 2-D cross product is exactly 1), and up through
    the roof of a prism floating 2-2.5 m above the street (dz = +1)."""
    cw = Polygon([(5, 0), (5, 1), (6, 1), (6, 0)])  # clockwise
    exact = {"graze_tolerance_m": 0.0, "ray_start_offset_m": 0.0}
    assert _oracle([[5.5, 1.5, 0.5]], [[5.5, 0.5, 0.5]], [cw], [0.0], [1.0], **exact).item()
    assert not _oracle([[5.5, 1.5, 0.5]], [[5.5, 1.2, 0.5]], [cw], [0.0], [1.0], **exact).item()
    up = _oracle([[5.5, 0.5, 1.75]], [[5.5, 0.5, 2.75]], [cw], [2.0], [0.5], **exact)
    assert up.item()
    assert not _oracle([[7.5, 0.5, 1.75]], [[7.5, 0.5, 2.75]], [cw], [2.0], [0.5], **exact).item()


def test_oracle_counts_touching_as_blocked_without_erosion_or_offset():
    """With no erosion and no start offset the oracle's intervals are closed (its docstring:
    ``0 <= t <= 1``, ``base <= z <= top``): a segment that ends on a wall, starts on one,
    runs along the roof or the base level, or starts / ends on the roof is blocked; the
    default 1 mm start offset frees a receiver on a wall or a roof looking away (rule 1)."""
    fps, base, heights = [box(0.0, 0.0, 10.0, 10.0)], [0.0], [10.0]
    exact = {"graze_tolerance_m": 0.0, "ray_start_offset_m": 0.0}
    touching = [
        ((-5.0, 5.0, 5.0), (0.0, 5.0, 5.0)),  # ends on the west wall
        ((0.0, 5.0, 5.0), (-5.0, 5.0, 5.0)),  # starts on it, looking away
        ((-5.0, 5.0, 10.0), (15.0, 5.0, 10.0)),  # at roof height across the walls
        ((-5.0, 5.0, 0.0), (15.0, 5.0, 0.0)),  # at base level across the walls
        ((5.0, 5.0, 10.0), (5.0, 5.0, 20.0)),  # starts on the roof, going up
        ((5.0, 5.0, 20.0), (5.0, 5.0, 10.0)),  # ends on the roof
    ]
    rx = np.array([r for r, _ in touching])
    src = np.array([s for _, s in touching])
    np.testing.assert_array_equal(_oracle(rx, src, fps, base, heights, **exact), True)
    clear = _oracle(rx[[1, 4]], src[[1, 4]], fps, base, heights, graze_tolerance_m=0.0)
    np.testing.assert_array_equal(clear, False)
    # a hair above the roof: free; a source 0.5 mm in front of the wall: free (the segment
    # ends at the source, it is not stretched by the start offset)
    free = _oracle([[-5.0, 5.0, 10.001]], [[15.0, 5.0, 10.001]], fps, base, heights, **exact)
    assert not free.item()
    near = _oracle([[-5.0, 5.0, 5.0]], [[-0.5e-3, 5.0, 5.0]], fps, base, heights, **exact)
    assert not near.item()
    near = _oracle(
        [[-5.0, 5.0, 5.0]], [[-0.5e-3, 5.0, 5.0]], fps, base, heights, graze_tolerance_m=0.0
    )
    assert not near.item()


def test_float32_rays_are_the_float64_rays_rounded_once():
    # what Embree is given: float32, C-contiguous, writeable arrays holding the float64 rays
    # of _segments rounded once; a source at the receiver and one inside the start offset
    # get lengths <= 0 (not traced), the others their distance less the offset
    rx = np.array([[0.0, 0.0, 1.5], [10.0, -3.0, 1.5], [1.0, 2.0, 1.5], [5.0, 5.0, 1.5]])
    src = np.array([[0.0, 0.0, 1.5], [10.0, -3.0, 1.5005], [1.0, 2.0, 21_501.5], [5e6, 2e7, 3e6]])
    o64, u64, l64 = vis._segments(rx, src, vis.RAY_START_OFFSET_M)
    o32, u32, l32 = vis._segments_f32(rx, src, vis.RAY_START_OFFSET_M)
    for a32, a64 in ((o32, o64), (u32, u64), (l32, l64)):
        assert a32.dtype == np.float32 and a32.flags.c_contiguous and a32.flags.writeable
        assert a32.shape == a64.shape
        assert a32.tobytes() == a64.astype(np.float32).tobytes()
    assert l32[0] < 0 and l32[1] < 0 and l32[2] > 0 and l32[3] > 0
    assert l32[2] == np.float32(21_500.0 - vis.RAY_START_OFFSET_M)
