"""Simulation: reproducibility, seeds, the DFS error model per propagation state, power, navigation errors."""

from __future__ import annotations

import copy
import functools
import json
import re

import numpy as np
import pytest
from scipy import stats

from sdftrack.doppler import doppler_shift_hz, wavelength_m
from sdftrack.scenario.channel_schema import MultipathSpread
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.scenario.schema import MarkovPropagation, PowerModel
from sdftrack.simulate.measurement import received_power_dbm
from sdftrack.simulate.nlos_error import (
    constant_stretch_bias_hz,
    multipath_doppler_error_hz,
    random_walk_stretch_bias_hz,
)
from sdftrack.simulate.propagation import markov_states
from sdftrack.simulate.run import Geometry, epoch_times, run_seed, scenario_uavs, simulate
from sdftrack.simulate.trajectory import uav_trajectory
from sdftrack.types import Propagation


def assert_same_simulation(a, b) -> None:
    for name in ("time_s", "position_m", "velocity_mps", "doppler_hz", "power_dbm"):
        np.testing.assert_array_equal(getattr(a.measurements, name), getattr(b.measurements, name))
    np.testing.assert_array_equal(a.measurements.uav, b.measurements.uav)
    np.testing.assert_array_equal(a.true_doppler_hz, b.true_doppler_hz)
    np.testing.assert_array_equal(a.truth.emitter_position_m, b.truth.emitter_position_m)


# --- reproducibility and seeds ------------------------------------------------------------


def test_simulate_is_reproducible(small_scenario):
    assert_same_simulation(simulate(small_scenario, 0), simulate(small_scenario, 0))
    assert_same_simulation(simulate(small_scenario, 1), simulate(small_scenario, 1, Geometry(small_scenario)))


def test_runs_differ(small_scenario):
    first, second = simulate(small_scenario, 0), simulate(small_scenario, 1)
    assert not np.allclose(first.measurements.doppler_hz, second.measurements.doppler_hz)
    assert not np.allclose(first.measurements.position_m, second.measurements.position_m)
    # The truth is the same geometry in every run.
    np.testing.assert_array_equal(first.true_doppler_hz, second.true_doppler_hz)


def test_seeds_differ(small_scenario_dict):
    a = simulate(scenario_from_dict(small_scenario_dict), 0)
    small_scenario_dict["seed"] = 8
    b = simulate(scenario_from_dict(small_scenario_dict), 0)
    assert not np.allclose(a.measurements.doppler_hz, b.measurements.doppler_hz)


def test_run_seeds_do_not_depend_on_the_number_of_runs(small_scenario_dict):
    few = scenario_from_dict({**small_scenario_dict, "runs": 3})
    many = scenario_from_dict({**small_scenario_dict, "runs": 50})
    assert_same_simulation(simulate(few, 2), simulate(many, 2))
    for run in range(4):
        expected = np.random.SeedSequence(few.seed).spawn(10)[run]
        assert run_seed(few, run).generate_state(4).tolist() == expected.generate_state(4).tolist()
        assert run_seed(few, run).generate_state(4).tolist() == run_seed(many, run).generate_state(4).tolist()
    states = {tuple(run_seed(few, run).generate_state(4)) for run in range(10)}
    assert len(states) == 10


def test_measurement_layout(small_scenario):
    simulation = simulate(small_scenario, 0)
    rows = simulation.measurements
    times = epoch_times(small_scenario)
    np.testing.assert_allclose(times, np.arange(100) + 0.5)
    assert len(rows) == 3 * len(times)
    assert rows.uav_ids == ["U1", "U2", "U3"]
    # Time order, UAV order at equal times.
    order = np.lexsort((rows.uav, rows.time_s))
    np.testing.assert_array_equal(order, np.arange(len(rows)))
    assert np.all(np.isnan(rows.doppler_sigma_hz))
    assert np.all(rows.propagation_cue == -1)
    np.testing.assert_array_equal(simulation.truth.time_s, times)


