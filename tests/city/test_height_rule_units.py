"""The height chain, the length parser and the load report, step by step with hand values.

Each case states its tags and the height worked out by hand from ``docs/city.md`` §3
(height, else ``building:height``, else storeys x 3 m, else the per-type table, else 9 m) and
the foot of 0.3048 m (exact by definition), so a changed step, unit or count fails by name.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from hapsplan.city import CityError, LoadReport, parse_length_m
from hapsplan.city.heights import HeightRule, HeightTally, height_rule
from hapsplan.city.records import count_skip

FT = 0.3048  # the international foot [m], exact

# ------------------------------------------------------------------ lengths


@pytest.mark.parametrize(
    "text,metres",
    [
        ("12 metres", 12.0),
        ("12 metre", 12.0),
        ("12 meters", 12.0),
        ("12 meter", 12.0),
        ("12 M", 12.0),
        (" 12 ", 12.0),
        ("+5", 5.0),
        ("-3", -3.0),
        (".5", 0.5),
        (",5", 0.5),
        ("3,", 3.0),
        ("3.", 3.0),
        ("40 feet", 40 * FT),
        ("40 foot", 40 * FT),
        ("40 FT", 40 * FT),
        ("40ft", 40 * FT),
        ("10' 6\"", 10.5 * FT),
        ("10'6''", 10.5 * FT),
        ("10'6.5\"", (10 + 6.5 / 12) * FT),
    ],
)
def test_length_strings_in_metres(text, metres):
    assert parse_length_m(text) == pytest.approx(metres, rel=1e-12, abs=0)


@pytest.mark.parametrize(
    "value", ["1e3", "inf", "nan", "12 km", "12 m 3", "9" * 400, True, False, math.nan, math.inf]
)
def test_unreadable_or_infinite_lengths_are_none(value):
    assert parse_length_m(value) is None


def test_the_default_unit_applies_to_bare_numbers_only():
    assert parse_length_m(12, "ft") == pytest.approx(12 * FT, rel=1e-12)
    assert parse_length_m(12.0, "ft") == pytest.approx(12 * FT, rel=1e-12)
    assert parse_length_m("12", "ft") == pytest.approx(12 * FT, rel=1e-12)
    assert parse_length_m("12 m", "ft") == 12.0  # a stated unit wins
    assert parse_length_m("12'", "m") == pytest.approx(12 * FT, rel=1e-12)
    assert parse_length_m(-math.inf, "ft") is None


# ------------------------------------------------------------------ the chain


@pytest.mark.parametrize(
    "tags,expected",
    [
        # step 1: height, else building:height; empty values are absent, not unreadable
        ({"height": "", "building:height": "7"}, (7.0, "tag", [])),
        ({"height": "-5", "building:height": "7"}, (7.0, "tag", ["height"])),
        ({"height": "0", "building:height": "7 m"}, (7.0, "tag", ["height"])),
        (
            {"height": "x", "building:height": "y", "building:levels": "2"},
            (6.0, "levels", ["height", "building:height"]),
        ),
        # step 2: storeys (+ roof storeys) x 3 m
        ({"building:levels": "4"}, (12.0, "levels", [])),
        ({"building:levels": "1"}, (3.0, "levels", [])),
        ({"building:levels": "0.5"}, (1.5, "levels", [])),
        ({"height": "0.5"}, (0.5, "tag", [])),
        ({"building:levels": 2, "roof:levels": 1}, (9.0, "levels", [])),
        ({"building:levels": "2", "roof:levels": ""}, (6.0, "levels", [])),
        ({"building:levels": "2", "roof:levels": "x"}, (6.0, "levels", ["roof:levels"])),
        ({"building:levels": "2", "roof:levels": "1 m"}, (6.0, "levels", ["roof:levels"])),
        ({"building:levels": "3 floors"}, (9.0, "assumed", ["building:levels"])),
        ({"building:levels": "0"}, (9.0, "assumed", ["building:levels"])),
        ({"building:levels": "-2", "building": "shed"}, (3.0, "assumed", ["building:levels"])),
        ({"building:levels": ""}, (9.0, "assumed", [])),
        # step 3: the per-type table, else 9 m
        ({"building": "carport"}, (3.0, "assumed", [])),
        ({"building": "hut"}, (3.0, "assumed", [])),
        ({"building": "cabin"}, (3.0, "assumed", [])),
        ({"building": "roof"}, (3.0, "assumed", [])),
        ({"building": "garage", "parking": "multi-storey"}, (15.0, "assumed", [])),
        ({"building": "yes", "parking": "surface"}, (9.0, "assumed", [])),
        ({"building:part": "garage", "building": "yes"}, (3.0, "assumed", [])),
        ({"building:part": "roof", "building": "house"}, (3.0, "assumed", [])),
        ({"building:part": "no", "building": "shed"}, (3.0, "assumed", [])),
        ({"building:part": "yes", "building": "shed"}, (3.0, "assumed", [])),
        ({"building": 5}, (9.0, "assumed", [])),
        ({}, (9.0, "assumed", [])),
    ],
)
def test_each_step_of_the_chain_by_hand(tags, expected):
    assert HeightRule().height(tags) == expected


def test_the_unit_and_the_height_key():
    rule = HeightRule()
    assert rule.height({"height": "10"}, unit="ft") == (pytest.approx(10 * FT), "tag", [])
    assert rule.height({"height": "10 m"}, unit="ft") == (10.0, "tag", [])
    # another height key has no building:height fallback
    assert rule.height({"h": "x", "building:height": "7"}, height_key="h") == (
        9.0,
        "assumed",
        ["h"],
    )
    assert rule.height({"h": "20"}, height_key="h") == (20.0, "tag", [])
    assert rule.height({"height": "20"}, height_key="h") == (9.0, "assumed", [])


def test_short_storeys_and_low_defaults_are_allowed():
    rule = HeightRule(metres_per_level=0.5, default_height_m=0.5)
    assert rule.height({"building:levels": "4"}) == (2.0, "levels", [])
    assert rule.height({}) == (0.5, "assumed", [])


def test_a_configured_rule_scales_every_storey_step():
    rule = HeightRule(metres_per_level=4.0, default_height_m=5.0, levels_by_type={"house": 2})
    assert rule.height({"building:levels": "2", "roof:levels": "1"}) == (12.0, "levels", [])
    assert rule.height({"building": "house"}) == (8.0, "assumed", [])
    assert rule.height({"building": "shed"}) == (5.0, "assumed", [])  # not in this table
    assert rule.height({"building": "yes", "parking": "multi-storey"}) == (5.0, "assumed", [])
    assert rule.base({"building:min_level": "2"}) == 8.0
    none = HeightRule(default_height_m=None, levels_by_type={})
    assert none.height({"building": "shed"}) == (None, None, [])
    assert none.height({"height": "x"}) == (None, None, ["height"])


@pytest.mark.parametrize(
    "tags,unit,base",
    [
        ({"min_height": "4"}, "m", 4.0),
        ({"min_height": "0", "building:min_level": "2"}, "m", 0.0),
        ({"min_height": "-1", "building:min_level": "1"}, "m", 3.0),
        ({"min_height": "x", "building:min_level": "2"}, "m", 6.0),
        ({"min_height": "10 ft"}, "m", 10 * FT),
        ({"min_height": "10"}, "ft", 10 * FT),
        ({"building:min_level": "-1"}, "m", 0.0),
        ({"building:min_level": "0"}, "m", 0.0),
        ({"building:min_level": "2 floors"}, "m", 0.0),
        ({"building:min_level": "1.5"}, "m", 4.5),
        ({"building:min_level": "0.5"}, "m", 1.5),
        ({"min_height": "0.5", "building:min_level": "2"}, "m", 0.5),
        ({}, "m", 0.0),
    ],
)
def test_base_of_a_building_by_hand(tags, unit, base):
    assert HeightRule().base(tags, unit) == pytest.approx(base, rel=1e-12, abs=0)


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"metres_per_level": 0.0}, "metres_per_level must be positive, not 0.0"),
        ({"metres_per_level": -3.0}, "metres_per_level must be positive, not -3.0"),
        ({"metres_per_level": math.nan}, "metres_per_level must be positive, not nan"),
        ({"default_height_m": 0.0}, "default_height_m must be positive, not 0.0"),
        ({"default_height_m": math.nan}, "default_height_m must be positive, not nan"),
    ],
)
def test_bad_rule_sentences(kwargs, message):
    with pytest.raises(ValueError) as exc:
        HeightRule(**kwargs)
    assert str(exc.value) == message


def test_height_rule_of_loader_arguments():
    p = Path("x.osm")
    rule = height_rule(p, 3.5, 12, None)
    assert (rule.metres_per_level, rule.default_height_m) == (3.5, 12.0)
    assert isinstance(rule.default_height_m, float)
    assert dict(rule.levels_by_type)["parking=multi-storey"] == 5
    assert dict(height_rule(p, 3, None, {}).levels_by_type) == {}
    assert height_rule(p, 3, None, {}).default_height_m is None
    assert dict(height_rule(p, 3, 9, {"house": 2}).levels_by_type) == {"house": 2}
    with pytest.raises(CityError) as exc:
        height_rule(p, 0, 9, None)
    assert str(exc.value) == "city file x.osm: metres_per_level must be positive, not 0.0"
    with pytest.raises(CityError) as exc:
        height_rule(p, 3, "tall", None)
    assert str(exc.value).startswith("city file x.osm: could not convert string to float")
    with pytest.raises(CityError) as exc:
        height_rule(p, None, 9, None)
    assert str(exc.value).startswith("city file x.osm: float() argument must be")


# ------------------------------------------------------------------ counts and the report


def test_tally_counts_each_source_and_each_unreadable_key():
    tally = HeightTally()
    tally.add("tag", [])
    tally.add("tag", ["height"])
    tally.add("levels", ["roof:levels", "height"])
    tally.add("assumed", ["building:levels"])
    tally.add("assumed", [])
    tally.add("assumed", [])
    assert (tally.from_tag, tally.from_levels, tally.assumed) == (2, 1, 3)
    assert tally.unreadable == {"height": 2, "roof:levels": 1, "building:levels": 1}
    assert tally.notes() == (
        "1 unreadable or non-positive building:levels values fell back to the next height rule",
        "2 unreadable or non-positive height values fell back to the next height rule",
        "1 unreadable or non-positive roof:levels values fell back to the next height rule",
    )
    assert HeightTally().notes() == ()


def test_count_skip_adds_one_per_call():
    skipped: dict[str, int] = {}
    count_skip(skipped, "b")
    count_skip(skipped, "a")
    count_skip(skipped, "b")
    assert skipped == {"b": 2, "a": 1}


def test_load_report_lines_by_hand():
    rep = LoadReport(loaded=6, skipped={"b": 2, "a": 1}, heights_from_tag=1, heights_from_levels=5)
    assert rep.n_skipped == 3
    assert rep.summary() == (
        "6 loaded (1 heights from the data, 5 from building:levels), 3 skipped (1 a; 2 b)"
    )
    assert LoadReport(loaded=5, heights_from_levels=5).summary() == (
        "5 loaded (5 from building:levels), 0 skipped"
    )
    assert LoadReport(loaded=2).summary() == "2 loaded, 0 skipped"
    # 0 assumed + 3 skipped of 9 inputs: a third, more than a quarter
    assert rep.assumed_or_skipped_share == pytest.approx(3 / 9, rel=1e-15)
    assert rep.warning() == (
        "warning: 0 of 9 buildings got an assumed height and 3 were skipped (33 %, more "
        "than 25 %), so the LOS results describe a partly guessed city"
    )
    assert rep.warning(share=0.5) is None
    most = LoadReport(loaded=1, skipped={"x": 19})  # 95 %
    assert most.warning(share=0.9) == (
        "warning: 0 of 20 buildings got an assumed height and 19 were skipped (95 %, more "
        "than 90 %), so the LOS results describe a partly guessed city"
    )
    d = rep.to_dict()
    assert list(d["skipped"]) == ["a", "b"]
    assert d == {
        "loaded": 6,
        "heights_from_tag": 1,
        "heights_from_levels": 5,
        "heights_assumed": 0,
        "skipped": {"a": 1, "b": 2},
        "skipped_total": 3,
        "assumed_or_skipped_share": pytest.approx(3 / 9),
        "warning": rep.warning(),
        "notes": [],
    }


def test_the_warning_threshold_is_strict_and_configurable():
    rep = LoadReport(loaded=4, heights_assumed=1)  # 1 of 4: exactly 25 %
    assert rep.assumed_or_skipped_share == 0.25
    assert rep.warning() is None
    assert rep.warning(share=0.2) == (
        "warning: 1 of 4 buildings got an assumed height and 0 were skipped (25 %, more "
        "than 20 %), so the LOS results describe a partly guessed city"
    )
    five = LoadReport(loaded=4, heights_assumed=1, skipped={"x": 1}, notes=("n",))
    assert five.assumed_or_skipped_share == 0.4  # (1 + 1) / (4 + 1)
    assert five.to_dict()["notes"] == ["n"] and five.to_dict()["warning"].startswith("warning")
