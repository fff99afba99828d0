"""Beyond the bound, in the scenario and the run: closed forms, per-system clocks, the WLS
metric, and ``hapsplan simulate`` (issue: what a receiver achieves, one clock per system).

Scenarios use the embedded Wall Street city with few receivers; multi-GNSS scenarios use the
nominal GPS and Galileo constellations (``hapsplan.orbits.nominal``), which need no file.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hapsplan import achievable, cli, rundir
from hapsplan.config import ConfigError, parse_config
from hapsplan.crlb import crlb_3d_m
from hapsplan.positioning import simulate_positioning
from hapsplan.runner import run_experiment
from hapsplan.scenario import Scenario
from hapsplan.simulate import SIMULATE, positioning_links, simulate_count, simulate_run

HAPS_LLA = [[40.707, -74.009, 20_000.0], [40.70, -74.0, 19_000.0], [40.712, -74.02, 21_000.0]]
GPS_GAL = {"source": "nominal", "systems": ["GPS", "GAL"]}


def _scenario(n_rx: int = 12, **sections) -> Scenario:
    return Scenario.wall_street(receivers={"count": n_rx}, **sections)


def _all_links(sc: Scenario, haps_lla) -> dict:
    """Every link of every receiver, built by hand from the scenario's geometry: unit vectors,
    psi, V, mean, the naive weights and the clock of each link (satellites then HAPS)."""
    lk = sc.satellite_links[0]
    sat, haps = sc.satellite_errors, sc.haps_errors
    enu = sc.haps_lla_to_region_enu(np.asarray(haps_lla, float).reshape(-1, 3))
    hl = sc.haps_links(enu[None])
    vis = np.concatenate([lk["visible"], hl["visible"][0]], axis=1)
    los = np.concatenate([lk["los"], hl["los"][0]], axis=1)
    is_sat = np.arange(vis.shape[1]) < lk["visible"].shape[1]
    unit = np.concatenate([lk["unit"], hl["unit"][0]], axis=1)
    (sat_m, sat_v), (sat_nm, sat_nv) = (achievable.error_moments(m) for m in (sat.los, sat.nlos))
    (haps_m, haps_v), (haps_nm, haps_nv) = (
        achievable.error_moments(m) for m in (haps.los, haps.nlos)
    )

    def pick(sat_los, sat_nlos, haps_los, haps_nlos):
        return np.where(
            is_sat, np.where(los, sat_los, sat_nlos), np.where(los, haps_los, haps_nlos)
        )

    psi = pick(sat.psi_los_per_m2, sat.psi_nlos_per_m2, haps.psi_los_per_m2, haps.psi_nlos_per_m2)
    sat_clock, haps_clock, _ = sc.clock_groups
    clock = np.concatenate(
        [np.broadcast_to(sat_clock[0], lk["visible"].shape),
         np.full(hl["visible"][0].shape, haps_clock)], axis=1,
    )  # fmt: skip
    return {
        "unit": unit,
        "visible": vis,
        "psi": np.where(vis, psi, 0.0),
        "variance": np.where(vis, pick(sat_v, sat_nv, haps_v, haps_nv), np.inf),
        "mean": pick(sat_m, sat_nm, haps_m, haps_nm),
        "naive_w": np.where(vis, np.where(is_sat, 1 / sat_v, 1 / haps_v), 0.0),
        "clock": clock,
    }


# ------------------------------------------------------------------ closed forms in the scenario
@pytest.mark.parametrize("haps", [[], HAPS_LLA])
def test_scenario_closed_forms_equal_the_closed_forms_of_its_links(haps):
    sc = _scenario()
    links = _all_links(sc, haps)
    u, vis, clock = links["unit"], links["visible"], links["clock"]
    np.testing.assert_allclose(sc.crlb_m(haps), crlb_3d_m(u, links["psi"]), rtol=1e-12)
    wls = sc.wls_rms_m(haps)
    np.testing.assert_allclose(
        wls, achievable.wls_rms_m(u, links["variance"], vis, clock), rtol=1e-12
    )
    rms, bias = sc.naive_error_m(haps)
    ref = achievable.naive_bias_m(
        u, links["variance"], links["mean"], vis, clock, weight_per_m2=links["naive_w"]
    )
    np.testing.assert_allclose(rms, ref.rms_m, rtol=1e-10)
    np.testing.assert_allclose(bias, ref.bias_norm_m, rtol=1e-10, atol=1e-9)  # 0 when all NLOS
    # NLOS links count for less in the WLS than in the bound; the WLS is the best linear
    # unbiased estimator, so the naive one (biased, other weights) never beats it
    assert np.all(wls > sc.crlb_m(haps)) and np.all(rms >= wls * (1 - 1e-12))
    assert np.median(bias) > 1.0


def test_naive_from_sums_with_other_weights_than_inverse_variance():
    rng = np.random.default_rng(3)
    u = rng.normal(size=(6, 11, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    var, mu = rng.uniform(40, 1500, (6, 11)), rng.uniform(0, 60, (6, 11))
    w, sys_idx = rng.uniform(0.002, 0.03, (6, 11)), rng.integers(0, 2, (6, 11))
    ref = achievable.naive_bias_m(u, var, mu, system_index=sys_idx, weight_per_m2=w)
    got = achievable.naive_bias_from_sums(
        achievable.system_fisher_sums(u, w, sys_idx, 2),
        achievable.system_bias_sums(u, w, mu, sys_idx, 2),
        np.full(6, 11),
        achievable.system_fisher_sums(u, var * w * w, sys_idx, 2),
    )
    np.testing.assert_allclose(got.rms_m, ref.rms_m, rtol=1e-12)
    np.testing.assert_allclose(got.bias_norm_m, ref.bias_norm_m, rtol=1e-10)
    # without the variance sums the covariance is that of w = 1 / V, which these are not
    wrong = achievable.naive_bias_from_sums(
        achievable.system_fisher_sums(u, w, sys_idx, 2),
        achievable.system_bias_sums(u, w, mu, sys_idx, 2),
        np.full(6, 11),
    )
    assert np.max(np.abs(wrong.rms_m / ref.rms_m - 1)) > 0.01


def test_batch_and_single_configuration_agree_and_k_zero_is_satellites_only():
    sc = _scenario()
    enu = sc.haps_lla_to_region_enu(np.asarray(HAPS_LLA))
    batch = np.stack([enu, enu[::-1]])
    act = np.array([[True, True, False], [True, True, True]])
    wls = sc.wls_batch_m(batch, act)[0]
    np.testing.assert_array_equal(wls[0], sc.wls_rms_m(HAPS_LLA[:2]))
    np.testing.assert_array_equal(wls[1], sc.wls_rms_m(HAPS_LLA[::-1]))
    np.testing.assert_array_equal(sc.wls_rms_m(), sc.wls_rms_m(np.zeros((0, 3))))
    mean = sc.mean_wls_rms_m(batch, act)
    np.testing.assert_allclose(mean, wls.mean(axis=-1), rtol=1e-15)
    np.testing.assert_array_equal(sc.objective("wls")(batch, act), mean)  # memo: same value
    with pytest.raises(ValueError, match="metric"):
        sc.objective("p95")


# ------------------------------------------------------------------ one clock per system
def test_gps_only_is_the_single_clock_model_bit_for_bit():
    shared = _scenario(orbits={"clock_per_system": False})
    per_system = _scenario()
    assert per_system.clock_groups[1:] == (0, 1)
    for haps in ([], HAPS_LLA):
        np.testing.assert_array_equal(shared.crlb_m(haps), per_system.crlb_m(haps))
        np.testing.assert_array_equal(shared.wls_rms_m(haps), per_system.wls_rms_m(haps))


def test_per_system_clocks_reproduce_the_hand_built_model_and_the_single_clock_case():
    one = _scenario(orbits={**GPS_GAL, "clock_per_system": False})
    two = _scenario(orbits=GPS_GAL)
    own = _scenario(orbits=GPS_GAL, haps={"time_reference": "own"})
    gal = _scenario(orbits=GPS_GAL, haps={"time_reference": "gal"})
    assert one.clock_groups[1:] == (0, 1) and two.clock_groups[1:] == (0, 2)
    assert own.clock_groups[1:] == (2, 3) and gal.clock_groups[1:] == (1, 2)
    for haps in ([], HAPS_LLA):
        links = _all_links(one, haps)
        # one shared clock: today's 4-state bound of all links
        np.testing.assert_allclose(
            one.crlb_m(haps), crlb_3d_m(links["unit"], links["psi"]), rtol=1e-12
        )
        for sc in (two, own, gal):
            clocks = _all_links(sc, haps)["clock"]
            np.testing.assert_allclose(
                sc.crlb_m(haps),
                achievable.crlb_multi_clock_m(links["unit"], links["psi"], clocks),
                rtol=1e-12,
            )
        # a second clock removes information: the bound never improves
        assert np.all(two.crlb_m(haps) >= one.crlb_m(haps) * (1 - 1e-12))
    # HAPS with a time of their own lose what they share with a system's clock
    assert np.all(own.crlb_m(HAPS_LLA) >= two.crlb_m(HAPS_LLA) * (1 - 1e-12))
    assert np.mean(own.crlb_m(HAPS_LLA)) > np.mean(two.crlb_m(HAPS_LLA))


def test_hand_built_two_clock_example_against_the_inverse_fisher_matrix():
    """A receiver with GPS and Galileo links: the 5-state Fisher matrix inverted by numpy."""
    sc = _scenario(n_rx=3, orbits=GPS_GAL)
    links = _all_links(sc, [])
    for r in range(3):
        vis = links["visible"][r]
        u, psi, clock = links["unit"][r][vis], links["psi"][r][vis], links["clock"][r][vis]
        h = np.concatenate([-u, np.eye(2)[clock]], axis=1)
        fisher = (h * psi[:, None]).T @ h
        expected = np.sqrt(np.trace(np.linalg.inv(fisher)[:3, :3]))
        np.testing.assert_allclose(sc.satellite_only_crlb_m[r], expected, rtol=1e-10)


def test_a_time_reference_outside_the_systems_in_use_is_refused():
    with pytest.raises(ConfigError, match="time_reference 'gps'"):
        parse_config({"orbits": {"source": "nominal", "systems": ["GAL"]}})
    parse_config(
        {"orbits": {"source": "nominal", "systems": ["GAL"]}, "haps": {"time_reference": "gal"}}
    )
    parse_config({"orbits": {"source": "nominal", "systems": ["GAL"], "clock_per_system": False}})


# ------------------------------------------------------------------ Monte Carlo vs closed forms
def test_monte_carlo_of_the_scenario_links_matches_the_closed_forms():
    """The links simulate builds (models, clocks, naive weights) give Monte-Carlo errors that
    match the scenario's closed forms within four standard errors, receiver by receiver."""
    sc = _scenario(n_rx=6, orbits=GPS_GAL)
    links = positioning_links(sc, HAPS_LLA[:2])
    trials = 3000
    stats = simulate_positioning(
        links.receivers_m, links.sources_m, links.model_index, links.models,
        np.random.default_rng(5), trials, system_index=links.system_index,
        estimators=("wls", "naive"), naive_weight_per_m2=links.naive_weight_per_m2,
    )  # fmt: skip
    enu = sc.haps_lla_to_region_enu(np.asarray(HAPS_LLA[:2]))[None]
    closed = {"wls": sc.wls_batch_m(enu)[0, 0], "naive": sc.naive_batch_m(enu)[0][0, 0]}
    for name, st in stats.items():
        sq = np.sum(st.error_m**2, axis=-1)  # (T, R)
        se = sq.std(axis=0) / np.sqrt(trials)
        z = (sq.mean(axis=0) - closed[name] ** 2) / se
        assert np.all(np.abs(z) < 4), (name, z)
    bias = sc.naive_batch_m(enu)[1][0, 0]
    np.testing.assert_allclose(stats["naive"].bias_norm_m, bias, rtol=0.1)