def test_true_doppler_is_the_model_on_the_truth(small_moving_scenario_dict):
    small_moving_scenario_dict["emitter"]["carrier_offset"] = {"offset_hz": 40.0, "drift_hz_per_s": -0.1}
    simulation = simulate(scenario_from_dict(small_moving_scenario_dict), 0)
    truth, rows = simulation.truth, simulation.measurements
    np.testing.assert_allclose(truth.carrier_offset_hz, 40.0 - 0.1 * truth.time_s)
    for uav in ("U1", "U2", "U3"):
        mine = rows.uav == uav
        expected = doppler_shift_hz(
            truth.emitter_position_m,
            truth.emitter_velocity_mps,
            truth.uav_position_m[uav],
            truth.uav_velocity_mps[uav],
            900e6,
            truth.carrier_offset_hz,
        )
        np.testing.assert_allclose(simulation.true_doppler_hz[mine], expected, rtol=1e-12)
        np.testing.assert_array_equal(simulation.true_propagation[mine], truth.propagation[uav])


def test_carrier_offset_random_walk(small_scenario_dict):
    small_scenario_dict["emitter"]["carrier_offset"] = {"random_walk_hz_per_sqrt_s": 0.5}
    simulation = simulate(scenario_from_dict(small_scenario_dict), 0)
    steps = np.diff(simulation.truth.carrier_offset_hz)
    assert 0.35 < steps.std() < 0.65
    assert abs(simulation.truth.carrier_offset_hz[0]) < 3.0


def test_schedule_states(small_scenario):
    simulation = simulate(small_scenario, 0)
    t = simulation.truth.time_s
    states = simulation.truth.propagation
    np.testing.assert_array_equal(states["U1"], np.where(t < 60, Propagation.LOS, Propagation.NLOS))
    np.testing.assert_array_equal(states["U2"], np.where(t < 40, Propagation.NLOS, Propagation.LOS))
    expected_u3 = np.select([t < 30, t < 70], [Propagation.OLOS, Propagation.LOS], Propagation.NLOS)
    np.testing.assert_array_equal(states["U3"], expected_u3)


def test_markov_states():
    spec = MarkovPropagation(mean_los_s=40, mean_nlos_s=20, olos_share=0.0, start_state="LOS")
    time_s = np.arange(20000) + 0.5
    states = markov_states(spec, time_s, np.random.default_rng(1))
    assert states[0] == Propagation.LOS
    assert not np.any(states == Propagation.OLOS)
    assert np.mean(states == Propagation.NLOS) == pytest.approx(20 / 60, abs=0.05)
    switches = np.count_nonzero(np.diff(states))
    assert switches == pytest.approx(2 * 20000 / 60, rel=0.2)
    with_olos = markov_states(MarkovPropagation(olos_share=1.0), time_s[:3000], np.random.default_rng(2))
    assert set(np.unique(with_olos)) == {Propagation.OLOS, Propagation.NLOS}


def test_fleet_scenario_simulates(small_scenario_dict):
    data = copy.deepcopy(small_scenario_dict)
    data["uavs"] = {
        "count": 4,
        "start_m": [0, 0],
        "altitude_m": 300,
        "speed_mps": 25,
        "first_heading_deg": 0,
        "sector_deg": 90,
        "legs": [{"turn_deg": 0, "duration_s": 50}, {"turn_deg": 90, "duration_s": 50}],
    }
    data["propagation"] = {"model": "markov"}
    scenario = scenario_from_dict(data)
    assert [u.id for u in scenario_uavs(scenario)] == ["U1", "U2", "U3", "U4"]
    simulation = simulate(scenario, 0)
    assert simulation.measurements.uav_ids == ["U1", "U2", "U3", "U4"]


# --- the error model on a longer flight -------------------------------------------------------

LONG_DURATION_S = 3000


