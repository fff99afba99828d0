"""Shared helpers of the benchmark suite: timing, tables, CSV files, slopes, synthetic cities.

Not part of the package and not collected by pytest. Every figure is a best-of-N wall time
measured with ``time.perf_counter``; ratios are taken against a baseline measured in the same
process, interleaved with the measured code, so that a busy machine does not mislead.
"""

from __future__ import annotations

import csv
import math
import os
import platform
import resource
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: Where results go; ``HAPSPLAN_BENCH_RESULTS`` overrides it (e.g. to keep a baseline run apart).
RESULTS_DIR = Path(
    os.environ.get("HAPSPLAN_BENCH_RESULTS") or Path(__file__).resolve().parent / "results"
)


def child_env(base: dict | None = None, cache_dir: str | Path | None = None) -> dict:
    """Environment for a timed child process that byte-compiles its imports once.

    A user's installation imports hapsplan, pymoo and the rest from bytecode caches; a
    session that sets ``PYTHONDONTWRITEBYTECODE`` would make every child compile hapsplan's
    sources again (site-packages were compiled when they were installed), which is not what
    a user waits for. The child writes its caches under ``cache_dir``
    (``PYTHONPYCACHEPREFIX``), so the source tree stays clean; the first, untimed or
    discarded round of a best-of-N fills them for both sides of a comparison.
    """
    env = dict(os.environ if base is None else base)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    if cache_dir is not None:
        env["PYTHONPYCACHEPREFIX"] = str(cache_dir)
    return env


