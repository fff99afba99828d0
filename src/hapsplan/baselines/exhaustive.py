"""The single-HAPS reference optimum: an exhaustive cone grid refined locally."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from hapsplan.baselines.archive import EvaluationArchive, evaluate_in_batches
from hapsplan.baselines.base import DEFAULT_BATCH, BaselineResult, check_batch_size
from hapsplan.baselines.grid import cone_grid, cone_point_enu_m
from hapsplan.optimize import Objective, OptimizerSettings
from hapsplan.region import HapsRegion


def exhaustive_single(
    objective: Objective,
    region: HapsRegion,
    n_az: int = 180,
    n_el: int = 80,
    n_alt: int = 4,
    *,
    refine_levels: int = 6,
    refine_top: int = 8,
    settings: OptimizerSettings | None = None,
    batch_size: int = DEFAULT_BATCH,
) -> BaselineResult:
    """Reference optimum for a single HAPS: exhaustive cone grid plus local refinement.

    Evaluates the cell-centred grid of :func:`cone_grid` (default 180 x 80 x 4 cells:
    2 deg x 1 deg x 1 km, 57,600 points), then ``refine_levels`` times splits each of the
    ``refine_top`` best cells of the previous level into its 8 half-size sub-cells and
    evaluates their centres (at most ``8 refine_top`` points per level). Refinement matters
    when the optimum sits against a discontinuity (the receivers' visibility cliff just above
    ``theta_min``, see :mod:`hapsplan.baselines.grid`): the uniform grid's error is about one
    elevation step times the slope, the refined one ``2^-refine_levels`` of that. Outside any
    budget.

    Parameters
    ----------
    objective : Objective
        Called with one slot, ``(C, 1, 3)``.
    region : HapsRegion
    n_az, n_el, n_alt : int
        Grid cells along azimuth, elevation and altitude.
    refine_levels : int
        Refinement levels (0: the plain grid).
    refine_top : int
        Cells refined per level.
    settings : OptimizerSettings, optional
        ``tau`` for the feasibility flag (default: paper preset); only count 1 is searched.
    batch_size : int
        Candidates per objective call.

    Returns
    -------
    BaselineResult
        ``method="exhaustive_single"``, ``seed=None``, ``best_count=1``.
    """
    s = settings if settings is not None else OptimizerSettings.preset("paper")
    batch_size = check_batch_size(batch_size)
    if refine_levels < 0 or refine_top < 1:
        raise ValueError("refine_levels must be >= 0 and refine_top >= 1")
    t0 = time.perf_counter()
    archive = EvaluationArchive(objective, 1, None)
    points, angles, cell = cone_grid(region, n_az, n_el, n_alt)
    f1 = evaluate_in_batches(archive, points[:, None], np.ones((len(points), 1), bool), batch_size)
    signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
    for _ in range(int(refine_levels)):
        top = angles[np.argsort(f1, kind="stable")[: int(refine_top)]]
        angles = (top[:, None, :] + 0.25 * signs[None] * cell).reshape(-1, 3)
        angles[:, 0] %= 360.0
        cell = cell / 2.0
        points = cone_point_enu_m(region, angles[:, 0], angles[:, 1], angles[:, 2])
        f1 = evaluate_in_batches(
            archive, points[:, None], np.ones((len(points), 1), bool), batch_size
        )
    single = replace(s, count_min=1, count_max=1)
    return archive.result("exhaustive_single", None, single, time.perf_counter() - t0)