@pytest.fixture(scope="module")
def long_simulation(scenario_dict_factory):
    """``long_simulation(overrides_json)``: 3 UAVs flying boxes around a stationary emitter for 50 min.

    Every UAV is LOS to 1000 s, OLOS to 1500 s, then NLOS; ``overrides_json`` updates sections of
    ``measurement``. Results are cached for the module.
    """

    @functools.cache
    def run(measurement_overrides: str = "{}"):
        data = scenario_dict_factory()
        data["duration_s"] = LONG_DURATION_S
        box = [{"heading_deg": h, "duration_s": 60} for h in (0, 90, 180, 270)] * 13
        for uav in data["uavs"]:
            uav["legs"] = box
            uav["schedule"] = [
                {"state": "LOS", "until_s": 1000},
                {"state": "OLOS", "until_s": 1500},
                {"state": "NLOS", "until_s": LONG_DURATION_S},
            ]
        for section, values in json.loads(measurement_overrides).items():
            data["measurement"][section].update(values)
        scenario = scenario_from_dict(data)
        return scenario, simulate(scenario, 0)

    return run


def errors_by_state(simulation) -> dict[int, np.ndarray]:
    error = simulation.measurements.doppler_hz - simulation.true_doppler_hz
    return {state: error[simulation.true_propagation == state] for state in Propagation}


def test_dfs_error_los_and_olos_match_their_sigma(long_simulation):
    _, simulation = long_simulation()
    errors = errors_by_state(simulation)
    assert len(errors[Propagation.LOS]) == 3 * 1000
    assert len(errors[Propagation.OLOS]) == 3 * 500
    for state, sigma in ((Propagation.LOS, 0.3), (Propagation.OLOS, 0.8)):
        e = errors[state]
        assert e.std() == pytest.approx(sigma, rel=0.06)
        assert abs(e.mean()) < 4 * sigma / np.sqrt(len(e))
        # Gaussian and white: no heavy tails, no correlation from one epoch to the next.
        assert np.max(np.abs(e)) < 5 * sigma
        assert stats.normaltest(e).pvalue > 1e-3
    los = errors[Propagation.LOS].reshape(1000, 3)  # rows are time-major, three UAVs per epoch
    lag1 = np.mean([np.corrcoef(los[1:, k], los[:-1, k])[0, 1] for k in range(3)])
    assert abs(lag1) < 0.1


def test_dfs_error_nlos_is_larger_biased_and_correlated(long_simulation):
    scenario, simulation = long_simulation()
    nlos = scenario.measurement.nlos
    e = errors_by_state(simulation)[Propagation.NLOS]
    assert len(e) == 3 * 1500
    expected_variance = nlos.sigma_hz**2 + nlos.bias_sigma_hz**2 + nlos.outlier_probability * nlos.outlier_sigma_hz**2
    assert e.var() == pytest.approx(expected_variance, rel=0.3)
    assert e.std() > 3 * scenario.measurement.los.sigma_hz
    # The slowly varying bias makes consecutive errors of one UAV correlated (about 16 * 0.97 / 45).
    per_uav = e.reshape(1500, 3)
    lag1 = np.mean([stats.spearmanr(per_uav[1:, k], per_uav[:-1, k]).statistic for k in range(3)])
    assert 0.2 < lag1 < 0.6


def test_nlos_outliers_at_the_configured_rate(long_simulation):
    overrides = json.dumps({"nlos": {"bias_sigma_hz": 0.0, "outlier_probability": 0.1, "outlier_sigma_hz": 30.0}})
    _, simulation = long_simulation(overrides)
    e = errors_by_state(simulation)[Propagation.NLOS]
    # Without bias: N(0, 3) plus, with probability 0.1, N(0, 30). Beyond 15 Hz (5 sigma) nearly only outliers.
    threshold = 15.0
    p_outlier_beyond = 2 * stats.norm.sf(threshold / np.hypot(3.0, 30.0))
    p_noise_beyond = 2 * stats.norm.sf(threshold / 3.0)
    expected = 0.1 * p_outlier_beyond + 0.9 * p_noise_beyond
    observed = np.mean(np.abs(e) > threshold)
    assert observed == pytest.approx(expected, rel=0.2)
    assert observed / p_outlier_beyond == pytest.approx(0.1, rel=0.2)  # the outlier rate itself
    # The bulk is the white NLOS noise.
    assert stats.median_abs_deviation(e, scale="normal") == pytest.approx(3.35, rel=0.08)  # of the mixture
    # No outliers outside NLOS.
    others = np.concatenate([errors_by_state(simulation)[s] for s in (Propagation.LOS, Propagation.OLOS)])
    assert np.max(np.abs(others)) < 5 * 0.8


