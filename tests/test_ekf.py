"""The per-UAV Kalman filters (``sdftrack.estimate.ekf``): model pieces, bank behaviour, consistency, accuracy."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import ExtendedKalmanFilter
from scipy.stats import chi2

from sdftrack.doppler import planar_doppler_hz
from sdftrack.estimate.base import EpochInput, TrackingContext
from sdftrack.estimate.ekf import (
    DopplerEkf,
    EkfBank,
    FilterConfig,
    MotionModel,
    ScalarDopplerEkf,
    StateLayout,
    close_pairs,
    mirror_about_track,
    normalized_estimation_error_squared,
    normalized_innovation_squared,
    tangential_velocity_components,
)
from sdftrack.estimate.ekf.model import chi_square_one_quantile
from sdftrack.estimate.ekf.uav_tracker import windowed_position_covariances, windowed_velocity_gain
from sdftrack.evaluate.runner import tracking_context
from sdftrack.scenario.load import load_scenario, scenario_from_dict
from sdftrack.scenario.schema import EkfSpec, Scenario
from sdftrack.simulate.run import Geometry, Simulation, simulate
from sdftrack.types import Estimate, Propagation

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.yaml"

# --- helpers ------------------------------------------------------------------------------


def los_scenario(duration_s: float = 200.0, seed: int = 7, **estimation: Any) -> Scenario:
    """LOS all the time, Gaussian DFS errors, no navigation error; a CV emitter; three circling UAVs.

    Each UAV turns continuously (60 deg every 10 s at 6 deg/s), so one UAV alone observes
    the emitter's full state; the emitter drives one straight street at 8 m/s.
    ``estimation`` entries replace the defaults (e.g. ``ekf={"variant": "ukf"}``).
    """

    def circling(index: int, start_m: list[float], heading_deg: float) -> dict[str, Any]:
        legs = [{"heading_deg": heading_deg + 60 * k, "duration_s": 10} for k in range(int(duration_s // 10) + 1)]
        schedule = [{"state": "LOS", "until_s": duration_s}]
        return {"id": f"U{index}", "start_m": start_m, "altitude_m": 300, "speed_mps": 25, "legs": legs,
                "schedule": schedule}  # fmt: skip

    data = {
        "name": "los_gaussian",
        "seed": seed,
        "carrier_hz": 900e6,
        "duration_s": duration_s,
        "emitter": {"altitude_m": 1.5, "route": {"waypoints_m": [[0, 0], [3000, 1500]], "speed_mps": 8.0}},
        "uavs": [circling(1, [-1500, -1000], 0), circling(2, [1500, -1500], 90), circling(3, [0, 1500], 200)],
        "measurement": {"los": {"sigma_hz": 0.3}},
        # The velocity prior's per-axis std is that of an 8 m/s velocity in a random direction.
        "estimation": {"accel_sigma": 0.003, "ekf": {"initial_speed_sigma_mps": 8.0 / np.sqrt(2.0)}, **estimation},
    }
    return scenario_from_dict(data)


def true_states(simulation: Simulation) -> np.ndarray:
    truth = simulation.truth
    return np.concatenate([truth.emitter_position_m[:, :2], truth.emitter_velocity_mps[:, :2]], axis=1)


#: NIS records per bank built by :func:`run_bank_with_synthetic_start`, keyed by ``id(bank)``.
bank_nis: dict[int, dict[str, list[tuple[float, float]]]] = {}


def run_bank_with_synthetic_start(
    scenario: Scenario,
    simulation: Simulation,
    start_sigma_m: float,
    rng: np.random.Generator,
    context: TrackingContext | None = None,
) -> tuple[EkfBank, dict[str, list[Estimate]]]:
    """Feed a bank every epoch; the first epoch carries a ``windowed:<uav>`` start = truth + N(0, sigma^2 I).

    The measurements are LOS (sensed state LOS) and ``sigma_hz`` is the true LOS sigma.
    """
    context = context or tracking_context(scenario)
    nis: dict[str, list[tuple[float, float]]] = {}
    bank = EkfBank(context, nis_observer=lambda uav, time_s, value: nis.setdefault(uav, []).append((time_s, value)))
    # The NIS records the caller asked for, beside the bank (which keeps none itself).
    bank_nis[id(bank)] = nis
    truth = simulation.truth
    sigma_hz = scenario.measurement.los.sigma_hz
    estimates: dict[str, list[Estimate]] = {}
    for k, (time_s, rows) in enumerate(simulation.measurements.epochs()):
        upstream = {}
        if k == 0:
            for uav in rows.uav:
                covariance = np.full((4, 4), np.nan)
                covariance[:2, :2] = np.eye(2) * start_sigma_m**2
                position = truth.emitter_position_m[k, :2] + start_sigma_m * rng.standard_normal(2)
                upstream[f"windowed:{uav}"] = Estimate(time_s, np.array([*position, np.nan, np.nan]), covariance)
        n = len(rows)
        epoch = EpochInput(time_s, rows, np.full(n, int(Propagation.LOS)), np.full(n, sigma_hz), upstream)
        for name, estimate in bank.step(epoch).items():
            estimates.setdefault(name, []).append(estimate)
    return bank, estimates


def mean_position_error_m(estimates: list[Estimate], simulation: Simulation, after_s: float = 0.0) -> float:
    times = np.array([e.time_s for e in estimates])
    index = np.searchsorted(simulation.truth.time_s, times)
    positions = np.array([e.position_m for e in estimates])
    errors = np.linalg.norm(positions - simulation.truth.emitter_position_m[index, :2], axis=1)
    return float(errors[times >= after_s].mean())


# --- model pieces (fast) -------------------------------------------------------------------


def test_motion_model_is_the_exactly_discretised_white_acceleration_model():
    layout = StateLayout(moving=True, has_offset=True)
    motion = MotionModel(layout, accel_sigma=0.5, offset_walk_hz_per_sqrt_s=0.02)
    for dt in (0.5, 1.0, 3.0):
        transition, noise = motion.matrices(dt)
        # filterpy orders [x, vx, y, vy]; the filter state is [x, y, vx, vy, offset].
        reference = Q_continuous_white_noise(dim=2, dt=dt, spectral_density=0.25, block_size=2)
        order = [0, 2, 1, 3]
        np.testing.assert_allclose(noise[:4, :4], reference[np.ix_(order, order)])
        np.testing.assert_allclose(transition[:2, 2:4], dt * np.eye(2))
        assert noise[4, 4] == pytest.approx(0.02**2 * dt)
    assert motion.matrices(1.0)[0] is motion.matrices(1.0 + 1e-12)[0]  # cached per dt


def test_stationary_layout_has_no_velocity_and_no_process_noise():
    layout = StateLayout(moving=False, has_offset=False)
    transition, noise = MotionModel(layout, 0.5, 0.0).matrices(2.0)
    assert layout.dim == 2
    np.testing.assert_array_equal(transition, np.eye(2))
    np.testing.assert_array_equal(noise, np.zeros((2, 2)))
    np.testing.assert_array_equal(layout.to_full(np.array([10.0, 20.0])), [10.0, 20.0, 0.0, 0.0])


def test_nlos_bias_state_is_gauss_markov_and_only_seen_by_nlos_dfs():
    layout = StateLayout(moving=True, has_offset=False, has_nlos_bias=True)
    transition, noise = MotionModel(layout, 0.5, 0.0, nlos_bias_sigma_hz=4.0, nlos_bias_correlation_s=30.0).matrices(
        1.0
    )
    decay = np.exp(-1 / 30)
    assert transition[4, 4] == pytest.approx(decay)
    assert noise[4, 4] == pytest.approx(16 * (1 - decay**2))
    context = TrackingContext(900e6, 1.5, 1.0, scenario_from_dict(_tiny_scenario()).estimation)
    config = FilterConfig.from_context(context)
    state = np.array([1000.0, 2000.0, 3.0, -2.0, 2.5])
    uav_position, uav_velocity = np.array([0.0, 0.0, 300.0]), np.array([25.0, 0.0, 0.0])
    clean = planar_doppler_hz(state[:4], uav_position, uav_velocity, 900e6, 1.5)
    assert config.doppler_hz(state, uav_position, uav_velocity, nlos=False) == pytest.approx(clean)
    assert config.doppler_hz(state, uav_position, uav_velocity, nlos=True) == pytest.approx(clean + 2.5)
    assert config.doppler_jacobian(state, uav_position, uav_velocity, nlos=True)[4] == 1.0
    assert config.doppler_jacobian(state, uav_position, uav_velocity, nlos=False)[4] == 0.0


@pytest.mark.parametrize(
    ("estimation", "dim"), [({}, 5), ({"carrier_offset_sigma_hz": 50.0}, 6), ({"motion": "stationary"}, 3)]
)
def test_one_pass_model_matches_the_separate_value_and_jacobian(estimation: dict[str, Any], dim: int):
    data = _tiny_scenario()
    data["estimation"].update(estimation)
    config = FilterConfig.from_context(tracking_context(scenario_from_dict(data)))
    assert config.layout.dim == dim
    rng = np.random.default_rng(4)
    points = np.concatenate([rng.uniform(0, 2000, (6, 2)), rng.normal(0, 3, (6, dim - 2))], axis=1)
    uav_position = np.concatenate([rng.uniform(-500, 500, (6, 2)), np.full((6, 1), 300.0)], axis=1)
    uav_velocity = np.concatenate([rng.normal(0, 25, (6, 2)), np.zeros((6, 1))], axis=1)
    nlos = np.arange(6) % 2 == 1
    values, jacobian = config.doppler_and_jacobian(points, uav_position, uav_velocity, nlos)
    # The same model in another order of operations: equal to rounding.
    np.testing.assert_allclose(values, config.doppler_hz(points, uav_position, uav_velocity, nlos), rtol=1e-12)
    np.testing.assert_allclose(
        jacobian, config.doppler_jacobian(points, uav_position, uav_velocity, nlos), rtol=1e-10, atol=1e-15
    )


@pytest.mark.parametrize("count", [2, 3, 4, 7, 12])
def test_close_pairs_are_the_pairs_within_the_merge_distance(count: int):
    """The component bound only skips solves: the result is the brute-force pairwise test's."""
    rng = np.random.default_rng(count)
    states, covariances = [], []
    for _ in range(count):
        a = rng.normal(size=(5, 5)) * rng.uniform(0.3, 3.0, 5)
        covariances.append(a @ a.T + 0.1 * np.eye(5))
        states.append(rng.normal(0.0, 1.0, 5) + 8.0 * rng.integers(0, 3))  # clusters: near and far pairs
    expected = set()
    for j in range(count):
        for i in range(j):
            difference = states[j] - states[i]
            if difference @ np.linalg.solve(covariances[j] + covariances[i], difference) < 4.0:
                expected.add((i, j))
    assert expected
    assert close_pairs(states, covariances, 4.0, EkfSpec().merge_bound_margin) == expected


