"""Scenario evaluation against an independent per-link computation."""

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
import shapely

from hapsplan import City, Scenario, build, geodesy
from hapsplan.config import RunConfig
from hapsplan.crlb import fisher_matrix
from hapsplan.errors import PAPER_TABLE_I, Gaussian
from hapsplan.orbits import NominalConstellation
from hapsplan.region import HapsRegion

ORIGIN = np.array([40.7060, -74.0090, 0.0])
EPOCH = datetime(2026, 3, 9, 18, 0, tzinfo=UTC)


@pytest.fixture(scope="module")
def canyon_scenario():
    # a street canyon along north: two 120 m slabs with a 20 m street between them
    west = shapely.box(-60.0, -300.0, -10.0, 300.0)
    east = shapely.box(10.0, -300.0, 60.0, 300.0)
    tower = shapely.box(-40.0, 320.0, 40.0, 380.0)
    city = City.from_footprints([west, east, tower], [120.0, 90.0, 200.0], ORIGIN)
    rng = np.random.default_rng(0)
    rx = np.column_stack([rng.uniform(-8, 8, 12), rng.uniform(-250, 250, 12), np.full(12, 1.5)])
    sats = NominalConstellation.gps24().at(EPOCH)
    region = HapsRegion(center_lla=ORIGIN)
    return Scenario(city=city, receivers_enu_m=rx, satellites=(sats,), region=region)


def reference_crlb(scenario, haps_lla):
    """Per-receiver CRLB by explicit loops: look angles, LOS, psi, 4x4 inverse."""
    sat_ecef = scenario.satellites[0].ecef_m
    haps_ecef = geodesy.lla_to_ecef(np.asarray(haps_lla).reshape(-1, 3))
    sources = [(p, "satellite") for p in sat_ecef] + [(p, "haps") for p in haps_ecef]
    out = []
    for rx_enu, rx_ecef in zip(scenario.receivers_enu_m, scenario.receivers_ecef_m, strict=True):
        units, psis = [], []
        for src_ecef, kind in sources:
            az, el, _ = geodesy.look_angles(rx_ecef, src_ecef)[0, 0]
            if el < scenario.elevation_mask_deg:
                continue
            src_enu = geodesy.ecef_to_enu(src_ecef, scenario.city.origin_lla)
            los = bool(scenario.city.los(rx_enu[None], src_enu[None])[0, 0])
            models = PAPER_TABLE_I[kind]
            psis.append(models.psi_los_per_m2 if los else models.psi_nlos_per_m2)
            d = src_ecef - rx_ecef
            units.append(d / np.linalg.norm(d))
        if len(units) < 4:
            out.append(np.inf)
            continue
        fim = fisher_matrix(np.array(units), np.array(psis))
        out.append(np.sqrt(np.trace(np.linalg.inv(fim)[:3, :3])))
    return np.array(out)


HAPS_LLA = np.array(
    [[40.95, -74.0090, 20_000.0], [40.70, -73.70, 19_000.0], [40.45, -74.30, 21_500.0]]
)


def test_satellite_only_matches_reference(canyon_scenario):
    np.testing.assert_allclose(
        canyon_scenario.satellite_only_crlb_m, reference_crlb(canyon_scenario, []), rtol=1e-9
    )
    # the canyon blocks some satellites and not others
    los = canyon_scenario.satellite_links[0]["los"]
    visible = canyon_scenario.satellite_links[0]["visible"]
    assert 0 < los.sum() < visible.sum()


def test_with_haps_matches_reference(canyon_scenario):
    np.testing.assert_allclose(
        canyon_scenario.crlb_m(HAPS_LLA), reference_crlb(canyon_scenario, HAPS_LLA), rtol=1e-9
    )


def test_batch_with_inactive_slots_equals_subsets(canyon_scenario):
    enu = canyon_scenario.haps_lla_to_region_enu(HAPS_LLA)
    batch = np.stack([enu, enu, enu])
    active = np.array([[True, False, False], [True, True, False], [True, True, True]])
    got = canyon_scenario.crlb_batch_m(batch, active)[0]
    for c in range(3):
        np.testing.assert_allclose(got[c], canyon_scenario.crlb_m(HAPS_LLA[active[c]]), rtol=1e-12)
    means = canyon_scenario.mean_crlb_m(batch, active)
    np.testing.assert_allclose(means, got.mean(axis=1), rtol=1e-12)


def test_adding_haps_never_increases_crlb(canyon_scenario):
    previous = canyon_scenario.satellite_only_crlb_m
    for k in range(1, 4):
        current = canyon_scenario.crlb_m(HAPS_LLA[:k])
        assert np.all(current <= previous * (1 + 1e-12))
        previous = current


def test_haps_below_receiver_mask_adds_nothing(canyon_scenario):
    far = np.array([[43.0, -74.0090, 18_000.0]])  # ~255 km north: elevation below 10 deg
    np.testing.assert_array_equal(
        canyon_scenario.crlb_m(far), canyon_scenario.satellite_only_crlb_m
    )