def test_no_outliers_when_their_probability_is_zero(long_simulation):
    overrides = json.dumps({"nlos": {"bias_sigma_hz": 0.0, "outlier_probability": 0.0}})
    _, simulation = long_simulation(overrides)
    e = errors_by_state(simulation)[Propagation.NLOS]
    assert e.std() == pytest.approx(3.0, rel=0.06)
    assert np.max(np.abs(e)) < 5.5 * 3.0


def test_received_power_follows_the_path_loss_and_excess_losses(long_simulation):
    scenario, simulation = long_simulation()
    power = scenario.measurement.power
    rows, truth = simulation.measurements, simulation.truth
    epoch = np.searchsorted(truth.time_s, rows.time_s)
    uav_position = np.array([truth.uav_position_m[str(u)][k] for u, k in zip(rows.uav, epoch, strict=True)])
    range_m = np.linalg.norm(truth.emitter_position_m[epoch] - uav_position, axis=1)
    free_space_dbm = (
        power.transmit_power_dbm + power.receive_gain_db - 20 * np.log10(4 * np.pi * range_m / wavelength_m(900e6))
    )
    excess = rows.power_dbm - free_space_dbm
    state = simulation.true_propagation
    mean = {s: excess[state == s].mean() for s in Propagation}
    assert mean[Propagation.LOS] == pytest.approx(0.0, abs=0.2)
    assert mean[Propagation.LOS] - mean[Propagation.OLOS] == pytest.approx(power.olos_excess_loss_db, abs=0.3)
    assert mean[Propagation.LOS] - mean[Propagation.NLOS] == pytest.approx(power.nlos_excess_loss_db, abs=0.3)
    for s in Propagation:
        assert excess[state == s].std() == pytest.approx(power.shadowing_sigma_db, rel=0.1)


def test_received_power_meets_the_noise_floor():
    power = PowerModel(shadowing_sigma_db=0.0)
    rng = np.random.default_rng(0)
    far = received_power_dbm(power, np.array([1e9, 1e12]), np.array([0, 2]), 900e6, rng)
    np.testing.assert_allclose(far, power.noise_floor_dbm, atol=0.01)
    # Signal exactly at the noise floor reads 3 dB above it.
    reference = 20 * np.log10(4 * np.pi / wavelength_m(900e6))
    at_floor_range = 10 ** ((power.transmit_power_dbm - reference - power.noise_floor_dbm) / 20)
    level = received_power_dbm(power, np.array([at_floor_range]), np.array([0]), 900e6, rng)
    assert level[0] == pytest.approx(power.noise_floor_dbm + 10 * np.log10(2), abs=1e-6)


def test_navigation_errors_only_in_the_reported_positions(long_simulation):
    scenario, simulation = long_simulation()
    rows, truth = simulation.measurements, simulation.truth
    navigation = scenario.measurement.navigation
    for uav in scenario_uavs(scenario):
        mine = rows.uav == uav.id
        # The truth is the exact trajectory.
        exact_position, exact_velocity = uav_trajectory(uav, scenario.duration_s).state_at(truth.time_s)
        np.testing.assert_array_equal(truth.uav_position_m[uav.id], exact_position)
        np.testing.assert_array_equal(truth.uav_velocity_mps[uav.id], exact_velocity)
        position_error = rows.position_m[mine] - exact_position
        velocity_error = rows.velocity_mps[mine] - exact_velocity
        np.testing.assert_allclose(position_error.std(axis=0), navigation.position_sigma_m, rtol=0.08)
        np.testing.assert_allclose(velocity_error.std(axis=0), navigation.velocity_sigma_mps, rtol=0.08)
        np.testing.assert_allclose(position_error.mean(axis=0), 0.0, atol=4 * navigation.position_sigma_m / 50)


