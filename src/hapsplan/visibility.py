"""Line-of-sight (LOS) tests between street receivers and GNSS/HAPS sources.

A link is LOS when the straight segment from the receiver to the source meets no
occluder of the city model. The production engine is Embree (via ``embreex``) running
``OCCLUDED`` queries on finite segments; :func:`segment_blocked_by_prisms_exact` is an
independent float64 reference for 2.5D (extruded-footprint) cities used as the test
oracle.

Grazing-ray rule
----------------
When a segment merely touches a building (it runs along a wall, through a roof edge or a
corner), whether the link is LOS is not defined by the geometry, and float32 ray tracers
answer either way depending on rounding (``docs/theory.md`` §6). hapsplan fixes the answer,
engine-independently, as follows:

1. Each segment starts :data:`RAY_START_OFFSET_M` (1 mm) from the receiver, towards the
   source, so a receiver standing on a surface never occludes itself.
2. For 2.5D cities the occluders are the building prisms *shrunk* by
   :data:`GRAZE_TOLERANCE_M` (1 cm): footprints are eroded by 1 cm (mitred inward
   buffer, which stays at least 1 cm inside the original boundary) and roofs are lowered
   by 1 cm (:func:`graze_shrunk_prisms`).

Any segment that stays outside the interior of the original prisms is therefore at least
1 cm from every occluder, so a ray that grazes an edge, a corner or a face within that
tolerance is **LOS**, in every engine. Only segments that penetrate a building by more than
about 1 cm are NLOS. A 1 cm tolerance is far below the accuracy of any city model
(footprints simplified to about 1 m) and well above Embree's float32 precision in the local
frame (about 0.2 mm at 2 km; float32 and float64 engines disagree only on rays within about
1 cm of an edge, ``docs/theory.md`` §6). The same rule is used by the exact oracle, so both engines
answer the same question. General meshes (``City.from_mesh``/``from_mitsuba``) cannot be
eroded robustly; for them only rule 1 applies and a ray within about 0.2 mm of an edge
may go either way (float32 rounding).

Segments to satellites at 20,000 km are handled exactly: directions and lengths are
computed in float64 from local coordinates and only then cast to float32; Embree's
``tfar`` bounds the hit distance and does not enter the intersection arithmetic.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

# The elevation mask is part of the visibility API; its one implementation is in geodesy, so
# that orbits, visibility and the scenario share it (docs/theory.md §2).
from hapsplan.geodesy import elevation_mask

__all__ = [
    "RAY_START_OFFSET_M",
    "GRAZE_TOLERANCE_M",
    "PARALLEL_MIN_RAYS",
    "DEFAULT_THREADS",
    "OcclusionEngine",
    "graze_shrunk_prisms",
    "los_matrix",
    "los_pairs",
    "los_segments",
    "elevation_mask",
    "split_over_threads",
    "segment_blocked_by_prisms_exact",
]

#: Distance [m] from the receiver at which every segment starts (grazing rule 1).
RAY_START_OFFSET_M = 1.0e-3
#: Erosion of 2.5D occluders [m]: footprints buffered inward and roofs lowered by this
#: much, so that segments touching a building within this tolerance are LOS (rule 2).
GRAZE_TOLERANCE_M = 1.0e-2
#: Batches with at least this many rays are split over threads (embreex releases the GIL).
#: One candidate batch of the default run is about 20,000 rays; below a few thousand the
#: hand-off to a worker costs more than it saves.
PARALLEL_MIN_RAYS = 4_096
#: Default number of threads for large batches: 2, or 1 on a single-core machine.
DEFAULT_THREADS = max(1, min(2, os.cpu_count() or 1))
#: Work items per thread when a batch is split (balances LOS rays, which traverse the whole
#: scene, against NLOS rays, which stop at the first hit).
_CHUNKS_PER_THREAD = 4
#: Smallest work item when a batch is split [rays]: a batch of one objective call (~20,000
#: rays) goes out as one chunk per thread, the per-chunk overhead being worth more than the
#: balance (raw-embreex ratio 0.62 -> 0.76 at 21,000 rays on 2 threads).
_MIN_CHUNK_RAYS = 16_384
_POOLS: dict[int, ThreadPoolExecutor] = {}


def _pool(n_threads: int) -> ThreadPoolExecutor:
    """A process-wide thread pool of ``n_threads`` workers, created on first use."""
    pool = _POOLS.get(n_threads)
    if pool is None:
        pool = _POOLS[n_threads] = ThreadPoolExecutor(
            max_workers=n_threads,  # pragma: no mutate (§2.3-12)
            thread_name_prefix="hapsplan-embree",  # pragma: no mutate (§2.3-12)
        )
    return pool


#: Set on a thread while it runs a share of a split batch: nested batches stay on it.
_IN_SPLIT = threading.local()


def _nested() -> bool:
    """Whether the calling thread is already running a share of a split batch."""
    return getattr(_IN_SPLIT, "active", False)  # pragma: no mutate (§2.3-12)


def split_over_threads(
    n: int, threads: int, work: Callable[[slice], None], *, n_chunks: int | None = None
) -> None:
    """Run ``work(chunk)`` over contiguous chunks of ``range(n)`` on ``threads`` threads.

    The calling thread is one of them and the others come from a process-wide pool, so a
    batch costs one hand-off per extra thread. Chunks are taken from a shared queue, so a thread
    that drew cheap (occluded) rays takes more chunks. The chunks cover ``range(n)`` exactly
    once, so the result does not depend on ``threads``. Inside ``work`` a nested split (e.g.
    the LOS batch of one chunk of candidates) runs on the calling thread.

    Parameters
    ----------
    n : int
        Number of items.
    threads : int
        Threads to use (1 runs ``work(slice(0, n))`` here).
    work : callable
        ``work(slice)``; called once per chunk, from several threads at once.
    n_chunks : int, optional
        Number of chunks (default: about :data:`_CHUNKS_PER_THREAD` per thread, each of at
        least :data:`_MIN_CHUNK_RAYS` items).
    """
    if n_chunks is None:
        n_chunks = min(threads * _CHUNKS_PER_THREAD, n // _MIN_CHUNK_RAYS)
    n_chunks = min(max(threads, n_chunks), max(n, 1))
    if threads <= 1 or n_chunks <= 1 or _nested():
        work(slice(0, n))  # pragma: no mutate (§2.3-12)
        return
    bounds = np.linspace(0, n, n_chunks + 1)
    queue = iter(range(n_chunks))  # next() on a range iterator is atomic under the GIL

    def drain() -> None:
        _IN_SPLIT.active = True
        try:
            for k in queue:
                work(slice(int(bounds[k]), int(bounds[k + 1])))
        finally:
            _IN_SPLIT.active = False  # pragma: no mutate (§2.3-12)

    pool = _pool(threads - 1)  # pragma: no mutate (§2.3-12)
    helpers = [pool.submit(drain) for _ in range(threads - 1)]  # pragma: no mutate (§2.3-12)
    try:
        drain()
    finally:
        for f in helpers:
            # A helper that has not started (its pool is busy, e.g. when called from a worker
            # of that pool) is cancelled: the queue is already empty, and waiting could hang.
            if not f.cancel():
                f.result()


def _f32(a: ArrayLike) -> NDArray[np.float32]:
    """A C-contiguous, writeable float32 array (what embreex's buffers require)."""
    arr = np.ascontiguousarray(a, dtype=np.float32)
    return arr if arr.flags.writeable else arr.copy()  # pragma: no mutate (§2.3-9)


class OcclusionEngine:
    """Embree occlusion queries against one static triangle mesh.

    The mesh is copied once into an Embree scene as float32 vertices. Keep coordinates
    local (the city's ENU frame, metres about a nearby origin) so float32 resolves about
    0.2 mm.

    Parameters
    ----------
    vertices_m : (V, 3) float
        Vertex positions in the local frame [m].
    faces : (F, 3) int
        Vertex indices of each triangle.
    n_threads : int, optional
        Threads used for batches of at least :data:`PARALLEL_MIN_RAYS` rays. Defaults to
        :data:`DEFAULT_THREADS`. Results do not depend on it.

    Notes
    -----
    Uses ``embreex.rtcore_scene.EmbreeScene.run(origins, dirs, dists=lengths,
    query='OCCLUDED')``, which returns ``0`` for an occluded ray and ``-1`` for a free one
    (checked against embreex 4.4). The query stops at the first hit and honours the finite
    segment length ``dists``. A mesh without triangles is valid and occludes nothing.
    """

    def __init__(self, vertices_m: ArrayLike, faces: ArrayLike, *, n_threads: int | None = None):
        from embreex import mesh_construction, rtcore_scene

        v = np.asarray(vertices_m, dtype=np.float64).reshape(-1, 3)  # pragma: no mutate (§2.3-9)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)  # pragma: no mutate (§2.3-9)
        if not np.all(np.isfinite(v)):
            raise ValueError("occlusion mesh has non-finite vertex coordinates")
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError("occlusion mesh has face indices outside the vertex array")
        self.n_threads = DEFAULT_THREADS if n_threads is None else max(1, int(n_threads))
        self.n_triangles = len(f)
        self._scene = self._mesh = None
        if len(f):
            self._scene = rtcore_scene.EmbreeScene()
            # Kept on the engine so the geometry lives as long as the scene.
            self._mesh = mesh_construction.TriangleMesh(
                self._scene,
                v.astype(np.float32),  # pragma: no mutate (§2.3-9)
                f.astype(np.int32),  # pragma: no mutate (§2.3-9)
            )

    def _run(self, o: np.ndarray, d: np.ndarray, L: np.ndarray) -> np.ndarray:
        return self._scene.run(o, d, dists=L, query="OCCLUDED") >= 0  # pragma: no mutate (§2.3-9)

    def occluded(
        self,
        origins_m: ArrayLike,
        directions_unit: ArrayLike,
        lengths_m: ArrayLike,
        *,
        n_threads: int | None = None,
    ) -> NDArray[np.bool_]:
        """Whether each segment ``origin + t * direction, 0 <= t <= length`` hits the mesh.

        Parameters
        ----------
        origins_m : (R, 3) float
            Segment starts [m] in the mesh frame.
        directions_unit : (R, 3) float
            Unit directions [-] (computed in float64 by the caller, cast here).
        lengths_m : (R,) float
            Segment lengths [m]; ``np.inf`` for a half-line.
        n_threads : int, optional
            Overrides the engine's thread count for this call.

        Returns
        -------
        (R,) bool
            True where the segment is occluded.
        """
        o32 = _f32(origins_m).reshape(-1, 3)  # pragma: no mutate (§2.3-9)
        d32 = _f32(directions_unit).reshape(-1, 3)  # pragma: no mutate (§2.3-9)
        n = len(o32)
        L32 = _f32(np.broadcast_to(lengths_m, (n,)))
        if self._scene is None or n == 0:
            return np.zeros(n, dtype=bool)
        threads = self.n_threads if n_threads is None else n_threads  # pragma: no mutate (§2.3-12)
        threads = max(1, int(threads))  # pragma: no mutate (§2.3-12)
        if threads == 1 or n < PARALLEL_MIN_RAYS or _nested():  # pragma: no mutate (§2.3-12)
            return self._run(o32, d32, L32)
        out = np.empty(n, dtype=bool)

        def work(s: slice) -> None:
            out[s] = self._run(o32[s], d32[s], L32[s])

        split_over_threads(n, threads, work)
        return out


def _segments(
    rx_enu_m: NDArray[np.float64], src_enu_m: NDArray[np.float64], start_offset_m: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Offset segment starts, unit directions and remaining lengths, in float64.

    A zero-length segment gets direction 0 and length ``-start_offset_m``.
    """
    d = src_enu_m - rx_enu_m
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))  # pragma: no mutate (§2.3-7)
    inv = np.zeros_like(dist)
    np.divide(1.0, dist, out=inv, where=dist > 0.0)  # pragma: no mutate (§2.3-13)
    d *= inv[:, None]
    origins = d * start_offset_m
    origins += rx_enu_m
    return origins, d, dist - start_offset_m


def _segments_f32(
    rx_enu_m: NDArray[np.float64], src_enu_m: NDArray[np.float64], start_offset_m: float
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    """:func:`_segments` rounded to float32 (what Embree takes), without float64 copies.

    The arithmetic is the same float64 arithmetic; each result is rounded to float32 once, as
    it is written (a ufunc with a float32 ``out`` computes in float64 and casts), so the rays
    are those of ``_segments(...)`` cast with ``astype(np.float32)``, bit for bit. A length is
    positive in float32 exactly when it is in float64 (a nonzero ``dist - offset`` is at least
    an ulp of the offset, far above float32's smallest subnormal).
    """
    return _segments_f32_from(rx_enu_m, src_enu_m - rx_enu_m, start_offset_m)


def _segments_f32_from(
    rx_enu_m: NDArray[np.float64], d: NDArray[np.float64], start_offset_m: float
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    """:func:`_segments_f32` from receivers and their displacements ``d = src - rx``, (R, 3).

    ``d`` is overwritten (with the unit directions in float64).
    """
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))  # pragma: no mutate (§2.3-7)
    inv = np.zeros_like(dist)
    np.divide(1.0, dist, out=inv, where=dist > 0.0)  # pragma: no mutate (§2.3-13)
    d *= inv[:, None]
    n = len(d)
    origins = np.empty((n, 3), dtype=np.float32)
    np.add(d * start_offset_m, rx_enu_m, out=origins)
    lengths = np.empty(n, dtype=np.float32)
    np.subtract(dist, start_offset_m, out=lengths)
    return origins, d.astype(np.float32), lengths


def _as_points(a: ArrayLike, name: str) -> NDArray[np.float64]:
    p = np.asarray(a, dtype=np.float64)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {np.shape(a)}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} has non-finite coordinates")
    return p


def los_pairs(
    engine: OcclusionEngine,
    rx_enu_m: ArrayLike,
    src_enu_m: ArrayLike,
    *,
    n_threads: int | None = None,
) -> NDArray[np.bool_]:
    """Elementwise LOS between receiver ``i`` and source ``i``.

    Parameters
    ----------
    engine : OcclusionEngine
        Occluders in the same ENU frame.
    rx_enu_m : (R, 3) float
        Receiver positions [m].
    src_enu_m : (R, 3) float
        Source positions [m] (a HAPS at 20 km, a satellite at 20,000 km, or a point in
        the city).
    n_threads : int, optional
        Threads for large batches; the answer does not depend on it.

    Returns
    -------
    (R,) bool
        True = line of sight: the finite segment receiver -> source (started
        :data:`RAY_START_OFFSET_M` off the receiver) meets no occluder. A source closer than
        that offset is LOS.
    """
    rx = _as_points(rx_enu_m, "rx_enu_m")
    src = _as_points(src_enu_m, "src_enu_m")
    if rx.shape != src.shape:
        raise ValueError(f"rx_enu_m {rx.shape} and src_enu_m {src.shape} must match")
    return los_segments(engine, rx, src - rx, n_threads=n_threads)  # pragma: no mutate (§2.3-12)


def los_segments(
    engine: OcclusionEngine,
    rx_enu_m: NDArray[np.float64],
    d_enu_m: NDArray[np.float64],
    *,
    n_threads: int | None = None,
) -> NDArray[np.bool_]:
    """:func:`los_pairs` of receivers and their displacements to the sources, unchecked.

    For callers that already hold the end points (the scenario's HAPS links): with
    ``d_enu_m = src - rx`` the verdicts are those of ``los_pairs(engine, rx, src)``, bit for
    bit (the same rays). The inputs are not checked: they must be finite, C-contiguous
    float64, and ``d_enu_m`` is overwritten.

    Parameters
    ----------
    engine : OcclusionEngine
        Occluders in the same ENU frame.
    rx_enu_m : (R, 3) float
        Receiver positions [m].
    d_enu_m : (R, 3) float
        Source minus receiver [m].
    n_threads : int, optional
        Threads for large batches; the answer does not depend on it.

    Returns
    -------
    (R,) bool
        True = line of sight.
    """
    n = len(d_enu_m)
    threads = engine.n_threads if n_threads is None else n_threads  # pragma: no mutate (§2.3-12)
    threads = max(1, int(threads))  # pragma: no mutate (§2.3-12)
    if threads == 1 or n < PARALLEL_MIN_RAYS or _nested():  # pragma: no mutate (§2.3-12)
        return _los_serial(engine, rx_enu_m, d_enu_m)
    # Split the whole pipeline (float64 set-up, cast, Embree) over the threads.
    out = np.empty(n, dtype=bool)

    def work(s: slice) -> None:
        out[s] = _los_serial(engine, rx_enu_m[s], d_enu_m[s])

    split_over_threads(n, threads, work)
    return out


def _los_serial(
    engine: OcclusionEngine, rx: NDArray[np.float64], d: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """LOS of segments (receivers and displacements ``src - rx``) on the calling thread."""
    origins, u, length = _segments_f32_from(rx, d, RAY_START_OFFSET_M)
    live = length > 0.0  # pragma: no mutate (§2.3-13)
    if live.all():
        return ~engine.occluded(origins, u, length, n_threads=1)  # pragma: no mutate (§2.3-12)
    los = np.ones(len(length), dtype=bool)
    if np.any(live):
        los[live] = ~engine.occluded(
            origins[live],
            u[live],
            length[live],
            n_threads=1,  # pragma: no mutate (§2.3-12)
        )
    return los


def los_matrix(
    engine: OcclusionEngine,
    rx_enu_m: ArrayLike,
    src_enu_m: ArrayLike,
    *,
    n_threads: int | None = None,
) -> NDArray[np.bool_]:
    """LOS between every receiver and every source.

    Parameters
    ----------
    engine : OcclusionEngine
        Occluders in the same ENU frame.
    rx_enu_m : (N, 3) float
        Receiver positions [m].
    src_enu_m : (M, 3) float
        Source positions [m].
    n_threads : int, optional
        Threads for large batches; the answer does not depend on it.

    Returns
    -------
    (N, M) bool
        True = line of sight (see :func:`los_pairs`).
    """
    rx = _as_points(rx_enu_m, "rx_enu_m")
    src = _as_points(src_enu_m, "src_enu_m")
    n, m = len(rx), len(src)
    rr = np.repeat(rx, m, axis=0)  # receiver i for sources 0..m-1, then receiver i + 1
    ss = np.tile(src, (n, 1))
    los = los_pairs(engine, rr, ss, n_threads=n_threads)  # pragma: no mutate (§2.3-12)
    return los.reshape(n, m)


def graze_shrunk_prisms(
    footprints: Sequence[shapely.Polygon],
    base_m: ArrayLike,
    heights_m: ArrayLike,
    tolerance_m: float = GRAZE_TOLERANCE_M,
) -> tuple[tuple[shapely.Polygon, ...], NDArray[np.float64], NDArray[np.float64]]:
    """Erode 2.5D prisms for the grazing rule (module docstring, rule 2).

    Parameters
    ----------
    footprints : sequence of shapely.Polygon
        Footprints in the ENU plane [m].
    base_m, heights_m : (K,) float
        Prism bottom (ENU up) and height above it [m].
    tolerance_m : float
        Erosion [m]. Zero returns the input unchanged.

    Returns
    -------
    footprints : tuple of shapely.Polygon
        Footprints buffered inward by ``tolerance_m`` (mitred joins, so every point stays at
        least ``tolerance_m`` inside the original). An eroded footprint that splits gives
        several polygons; one thinner than ``2 * tolerance_m`` disappears.
    base_m, heights_m : (K',) float
        Bottoms and heights (roofs lowered by ``tolerance_m``) of the returned polygons [m].
    """
    base = np.asarray(base_m, dtype=np.float64)
    height = np.asarray(heights_m, dtype=np.float64)
    if tolerance_m == 0.0:
        return tuple(footprints), base.copy(), height.copy()
    shrunk = shapely.buffer(list(footprints), -tolerance_m, join_style="mitre")
    parts, index = shapely.get_parts(shrunk, return_index=True)
    keep = (shapely.get_type_id(parts) == 3) & (shapely.area(parts) > 0.0)
    parts, index = parts[keep], index[keep]
    h = height[index] - tolerance_m
    ok = h > 0.0
    return tuple(parts[ok]), base[index][ok], h[ok]


def _prism_edges(
    footprints: Sequence[shapely.Polygon],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Ring edges (a, b) of all footprints, and the footprint of each edge."""
    rings, ring_poly = shapely.get_rings(list(footprints), return_index=True)
    coords, ring_of = shapely.get_coordinates(rings, return_index=True)
    # Consecutive coordinates of one (closed) ring form an edge.
    same = ring_of[1:] == ring_of[:-1]
    a = coords[:-1][same]
    b = coords[1:][same]
    return a, b, ring_poly[ring_of[:-1][same]]


def segment_blocked_by_prisms_exact(
    rx_enu_m: ArrayLike,
    src_enu_m: ArrayLike,
    footprints: Sequence[shapely.Polygon],
    base_m: ArrayLike,
    heights_m: ArrayLike,
    *,
    graze_tolerance_m: float = GRAZE_TOLERANCE_M,
    ray_start_offset_m: float = RAY_START_OFFSET_M,
    max_pairs: int = 2_000_000,  # pragma: no mutate (§2.3-12)
) -> NDArray[np.bool_]:
    """Exact float64 reference: is each receiver-source segment blocked by 2.5D prisms?

    Pure numpy, vectorised over segments x wall edges in chunks; independent of Embree
    (slow: about 10^4-10^5 segments/s; use it as a test oracle and for tiny cities).

    A segment ``P(t) = p0 + t (p1 - p0), 0 <= t <= 1`` is blocked iff it

    * crosses a wall rectangle ``edge x [base, base + height]`` (2D segment-segment
      intersection, then ``base <= z(t) <= top``), or
    * passes through the roof polygon of a prism (``z(t) = top`` at a point inside the
      footprint, by the crossing-number test), which catches segments that end inside a
      building.

    The receiver must be outside every building. The grazing rule of this module is applied
    first (start offset, eroded prisms), so the answer matches
    :class:`OcclusionEngine` on the mesh of :func:`graze_shrunk_prisms`.

    Parameters
    ----------
    rx_enu_m, src_enu_m : (R, 3) float
        Segment ends, receiver then source [m].
    footprints : sequence of shapely.Polygon
        Original (un-eroded) footprints in the ENU plane [m], holes allowed.
    base_m, heights_m : (K,) float
        Prism bottoms (ENU up) and heights [m].
    graze_tolerance_m : float
        Erosion of the prisms [m] (:data:`GRAZE_TOLERANCE_M`).
    ray_start_offset_m : float
        Start offset of each segment [m] (:data:`RAY_START_OFFSET_M`).
    max_pairs : int
        Segment x edge pairs evaluated per chunk (memory bound).

    Returns
    -------
    (R,) bool
        True where the segment is blocked (NLOS).
    """
    rx = _as_points(rx_enu_m, "rx_enu_m")
    src = _as_points(src_enu_m, "src_enu_m")
    if rx.shape != src.shape:
        raise ValueError(f"rx_enu_m {rx.shape} and src_enu_m {src.shape} must match")
    fps, base, height = graze_shrunk_prisms(footprints, base_m, heights_m, graze_tolerance_m)
    blocked = np.zeros(len(rx), dtype=bool)
    if not fps:
        return blocked
    origins, u, length = _segments(rx, src, ray_start_offset_m)
    live = np.flatnonzero(length > 0.0)  # pragma: no mutate (§2.3-13)
    p0 = origins[live]
    dvec = u[live] * length[live, None]  # p1 - p0
    a, b, poly = _prism_edges(fps)
    e = b - a
    lo = base[poly]
    hi = base[poly] + height[poly]
    n_poly = len(fps)
    # Edges are grouped by footprint in order, so reduceat sums each footprint's edges.
    first_edge = np.searchsorted(poly, np.arange(n_poly))
    step = max(1, max_pairs // max(1, len(a)))  # pragma: no mutate (§2.3-12)
    # Divisions by zero (parallel edges, level segments, horizontal edges) give inf/nan that
    # the masks drop (a horizontal edge never straddles the crossing ray).
    with np.errstate(invalid="ignore", divide="ignore"):  # pragma: no mutate (§2.3-13)
        inv_ey = 1.0 / e[:, 1]
        for i0 in range(0, len(live), step):
            s = slice(i0, i0 + step)  # pragma: no mutate (§2.3-12)
            q0 = p0[s][:, None, :]  # (r, 1, 3)
            dq = dvec[s][:, None, :]
            # Walls: solve q0 + t d = a + w e in the plane.
            denom = dq[..., 0] * e[:, 1] - dq[..., 1] * e[:, 0]
            ax = a[:, 0] - q0[..., 0]
            ay = a[:, 1] - q0[..., 1]
            t = (ax * e[:, 1] - ay * e[:, 0]) / denom
            w = (ax * dq[..., 1] - ay * dq[..., 0]) / denom
            z = q0[..., 2] + t * dq[..., 2]
            wall = (denom != 0.0) & (t >= 0.0) & (t <= 1.0)
            wall &= (w >= 0.0) & (w <= 1.0)  # pragma: no mutate (§2.3-13)
            wall &= (z >= lo) & (z <= hi)
            hit = wall.any(axis=1)
            # Roofs: the point where the segment reaches each prism's roof plane.
            tr = (hi - q0[..., 2]) / dq[..., 2]
            tr_ok = (dq[..., 2] != 0.0) & (tr >= 0.0) & (tr <= 1.0)
            qx = q0[..., 0] + tr * dq[..., 0]
            qy = q0[..., 1] + tr * dq[..., 1]
            straddle = (a[:, 1] > qy) != (b[:, 1] > qy)
            x_cross = a[:, 0] + (qy - a[:, 1]) * e[:, 0] * inv_ey
            crossing = straddle & (qx < x_cross)  # pragma: no mutate (§2.3-13)
            crossing &= tr_ok
            parity = np.add.reduceat(crossing, first_edge, axis=1) % 2  # int64 counts
            hit |= (parity == 1).any(axis=1)
            blocked[live[s]] = hit
    return blocked
