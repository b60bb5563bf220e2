"""The NLOS velocity share in the graph's Doppler factors: ``(f0/c) (v_uav - s v_emitter) . u`` per row.

The model against an independent formula (:func:`sdftrack.doppler.doppler_shift_hz` with the emitter's velocity
scaled) and its Jacobian against central differences; the epoch factor, the per-row factors and the batch problem
agree with it; a share of 1 is the direct path to the bit.
"""

from __future__ import annotations

import functools

import gtsam
import numpy as np
import pytest
from test_graph import random_rows

from sdftrack.doppler import doppler_shift_hz, planar_doppler_and_jacobian
from sdftrack.estimate.graph import (
    BatchProblem,
    EpochRowsPlan,
    bias_key,
    doppler_factor,
    doppler_noise_model,
    epoch_doppler_error,
    epoch_doppler_factor,
    offset_key,
    scattered_doppler_and_jacobian,
    state_key,
)

CARRIER_HZ = 900e6  # as random_rows's
ALTITUDE_M = 1.5


def _rows(rng, n=6, state_keys=None):
    return random_rows(rng, n=n, state_keys=state_keys)


def test_the_scattered_model_is_the_doppler_shift_with_the_emitters_velocity_scaled():
    rng = np.random.default_rng(1)
    rows = _rows(rng)
    states = np.column_stack([rng.uniform(-800, 800, (6, 2)), rng.uniform(-15, 15, (6, 2))])
    share = rng.uniform(0.0, 1.0, 6)
    predicted, _ = scattered_doppler_and_jacobian(
        states, rows.uav_position_m, rows.uav_velocity_mps, CARRIER_HZ, ALTITUDE_M, share
    )
    for i in range(6):
        emitter = np.array([*states[i, :2], ALTITUDE_M])
        velocity = np.array([*(share[i] * states[i, 2:4]), 0.0])
        expected = doppler_shift_hz(emitter, velocity, rows.uav_position_m[i], rows.uav_velocity_mps[i], CARRIER_HZ)
        assert predicted[i] == pytest.approx(expected, rel=1e-12, abs=1e-9)


def test_the_scattered_models_jacobian_matches_central_differences():
    rng = np.random.default_rng(2)
    rows = _rows(rng)
    states = np.column_stack([rng.uniform(-800, 800, (6, 2)), rng.uniform(-15, 15, (6, 2))])
    share = rng.uniform(0.0, 1.0, 6)

    def model(at):
        return scattered_doppler_and_jacobian(at, rows.uav_position_m, rows.uav_velocity_mps, CARRIER_HZ, ALTITUDE_M,
                                              share)  # fmt: skip

    _, jacobian = model(states)
    step = np.array([1e-3, 1e-3, 1e-5, 1e-5])
    for k in range(4):
        moved = np.zeros(4)
        moved[k] = step[k]
        numerical = (model(states + moved)[0] - model(states - moved)[0]) / (2 * step[k])
        np.testing.assert_allclose(jacobian[:, k], numerical, rtol=1e-6, atol=1e-9)
    # The velocity columns are the direct path's times the share: the emitter's motion counts only that much.
    direct = planar_doppler_and_jacobian(states, rows.uav_position_m, rows.uav_velocity_mps, CARRIER_HZ, ALTITUDE_M)
    np.testing.assert_allclose(jacobian[:, 2:4], direct[1][:, 2:4] * share[:, None], rtol=1e-12)


def test_a_share_of_one_is_the_direct_path_to_the_bit():
    rng = np.random.default_rng(3)
    rows = _rows(rng)
    states = np.column_stack([rng.uniform(-800, 800, (6, 2)), rng.uniform(-15, 15, (6, 2))])
    scattered = scattered_doppler_and_jacobian(
        states, rows.uav_position_m, rows.uav_velocity_mps, CARRIER_HZ, ALTITUDE_M, np.ones(6)
    )
    direct = planar_doppler_and_jacobian(states, rows.uav_position_m, rows.uav_velocity_mps, CARRIER_HZ, ALTITUDE_M)
    np.testing.assert_array_equal(scattered[0], direct[0])
    np.testing.assert_array_equal(scattered[1], direct[1])


def _epoch_case(rng):
    rows = _rows(rng)
    additive = [(offset_key(0),), (offset_key(0), bias_key(0)), (offset_key(0),), (offset_key(0), bias_key(1)),
                (offset_key(0), bias_key(0)), (offset_key(0),)]  # fmt: skip
    # The rows with a bias carry a share below 1 (an NLOS path), the others the whole velocity.
    share = np.array([1.0, 0.2, 1.0, 0.05, 0.2, 1.0])
    sigma = rng.uniform(0.3, 5.0, 6)
    values = gtsam.Values()
    values.insert(state_key(0), np.array([420.0, -310.0, 11.0, -6.0]))
    for key, value in ((offset_key(0), 4.0), (bias_key(0), -7.5), (bias_key(1), 12.0)):
        values.insert(key, value)
    rows.doppler_hz[:] = rows.evaluate(values, 0)[0] + rng.normal(0, 1, 6) * sigma * rng.choice([0.3, 3.0], 6)
    return rows, additive, share, sigma, values