def test_no_navigation_error_reports_the_truth(small_scenario_dict):
    small_scenario_dict["measurement"]["navigation"] = {"position_sigma_m": 0.0, "velocity_sigma_mps": 0.0}
    simulation = simulate(scenario_from_dict(small_scenario_dict), 0)
    rows, truth = simulation.measurements, simulation.truth
    for uav in ("U1", "U2", "U3"):
        mine = rows.uav == uav
        np.testing.assert_array_equal(rows.position_m[mine], truth.uav_position_m[uav])
        np.testing.assert_array_equal(rows.velocity_mps[mine], truth.uav_velocity_mps[uav])


# --- NLOS bias kinds, multipath spread, outages (scenario suite regimes, docs/suite.md) ----------


def _stretches(lengths_on_off: list[tuple[int, int]]) -> np.ndarray:
    """States: for each (nlos, los) pair that many NLOS epochs then that many LOS epochs."""
    parts = [np.r_[np.full(n, Propagation.NLOS), np.full(m, Propagation.LOS)] for n, m in lengths_on_off]
    return np.concatenate(parts).astype(np.int64)


def test_constant_stretch_bias_is_one_normal_draw_per_stretch():
    states = _stretches([(20, 5)] * 2000)
    bias = constant_stretch_bias_hz(states, 6.0, np.random.default_rng(3))
    assert np.all(bias[states != Propagation.NLOS] == 0)
    per_stretch = bias[states == Propagation.NLOS].reshape(2000, 20)
    assert np.all(per_stretch == per_stretch[:, :1])  # held over the stretch
    values = per_stretch[:, 0]
    # The sample variance of 2000 N(0, 36) draws: 36 (n-1)/chi2 bounds.
    low, high = stats.chi2.ppf([0.0005, 0.9995], 1999) / 1999
    assert low * 36 < values.var(ddof=1) < high * 36
    assert abs(values.mean()) < 4 * 6 / np.sqrt(2000)
    assert abs(stats.pearsonr(values[1:], values[:-1]).statistic) < 0.1  # stretches independent


def test_random_walk_bias_starts_at_sigma_and_steps_at_its_intensity():
    states = _stretches([(30, 3)] * 1500)
    interval_s, q = 0.5, 1.5
    bias = random_walk_stretch_bias_hz(states, interval_s, 5.0, q, np.random.default_rng(4))
    assert np.all(bias[states != Propagation.NLOS] == 0)
    per_stretch = bias[states == Propagation.NLOS].reshape(1500, 30)
    assert per_stretch[:, 0].std() == pytest.approx(5.0, rel=0.06)
    steps = np.diff(per_stretch, axis=1).ravel()
    assert steps.std() == pytest.approx(q * np.sqrt(interval_s), rel=0.03)
    assert abs(stats.pearsonr(steps[1:], steps[:-1]).statistic) < 0.05  # independent increments
    # The spread grows like a walk: var(b_end) = sigma^2 + 29 q^2 dt.
    assert per_stretch[:, -1].var() == pytest.approx(25 + 29 * q**2 * interval_s, rel=0.1)


