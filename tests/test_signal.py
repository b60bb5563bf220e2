"""Signal-level source (sdftrack.simulate.signal) and spectrum-sensing cues (sdftrack.measure.cues)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from sdftrack.doppler import doppler_shift_hz, wavelength_m
from sdftrack.measure.cues import (
    channel_power_dbm,
    classify_propagation,
    doppler_spread_hz,
    k_factor_db,
    rician_k_factor,
    spectral_k_factor,
)
from sdftrack.measure.dfs import sample_times_s
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.scenario.schema import UAV, Leg, MeasurementSpec, PowerModel
from sdftrack.scenario.signal_schema import SignalSpec
from sdftrack.simulate.measurement import UavKinematics
from sdftrack.simulate.run import simulate
from sdftrack.simulate.signal import (
    SignalSource,
    carrier_offset_phase_rad,
    direct_path_phase_rad,
    nlos_tones,
    noise_power_dbm,
    receive,
    simulate_samples,
    sum_of_tones,
    thermal_noise_dbm,
)
from sdftrack.simulate.trajectory import SampledTrajectory, uav_trajectory
from sdftrack.types import Propagation

CARRIER_HZ = 900e6
FS_HZ = 1000.0


def straight(start_m, velocity_mps, duration_s, step_s=0.02) -> SampledTrajectory:
    """Constant-velocity trajectory sampled like the simulator's."""
    time_s = np.arange(0, duration_s + 2 * step_s, step_s)
    position = np.asarray(start_m, float) + np.outer(time_s, velocity_mps)
    return SampledTrajectory(time_s, position, np.tile(np.asarray(velocity_mps, float), (len(time_s), 1)))


def kinematics(uav, emitter, n_intervals, state, offset_hz=0.0) -> UavKinematics:
    """Truth on 1 s intervals centred at 0.5, 1.5, ... s."""
    time_s = np.arange(n_intervals) + 0.5
    uav_position, uav_velocity = uav.state_at(time_s)
    emitter_position, emitter_velocity = emitter.state_at(time_s)
    offset = np.broadcast_to(np.asarray(offset_hz, float), time_s.shape).copy()
    states = np.full(n_intervals, int(state), dtype=np.int64)
    return UavKinematics(
        time_s, uav_position, uav_velocity, emitter_position, emitter_velocity, offset, states, uav, emitter
    )


def true_doppler_hz(k: UavKinematics) -> np.ndarray:
    return doppler_shift_hz(
        k.emitter_position_m, k.emitter_velocity_mps, k.position_m, k.velocity_mps, CARRIER_HZ, k.carrier_offset_hz
    )


def signal_spec(**fields) -> MeasurementSpec:
    return MeasurementSpec(model="signal", signal=SignalSpec(**fields))


STATIC_EMITTER = straight((0.0, 0.0, 1.5), (0.0, 0.0, 0.0), 90)
TOWARDS = straight((-1000.0, -2000.0, 300.0), (0.0, 25.0, 0.0), 90)
ACROSS = straight((-1000.0, -2000.0, 300.0), (25.0, 0.0, 0.0), 90)


# --- building blocks -----------------------------------------------------------------


def test_sum_of_tones_matches_the_direct_sum():
    rng = np.random.default_rng(0)
    for n in (1000, 999, 64):
        amplitude = rng.standard_normal((20, 30)) + 1j * rng.standard_normal((20, 30))
        frequency = rng.uniform(-FS_HZ / 2, FS_HZ / 2, amplitude.shape)
        t = sample_times_s(n, FS_HZ)
        direct = np.einsum("km,kmn->kn", amplitude, np.exp(2j * np.pi * frequency[..., None] * t))
        scale = np.sqrt(np.sum(np.abs(amplitude) ** 2, axis=-1, keepdims=True))
        assert np.max(np.abs(sum_of_tones(amplitude, frequency, n, FS_HZ) - direct) / scale) < 3e-5


def test_direct_path_phase_matches_the_closed_form_range():
    # Constant velocities: r(t) = |(p_e0 - p_u0) + (v_e - v_u) t| in closed form.
    uav = straight((-800.0, -1500.0, 300.0), (20.0, 15.0, 0.0), 30)
    emitter = straight((100.0, 50.0, 1.5), (-6.0, 8.0, 0.0), 30)
    sample_time = (np.arange(3) + 0.5)[:, None] + sample_times_s(1000, FS_HZ)
    relative = np.array([900.0, 1550.0, -298.5]) + np.multiply.outer(sample_time, np.array([-26.0, -7.0, 0.0]))
    range_m = np.linalg.norm(relative, axis=-1)
    expected = -2 * np.pi * (range_m - range_m[:, :1]) / wavelength_m(CARRIER_HZ)
    phase = direct_path_phase_rad(uav, emitter, sample_time, CARRIER_HZ)
    np.testing.assert_allclose(phase, expected, atol=1e-6)


