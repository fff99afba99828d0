"""A synthetic CRLB-like objective with a known optimum per count, and the test target."""

from __future__ import annotations

import math

import numpy as np

from hapsplan.region import HapsRegion

WALL_STREET = np.array([40.7069, -74.0113, 0.0])
#: A cell centre of both the default exhaustive grid (180 x 80 x 4) and the test grid
#: (36 x 16 x 4): azimuth 125 deg, elevation 42.5 deg, altitude 19.5 km.
TARGET_ANGLES = (125.0, 42.5, 19_500.0)
TEST_GRID = (36, 16, 4)


class Bump:
    """Synthetic CRLB-like objective with a known optimum for every count.

    ``f1 = sigma0 / sqrt(1 + gain * sum_k g(p_k))`` with ``g = exp(-|z - z*|^2 / (2 w^2))`` in
    box-normalised coordinates: adding a HAPS never hurts (like adding Fisher information),
    and the best ``n``-HAPS configuration puts every HAPS on the target, giving
    ``sigma0 / sqrt(1 + gain n)``. With the defaults and ``tau = 20 m`` one HAPS is
    infeasible (21.21 m) and two are feasible (17.32 m).

    Every call checks that all active HAPS are feasible and logs what it was given.
    """

    def __init__(
        self,
        region: HapsRegion,
        target: np.ndarray,
        sigma0: float = 30.0,
        gain: float = 1.0,
        width: float = 0.15,
    ) -> None:
        self.region = region
        self.target = np.asarray(target, dtype=float)
        self.sigma0, self.gain, self.width = sigma0, gain, width
        lo, hi = region.box_enu_m
        self.lo, self.span = np.asarray(lo), np.asarray(hi) - np.asarray(lo)
        self.calls = 0
        self.candidates = 0
        self.log: list[tuple[np.ndarray, np.ndarray]] = []

    def __call__(self, haps: np.ndarray, active: np.ndarray) -> np.ndarray:
        assert haps.ndim == 3 and active.shape == haps.shape[:2]
        assert self.region.contains(haps[active]).all(), "infeasible HAPS evaluated"
        self.calls += 1
        self.candidates += len(haps)
        self.log.append((haps.copy(), active.copy()))
        z = (haps - self.lo) / self.span
        zt = (self.target - self.lo) / self.span
        g = np.exp(-np.sum((z - zt) ** 2, axis=-1) / (2.0 * self.width**2))
        return self.sigma0 / np.sqrt(1.0 + self.gain * np.sum(np.where(active, g, 0.0), axis=-1))

    def optimum(self, n: int) -> float:
        return self.sigma0 / math.sqrt(1.0 + self.gain * n)

    def evaluated_counts(self) -> np.ndarray:
        return np.concatenate([a.sum(axis=1) for _, a in self.log])