def test_mirror_about_track_reflects_across_the_uav_line():
    uav_position, uav_velocity = np.array([100.0, 0.0, 300.0]), np.array([0.0, 30.0, 0.0])  # flying north on x=100
    covariance = np.array([[400.0, 100.0], [100.0, 900.0]])
    mirrored, mirrored_covariance = mirror_about_track(np.array([600.0, 50.0]), covariance, uav_position, uav_velocity)
    np.testing.assert_allclose(mirrored, [-400.0, 50.0])
    np.testing.assert_allclose(mirrored_covariance, [[400.0, -100.0], [-100.0, 900.0]])
    on_track, _ = mirror_about_track(np.array([100.0, 700.0]), covariance, uav_position, uav_velocity)
    np.testing.assert_allclose(on_track, [100.0, 700.0])
    assert mirror_about_track(np.array([1.0, 2.0]), covariance, uav_position, np.zeros(3)) is None


def test_tangential_velocity_components_keep_the_prior_variance():
    means, sigma, log_weights = tangential_velocity_components(8.0, 15, 2.0)
    weights = np.exp(log_weights)
    assert weights.sum() == pytest.approx(1.0)
    assert np.sum(weights * means) == pytest.approx(0.0, abs=1e-9)
    # Truncated at +-2 sigma: the mixture keeps most of the prior's variance.
    assert 0.8 * 64.0 < np.sum(weights * means**2) + sigma**2 < 64.0
    assert np.all(np.isfinite(tangential_velocity_components(8.0, 3, 2.0)[2]))
    assert tangential_velocity_components(8.0, 1, 2.0) == (pytest.approx([0.0]), 8.0, pytest.approx([0.0]))


