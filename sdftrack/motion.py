"""The emitter's motion model, written once: nearly-constant velocity and the stop-and-go velocity jump.

Every stage that moves the emitter state in time takes its matrices from here: the EKF bank, the
factor graph (online and batch), the streaming tracker's prediction and the PCRLB. The state is
planar, ``[x, y, vx, vy]`` [m, m, m/s, m/s].

- **Constant velocity (CV)**: white acceleration of spectral density ``q = accel_sigma^2``
  [m^2/s^3] per axis, discretised exactly over a step ``dt`` (Bar-Shalom, Li & Kirubarajan,
  *Estimation with Applications to Tracking and Navigation*, 2001, §6.2.2)::

      F = [[I, dt I], [0, I]],   Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]

- **Velocity jump**: an abrupt velocity change ``dv ~ N(0, jump_sigma^2 I)`` at a time uniform in
  the step moves the position by ``dv (dt - tau)``, which adds
  ``J = jump_sigma^2 [[dt^2/3 I, dt/2 I], [dt/2 I, I]]`` to ``Q`` (the manoeuvre component of the
  graph's stop-and-go model, docs/graph.md).

tests/test_motion.py checks both against an independent formula and a Monte Carlo.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: Dimension of the planar emitter state ``[x, y, vx, vy]``.
STATE_DIM = 4


def constant_velocity_transition(dt_s: float) -> NDArray[np.float64]:
    """Transition ``F`` of the planar CV model over a step of ``dt_s`` [s], for ``[x, y, vx, vy]``."""
    return constant_velocity_transitions(np.array([dt_s]))[0]


def constant_velocity_process_noise(dt_s: float, accel_sigma: float) -> NDArray[np.float64]:
    """Process covariance ``Q`` of the planar CV model for ``[x, y, vx, vy]``.

    Parameters
    ----------
    dt_s : float
        Time step [s].
    accel_sigma : float
        sqrt of the white-acceleration spectral density q [m/s^1.5].
    """
    return constant_velocity_process_noises(np.array([dt_s]), accel_sigma)[0]


def constant_velocity_model(dt_s: float, accel_sigma: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Transition ``F`` and process covariance ``Q`` of the planar CV model over ``dt_s`` [s].

    Parameters
    ----------
    dt_s : float
        Time step [s].
    accel_sigma : float
        sqrt of the white-acceleration spectral density q [m/s^1.5].

    Returns
    -------
    F, Q : ndarray (4, 4)
    """
    return constant_velocity_transition(dt_s), constant_velocity_process_noise(dt_s, accel_sigma)


def velocity_jump_covariance(dt_s: float, jump_sigma_mps: float) -> NDArray[np.float64]:
    """Covariance that one abrupt velocity change adds to a CV step, for ``[x, y, vx, vy]``.

    Parameters
    ----------
    dt_s : float
        Time step [s].
    jump_sigma_mps : float
        Std of the velocity change per axis [m/s].
    """
    eye = np.eye(2)
    return jump_sigma_mps**2 * np.block([[dt_s**2 / 3 * eye, dt_s / 2 * eye], [dt_s / 2 * eye, eye]])


def constant_velocity_transitions(dt_s: NDArray[np.float64]) -> NDArray[np.float64]:
    """The CV transition ``F`` for each of the steps ``dt_s`` (m,) [s] at once, shape (m, 4, 4) (the model's one
    definition: :func:`constant_velocity_transition` is its single step)."""
    dt = np.asarray(dt_s, float).reshape(-1)
    transition = np.zeros((len(dt), STATE_DIM, STATE_DIM))
    transition[:, range(STATE_DIM), range(STATE_DIM)] = 1.0
    transition[:, 0, 2] = transition[:, 1, 3] = dt
    return transition


def constant_velocity_process_noises(dt_s: NDArray[np.float64], accel_sigma: float) -> NDArray[np.float64]:
    """The CV process covariance ``Q`` for each of the steps ``dt_s`` (m,) [s] at once, shape (m, 4, 4).

    The model's one definition (:func:`constant_velocity_process_noise` is its single step). The powers
    of the step are taken on Python floats: numpy's vectorised power may differ from them in the last
    bit, and the stacked and single-step callers must get the same numbers.
    """
    dt = np.asarray(dt_s, float).reshape(-1)
    steps = dt.tolist()
    q = accel_sigma**2
    process = np.zeros((len(dt), STATE_DIM, STATE_DIM))
    process[:, 0, 0] = process[:, 1, 1] = [q * step**3 / 3 for step in steps]
    process[:, 0, 2] = process[:, 2, 0] = process[:, 1, 3] = process[:, 3, 1] = [q * step**2 / 2 for step in steps]
    process[:, 2, 2] = process[:, 3, 3] = q * dt
    return process
