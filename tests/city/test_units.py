"""Length tags and properties to metres."""

from __future__ import annotations

import pytest

from hapsplan.city import parse_length_m


@pytest.mark.parametrize(
    "value,expected",
    [
        ("12", 12.0),
        ("12 m", 12.0),
        ("12.5m", 12.5),
        ("12,5", 12.5),
        ("40 ft", 12.192),
        ("40'", 12.192),
        ("10'6\"", 3.2004),
        (7, 7.0),
        ("tall", None),
        ("", None),
        (None, None),
        ("12 m;13 m", None),
    ],
)
def test_parse_length(value, expected):
    got = parse_length_m(value)
    if expected is None:
        assert got is None
    else:
        assert got == pytest.approx(expected)
    assert parse_length_m("10", "ft") == pytest.approx(3.048)