def _random_filter_states(rng: np.random.Generator, count: int, dim: int):
    """Random states, covariances, Jacobian rows, transitions (CV-like) and process noises of ``count`` filters."""
    factors = rng.normal(size=(count, dim, dim))
    covariances = factors @ factors.transpose(0, 2, 1) * rng.lognormal(0, 3, (count, 1, 1)) + np.eye(dim)
    states = rng.normal(size=(count, dim)) * 100
    jacobians = rng.normal(size=(count, dim)) * rng.lognormal(0, 2, (count, 1))
    transitions = np.tile(np.eye(dim), (count, 1, 1))
    transitions[:, 0, 2] = transitions[:, 1, 3] = rng.uniform(0.2, 3.0, count)
    noises = np.array([np.diag(rng.uniform(0.0, 1.0, dim)) for _ in range(count)])
    return states, covariances, jacobians, transitions, noises


def test_the_gate_quantile_is_scipy_stats_chi2_to_the_bit():
    """The NIS gate without scipy.stats: ``chi_square_one_quantile`` equals ``chi2.ppf(p, 1)`` exactly."""
    rng = np.random.default_rng(3)
    probabilities = [*rng.uniform(0.0, 1.0, 500), *(1.0 - 10.0 ** -rng.uniform(0.0, 12.0, 500)), 0.999, 0.99]
    for p in probabilities:
        assert chi_square_one_quantile(float(p)) == float(chi2.ppf(p, 1))
    context = TrackingContext(900e6, 1.5, 1.0, scenario_from_dict(_tiny_scenario()).estimation)
    assert FilterConfig.from_context(context).gate_nis == float(chi2.ppf(context.spec.ekf.gate_probability, 1))


