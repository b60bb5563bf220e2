"""The posterior Cramér-Rao bound: Fisher information, the Tichavský recursion, and its inputs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import make_small_scenario_dict

from sdftrack.doppler import doppler_shift_hz, planar_doppler_hz
from sdftrack.estimate.base import TrackingContext
from sdftrack.evaluate.pcrlb import (
    NlosBiasProcess,
    fisher_information,
    measurement_sigma_for_bound,
    navigation_sigma_hz,
    pcrlb_for_simulation,
    pcrlb_position_m,
    signal_sigma_hz,
    true_manoeuvre_epochs,
)
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.scenario.schema import EstimationSpec
from sdftrack.simulate.run import simulate
from sdftrack.types import MeasurementSet, Propagation, Truth

CARRIER_HZ = 900e6
ALTITUDE_M = 1.5
HEADINGS_DEG = (0.0, 72.0, 144.0, 216.0, 288.0)


def numerical_gradient(state, uav_position_m, uav_velocity_mps, step=None):
    """Central differences of the Doppler model w.r.t. the state, shape (n_rows, n_state)."""
    state = np.asarray(state, float)
    step = np.array([1e-2, 1e-2, 1e-4, 1e-4, 1e-4][: len(state)]) if step is None else step
    columns = []
    for i in range(len(state)):
        up, down = state.copy(), state.copy()
        up[i] += step[i]
        down[i] -= step[i]
        f_up = planar_doppler_hz(up, uav_position_m, uav_velocity_mps, CARRIER_HZ, ALTITUDE_M)
        f_down = planar_doppler_hz(down, uav_position_m, uav_velocity_mps, CARRIER_HZ, ALTITUDE_M)
        columns.append((f_up - f_down) / (2 * step[i]))
    return np.stack(columns, axis=-1)


def straight_uavs(time_s, count):
    """UAVs flying straight at 25 m/s and 300 m from points round the origin, on different headings."""
    positions, velocities = {}, {}
    for i in range(count):
        heading = np.radians(HEADINGS_DEG[i])
        velocity = 25.0 * np.array([np.sin(heading), np.cos(heading), 0.0])
        start = np.array([2500.0 * np.cos(1.3 * i), 2500.0 * np.sin(1.3 * i), 300.0])
        positions[f"U{i + 1}"] = start + time_s[:, None] * velocity
        velocities[f"U{i + 1}"] = np.tile(velocity, (len(time_s), 1))
    return positions, velocities


def make_truth(n_epochs=40, count=5, emitter_velocity=(0.0, 0.0)):
    """Truth of an emitter near the origin (static or straight CV), UAVs from :func:`straight_uavs`."""
    time_s = np.arange(n_epochs) + 0.5
    velocity = np.array([*emitter_velocity, 0.0])
    position = np.array([100.0, -200.0, ALTITUDE_M]) + time_s[:, None] * velocity
    uav_position, uav_velocity = straight_uavs(time_s, count)
    return Truth(
        time_s=time_s,
        emitter_position_m=position,
        emitter_velocity_mps=np.tile(velocity, (n_epochs, 1)),
        uav_position_m=uav_position,
        uav_velocity_mps=uav_velocity,
        propagation={u: np.zeros(n_epochs, np.int64) for u in uav_position},
        carrier_offset_hz=np.zeros(n_epochs),
    )


def rows_of(truth: Truth, uavs=None) -> MeasurementSet:
    """One DFS row per epoch per UAV (the values of the DFS do not matter to the bound)."""
    uavs = list(truth.uav_position_m) if uavs is None else uavs
    time_s = np.repeat(truth.time_s, len(uavs))
    uav = np.tile(np.array(uavs), len(truth.time_s))
    index = np.repeat(np.arange(len(truth.time_s)), len(uavs))
    position = np.array([truth.uav_position_m[u][k] for u, k in zip(uav, index, strict=True)])
    velocity = np.array([truth.uav_velocity_mps[u][k] for u, k in zip(uav, index, strict=True)])
    n = len(time_s)
    return MeasurementSet(time_s, uav, position, velocity, np.zeros(n), np.full(n, np.nan), np.full(n, np.nan))


def context(**spec) -> TrackingContext:
    return TrackingContext(CARRIER_HZ, ALTITUDE_M, 1.0, EstimationSpec(**spec))


def test_fisher_information_matches_numerical_derivatives():
    rng = np.random.default_rng(1)
    state = np.array([300.0, -150.0, 6.0, -4.0, 12.0])
    uav_position = rng.uniform(-3000, 3000, (6, 3))
    uav_position[:, 2] = 300.0
    uav_velocity = np.column_stack([rng.uniform(-25, 25, (6, 2)), np.zeros(6)])
    sigma = rng.uniform(0.2, 5.0, 6)
    gradient = numerical_gradient(state, uav_position, uav_velocity)
    expected = (gradient / sigma[:, None]).T @ (gradient / sigma[:, None])
    analytic = fisher_information(state, uav_position, uav_velocity, sigma, CARRIER_HZ, ALTITUDE_M)
    np.testing.assert_allclose(analytic, expected, rtol=1e-5, atol=1e-12)


def test_static_emitter_without_process_noise_is_inverse_of_summed_fisher():
    truth = make_truth()
    rows = rows_of(truth)
    sigma = np.full(len(rows), 0.3)
    bound = pcrlb_position_m(truth, rows, sigma, context(motion="stationary"), initial_position_std_m=1000.0)
    information = np.eye(2) / 1000.0**2
    for k in range(len(truth.time_s)):
        uavs = list(truth.uav_position_m)
        position = np.array([truth.uav_position_m[u][k] for u in uavs])
        velocity = np.array([truth.uav_velocity_mps[u][k] for u in uavs])
        state = np.array([*truth.emitter_position_m[k, :2], 0.0, 0.0])
        gradient = numerical_gradient(state, position, velocity)[:, :2] / 0.3
        information = information + gradient.T @ gradient
        assert bound[k] == pytest.approx(np.sqrt(np.trace(np.linalg.inv(information))), rel=1e-6)


def test_deterministic_constant_velocity_matches_batch_information():
    """With no process noise the recursion is the information about x_k of all DFSs mapped through F."""
    truth = make_truth(n_epochs=25, emitter_velocity=(6.0, -3.0))
    rows = rows_of(truth)
    sigma = np.full(len(rows), 0.5)
    bound = pcrlb_position_m(
        truth, rows, sigma, context(), accel_sigma=0.0, initial_position_std_m=1000.0, initial_speed_std_mps=8.0
    )
    last = len(truth.time_s) - 1

    def transition(dt):
        f = np.eye(4)
        f[0, 2] = f[1, 3] = dt
        return f

    # The prior sits on x_0 = F(t_0 - t_K) x_K; each DFS at t_j sees x_j = F(t_j - t_K) x_K.
    to_first = transition(truth.time_s[0] - truth.time_s[last])
    information = to_first.T @ np.diag([1e-6, 1e-6, 1 / 64, 1 / 64]) @ to_first
    for k in range(len(truth.time_s)):
        uavs = list(truth.uav_position_m)
        position = np.array([truth.uav_position_m[u][k] for u in uavs])
        velocity = np.array([truth.uav_velocity_mps[u][k] for u in uavs])
        state = np.array([*truth.emitter_position_m[k, :2], *truth.emitter_velocity_mps[k, :2]])
        mapped = numerical_gradient(state, position, velocity) @ transition(truth.time_s[k] - truth.time_s[last])
        information = information + (mapped / 0.5).T @ (mapped / 0.5)
    expected = np.sqrt(np.trace(np.linalg.inv(information)[:2, :2]))
    assert bound[last] == pytest.approx(expected, rel=1e-4)


def test_bound_shrinks_with_more_uavs_and_smaller_sigma():
    truth = make_truth(emitter_velocity=(8.0, 0.0))
    three, five = rows_of(truth, ["U1", "U2", "U3"]), rows_of(truth)
    spec = context()
    bound_three = pcrlb_position_m(truth, three, np.full(len(three), 0.5), spec)
    bound_five = pcrlb_position_m(truth, five, np.full(len(five), 0.5), spec)
    bound_five_sharp = pcrlb_position_m(truth, five, np.full(len(five), 0.25), spec)
    assert np.all(bound_five <= bound_three + 1e-9)
    assert np.all(bound_five_sharp <= bound_five + 1e-9)
    assert bound_five[-1] < 0.9 * bound_three[-1]
    assert bound_five_sharp[-1] < 0.7 * bound_five[-1]


def test_unknown_offset_and_missing_rows_only_loosen_the_bound():
    truth = make_truth(emitter_velocity=(5.0, 5.0))
    rows = rows_of(truth)
    sigma = np.full(len(rows), 0.4)
    known = pcrlb_position_m(truth, rows, sigma, context())
    unknown = pcrlb_position_m(truth, rows, sigma, context(carrier_offset_sigma_hz=100.0))
    assert np.all(unknown >= known - 1e-9)
    silenced = sigma.copy()
    silenced[rows.uav == "U1"] = np.nan  # rows without a usable std add nothing
    assert np.all(pcrlb_position_m(truth, rows, silenced, context()) >= known - 1e-9)


def test_measurement_sigma_for_bound_follows_the_error_model(small_moving_scenario_dict):
    simulation = simulate(scenario_from_dict(small_moving_scenario_dict), 0)
    sigma = measurement_sigma_for_bound(simulation, navigation=False)
    spec = simulation.scenario.measurement
    state = simulation.true_propagation
    assert np.allclose(sigma[state == Propagation.LOS], spec.los.sigma_hz)
    assert np.allclose(sigma[state == Propagation.OLOS], spec.olos.sigma_hz)
    assert np.allclose(sigma[state == Propagation.NLOS], np.hypot(spec.nlos.sigma_hz, spec.nlos.bias_sigma_hz))
    bound = pcrlb_for_simulation(simulation, context())
    assert bound.shape == simulation.truth.time_s.shape
    assert np.all(np.isfinite(bound)) and np.all(bound > 0)
    assert bound[-1] < bound[0]


def navigation_only_scenario(scenario_dict, position_sigma_m, velocity_sigma_mps):
    """The small scenario all LOS at 0.05 Hz, with the given UAV navigation errors."""
    for uav in scenario_dict["uavs"]:
        uav["schedule"] = [{"state": "LOS", "until_s": 100}]
    scenario_dict["measurement"]["los"] = {"sigma_hz": 0.05}
    scenario_dict["measurement"]["navigation"] = {
        "position_sigma_m": position_sigma_m,
        "velocity_sigma_mps": velocity_sigma_mps,
    }
    return scenario_from_dict(scenario_dict)


@pytest.mark.parametrize(("position_sigma_m", "velocity_sigma_mps"), [(20.0, 0.0), (0.0, 0.3), (10.0, 0.2)])
def test_bound_sigma_holds_the_residuals_of_the_reported_uav_states(
    small_moving_scenario_dict, position_sigma_m, velocity_sigma_mps
):
    """The row std with the navigation term is the std of what a tracker sees at the true emitter state.

    Independent of the gradients: the DFS predicted by the Doppler model itself from the REPORTED UAV
    states, against the measured one, over all runs' rows.
    """
    scenario = navigation_only_scenario(small_moving_scenario_dict, position_sigma_m, velocity_sigma_mps)
    normalised = []
    for run in range(4):
        simulation = simulate(scenario, run)
        truth, rows = simulation.truth, simulation.measurements
        epoch = np.searchsorted(truth.time_s, rows.time_s - 1e-6)
        predicted = doppler_shift_hz(
            truth.emitter_position_m[epoch], truth.emitter_velocity_mps[epoch], rows.position_m, rows.velocity_mps,
            scenario.carrier_hz, truth.carrier_offset_hz[epoch],
        )  # fmt: skip
        normalised.append((rows.doppler_hz - predicted) / measurement_sigma_for_bound(simulation))
        without = measurement_sigma_for_bound(simulation, navigation=False)
        assert np.allclose(without, 0.05)
        assert np.median(measurement_sigma_for_bound(simulation)) > 3 * 0.05  # navigation dominates
    normalised = np.concatenate(normalised)
    # About 1200 rows: the std of a unit normal's sample std is about 2 %.
    assert np.std(normalised) == pytest.approx(1.0, abs=0.08)
    assert abs(np.mean(normalised)) < 0.1


def test_navigation_errors_only_loosen_the_bound(small_moving_scenario_dict):
    simulation = simulate(scenario_from_dict(small_moving_scenario_dict), 0)
    exact = pcrlb_position_m(
        simulation.truth, simulation.measurements, measurement_sigma_for_bound(simulation, navigation=False), context()
    )
    with_navigation = pcrlb_position_m(
        simulation.truth, simulation.measurements, measurement_sigma_for_bound(simulation), context()
    )
    assert np.all(with_navigation >= exact - 1e-9)
    assert with_navigation[-1] > 1.03 * exact[-1]
    assert np.all(navigation_sigma_hz(simulation) > 0)
    still = navigation_only_scenario(small_moving_scenario_dict, 0.0, 0.0)
    assert np.all(navigation_sigma_hz(simulate(still, 0)) == 0)


def test_constant_stretch_bias_is_one_unknown_per_stretch():
    """A bias constant over U1's whole-run NLOS stretch is one more parameter of a batch fit."""
    truth = make_truth(n_epochs=25)
    truth.propagation["U1"][:] = Propagation.NLOS
    rows = rows_of(truth)
    white, bias = 3.0, 4.0
    sigma = np.where(rows.uav == "U1", white, 0.3)
    process = NlosBiasProcess(bias, "constant")
    bound = pcrlb_position_m(
        truth, rows, sigma, context(motion="stationary"), initial_position_std_m=1000.0, nlos_bias=process
    )
    uavs = list(truth.uav_position_m)
    # Batch information over [x, y, b_U1, ..., b_U5]; only U1's bias is ever seen (the others keep their prior).
    information = np.diag([1000.0**-2, 1000.0**-2] + [bias**-2] * len(uavs))
    for k in range(len(truth.time_s)):
        position = np.array([truth.uav_position_m[u][k] for u in uavs])
        velocity = np.array([truth.uav_velocity_mps[u][k] for u in uavs])
        state = np.array([*truth.emitter_position_m[k, :2], 0.0, 0.0])
        design = np.zeros((len(uavs), 2 + len(uavs)))
        design[:, :2] = numerical_gradient(state, position, velocity)[:, :2]
        design[0, 2] = 1.0
        design /= np.array([white] + [0.3] * (len(uavs) - 1))[:, None]
        information = information + design.T @ design
        assert bound[k] == pytest.approx(np.sqrt(np.trace(np.linalg.inv(information)[:2, :2])), rel=1e-6)