def test_all_los_gaussian_links_give_ml_equal_wls_equal_the_bound():
    gauss = {
        "los": {"kind": "gaussian", "sigma_m": 10.0},
        "nlos": {"kind": "gaussian", "sigma_m": 10.0},
    }
    sc = _scenario(n_rx=4, errors={"satellite": gauss, "haps": gauss})
    row = simulate_count(sc, HAPS_LLA[:1], 1500, np.random.SeedSequence(2))
    crlb = np.asarray(row["receivers"]["crlb_m"])
    np.testing.assert_allclose(row["receivers"]["wls_closed_form_m"], crlb, rtol=1e-12)
    for name in ("ml", "wls", "naive"):
        np.testing.assert_allclose(row["receivers"][f"{name}_rmse_m"], crlb, rtol=0.08)


# ------------------------------------------------------------------ runs and the command line
SMALL = {
    "receivers": {"count": 8},
    "optimizer": {"population": 8, "generations": 3},
    "haps": {"count_max": 3},
    "output": {"figures": False, "report": False},
}


@pytest.fixture(scope="module")
def small_run(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("sim") / "run"
    run_experiment(parse_config(SMALL), run_dir)
    return run_dir


def test_summary_has_the_closed_forms_per_count_next_to_the_bound(small_run):
    summary = rundir.read_summary(small_run / rundir.SUMMARY)
    sc = Scenario.from_config(parse_config(SMALL))
    assert summary["metric"] == "crlb" and summary["settings"]["metric"] == "crlb"
    assert summary["satellite_only_wls_rms"]["mean_m"] == pytest.approx(
        float(np.mean(sc.wls_rms_m())), rel=1e-12
    )
    for entry in summary["by_count"].values():
        lla = [[h["lat_deg"], h["lon_deg"], h["alt_m"]] for h in entry["haps"]]
        assert entry["mean_m"] == pytest.approx(float(np.mean(sc.crlb_m(lla))), rel=1e-12)
        assert entry["wls_rms"]["mean_m"] == pytest.approx(float(np.mean(sc.wls_rms_m(lla))))
        rms, bias = sc.naive_error_m(lla)
        assert entry["naive_rms"]["mean_m"] == pytest.approx(float(np.mean(rms)))
        assert entry["naive_bias"]["p95_m"] == pytest.approx(float(np.percentile(bias, 95)))
    assert summary["lowest_mean_objective_m_by_count"] == summary["lowest_mean_crlb_m_by_count"]


def test_the_wls_metric_plans_for_the_wls_error_with_the_threshold_on_it(tmp_path):
    config = parse_config({**SMALL, "optimizer": {**SMALL["optimizer"], "metric": "wls"}})
    summary = run_experiment(config, tmp_path / "wls")
    sc = Scenario.from_config(config)
    best = summary["best"]
    lla = [[h["lat_deg"], h["lon_deg"], h["alt_m"]] for h in best["haps"]]
    assert summary["metric"] == "wls"
    assert best["mean_objective_m"] == pytest.approx(float(np.mean(sc.wls_rms_m(lla))), rel=1e-12)
    assert best["mean_crlb_m"] == pytest.approx(float(np.mean(sc.crlb_m(lla))), rel=1e-12)
    assert best["feasible"] == (best["mean_objective_m"] <= config.optimizer.threshold_m)
    assert "on the WLS RMS error" in summary["outcome"]
    assert summary["satellite_only_mean_objective_m"] == pytest.approx(
        float(np.mean(sc.wls_rms_m()))
    )


def test_simulate_writes_every_count_reproducibly(small_run, tmp_path):
    out = simulate_run(small_run, trials=40, seed=3)
    written = json.loads((small_run / SIMULATE).read_text(encoding="utf-8"))
    summary = rundir.read_summary(small_run / rundir.SUMMARY)
    counts = [r["count"] for r in written["results"]]
    assert counts == [0] + sorted(int(k) for k in summary["by_count"])
    assert written["trials"] == 40 and written["seed"] == 3
    for row in written["results"]:
        for key in (
            "crlb_mean_m",
            "ml_rmse_mean_m",
            "wls_rmse_mean_m",
            "naive_rmse_mean_m",
            "ml_p95_m",
            "wls_bias_mean_m",
            "naive_median_m",
            "ml_ratio_mean",
        ):
            assert np.isfinite(row[key]), key  # fmt: skip
        assert len(row["receivers"]["ml_rmse_m"]) == 8
    r0 = written["results"][0]
    assert r0["crlb_mean_m"] == pytest.approx(summary["satellite_only"]["mean_m"], rel=1e-12)
    again = simulate_run(small_run, trials=40, seed=3)
    assert again["results"] == out["results"]
    other = simulate_run(small_run, trials=40, seed=4)
    assert other["results"][0]["ml_rmse_mean_m"] != out["results"][0]["ml_rmse_mean_m"]


def test_report_includes_the_achieved_figure_once_simulated(small_run):
    from hapsplan import report

    simulate_run(small_run, trials=20, seed=1)
    config = parse_config(SMALL)
    summary = rundir.read_summary(small_run / rundir.SUMMARY)
    sc = Scenario.from_config(config)
    figures = report.build_figures(sc, summary, None)
    assert "fig_achieved_by_count" not in figures  # only with simulate.json
    written = [
        p.name for p in report.write_all(small_run, scenario=sc, summary=summary, config=None)
    ]
    assert "fig_achieved_by_count.png" in written
    html = (small_run / rundir.REPORT).read_text(encoding="utf-8")
    assert "Beyond the bound" in html and "fig_achieved_by_count.png" in html


@pytest.mark.parametrize(
    "args, message",
    [
        (["NOPE"], "is not a folder"),
        (["EMPTY"], "is not a finished hapsplan run"),
        (["RUN", "--trials", "0"], "--trials must be at least 1"),
        (["RUN", "--trials", "-5"], "--trials must be at least 1"),
        (["RUN", "--trials", "2.5"], "--trials takes a whole number"),
        (["RUN", "--seed", "x"], "--seed takes a whole number"),
    ],
)
def test_simulate_bad_arguments_are_one_sentence_and_exit_2(
    args, message, small_run, tmp_path, capsys
):
    (tmp_path / "EMPTY").mkdir()
    where = {
        "NOPE": str(tmp_path / "nope"),
        "EMPTY": str(tmp_path / "EMPTY"),
        "RUN": str(small_run),
    }
    argv = ["simulate"] + [where.get(a, a) for a in args]
    try:
        status = cli.main(argv)
    except SystemExit as exc:  # argparse usage errors
        status = exc.code
    err = capsys.readouterr().err
    assert status == 2
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_evaluate_json_keeps_its_keys_and_adds_the_closed_forms(capsys):
    assert cli.main(["evaluate", "--json", "--receivers", "8"]) == 0
    plain = json.loads(capsys.readouterr().out)
    haps = ["--haps", "40.707,-74.009,20000"]
    assert cli.main(["evaluate", "--json", "--receivers", "8", *haps]) == 0
    with_haps = json.loads(capsys.readouterr().out)
    sc = _scenario(n_rx=8)
    assert plain["satellite_only_mean_crlb_m"] == float(np.mean(sc.satellite_only_crlb_m))
    assert plain["satellite_only_mean_wls_rms_m"] == float(np.mean(sc.wls_rms_m()))
    assert plain["clocks"] == 1 and "with_haps_mean_wls_rms_m" not in plain
    rms, bias = sc.naive_error_m(HAPS_LLA[:1])
    assert with_haps["with_haps_mean_naive_rms_m"] == float(np.mean(rms))
    assert with_haps["with_haps_mean_naive_bias_m"] == float(np.mean(bias))
    assert set(plain) <= set(with_haps)
    assert cli.main(["evaluate", "--receivers", "8", *haps]) == 0
    text = capsys.readouterr().out
    assert "satellite-only mean WLS RMS error" in text and "with 1 HAPS mean naive RMS" in text