def test_the_ekf_is_filterpys_extended_kalman_filter():
    """The EKF is filterpy's ``ExtendedKalmanFilter`` (a subclass with a cheaper scalar update), as specified."""
    assert isinstance(ScalarDopplerEkf.new(5), ExtendedKalmanFilter)


@pytest.mark.parametrize("dim", [4, 5, 6])
def test_scalar_update_is_filterpys_update_bit_for_bit(dim: int):
    """``ScalarDopplerEkf`` predicts and updates to exactly filterpy's numbers (its own update as the reference)."""
    rng = np.random.default_rng(dim)
    states, covariances, jacobians, transitions, noises = _random_filter_states(rng, 40, dim)
    for x, p, h, f, q in zip(states, covariances, jacobians, transitions, noises, strict=True):
        z, hx, r = rng.normal() * 50, rng.normal() * 50, rng.lognormal()
        ours, theirs = ScalarDopplerEkf(dim, 1), ExtendedKalmanFilter(dim, 1)
        for kf in (ours, theirs):
            kf.x, kf.P, kf.F, kf.Q = x.copy(), p.copy(), f, q
            kf.predict()
        ours.update_scalar(z, h, hx, r)
        theirs.update(z, lambda _x, h=h: h[None, :], lambda _x, hx=hx: hx, R=np.array([[r]]))
        assert np.array_equal(ours.x, theirs.x) and np.array_equal(ours.P, theirs.P)
        assert theirs.S[0, 0] == ours.S and theirs.y[0] == ours.y
        np.testing.assert_array_equal(ours.K, theirs.K[:, 0])


def test_stacked_predict_and_update_give_each_filters_own_numbers():
    """``predict_many``/``update_many`` on a stack equal ``predict``/``update_scalar`` filter by filter, bit for bit."""
    rng = np.random.default_rng(11)
    count, dim = 17, 5
    states, covariances, jacobians, transitions, noises = _random_filter_states(rng, count, dim)
    z, hx, r = rng.normal(size=count) * 50, rng.normal(size=count) * 50, rng.lognormal(size=count)

    def fresh():
        filters = [ScalarDopplerEkf(dim, 1) for _ in range(count)]
        for kf, x, p in zip(filters, states, covariances, strict=True):
            kf.x, kf.P = x.copy(), p.copy()
        return filters

    alone, stacked = fresh(), fresh()
    for kf, f, q, row in zip(alone, transitions, noises, range(count), strict=True):
        kf.F, kf.Q = f, q
        kf.predict()
        kf.update_scalar(z[row], jacobians[row], hx[row], r[row])
    predicted_x, predicted_p = ScalarDopplerEkf.predict_many(stacked, list(transitions), list(noises))
    ScalarDopplerEkf.update_many(stacked, predicted_x, predicted_p, z.tolist(), jacobians, hx, r.tolist())
    for one, many in zip(alone, stacked, strict=True):
        assert np.array_equal(one.x, many.x) and np.array_equal(one.P, many.P)


def test_batched_windowed_covariances_are_the_one_by_one_ones():
    rng = np.random.default_rng(5)
    fixes = []
    for k in range(6):
        factor = rng.normal(size=(4, 4))
        covariance = factor @ factor.T * 100
        if k == 2:
            covariance[2:, :] = covariance[:, 2:] = np.nan  # no velocity block
        if k == 4:
            covariance[2:4, 2:4] = -np.eye(2)  # not positive: K = 0
        fixes.append(Estimate(0.0, np.zeros(4), covariance))
    for fix, (given_velocity, whole) in zip(fixes, windowed_position_covariances(fixes), strict=True):
        _, expected_given_velocity, expected_whole = windowed_velocity_gain(fix)
        assert np.array_equal(given_velocity, expected_given_velocity) and np.array_equal(whole, expected_whole)