def test_bias_process_steps():
    assert NlosBiasProcess(4.0, "constant").step(2.0) == (1.0, 0.0)
    assert NlosBiasProcess(4.0, "random_walk", walk_hz_per_sqrt_s=0.5).step(2.0) == (1.0, pytest.approx(0.5))
    phi, q = NlosBiasProcess(4.0, "gauss_markov", correlation_s=10.0).step(2.0)
    assert phi == pytest.approx(np.exp(-0.2)) and q == pytest.approx(16.0 * (1 - np.exp(-0.4)))


def test_evaluate_bound_models_the_stretch_bias_of_error_measurements(small_moving_scenario_dict):
    """``pcrlb_for_simulation`` (evaluate's bound) takes bias states by default for the error model."""
    simulation = simulate(scenario_from_dict(small_moving_scenario_dict), 0)
    nlos = simulation.scenario.measurement.nlos
    white = measurement_sigma_for_bound(simulation, white_nlos=True)
    process = NlosBiasProcess(nlos.bias_sigma_hz, nlos.bias_kind, nlos.bias_correlation_s)
    explicit = pcrlb_position_m(simulation.truth, simulation.measurements, white, context(), nlos_bias=process)
    np.testing.assert_allclose(pcrlb_for_simulation(simulation, context()), explicit)
    plain = pcrlb_for_simulation(simulation, context(), nlos_bias_states=False)
    assert not np.allclose(plain, explicit)


