"""The learned DFS error model (sdftrack/estimate/graph/error_model.py) on synthetic residuals of known statistics."""

import numpy as np
import pytest

from sdftrack.estimate.graph.error_model import DopplerErrorModel
from sdftrack.scenario.estimation_schema import GraphSpec, NoiseSpec


def _model(**graph):
    return DopplerErrorModel(GraphSpec(**graph), NoiseSpec(), interval_s=1.0)


@pytest.mark.parametrize("true_sigma_hz", [0.2, 0.4, 1.0])
def test_los_sigma_is_recovered_from_residuals_with_outliers(true_sigma_hz):
    rng = np.random.default_rng(3)
    model = _model()
    nominal = np.full(5, 0.4)
    outliers = 0
    for _ in range(1500):  # 7500 rows, several memories (error_model_memory_rows): the start is forgotten
        # A residual at an estimate that used the row: its variance is the noise's times 1 - leverage.
        leverage = rng.uniform(0.0, 0.5, 5)
        residual = rng.normal(0.0, true_sigma_hz * np.sqrt(1.0 - leverage))
        gross = rng.random(5) < 0.05
        outliers += gross.sum()
        residual[gross] += rng.normal(0.0, 10.0, gross.sum())
        model.observe_los(residual, leverage, nominal)
    assert model.los_sigma_hz(np.array([0.4]))[0] == pytest.approx(true_sigma_hz, rel=0.08)
    assert model.los_scale == pytest.approx(true_sigma_hz / 0.4, rel=0.08)
    assert 1.0 - model.inlier_share == pytest.approx(outliers / 7500, abs=0.02)


def test_fixed_model_keeps_the_schema_values():
    model = _model(error_model="fixed")
    model.observe_los(np.full(5, 3.0), np.zeros(5), np.full(5, 0.4))
    assert model.los_scale == 1.0
    assert model.los_sigma_hz(np.array([0.4]))[0] == 0.4


def _stretches(model, rng, bias, white_hz, stretches=40, length=30):
    """Feed NLOS residuals: ``stretches`` stretches of ``length`` s of one UAV, bias(start, t) plus white noise."""
    t = 0.0
    for _ in range(stretches):
        start = rng.normal(0.0, 10.0)
        values = bias(start, length) + rng.normal(0.0, white_hz, length)
        for value in values:
            model.observe_nlos(t, np.array(["U1"]), np.array([True]), np.array([value]))
            t += 1.0
        model.observe_nlos(t, np.array(["U1"]), np.array([False]), np.array([0.0]))  # the stretch ends
        t += 1.0


def test_a_bias_constant_per_stretch_is_recognised():
    rng = np.random.default_rng(5)
    model = _model()
    _stretches(model, rng, lambda start, n: np.full(n, start), white_hz=0.5)
    assert model.nlos_bias_kind == "constant"
    assert model.nlos_white_sigma_hz == pytest.approx(0.5, rel=0.1)
    assert model.nlos_walk_hz_per_sqrt_s < 0.15


def test_a_random_walk_bias_and_its_intensity_are_recovered():
    rng = np.random.default_rng(6)
    model = _model()
    walk = 1.0  # [Hz/sqrt(s)], steps of 1 s
    _stretches(model, rng, lambda start, n: start + np.cumsum(rng.normal(0.0, walk, n)), white_hz=0.5)
    assert model.nlos_bias_kind == "walk"
    assert model.nlos_walk_hz_per_sqrt_s == pytest.approx(walk, rel=0.15)
    assert model.nlos_white_sigma_hz == pytest.approx(0.5, abs=0.25)


def test_with_no_data_the_model_is_the_schema_one():
    model = _model()
    assert model.nlos_walk_hz_per_sqrt_s == GraphSpec().nlos_bias_walk_hz_per_sqrt_s
    assert model.nlos_white_sigma_hz == NoiseSpec().nlos_sigma_hz
    assert model.los_scale == 1.0
    assert model.inlier_share == pytest.approx(GraphSpec().error_model_inlier_share_prior)