def test_nees_and_nis_helpers():
    covariance = np.diag([4.0, 9.0, 1.0, 1.0])
    nees = normalized_estimation_error_squared(np.array([2.0, 3.0, 1.0, 0.0]), covariance, np.zeros(4))
    assert nees == pytest.approx(3.0)
    batch = normalized_estimation_error_squared(np.zeros((5, 4)), np.tile(covariance, (5, 1, 1)), np.ones((5, 4)))
    assert batch.shape == (5,)
    assert normalized_innovation_squared(2.0, 4.0) == pytest.approx(1.0)


def _tiny_scenario() -> dict[str, Any]:
    legs = [{"heading_deg": h, "duration_s": 20} for h in (0, 90, 180, 270, 0, 90)]
    return {
        "name": "tiny",
        "seed": 3,
        "carrier_hz": 900e6,
        "duration_s": 60,
        "emitter": {"altitude_m": 1.5, "route": {"waypoints_m": [[800, 900], [1400, 1200]], "speed_mps": 5.0}},
        "uavs": [{"id": "A", "start_m": [0, 0], "altitude_m": 300, "speed_mps": 25, "legs": legs,
                  "schedule": [{"state": "LOS", "until_s": 60}]}],
        "measurement": {"los": {"sigma_hz": 0.3}},
        "estimation": {"accel_sigma": 0.2},
    }  # fmt: skip


def _tiny_estimation(**ekf: Any) -> dict[str, Any]:
    data = _tiny_scenario()
    data["estimation"]["ekf"] = ekf
    return data


@pytest.fixture(scope="module")
def tiny_simulation() -> tuple[Scenario, Simulation]:
    scenario = scenario_from_dict(_tiny_scenario())
    return scenario, simulate(scenario, 0)


def test_bank_starts_from_the_windowed_estimate_and_answers_every_epoch(tiny_simulation):
    scenario, simulation = tiny_simulation
    nis_times = []
    bank = EkfBank(tracking_context(scenario), nis_observer=lambda uav, time_s, nis: nis_times.append((uav, time_s)))
    epochs = list(simulation.measurements.epochs())
    sigma = np.full(1, 0.3)
    # No windowed estimate yet: no filter, no answer.
    assert bank.step(EpochInput(epochs[0][0], epochs[0][1], np.zeros(1, int), sigma, {})) == {}
    assert bank.hypothesis_count("A") == 0
    truth_position = simulation.truth.emitter_position_m[1, :2]
    covariance = np.full((4, 4), np.nan)
    covariance[:2, :2] = np.eye(2) * 50.0**2
    windowed = Estimate(epochs[1][0], np.array([*truth_position, np.nan, np.nan]), covariance)
    answer = bank.step(EpochInput(epochs[1][0], epochs[1][1], np.zeros(1, int), sigma, {"windowed:A": windowed}))
    assert list(answer) == ["ekf:A"]
    start = answer["ekf:A"]
    np.testing.assert_allclose(start.state[:2], truth_position)
    floor_m = scenario.estimation.ekf.windowed_position_floor_m
    for hypothesis in bank.hypotheses("A"):
        if hypothesis.label == "windowed":
            start_covariance = hypothesis.filter.covariance[:2, :2]
            np.testing.assert_allclose(start_covariance, covariance[:2, :2] + floor_m**2 * np.eye(2))
    # The reported covariance is the mixture's about the best mean: it spans the mirror too.
    assert np.linalg.eigvalsh(start.covariance[:2, :2])[-1] > 10 * (50.0**2 + floor_m**2)
    assert np.isnan(start.carrier_offset_hz)  # the carrier is known: no offset state
    # Windowed solution and mirror, each split over the tangential velocity.
    assert bank.hypothesis_count("A") == 2 * scenario.estimation.ekf.velocity_hypotheses
    for time_s, rows in epochs[2:]:
        answer = bank.step(EpochInput(time_s, rows, np.zeros(1, int), sigma, {}))
        assert answer["ekf:A"].time_s == time_s
        assert np.all(np.isfinite(answer["ekf:A"].covariance))
    assert bank.hypothesis_count("A") < 2 * scenario.estimation.ekf.velocity_hypotheses
    assert [time_s for _, time_s in nis_times] == [time_s for time_s, _ in epochs[2:]]
    assert bank.finish() == {}