def test_signal_bound_sigma_holds_the_channel_errors(small_moving_scenario_dict):
    """Signal-level rows: the bound's std is at least the receiver's, and normalises the realised errors."""
    small_moving_scenario_dict["measurement"]["model"] = "signal"
    small_moving_scenario_dict["measurement"]["navigation"] = {"position_sigma_m": 0.0, "velocity_sigma_mps": 0.0}
    simulation = simulate(scenario_from_dict(small_moving_scenario_dict), 0)
    sigma = measurement_sigma_for_bound(simulation)
    np.testing.assert_array_equal(sigma, signal_sigma_hz(simulation))
    reported = simulation.measurements.doppler_sigma_hz
    assert np.all(sigma >= reported)
    error = simulation.measurements.doppler_hz - simulation.true_doppler_hz
    nlos = simulation.true_propagation == Propagation.NLOS
    # The scattered path's Doppler is several Hz off the direct one's: far more than the tone's own std.
    assert np.median(sigma[nlos]) > 1.5 * np.median(reported[nlos])
    for state in (Propagation.LOS, Propagation.NLOS):
        mine = simulation.true_propagation == state
        normalised = error[mine] / sigma[mine]
        robust_std = 1.4826 * np.median(np.abs(normalised - np.median(normalised)))
        assert 0.6 < robust_std <= 1.05
    # The error model keeps its analytic stds.
    assert not np.array_equal(
        measurement_sigma_for_bound(simulate(scenario_from_dict(make_small_scenario_dict(moving=True)), 0)),
        signal_sigma_hz(simulate(scenario_from_dict(make_small_scenario_dict(moving=True)), 0)),
    )


