"""Fixtures shared by the city tests: a two-building city, rays around it, message checks."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import shapely
from shapely import box

from hapsplan.city import City

ORIGIN = np.array([40.7066, -74.0098, 0.0])


def _assert_one_sentence(exc: pytest.ExceptionInfo, name: str) -> None:
    msg = str(exc.value)
    assert name in msg
    assert msg.count(". ") == 0 and "\n" not in msg, msg


def _rays_for(city: City, n: int = 3000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` receivers 1.5 m up outside the buildings, and a source for each at 50 m, 20 km
    or 20,200 km in a random direction above the horizon."""
    rng = np.random.default_rng(seed)
    rx = []
    while len(rx) < n:
        xy = rng.uniform(-80, 80, 2)
        if city.footprint_union.distance(shapely.Point(xy)) > 0.5:
            rx.append([*xy, 1.5])
    rx = np.array(rx)
    az, el = rng.uniform(0, 2 * np.pi, n), rng.uniform(0.05, 1.5, n)
    rng_m = rng.choice([50.0, 2e4, 2.02e7], n)
    src = rx + rng_m[:, None] * np.column_stack(
        [np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)]
    )
    return rx, src


@pytest.fixture
def one_sentence() -> Callable[[pytest.ExceptionInfo, str], None]:
    """Check that an error message names ``name`` and is one sentence on one line."""
    return _assert_one_sentence


@pytest.fixture
def ray_sample() -> Callable[..., tuple[np.ndarray, np.ndarray]]:
    """``ray_sample(city, n=3000, seed=0) -> (rx, src)``: paired rays around ``city``."""
    return _rays_for


@pytest.fixture
def two_boxes() -> City:
    """Two prisms: 20 x 40 m, 25 m tall, and a rotated 20 x 15 m, 60 m tall on a 1 m base."""
    return City.from_footprints(
        [box(10, -20, 30, 20), shapely.affinity.rotate(box(-40, 0, -20, 15), 25)],
        [25.0, 60.0],
        ORIGIN,
        base_m=[0.0, 1.0],
        source="two boxes",
    )