def test_direct_path_frequency_is_the_doppler_model_even_in_a_turn():
    uav = uav_trajectory(
        UAV(
            id="T",
            start_m=(-1500, -1500),
            altitude_m=300,
            speed_mps=25,
            legs=[Leg(heading_deg=0, duration_s=5), Leg(heading_deg=120, duration_s=40)],
        ),
        45,
    )
    sample_time = np.array([[10.0]]) + sample_times_s(1000, FS_HZ)
    phase = direct_path_phase_rad(uav, STATIC_EMITTER, sample_time, CARRIER_HZ)[0]
    midpoint_time = 0.5 * (sample_time[0, 1:] + sample_time[0, :-1])
    frequency = np.diff(phase) * FS_HZ / (2 * np.pi)
    uav_position, uav_velocity = uav.state_at(midpoint_time)
    emitter_position, emitter_velocity = STATIC_EMITTER.state_at(midpoint_time)
    expected = doppler_shift_hz(emitter_position, emitter_velocity, uav_position, uav_velocity, CARRIER_HZ)
    # Turning, the Doppler sweeps by over 2 Hz in the interval; the phase follows it sample by sample,
    # in steps of the 20 ms trajectory grid (positions are linear in between): half a step is 0.025 Hz.
    assert np.ptp(expected) > 2.0
    np.testing.assert_allclose(frequency, expected, atol=0.03)
    # Over the whole interval the phase is the integral of the Doppler.
    integral = np.sum(expected) / FS_HZ
    assert (phase[-1] - phase[0]) / (2 * np.pi) == pytest.approx(integral, abs=1e-3)


def test_carrier_offset_phase_integrates_a_drift():
    t = sample_times_s(1000, FS_HZ)
    offset = 30.0 + 2.0 * t[None, :]
    phase = carrier_offset_phase_rad(offset, FS_HZ)
    expected = 2 * np.pi * (30.0 * (t - t[0]) + (t**2 - t[0] ** 2))
    np.testing.assert_allclose(phase[0], expected, atol=1e-9)


def test_thermal_noise_and_which_noise_governs():
    assert thermal_noise_dbm(1000.0, 0.0) == pytest.approx(-173.98 + 30.0, abs=0.01)
    assert noise_power_dbm(signal_spec(noise_figure_db=6.0)) == pytest.approx(-137.98, abs=0.01)
    spec = MeasurementSpec(
        model="signal", power=PowerModel(noise_floor_dbm=-120.0), signal=SignalSpec(noise_power="power_model")
    )
    assert noise_power_dbm(spec) == -120.0


def test_signal_spec_is_strict_and_checks_thresholds():
    with pytest.raises(ValidationError):
        SignalSpec(sample_rate=1000.0)
    with pytest.raises(ValidationError):
        SignalSpec(cue_los_k_factor_db=0.0, cue_nlos_k_factor_db=3.0)
    with pytest.raises(ValidationError):
        SignalSpec().sample_rate_hz = 2000.0


# --- LOS ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("uav", "emitter"),
    [(TOWARDS, STATIC_EMITTER), (ACROSS, straight((0.0, 0.0, 1.5), (6.0, -5.0, 0.0), 90))],
    ids=["static-emitter", "moving-emitter"],
)
def test_los_dfs_matches_the_exact_doppler(uav, emitter):
    rng = np.random.default_rng(1)
    k = kinematics(uav, emitter, 40, Propagation.LOS)
    pure = SignalSource(signal_spec(los_k_factor_db=60.0), CARRIER_HZ).measure(k, rng)
    assert np.max(np.abs(pure.doppler_hz - true_doppler_hz(k))) < 0.005
    rician = SignalSource(signal_spec(), CARRIER_HZ).measure(k, rng)
    error = rician.doppler_hz - true_doppler_hz(k)
    assert np.sqrt(np.mean(error**2)) < 0.05
    assert np.all(rician.propagation_cue == Propagation.LOS)