def test_gate_down_weights_a_gross_outlier():
    scenario = scenario_from_dict(_tiny_scenario())
    config = FilterConfig.from_context(tracking_context(scenario))
    state = np.array([1000.0, 1500.0, 2.0, 1.0, 0.0])
    covariance = np.diag([20.0**2, 20.0**2, 0.3**2, 0.3**2, 16.0])  # a converged filter
    uav_position, uav_velocity = np.array([0.0, 0.0, 300.0]), np.array([25.0, 0.0, 0.0])
    clean = float(config.doppler_hz(state, uav_position, uav_velocity))
    normal, outlier = DopplerEkf(config, state, covariance, 0.0), DopplerEkf(config, state, covariance, 0.0)
    assert not normal.assimilate(1.0, clean + 0.3, 0.3, uav_position, uav_velocity).gated
    record = outlier.assimilate(1.0, clean + 40.0, 0.3, uav_position, uav_velocity)
    assert record.gated and record.nis > config.gate_nis
    # The same outlier through a filter without the gate moves the state much further.
    ungated_config = dataclasses.replace(config, gate_nis=np.inf)
    ungated = DopplerEkf(ungated_config, state, covariance, 0.0)
    assert not ungated.assimilate(1.0, clean + 40.0, 0.3, uav_position, uav_velocity).gated
    moved, moved_ungated = (np.linalg.norm(f.state[2:4] - normal.state[2:4]) for f in (outlier, ungated))
    assert moved < 0.3 * moved_ungated


def test_bank_updates_every_hypothesis_as_its_filter_alone_would(tiny_simulation):
    """The bank's batched model call and gate give each hypothesis what ``DopplerEkf.assimilate`` gives it alone."""
    scenario, simulation = tiny_simulation
    bank = EkfBank(tracking_context(scenario))
    epochs = list(simulation.measurements.epochs())
    covariance = np.full((4, 4), np.nan)
    covariance[:2, :2] = np.eye(2) * 50.0**2
    start = Estimate(epochs[0][0], np.array([*simulation.truth.emitter_position_m[0, :2], np.nan, np.nan]), covariance)
    sigma = np.full(1, 0.3)
    bank.step(EpochInput(epochs[0][0], epochs[0][1], np.zeros(1, int), sigma, {"windowed:A": start}))
    compared = 0
    for k, (time_s, rows) in enumerate(epochs[1:8], start=1):
        nlos = k >= 4  # sensed NLOS from the fourth DFS: the NLOS bias state enters, reset at the stretch's start
        hypotheses = list(bank.hypotheses("A"))
        alone = [copy.deepcopy(h.filter) for h in hypotheses]
        log_likelihoods = [h.log_likelihood for h in hypotheses]
        sensed = np.full(1, int(Propagation.NLOS if nlos else Propagation.LOS))
        bank.step(EpochInput(time_s, rows, sensed, sigma, {}))
        kept = {id(h) for h in bank.hypotheses("A")}
        for hypothesis, filter_alone, log_likelihood in zip(hypotheses, alone, log_likelihoods, strict=True):
            if k == 4:
                filter_alone.reset_nlos_bias()
            record = filter_alone.assimilate(
                time_s, rows.doppler_hz[0], 0.3, rows.position_m[0], rows.velocity_mps[0], nlos=nlos
            )
            if id(hypothesis) in kept:
                # The gate and the likelihood too (the bank computes H P H^T for all hypotheses at once).
                assert hypothesis.log_likelihood == pytest.approx(log_likelihood + record.log_likelihood, rel=1e-12)
                np.testing.assert_allclose(hypothesis.filter.state, filter_alone.state, rtol=1e-12, atol=1e-9)
                np.testing.assert_allclose(hypothesis.filter.covariance, filter_alone.covariance, rtol=1e-10, atol=1e-9)
                compared += 1
    assert compared > 7  # several hypotheses over several DFSs


def test_stationary_motion_holds_the_velocity_at_zero(tiny_simulation):
    scenario = scenario_from_dict({**_tiny_scenario(), "estimation": {"motion": "stationary"}})
    _, simulation = tiny_simulation
    bank, estimates = run_bank_with_synthetic_start(scenario, simulation, 50.0, np.random.default_rng(1))
    last = estimates["ekf:A"][-1]
    np.testing.assert_array_equal(last.state[2:], [0.0, 0.0])
    np.testing.assert_array_equal(last.covariance[2:, :], 0.0)
    assert bank.hypothesis_count("A") <= 2  # no velocity split when there is no velocity