def test_multipath_spread_shrinks_the_uav_term_by_the_mean_cosine():
    # Flying straight at the emitter: each path sees v cos(delta) / lambda; the power weights are
    # independent of the angles, so E[error] = (v / lambda) (E[cos delta] - 1) = (v / lambda) (exp(-s^2/2) - 1).
    count, speed, spread_deg, carrier = 4000, 30.0, 25.0, 900e6
    uav = np.zeros((count, 3))
    velocity = np.tile([speed, 0.0, 0.0], (count, 1))
    emitter = np.tile([2000.0, 0.0, 0.0], (count, 1))
    spec = MultipathSpread(paths=8, azimuth_spread_deg=spread_deg)
    error = multipath_doppler_error_hz(spec, uav, velocity, emitter, carrier, np.random.default_rng(5))
    s = np.deg2rad(spread_deg)
    expected = speed / wavelength_m(carrier) * (np.exp(-(s**2) / 2) - 1)
    assert np.all(error <= 0)  # no path is faster towards the emitter than the direct one
    assert error.mean() == pytest.approx(expected, rel=0.05)
    # Flying across the line of sight the sine terms are symmetric: zero mean, spread about v s / lambda.
    across = multipath_doppler_error_hz(
        spec, uav, np.tile([0.0, speed, 0.0], (count, 1)), emitter, carrier, np.random.default_rng(6)
    )
    assert abs(across.mean()) < 4 * across.std() / np.sqrt(count)
    assert 0.2 * speed * s / wavelength_m(carrier) < across.std() < speed * s / wavelength_m(carrier)


def _nlos_errors(long_simulation, nlos_overrides: dict) -> tuple[np.ndarray, object]:
    scenario, simulation = long_simulation(json.dumps({"nlos": nlos_overrides}))
    return errors_by_state(simulation)[Propagation.NLOS].reshape(-1, 3), scenario


def test_constant_bias_kind_in_the_simulation(long_simulation):
    errors, _ = _nlos_errors(
        long_simulation, {"bias_kind": "constant", "bias_sigma_hz": 8.0, "outlier_probability": 0.0}
    )
    # One 1500 s NLOS stretch per UAV: about the stretch's bias the error is the white 3 Hz noise.
    assert (errors - errors.mean(axis=0)).std() == pytest.approx(3.0, rel=0.06)
    assert stats.normaltest(errors[:, 0]).pvalue > 1e-3


def test_random_walk_bias_kind_in_the_simulation(long_simulation):
    errors, _ = _nlos_errors(
        long_simulation,
        {"bias_kind": "random_walk", "bias_walk_hz_per_sqrt_s": 0.5, "sigma_hz": 0.5, "outlier_probability": 0.0},
    )
    # Differences of consecutive errors: walk step (0.5 Hz) plus twice the white variance.
    steps = np.diff(errors, axis=0)
    assert steps.std() == pytest.approx(np.sqrt(0.5**2 + 2 * 0.5**2), rel=0.06)


def test_default_bias_kind_is_the_gauss_markov_draws(long_simulation):
    _, default = long_simulation()
    _, explicit = long_simulation(json.dumps({"nlos": {"bias_kind": "gauss_markov"}}))
    np.testing.assert_array_equal(default.measurements.doppler_hz, explicit.measurements.doppler_hz)


def test_multipath_only_changes_the_nlos_rows(long_simulation):
    _, plain = long_simulation()
    _, spread = long_simulation(json.dumps({"nlos": {"multipath": {"paths": 6, "azimuth_spread_deg": 30}}}))
    nlos = plain.true_propagation == Propagation.NLOS
    np.testing.assert_array_equal(plain.measurements.doppler_hz[~nlos], spread.measurements.doppler_hz[~nlos])
    np.testing.assert_array_equal(plain.measurements.power_dbm, spread.measurements.power_dbm)
    assert not np.allclose(plain.measurements.doppler_hz[nlos], spread.measurements.doppler_hz[nlos])


