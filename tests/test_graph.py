"""Factor-graph fusion: factor error functions and Jacobians, bookkeeping, online and batch solvers."""

from __future__ import annotations

import functools

import gtsam
import numpy as np
import pytest
from gtsam.utils.numerical_derivative import numericalDerivative11

from sdftrack.doppler import planar_doppler_hz
from sdftrack.estimate.base import EpochInput, TrackingContext
from sdftrack.estimate.graph import (
    M_ESTIMATORS,
    BackdatedBias,
    BatchProblem,
    DopplerRows,
    EpochRowsPlan,
    FactorBook,
    GraphFusion,
    ManoeuvreSearch,
    MixtureMotion,
    bias_key,
    carrier_drift_link,
    component_costs,
    doppler_error,
    doppler_factor,
    doppler_noise_model,
    drift_key,
    epoch_doppler_error,
    epoch_doppler_factor,
    levenberg_marquardt,
    manoeuvre_components,
    manoeuvre_motion_factor,
    mixture_motion_error,
    motion_factor,
    offset_key,
    robust_loss_and_weight,
    state_key,
    turn_sigma_mps,
)
from sdftrack.estimate.graph.errors import (
    INDETERMINATE_MESSAGE,
    ORPHANED_KEY_MESSAGE,
    is_indeterminate,
    online_failure,
)
from sdftrack.evaluate.metrics import errors_on_grid, inside_two_sigma_on_grid
from sdftrack.evaluate.pcrlb import measurement_sigma_for_bound, pcrlb_position_m
from sdftrack.measure.sensing import Rejudgement
from sdftrack.motion import constant_velocity_model, velocity_jump_covariance
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.scenario.schema import EstimationSpec, GraphSpec
from sdftrack.simulate.run import simulate
from sdftrack.types import Estimate, MeasurementSet, Propagation, Track

CARRIER_HZ = 900e6
ALTITUDE_M = 1.5


# --- helpers --------------------------------------------------------------------------


def los_scenario_dict(n_uav=4, duration_s=120, seed=3, sigma_hz=0.3, estimation=None):
    """UAVs on different headings round a vehicle driving an L-shaped route, LOS and Gaussian noise only."""
    headings = [0, 90, 200, 300, 45][:n_uav]
    starts = [(-1500, -1500), (-2000, 1500), (2000, 2500), (2500, -1000), (0, -2500)][:n_uav]
    uavs = [
        {
            "id": f"U{i + 1}",
            "start_m": list(start),
            "altitude_m": 300,
            "speed_mps": 25,
            "legs": [{"heading_deg": heading, "duration_s": duration_s}],
            "schedule": [{"state": "LOS", "until_s": duration_s}],
        }
        for i, (heading, start) in enumerate(zip(headings, starts, strict=True))
    ]
    return {
        "name": "los",
        "seed": seed,
        "carrier_hz": CARRIER_HZ,
        "duration_s": duration_s,
        "emitter": {
            "altitude_m": ALTITUDE_M,
            "route": {"waypoints_m": [[0, 0], [600, 0], [600, 500]], "speed_mps": 8.0},
        },
        "uavs": uavs,
        "measurement": {"los": {"sigma_hz": sigma_hz}},
        "estimation": estimation or {},
    }


def context_of(scenario) -> TrackingContext:
    return TrackingContext(scenario.carrier_hz, scenario.emitter.altitude_m, scenario.measurement.interval_s,
                           scenario.estimation)  # fmt: skip


def epoch_inputs(simulation, prior_std_m=100.0, seed=0, keep=None):
    """Epochs as the pipeline would pass them, sigma from the true propagation state, and a
    truth-perturbed ``weighted`` estimate standing in for the upstream initialisers."""
    rng = np.random.default_rng(seed)
    truth = simulation.truth
    sigma = measurement_sigma_for_bound(simulation)
    shift = rng.normal(0.0, prior_std_m, 2)
    inputs = []
    for k, (time_s, rows) in enumerate(simulation.measurements.epochs()):
        mask = np.isclose(simulation.measurements.time_s, time_s)
        if keep is not None:
            chosen = keep(time_s, rows.uav)
            rows, mask = rows.take(chosen), np.flatnonzero(mask)[chosen]
        weighted = Estimate(
            time_s, np.array([*(truth.emitter_position_m[k, :2] + shift), np.nan, np.nan]),
            np.diag([prior_std_m**2, prior_std_m**2, np.nan, np.nan]),
        )  # fmt: skip
        inputs.append(EpochInput(time_s, rows, simulation.true_propagation[mask], sigma[mask], {"weighted": weighted}))
    return inputs


def run_graph(context, inputs):
    fusion = GraphFusion(context)
    online = [out["graph"] for out in map(fusion.step, inputs) if "graph" in out]
    return fusion, Track.from_estimates("graph", online)


def random_rows(rng, n=5, state_keys=None):
    state_keys = (state_key(0),) if state_keys is None else state_keys
    position = np.column_stack([rng.uniform(-3000, 3000, (n, 2)), np.full(n, 300.0)])
    velocity = np.column_stack([rng.uniform(-25, 25, (n, 2)), np.zeros(n)])
    row_state = rng.integers(0, len(state_keys), n)
    return DopplerRows(state_keys, row_state, position, velocity, rng.normal(0, 30, n), CARRIER_HZ, ALTITUDE_M)


@pytest.fixture(scope="module")
def los_run():
    scenario = scenario_from_dict(los_scenario_dict())
    simulation = simulate(scenario, 0)
    context = context_of(scenario)
    fusion, online = run_graph(context, epoch_inputs(simulation))
    return simulation, context, fusion, online, fusion.finish()["smoother"]


# --- factors --------------------------------------------------------------------------


def test_doppler_error_is_the_project_model_plus_offset_and_bias():
    rng = np.random.default_rng(0)
    rows = random_rows(rng, state_keys=(state_key(0), state_key(1)))
    values = gtsam.Values()
    states = {k: np.array([*rng.uniform(-500, 500, 2), *rng.uniform(-8, 8, 2)]) for k in rows.state_keys}
    for key, state in states.items():
        values.insert(key, state)
    values.insert(offset_key(0), 17.5)
    values.insert(bias_key(0), -3.25)
    for row in range(len(rows)):
        state = states[rows.state_keys[rows.row_state[row]]]
        model = planar_doppler_hz(state, rows.uav_position_m[row], rows.uav_velocity_mps[row], CARRIER_HZ, ALTITUDE_M)
        plain = doppler_error(rows, row, (), None, values, None)
        shifted = doppler_error(rows, row, (offset_key(0), bias_key(0)), None, values, None)
        assert plain.shape == (1,)
        assert plain[0] == pytest.approx(model - rows.doppler_hz[row], abs=1e-9)
        assert shifted[0] == pytest.approx(plain[0] + 17.5 - 3.25, abs=1e-9)


def test_doppler_jacobians_match_numerical_derivatives():
    rng = np.random.default_rng(1)
    rows = random_rows(rng)
    extra = (offset_key(0), bias_key(3))
    state = np.array([420.0, -310.0, 6.5, -2.0])

    def error_at(state_vector, offset=4.0, bias=-1.0):
        values = gtsam.Values()
        values.insert(rows.state_keys[0], state_vector)
        values.insert(extra[0], float(np.asarray(offset).item()))
        values.insert(extra[1], float(np.asarray(bias).item()))
        return values

    for row in range(len(rows)):
        jacobians = [np.zeros((1, 4)), np.zeros((1, 1)), np.zeros((1, 1))]
        doppler_error(rows, row, extra, None, error_at(state), jacobians)
        numerical = numericalDerivative11(
            lambda x, r=row: doppler_error(rows, r, extra, None, error_at(x), None), state
        )
        np.testing.assert_allclose(jacobians[0], numerical, rtol=1e-5, atol=1e-9)
        d_offset = numericalDerivative11(
            lambda o, r=row: doppler_error(rows, r, extra, None, error_at(state, o), None), 4.0
        )
        d_bias = numericalDerivative11(
            lambda b, r=row: doppler_error(rows, r, extra, None, error_at(state, 4.0, b), None), -1.0
        )
        np.testing.assert_allclose(jacobians[1], d_offset, atol=1e-7)
        np.testing.assert_allclose(jacobians[2], d_bias, atol=1e-7)


def test_doppler_factor_linearises_to_whitened_jacobian():
    rng = np.random.default_rng(2)
    rows = random_rows(rng, n=3)
    state = np.array([100.0, 200.0, 3.0, 4.0])
    values = gtsam.Values()
    values.insert(rows.state_keys[0], state)
    sigma = 0.4
    for row in range(len(rows)):
        factor = doppler_factor(rows, row, (), doppler_noise_model(sigma, "none", 1.0))
        linear = gtsam.JacobianFactor(factor.linearize(values))
        jacobian, rhs = linear.jacobian()
        numerical = numericalDerivative11(lambda x, r=row: doppler_error(rows, r, (), None, _values(x), None), state)
        np.testing.assert_allclose(jacobian, numerical / sigma, rtol=1e-5, atol=1e-9)
        residual = doppler_error(rows, row, (), None, values, None)
        assert rhs[0] == pytest.approx(-residual[0] / sigma)
        assert factor.error(values) == pytest.approx(0.5 * (residual[0] / sigma) ** 2)