def timed_child(
    cmd: Sequence[str], env: dict | None = None
) -> tuple[float, float, subprocess.CompletedProcess[str]]:
    """Wall time and CPU time (user + system) [s] of one child process run to completion.

    The CPU time (the children's ``getrusage`` before and after) is the child's own, which a
    busy machine disturbs far less than the wall time. Raises ``RuntimeError`` with the end
    of its stderr when the child fails.
    """
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(list(cmd), capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if proc.returncode != 0:
        raise RuntimeError(f"{list(cmd)[:4]} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return wall, cpu, proc


def best_of(fn: Callable[[], Any], repeat: int = 5, number: int = 1) -> float:
    """Smallest wall time [s] of ``number`` calls of ``fn`` over ``repeat`` rounds, per call."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def best_of_pair(
    fn_a: Callable[[], Any], fn_b: Callable[[], Any], repeat: int = 5, number: int = 1
) -> tuple[float, float]:
    """Best-of-``repeat`` times of two callables measured alternately (a, b, a, b, ...)."""
    ta = tb = math.inf
    for _ in range(repeat):
        ta = min(ta, best_of(fn_a, 1, number))
        tb = min(tb, best_of(fn_b, 1, number))
    return ta, tb


def machine() -> str:
    """One line describing the machine the figures come from."""
    import numpy

    try:
        import embreex

        emb = getattr(embreex, "__version__", "?")
    except ImportError:  # pragma: no cover
        emb = "missing"
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{os.cpu_count()} CPUs ({cpu}), Python {platform.python_version()}, "
        f"numpy {numpy.__version__}, embreex {emb}"
    )


def fmt(value: Any) -> str:
    if isinstance(value, float):
        if value == 0.0 or not math.isfinite(value):
            return f"{value:g}"
        mag = abs(value)
        if mag >= 1e4:
            return f"{value:,.0f}"
        if mag >= 100:
            return f"{value:.1f}"
        if mag >= 1:
            return f"{value:.3g}" if mag < 10 else f"{value:.1f}"
        return f"{value:.3g}"
    return str(value)


def table(rows: Sequence[dict[str, Any]], columns: Sequence[str] | None = None) -> str:
    """A Markdown table of ``rows`` (one dict per row)."""
    if not rows:
        return "(no rows)"
    cols = list(columns or rows[0].keys())
    cells = [[fmt(r.get(c, "")) for c in cols] for r in rows]
    width = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    line = "| " + " | ".join(c.ljust(w) for c, w in zip(cols, width, strict=True)) + " |"
    rule = "|" + "|".join("-" * (w + 2) for w in width) + "|"
    numeric = [
        all(isinstance(r.get(c), int | float) for r in rows if r.get(c, "") != "") for c in cols
    ]
    body = [
        "| "
        + " | ".join(
            v.rjust(w) if num else v.ljust(w) for v, w, num in zip(row, width, numeric, strict=True)
        )
        + " |"
        for row in cells
    ]
    return "\n".join([line, rule, *body])


def write_csv(name: str, rows: Sequence[dict[str, Any]]) -> Path:
    """Write ``rows`` to ``benchmarks/results/<name>.csv`` and return the path."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / f"{name}.csv"
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=cols, lineterminator="\n")
        writer.writeheader()
        for r in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return path


def loglog_slope(x: Sequence[float], y: Sequence[float]) -> float:
    """Least-squares slope of ``log y`` against ``log x`` (the growth exponent)."""
    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    return float(np.polyfit(lx, ly, 1)[0])


# ----------------------------------------------------------------------------- workloads
def random_candidates(
    region, n_candidates: int, n_max: int, seed: int = 0, count_min: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """A batch like one generation's offspring: counts uniform in [count_min, n_max].

    Returns ``haps_enu_m (C, n_max, 3)`` (zero beyond each count) and ``active (C, n_max)``.
    """
    rng = np.random.default_rng(seed)
    counts = rng.integers(count_min, n_max + 1, size=n_candidates)
    active = np.arange(n_max)[None, :] < counts[:, None]
    haps = np.zeros((n_candidates, n_max, 3))
    haps[active] = region.sample(rng, int(counts.sum()))
    return haps, active


def synthetic_city(
    n_buildings: int,
    *,
    seed: int = 0,
    pitch_m: float = 40.0,
    street_m: tuple[float, float] = (12.0, 22.0),
    rotation_deg: float = 29.0,
    median_height_m: float = 35.0,
    origin_lla: Sequence[float] = (40.7069, -74.0113, 0.0),
):
    """A rotated grid of random-height boxes with about ``n_buildings`` buildings.

    Blocks sit on a square grid of ``pitch_m`` with streets ``street_m`` wide (uniform), so the
    density matches a dense downtown at every size and only the area grows; the grid is rotated
    by ``rotation_deg`` so that no wall is axis-aligned. Heights are lognormal (median
    ``median_height_m``, sigma 0.6) clipped to 10-300 m, like the LOS study's test city.

    Returns
    -------
    City
        A prismatic :class:`hapsplan.city.City` centred on the ENU origin.
    """
    import shapely

    from hapsplan.city import City

    rng = np.random.default_rng(seed)
    side = int(math.ceil(math.sqrt(n_buildings)))
    ij = np.array([(i, j) for i in range(side) for j in range(side)][:n_buildings], float)
    centre = (ij - (side - 1) / 2.0) * pitch_m
    size = pitch_m - rng.uniform(*street_m, size=(n_buildings, 2))
    jitter = rng.uniform(-1.0, 1.0, size=(n_buildings, 2)) * 0.25 * (pitch_m - size)
    centre = centre + jitter
    ang = math.radians(rotation_deg)
    rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    unit = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    corners = (centre[:, None, :] + unit[None] * size[:, None, :]) @ rot.T
    polys = shapely.polygons(corners)
    heights = np.clip(rng.lognormal(math.log(median_height_m), 0.6, n_buildings), 10.0, 300.0)
    return City.from_footprints(
        list(polys),
        heights,
        origin_lla,
        source=f"synthetic rotated grid ({n_buildings} boxes, seed {seed})",
    )


def synthetic_scenario(n_buildings: int, n_receivers: int = 100, seed: int = 0):
    """A :class:`hapsplan.scenario.Scenario` over :func:`synthetic_city`.

    Receivers are street points in a 400 m x 400 m ROI at the city centre (1.5 m, 2 m from any
    wall); satellites are the default GPS snapshot at the default epoch; the HAPS region is
    centred on the ROI with the paper's limits.
    """
    import shapely

    from hapsplan import orbits
    from hapsplan.region import HapsRegion
    from hapsplan.scenario import Scenario

    city = synthetic_city(n_buildings, seed=seed)
    # Street points: uniform in a 400 m square at the centre, 2 m clear of every footprint
    # (receivers.sample_street_receivers does the same but also unions all footprints, which
    # dominates the build time of the largest cities and is not what is measured here).
    rng = np.random.default_rng(seed)
    tree = shapely.STRtree(np.asarray(city.footprints_enu_m, dtype=object))
    found, got = [], 0
    while got < n_receivers:
        xy = rng.uniform(-200.0, 200.0, size=(4 * n_receivers, 2))
        _, dist = tree.query_nearest(shapely.points(xy), return_distance=True, all_matches=False)
        xy = xy[dist >= 2.0]
        found.append(xy)
        got += len(xy)
    xy = np.vstack(found)[:n_receivers]
    rx = np.column_stack([xy, np.full(len(xy), 1.5)])
    sats = orbits.default_constellation().at(orbits.DEFAULT_EPOCH_UTC).select(["GPS"])
    region = HapsRegion(
        center_lla=np.asarray(city.origin_lla, float),
        alt_min_m=18_000.0,
        alt_max_m=22_000.0,
        min_elevation_deg=10.0,
    )
    return Scenario(city=city, receivers_enu_m=rx, satellites=(sats,), region=region)