def test_los_dfs_in_a_turn_and_with_a_drifting_carrier_offset():
    rng = np.random.default_rng(2)
    uav = uav_trajectory(
        UAV(
            id="T",
            start_m=(-1500, -1500),
            altitude_m=300,
            speed_mps=25,
            legs=[Leg(heading_deg=0, duration_s=10), Leg(heading_deg=150, duration_s=40)],
        ),
        50,
    )
    offset = 35.0 + 0.05 * (np.arange(40) + 0.5)
    k = kinematics(uav, STATIC_EMITTER, 40, Propagation.LOS, offset)
    output = SignalSource(signal_spec(los_k_factor_db=60.0), CARRIER_HZ).measure(k, rng)
    error = output.doppler_hz - true_doppler_hz(k)
    # Turning (25 s at 6 deg/s from t = 10 s), the Doppler curves within each interval: its mean over
    # the interval then differs from its centre value by f'' T^2 / 24, ~0.03 Hz here.
    assert np.max(np.abs(error)) < 0.05
    assert np.max(np.abs(error[:10])) < 0.002


def test_bpsk_with_residual_carrier_keeps_the_line():
    rng = np.random.default_rng(3)
    k = kinematics(TOWARDS, STATIC_EMITTER, 30, Propagation.LOS)
    output = SignalSource(signal_spec(waveform="bpsk", carrier_power_fraction=0.5), CARRIER_HZ).measure(k, rng)
    assert np.sqrt(np.mean((output.doppler_hz - true_doppler_hz(k)) ** 2)) < 0.1
    assert np.mean(output.propagation_cue == Propagation.LOS) > 0.9


# --- power ----------------------------------------------------------------------------


@pytest.mark.parametrize("state", [Propagation.LOS, Propagation.OLOS])
def test_power_sensing_within_one_db_at_moderate_snr(state):
    # -30 dBm EIRP at ~2.2 km and 900 MHz: about 10 dB over the -138 dBm of kT0 B F (1 kHz, F = 6 dB).
    spec = MeasurementSpec(model="signal", power=PowerModel(transmit_power_dbm=-30.0, shadowing_sigma_db=2.0))
    k = kinematics(ACROSS, STATIC_EMITTER, 60, state)
    channel = simulate_samples(k, spec, CARRIER_HZ, np.random.default_rng(4))
    snr_db = channel.signal_power_dbm - channel.noise_power_dbm
    assert 3.0 < np.median(snr_db) < 15.0
    simulated_dbm = 10 * np.log10(10 ** (channel.signal_power_dbm / 10) + 10 ** (channel.noise_power_dbm / 10))
    assert np.max(np.abs(channel_power_dbm(channel.samples) - simulated_dbm)) < 1.0
    reported = SignalSource(spec, CARRIER_HZ).measure(k, np.random.default_rng(4)).power_dbm
    assert np.median(reported) == pytest.approx(np.median(simulated_dbm), abs=1.0)


def test_noise_alone_is_not_detected_and_is_cued_nlos():
    spec = MeasurementSpec(model="signal", power=PowerModel(transmit_power_dbm=-80.0))
    k = kinematics(ACROSS, STATIC_EMITTER, 20, Propagation.LOS)
    channel = simulate_samples(k, spec, CARRIER_HZ, np.random.default_rng(5))
    output = receive(channel.samples, spec.signal, channel.noise_power_dbm)
    assert not output.detected.any()
    assert np.all(output.propagation_cue == Propagation.NLOS)
    assert np.all(output.power_dbm == pytest.approx(channel.noise_power_dbm, abs=0.3))


# --- NLOS -----------------------------------------------------------------------------


def mean_nlos_spread_hz(uav, emitter, spec: MeasurementSpec, seed: int) -> float:
    k = kinematics(uav, emitter, 40, Propagation.NLOS)
    channel = simulate_samples(k, spec, CARRIER_HZ, np.random.default_rng(seed))
    return float(np.mean(doppler_spread_hz(channel.samples, FS_HZ)))


def test_nlos_doppler_spread_grows_with_the_delay_spread():
    spreads = [
        mean_nlos_spread_hz(ACROSS, STATIC_EMITTER, signal_spec(delay_spread_s=delay), 6)
        for delay in (0.1e-6, 0.5e-6, 2e-6)
    ]
    assert spreads[0] < spreads[1] < spreads[2]
    assert spreads[2] > 2 * spreads[0]


def test_nlos_doppler_spread_grows_with_the_uav_speed():
    spreads = [
        mean_nlos_spread_hz(
            straight((-1000.0, -2000.0, 300.0), (speed, 0.0, 0.0), 90), STATIC_EMITTER, signal_spec(), 7
        )
        for speed in (8.0, 16.0, 32.0)
    ]
    assert spreads[0] < spreads[1] < spreads[2]
    assert spreads[2] > 2.5 * spreads[0]