def test_an_unknown_drift_rate_only_loosens_the_bound():
    truth = make_truth(emitter_velocity=(5.0, 5.0))
    rows = rows_of(truth)
    sigma = np.full(len(rows), 0.4)
    unknown = context(carrier_offset_sigma_hz=100.0)
    walking = pcrlb_position_m(truth, rows, sigma, unknown)
    drifting = pcrlb_position_m(truth, rows, sigma, unknown, carrier_drift_sigma_hz_per_s=0.1)
    assert np.all(drifting >= walking - 1e-9)
    assert drifting[-1] > 1.005 * walking[-1]
    # A drift rate known to be zero is no state: a prior std tending to zero gives the walk-only bound.
    nearly = pcrlb_position_m(truth, rows, sigma, unknown, carrier_drift_sigma_hz_per_s=1e-9)
    np.testing.assert_allclose(nearly, walking, rtol=1e-6)


def test_evaluate_bound_takes_the_simulated_carrier_process(small_moving_scenario_dict):
    small_moving_scenario_dict["emitter"]["carrier_offset"] = {
        "offset_hz": 20.0,
        "drift_hz_per_s": 0.05,
        "random_walk_hz_per_sqrt_s": 0.05,
    }
    small_moving_scenario_dict["estimation"]["carrier_offset_sigma_hz"] = 50.0
    scenario = scenario_from_dict(small_moving_scenario_dict)
    simulation = simulate(scenario, 0)
    unknown = context(carrier_offset_sigma_hz=50.0)
    explicit = pcrlb_for_simulation(
        simulation, unknown, carrier_walk_hz_per_sqrt_s=0.05,
        carrier_drift_sigma_hz_per_s=scenario.estimation.graph.carrier_drift_sigma_hz_per_s,
    )  # fmt: skip
    np.testing.assert_allclose(pcrlb_for_simulation(simulation, unknown), explicit)
    trackers_walk = pcrlb_for_simulation(simulation, unknown, carrier_walk_hz_per_sqrt_s=0.02)
    assert not np.allclose(trackers_walk, explicit)