def test_offset_state_is_reported_when_the_carrier_is_unknown(tiny_simulation):
    data = _tiny_scenario()
    data["estimation"]["carrier_offset_sigma_hz"] = 50.0
    scenario = scenario_from_dict(data)
    _, simulation = tiny_simulation
    _, estimates = run_bank_with_synthetic_start(scenario, simulation, 50.0, np.random.default_rng(2))
    first, last = estimates["ekf:A"][0], estimates["ekf:A"][-1]
    assert first.carrier_offset_std_hz == pytest.approx(50.0)
    assert last.carrier_offset_std_hz < 10.0
    assert abs(last.carrier_offset_hz) < 3 * last.carrier_offset_std_hz  # true offset 0


def test_ukf_variant_answers_the_same_interface(tiny_simulation):
    scenario = scenario_from_dict(_tiny_estimation(variant="ukf", velocity_hypotheses=3))
    _, simulation = tiny_simulation
    bank, estimates = run_bank_with_synthetic_start(scenario, simulation, 50.0, np.random.default_rng(3))
    assert set(estimates) == {"ekf:A"}
    assert mean_position_error_m(estimates["ekf:A"], simulation, after_s=40.0) < 60.0
    assert len(bank_nis[id(bank)]["A"]) == len(estimates["ekf:A"]) - 1


def test_diverged_filter_is_reinitialised_from_the_windowed_solver(tiny_simulation):
    scenario, simulation = tiny_simulation
    bank = EkfBank(tracking_context(scenario))
    truth = simulation.truth
    covariance = np.full((4, 4), np.nan)
    covariance[:2, :2] = np.eye(2) * 5.0**2
    sigma = np.full(1, 0.3)
    for k, (time_s, rows) in enumerate(simulation.measurements.epochs()):
        # A confident start 800 m off, then the (correct) windowed estimate at every epoch.
        position = truth.emitter_position_m[k, :2] + (800.0 if k == 0 else 0.0)
        windowed = Estimate(time_s, np.array([*position, np.nan, np.nan]), covariance)
        bank.step(EpochInput(time_s, rows, np.zeros(1, int), sigma, {"windowed:A": windowed}))
    assert bank.reinitialisation_count["A"] >= 1
    assert bank.first_reinitialisation_s["A"] <= 0.5 + 2 * scenario.estimation.ekf.divergence_window
    final = bank.step(EpochInput(time_s, rows.take(slice(0, 0)), np.zeros(0, int), np.zeros(0), {}))["ekf:A"]
    assert np.linalg.norm(final.position_m - truth.emitter_position_m[-1, :2]) < 100.0


# --- consistency, accuracy (fixed seeds, slower) ------------------------------------------------


#: Monte Carlo runs of the consistency test, and the seconds skipped while the filters converge.
CONSISTENCY_RUNS, CONVERGED_AFTER_S = 20, 60.0


@pytest.mark.accuracy
def test_nees_and_nis_are_inside_their_chi_square_bands_on_a_los_gaussian_scenario():
    """Average NEES (dof 4) and NIS (dof 1) over M runs, after convergence, inside the 95% bands.

    The truth is exactly constant-velocity and the filter assumes a tiny white acceleration
    (accel_sigma 0.003 m/s^1.5): with a larger q the filter is (correctly) conservative
    on a CV truth, so NEES would fall below the band.
    """
    scenario = los_scenario()
    geometry = Geometry(scenario)
    nees: dict[str, list[np.ndarray]] = {}
    nis: dict[str, list[np.ndarray]] = {}
    for run in range(CONSISTENCY_RUNS):
        simulation = simulate(scenario, run, geometry)
        bank, estimates = run_bank_with_synthetic_start(scenario, simulation, 100.0, np.random.default_rng(1000 + run))
        truth = true_states(simulation)
        for name, track in estimates.items():
            times = np.array([e.time_s for e in track])
            keep = times >= CONVERGED_AFTER_S
            states = np.array([e.state for e in track])[keep]
            covariances = np.array([e.covariance for e in track])[keep]
            nees.setdefault(name, []).append(normalized_estimation_error_squared(states, covariances, truth[keep]))
        for uav, history in bank_nis.pop(id(bank)).items():
            nis.setdefault(uav, []).append(np.array([value for t, value in history if t >= CONVERGED_AFTER_S]))
    m = CONSISTENCY_RUNS
    nees_band = chi2.ppf([0.025, 0.975], m * 4) / m
    nis_band = chi2.ppf([0.025, 0.975], m * 1) / m
    for name, values in nees.items():
        average = float(np.mean(np.mean(values, axis=0)))  # over runs at each time, then over time
        assert nees_band[0] < average < nees_band[1], (name, average, nees_band)
    for uav, values in nis.items():
        average = float(np.mean(np.mean(values, axis=0)))
        assert nis_band[0] < average < nis_band[1], (uav, average, nis_band)