def _values(state):
    values = gtsam.Values()
    values.insert(state_key(0), state)
    return values


def test_shared_model_evaluation_never_serves_a_stale_row():
    rng = np.random.default_rng(3)
    rows = random_rows(rng, n=6, state_keys=(state_key(0), state_key(1)))
    first = {k: np.array([0.0, 0.0, 1.0, 1.0]) for k in rows.state_keys}
    moved = dict(first)
    moved[state_key(1)] = np.array([50.0, -20.0, 2.0, 0.0])
    for states in (first, moved, first):
        values = gtsam.Values()
        for key, state in states.items():
            values.insert(key, state)
        for row in range(len(rows)):
            state = states[rows.state_keys[rows.row_state[row]]]
            expected = planar_doppler_hz(
                state, rows.uav_position_m[row], rows.uav_velocity_mps[row], CARRIER_HZ, ALTITUDE_M
            )
            assert doppler_error(rows, row, (), None, values, None)[0] == pytest.approx(expected - rows.doppler_hz[row])


def _epoch_case(rng, n=6):
    """Rows of one epoch with the offset on every row, two bias stretches and a back-dated second bias."""
    rows = random_rows(rng, n=n)
    additive = [(offset_key(0),), (offset_key(0), bias_key(0)), (offset_key(0),), (offset_key(0), bias_key(1)),
                (offset_key(0), bias_key(0), bias_key(2)), (offset_key(0),)][:n]  # fmt: skip
    sigma = rng.uniform(0.3, 5.0, n)
    values = gtsam.Values()
    values.insert(state_key(0), np.array([420.0, -310.0, 6.5, -2.0]))
    for key, value in ((offset_key(0), 4.0), (bias_key(0), -7.5), (bias_key(1), 12.0), (bias_key(2), 0.5)):
        values.insert(key, value)
    # Far from the state so some rows fall beyond every loss's threshold.
    rows.doppler_hz[:] = rows.evaluate(values, 0)[0] + rng.normal(0, 1, n) * sigma * rng.choice([0.3, 3.0, 30.0], n)
    return rows, additive, sigma, values


def _stacked_linear_system(factors, values, keys):
    """(A, b) of the linearised factors over ``keys`` (state then scalars), rows in factor order."""
    blocks, rhs = [], []
    for factor in factors:
        linear = gtsam.JacobianFactor(factor.linearize(values))
        a, b = linear.jacobian()
        columns = np.zeros((len(b), 4 + len(keys) - 1))
        start = 0
        for key in linear.keys():  # noqa: SIM118 (a JacobianFactor is not iterable)
            width = 4 if key == keys[0] else 1
            offset = 0 if key == keys[0] else 3 + keys.index(key)
            columns[:, offset : offset + width] = a[:, start : start + width]
            start += width
        blocks.append(columns)
        rhs.append(b)
    return np.vstack(blocks), np.concatenate(rhs)


@pytest.mark.parametrize("loss", ["none", *M_ESTIMATORS])
def test_epoch_factor_linearises_to_the_per_row_factors(loss):
    rng = np.random.default_rng(40)
    rows, additive, sigma, values = _epoch_case(rng)
    threshold = 1.0 if loss in ("dcs", "geman_mcclure") else 1.345
    per_row = [doppler_factor(rows, r, additive[r], doppler_noise_model(float(sigma[r]), loss, threshold))
               for r in range(len(rows))]  # fmt: skip
    epoch = epoch_doppler_factor(rows, sigma, additive, loss, threshold)
    keys = [state_key(0), offset_key(0), bias_key(0), bias_key(1), bias_key(2)]
    assert list(epoch.keys()) == keys
    a_rows, b_rows = _stacked_linear_system(per_row, values, keys)
    a_epoch, b_epoch = _stacked_linear_system([epoch], values, keys)
    # The same products in the same order as GTSAM's whitening and reweighting: equal to the last bit.
    np.testing.assert_array_equal(a_epoch, a_rows)
    np.testing.assert_array_equal(b_epoch, b_rows)
    # The rows beyond the threshold are down-weighted: the test exercises the robust weights.
    if loss != "none":
        plain = [doppler_error(rows, r, additive[r], None, values, None)[0] / sigma[r] for r in range(len(rows))]
        assert np.abs(b_rows).max() < 0.99 * np.abs(plain).max()


def test_epoch_factor_without_offset_or_bias_is_the_per_row_factors():
    rng = np.random.default_rng(42)
    rows, _, sigma, values = _epoch_case(rng, n=5)
    per_row = [doppler_factor(rows, r, (), doppler_noise_model(float(sigma[r]), "huber", 1.345)) for r in range(5)]
    epoch = epoch_doppler_factor(rows, sigma, [()] * 5, "huber", 1.345)
    assert list(epoch.keys()) == [state_key(0)]
    a_rows, b_rows = _stacked_linear_system(per_row, values, [state_key(0)])
    a_epoch, b_epoch = _stacked_linear_system([epoch], values, [state_key(0)])
    np.testing.assert_array_equal(a_epoch, a_rows)
    np.testing.assert_array_equal(b_epoch, b_rows)


def test_epoch_factor_jacobians_match_central_differences():
    rng = np.random.default_rng(41)
    rows, additive, sigma, values = _epoch_case(rng)
    # Gaussian loss: the weights are constant, so the whitened error is differentiable everywhere.
    epoch = epoch_doppler_factor(rows, sigma, additive, "none", 1.0)
    keys = list(epoch.keys())
    jacobians = [np.zeros((len(rows), 4))] + [np.zeros((len(rows), 1))] * (len(keys) - 1)
    function = functools.partial(epoch_doppler_error, EpochRowsPlan(rows, sigma, additive, "none", 1.0))
    function(None, values, jacobians)

    def error_with(key, value):
        moved = gtsam.Values(values)
        moved.erase(key)
        moved.insert(key, value)
        return function(None, moved, None)

    state = values.atVector(keys[0])
    step = np.array([1e-3, 1e-3, 1e-5, 1e-5])
    numerical = np.column_stack([
        (error_with(keys[0], state + step * e) - error_with(keys[0], state - step * e)) / (2 * step[i])
        for i, e in enumerate(np.eye(4))
    ])  # fmt: skip
    np.testing.assert_allclose(jacobians[0], numerical, rtol=1e-6, atol=1e-9)
    for i, key in enumerate(keys[1:], start=1):
        value = values.atDouble(key)
        numerical = (error_with(key, value + 1e-4) - error_with(key, value - 1e-4)) / 2e-4
        np.testing.assert_allclose(jacobians[i][:, 0], numerical, rtol=1e-7, atol=1e-9)
        assert np.count_nonzero(jacobians[i]) == sum(key in a for a in additive)


def test_constant_velocity_factor_matches_independent_formula():
    rng = np.random.default_rng(4)
    dt, accel = 1.7, 0.6
    previous, current = rng.normal(0, 10, 4), rng.normal(0, 10, 4)
    values = gtsam.Values()
    values.insert(state_key(0), previous)
    values.insert(state_key(1), current)
    factor = motion_factor(state_key(0), state_key(1), dt, accel)
    # Independent CV model: x_k = F x_{k-1} + w, w ~ N(0, Q) with white acceleration of density q.
    transition = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], float)
    q = accel**2
    process = q * np.array(
        [
            [dt**3 / 3, 0, dt**2 / 2, 0],
            [0, dt**3 / 3, 0, dt**2 / 2],
            [dt**2 / 2, 0, dt, 0],
            [0, dt**2 / 2, 0, dt],
        ]
    )
    residual = current - transition @ previous
    assert factor.error(values) == pytest.approx(0.5 * residual @ np.linalg.solve(process, residual), rel=1e-9)
    # Its linearisation is exact: the same information matrix at any point.
    information = np.linalg.inv(process)
    expected = np.block([[transition.T @ information @ transition, -transition.T @ information],
                         [-information @ transition, information]])  # fmt: skip
    hessian, _ = gtsam.HessianFactor(factor.linearize(values)).information(), None
    np.testing.assert_allclose(hessian[:8, :8], expected, rtol=1e-8, atol=1e-8)


def test_velocity_jump_covariance_matches_a_monte_carlo_of_jumps():
    # Independent: a velocity jump dv at a uniform time tau in the step moves the position by dv (dt - tau).
    rng = np.random.default_rng(11)
    dt, sigma, n = 2.0, 0.7, 400_000
    jump = rng.normal(0.0, sigma, (n, 2))
    position = jump * (dt - rng.uniform(0.0, dt, (n, 1)))
    sample = np.cov(np.hstack([position, jump]).T)
    np.testing.assert_allclose(velocity_jump_covariance(dt, sigma), sample, atol=0.01)