def test_bias_states_redrawn_every_epoch_equal_white_bias():
    """A stretch of one epoch draws an independent bias per DFS: exactly white noise of the summed variance."""
    truth = make_truth(n_epochs=30, emitter_velocity=(4.0, 1.0))
    alternating = (np.arange(30) % 2 == 0).astype(np.int64) * Propagation.NLOS
    for u in ("U1", "U3"):
        truth.propagation[u][:] = alternating
    rows = rows_of(truth)
    pairs = zip(rows.uav, rows.time_s, strict=True)
    nlos_row = np.array([truth.propagation[u][int(t)] == Propagation.NLOS for u, t in pairs])
    white, bias = 3.0, 4.0
    combined = np.where(nlos_row, np.hypot(white, bias), 0.3)
    plain = pcrlb_position_m(truth, rows, combined, context())
    with_states = pcrlb_position_m(truth, rows, np.where(nlos_row, white, 0.3), context(), nlos_bias=(bias, 30.0))
    np.testing.assert_allclose(with_states, plain, rtol=1e-6)


def test_correlated_bias_states_give_a_larger_bound():
    truth = make_truth(n_epochs=40, emitter_velocity=(8.0, 0.0))
    for u in ("U1", "U2", "U3"):
        truth.propagation[u][:] = Propagation.NLOS
    rows = rows_of(truth)
    nlos_row = np.isin(rows.uav, ["U1", "U2", "U3"])
    plain = pcrlb_position_m(truth, rows, np.where(nlos_row, 5.0, 0.3), context())
    with_states = pcrlb_position_m(truth, rows, np.where(nlos_row, 3.0, 0.3), context(), nlos_bias=(4.0, 30.0))
    assert np.all(with_states >= plain - 1e-9)
    assert with_states[-1] > 1.05 * plain[-1]