def test_the_graph_learns_the_los_std_of_its_data_and_stays_consistent():
    """The LOS scenario of tests/test_graph.py on a straight route, a 0.2 Hz DFS noise and the trackers told 0.4 Hz."""
    from dataclasses import replace

    from test_graph import context_of, epoch_inputs, los_scenario_dict, run_graph

    from sdftrack.evaluate.metrics import inside_two_sigma_on_grid
    from sdftrack.scenario.load import scenario_from_dict
    from sdftrack.simulate.run import simulate

    spec = los_scenario_dict(duration_s=200, sigma_hz=0.2)
    spec["emitter"]["route"]["waypoints_m"] = [[0, 0], [1600, 0]]
    scenario = scenario_from_dict(spec)
    simulation = simulate(scenario, 0)
    inputs = [replace(epoch, sigma_hz=np.full(len(epoch.sigma_hz), 0.4)) for epoch in epoch_inputs(simulation)]
    fusion, online = run_graph(context_of(scenario), inputs)
    model = fusion.book.error_model
    assert model.los_sigma_hz(np.array([0.4]))[0] == pytest.approx(0.2, rel=0.2)  # 0.225 Hz when written
    assert model.inlier_share > 0.9
    inside = inside_two_sigma_on_grid(online, simulation.truth)
    assert np.nanmean(inside) >= 0.85


def test_a_poor_receivers_los_std_is_learned_from_few_high_leverage_rows():
    """A poor receiver (1 Hz, nominal 0.4 Hz) seen by three UAVs: 450 rows whose settled residuals the estimate
    rests on heavily (leverage 0.5-0.85, as with 2-4 UAVs). Running EM sums (responsibilities taken at an earlier,
    smaller scale) and prior pseudo-rows weighed against rows of weight (1 - L)^2 kept the scale near 1.6 here."""
    rng = np.random.default_rng(14)
    model = _model()
    nominal = np.full(3, 0.4)
    for _ in range(150):
        leverage = rng.uniform(0.5, 0.85, 3)
        residual = rng.normal(0.0, 1.0 * np.sqrt(1.0 - leverage))
        gross = rng.random(3) < 0.05
        residual[gross] += rng.normal(0.0, 10.0, gross.sum())
        model.observe_los(residual, leverage, nominal)
    assert model.los_sigma_hz(np.array([0.4]))[0] == pytest.approx(1.0, rel=0.1)


def test_rows_the_estimate_rests_on_wholly_do_not_pull_the_los_std_down():
    """One UAV LOS among NLOS ones: most settled residuals have leverage 0.95-0.995 (0.5-5 % of the noise left),
    a row of leverage 0.5-0.85 every third epoch. Clipped at 0.9, the high-leverage rows claimed ten times the
    residual variance they have and the learned std came out 0.80-0.87 of the truth (seeds 15-17)."""
    rng = np.random.default_rng(16)
    model = _model()
    for epoch in range(900):
        leverage = rng.uniform(0.95, 0.995, 3)
        if epoch % 3 == 0:
            leverage = np.append(leverage, rng.uniform(0.5, 0.85))
        residual = rng.normal(0.0, 1.0 * np.sqrt(1.0 - leverage))
        model.observe_los(residual, leverage, np.full(len(leverage), 0.4))
    assert model.los_sigma_hz(np.array([0.4]))[0] == pytest.approx(1.0, rel=0.08)


@pytest.mark.accuracy
def test_the_graph_stays_consistent_with_a_poor_receiver():
    """The LOS scenario of tests/test_graph.py, a 1 Hz DFS noise and the trackers told 0.4 Hz: the std is learned
    (0.92 Hz when written; 0.69 Hz with the running EM sums before) and the reported covariance holds."""
    from dataclasses import replace

    from test_graph import context_of, epoch_inputs, los_scenario_dict, run_graph

    from sdftrack.evaluate.metrics import inside_two_sigma_on_grid
    from sdftrack.scenario.load import scenario_from_dict
    from sdftrack.simulate.run import simulate

    spec = los_scenario_dict(duration_s=240, seed=41, sigma_hz=1.0)
    scenario = scenario_from_dict(spec)
    simulation = simulate(scenario, 0)
    inputs = [replace(epoch, sigma_hz=np.full(len(epoch.sigma_hz), 0.4)) for epoch in epoch_inputs(simulation)]
    fusion, online = run_graph(context_of(scenario), inputs)
    assert fusion.book.error_model.los_sigma_hz(np.array([0.4]))[0] == pytest.approx(1.0, rel=0.15)
    inside = np.nanmean(inside_two_sigma_on_grid(online, simulation.truth))
    assert 0.85 <= inside <= 0.98