def paper_with_matched_motion() -> Scenario:
    """scenarios/paper.yaml with the trackers' motion prior matched to its emitter.

    The emitter drives at 1.5 m/s in stop-and-go traffic; the file's accel_sigma 0.5
    (q = 0.25 m^2/s^3) lets a per-UAV filter's velocity wander by 0.5 m/s every second,
    so a Doppler-only filter forgets its position. accel_sigma 0.1 and a 2 m/s
    velocity prior describe this emitter (docs/ekf.md gives both results).
    """
    scenario = load_scenario(PAPER)
    estimation = scenario.estimation.model_copy(
        update={
            "accel_sigma": 0.1,
            "ekf": scenario.estimation.ekf.model_copy(update={"initial_speed_sigma_mps": 2.0}),
        }
    )
    return scenario.model_copy(update={"estimation": estimation})


@pytest.mark.accuracy
def test_ekf_beats_the_windowed_solver_for_most_uavs_on_paper():
    from sdftrack.estimate.pipeline import run_methods

    scenario = paper_with_matched_motion()
    context = tracking_context(scenario)
    errors: dict[str, list[float]] = {}
    for run in range(2):
        simulation = simulate(scenario, run)
        tracks = run_methods(simulation.measurements, context, ["windowed", "ekf"]).tracks
        for name, track in tracks.items():
            index = np.searchsorted(simulation.truth.time_s, track.time_s)
            error = np.linalg.norm(track.position_m - simulation.truth.emitter_position_m[index, :2], axis=1)
            errors.setdefault(name, []).append(float(error.mean()))
    uavs = [name.split(":", 1)[1] for name in errors if name.startswith("windowed:")]
    wins = [u for u in uavs if np.mean(errors[f"ekf:{u}"]) < np.mean(errors[f"windowed:{u}"])]
    assert len(wins) > len(uavs) / 2, {name: np.round(values) for name, values in errors.items()}


def offset_scenario(carrier_offset_sigma_hz: float) -> Scenario:
    """LOS, three UAVs flying squares around a 5 m/s emitter whose carrier is 30 Hz off."""

    def square(index: int, start_m: list[float], heading_deg: float) -> dict[str, Any]:
        legs = [{"heading_deg": heading_deg + 90 * k, "duration_s": 30} for k in range(6)]
        return {"id": f"U{index}", "start_m": start_m, "altitude_m": 300, "speed_mps": 25, "legs": legs,
                "schedule": [{"state": "LOS", "until_s": 180}]}  # fmt: skip

    data = {
        "name": "offset",
        "seed": 11,
        "carrier_hz": 900e6,
        "duration_s": 180,
        "emitter": {
            "altitude_m": 1.5,
            "route": {"waypoints_m": [[1000, 1000], [1900, 1450]], "speed_mps": 5.0},
            "carrier_offset": {"offset_hz": 30.0},
        },
        "uavs": [square(1, [0, 0], 0), square(2, [2500, 0], -90), square(3, [1000, 2600], 180)],
        "measurement": {"los": {"sigma_hz": 0.3}},
        "estimation": {"accel_sigma": 0.1, "carrier_offset_sigma_hz": carrier_offset_sigma_hz},
    }
    return scenario_from_dict(data)


@pytest.mark.accuracy
def test_carrier_offset_state_removes_the_bias_of_an_unknown_offset():
    with_state, without_state = offset_scenario(50.0), offset_scenario(0.0)
    simulation = simulate(with_state, 0)
    errors = {}
    for label, scenario in (("with", with_state), ("without", without_state)):
        _, estimates = run_bank_with_synthetic_start(scenario, simulation, 100.0, np.random.default_rng(5))
        errors[label] = {name: mean_position_error_m(track, simulation, 60.0) for name, track in estimates.items()}
        if label == "with":
            true_offset = simulation.truth.carrier_offset_hz[-1]
            for track in estimates.values():
                last = track[-1]
                assert last.carrier_offset_std_hz < 5.0
                assert abs(last.carrier_offset_hz - true_offset) < 2 * last.carrier_offset_std_hz
    for name in errors["with"]:
        assert errors["with"][name] < 60.0
        assert errors["without"][name] > 5 * errors["with"][name], errors