def test_bound_given_the_true_manoeuvres_only_loosens_from_the_manoeuvre_on():
    truth = make_truth(emitter_velocity=(8.0, 0.0))
    rows = rows_of(truth, ["U1", "U2", "U3"])
    sigma, spec = np.full(len(rows), 0.5), context(accel_sigma=0.1)
    plain = pcrlb_position_m(truth, rows, sigma, spec)
    none = np.zeros(len(truth.time_s), bool)
    np.testing.assert_array_equal(pcrlb_position_m(truth, rows, sigma, spec, manoeuvres=(none, 0.7)), plain)
    flagged = none.copy()
    flagged[20] = True
    given = pcrlb_position_m(truth, rows, sigma, spec, manoeuvres=(flagged, 0.7))
    np.testing.assert_array_equal(given[:20], plain[:20])
    assert given[20] > 1.01 * plain[20]  # 202.6 against 199.3 m
    assert np.all(given[20:] >= plain[20:] - 1e-12)


def test_true_manoeuvres_of_a_stop_and_go_route():
    truth = make_truth(n_epochs=10, emitter_velocity=(8.0, 0.0))
    assert not true_manoeuvre_epochs(truth).any()
    velocity = truth.emitter_velocity_mps.copy()
    velocity[:4] = 0.0  # waits, then drives off between epochs 3 and 4
    stop_and_go = dataclasses.replace(truth, emitter_velocity_mps=velocity)
    np.testing.assert_array_equal(np.flatnonzero(true_manoeuvre_epochs(stop_and_go)), [4])
