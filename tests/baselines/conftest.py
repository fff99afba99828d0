"""Fixtures of the baseline tests: the Wall Street region, the synthetic target, settings."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.synthetic import TARGET_ANGLES, WALL_STREET
from hapsplan import baselines as B
from hapsplan.optimize import OptimizerSettings
from hapsplan.region import HapsRegion


@pytest.fixture(scope="module")
def region() -> HapsRegion:
    return HapsRegion(WALL_STREET)


@pytest.fixture(scope="module")
def target(region: HapsRegion) -> np.ndarray:
    return B.cone_point_enu_m(region, *TARGET_ANGLES)


@pytest.fixture(scope="module")
def small_settings() -> OptimizerSettings:
    return OptimizerSettings.preset("paper", population=20, generations=4)


@pytest.fixture(scope="module")
def wall_street_20():
    from hapsplan.scenario import Scenario

    return Scenario.wall_street(receivers={"count": 20})