def test_manoeuvre_components_are_cv_and_cv_plus_a_jump():
    dt, accel, rate, jump = 1.0, 0.1, 0.005, 0.7
    steady, manoeuvre = manoeuvre_components(dt, accel, rate, jump)
    # The steady component is the plain CV factor's whitening.
    plain = motion_factor(state_key(0), state_key(1), dt, accel)
    values = gtsam.Values()
    values.insert(state_key(0), np.zeros(4))
    values.insert(state_key(1), np.zeros(4))
    np.testing.assert_allclose(plain.linearize(values).jacobian()[0][:, 4:], steady.current_block, atol=1e-12)
    # The manoeuvre whitening inverts Q + J, and the costs carry log det and the prior probability.
    covariance = np.linalg.inv(manoeuvre.current_block.T @ manoeuvre.current_block)
    _, process = constant_velocity_model(dt, accel)
    np.testing.assert_allclose(covariance, process + velocity_jump_covariance(dt, jump), rtol=1e-9, atol=1e-12)
    probability = -np.expm1(-rate * dt)
    expected = 0.5 * np.log(np.linalg.det(covariance) / np.linalg.det(process)) - np.log(
        probability / (1 - probability)
    )
    assert manoeuvre.cost - steady.cost == pytest.approx(expected, rel=1e-9)
    # Manoeuvre step factor of the online graph = the manoeuvre component.
    swapped = motion_factor(state_key(0), state_key(1), dt, accel, jump_sigma_mps=jump)
    np.testing.assert_allclose(swapped.linearize(values).jacobian()[0][:, 4:], manoeuvre.current_block, atol=1e-12)


def test_max_mixture_motion_picks_the_likelier_component_with_exact_jacobians():
    dt, accel, rate, jump = 1.0, 0.1, 0.005, 0.7
    factor = manoeuvre_motion_factor(state_key(0), state_key(1), dt, accel, rate, jump)
    steady, manoeuvre = manoeuvre_components(dt, accel, rate, jump)
    previous = np.array([100.0, 50.0, 1.5, 0.0])
    for velocity_change, chosen in ((0.05, steady), (1.5, manoeuvre)):
        current = previous + np.array([dt * previous[2], 0.0, velocity_change, 0.0])
        values = gtsam.Values()
        values.insert(state_key(0), previous)
        values.insert(state_key(1), current)
        residual = chosen.previous_block @ previous + chosen.current_block @ current
        # Error = the chosen component's negative log-likelihood above the cheapest constant.
        assert factor.error(values) == pytest.approx(0.5 * residual @ residual + chosen.cost - steady.cost, rel=1e-9)
        H = [None, None]
        mixture_motion_error((steady, manoeuvre), factor, values, H)
        for i, (key, state) in enumerate(((state_key(0), previous), (state_key(1), current))):

            def error_at(x, key=key, values=values):
                moved = gtsam.Values(values)
                moved.update(key, x)
                return mixture_motion_error((steady, manoeuvre), factor, moved, None)

            numeric = numericalDerivative11(error_at, state, delta=1e-6)
            np.testing.assert_allclose(H[i], numeric, atol=1e-5)
    # A step with no change at all costs nothing above the steady constant.
    values = gtsam.Values()
    values.insert(state_key(0), previous)
    values.insert(state_key(1), previous + np.array([dt * 1.5, 0, 0, 0]))
    assert factor.error(values) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("loss", ["none", *M_ESTIMATORS])
def test_noise_models_by_name(loss):
    model = doppler_noise_model(0.5, loss, 2.0)
    assert model.sigmas()[0] == pytest.approx(0.5) if loss == "none" else isinstance(model, gtsam.noiseModel.Robust)
    if loss != "none":
        assert isinstance(model.noise(), gtsam.noiseModel.Isotropic)
        assert model.noise().sigma() == pytest.approx(0.5)


# --- bookkeeping ------------------------------------------------------------------------


def _epoch(time_s, states, uavs=("U1", "U2")):
    n = len(uavs)
    rows = MeasurementSet(
        np.full(n, time_s), np.array(uavs), np.tile([0.0, 0.0, 300.0], (n, 1)), np.tile([25.0, 0.0, 0.0], (n, 1)),
        np.zeros(n), np.full(n, np.nan), np.full(n, np.nan),
    )  # fmt: skip
    sigma = np.where(np.array(states) == Propagation.NLOS, 5.0, 0.4)
    return EpochInput(time_s, rows, np.array(states), sigma, {})


def _context(**graph):
    return TrackingContext(CARRIER_HZ, ALTITUDE_M, 1.0, EstimationSpec(graph=GraphSpec(**graph)))


def test_nlos_stretches_get_one_bias_each_kept_alive_while_open():
    book = FactorBook(_context(nlos_bias_walk_hz_per_sqrt_s=0.0, nlos_lookback_s=0.0))
    n, los = Propagation.NLOS, Propagation.LOS
    pattern = [(n, los), (n, los), (n, n), (los, n), (n, n)]
    records = [book.add(_epoch(t + 0.5, states)) for t, states in enumerate(pattern)]
    bias_of = [[k for extra in book.assignment(r).additive_keys for k in extra] for r in records]
    # U1: one stretch over epochs 0-2, a new one at 4; U2: one stretch over 2-4.
    assert bias_of[0] == bias_of[1] == [bias_key(0)]
    assert bias_of[2] == [bias_key(0), bias_key(1)]
    assert bias_of[3] == [bias_key(1)]
    assert bias_of[4] == [bias_key(2), bias_key(1)]
    assert bias_key(1) in records[3].stamp_keys and bias_key(1) in records[4].stamp_keys
    assert bias_key(0) not in records[3].stamp_keys  # closed: free to be marginalised
    # Bias rows keep the sensed NLOS std unless a white std is configured.
    sigma = book.assignment(records[0]).sigma_hz
    assert sigma[0] == pytest.approx(5.0) and sigma[1] == pytest.approx(0.4)
    white = FactorBook(_context(nlos_white_sigma_hz=3.0, nlos_lookback_s=0.0)).add(_epoch(0.5, pattern[2]))
    np.testing.assert_allclose(white.arrival.sigma_hz, [3.0, 3.0])


def test_a_new_stretch_looks_back_at_late_sensed_rows():
    book = FactorBook(_context(nlos_bias_walk_hz_per_sqrt_s=0.0, nlos_lookback_s=2.0))
    n, los = Propagation.NLOS, Propagation.LOS
    records = [book.add(_epoch(t + 0.5, states)) for t, states in enumerate([(los, los)] * 4 + [(n, los)])]
    # U1's stretch opens at epoch 4 (bias b0); its rows of epochs 2 and 3 (2 s back), not 0-1 nor U2's, get a
    # bias of their own (b1), linked to the stretch's by the bias's std: they may have been LOS after all.
    current = [book.assignment(r) for r in records]
    assert [a.additive_keys[0] for a in current] == [(), (), (bias_key(1),), (bias_key(1),), (bias_key(0),)]
    assert all(a.additive_keys[1] == () for a in current)
    assert current[2].sigma_hz[0] == pytest.approx(5.0) and current[1].sigma_hz[0] == pytest.approx(0.4)
    assert current[2].biased.tolist() == [True, False]
    prior, link = records[4].bias_factors
    assert list(prior.keys()) == [bias_key(0)] and list(link.keys()) == [bias_key(0), bias_key(1)]
    bias_std = book.error_model.nlos_bias_sigma_hz
    assert link.noiseModel().sigmas() == pytest.approx([bias_std])
    assert records[4].new_keys[bias_key(1)] == "bias" and bias_key(1) in records[4].stamp_keys
    # Events, not edits: the earlier records stay as they arrived.
    assert book.events == [BackdatedBias(3, (0,), bias_key(1), 5.0), BackdatedBias(2, (0,), bias_key(1), 5.0)]
    assert records[2].arrival.additive_keys == ((), ()) and records[2].arrival.sigma_hz[0] == pytest.approx(0.4)
    assert [r.index for r in book.pop_revised()] == [3, 2]
    assert book.pop_revised() == []


def test_rows_rejudged_nlos_get_a_bias_and_are_revised():
    """Sensing's re-judgements (EpochInput.rejudged) re-weight the earlier rows they name, as events."""
    book = FactorBook(_context(nlos_bias_walk_hz_per_sqrt_s=0.0, nlos_lookback_s=0.0))
    n, los = Propagation.NLOS, Propagation.LOS
    records = [book.add(_epoch(t + 0.5, (los, los))) for t in range(4)]
    # U1's rows of epochs 1 and 2 re-judged NLOS, U2's of epoch 2 re-judged LOS (left as it is).
    rejudged = (Rejudgement(1.5, "U1", los, n), Rejudgement(2.5, "U1", los, n), Rejudgement(2.5, "U2", n, los))
    base = _epoch(4.5, (los, los))
    current = book.add(EpochInput(base.time_s, base.measurements, base.sensed_state, base.sigma_hz, {}, rejudged))
    # U1 has no open stretch: a new bias with a stretch's prior, created and kept alive at this epoch.
    assert current.new_keys[bias_key(0)] == "bias" and bias_key(0) in current.stamp_keys
    assert len(current.bias_factors) == 1
    assigned = [book.assignment(r) for r in records]
    assert [a.additive_keys[0] for a in assigned] == [(), (bias_key(0),), (bias_key(0),), ()]
    assert all(a.additive_keys[1] == () for a in assigned)
    assert assigned[1].sigma_hz[0] == pytest.approx(5.0) and assigned[0].sigma_hz[0] == pytest.approx(0.4)
    assert [r.index for r in book.pop_revised()] == [1, 2]
    # With an open stretch, the re-judged rows join it; no new variable.
    base = _epoch(5.5, (n, los))
    opened = book.add(base)
    joined = book.add(EpochInput(6.5, _epoch(6.5, (n, los)).measurements, base.sensed_state, base.sigma_hz, {},
                                 (Rejudgement(3.5, "U1", los, n),)))  # fmt: skip
    assert book.assignment(records[3]).additive_keys[0] == (bias_key(1),)
    assert bias_key(1) in opened.new_keys and not [k for k, kind in joined.new_keys.items() if kind == "bias"]


