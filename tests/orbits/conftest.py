"""Fixtures of the orbit tests: sources read from the vendored files in ``tests/data/orbits``.

Each test reads its own copy (function scope, a few milliseconds): with a session scope only
the first test to ask would run the parsers, and mutation testing, which runs for each mutant
only the tests that call the mutated function, would leave out every later test that checks
what the parsers read (docs/testing.md, section 2.3).
"""

from __future__ import annotations

import pytest

from hapsplan.orbits import AlmanacConstellation, RinexNavConstellation
from orbits.orbit_data import BRDC_2015, ELKO_2018, YUMA


@pytest.fixture
def almanac() -> AlmanacConstellation:
    return AlmanacConstellation.from_yuma(YUMA, week_rollover=2)


@pytest.fixture
def elko() -> RinexNavConstellation:
    return RinexNavConstellation.from_file(ELKO_2018)


@pytest.fixture
def brdc() -> RinexNavConstellation:
    return RinexNavConstellation.from_file(BRDC_2015)
