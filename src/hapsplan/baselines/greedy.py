"""Greedy sequential placement on a coarse cone grid."""

from __future__ import annotations

import time

import numpy as np

from hapsplan.baselines.archive import EvaluationArchive, evaluate_in_batches
from hapsplan.baselines.base import DEFAULT_BATCH, BaselineResult, check_batch_size, resolve_run
from hapsplan.baselines.grid import cone_grid
from hapsplan.optimize import Objective, OptimizerSettings
from hapsplan.region import HapsRegion


def greedy_add_one(
    objective: Objective,
    region: HapsRegion,
    settings: OptimizerSettings | None = None,
    seed: int = 0,
    budget: int | None = None,
    *,
    n_az: int = 36,
    n_el: int = 6,
    n_alt: int = 2,
    random_phase: bool = True,
    batch_size: int = DEFAULT_BATCH,
) -> BaselineResult:
    """Greedy sequential placement on a coarse grid (``docs/search.md`` Sec. 8).

    HAPS are added one at a time; each is the best point of a cell-centred
    (azimuth, elevation, altitude) grid (:func:`cone_grid`) given the HAPS already placed. It
    stops as soon as the best configuration meets ``tau`` (with at least ``N_min`` HAPS), at
    ``N_max`` HAPS, or when the budget ends; a step that does not fit in the remaining budget
    evaluates a random subset of its grid of that size.

    Parameters
    ----------
    objective : Objective
    region : HapsRegion
    settings : OptimizerSettings, optional
        Counts and ``tau`` (default: paper preset).
    seed : int
        Seeds the azimuth phase of each step's grid and the subset of a truncated step.
    budget : int, optional
        Evaluations (default :func:`default_budget`).
    n_az, n_el, n_alt : int
        Grid cells per step (default 36 x 6 x 2 = 432 points: 10 deg x 13.3 deg x 2 km).
    random_phase : bool
        Rotate each step's azimuth grid by a uniformly random fraction of a cell (True), or
        use cell centres (False; then the seed only matters for a truncated step).
    batch_size : int
        Candidates per objective call.

    Returns
    -------
    BaselineResult
    """
    s, budget = resolve_run(settings, budget)
    batch_size = check_batch_size(batch_size)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    archive = EvaluationArchive(objective, s.count_max, budget)
    placed = np.zeros((0, 3))
    while len(placed) < s.count_max and archive.remaining:
        phase = float(rng.random()) if random_phase else 0.5
        grid, _, _ = cone_grid(region, n_az, n_el, n_alt, az_phase=phase)
        if len(grid) > archive.remaining:
            grid = grid[np.sort(rng.choice(len(grid), size=archive.remaining, replace=False))]
        k = len(placed)
        cand = np.empty((len(grid), k + 1, 3))
        cand[:, :k] = placed
        cand[:, k] = grid
        f1 = evaluate_in_batches(archive, cand, np.ones(cand.shape[:2], dtype=bool), batch_size)
        best = int(np.argmin(f1))
        placed = cand[best]
        if k + 1 >= s.count_min and f1[best] <= s.threshold_m:
            break
    return archive.result("greedy_add_one", int(seed), s, time.perf_counter() - t0)