def test_random_walk_bias_opens_linked_blocks():
    book = FactorBook(_context(nlos_bias_walk_hz_per_sqrt_s=1.0, nlos_bias_block_s=3.0))
    records = [book.add(_epoch(t + 0.5, [Propagation.NLOS], uavs=("U1",))) for t in range(7)]
    keys = [book.assignment(r).additive_keys[0][-1] for r in records]
    assert keys == [bias_key(0)] * 3 + [bias_key(1)] * 3 + [bias_key(2)]
    assert records[3].bias_previous == {bias_key(1): bias_key(0)}
    assert isinstance(records[3].bias_factors[0], gtsam.BetweenFactorDouble)


def test_a_new_stretch_s_bias_is_tied_by_its_own_std_until_it_settles():
    """Within nlos_bias_onset_s of a stretch's opening its block links carry the bias's std, then the walk."""
    book = FactorBook(_context(nlos_bias_walk_hz_per_sqrt_s=1.0, nlos_bias_block_s=3.0, nlos_bias_onset_s=10.0))
    records = [book.add(_epoch(t + 0.5, [Propagation.NLOS], uavs=("U1",))) for t in range(16)]
    links = {r.time_s: r.bias_factors[0] for r in records[1:] if r.bias_factors}
    assert sorted(links) == [3.5, 6.5, 9.5, 12.5, 15.5]
    sigma = {t: float(f.noiseModel().sigmas()[0]) for t, f in links.items()}
    bias_std = book.error_model.nlos_bias_sigma_hz  # the prior's 10 Hz until residuals come in
    assert bias_std == pytest.approx(10.0)
    assert [sigma[t] for t in (3.5, 6.5, 9.5)] == pytest.approx([bias_std] * 3)
    assert [sigma[t] for t in (12.5, 15.5)] == pytest.approx([np.sqrt(3.0)] * 2)  # 1 Hz/sqrt(s) over 3 s
    # The smoother's factors under the model as learned now keep the onset links as they are.
    _, factors = book.current_model(records[3])
    assert float(factors[-1].noiseModel().sigmas()[0]) == pytest.approx(bias_std)
    # With no onset the walk links every block from the start (the build before).
    book = FactorBook(_context(nlos_bias_walk_hz_per_sqrt_s=1.0, nlos_bias_block_s=3.0, nlos_bias_onset_s=0.0))
    records = [book.add(_epoch(t + 0.5, [Propagation.NLOS], uavs=("U1",))) for t in range(4)]
    assert float(records[3].bias_factors[0].noiseModel().sigmas()[0]) == pytest.approx(np.sqrt(3.0))


def test_offset_variables():
    walk = FactorBook(_context())
    spec = EstimationSpec(carrier_offset_sigma_hz=50.0, carrier_offset_walk_hz_per_sqrt_s=0.1)
    walk = FactorBook(TrackingContext(CARRIER_HZ, ALTITUDE_M, 1.0, spec))
    records = [walk.add(_epoch(t + 0.5, [0, 0])) for t in range(3)]
    assert [r.offset_key for r in records] == [offset_key(0), offset_key(1), offset_key(2)]
    assert records[0].offset_link is None and records[1].offset_link is not None
    # With a drift rate (the default): a rate variable per epoch, stamped, in the offset's step factor.
    assert [r.drift_key for r in records] == [drift_key(0), drift_key(1), drift_key(2)]
    assert all(r.drift_key in r.stamp_keys for r in records)
    assert set(records[1].offset_link.keys()) == {offset_key(0), drift_key(0), offset_key(1), drift_key(1)}
    spec = EstimationSpec(
        carrier_offset_sigma_hz=50.0, carrier_offset_walk_hz_per_sqrt_s=0.0,
        graph=GraphSpec(carrier_drift_sigma_hz_per_s=0.0),
    )  # fmt: skip
    constant = FactorBook(TrackingContext(CARRIER_HZ, ALTITUDE_M, 1.0, spec))
    records = [constant.add(_epoch(t + 0.5, [0, 0])) for t in range(3)]
    assert {r.offset_key for r in records} == {offset_key(0)}
    assert all(offset_key(0) in r.stamp_keys for r in records)
    assert all(r.drift_key is None for r in records)


def test_carrier_drift_link_is_the_two_state_oscillator_step():
    dt, walk, drift_walk = 2.0, 0.05, 0.01
    factor = carrier_drift_link(offset_key(0), drift_key(0), offset_key(1), drift_key(1), dt, walk, drift_walk)
    values = gtsam.Values()
    o0, d0, o1, d1 = 20.0, 0.05, 20.3, 0.07
    for key, value in zip((offset_key(0), drift_key(0), offset_key(1), drift_key(1)), (o0, d0, o1, d1), strict=True):
        values.insert(key, value)
    # Independent formula: o1 = o0 + dt d0 + w_o, d1 = d0 + w_d, variances q_o^2 dt + q_d^2 dt^3 / 3 and q_d^2 dt.
    offset_variance = walk**2 * dt + drift_walk**2 * dt**3 / 3
    expected = 0.5 * ((o1 - o0 - dt * d0) ** 2 / offset_variance + (d1 - d0) ** 2 / (drift_walk**2 * dt))
    assert factor.error(values) == pytest.approx(expected, rel=1e-12)


def test_turn_component_scales_with_the_speed():
    dt, accel, rate, jump = 1.0, 0.5, 0.005, 0.7
    assert turn_sigma_mps(jump, 1.0, 10.0) == pytest.approx(np.hypot(0.7, 10.0), abs=0.005)
    assert turn_sigma_mps(jump, 1.0, float("nan")) == pytest.approx(0.7)
    turn = turn_sigma_mps(jump, 1.0, 10.0)
    steady, manoeuvre, turning = manoeuvre_components(dt, accel, rate, jump, 0.005, turn)
    assert len(manoeuvre_components(dt, accel, rate, jump)) == 2
    covariance = np.linalg.inv(turning.current_block.T @ turning.current_block)
    _, process = constant_velocity_model(dt, accel)
    np.testing.assert_allclose(covariance, process + velocity_jump_covariance(dt, turn), rtol=1e-9, atol=1e-12)
    # A 90-degree corner at 10 m/s: the turn explains the step best; a 1.5 m/s start: the jump; a steady step: CV.
    previous = np.array([0.0, 0.0, 10.0, 0.0])
    for change, chosen in (([-10.0, 10.0], 2), ([1.5, 0.0], 1), ([0.05, 0.0], 0)):
        current = np.array([dt * 10.0, 0.0, 10.0 + change[0], change[1]])
        costs, _ = component_costs((steady, manoeuvre, turning), previous, current)
        assert int(np.argmin(costs)) == chosen


