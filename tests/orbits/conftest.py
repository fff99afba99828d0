"""Fixtures of the orbit tests: sources read from the vendored files in ``tests/data/orbits``."""

from __future__ import annotations

import pytest

from hapsplan.orbits import AlmanacConstellation, RinexNavConstellation
from orbits.orbit_data import BRDC_2015, ELKO_2018, YUMA


@pytest.fixture(scope="session")
def almanac() -> AlmanacConstellation:
    return AlmanacConstellation.from_yuma(YUMA, week_rollover=2)


@pytest.fixture(scope="session")
def elko() -> RinexNavConstellation:
    return RinexNavConstellation.from_file(ELKO_2018)


@pytest.fixture(scope="session")
def brdc() -> RinexNavConstellation:
    return RinexNavConstellation.from_file(BRDC_2015)