def test_nlos_paths_lie_on_the_ellipses_of_their_delays():
    spec = SignalSpec(local_scatterers=0)
    rng = np.random.default_rng(8)
    emitter = np.array([[0.0, 0.0, 1.5]])
    uav = np.array([[-1200.0, -1600.0, 300.0]])
    amplitude, frequency = nlos_tones(
        emitter, np.zeros((1, 3)), uav, np.array([[25.0, 0.0, 0.0]]), CARRIER_HZ, spec, rng
    )
    assert amplitude.shape == (1, spec.nlos_ellipses * spec.scatterers_per_ellipse)
    assert np.sum(np.abs(amplitude) ** 2) == pytest.approx(1.0)
    # Only the UAV moves: every path's Doppler is below the UAV's full-speed Doppler.
    assert np.all(np.abs(frequency) <= 25.0 / wavelength_m(CARRIER_HZ) + 1e-9)


def test_nlos_dfs_error_is_clearly_larger_than_los():
    rng = np.random.default_rng(9)
    source = SignalSource(signal_spec(), CARRIER_HZ)
    errors = {}
    for state in (Propagation.LOS, Propagation.NLOS):
        k = kinematics(ACROSS, STATIC_EMITTER, 60, state)
        errors[state] = np.sqrt(np.mean((source.measure(k, rng).doppler_hz - true_doppler_hz(k)) ** 2))
    assert errors[Propagation.NLOS] > 20 * errors[Propagation.LOS]
    assert errors[Propagation.NLOS] > 0.5


def test_nlos_is_cued_nlos_and_uses_the_dispersed_estimator():
    k = kinematics(ACROSS, STATIC_EMITTER, 60, Propagation.NLOS)
    spec = signal_spec()
    channel = simulate_samples(k, spec, CARRIER_HZ, np.random.default_rng(10))
    output = receive(channel.samples, spec.signal, channel.noise_power_dbm)
    assert np.mean(output.propagation_cue == Propagation.NLOS) > 0.8
    assert np.all(output.used_line == (output.propagation_cue != Propagation.NLOS))


# --- cues -----------------------------------------------------------------------------


def test_rician_k_factor_of_a_synthetic_rician_process():
    rng = np.random.default_rng(11)
    n_rows, n = 200, 4000
    for k_db in (-10.0, 3.0, 10.0):
        k = 10 ** (k_db / 10)
        diffuse = (rng.standard_normal((n_rows, n)) + 1j * rng.standard_normal((n_rows, n))) * np.sqrt(0.5 / (k + 1))
        samples = np.sqrt(k / (k + 1)) + diffuse
        estimate_db = k_factor_db(rician_k_factor(samples))
        assert np.median(estimate_db) == pytest.approx(k_db, abs=1.0 if k_db > 0 else 4.0)
    # Known noise is taken out of the fading power.
    noisy = 1.0 + 0.1 * (rng.standard_normal((50, n)) + 1j * rng.standard_normal((50, n)))
    assert np.median(k_factor_db(rician_k_factor(noisy, noise_power_mw=0.02))) > 30


def test_spectral_k_factor_and_classification():
    np.testing.assert_allclose(spectral_k_factor([0.9, 0.5], [1.0, 1.0]), [9.0, 1.0])
    np.testing.assert_allclose(spectral_k_factor([0.45], [1.0], carrier_power_fraction=0.5), [9.0])
    cue = classify_propagation(10 ** (np.array([12.0, 6.0, 3.0, -0.1, -30.0]) / 10), los_k_factor_db=6.0)
    assert cue.tolist() == [Propagation.LOS, Propagation.LOS, Propagation.OLOS, Propagation.NLOS, Propagation.NLOS]
    assert classify_propagation([100.0], [False]).tolist() == [Propagation.NLOS]


# --- the source in simulate() -----------------------------------------------------------


def test_simulate_with_the_signal_model(small_scenario_dict):
    small_scenario_dict["measurement"]["model"] = "signal"
    scenario = scenario_from_dict(small_scenario_dict)
    first = simulate(scenario)
    again = simulate(scenario)
    measurements = first.measurements
    assert np.all(np.isfinite(measurements.doppler_hz))
    assert np.all(np.isfinite(measurements.doppler_sigma_hz) & (measurements.doppler_sigma_hz > 0))
    assert set(np.unique(measurements.propagation_cue)) <= {0, 1, 2}
    np.testing.assert_array_equal(measurements.doppler_hz, again.measurements.doppler_hz)
    error = measurements.doppler_hz - first.true_doppler_hz
    los = first.true_propagation == Propagation.LOS
    assert np.median(np.abs(error[los])) < 0.05
    assert np.mean(measurements.propagation_cue[los] == Propagation.LOS) > 0.9