@pytest.mark.parametrize("loss", ["none", *M_ESTIMATORS])
def test_vectorised_robust_losses_are_gtsams(loss):
    threshold = {"huber": 1.345, "cauchy": 2.385, "tukey": 4.685}.get(loss, 1.0)
    distance = np.concatenate([np.linspace(0.0, 12.0, 241), [threshold, np.sqrt(threshold), 60.0]])
    rho, weight = robust_loss_and_weight(distance, loss, threshold)
    if loss == "none":
        np.testing.assert_allclose(rho, 0.5 * distance**2)
        np.testing.assert_array_equal(weight, 1.0)
        return
    estimator = M_ESTIMATORS[loss].Create(threshold)
    np.testing.assert_allclose(rho, [estimator.loss(d) for d in distance], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(weight, [estimator.weight(d) for d in distance], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("loss", ["none", "huber", "geman_mcclure", "tukey"])
def test_batch_problem_is_the_graph_of_doppler_factors(loss):
    """Same error and same linear system as one CustomFactor per row, over several states, offset and biases."""
    rng = np.random.default_rng(7)
    keys = (state_key(0), state_key(1), state_key(2))
    rows = random_rows(rng, n=9, state_keys=keys)
    extra = [(), (offset_key(0),), (offset_key(0), bias_key(0)), (bias_key(1),), (), (bias_key(0),)] + [()] * 3
    sigma = rng.uniform(0.3, 5.0, len(rows))
    values = gtsam.Values()
    for key in keys:
        values.insert(key, np.array([*rng.uniform(-500, 500, 2), *rng.uniform(-8, 8, 2)]))
    for key, value in ((offset_key(0), 3.0), (bias_key(0), -7.0), (bias_key(1), 12.0)):
        values.insert(key, value)
    # Predictions near the measurements, so that the losses are exercised on both sides of their thresholds.
    rows.doppler_hz[:] = rng.normal(0.0, 3.0 * sigma) + planar_doppler_hz(
        np.array([values.atVector(k) for k in keys])[rows.row_state], rows.uav_position_m, rows.uav_velocity_mps,
        CARRIER_HZ, ALTITUDE_M,
    )  # fmt: skip
    base = gtsam.NonlinearFactorGraph()
    base.add(gtsam.PriorFactorVector(keys[0], np.zeros(4), gtsam.noiseModel.Isotropic.Sigma(4, 100.0)))
    threshold = 4.685 if loss == "tukey" else 1.0
    graph = gtsam.NonlinearFactorGraph(base)
    for row in range(len(rows)):
        graph.add(doppler_factor(rows, row, extra[row], doppler_noise_model(float(sigma[row]), loss, threshold)))
    problem = BatchProblem(base, rows, sigma, extra, loss, threshold)
    assert problem.error(values) == pytest.approx(graph.error(values), rel=1e-12)
    ours, theirs = problem.linearize(values), graph.linearize(values)
    for _ in range(3):
        delta = gtsam.VectorValues()
        for key in keys:
            delta.insert(key, rng.normal(0.0, 10.0, 4))
        for key in (offset_key(0), bias_key(0), bias_key(1)):
            delta.insert(key, rng.normal(0.0, 2.0, 1))
        assert ours.error(delta) == pytest.approx(theirs.error(delta), rel=1e-10)


def test_one_state_evaluation_is_the_doppler_model_to_the_bit():
    """An epoch's rows (one state) evaluated by DopplerRows.evaluate_state: planar_doppler_and_jacobian's numbers."""
    from sdftrack.doppler import planar_doppler_and_jacobian

    rng = np.random.default_rng(21)
    for n in (1, 2, 5, 17):
        rows = random_rows(rng, n=n)
        rows.uav_position_m[:, 2] = rng.uniform(50.0, 400.0, n)
        rows.uav_velocity_mps[:, 2] = rng.normal(0.0, 2.0, n)
        for _ in range(3):
            state = np.array([*rng.uniform(-5000, 5000, 2), *rng.uniform(-30, 30, 2)])
            values = gtsam.Values()
            values.insert(rows.state_keys[0], state)
            expected = planar_doppler_and_jacobian(
                np.tile(state, (n, 1)), rows.uav_position_m, rows.uav_velocity_mps, CARRIER_HZ, ALTITUDE_M
            )
            for predicted, jacobian in (rows.evaluate_state(state), rows.evaluate(values, 0)):
                assert np.array_equal(predicted, expected[0]) and np.array_equal(jacobian, expected[1])


def test_batch_problem_groups_the_rows_by_their_variables_in_first_row_order():
    """BatchProblem's groups, row order and value slots: those of a dict of rows by (state, *additive keys)."""
    rng = np.random.default_rng(23)
    keys = tuple(state_key(i) for i in range(6))
    rows = random_rows(rng, n=60, state_keys=keys)
    choices = [(), (offset_key(0),), (offset_key(0), bias_key(3)), (bias_key(1),), (bias_key(3),), (offset_key(1),)]
    extra = [choices[i] for i in rng.integers(0, len(choices), len(rows))]
    problem = BatchProblem(gtsam.NonlinearFactorGraph(), rows, np.ones(len(rows)), extra, "huber", 1.345)
    groups: dict[tuple[int, ...], list[int]] = {}
    for row, additive in enumerate(extra):
        groups.setdefault((rows.state_keys[rows.row_state[row]], *additive), []).append(row)
    assert [group for group, _ in problem.groups] == list(groups)
    assert np.array_equal(problem.order, [row for members in groups.values() for row in members])
    assert [problem.order[s].tolist() for _, s in problem.groups] == list(groups.values())
    extra_keys = sorted({k for additive in extra for k in additive})
    assert problem.extra_keys == extra_keys
    for row, additive in enumerate(extra):
        expected = [extra_keys.index(k) for k in additive] + [len(extra_keys)] * (2 - len(additive))
        assert problem.slots[row].tolist() == expected


def test_mixture_motion_arrays_are_the_graph_of_max_mixture_factors():
    """Same error and linear system as one max-mixture CustomFactor per step, with both components chosen."""
    rng = np.random.default_rng(9)
    keys = [state_key(i) for i in range(6)]
    dts = [1.0, 1.0, 2.0, 1.0, 0.5]
    values = gtsam.Values()
    state = np.array([0.0, 0.0, 1.5, 0.0])
    for i, key in enumerate(keys):
        values.insert(key, state.copy())
        # Steady steps with a little noise, and one abrupt start and one stop.
        jump = {1: [0.0, 1.5], 3: [-1.5, -1.5]}.get(i, [0.0, 0.0])
        state = state + np.array([dts[min(i, 4)] * state[2], dts[min(i, 4)] * state[3], *jump])
        state += rng.normal(0.0, 0.02, 4)
    components = [manoeuvre_components(dt, 0.1, 0.005, 0.7) for dt in dts]
    mixture = MixtureMotion(keys[:-1], keys[1:], components)
    graph = gtsam.NonlinearFactorGraph()
    for previous, current, dt in zip(keys[:-1], keys[1:], dts, strict=True):
        graph.add(manoeuvre_motion_factor(previous, current, dt, 0.1, 0.005, 0.7))
    choice, _, _ = mixture.chosen(values)
    assert set(choice.tolist()) == {0, 1}
    assert mixture.error(values) == pytest.approx(graph.error(values), rel=1e-12)
    ours = gtsam.GaussianFactorGraph()
    mixture.add_linear(ours, values)
    theirs = graph.linearize(values)
    zero = gtsam.VectorValues()
    for key in keys:
        zero.insert(key, np.zeros(4))
    # The same quadratic up to the factors' constant rows (cost above the cheapest component, zero Jacobian).
    for _ in range(3):
        delta = gtsam.VectorValues()
        for key in keys:
            delta.insert(key, rng.normal(0.0, 1.0, 4))
        change = ours.error(delta) - ours.error(zero)
        assert change == pytest.approx(theirs.error(delta) - theirs.error(zero), rel=1e-10)


def test_levenberg_marquardt_agrees_with_gtsam():
    rng = np.random.default_rng(5)
    rows = random_rows(rng, n=12)
    truth = np.array([250.0, -400.0, 5.0, 3.0])
    rows.doppler_hz[:] = planar_doppler_hz(truth, rows.uav_position_m, rows.uav_velocity_mps, CARRIER_HZ, ALTITUDE_M)
    rows.doppler_hz[:] += rng.normal(0, 0.3, len(rows))
    graph = gtsam.NonlinearFactorGraph()
    for row in range(len(rows)):
        graph.add(doppler_factor(rows, row, (), doppler_noise_model(0.3, "huber", 1.345)))
    start = _values(truth + np.array([60.0, -40.0, 1.0, -1.0]))
    ours, iterations = levenberg_marquardt(
        graph, start, max_iterations=50, relative_tolerance=1e-10, initial_damping=1e-5
    )
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-10)
    theirs = gtsam.LevenbergMarquardtOptimizer(graph, start, params).optimize()
    assert iterations > 0
    np.testing.assert_allclose(ours.atVector(state_key(0)), theirs.atVector(state_key(0)), atol=1e-3)


def _steady(index: int) -> np.ndarray:
    """States on a straight 1 m/s track: every step is plain CV."""
    return np.array([float(index), 0.0, 1.0, 0.0])


def _search_through(search, nis_and_seen, first_index=1):
    """Feed ``(largest scaled NIS, seen)`` epochs at 1 s; the decisions."""
    decisions = []
    for index, (nis, seen) in enumerate(nis_and_seen, start=first_index):
        decision = search.decide(index, float(index), nis, seen, -np.inf, _steady)
        search.add_step(index, float(index), 1.0, decision.current)
        decisions.append(decision)
    return decisions


def test_manoeuvre_search_tries_at_an_alarm_and_drops_after_probation():
    search = ManoeuvreSearch(GraphSpec(), accel_sigma=0.1, interval_s=1.0)
    quiet = [(1.0, True)] * 4
    decisions = _search_through(search, [*quiet, (8.0, True)])
    # The alarm (8 > 6, below the outlier level 25) tries the step into it at once ...
    assert decisions[4].current and not decisions[4].swaps
    assert search.tried_times_s == [5.0] and search.steps[5].manoeuvre and search.alarm_epoch == 5
    # ... and after its 3 s probation, with the states plain CV, the manoeuvre is dropped.
    decisions = _search_through(search, quiet, first_index=6)
    assert [d.swaps for d in decisions] == [[], [], [(5, False)], []]
    assert not search.steps[5].manoeuvre and search.alarm_epoch is None


def test_manoeuvre_search_needs_a_repeat_above_the_outlier_level():
    search = ManoeuvreSearch(GraphSpec(), accel_sigma=0.1, interval_s=1.0)
    decisions = _search_through(search, [(1.0, True)] * 3 + [(30.0, True), (30.0, True)])
    assert not decisions[3].current and not decisions[3].swaps  # one epoch could be one gross outlier
    # The repeat tries the first alarm's step, with the stop-and-go jump (component 1).
    assert decisions[4].swaps == [(4, 1)] and not decisions[4].current
    assert search.alarm_epoch == 4


def _search_with_rows(search, epochs):
    """Feed epochs of per-UAV NIS ``{uav: nis}`` through :meth:`ManoeuvreSearch.scaled_nis` and ``decide``."""
    decisions = []
    for index, rows in enumerate(epochs, start=1):
        uav = np.array(list(rows))
        nis = np.array(list(rows.values()), float)
        largest = search.scaled_nis(uav, nis, np.minimum(nis, 9.0))
        decision = search.decide(index, float(index), largest, True, -np.inf, _steady)
        search.add_step(index, float(index), 1.0, decision.current)
        decisions.append(decision)
    return decisions


def test_manoeuvre_search_tries_at_once_when_several_rows_are_far_off():
    quiet = [{"U1": 1.0, "U2": 1.0, "U3": 1.0}] * 3
    # Two UAVs far off at one epoch are no one gross outlier: every UAV sees a manoeuvre, tried at once. (Without
    # this the first epoch waited for a repeat, which the update at that epoch had taken away: t08 run 1's stop.)
    search = ManoeuvreSearch(GraphSpec(), accel_sigma=0.1, interval_s=1.0)
    decisions = _search_with_rows(search, [*quiet, {"U1": 40.0, "U2": 1.0, "U3": 30.0}])
    assert decisions[3].current == 1 and search.tried_times_s == [4.0]
    # One UAV far off may be a gross outlier: it waits for the next epoch, as before.
    search = ManoeuvreSearch(GraphSpec(), accel_sigma=0.1, interval_s=1.0)
    decisions = _search_with_rows(search, [*quiet, {"U1": 40.0, "U2": 1.0, "U3": 1.0}, quiet[0]])
    assert not decisions[3].current and not decisions[4].swaps and search.tried_times_s == []


def _corner(index: int) -> np.ndarray:
    """States at 10 m/s along x, turning to y in the step into epoch 5 (a 90-degree corner)."""
    if index < 5:
        return np.array([10.0 * index, 0.0, 10.0, 0.0])
    return np.array([40.0, 10.0 * (index - 4), 0.0, 10.0])


def test_manoeuvre_search_takes_the_turn_at_a_corner():
    search = ManoeuvreSearch(GraphSpec(), accel_sigma=0.5, interval_s=1.0)
    decisions = []
    for index, nis in enumerate([1.0] * 4 + [8.0] + [1.0] * 4, start=1):
        decision = search.decide(index, float(index), nis, True, -np.inf, _corner)
        search.add_step(index, float(index), 1.0, decision.current)
        decisions.append(decision)
    # Tried with the jump at the alarm; after the probation, at these states, the turn explains the step best.
    assert decisions[4].current == 1
    assert [d.swaps for d in decisions[5:]] == [[], [], [(5, 2)], []]
    assert search.steps[5].component == 2 and search.steps[5].manoeuvre
    # Without a turn rate the jump is kept (it still beats the steady component there).
    search = ManoeuvreSearch(GraphSpec(manoeuvre_turn_rate_per_s=0.0), accel_sigma=0.5, interval_s=1.0)
    for index, nis in enumerate([1.0] * 4 + [8.0] + [1.0] * 4, start=1):
        decision = search.decide(index, float(index), nis, True, -np.inf, _corner)
        search.add_step(index, float(index), 1.0, decision.current)
    assert search.steps[5].component == 1


def test_manoeuvre_search_tries_a_blind_stretch_as_a_group():
    search = ManoeuvreSearch(GraphSpec(), accel_sigma=0.1, interval_s=1.0)
    decisions = _search_through(search, [(1.0, True)] * 2 + [(0.0, False)] * 3 + [(1.0, True)])
    # Quiet last at epoch 2; epochs 3-5 without a bias-free row; at 6 the steps 2-6 are tried together.
    assert decisions[-1].current == 1 and decisions[-1].swaps == [(2, 1), (3, 1), (4, 1), (5, 1)]
    assert search.pending_group == (2, 3, 4, 5, 6)


# --- solvers on a small LOS scenario ------------------------------------------------------


@pytest.mark.accuracy
def test_online_graph_converges_near_the_bound(los_run):
    simulation, context, _, online, smoother = los_run
    bound = pcrlb_position_m(simulation.truth, simulation.measurements, measurement_sigma_for_bound(simulation),
                             context)  # fmt: skip
    errors = errors_on_grid(online, simulation.truth)
    settled = simulation.truth.time_s >= 20.0
    rmse = np.sqrt(np.nanmean(errors[settled] ** 2))
    bound_rms = np.sqrt(np.mean(bound[settled] ** 2))
    assert np.isfinite(errors[settled]).all()
    assert rmse < 1.2 * bound_rms
    assert errors[-10:].max() < 5.0
    smoothed = errors_on_grid(smoother, simulation.truth)
    assert np.sqrt(np.nanmean(smoothed[settled] ** 2)) <= rmse


@pytest.mark.accuracy
def test_reported_covariances_are_calibrated(los_run):
    simulation, _, _, online, smoother = los_run
    # 110 of the 111 grid times inside since the corner at 75 s is tried at its first alarm epoch (Session 9: the
    # error at 70-100 s 1.70 -> 1.43 m, 109 inside before); the ceiling is one more grid time than that.
    assert 0.85 <= np.nanmean(inside_two_sigma_on_grid(online, simulation.truth)) <= 0.995
    # The smoother may be conservative: the CV model's random accelerations exceed the straight drive's.
    assert np.nanmean(inside_two_sigma_on_grid(smoother, simulation.truth)) >= 0.85
    for track in (online, smoother):
        assert track.covariance.shape == (len(track), 4, 4)
        assert np.all(np.linalg.eigvalsh(track.covariance) > 0)


def test_non_convex_first_system_ends_its_warm_start_at_once():
    # 60 s: the start is accepted at epoch 40 here (its std below 1 % of the range, init_max_relative_std).
    scenario = scenario_from_dict(los_scenario_dict(n_uav=3, duration_s=60))
    simulation = simulate(scenario, 0)
    spec = scenario.estimation.model_copy(update={"graph": GraphSpec(robust_loss="geman_mcclure")})
    fusion = GraphFusion(TrackingContext(CARRIER_HZ, ALTITUDE_M, 1.0, spec))
    inputs = epoch_inputs(simulation)
    step = next(i for i, epoch in enumerate(inputs) if fusion.step(epoch))
    # Solved under Huber, then under Geman-McClure before the first estimate: nothing left to switch.
    assert not fusion.online.warm_start_epochs
    # The start buffer is longer than the lag: its epochs older than lag_s were marginalised at once (under
    # Huber); every epoch still in the window carries the final loss.
    # (the window keeps the epochs later than lag_s - one interval before the newest, 1 s apart here).
    lag_epochs = round(spec.graph.lag_s / 1.0)
    in_window = {i: final for i, final in fusion.online.final_loss_epochs.items() if i > step - lag_epochs + 1}
    assert in_window and all(in_window.values())
    fusion.step(inputs[step + 1])
    assert fusion.online.warm_start_epochs == [step + 1]  # a new epoch's factors still enter under Huber


@pytest.mark.parametrize(
    ("message", "named"),
    [("Indeterminate linear system detected", "indeterminate"), (ORPHANED_KEY_MESSAGE, "borglab/gtsam#1752")],
)
def test_an_ill_posed_update_restarts_the_online_smoother(monkeypatch, message, named):
    """GTSAM's indeterminate system, and its fixed-lag smoother's orphaned key, restart the smoother, said so."""
    scenario = scenario_from_dict(los_scenario_dict(n_uav=4, duration_s=100))
    simulation = simulate(scenario, 2)
    fusion = GraphFusion(context_of(scenario))
    inputs = epoch_inputs(simulation)
    outputs = [fusion.step(epoch) for epoch in inputs[:40]]
    assert outputs[-1] and fusion.restarts == 0

    def ill_posed(self, record, revised=()):
        raise RuntimeError(message)

    monkeypatch.setattr(type(fusion.online), "add", ill_posed)
    broken = fusion.online
    with pytest.warns(RuntimeWarning, match=named):
        restarted = fusion.step(inputs[40])
    monkeypatch.undo()
    assert fusion.restarts == 1 and fusion.online is not broken
    # A new smoother started from the buffered epochs at once, and goes on.
    assert "graph" in restarted and all("graph" in fusion.step(epoch) for epoch in inputs[41:])
    errors = errors_on_grid(Track.from_estimates("graph", list(fusion.online_estimates.values())), simulation.truth)
    assert np.nanmax(errors[simulation.truth.time_s > 30]) < 10.0  # 7.2 m (6.9 m without the restart)
    assert "smoother" in fusion.finish()


def test_a_bug_is_not_taken_for_an_ill_posed_update(monkeypatch):
    """Only GTSAM's IndeterminateLinearSystem restarts the smoother; any other error surfaces."""
    scenario = scenario_from_dict(los_scenario_dict(n_uav=4, duration_s=60))
    fusion = GraphFusion(context_of(scenario))
    inputs = epoch_inputs(simulate(scenario, 2))
    assert [fusion.step(epoch) for epoch in inputs[:30]][-1]

    def buggy(self, record, revised=()):
        raise RuntimeError("index out of range")

    monkeypatch.setattr(type(fusion.online), "add", buggy)
    with pytest.raises(RuntimeError, match="index out of range"):
        fusion.step(inputs[30])
    assert fusion.restarts == 0


def test_gtsams_indeterminate_system_is_recognised():
    """The message check is made on the error the real binding raises, and only on that one."""
    key = state_key(0)
    linear = gtsam.GaussianFactorGraph()
    linear.add(gtsam.JacobianFactor(key, np.zeros((1, 4)), np.zeros(1), gtsam.noiseModel.Unit.Create(1)))
    with pytest.raises(RuntimeError) as raised:
        linear.optimize()
    assert is_indeterminate(raised.value)
    assert not is_indeterminate(RuntimeError("Requested variable 'x0' is not in this VectorValues"))
    assert not is_indeterminate(ValueError(INDETERMINATE_MESSAGE))


def test_only_gtsams_known_failures_restart_the_online_smoother():
    """The orphaned key is recognised by GTSAM's exact message; other errors and types are not."""
    assert "indeterminate" in online_failure(RuntimeError("\nIndeterminate linear system detected while working"))
    assert "borglab/gtsam#1752" in online_failure(RuntimeError(ORPHANED_KEY_MESSAGE))
    assert online_failure(RuntimeError(f"{ORPHANED_KEY_MESSAGE} x12")) is None
    assert online_failure(ValueError(ORPHANED_KEY_MESSAGE)) is None
    assert online_failure(RuntimeError("Requested variable 'x0' is not in this VectorValues")) is None


def test_smoother_says_so_when_its_covariances_are_nan(los_run, monkeypatch):
    _, _, fusion, _, _ = los_run

    def indeterminate(*args):
        raise RuntimeError("\nIndeterminate linear system detected while working near variable\n0 (Symbol: x0).")

    monkeypatch.setattr(gtsam, "Marginals", indeterminate)
    with pytest.warns(RuntimeWarning, match="indeterminate.*NaN"):
        smoothed = fusion.smooth()
    assert np.isnan(smoothed.covariance).all() and np.isfinite(smoothed.state).all()


def test_several_online_iterations_per_epoch():
    """``online_iterations > 1`` (it raised an IndexError: the extra updates' results hold no new factors)."""
    scenario = scenario_from_dict(los_scenario_dict(n_uav=3, duration_s=60))
    simulation = simulate(scenario, 1)
    context = context_of(scenario)
    assert context.spec.graph.manoeuvre_rate_per_s > 0  # the stop-and-go bookkeeping reads those indices
    inputs = epoch_inputs(simulation)
    _, once = run_graph(context, inputs)
    spec = context.spec.model_copy(update={"graph": context.spec.graph.model_copy(update={"online_iterations": 3})})
    _, thrice = run_graph(TrackingContext(context.carrier_hz, context.emitter_altitude_m, 1.0, spec), inputs)
    assert len(thrice) == len(once)
    errors = errors_on_grid(thrice, simulation.truth)
    settled = simulation.truth.time_s >= 30.0
    # More iterations per epoch converge at least as well as one.
    assert np.sqrt(np.nanmean(errors[settled] ** 2)) <= 1.1 * np.sqrt(
        np.nanmean(errors_on_grid(once, simulation.truth)[settled] ** 2)
    )
    assert not np.array_equal(thrice.state, once.state)


def test_a_graph_that_never_starts_says_why():
    scenario = scenario_from_dict(los_scenario_dict(n_uav=3, duration_s=30))
    context = context_of(scenario)
    strict = context.spec.graph.model_copy(update={"init_max_relative_std": 1e-6})
    spec = context.spec.model_copy(update={"graph": strict})
    fusion, online = run_graph(TrackingContext(context.carrier_hz, context.emitter_altitude_m, 1.0, spec),
                               epoch_inputs(simulate(scenario, 0)))  # fmt: skip
    assert len(online) == 0 and fusion.finish() == {}
    reason = fusion.no_estimate_reason("smoother")
    assert reason.startswith("the factor graph never initialised: the start fit's position std")
    assert "init_max_relative_std (1e-06) of its range" in reason
    # Too early to start: the reason says that instead; a started graph gives none.
    early = GraphFusion(context)
    early.step(epoch_inputs(simulate(scenario, 0))[0])
    assert "fewer than init_min_epochs (10) epochs buffered" in early.no_estimate_reason("graph")
    longer = scenario_from_dict(los_scenario_dict(n_uav=3, duration_s=60))  # 3 UAVs need more than 30 s
    started, _ = run_graph(context, epoch_inputs(simulate(longer, 0)))
    assert started.no_estimate_reason("graph") is None and started.no_estimate_reason("windowed:U1") is None


def test_smoother_covers_every_epoch(los_run):
    simulation, _, _, online, smoother = los_run
    assert len(smoother) == len(simulation.truth.time_s)
    assert online.time_s[0] >= smoother.time_s[0]


def test_online_estimate_uses_only_the_past():
    scenario = scenario_from_dict(los_scenario_dict(n_uav=3, duration_s=60))
    simulation = simulate(scenario, 1)
    context = context_of(scenario)
    inputs = epoch_inputs(simulation)
    _, full = run_graph(context, inputs)
    _, truncated = run_graph(context, inputs[:40])
    common = len(truncated)
    np.testing.assert_array_equal(full.state[:common], truncated.state)
    np.testing.assert_array_equal(full.covariance[:common], truncated.covariance)


def test_gaps_and_silent_uavs():
    scenario = scenario_from_dict(los_scenario_dict(n_uav=4, duration_s=100))
    simulation = simulate(scenario, 2)
    context = context_of(scenario)

    def keep(time_s, uav):
        silent_u2 = (uav == "U2") & (30 < time_s < 70)  # one UAV silent for 40 s
        thinned = (uav != "U1") | (int(time_s) % 3 == 0)  # another reports every third epoch
        return ~silent_u2 & thinned

    inputs = [e for e in epoch_inputs(simulation, keep=keep) if not 50 < e.time_s < 53]  # a 3 s gap
    _, online = run_graph(context, inputs)
    errors = errors_on_grid(online, simulation.truth)
    assert np.isfinite(errors[simulation.truth.time_s > 20]).sum() >= 70
    assert np.nanmax(errors[simulation.truth.time_s > 30]) < 15.0


@pytest.mark.parametrize("loss", ["cauchy", "tukey"])
def test_non_convex_losses_start_from_huber(loss):
    scenario = scenario_from_dict(los_scenario_dict(n_uav=4, duration_s=60))
    simulation = simulate(scenario, 0)
    graph = {"robust_loss": loss, "robust_threshold": 4.6851 if loss == "tukey" else 2.3849}
    spec = scenario.estimation.model_copy(update={"graph": GraphSpec(**graph)})
    context = TrackingContext(CARRIER_HZ, ALTITUDE_M, 1.0, spec)
    fusion, online = run_graph(context, epoch_inputs(simulation, prior_std_m=300.0))
    errors = errors_on_grid(online, simulation.truth)
    assert np.nanmax(errors[simulation.truth.time_s > 30]) < 10.0
    smoothed = errors_on_grid(fusion.finish()["smoother"], simulation.truth)
    assert np.nanmax(smoothed[simulation.truth.time_s > 30]) < 10.0


def _constant_offset_scenario():
    """Four LOS UAVs over 100 s, a constant 85 Hz carrier offset tracked with the random walk alone."""
    estimation = {"carrier_offset_sigma_hz": 200.0, "carrier_offset_walk_hz_per_sqrt_s": 0.02,
                  "graph": {"carrier_drift_sigma_hz_per_s": 0.0}}  # fmt: skip
    data = los_scenario_dict(n_uav=4, duration_s=100, estimation=estimation)
    data["emitter"]["carrier_offset"] = {"offset_hz": 85.0}
    return scenario_from_dict(data)


def test_unknown_carrier_offset_is_estimated():
    # A constant offset, tracked with the random walk alone: the drift rate (the default) would cost here, 1.30
    # instead of 0.64 times the bound over t > 20 s (the rate trades off against the velocity on these straight
    # UAV legs); the drifting case is the next test.
    scenario = _constant_offset_scenario()
    simulation = simulate(scenario, 0)
    context = context_of(scenario)
    _, online = run_graph(context, epoch_inputs(simulation))
    late = online.time_s > 40
    assert np.all(np.abs(online.carrier_offset_hz[late] - 85.0) < 3 * online.carrier_offset_std_hz[late] + 0.05)
    assert np.all(online.carrier_offset_std_hz[late] < 1.0)
    # The offset trades off against the emitter velocity: the bound itself grows, the graph follows it.
    bound = pcrlb_position_m(simulation.truth, simulation.measurements, measurement_sigma_for_bound(simulation),
                             context)  # fmt: skip
    errors = errors_on_grid(online, simulation.truth)
    settled = simulation.truth.time_s > 20
    assert np.sqrt(np.nanmean(errors[settled] ** 2)) < 1.2 * np.sqrt(np.mean(bound[settled] ** 2))


def test_a_drifting_carrier_offset_is_followed_with_the_drift_rate():
    results = {}
    for drift in (0.1, 0.0):
        estimation = {"carrier_offset_sigma_hz": 200.0, "carrier_offset_walk_hz_per_sqrt_s": 0.02,
                      "graph": {"carrier_drift_sigma_hz_per_s": drift}}  # fmt: skip
        data = los_scenario_dict(n_uav=4, duration_s=100, estimation=estimation)
        data["emitter"]["carrier_offset"] = {"offset_hz": 85.0, "drift_hz_per_s": 0.05}
        scenario = scenario_from_dict(data)
        simulation = simulate(scenario, 0)
        context = context_of(scenario)
        _, online = run_graph(context, epoch_inputs(simulation))
        truth = simulation.truth
        offset = np.interp(online.time_s, truth.time_s, truth.carrier_offset_hz)
        late = online.time_s > 40
        settled = truth.time_s > 20
        bound = pcrlb_position_m(truth, simulation.measurements, measurement_sigma_for_bound(simulation), context)
        errors = errors_on_grid(online, truth)
        results[drift] = (
            np.max(np.abs(online.carrier_offset_hz[late] - offset[late]) / online.carrier_offset_std_hz[late]),
            np.sqrt(np.nanmean(errors[settled] ** 2)),
            np.sqrt(np.mean(bound[settled] ** 2)),
            np.nanmean(inside_two_sigma_on_grid(online, truth)[settled]),
        )
    # With the drift rate (the default): the offset within 3 sigma, RMSE 1.70 times the bound, all inside 2 sigma.
    z, rmse, bound_rms, inside = results[0.1]
    assert z < 3.0 and rmse < 2.5 * bound_rms and inside > 0.85
    # The random walk alone lags the 0.05 Hz/s ramp: 163 m against 30 m, none inside 2 sigma.
    assert results[0.0][1] > 3 * rmse and results[0.0][3] < 0.5


@pytest.mark.parametrize(
    ("loss", "estimation"),
    [("huber", {}), ("geman_mcclure", {"carrier_offset_sigma_hz": 200.0, "carrier_offset_walk_hz_per_sqrt_s": 0.02})],
)
def test_one_factor_per_epoch_gives_the_per_row_graphs_estimates(loss, estimation):
    """NLOS stretches (bias variables, look-back revisions), outliers, an offset and a warm-started loss."""
    data = los_scenario_dict(n_uav=4, duration_s=90, estimation=estimation)
    data["uavs"][1]["schedule"] = [{"state": "LOS", "until_s": 30}, {"state": "NLOS", "until_s": 60},
                                   {"state": "LOS", "until_s": 90}]  # fmt: skip
    data["uavs"][2]["schedule"] = [{"state": "NLOS", "until_s": 45}, {"state": "LOS", "until_s": 90}]
    if estimation:
        data["emitter"]["carrier_offset"] = {"offset_hz": 85.0}
    scenario = scenario_from_dict(data)
    simulation = simulate(scenario, 0)
    inputs = epoch_inputs(simulation)
    rng = np.random.default_rng(5)
    for epoch in inputs[25::7]:
        epoch.measurements.doppler_hz[rng.integers(len(epoch.measurements))] += 40.0  # gross outliers
    results = {}
    for grouping in ("epoch", "row"):
        graph = GraphSpec(robust_loss=loss, robust_threshold=1.0 if loss == "geman_mcclure" else 1.345,
                          doppler_factor_grouping=grouping)  # fmt: skip
        context = context_of(scenario)
        context = TrackingContext(CARRIER_HZ, ALTITUDE_M, 1.0, context.spec.model_copy(update={"graph": graph}))
        fusion, online = run_graph(context, inputs)
        results[grouping] = (fusion, online, fusion.finish()["smoother"])
    (fusion, online, smoothed), (_, online_rows, smoothed_rows) = results["epoch"], results["row"]
    assert fusion.book.events  # look-back revisions happened
    np.testing.assert_array_equal(online.time_s, online_rows.time_s)
    # The same linear systems summed in another order: equal up to rounding carried through iSAM2
    # (2e-6 m at worst here, in the run with the offset, which trades off against the velocity).
    np.testing.assert_allclose(online.state, online_rows.state, rtol=0, atol=1e-5)  # [m, m/s]
    np.testing.assert_allclose(online.covariance, online_rows.covariance, rtol=1e-6, atol=1e-6)  # [m^2] of up to 5e4
    np.testing.assert_allclose(smoothed.state, smoothed_rows.state, rtol=0, atol=1e-5)
    if estimation:
        np.testing.assert_allclose(online.carrier_offset_hz, online_rows.carrier_offset_hz, rtol=0, atol=1e-6)


def test_without_upstream_estimates_the_global_search_starts_it():
    scenario = scenario_from_dict(los_scenario_dict(n_uav=4, duration_s=70))
    simulation = simulate(scenario, 0)
    inputs = [EpochInput(e.time_s, e.measurements, e.sensed_state, e.sigma_hz, {}) for e in epoch_inputs(simulation)]
    context = context_of(scenario)
    fusion, online = run_graph(context, inputs)
    # No upstream estimate is needed: it starts as soon as the buffer is long enough and the fit is accepted.
    assert online.time_s[0] <= inputs[2 * context.spec.graph.init_min_epochs].time_s
    assert fusion.init_fit.candidate in ("search", "previous")
    errors = errors_on_grid(online, simulation.truth)
    assert np.nanmax(errors[simulation.truth.time_s > 45]) < 10.0
    assert "smoother" in fusion.finish()
    fusion, online = run_graph(context, inputs[: context.spec.graph.init_min_epochs - 1])
    assert len(online) == 0 and fusion.finish() == {}


def test_functools_partial_error_function_is_module_level():
    rows = random_rows(np.random.default_rng(6), n=1)
    factor = doppler_factor(rows, 0, (), doppler_noise_model(1.0, "huber", 1.345))
    assert isinstance(factor, gtsam.CustomFactor)
    assert functools.partial(doppler_error, rows, 0, ())(None, _values(np.zeros(4)), None).shape == (1,)


def test_the_los_leverage_with_an_unknown_offset_is_that_of_the_prediction_with_the_offset():
    """The error model's LOS leverage is the variance of ``h(x) + offset`` over the row's: below 1, as a row's share of
    its own fit must be. (The sum of the state's and the offset's marginal shares left out their negative covariance,
    the offset-velocity trade, and over-stated it past 1: t03 run 0's median 2.3, docs/graph.md, Session 9.)"""
    scenario = _constant_offset_scenario()
    simulation = simulate(scenario, 0)
    fusion = GraphFusion(context_of(scenario))
    model = fusion.book.error_model
    leverages = []
    observe = model.observe_los

    def recording(residual_hz, leverage, nominal_sigma_hz):
        leverages.append(np.asarray(leverage, float).copy())
        observe(residual_hz, leverage, nominal_sigma_hz)

    model.observe_los = recording
    for epoch in epoch_inputs(simulation):
        fusion.step(epoch)
    leverage = np.concatenate(leverages)
    assert len(leverage) > 100 and np.all(leverage > 0)
    # Four LOS UAVs share each epoch's fit: most rows well below 1 (here 0.39 / 0.56 / 0.66 at 10 / 50 / 90 %; with the
    # marginals' sum 0.46 / 0.78 / 1.00, a tenth of the rows at or past 1).
    assert np.quantile(leverage, 0.9) < 0.9


def test_an_alarm_that_outlasts_its_tries_probation_searches_again():
    """A manoeuvre right after a blind stretch: the group tried at its end does not explain the alarm
    that follows, so once that group has had its probation the epochs after it are searched again (a U-turn
    2 s after the only LOS UAVs return, the corners-with-a-spell variant of t03 in docs/graph.md)."""
    search = ManoeuvreSearch(GraphSpec(), accel_sigma=0.1, interval_s=1.0)
    decisions = _search_through(search, [(1.0, True)] * 2 + [(0.0, False)] * 3 + [(8.0, True)] * 6)
    # Epoch 6 ends the blind stretch: steps 2-6 tried as a group; the alarm goes on.
    assert decisions[5].current == 1 and search.tried_times_s[:5] == [2.0, 3.0, 4.0, 5.0, 6.0]
    # At epoch 10 the group is past its 3 s probation and the alarm still on: the steps after it are tried.
    assert search.tried_times_s[5:] == [7.0, 8.0, 9.0, 10.0]
    assert decisions[9].current == 1
