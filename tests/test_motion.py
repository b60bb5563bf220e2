"""The motion model against an independent formula, a simulation of its continuous-time process, and a Monte Carlo."""

import numpy as np
import pytest

from sdftrack.motion import (
    STATE_DIM,
    constant_velocity_model,
    constant_velocity_process_noise,
    constant_velocity_transition,
    velocity_jump_covariance,
)


def _independent_cv(dt: float, accel_sigma: float):
    # Per-axis 2x2 blocks, assembled by Kronecker product with the axis order [x, y, vx, vy].
    f_axis = np.array([[1.0, dt], [0.0, 1.0]])
    q_axis = accel_sigma**2 * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    return np.kron(f_axis, np.eye(2)), np.kron(q_axis, np.eye(2))


@pytest.mark.parametrize(("dt", "accel_sigma"), [(1.0, 0.1), (0.25, 2.0), (7.5, 0.03)])
def test_cv_model_matches_an_independent_formula(dt, accel_sigma):
    transition, process = constant_velocity_model(dt, accel_sigma)
    expected_f, expected_q = _independent_cv(dt, accel_sigma)
    np.testing.assert_allclose(transition, expected_f, rtol=1e-15, atol=0)
    np.testing.assert_allclose(process, expected_q, rtol=1e-14, atol=0)
    np.testing.assert_array_equal(constant_velocity_transition(dt), transition)
    np.testing.assert_array_equal(constant_velocity_process_noise(dt, accel_sigma), process)
    assert process.shape == (STATE_DIM, STATE_DIM)


def test_cv_process_noise_is_the_integral_of_white_acceleration():
    # Q = int_0^dt Phi(dt - s) G q G^T Phi(dt - s)^T ds, integrated numerically.
    dt, accel_sigma = 2.0, 0.7
    gain = np.vstack([np.zeros((2, 2)), np.eye(2)])
    s = np.linspace(0.0, dt, 20001)
    integrand = np.array(
        [constant_velocity_transition(dt - t) @ gain @ gain.T @ constant_velocity_transition(dt - t).T for t in s]
    )
    numeric = accel_sigma**2 * np.trapezoid(integrand, s, axis=0)
    np.testing.assert_allclose(constant_velocity_process_noise(dt, accel_sigma), numeric, rtol=1e-6, atol=1e-12)


def test_cv_steps_compose():
    # Two half steps equal one whole step: F(a)F(b) = F(a+b), F(a)Q(b)F(a)^T + Q(a) = Q(a+b).
    a, b, sigma = 0.4, 1.1, 0.3
    fa, qa = constant_velocity_model(a, sigma)
    fb, qb = constant_velocity_model(b, sigma)
    fab, qab = constant_velocity_model(a + b, sigma)
    np.testing.assert_allclose(fa @ fb, fab, atol=1e-15)
    np.testing.assert_allclose(fa @ qb @ fa.T + qa, qab, rtol=1e-12)


def test_velocity_jump_covariance_matches_a_monte_carlo():
    rng = np.random.default_rng(7)
    dt, sigma, n = 3.0, 0.7, 400_000
    jump = rng.normal(0.0, sigma, (n, 2))
    tau = rng.uniform(0.0, dt, n)
    displacement = np.hstack([jump * (dt - tau)[:, None], jump])
    sample = displacement.T @ displacement / n
    np.testing.assert_allclose(velocity_jump_covariance(dt, sigma), sample, atol=0.02 * sigma**2 * dt**2)


def test_stacked_cv_matrices_are_the_one_step_ones_entry_for_entry():
    """The stacked builders (one call for many steps) give exactly the one-step functions' numbers."""
    from sdftrack.motion import constant_velocity_process_noises, constant_velocity_transitions

    steps = np.array([0.0, 1.0, 0.37, 13.25, 29.999, 2.0e3])
    transitions = constant_velocity_transitions(steps)
    processes = constant_velocity_process_noises(steps, 0.7)
    assert transitions.shape == processes.shape == (len(steps), STATE_DIM, STATE_DIM)
    for k, step in enumerate(steps.tolist()):
        np.testing.assert_array_equal(transitions[k], constant_velocity_transition(step))
        np.testing.assert_array_equal(processes[k], constant_velocity_process_noise(step, 0.7))