def test_outages_drop_exactly_their_rows(small_moving_scenario_dict):
    plain = simulate(scenario_from_dict(small_moving_scenario_dict), 0)
    small_moving_scenario_dict["measurement"]["outages"] = [
        {"uav": "U2", "from_s": 20, "until_s": 45.5},
        {"uav": "U3", "until_s": 60},  # a late joiner
    ]
    cut = simulate(scenario_from_dict(small_moving_scenario_dict), 0)
    m, p = cut.measurements, plain.measurements
    dropped = ((p.uav == "U2") & (p.time_s >= 20) & (p.time_s < 45.5)) | ((p.uav == "U3") & (p.time_s < 60))
    assert len(m.time_s) == len(p.time_s) - dropped.sum() == 300 - 25 - 60
    for name in ("time_s", "doppler_hz", "power_dbm", "position_m"):
        np.testing.assert_array_equal(getattr(m, name), getattr(p, name)[~dropped])
    np.testing.assert_array_equal(cut.true_propagation, plain.true_propagation[~dropped])
    np.testing.assert_array_equal(cut.true_doppler_hz, plain.true_doppler_hz[~dropped])
    assert m.time_s[m.uav == "U3"].min() == 60.5
    np.testing.assert_array_equal(cut.truth.uav_position_m["U3"], plain.truth.uav_position_m["U3"])


@pytest.mark.parametrize(
    ("outage", "message"),
    [
        ({"uav": "U9", "until_s": 10}, "measurement.outages[0].uav"),
        ({"uav": "U1", "from_s": 30, "until_s": 20}, "until_s"),
    ],
)
def test_bad_outages_are_refused(small_scenario_dict, outage, message):
    from sdftrack.scenario.load import ScenarioError

    small_scenario_dict["measurement"]["outages"] = [outage]
    with pytest.raises(ScenarioError, match=re.escape(message)):
        scenario_from_dict(small_scenario_dict)


@pytest.mark.parametrize(("split", "seed", "ok"), [("tune", 99, True), ("tune", 100, False), ("check", 100, True),
                                                   ("check", 7, False)])  # fmt: skip
def test_suite_split_fixes_the_seed_range(small_scenario_dict, split, seed, ok):
    from sdftrack.scenario.load import ScenarioError

    small_scenario_dict.update(suite={"split": split}, seed=seed)
    if ok:
        assert scenario_from_dict(small_scenario_dict).suite.split == split
    else:
        with pytest.raises(ScenarioError, match="seed"):
            scenario_from_dict(small_scenario_dict)


@pytest.mark.parametrize(
    "nlos",
    [
        {"bias_kind": "constant"},
        {"bias_kind": "random_walk", "bias_walk_hz_per_sqrt_s": 0.7},
        {"multipath": {"paths": 5, "azimuth_spread_deg": 25}},
    ],
)
def test_new_nlos_errors_draw_alike_whole_or_epoch_by_epoch(small_moving_scenario_dict, nlos):
    # The closed loop measures one epoch at a time; the open loop the whole run at once.
    from sdftrack.simulate.measurement import ErrorModelSource, UavKinematics

    small_moving_scenario_dict["measurement"]["nlos"].update(nlos)
    scenario = scenario_from_dict(small_moving_scenario_dict)
    geometry = Geometry(scenario)
    time_s = geometry.time_s
    emitter_position, emitter_velocity = geometry.emitter.state_at(time_s)
    uav = geometry.uavs[0]
    position, velocity = geometry.uav_trajectories[uav.id].state_at(time_s)
    states = np.where((time_s > 20) & (time_s < 70), Propagation.NLOS, Propagation.LOS).astype(np.int64)

    def kinematics(rows):
        return UavKinematics(
            time_s[rows], position[rows], velocity[rows], emitter_position[rows], emitter_velocity[rows],
            np.zeros(len(time_s))[rows], states[rows], geometry.uav_trajectories[uav.id], geometry.emitter,
        )  # fmt: skip

    source = ErrorModelSource(scenario.measurement, scenario.carrier_hz)
    whole = source.measure(kinematics(slice(None)), np.random.default_rng(11))
    run = source.run(len(time_s), np.random.default_rng(11))
    stepped = np.concatenate([run.measure(kinematics(slice(k, k + 1))).doppler_hz for k in range(len(time_s))])
    np.testing.assert_allclose(stepped, whole.doppler_hz, rtol=0, atol=1e-9)