def test_multi_epoch_aggregates(canyon_scenario):
    sats = NominalConstellation.gps24()
    epochs = [EPOCH, EPOCH + timedelta(hours=3)]
    kwargs = {
        "city": canyon_scenario.city,
        "receivers_enu_m": canyon_scenario.receivers_enu_m,
        "region": canyon_scenario.region,
        "satellites": tuple(sats.at_many(epochs)),
    }
    singles = [
        Scenario(**{**kwargs, "satellites": (s,)}).mean_crlb_m(np.zeros((1, 0, 3)))[0]
        for s in kwargs["satellites"]
    ]
    mean = Scenario(**kwargs, time_aggregate="mean").mean_crlb_m(np.zeros((1, 0, 3)))[0]
    worst = Scenario(**kwargs, time_aggregate="max").mean_crlb_m(np.zeros((1, 0, 3)))[0]
    assert mean == pytest.approx(np.mean(singles), rel=1e-12)
    assert worst == pytest.approx(np.max(singles), rel=1e-12)


def test_invalid_scenarios(canyon_scenario):
    with pytest.raises(ValueError, match="non-empty"):
        Scenario(
            city=canyon_scenario.city,
            receivers_enu_m=np.zeros((0, 3)),
            satellites=canyon_scenario.satellites,
            region=canyon_scenario.region,
        )
    with pytest.raises(ValueError, match="must be \\(C, K, 3\\)"):
        canyon_scenario.crlb_batch_m(np.zeros((3, 3)))


def test_wall_street_default_contract():
    scenario = Scenario.wall_street()
    assert scenario.receivers_lla.shape == (100, 3)
    lat, lon = scenario.receivers_lla[:, 0], scenario.receivers_lla[:, 1]
    assert np.all((40.70 < lat) & (lat < 40.715) & (-74.02 < lon) & (lon < -73.995))
    sat_only = scenario.satellite_only_crlb_m
    assert sat_only.shape == (100,)
    assert np.isfinite(sat_only).mean() > 0.9
    # one HAPS overhead can only help
    overhead = np.array([[*scenario.region.center_lla[:2], 20_000.0]])
    assert np.mean(scenario.crlb_m(overhead)) < np.mean(sat_only)
    # the default is reproducible: same receivers on a second build
    np.testing.assert_array_equal(Scenario.wall_street().receivers_lla, scenario.receivers_lla)


def test_region_to_city_frame_matches_geodesy(canyon_scenario):
    s = canyon_scenario
    rng = np.random.default_rng(9)
    x = rng.uniform([-1e5, -1e5, 1.7e4], [1e5, 1e5, 2.2e4], size=(20, 3))
    via_ecef = geodesy.ecef_to_enu(geodesy.enu_to_ecef(x, s.region.center_lla), s.city.origin_lla)
    np.testing.assert_allclose(s.region_to_city_enu(x), via_ecef, atol=1e-6)


def test_a_scenario_around_loaded_parts_is_the_fresh_one():
    config = RunConfig.model_validate({"receivers": {"count": 20, "seed": 7}})
    fresh = Scenario.from_config(config)
    kept = Scenario.from_config(
        config, city=build.load_city(config.city), constellation=build.load_orbits(config.orbits)
    )
    np.testing.assert_array_equal(kept.receivers_enu_m, fresh.receivers_enu_m)
    np.testing.assert_array_equal(kept.satellites[0].ecef_m, fresh.satellites[0].ecef_m)
    np.testing.assert_array_equal(kept.satellite_only_crlb_m, fresh.satellite_only_crlb_m)
    assert kept.provenance == fresh.provenance
    np.testing.assert_array_equal(kept.region.center_lla, fresh.region.center_lla)


def test_error_models_come_from_the_configuration():
    haps_los = {"kind": "gaussian", "sigma_m": 3.0}
    config = RunConfig.model_validate({"errors": {"haps": {"los": haps_los}}})
    haps = build.link_error_models(config.errors.haps)
    assert haps.los == Gaussian(3.0) and haps.nlos == PAPER_TABLE_I["haps"].nlos
    assert build.link_error_models(config.errors.satellite) == PAPER_TABLE_I["satellite"]


def test_the_memo_keeps_its_newest_entries_and_answers_the_same_after_eviction(monkeypatch):
    """The objective memo drops its oldest entries beyond its limit (as the HAPS LOS cache
    does, through the same helper); a candidate evaluated again after its entry is gone
    gets the same value."""
    from hapsplan import scenario as scenario_module

    city = City.from_footprints([shapely.box(-60.0, -300.0, -10.0, 300.0)], [120.0], ORIGIN)
    rx = np.array([[0.0, -100.0, 1.5], [0.0, 0.0, 1.5], [0.0, 100.0, 1.5]])
    sats = NominalConstellation.gps24().at(EPOCH)
    sc = Scenario(city=city, receivers_enu_m=rx, satellites=(sats,), region=HapsRegion(ORIGIN))
    monkeypatch.setattr(scenario_module, "_MEMO_MAX", 2)
    enu = sc.haps_lla_to_region_enu(HAPS_LLA)  # (3, 3)
    first = [sc.mean_crlb_m(enu[k : k + 1][None])[0] for k in range(3)]
    memo = sc._objective_memo
    assert len(memo) == 2  # the first candidate is gone, the last two stay, in order
    assert list(memo.values()) == first[1:]
    assert sc.mean_crlb_m(enu[0:1][None])[0] == first[0]
    scenario_module._drop_oldest(d := {1: "a", 2: "b", 3: "c"}, 1)
    assert d == {3: "c"}