def _random_step(rng, state_keys) -> gtsam.VectorValues:
    """A step of every state (10 m, 1 m/s) and of the offset and both biases (2 Hz) to compare linear systems at."""
    step = gtsam.VectorValues()
    for key in state_keys:
        step.insert(key, rng.normal(0.0, [10.0, 10.0, 1.0, 1.0]))
    for key in (offset_key(0), bias_key(0), bias_key(1)):
        step.insert(key, rng.normal(0.0, 2.0, 1))
    return step


def _linear(factors, values):
    graph = gtsam.NonlinearFactorGraph()
    for factor in factors:
        graph.add(factor)
    return graph.linearize(values)


@pytest.mark.parametrize("loss", ["none", "huber", "cauchy"])
def test_the_epoch_factor_with_shares_is_the_per_row_factors(loss):
    rng = np.random.default_rng(4)
    rows, additive, share, sigma, values = _epoch_case(rng)
    per_row = [doppler_factor(rows, r, additive[r], doppler_noise_model(float(sigma[r]), loss, 1.345), share[r])
               for r in range(6)]  # fmt: skip
    epoch = epoch_doppler_factor(rows, sigma, additive, loss, 1.345, share)
    ours, theirs = _linear([epoch], values), _linear(per_row, values)
    for _ in range(3):
        delta = _random_step(rng, [state_key(0)])
        assert ours.error(delta) == pytest.approx(theirs.error(delta), rel=1e-12)
    # And the shares matter: at share 1 the same rows give another system.
    direct = _linear([epoch_doppler_factor(rows, sigma, additive, loss, 1.345)], values)
    assert direct.error(gtsam.VectorValues(delta)) != pytest.approx(ours.error(delta), rel=1e-6)


def test_the_epoch_factor_with_shares_matches_central_differences():
    rng = np.random.default_rng(5)
    rows, additive, share, sigma, values = _epoch_case(rng)
    plan = EpochRowsPlan(rows, sigma, additive, "none", 1.0, share)
    keys = plan.keys
    jacobians = [np.zeros((6, 4))] + [np.zeros((6, 1))] * (len(keys) - 1)
    function = functools.partial(epoch_doppler_error, plan)
    function(None, values, jacobians)
    state = values.atVector(keys[0])
    step = np.array([1e-3, 1e-3, 1e-5, 1e-5])

    def error_at(moved_state):
        moved = gtsam.Values(values)
        moved.update(keys[0], moved_state)
        return function(None, moved, None)

    numerical = np.column_stack(
        [(error_at(state + step * e) - error_at(state - step * e)) / (2 * step[i]) for i, e in enumerate(np.eye(4))]
    )
    np.testing.assert_allclose(jacobians[0], numerical, rtol=1e-6, atol=1e-9)


def test_the_batch_problem_with_shares_is_the_graph_of_row_factors():
    rng = np.random.default_rng(6)
    keys = (state_key(0), state_key(1))
    rows = _rows(rng, n=8, state_keys=keys)
    extra = [(), (bias_key(0),), (offset_key(0),), (offset_key(0), bias_key(1)), (), (bias_key(0),), (), ()]
    share = np.array([1.0, 0.1, 1.0, 0.4, 1.0, 0.1, 1.0, 1.0])
    sigma = rng.uniform(0.3, 5.0, 8)
    values = gtsam.Values()
    for key in keys:
        values.insert(key, np.array([*rng.uniform(-500, 500, 2), *rng.uniform(-8, 8, 2)]))
    for key, value in ((offset_key(0), 3.0), (bias_key(0), -7.0), (bias_key(1), 12.0)):
        values.insert(key, value)
    base = gtsam.NonlinearFactorGraph()
    base.add(gtsam.PriorFactorVector(keys[0], np.zeros(4), gtsam.noiseModel.Isotropic.Sigma(4, 100.0)))
    graph = gtsam.NonlinearFactorGraph(base)
    for row in range(8):
        noise = doppler_noise_model(float(sigma[row]), "huber", 1.345)
        graph.add(doppler_factor(rows, row, extra[row], noise, share[row]))
    problem = BatchProblem(base, rows, sigma, extra, "huber", 1.345, velocity_share=share)
    assert problem.error(values) == pytest.approx(graph.error(values), rel=1e-12)
    ours, theirs = problem.linearize(values), graph.linearize(values)
    delta = _random_step(rng, keys)
    assert ours.error(delta) == pytest.approx(theirs.error(delta), rel=1e-10)