def _circling_nlos(
    model, rng, lost_share, speed_mps, velocity_error_mps, white_hz=4.0, seconds=600, covariance_given=True
):
    """Feed NLOS residuals of two UAVs circling (30 m/s at 2 km) an emitter that drives at ``speed_mps`` round
    right-angle corners every 60 s and stops for 50 s of every 100 s.

    The residual against the direct-path model is ``b + (1 - s) m + w`` with ``m = (u . v) / lambda``, plus ``s``
    times the estimate's velocity error ``e`` along ``u`` (``r = z - h(x_hat)``, ``m`` at ``v_hat = v + e``): what a
    settled estimate hands the model. NLOS stretches of 35 s with a constant bias each, then a LOS row.
    """
    wavelength = 0.333
    s = 1.0 - lost_share
    biases = {}
    covariance = velocity_error_mps**2 * np.eye(2) if covariance_given else None
    for t in range(seconds):
        moving = (t // 50) % 2 == 0
        heading = 0.5 * np.pi * (t // 60)
        velocity = speed_mps * moving * np.array([np.cos(heading), np.sin(heading)])
        error = rng.normal(0.0, velocity_error_mps, 2)
        uavs, biased, residuals, directions = [], [], [], []
        for k, uav in enumerate(("U1", "U2")):
            angle = 0.015 * t + np.pi * k
            direction = -np.array([np.cos(angle), np.sin(angle)]) / wavelength
            stretch = (uav, (t + 17 * k) // 36)
            bias = biases.setdefault(stretch, rng.normal(0.0, 10.0))
            motion = direction @ velocity
            residuals.append(bias + (1.0 - s) * motion + s * (direction @ error) + rng.normal(0.0, white_hz))
            uavs.append(uav)
            biased.append((t + 17 * k) % 36 != 35)
            directions.append(direction)
        model.observe_nlos(
            float(t), np.array(uavs), np.array(biased), np.array(residuals), np.array(directions), velocity + error,
            covariance,
        )  # fmt: skip


@pytest.mark.parametrize("lost_share", [0.0, 0.95])
def test_the_nlos_velocity_share_is_learned(lost_share):
    """A scattered path that keeps all of the emitter's motion (the measurement-mode biases) and one that keeps
    5 % of it (scatterers all round the emitter, the signal-mode simulator's): the share is recovered."""
    rng = np.random.default_rng(11)
    model = _model()
    _circling_nlos(model, rng, lost_share, speed_mps=12.0, velocity_error_mps=0.3)
    assert model.nlos_velocity_share == pytest.approx(1.0 - lost_share, abs=0.1)


def test_a_velocity_the_estimate_barely_knows_weighs_less_in_the_velocity_share():
    """A velocity estimate 3 m/s off per axis (a quarter of the speed): its error is in ``m`` and in the residual
    alike, which a regression of the one on the other takes for a lost share (errors in variables). Each row's noise
    holding that error's variance under the estimate's velocity covariance halves the pull (this is a reduction, not
    a cure: docs/graph.md, Session 13)."""
    shares = []
    for covariance_given in (False, True):
        rng = np.random.default_rng(12)
        model = _model()
        _circling_nlos(model, rng, 0.0, speed_mps=12.0, velocity_error_mps=3.0, covariance_given=covariance_given)
        shares.append(model.nlos_velocity_share)
    without, with_covariance = shares
    assert without < 0.4
    assert with_covariance > without + 0.1


def test_the_velocity_share_is_the_schemas_when_fixed_or_without_motion():
    rng = np.random.default_rng(13)
    for share in (1.0, 0.3):
        model = _model(error_model="fixed", nlos_velocity_share=share)
        _circling_nlos(model, rng, 0.95, speed_mps=12.0, velocity_error_mps=0.3)
        assert model.nlos_velocity_share == pytest.approx(share, abs=1e-12)
    still = _model()
    _stretches(still, rng, lambda start, n: np.full(n, start), white_hz=0.5)  # no directions or velocity given
    assert still.nlos_velocity_share == 1.0
