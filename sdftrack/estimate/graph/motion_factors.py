"""The motion factors: constant velocity between epochs, and the stop-and-go max-mixture of CV and a velocity jump.

A stationary emitter has none: it is one state variable for the whole run (no near-singular tie).

The matrices come from the one motion model, :mod:`sdftrack.motion` (``F``, ``Q`` and the velocity
jump's covariance); this module only whitens them into factors.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray

from sdftrack.estimate.graph.keys import STATE_DIM, unit_noise
from sdftrack.motion import constant_velocity_model, velocity_jump_covariance

_IDENTITY4 = np.eye(STATE_DIM)
_ZERO4 = np.zeros(STATE_DIM)


@functools.lru_cache(maxsize=256)
def prediction_model(dt_s: float, accel_sigma: float, stationary: bool = False) -> tuple[NDArray[np.float64], ...]:
    """``(F, Q)`` of one prediction step (cached: steps repeat).

    Parameters
    ----------
    dt_s : float
        Time step [s].
    accel_sigma : float
        CV process noise [m/s^1.5].
    stationary : bool
        A stationary emitter: one state for the whole run, so ``F = I`` and ``Q = 0`` exactly.
    """
    if stationary:
        return _IDENTITY4, np.zeros((STATE_DIM, STATE_DIM))
    return constant_velocity_model(dt_s, accel_sigma)


@functools.lru_cache(maxsize=256)
def _whitened_motion(dt_s: float, accel_sigma: float) -> tuple[NDArray[np.float64], ...]:
    """``(-W F, W)`` with ``W`` the inverse Cholesky factor of the CV ``Q``: whitened motion Jacobians."""
    transition, process = constant_velocity_model(dt_s, accel_sigma)
    whitening = np.linalg.inv(np.linalg.cholesky(process))
    return -whitening @ transition, whitening


def motion_factor(
    previous_key: int,
    current_key: int,
    dt_s: float,
    accel_sigma: float,
    jump_sigma_mps: float = 0.0,
) -> gtsam.LinearContainerFactor:
    """Constant-velocity motion factor between consecutive states, residual ``x_k - F x_{k-1}`` whitened by ``Q``.

    The model is linear, so it is a :class:`gtsam.JacobianFactor` (pre-whitened by the Cholesky factor
    of ``Q``) in a :class:`gtsam.LinearContainerFactor` linearised at zero: exact at any values, and no
    Python call when GTSAM linearises it. ``jump_sigma_mps > 0`` gives the manoeuvre step of the
    stop-and-go model: ``Q`` plus :func:`~sdftrack.motion.velocity_jump_covariance`. (A stationary emitter
    has no motion factors: it is one state variable, :class:`~sdftrack.estimate.graph.book.FactorBook`.)

    Parameters
    ----------
    previous_key, current_key : int
        State keys of the step's ends.
    dt_s : float
        Time step [s].
    accel_sigma : float
        CV process noise [m/s^1.5].
    jump_sigma_mps : float
        Std per axis of a velocity jump in the step [m/s]; 0: none.
    """
    # Steps repeat (1 s), so the whitened Jacobians are cached per rounded step.
    if jump_sigma_mps > 0:
        component = manoeuvre_components(round(dt_s, 9), accel_sigma, 0.5, jump_sigma_mps)[1]
        previous_block, current_block = component.previous_block, component.current_block
    else:
        previous_block, current_block = _whitened_motion(round(dt_s, 9), accel_sigma)
    linear = gtsam.JacobianFactor(
        previous_key, previous_block, current_key, current_block, _ZERO4, unit_noise(STATE_DIM)
    )
    zero = gtsam.Values()
    zero.insert(previous_key, _ZERO4)
    zero.insert(current_key, _ZERO4)
    return gtsam.LinearContainerFactor(linear, zero)


def carrier_drift_link(
    previous_offset_key: int,
    previous_drift_key: int,
    offset_key: int,
    drift_key: int,
    dt_s: float,
    offset_walk_hz_per_sqrt_s: float,
    drift_walk: float,
) -> gtsam.LinearContainerFactor:
    """The carrier's two-state step: ``o_k = o_{k-1} + dt d_{k-1} + w_o``, ``d_k = d_{k-1} + w_d``, one linear factor.

    ``w_o`` has variance ``q_o^2 dt + q_d^2 dt^3 / 3`` and ``w_d`` ``q_d^2 dt`` (the integrated random walk of
    an oscillator's offset and drift rate); their correlation ``q_d^2 dt^2 / 2`` is left out (0.025 at 1 s with
    the schema's defaults; the Python JacobianFactor takes at most three keys per row block, so a whitened row on
    all four variables cannot be built). Two whitened rows stacked into one :class:`gtsam.JacobianFactor`
    inside a :class:`gtsam.LinearContainerFactor` linearised at zero: exact, as :func:`motion_factor`.

    Parameters
    ----------
    previous_offset_key, previous_drift_key, offset_key, drift_key : int
        The offset [Hz] and drift-rate [Hz/s] variables at the step's ends.
    dt_s : float
        Time step [s].
    offset_walk_hz_per_sqrt_s : float
        Random walk of the offset on top of the drift [Hz/sqrt(s)].
    drift_walk : float
        Random walk of the drift rate [Hz/s/sqrt(s)], > 0.
    """
    offset_sigma = float(np.sqrt(offset_walk_hz_per_sqrt_s**2 * dt_s + drift_walk**2 * dt_s**3 / 3.0))
    drift_sigma = float(drift_walk * np.sqrt(dt_s))
    unit = unit_noise(1)
    rows = gtsam.GaussianFactorGraph()
    rows.add(
        gtsam.JacobianFactor(
            previous_offset_key, np.array([[-1.0 / offset_sigma]]),
            previous_drift_key, np.array([[-dt_s / offset_sigma]]),
            offset_key, np.array([[1.0 / offset_sigma]]),
            np.zeros(1), unit,
        )
    )  # fmt: skip
    rows.add(
        gtsam.JacobianFactor(
            previous_drift_key, np.array([[-1.0 / drift_sigma]]), drift_key, np.array([[1.0 / drift_sigma]]),
            np.zeros(1), unit,
        )
    )  # fmt: skip
    zero = gtsam.Values()
    for key in (previous_offset_key, previous_drift_key, offset_key, drift_key):
        zero.insert(key, 0.0)
    return gtsam.LinearContainerFactor(gtsam.JacobianFactor(rows), zero)


@dataclass(frozen=True)
class MotionComponent:
    """One component of a mixture motion factor: whitened Jacobians and its constant cost.

    Attributes
    ----------
    previous_block, current_block : ndarray (4, 4)
        ``-W F`` and ``W``, ``W`` the inverse Cholesky factor of the component's ``Q``.
    cost : float
        ``0.5 log det Q - log(prior probability)`` [-]: added to ``0.5 |r|^2`` to compare components.
    """

    previous_block: NDArray[np.float64]
    current_block: NDArray[np.float64]
    cost: float


@functools.lru_cache(maxsize=1024)
def manoeuvre_components(
    dt_s: float,
    accel_sigma: float,
    probability_per_s: float,
    jump_sigma_mps: float,
    turn_rate_per_s: float = 0.0,
    turn_sigma_mps: float = 0.0,
) -> tuple[MotionComponent, ...]:
    """The steady (CV), the manoeuvre (CV plus a velocity jump) and, optionally, the turn component of one step.

    Parameters
    ----------
    dt_s : float
        Time step [s].
    accel_sigma : float
        CV process noise [m/s^1.5].
    probability_per_s : float
        Rate of abrupt velocity changes (start, stop) [1/s]; the step's manoeuvre probability is
        ``1 - exp(-rate dt)``.
    jump_sigma_mps : float
        Std of the velocity change per axis [m/s].
    turn_rate_per_s : float
        Rate of turns [1/s]; 0: no turn component (two components).
    turn_sigma_mps : float
        Std per axis of a turn's velocity change [m/s] (:func:`turn_sigma_mps`).
    """
    transition, process = constant_velocity_model(dt_s, accel_sigma)
    jump = -np.expm1(-probability_per_s * dt_s)
    turn = -np.expm1(-turn_rate_per_s * dt_s) if turn_rate_per_s > 0 and turn_sigma_mps > 0 else 0.0
    options = [
        (process, 1.0 - jump - turn),
        (process + velocity_jump_covariance(dt_s, jump_sigma_mps), jump),
    ]
    if turn > 0:
        options.append((process + velocity_jump_covariance(dt_s, turn_sigma_mps), turn))
    components = []
    for covariance, probability in options:
        cholesky = np.linalg.cholesky(covariance)
        whitening = np.linalg.inv(cholesky)
        cost = float(np.sum(np.log(np.diag(cholesky))) - np.log(probability))
        components.append(MotionComponent(-whitening @ transition, whitening, cost))
    return tuple(components)


def turn_sigma_mps(jump_sigma_mps: float, speed_ratio: float, speed_mps: float) -> float:
    """Std per axis of a turn's velocity change: ``hypot(jump_sigma, ratio * speed)`` [m/s], to 0.01 m/s.

    A turn changes the velocity by an amount that scales with the speed before it (a 90-degree corner at
    speed ``v``: ``|dv| = sqrt(2) v``, ``v`` per axis), unlike a start or a stop of a slow vehicle. Rounded so
    that the components of nearby speeds are shared (:func:`manoeuvre_components` is cached).

    Parameters
    ----------
    jump_sigma_mps : float
        The stop-and-go jump's std per axis [m/s] (the floor at standstill).
    speed_ratio : float
        Std per axis over the speed [-].
    speed_mps : float
        Estimated speed at the start of the step [m/s].
    """
    speed = float(speed_mps) if np.isfinite(speed_mps) else 0.0
    return round(float(np.hypot(jump_sigma_mps, speed_ratio * speed)), 2)


def component_costs(
    components: tuple[MotionComponent, ...], previous: NDArray[np.float64], current: NDArray[np.float64]
) -> tuple[list[float], list[NDArray[np.float64]]]:
    """``0.5 |r_i|^2 + cost_i`` of each component for the step ``previous -> current``, and the whitened ``r_i``."""
    residuals = [c.previous_block @ previous + c.current_block @ current for c in components]
    return [0.5 * float(r @ r) + c.cost for r, c in zip(residuals, components, strict=True)], residuals


def mixture_motion_error(
    components: tuple[MotionComponent, ...], this: gtsam.CustomFactor, values: gtsam.Values, H: list | None
) -> NDArray[np.float64]:
    """Max-mixture motion error (Olson & Agarwal 2013): the whitened residual of the likeliest component, (5,).

    The component with the smallest ``0.5 |r_i|^2 + cost_i`` at the current states is used; the fifth
    entry ``sqrt(2 (cost_i - min cost))`` (zero Jacobian) keeps the factor's error equal to that
    component's negative log-likelihood up to one constant, so the cost is continuous in the
    optimiser's eyes wherever the choice does not change.
    """
    costs, residuals = component_costs(components, values.atVector(this.keys()[0]), values.atVector(this.keys()[1]))
    choice = int(np.argmin(costs))
    best, best_residual = components[choice], residuals[choice]
    floor = min(c.cost for c in components)
    if H is not None:
        H[0] = np.vstack([best.previous_block, np.zeros((1, STATE_DIM))])
        H[1] = np.vstack([best.current_block, np.zeros((1, STATE_DIM))])
    return np.append(best_residual, np.sqrt(2.0 * (best.cost - floor)))


def manoeuvre_motion_factor(
    previous_key: int,
    current_key: int,
    dt_s: float,
    accel_sigma: float,
    probability_per_s: float,
    jump_sigma_mps: float,
) -> gtsam.CustomFactor:
    """Stop-and-go motion factor: CV, or CV with an abrupt velocity change, whichever explains the step better."""
    components = manoeuvre_components(round(dt_s, 9), accel_sigma, probability_per_s, jump_sigma_mps)
    error_fn = functools.partial(mixture_motion_error, components)
    return gtsam.CustomFactor(unit_noise(STATE_DIM + 1), [previous_key, current_key], error_fn)


class MixtureMotion:
    """Max-mixture motion factors of many steps as arrays (the batch smoother's stop-and-go model).

    Error and linearisation equal those of one :func:`manoeuvre_motion_factor` per step (tests/test_graph.py),
    without a Python callback per step.

    Parameters
    ----------
    previous_keys, current_keys : sequence of int
        State keys of each step's ends.
    components : sequence of tuple of MotionComponent
        Each step's components (:func:`manoeuvre_components`).
    """

    def __init__(self, previous_keys, current_keys, components) -> None:
        self.previous_keys = [int(k) for k in previous_keys]
        self.current_keys = [int(k) for k in current_keys]
        self.previous_blocks = np.array([[c.previous_block for c in pair] for pair in components])  # (S, C, 4, 4)
        self.current_blocks = np.array([[c.current_block for c in pair] for pair in components])
        self.costs = np.array([[c.cost for c in pair] for pair in components])  # (S, C)

    def chosen(self, values: gtsam.Values) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """The component chosen per step at ``values``.

        Returns
        -------
        choice : ndarray (S,) of int
            Index of the likeliest component of each step (0 steady, 1 manoeuvre).
        residuals : ndarray (S, 4)
            Its whitened residual [-].
        extra : ndarray (S,)
            Its constant cost above the step's cheapest component [-].
        """
        previous = np.array([values.atVector(k) for k in self.previous_keys])
        current = np.array([values.atVector(k) for k in self.current_keys])
        residuals = np.einsum("scij,sj->sci", self.previous_blocks, previous)
        residuals += np.einsum("scij,sj->sci", self.current_blocks, current)
        choice = np.argmin(0.5 * np.sum(residuals**2, axis=-1) + self.costs, axis=1)
        steps = np.arange(len(choice))
        extra = self.costs[steps, choice] - self.costs.min(axis=1)
        return choice, residuals[steps, choice], extra

    def error(self, values: gtsam.Values) -> float:
        """Sum over the steps of ``0.5 |r|^2 + cost - min cost`` of the chosen component [-]."""
        if not self.previous_keys:
            return 0.0
        _, residuals, extra = self.chosen(values)
        return float(0.5 * np.sum(residuals**2) + np.sum(extra))

    def add_linear(self, linear: gtsam.GaussianFactorGraph, values: gtsam.Values) -> None:
        """Append each step's linearisation (the chosen component's whitened Jacobians) to ``linear``."""
        if not self.previous_keys:
            return
        choice, residuals, _ = self.chosen(values)
        for step, component in enumerate(choice):
            linear.add(
                gtsam.JacobianFactor(
                    self.previous_keys[step], self.previous_blocks[step, component],
                    self.current_keys[step], self.current_blocks[step, component],
                    -residuals[step], unit_noise(STATE_DIM),
                )
            )  # fmt: skip
