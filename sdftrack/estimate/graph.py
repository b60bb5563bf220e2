"""Factor-graph fusion of every UAV's DFSs (GTSAM): an online fixed-lag smoother and a batch smoother.

Variables
    ``x<k>``: the emitter state ``[x, y, vx, vy]`` at epoch ``k`` (a Vector4) [m, m, m/s, m/s];
    ``o<k>``: the carrier offset [Hz] when the carrier is not known (one per epoch as a random
    walk, or one for the whole run when its walk intensity is zero);
    ``b<j>``: the DFS bias [Hz] of one UAV over one sensed NLOS stretch (constant over the
    stretch, or piecewise constant over blocks linked by a random walk).

Factors
    a Doppler factor per DFS (a :class:`gtsam.CustomFactor` on the project's one Doppler model,
    :func:`sdftrack.doppler.planar_doppler_and_jacobian`: value and analytic Jacobian), its sigma
    from sensing, wrapped in a robust M-estimator (Huber by default; non-convex ones warm-started
    from Huber); linear
    constant-velocity motion factors between consecutive epochs; random-walk factors of the offset
    and the biases; a prior on the first online state from the upstream estimates (after a
    multi-start fit), a prior on the offset and on every bias.

Solvers
    online: :class:`gtsam.IncrementalFixedLagSmoother` (iSAM2 over the last ``lag_s``), whose
    estimate at ``t`` uses only the DFSs up to ``t`` (restarted from the buffered epochs if an update
    is ill-posed); batch: Levenberg-Marquardt (driven from Python) over every factor of the whole
    record, from the online estimates, with the DFSs evaluated and linearised as arrays
    (:class:`BatchProblem`). Both report marginal covariances. Design, measurements and the defaults'
    reasons: docs/graph.md.
"""

from __future__ import annotations

import functools
from collections import deque
from dataclasses import dataclass, field

import gtsam
import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import planar_doppler_and_jacobian
from sdftrack.estimate.base import EpochInput, TrackingContext
from sdftrack.types import Estimate, Propagation, Track

STATE_DIM = 4
_IDENTITY4 = np.eye(STATE_DIM)
_ONE_BY_ONE = np.ones((1, 1))
_ZERO4 = np.zeros(STATE_DIM)
_EYE = {1: np.eye(1), STATE_DIM: np.eye(STATE_DIM)}
_ZEROS = {1: np.zeros(1), STATE_DIM: _ZERO4}
_UNIT_NOISE = {1: gtsam.noiseModel.Unit.Create(1), STATE_DIM: gtsam.noiseModel.Unit.Create(STATE_DIM)}
_UNIT_NOISE_5 = gtsam.noiseModel.Unit.Create(STATE_DIM + 1)

#: Robust losses by the name used in :class:`~sdftrack.scenario.schema.GraphSpec`.
M_ESTIMATORS = {
    "huber": gtsam.noiseModel.mEstimator.Huber,
    "cauchy": gtsam.noiseModel.mEstimator.Cauchy,
    "geman_mcclure": gtsam.noiseModel.mEstimator.GemanMcClure,
    "dcs": gtsam.noiseModel.mEstimator.DCS,
    "tukey": gtsam.noiseModel.mEstimator.Tukey,
}
#: Losses that are not convex: started from Huber (a graduated schedule of our own, since
#: GTSAM's GNC optimiser does not take Python custom factors), then switched.
NON_CONVEX_LOSSES = frozenset({"cauchy", "geman_mcclure", "dcs", "tukey"})
#: Threshold of the convex warm-start loss [sigmas].
WARM_START_HUBER_K = 1.345
#: Motion-factor sigmas that tie a stationary emitter's position and zero velocity [m, m/s].
STATIONARY_TIE_SIGMA = 1e-3
#: Levenberg-Marquardt stopping rule of the batch smoother: robust losses converge linearly (IRLS), and
#: stopping at a 0.1 % error decrease was as accurate on paper.yaml as 1e-5 at a third of the time.
BATCH_MAX_ITERATIONS = 50
BATCH_RELATIVE_TOLERANCE = 1e-3
#: Gauss-Newton iterations of the online smoother's first system, and their stopping step [m].
INIT_MAX_ITERATIONS = 10
INIT_STEP_TOLERANCE_M = 0.1
#: How many times more grid starts a blind search (no upstream estimate) uses [-].
BLIND_GRID_FACTOR = 4
#: Normalised innovations squared above this count as this much in the variance factor [-].
NIS_CLIP = 9.0
#: Propagation.NLOS as a plain int (an enum attribute lookup per DFS row costs more than the comparison).
_NLOS = int(Propagation.NLOS)
#: Above this scaled NIS the largest bias-free row may be a gross outlier: a manoeuvre is then tried only
#: when the next epoch alarms too (below it, at once) [-].
MANOEUVRE_OUTLIER_NIS = 25.0
#: A tried step keeps the manoeuvre component at least this long before the estimate decides [s].
MANOEUVRE_PROBATION_S = 3.0
#: Epochs without a bias-free DFS after which the steps of the stretch are tried as a manoeuvre [-].
MANOEUVRE_BLIND_EPOCHS = 3
#: Time constant of each UAV's running NIS level that scales its NIS for the manoeuvre alarm [s].
NIS_LEVEL_S = 10.0
#: A manoeuvre detected after a stretch with no bias-free DFS is looked for this many steps back at most [-].
MANOEUVRE_SEARCH_STEPS = 15
#: A UAV silent for longer than this many DFS intervals starts a new NLOS stretch when heard again.
STRETCH_GAP_INTERVALS = 5.0


def state_key(epoch_index: int) -> int:
    """GTSAM key of the emitter state at an epoch."""
    return gtsam.symbol("x", epoch_index)


def offset_key(index: int) -> int:
    """GTSAM key of a carrier-offset variable."""
    return gtsam.symbol("o", index)


def bias_key(index: int) -> int:
    """GTSAM key of an NLOS-bias variable."""
    return gtsam.symbol("b", index)


# --- models -----------------------------------------------------------------------


def constant_velocity_model(dt_s: float, accel_sigma: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Transition ``F`` and process covariance ``Q`` of the planar constant-velocity model.

    Parameters
    ----------
    dt_s : float
        Time step [s].
    accel_sigma : float
        sqrt of the white-acceleration spectral density q [m/s^1.5].

    Returns
    -------
    F, Q : ndarray (4, 4)
        For ``[x, y, vx, vy]``: ``Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]``.
    """
    transition = np.eye(STATE_DIM)
    transition[0, 2] = transition[1, 3] = dt_s
    q = accel_sigma**2
    process = np.zeros((STATE_DIM, STATE_DIM))
    process[0, 0] = process[1, 1] = q * dt_s**3 / 3
    process[0, 2] = process[2, 0] = process[1, 3] = process[3, 1] = q * dt_s**2 / 2
    process[2, 2] = process[3, 3] = q * dt_s
    return transition, process


@functools.lru_cache(maxsize=256)
def _prediction_model(dt_s: float, accel_sigma: float, stationary: bool) -> tuple[NDArray[np.float64], ...]:
    """``(F, Q)`` of one prediction step (cached: steps repeat); the stationary tie when ``stationary``."""
    if stationary:
        return _IDENTITY4, np.eye(STATE_DIM) * STATIONARY_TIE_SIGMA**2
    return constant_velocity_model(dt_s, accel_sigma)


@functools.lru_cache(maxsize=256)
def _whitened_motion(dt_s: float, accel_sigma: float, stationary: bool) -> tuple[NDArray[np.float64], ...]:
    """``(-W F, W)`` with ``W`` the inverse Cholesky factor of ``Q``: whitened motion Jacobians."""
    transition, process = _prediction_model(dt_s, accel_sigma, stationary)
    whitening = np.linalg.inv(np.linalg.cholesky(process))
    return -whitening @ transition, whitening


class DopplerRows:
    """DFS rows and the emitter states they observe, with a shared evaluation of the Doppler model.

    A factor asks for its row's prediction at the state held in ``values``; on a miss the
    project's Doppler model is evaluated for every row at once (reading every state this
    object knows from ``values``) and kept, so the factors linearised one after the other at
    the same values cost one vectorised model call instead of one each. A cached row is reused
    only when its own state is bit-identical to the one asked for, so results never go stale.

    Parameters
    ----------
    state_keys : sequence of int
        Keys of the emitter states observed (one for an epoch, all epochs for the batch).
    row_state : ndarray (n,) of int
        Index into ``state_keys`` of the state each row observes.
    uav_position_m, uav_velocity_mps : ndarray (n, 3)
        Reported UAV positions [m] and velocities [m/s].
    doppler_hz : ndarray (n,)
        Measured DFSs [Hz].
    carrier_hz : float
        Nominal carrier [Hz].
    emitter_altitude_m : float
        Height of the emitter's plane [m].
    """

    __slots__ = (
        "_cache",
        "carrier_hz",
        "doppler_hz",
        "emitter_altitude_m",
        "row_state",
        "state_keys",
        "uav_position_m",
        "uav_velocity_mps",
    )

    def __init__(
        self, state_keys, row_state, uav_position_m, uav_velocity_mps, doppler_hz, carrier_hz, emitter_altitude_m
    ) -> None:
        self.state_keys = [int(k) for k in state_keys]
        self.row_state = np.asarray(row_state, np.int64)
        self.uav_position_m = np.ascontiguousarray(uav_position_m, float).reshape(-1, 3)
        self.uav_velocity_mps = np.ascontiguousarray(uav_velocity_mps, float).reshape(-1, 3)
        self.doppler_hz = np.ascontiguousarray(doppler_hz, float)
        self.carrier_hz = float(carrier_hz)
        self.emitter_altitude_m = float(emitter_altitude_m)
        # (state tags, predicted (n,), jacobian (n, 4)), replaced as one tuple.
        self._cache: tuple[list[bytes], NDArray[np.float64], NDArray[np.float64]] | None = None

    @classmethod
    def concatenate(cls, parts: list[DopplerRows]) -> DopplerRows:
        """One object over the rows of several, for the batch solver."""
        keys = [k for p in parts for k in p.state_keys]
        offsets = np.cumsum([0] + [len(p.state_keys) for p in parts[:-1]])
        return cls(
            keys,
            np.concatenate([p.row_state + o for p, o in zip(parts, offsets, strict=True)]),
            np.concatenate([p.uav_position_m for p in parts]),
            np.concatenate([p.uav_velocity_mps for p in parts]),
            np.concatenate([p.doppler_hz for p in parts]),
            parts[0].carrier_hz,
            parts[0].emitter_altitude_m,
        )

    def __len__(self) -> int:
        return len(self.doppler_hz)

    def evaluate(self, values: gtsam.Values, row: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Predicted DFS of every row [Hz] and the (n, 4) Jacobian, at the states in ``values``.

        Both come from one pass of the model (:func:`~sdftrack.doppler.planar_doppler_and_jacobian`), so
        a factor linearised after its error was evaluated at the same values finds its Jacobian cached.
        """
        index = self.row_state[row]
        tag = values.atVector(self.state_keys[index]).tobytes()
        cached = self._cache
        if cached is not None and cached[0][index] == tag:
            return cached[1], cached[2]
        states = np.array([values.atVector(k) for k in self.state_keys])
        predicted, jacobian = planar_doppler_and_jacobian(
            states[self.row_state], self.uav_position_m, self.uav_velocity_mps, self.carrier_hz, self.emitter_altitude_m
        )
        self._cache = ([s.tobytes() for s in states], predicted, jacobian)
        return predicted, jacobian


# --- factor error functions -----------------------------------------------------------


def doppler_error(
    rows: DopplerRows,
    row: int,
    additive_keys: tuple[int, ...],
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    H: list[NDArray[np.float64]] | None,
) -> NDArray[np.float64]:
    """Error of one DFS: ``h(state, uav) + offset + bias - measured`` [Hz], shape (1,).

    Parameters
    ----------
    rows : DopplerRows
        The rows and states; ``row`` picks this factor's DFS, whose state is the factor's first key.
    row : int
        Row of this factor's DFS.
    additive_keys : tuple of int
        Keys of the scalar terms added to the DFS (carrier offset, NLOS bias) [Hz], in the
        factor's key order after the state.
    this, values, H
        As GTSAM calls a custom factor's error function; ``H`` is None unless Jacobians are wanted.
    """
    predicted, jacobian = rows.evaluate(values, row)
    error = predicted[row] - rows.doppler_hz[row]
    for key in additive_keys:
        error += values.atDouble(key)
    if H is not None:
        H[0] = jacobian[row : row + 1]
        for i in range(1, len(additive_keys) + 1):
            H[i] = _ONE_BY_ONE
    return np.array([error])


def doppler_factor(
    rows: DopplerRows, row: int, additive_keys: tuple[int, ...], noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """The Doppler factor of one DFS on ``[state, *additive_keys]``."""
    error_fn = functools.partial(doppler_error, rows, row, additive_keys)
    return gtsam.CustomFactor(noise, [rows.state_keys[rows.row_state[row]], *additive_keys], error_fn)


@functools.lru_cache(maxsize=1024)
def doppler_noise_model(sigma_hz: float, loss: str, threshold: float) -> gtsam.noiseModel.Base:
    """Noise model of one DFS: ``sigma_hz`` [Hz] wrapped in the named M-estimator (threshold in sigmas)."""
    base = gtsam.noiseModel.Isotropic.Sigma(1, sigma_hz)
    if loss == "none":
        return base
    return gtsam.noiseModel.Robust.Create(M_ESTIMATORS[loss].Create(threshold), base)


def motion_factor(
    previous_key: int, current_key: int, dt_s: float, accel_sigma: float, stationary: bool, jump_sigma_mps: float = 0.0
) -> gtsam.LinearContainerFactor:
    """Motion factor between consecutive states, residual ``x_k - F x_{k-1}`` whitened by ``Q``.

    Constant velocity with ``Q(dt, accel_sigma)``, or, for a stationary emitter, ``F = I`` with a
    tight tie (sigma :data:`STATIONARY_TIE_SIGMA`) so positions stay equal and velocities stay at
    their zero prior. The model is linear, so it is a :class:`gtsam.JacobianFactor` (pre-whitened
    by the Cholesky factor of ``Q``) in a :class:`gtsam.LinearContainerFactor` linearised at zero:
    exact at any values, and no Python call when GTSAM linearises it. ``jump_sigma_mps > 0`` gives the
    manoeuvre step of the stop-and-go model: ``Q`` plus :func:`velocity_jump_covariance`.
    """
    # Steps repeat (1 s), so the whitened Jacobians are cached per rounded step.
    if jump_sigma_mps > 0 and not stationary:
        component = manoeuvre_components(round(dt_s, 9), accel_sigma, 0.5, jump_sigma_mps)[1]
        previous_block, current_block = component.previous_block, component.current_block
    else:
        previous_block, current_block = _whitened_motion(round(dt_s, 9), accel_sigma, stationary)
    linear = gtsam.JacobianFactor(
        previous_key, previous_block, current_key, current_block, _ZERO4, _UNIT_NOISE[STATE_DIM]
    )
    zero = gtsam.Values()
    zero.insert(previous_key, _ZERO4)
    zero.insert(current_key, _ZERO4)
    return gtsam.LinearContainerFactor(linear, zero)


def velocity_jump_covariance(dt_s: float, jump_sigma_mps: float) -> NDArray[np.float64]:
    """Covariance that one abrupt velocity change adds to a CV step, for ``[x, y, vx, vy]``.

    A jump ``dv ~ N(0, jump_sigma^2 I)`` at a time uniform in the step moves the position by
    ``dv (dt - tau)``: ``J = jump_sigma^2 [[dt^2/3 I, dt/2 I], [dt/2 I, I]]``.

    Parameters
    ----------
    dt_s : float
        Time step [s].
    jump_sigma_mps : float
        Std of the velocity change per axis [m/s].
    """
    eye = np.eye(2)
    return jump_sigma_mps**2 * np.block([[dt_s**2 / 3 * eye, dt_s / 2 * eye], [dt_s / 2 * eye, eye]])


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


@functools.lru_cache(maxsize=256)
def manoeuvre_components(
    dt_s: float, accel_sigma: float, probability_per_s: float, jump_sigma_mps: float
) -> tuple[MotionComponent, MotionComponent]:
    """The steady (CV) and the manoeuvre (CV plus a velocity jump) components of one step.

    Parameters
    ----------
    dt_s : float
        Time step [s].
    accel_sigma : float
        CV process noise [m/s^1.5].
    probability_per_s : float
        Rate of abrupt velocity changes (start, stop, turn) [1/s]; the step's manoeuvre probability is
        ``1 - exp(-rate dt)``.
    jump_sigma_mps : float
        Std of the velocity change per axis [m/s].
    """
    transition, process = constant_velocity_model(dt_s, accel_sigma)
    jump = -np.expm1(-probability_per_s * dt_s)
    components = []
    for covariance, probability in (
        (process, 1.0 - jump),
        (process + velocity_jump_covariance(dt_s, jump_sigma_mps), jump),
    ):
        cholesky = np.linalg.cholesky(covariance)
        whitening = np.linalg.inv(cholesky)
        cost = float(np.sum(np.log(np.diag(cholesky))) - np.log(probability))
        components.append(MotionComponent(-whitening @ transition, whitening, cost))
    return components[0], components[1]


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
    return gtsam.CustomFactor(_UNIT_NOISE_5, [previous_key, current_key], error_fn)


# --- bookkeeping of epochs and their factors -------------------------------------------


def doppler_factors(rows: DopplerRows, sigma_hz, additive_keys, loss: str, threshold: float) -> list:
    """One Doppler factor per row of ``rows`` with the given robust loss."""
    return [
        doppler_factor(rows, row, extra, doppler_noise_model(float(sigma), loss, threshold))
        for row, (sigma, extra) in enumerate(zip(sigma_hz, additive_keys, strict=True))
    ]


def robust_loss_and_weight(
    distance: NDArray[np.float64], loss: str, threshold: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``rho`` and IRLS weight of the named M-estimator at whitened residuals ``distance`` [sigmas], vectorised.

    The formulas of GTSAM's :mod:`gtsam.noiseModel.mEstimator` (``loss`` and ``weight``; checked against
    them in tests/test_graph.py); ``none`` is the Gaussian ``u^2 / 2`` with weight 1.
    """
    u2 = distance**2
    k, k2 = threshold, threshold**2
    if loss == "none":
        return 0.5 * u2, np.ones_like(u2)
    if loss == "huber":
        small = distance <= k
        return np.where(small, 0.5 * u2, k * (distance - 0.5 * k)), np.where(small, 1.0, k / np.maximum(distance, k))
    if loss == "cauchy":
        return 0.5 * k2 * np.log1p(u2 / k2), k2 / (k2 + u2)
    if loss == "geman_mcclure":
        return 0.5 * k2 * u2 / (k2 + u2), k2 * k2 / (k2 + u2) ** 2
    if loss == "dcs":
        # The threshold of DCS is in squared sigmas.
        large = u2 > k
        rho = np.where(large, 0.5 * (3.0 * k * u2 - k2) / (k + u2), 0.5 * u2)
        return rho, np.where(large, (2.0 * k / (k + u2)) ** 2, 1.0)
    if loss == "tukey":
        inside = distance <= k
        cube = np.where(inside, (1.0 - u2 / k2) ** 3, 0.0)
        return k2 * (1.0 - cube) / 6.0, np.where(inside, (1.0 - u2 / k2) ** 2, 0.0)
    raise ValueError(f"unknown robust loss {loss!r}")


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

    def _chosen(self, values: gtsam.Values) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """Chosen component per step, its whitened residual (S, 4) and its cost above the cheapest constant (S,)."""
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
        _, residuals, extra = self._chosen(values)
        return float(0.5 * np.sum(residuals**2) + np.sum(extra))

    def add_linear(self, linear: gtsam.GaussianFactorGraph, values: gtsam.Values) -> None:
        """Append each step's linearisation (the chosen component's whitened Jacobians) to ``linear``."""
        if not self.previous_keys:
            return
        choice, residuals, _ = self._chosen(values)
        for step, component in enumerate(choice):
            linear.add(
                gtsam.JacobianFactor(
                    self.previous_keys[step], self.previous_blocks[step, component],
                    self.current_keys[step], self.current_blocks[step, component],
                    -residuals[step], _UNIT_NOISE[STATE_DIM],
                )
            )  # fmt: skip


class BatchProblem:
    """The batch smoother's problem: the factors of ``base`` plus every DFS of a record, the DFSs in numpy.

    It answers ``error(values)`` and ``linearize(values)`` as a :class:`gtsam.NonlinearFactorGraph` with one
    :func:`doppler_factor` per row would, but evaluates the model once for all rows and builds the linear
    Doppler factors from arrays, with no Python callback per row: the batch smoother's time was those
    callbacks. The rows that observe the same variables share one :class:`gtsam.JacobianFactor`.

    Parameters
    ----------
    base : gtsam.NonlinearFactorGraph
        Motion, offset, bias and prior factors.
    rows : DopplerRows
        Every DFS row of the record.
    sigma_hz : ndarray (n,)
        Assumed DFS std per row [Hz].
    additive_keys : list of tuple of int
        Offset and bias keys of each row (at most two).
    loss : str
        Robust loss (``none`` or a key of :data:`M_ESTIMATORS`).
    threshold : float
        Its threshold [sigmas].
    motion : MixtureMotion, optional
        Stop-and-go motion factors kept as arrays (then not in ``base``).
    """

    def __init__(
        self, base, rows: DopplerRows, sigma_hz, additive_keys, loss: str, threshold: float, motion=None
    ) -> None:
        self.base, self.rows, self.loss, self.threshold = base, rows, loss, threshold
        self.motion = motion
        self.sigma_hz = np.asarray(sigma_hz, float)
        self.extra_keys = sorted({k for keys in additive_keys for k in keys})
        slot = {k: i for i, k in enumerate(self.extra_keys)}
        # Index of each row's offset / bias value; the extra last slot holds zero.
        self.slots = np.full((len(rows), 2), len(self.extra_keys))
        groups: dict[tuple[int, ...], list[int]] = {}
        for row, keys in enumerate(additive_keys):
            self.slots[row, : len(keys)] = [slot[k] for k in keys]
            groups.setdefault((rows.state_keys[rows.row_state[row]], *keys), []).append(row)
        # Rows reordered group by group, so that each group is a slice of the reordered arrays.
        self.order = np.array([row for members in groups.values() for row in members], np.int64)
        bounds = np.cumsum([0] + [len(members) for members in groups.values()])
        self.groups = [(keys, slice(a, b)) for keys, a, b in zip(groups, bounds[:-1], bounds[1:], strict=True)]

    def _whitened(self, values: gtsam.Values) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Whitened residuals (n,) and the model's Jacobian (n, 4) at ``values``."""
        rows = self.rows
        states = np.array([values.atVector(k) for k in rows.state_keys])
        extra = np.array([values.atDouble(k) for k in self.extra_keys] + [0.0])
        predicted, jacobian = planar_doppler_and_jacobian(
            states[rows.row_state], rows.uav_position_m, rows.uav_velocity_mps, rows.carrier_hz, rows.emitter_altitude_m
        )
        # Summed in the order of doppler_error: model minus measurement, then offset, then bias.
        error = predicted - rows.doppler_hz + extra[self.slots[:, 0]] + extra[self.slots[:, 1]]
        return error / self.sigma_hz, jacobian

    def error(self, values: gtsam.Values) -> float:
        """Total cost: the base graph's error plus ``sum rho(u)`` of the DFSs [-]."""
        whitened, _ = self._whitened(values)
        rho, _ = robust_loss_and_weight(np.abs(whitened), self.loss, self.threshold)
        motion = self.motion.error(values) if self.motion is not None else 0.0
        return self.base.error(values) + motion + float(np.sum(rho))

    def linearize(self, values: gtsam.Values) -> gtsam.GaussianFactorGraph:
        """The linearised system at ``values``: rows whitened by sigma and scaled by the root of the robust weight."""
        whitened, jacobian = self._whitened(values)
        _, weight = robust_loss_and_weight(np.abs(whitened), self.loss, self.threshold)
        root = np.sqrt(weight)[self.order]
        scale = (root / self.sigma_hz[self.order])[:, None]
        state_block = jacobian[self.order] * scale
        rhs = -root * whitened[self.order]
        linear = self.base.linearize(values)
        if self.motion is not None:
            self.motion.add_linear(linear, values)
        for keys, rows in self.groups:
            blocks: list = [keys[0], state_block[rows]]
            for key in keys[1:]:
                blocks += [key, scale[rows]]
            linear.add(gtsam.JacobianFactor(*blocks, rhs[rows], _unit_noise(rows.stop - rows.start)))
        return linear


@functools.lru_cache(maxsize=64)
def _unit_noise(dim: int) -> gtsam.noiseModel.Unit:
    return gtsam.noiseModel.Unit.Create(dim)


@dataclass
class EpochRecord:
    """One epoch's variables and factors, kept for both solvers.

    Attributes
    ----------
    index : int
        Epoch number (the state key is ``x<index>``).
    time_s : float
        Epoch time [s].
    rows : DopplerRows
        The epoch's usable DFS rows.
    sigma_hz : ndarray (n,)
        Assumed DFS std per row [Hz].
    additive_keys : list of tuple of int
        Offset and bias keys added to each row's DFS.
    uav : ndarray (n,) of str
        UAV of each row.
    offset_key : int or None
        Carrier-offset key in use at this epoch.
    motion : gtsam factor or None
        Motion factor from the previous epoch (None at the first epoch).
    offset_link : gtsam factor or None
        Offset random-walk factor from the previous epoch.
    bias_factors : list
        Priors of the NLOS stretches opened here and random-walk factors of new bias blocks.
    new_keys : dict int -> str
        Variables created here and their kind (``state``, ``offset``, ``bias``).
    stamp_keys : list of int
        Keys to (re)stamp with this epoch's time in the fixed-lag smoother.
    """

    index: int
    time_s: float
    rows: DopplerRows
    sigma_hz: NDArray[np.float64]
    additive_keys: list[tuple[int, ...]]
    uav: NDArray[np.str_]
    offset_key: int | None
    motion: gtsam.NonlinearFactor | None
    offset_link: gtsam.NonlinearFactor | None
    bias_factors: list[gtsam.NonlinearFactor] = field(default_factory=list)
    new_keys: dict[int, str] = field(default_factory=dict)
    stamp_keys: list[int] = field(default_factory=list)
    bias_previous: dict[int, int] = field(default_factory=dict)
    biased: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, bool))

    def doppler_factors(self, loss: str, threshold: float) -> list[gtsam.CustomFactor]:
        """One Doppler factor per row with the given robust loss."""
        return doppler_factors(self.rows, self.sigma_hz, self.additive_keys, loss, threshold)


@dataclass
class _Stretch:
    key: int
    block_start_s: float
    last_time_s: float


class FactorBook:
    """Creates the variables and factors of every epoch as it arrives, for both solvers.

    Parameters
    ----------
    context : TrackingContext
    """

    def __init__(self, context: TrackingContext) -> None:
        self.context = context
        self.spec = context.spec.graph
        self.records: list[EpochRecord] = []
        self._stretches: dict[str, _Stretch] = {}
        self._bias_count = 0
        self._stretch_gap_s = STRETCH_GAP_INTERVALS * context.interval_s
        self.revised: list[EpochRecord] = []

    def add(self, epoch: EpochInput) -> EpochRecord:
        """Create the record of a new epoch (keys, link factors, bias stretches)."""
        context, spec = self.context, self.spec
        measurements = epoch.measurements
        usable = np.isfinite(measurements.doppler_hz) & np.isfinite(epoch.sigma_hz) & (epoch.sigma_hz > 0)
        usable &= np.all(np.isfinite(measurements.position_m), axis=1)
        usable &= np.all(np.isfinite(measurements.velocity_mps), axis=1)
        index = len(self.records)
        time_s = float(epoch.time_s)
        previous = self.records[-1] if self.records else None
        dt_s = time_s - previous.time_s if previous is not None else 0.0
        key = state_key(index)
        new_keys = {key: "state"}
        stamp_keys = [key]
        motion = None
        if previous is not None:
            motion = motion_factor(
                state_key(previous.index), key, max(dt_s, 1e-6), context.spec.accel_sigma, context.stationary
            )
        # Carrier offset: a per-epoch random walk, or one variable kept alive for the whole run.
        the_offset_key, offset_link = None, None
        if context.estimates_offset:
            walk = context.spec.carrier_offset_walk_hz_per_sqrt_s
            if walk > 0:
                the_offset_key = offset_key(index)
                new_keys[the_offset_key] = "offset"
                if previous is not None:
                    noise = gtsam.noiseModel.Isotropic.Sigma(1, walk * np.sqrt(max(dt_s, 1e-6)))
                    offset_link = gtsam.BetweenFactorDouble(previous.offset_key, the_offset_key, 0.0, noise)
            else:
                the_offset_key = offset_key(0)
                if previous is None:
                    new_keys[the_offset_key] = "offset"
            stamp_keys.append(the_offset_key)
        bias_factors: list[gtsam.NonlinearFactor] = []
        bias_previous: dict[int, int] = {}
        additive_keys: list[tuple[int, ...]] = []
        uav_ids = measurements.uav[usable]
        sensed = np.asarray(epoch.sensed_state)[usable]
        sigma_hz = np.asarray(epoch.sigma_hz, float)[usable].copy()
        for row, (uav, state) in enumerate(zip(uav_ids, sensed, strict=True)):
            extra = () if the_offset_key is None else (the_offset_key,)
            uav = str(uav)
            if spec.nlos_bias and state == _NLOS:
                stretch = self._stretch_for(uav, time_s, bias_factors, new_keys, bias_previous)
                extra = (*extra, stretch.key)
                sigma_hz[row] = self._white_sigma(sigma_hz[row])
            else:
                self._stretches.pop(uav, None)
            additive_keys.append(extra)
        # Stretches of silent UAVs close after a gap; open ones stay alive in the smoother.
        for uav in [u for u, s in self._stretches.items() if time_s - s.last_time_s > self._stretch_gap_s]:
            del self._stretches[uav]
        stamp_keys.extend(s.key for s in self._stretches.values())
        record = EpochRecord(
            index=index,
            time_s=time_s,
            rows=DopplerRows(
                [key],
                np.zeros(int(usable.sum()), np.int64),
                measurements.position_m[usable],
                measurements.velocity_mps[usable],
                measurements.doppler_hz[usable],
                context.carrier_hz,
                context.emitter_altitude_m,
            ),
            sigma_hz=sigma_hz,
            additive_keys=additive_keys,
            uav=uav_ids,
            offset_key=the_offset_key,
            motion=motion,
            offset_link=offset_link,
            bias_factors=bias_factors,
            new_keys=new_keys,
            stamp_keys=list(dict.fromkeys(stamp_keys)),
            bias_previous=bias_previous,
            biased=np.array([len(extra) > (the_offset_key is not None) for extra in additive_keys], bool),
        )
        self.records.append(record)
        return record

    def _stretch_for(self, uav, time_s, bias_factors, new_keys, bias_previous) -> _Stretch:
        spec = self.spec
        stretch = self._stretches.get(uav)
        if stretch is None or time_s - stretch.last_time_s > self._stretch_gap_s:
            stretch = _Stretch(self._new_bias_key(), time_s, time_s)
            new_keys[stretch.key] = "bias"
            prior = gtsam.noiseModel.Isotropic.Sigma(1, spec.nlos_bias_prior_hz)
            bias_factors.append(gtsam.PriorFactorDouble(stretch.key, 0.0, prior))
            self._stretches[uav] = stretch
            self._look_back(uav, stretch.key, time_s)
        elif spec.nlos_bias_walk_hz_per_sqrt_s > 0 and time_s - stretch.block_start_s >= spec.nlos_bias_block_s:
            # A new block of a slowly varying bias, tied to the previous block by a random walk.
            key = self._new_bias_key()
            sigma = spec.nlos_bias_walk_hz_per_sqrt_s * np.sqrt(time_s - stretch.block_start_s)
            noise = gtsam.noiseModel.Isotropic.Sigma(1, sigma)
            bias_factors.append(gtsam.BetweenFactorDouble(stretch.key, key, 0.0, noise))
            new_keys[key] = "bias"
            bias_previous[key] = stretch.key
            stretch = _Stretch(key, time_s, time_s)
            self._stretches[uav] = stretch
        stretch.last_time_s = time_s
        return stretch

    def _look_back(self, uav: str, key: int, time_s: float) -> None:
        """Give a new stretch's bias to the UAV's LOS-sensed DFSs of the last ``nlos_lookback_s``.

        Sensing reacts late (a median over past epochs, hysteresis, and no LOS reference at
        start-up), so the DFSs just before a stretch was sensed are likely NLOS already.
        """
        sigma = self._white_sigma(self.context.spec.noise.nlos_sigma_hz)
        for record in reversed(self.records):
            if time_s - record.time_s > self.spec.nlos_lookback_s:
                break
            rows = np.flatnonzero(record.uav == uav)
            if record.biased[rows].any():
                break  # the UAV's previous stretch
            for row in rows:
                record.additive_keys[row] = (*record.additive_keys[row], key)
                record.sigma_hz[row] = max(record.sigma_hz[row], sigma)
                record.biased[row] = True
            if len(rows):
                self.revised.append(record)

    def _white_sigma(self, sensed_sigma_hz: float) -> float:
        """DFS std of a row whose bias is a variable [Hz]: the configured one, else the sensed std.

        The sensed NLOS std is kept whole rather than split into bias and noise: when the biases are
        larger than sensing assumes, a split leaves the factors overconfident (measured in docs/graph.md).
        """
        return sensed_sigma_hz if self.spec.nlos_white_sigma_hz is None else self.spec.nlos_white_sigma_hz

    def pop_revised(self) -> list[EpochRecord]:
        """Records whose rows were re-assigned to a bias since the last call."""
        revised, self.revised = self.revised, []
        return list({id(r): r for r in revised}.values())

    def _new_bias_key(self) -> int:
        self._bias_count += 1
        return bias_key(self._bias_count - 1)


# --- initialisation --------------------------------------------------------------------


@dataclass(frozen=True)
class InitialFit:
    """Outcome of the multi-start fit of a constant-velocity track to the buffered DFSs.

    Attributes
    ----------
    state : ndarray (4,)
        ``[x, y, vx, vy]`` at the reference time [m, m, m/s, m/s].
    carrier_offset_hz : float
        Fitted constant carrier offset [Hz] (0 when not estimated).
    cost : float
        Robust (Huber) cost of the winner [-].
    position_std_m : float
        Worst-direction position std of the winner [m].
    candidate : str
        Name of the start the winner came from (an upstream estimate, ``grid`` or ``graph``).
    """

    state: NDArray[np.float64]
    carrier_offset_hz: float
    cost: float
    position_std_m: float
    candidate: str


def fit_constant_velocity_track(
    starts: NDArray[np.float64],
    time_from_reference_s: NDArray[np.float64],
    uav_position_m: NDArray[np.float64],
    uav_velocity_mps: NDArray[np.float64],
    doppler_hz: NDArray[np.float64],
    sigma_hz: NDArray[np.float64],
    context: TrackingContext,
    iterations: int = 12,
    huber_k: float = 2.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Robust Levenberg-Marquardt fit of a straight constant-velocity track from several starts at once.

    The track is ``p(t) = p + v t`` (``v = 0`` for a stationary emitter) around the reference
    time, plus a constant carrier offset when the context estimates one; it is fitted to DFS rows
    of several epochs with Huber weights, vectorised over the starts.

    Parameters
    ----------
    starts : ndarray (C, 4) or (C, 5)
        Start parameters ``[x, y, vx, vy(, offset)]`` at the reference time.
    time_from_reference_s : ndarray (n,)
        Time of each row minus the reference time [s].
    uav_position_m, uav_velocity_mps : ndarray (n, 3)
        UAV position [m] and velocity [m/s] of each row.
    doppler_hz, sigma_hz : ndarray (n,)
        Measured DFS and its assumed std [Hz].
    context : TrackingContext
    iterations : int
        LM iterations [-].
    huber_k : float
        Huber threshold [sigmas].

    Returns
    -------
    params : ndarray (C, 4 or 5)
        Fitted parameters per start.
    cost : ndarray (C,)
        Robust cost per start (sum of Huber rho of the normalised residuals) [-].
    position_std_m : ndarray (C,)
        Position std of each fit along its worst direction [m].
    """
    params = np.array(starts, float)
    n_start, n_param = params.shape
    free = np.ones(n_param, bool)
    if context.stationary:
        params[:, 2:4] = 0.0
        free[2:4] = False
    t = time_from_reference_s[None, :, None]

    def residuals(p):
        """Normalised residuals (C, n) and the model's Jacobian (C, n, 4) along the tracks ``p``."""
        states = np.concatenate(
            [p[:, None, 0:2] + t * p[:, None, 2:4], np.broadcast_to(p[:, None, 2:4], (n_start, t.shape[1], 2))], axis=-1
        )
        predicted, jacobian = planar_doppler_and_jacobian(
            states, uav_position_m, uav_velocity_mps, context.carrier_hz, context.emitter_altitude_m
        )
        if n_param > 4:
            predicted = predicted + p[:, 4:5]
        return (doppler_hz - predicted) / sigma_hz, jacobian

    def design_of(jacobian, r):
        # Chain rule to the track parameters: d/dv = d/dp * t + d/dv.
        columns = [jacobian[..., 0:2], jacobian[..., 0:2] * t + jacobian[..., 2:4]]
        if n_param > 4:
            columns.append(np.ones(r.shape + (1,)))
        return np.concatenate(columns, axis=-1)[..., free] / sigma_hz[None, :, None]

    def huber_cost(r):
        a = np.abs(r)
        return np.sum(np.where(a <= huber_k, 0.5 * r**2, huber_k * (a - 0.5 * huber_k)), axis=-1)

    r, jacobian = residuals(params)
    cost = huber_cost(r)
    damping = np.full(n_start, 1e-3)
    for _ in range(iterations):
        design = design_of(jacobian, r)
        weight = np.minimum(1.0, huber_k / np.maximum(np.abs(r), 1e-12))
        normal = np.einsum("cni,cn,cnj->cij", design, weight, design)
        gradient = np.einsum("cni,cn,cn->ci", design, weight, r)
        diagonal = np.einsum("cii->ci", normal)
        lhs = normal + (damping[:, None] * (diagonal + 1e-9))[:, :, None] * np.eye(free.sum())
        step = np.linalg.solve(lhs, gradient[..., None])[..., 0]
        trial = params.copy()
        trial[:, free] += step
        trial_r, trial_jacobian = residuals(trial)
        trial_cost = huber_cost(trial_r)
        better = trial_cost < cost
        params[better], jacobian[better], r[better], cost[better] = (
            trial[better],
            trial_jacobian[better],
            trial_r[better],
            trial_cost[better],
        )
        damping = np.where(better, damping * 0.3, damping * 10.0)
    # Spread of the fit: the worst-direction position std from the final normal matrix.
    design = design_of(jacobian, r)
    weight = np.minimum(1.0, huber_k / np.maximum(np.abs(r), 1e-12))
    normal = np.einsum("cni,cn,cnj->cij", design, weight, design) + 1e-12 * np.eye(free.sum())
    position_covariance = np.linalg.inv(normal)[:, 0:2, 0:2]
    position_std = np.sqrt(np.linalg.eigvalsh(position_covariance)[:, -1])
    return params, cost, position_std


# --- the batch solver ------------------------------------------------------------------


def _dimension(key: int) -> int:
    return STATE_DIM if gtsam.Symbol(key).chr() == ord("x") else 1


def levenberg_marquardt(
    graph: gtsam.NonlinearFactorGraph | BatchProblem,
    values: gtsam.Values,
    max_iterations: int = BATCH_MAX_ITERATIONS,
    relative_tolerance: float = BATCH_RELATIVE_TOLERANCE,
    initial_damping: float = 1e-5,
) -> tuple[gtsam.Values, int]:
    """Levenberg-Marquardt with ``lambda I`` damping, driven from Python.

    GTSAM's own ``LevenbergMarquardtOptimizer`` costs time super-linear in the number of Python
    custom factors in this wheel (2.2 s for one iteration over 2 400 of them, against 50 ms for
    the same linearise-solve-retract-evaluate steps called from here), so the loop is ours.

    Parameters
    ----------
    graph : gtsam.NonlinearFactorGraph or BatchProblem
        Anything with ``error(values)`` and ``linearize(values)``.
    values : gtsam.Values
        Initial values.
    max_iterations : int
        Most accepted steps [-].
    relative_tolerance : float
        Stop when an accepted step lowers the error by less than this fraction [-].
    initial_damping : float
        Starting lambda [-].

    Returns
    -------
    values : gtsam.Values
        The optimised values.
    iterations : int
        Accepted steps taken.
    """
    error = graph.error(values)
    damping = initial_damping
    keys = [(key, _dimension(key)) for key in values.keys()]  # noqa: SIM118 (Values is not iterable)
    iterations = 0
    for _ in range(max_iterations):
        linear = graph.linearize(values)
        while True:
            damped = linear.clone()
            root = np.sqrt(damping)
            for key, dim in keys:
                damped.add(gtsam.JacobianFactor(key, root * _EYE[dim], _ZEROS[dim], _UNIT_NOISE[dim]))
            trial = values.retract(damped.optimize())
            trial_error = graph.error(trial)
            if trial_error <= error:
                break
            damping *= 10.0
            if damping > 1e10:
                return values, iterations
        decrease = error - trial_error
        values, error = trial, trial_error
        damping = max(damping / 10.0, 1e-12)
        iterations += 1
        if decrease <= relative_tolerance * max(error, 1e-12):
            break
    return values, iterations


def _start_grid(points: NDArray[np.float64], count: int) -> NDArray[np.float64]:
    """About ``count`` start positions on a square grid covering ``points`` with a margin [m]."""
    if count <= 0 or len(points) == 0:
        return np.zeros((0, 2))
    centre = np.median(points, axis=0)
    half_width = np.clip(np.max(np.abs(points - centre)) + 1000.0, 1500.0, 8000.0)
    side = max(int(np.sqrt(count)), 2)
    axis = np.linspace(-half_width, half_width, side)
    grid_x, grid_y = np.meshgrid(axis, axis)
    return centre + np.column_stack([grid_x.ravel(), grid_y.ravel()])


# --- the online solver -------------------------------------------------------------


def relinearize_thresholds(spec) -> gtsam.ISAM2ThresholdMap:
    """Per-kind iSAM2 relinearisation thresholds from a :class:`~sdftrack.scenario.schema.GraphSpec`.

    The Doppler model is linear in the velocity, the offset and the bias, and curves on the scale
    of the emitter-UAV range in position, so positions tolerate metres before a relinearisation.
    """
    thresholds = gtsam.ISAM2ThresholdMap()
    position, velocity = spec.relinearize_position_m, spec.relinearize_velocity_mps
    thresholds.insert(("x", np.array([position, position, velocity, velocity])))
    thresholds.insert(("o", np.array([spec.relinearize_frequency_hz])))
    thresholds.insert(("b", np.array([spec.relinearize_frequency_hz])))
    return thresholds


class OnlineGraph:
    """iSAM2 fixed-lag smoother over the records of a :class:`FactorBook`.

    Parameters
    ----------
    context : TrackingContext
    """

    def __init__(self, context: TrackingContext) -> None:
        self.context = context
        self.spec = context.spec.graph
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(relinearize_thresholds(self.spec))
        params.relinearizeSkip = self.spec.relinearize_skip
        self.smoother = gtsam.IncrementalFixedLagSmoother(self.spec.lag_s, params)
        self.loss = self.spec.robust_loss
        self.threshold = self.spec.robust_threshold
        self.warm_start = self.loss in NON_CONVEX_LOSSES and self.spec.warm_start_s > 0
        self.entry_loss = "huber" if self.warm_start else self.loss
        self.entry_threshold = WARM_START_HUBER_K if self.warm_start else self.threshold
        self.initialised = False
        self.last_record: EpochRecord | None = None
        self._last_state: NDArray[np.float64] | None = None
        self._last_offset = 0.0
        # (time the Huber factors entered, record): due for the chosen loss ``warm_start_s`` later
        self._pending_switch: deque[tuple[float, EpochRecord]] = deque()
        # record index -> (iSAM2 indices of its Doppler factors, whether they carry the chosen loss)
        self._doppler_indices: dict[int, tuple[list[int], bool]] = {}
        self._window_epochs = int(np.ceil(self.spec.lag_s / context.interval_s)) + 2
        self._covariance: NDArray[np.float64] | None = None
        self._offset_variance = 0.0
        #: Innovation-based variance factor (EWMA of the LOS rows' clipped NIS over about ``lag_s``).
        self.variance_factor = 1.0
        self._stop_and_go = self.spec.manoeuvre_rate_per_s > 0 and not context.stationary
        # record index -> (iSAM2 index of its motion factor, manoeuvre component?, step [s]), and its time [s]
        self._motion_indices: dict[int, tuple[int, bool, float]] = {}
        self._motion_times: dict[int, float] = {}
        self._alarm_record: int | None = None
        self._quiet_record = -1
        self._alarm_tried = False
        self._blind_epochs = 0
        self._nis_level: dict[str, float] = {}
        self._group: list[int] = []
        #: Times [s] of the epochs whose step into them was tried as a manoeuvre (kept or not).
        self.manoeuvre_times_s: list[float] = []

    # The first update: the buffered records, the priors, and initial values from the fit.
    def initialise(
        self,
        records: list[EpochRecord],
        initial_values: gtsam.Values,
        priors: list[gtsam.NonlinearFactor],
    ) -> None:
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        stamps: dict[int, float] = {}
        entries = []
        for position, record in enumerate(records):
            factors: list[gtsam.NonlinearFactor] = []
            if position > 0:
                factors += [f for f in (record.motion, record.offset_link) if f is not None]
            for factor in record.bias_factors:
                factors.append(factor)
            for factor in factors:
                graph.add(factor)
            for key in record.new_keys:
                values.insert(
                    key,
                    initial_values.atVector(key) if record.new_keys[key] == "state" else initial_values.atDouble(key),
                )
            entries.append(self._add_doppler(graph, record))
            for key in record.stamp_keys:
                stamps[key] = self._stamp(record.time_s)
        for factor in priors:
            graph.add(factor)
        # Keys used here but created before the buffer: an open bias stretch, or the run's offset variable.
        for key in graph.keyVector():
            if values.exists(key):
                continue
            values.insert(key, initial_values.atDouble(key) if initial_values.exists(key) else 0.0)
            if gtsam.Symbol(key).chr() == ord("b"):
                noise = gtsam.noiseModel.Isotropic.Sigma(1, self.spec.nlos_bias_prior_hz)
                graph.add(gtsam.PriorFactorDouble(key, 0.0, noise))
        # The buffered factors all enter under Huber (the warm start of a non-convex loss).
        self._update(graph, values, stamps, entries, [], records[-1].time_s)
        # iSAM2 takes one Gauss-Newton step per update: iterate the first system to convergence.
        key = state_key(records[-1].index)
        self._converge(key)
        if self.warm_start:
            # The first system is solved to convergence anyway: finish its graduated schedule here (the
            # chosen loss from the Huber solution) rather than switch its factors warm_start_s later.
            graph = gtsam.NonlinearFactorGraph()
            entries, remove = [], []
            self._pending_switch.clear()
            for record in records:
                self._replace_doppler(graph, entries, remove, record, True)
            self._update(graph, gtsam.Values(), {}, entries, remove, records[-1].time_s)
            self._converge(key)
        self.initialised = True
        self.last_record = records[-1]
        self._refresh(records[-1])

    def _converge(self, key: int) -> None:
        """Update until the position of state ``key`` moves less than :data:`INIT_STEP_TOLERANCE_M`."""
        previous = self.smoother.calculateEstimateVector(key)
        for _ in range(INIT_MAX_ITERATIONS):
            self.smoother.update()
            current = self.smoother.calculateEstimateVector(key)
            if np.linalg.norm(current[:2] - previous[:2]) < INIT_STEP_TOLERANCE_M:
                break
            previous = current

    def _stamp(self, time_s: float) -> float:
        """Smoother timestamp of a variable last used at ``time_s`` [s].

        Stamps are floored to blocks of ``marginalise_every_s``: the smoother then marginalises a
        block of epochs at once, every that many seconds, instead of one epoch every step. Each
        marginalisation re-eliminates the whole window in one batch (every Doppler factor in it is
        linearised again), so this divides that cost by the block length; the window spans
        ``lag_s`` to ``lag_s + marginalise_every_s``.
        """
        block = self.spec.marginalise_every_s
        return float(np.floor(time_s / block + 1e-9) * block) if block > 0 else time_s

    def _add_doppler(self, graph: gtsam.NonlinearFactorGraph, record: EpochRecord, final: bool = False):
        """Append the record's Doppler factors (entry loss, or the chosen loss when ``final``)."""
        loss, threshold = (self.loss, self.threshold) if final else (self.entry_loss, self.entry_threshold)
        positions = []
        for factor in record.doppler_factors(loss, threshold):
            positions.append(graph.size())
            graph.add(factor)
        return record, positions, final or not self.warm_start

    def _update(self, graph, values, stamps, entries, remove, now_s: float) -> None:
        self.smoother.update(graph, values, stamps, remove)
        indices = self.smoother.getISAM2Result().getNewFactorsIndices()
        for record, positions, final in entries:
            # Where each record's Doppler factors sit in iSAM2, to switch or revise them later.
            self._doppler_indices[record.index] = ([indices[p] for p in positions], final)
            if not final and positions:
                self._pending_switch.append((now_s, record))
        for _ in range(self.spec.online_iterations - 1):
            self.smoother.update()

    def _replace_doppler(self, graph, entries, remove, record: EpochRecord, final: bool) -> None:
        """Swap a live record's Doppler factors for new ones (another loss, or revised rows)."""
        indices, _ = self._doppler_indices.pop(record.index, (None, None))
        if indices is None:
            return
        remove.extend(indices)
        entries.append(self._add_doppler(graph, record, final))

    def add(self, record: EpochRecord, revised: list[EpochRecord] = ()) -> None:
        """Add one new epoch and update the smoother; ``revised`` records had rows re-assigned to a bias."""
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        for factor in (record.offset_link, *record.bias_factors):
            if factor is not None:
                graph.add(factor)
        dt_s = record.time_s - self.last_record.time_s
        for key, kind in record.new_keys.items():
            if kind == "state":
                if self.context.stationary:
                    predicted = self._last_state
                else:
                    predicted = self._last_state.copy()
                    predicted[:2] += dt_s * predicted[2:4]
                values.insert(key, predicted)
            elif kind == "offset":
                values.insert(key, self._last_offset)
            else:
                previous = record.bias_previous.get(key)
                start = self.smoother.calculateEstimateDouble(previous) if previous is not None else 0.0
                values.insert(key, start)
        largest_nis = self._track_innovations(record, values.atVector(state_key(record.index)), dt_s)
        remove: list[int] = []
        # Records still well inside the window (older ones are being marginalised).
        live_after_s = record.time_s - self.spec.lag_s + self.context.interval_s
        switched: list[tuple[int, int, bool]] = []
        motion = record.motion
        if self._stop_and_go:
            switched, manoeuvre = self._manoeuvres(graph, remove, record, largest_nis, live_after_s)
            if manoeuvre:
                motion = self._step_factor(record.index, max(dt_s, 1e-6), True)
        motion_position = graph.size()
        graph.add(motion)
        entries = [self._add_doppler(graph, record)]
        stamps = dict.fromkeys(record.stamp_keys, self._stamp(record.time_s))
        for old in revised:
            if old.time_s > live_after_s and old.index != record.index:
                self._replace_doppler(graph, entries, remove, old, self._doppler_indices.get(old.index, (0, True))[1])
        # Graduated schedule: factors that have had warm_start_s under Huber move to the chosen loss.
        while self._pending_switch and record.time_s - self._pending_switch[0][0] >= self.spec.warm_start_s:
            _, old = self._pending_switch.popleft()
            if old.time_s > live_after_s and not self._doppler_indices.get(old.index, (0, True))[1]:
                self._replace_doppler(graph, entries, remove, old, True)
        self._update(graph, values, stamps, entries, remove, record.time_s)
        if self._stop_and_go:
            indices = self.smoother.getISAM2Result().getNewFactorsIndices()
            self._motion_indices[record.index] = (
                indices[motion_position],
                motion is not record.motion,
                max(dt_s, 1e-6),
            )
            self._motion_times[record.index] = record.time_s
            for index, position, manoeuvre in switched:
                self._motion_indices[index] = (indices[position], manoeuvre, self._motion_indices[index][2])
            for index in [i for i in self._motion_indices if i < record.index - self._window_epochs]:
                del self._motion_indices[index], self._motion_times[index]
        for index in [i for i in self._doppler_indices if i < record.index - self._window_epochs]:
            del self._doppler_indices[index]
        self.last_record = record
        self._refresh(record)

    def _manoeuvres(self, graph, remove: list[int], record: EpochRecord, largest_nis: float, live_after_s: float):
        """Switch motion factors between the steady and the manoeuvre component of the stop-and-go model.

        Max-mixture needs the choice made at the estimate, but iSAM2 linearises a factor where its
        variables were when last relinearised (metres off), so the choice is made here, at the current
        estimate, and a factor is swapped (removed and added again) when it changes:

        * *try*: when the largest scaled NIS of the rows without a bias (:meth:`_track_innovations`)
          exceeds ``manoeuvre_nis_threshold`` (and, above :data:`MANOEUVRE_OUTLIER_NIS`, again at the
          next epoch), the step into the first alarm takes the manoeuvre component. At the first
          bias-free rows after :data:`MANOEUVRE_BLIND_EPOCHS` without any, a jump inside the blind
          stretch would have gone unseen: its steps (and the one into the last quiet epoch) are tried
          as a group whatever the NIS, at most :data:`MANOEUVRE_SEARCH_STEPS`;
        * *keep or drop*: once a tried step is :data:`MANOEUVRE_PROBATION_S` old, it keeps the
          manoeuvre component while max-mixture prefers it at the current estimate (``0.5 |r|^2 + cost``
          lower); of a group, only the likeliest step stays a candidate.

        Returns ``(record index, position in graph, manoeuvre?)`` of the factors added, and whether the new
        epoch's own step takes the manoeuvre component.
        """
        switched = []

        def swap(index: int, manoeuvre: bool) -> None:
            factor_index, _, dt_s = self._motion_indices[index]
            remove.append(factor_index)
            switched.append((index, graph.size(), manoeuvre))
            graph.add(self._step_factor(index, dt_s, manoeuvre))

        decide_before_s = record.time_s - MANOEUVRE_PROBATION_S
        live = {
            i for i, (_, manoeuvre, _) in self._motion_indices.items()
            if manoeuvre and live_after_s < self._motion_times[i] <= decide_before_s
        }  # fmt: skip
        advantage = {i: self._manoeuvre_advantage(i) for i in live}
        # A group is decided at once, when its last step has had its probation.
        group = [i for i in self._group if i in self._motion_indices and self._motion_times[i] > live_after_s]
        best = None
        if group and all(i in live for i in group):
            best, self._group = max(group, key=advantage.get), []
        for index in live:
            if index in self._group:
                continue
            if (index in group and index != best) or advantage[index] <= 0:
                swap(index, False)
        alarm = largest_nis > self.spec.manoeuvre_nis_threshold
        seen = bool((~record.biased).any())
        blind_end = seen and self._blind_epochs >= MANOEUVRE_BLIND_EPOCHS
        self._blind_epochs = 0 if seen else self._blind_epochs + 1
        first = (record.index if self._alarm_record is None else self._alarm_record) if alarm or blind_end else None
        current = False
        # A gross outlier looks like a manoeuvre seen by one row for one epoch: only a repeat counts then.
        needed = 1 if largest_nis <= MANOEUVRE_OUTLIER_NIS or blind_end else 2
        if first is not None and not self._alarm_tried and record.index - first + 1 >= needed:
            self._alarm_tried = True
            # The jump happened after the last epoch whose bias-free rows were quiet: with such rows
            # all along that is the step into the first alarm; after a blind stretch, any step in it or
            # the step into the quiet epoch (one epoch barely shows a jump).
            start = self._quiet_record + (0 if blind_end else 1)
            steps = self._motion_indices
            onset = [
                i for i in range(max(start, first - MANOEUVRE_SEARCH_STEPS), first + 1)
                if i == record.index or (i in steps and not steps[i][1] and self._motion_times[i] > live_after_s)
            ]  # fmt: skip
            for index in onset:
                if index == record.index:
                    current = True
                    self.manoeuvre_times_s.append(record.time_s)
                else:
                    swap(index, True)
                    self.manoeuvre_times_s.append(self._motion_times[index])
            self._group = onset if len(onset) > 1 else []
        # The first epoch of the current run of alarms, and the last quiet one.
        self._alarm_record = first
        self._alarm_tried = self._alarm_tried and first is not None
        if largest_nis > 0 and not alarm:
            self._quiet_record = record.index
        return switched, current

    def _step_factor(self, index: int, dt_s: float, manoeuvre: bool) -> gtsam.LinearContainerFactor:
        """The linear motion factor of the step into record ``index``: steady or manoeuvre component."""
        jump = self.spec.manoeuvre_velocity_sigma_mps if manoeuvre else 0.0
        return motion_factor(state_key(index - 1), state_key(index), dt_s, self.context.spec.accel_sigma, False, jump)

    def _manoeuvre_advantage(self, index: int) -> float:
        """How much lower the manoeuvre component's cost is than the steady one's for the step into record
        ``index``, at the current estimate (``0.5 |r|^2 + cost`` of each) [-]."""
        components = manoeuvre_components(
            round(self._motion_indices[index][2], 9), self.context.spec.accel_sigma,
            self.spec.manoeuvre_rate_per_s, self.spec.manoeuvre_velocity_sigma_mps,
        )  # fmt: skip
        costs, _ = component_costs(
            components,
            self.smoother.calculateEstimateVector(state_key(index - 1)),
            self.smoother.calculateEstimateVector(state_key(index)),
        )
        return costs[0] - costs[1]

    def _track_innovations(self, record: EpochRecord, predicted: NDArray[np.float64], dt_s: float) -> float:
        """Update :attr:`variance_factor` from the normalised innovations of the rows without a bias.

        ``nis = (z - h(x_pred) - offset)^2 / (H P_pred H^T + sigma^2 + var(offset))`` with
        ``P_pred = F P F^T + Q``, clipped at :data:`NIS_CLIP` (gross outliers are the robust loss's
        business) and averaged over about ``lag_s``. The Doppler model is evaluated at the predicted
        state the new factors are then linearised at, so the shared evaluation is reused.
        """
        rows = record.rows
        plain = ~record.biased
        if self._covariance is None or not plain.any():
            return 0.0
        values = gtsam.Values()
        values.insert(state_key(record.index), predicted)
        model, jacobian = rows.evaluate(values, 0)
        transition, process = _prediction_model(round(dt_s, 9), self.context.spec.accel_sigma, self.context.stationary)
        predicted_covariance = transition @ self._covariance @ transition.T + process
        variance = np.einsum("ni,ij,nj->n", jacobian, predicted_covariance, jacobian) + record.sigma_hz**2
        innovation = rows.doppler_hz - model
        if record.offset_key is not None:
            innovation -= self._last_offset
        nis = (innovation**2 / (variance + self._offset_variance))[plain]
        weight = min(1.0, self.context.interval_s / self.spec.lag_s)
        clipped = np.minimum(nis, NIS_CLIP)
        if self.spec.covariance_inflation:
            self.variance_factor = (1 - weight) * self.variance_factor + weight * float(np.mean(clipped))
        # Each UAV's NIS against its own recent level, for the manoeuvre alarm: an OLOS UAV sensed LOS
        # (true std 0.8 Hz against the 0.4 Hz assumed) sits at about 4 and raised most false alarms.
        scaled = 0.0
        level_weight = self.context.interval_s / NIS_LEVEL_S
        for uav, value, bounded in zip(record.uav[plain], nis, clipped, strict=True):
            level = self._nis_level.get(uav, 1.0)
            scaled = max(scaled, float(value) / max(level, 1.0))
            self._nis_level[uav] = (1 - level_weight) * level + level_weight * float(bounded)
        return scaled

    def _refresh(self, record: EpochRecord) -> None:
        self._last_state = self.smoother.calculateEstimateVector(state_key(record.index))
        if record.offset_key is not None:
            self._last_offset = self.smoother.calculateEstimateDouble(record.offset_key)

    def estimate(self, record: EpochRecord) -> Estimate:
        """The current state estimate with its marginal covariance."""
        key = state_key(record.index)
        covariance = self.smoother.marginalCovariance(key)
        self._covariance = covariance
        offset, offset_std = float("nan"), float("nan")
        if record.offset_key is not None:
            offset = self._last_offset
            self._offset_variance = float(self.smoother.marginalCovariance(record.offset_key)[0, 0])
            offset_std = float(np.sqrt(self._offset_variance))
        # Reported (not used inside): the marginal scaled up when the innovations say it is optimistic.
        scale = max(1.0, self.variance_factor) if self.spec.covariance_inflation else 1.0
        return Estimate(record.time_s, self._last_state.copy(), covariance * scale, offset, offset_std * np.sqrt(scale))


# --- the estimator -------------------------------------------------------------------------


def _upstream_candidates(upstream: dict[str, Estimate]) -> list[tuple[str, Estimate]]:
    """Upstream estimates with a finite position, the fused means first."""
    order = ["weighted", "arithmetic"]
    names = (
        order
        + sorted(n for n in upstream if n.startswith("ekf:"))
        + sorted(n for n in upstream if n.startswith("windowed:"))
    )
    out = []
    for name in names:
        estimate = upstream.get(name)
        if estimate is not None and np.all(np.isfinite(estimate.position_m)):
            out.append((name, estimate))
    return out


class GraphFusion:
    """Factor-graph fusion of all UAVs: method ``graph`` (online) and ``smoother`` (batch).

    Parameters
    ----------
    context : TrackingContext
        Carrier, emitter altitude and the estimator settings (``context.spec.graph``).
    """

    def __init__(self, context: TrackingContext) -> None:
        self.context = context
        self.spec = context.spec.graph
        self.book = FactorBook(context)
        self.online = OnlineGraph(context)
        self.priors: list[gtsam.NonlinearFactor] = []
        self.init_fit: InitialFit | None = None
        self.init_record: EpochRecord | None = None
        self._online_estimates: dict[int, Estimate] = {}
        #: Times the online smoother was restarted after an ill-posed update [-].
        self.restarts = 0

    def step(self, epoch: EpochInput) -> dict[str, Estimate]:
        """Add one epoch; answer the online estimate ``{"graph": Estimate}`` once initialised."""
        record = self.book.add(epoch)
        if not self.online.initialised:
            if not self._try_initialise(epoch, record):
                return {}
        else:
            try:
                self.online.add(record, self.book.pop_revised())
            except RuntimeError:
                # iSAM2 found the system ill-posed (seen with the Gaussian loss and gross outliers): start
                # afresh from the buffered epochs rather than end the run.
                self.restarts += 1
                self.online = OnlineGraph(self.context)
                if not self._try_initialise(epoch, record):
                    return {}
        estimate = self.online.estimate(record)
        self._online_estimates[record.index] = estimate
        return {"graph": estimate}

    # -- initialisation
    def _buffer(self, now_s: float) -> list[EpochRecord]:
        return [r for r in self.book.records if now_s - r.time_s < self.spec.lag_s]

    def _try_initialise(self, epoch: EpochInput, record: EpochRecord) -> bool:
        """Initialise the online smoother on the buffered epochs once a multi-start fit is well determined."""
        candidates = _upstream_candidates(epoch.upstream)
        buffered = self._buffer(record.time_s)
        if len(buffered) < self.spec.init_min_epochs:
            return False
        region = None
        if not candidates:
            # No upstream fix at all (e.g. every per-UAV solver defeated by a carrier offset): after a
            # while, search blind on a grid round the UAVs.
            if len(self.book.records) < self.spec.init_blind_after_epochs:
                return False
            centre = np.mean([r.rows.uav_position_m[:, :2].mean(axis=0) for r in buffered if len(r.rows)], axis=0)
            radius = self.spec.init_search_radius_m
            region = centre + radius * np.array([[-1.0, -1.0], [1.0, 1.0]])
        fit = self._multi_start(candidates, buffered, record.time_s, region)
        if fit is None or fit.position_std_m > self.spec.init_max_position_std_m:
            return False
        previous = self.init_fit, self.init_record, self.priors
        self.init_fit = fit
        self.init_record = record
        self.priors = self._initial_priors(candidates, record, fit, blind=region is not None)
        values = self._track_values(fit, buffered, record.time_s)
        try:
            self.online.initialise(buffered, values, self.priors)
        except RuntimeError:
            # An ill-posed first system (iSAM2's IndeterminateLinearSystem): wait for more data.
            self.online = OnlineGraph(self.context)
            self.init_fit, self.init_record, self.priors = previous
            return False
        self.book.pop_revised()  # the first system already holds the revised rows
        return True

    def _multi_start(self, candidates, buffered: list[EpochRecord], now_s: float, region=None) -> InitialFit | None:
        """Fit a straight track to the buffered DFSs from every candidate and a grid around them (or over
        ``region``, corner points (2, 2) [m]); keep the best."""
        rows = [r for r in buffered if len(r.rows)]
        if not rows:
            return None
        time_rel = np.concatenate([np.full(len(r.rows), r.time_s - now_s) for r in rows])
        position = np.concatenate([r.rows.uav_position_m for r in rows])
        velocity = np.concatenate([r.rows.uav_velocity_mps for r in rows])
        doppler = np.concatenate([r.rows.doppler_hz for r in rows])
        sigma = np.concatenate([r.sigma_hz for r in rows])
        n_param = 5 if self.context.estimates_offset else 4
        starts, names = [], []
        for name, estimate in candidates:
            start = np.zeros(n_param)
            start[:2] = estimate.position_m
            velocity_guess = estimate.state[2:4]
            start[2:4] = velocity_guess if np.all(np.isfinite(velocity_guess)) else 0.0
            if n_param > 4 and np.isfinite(estimate.carrier_offset_hz):
                start[4] = estimate.carrier_offset_hz
            starts.append(start)
            names.append(name)
        # A grid over the region of the candidates: the upstream fixes may be km off, or mirrored.
        around = np.array([s[:2] for s in starts]) if region is None else region
        # A blind search covers a wider square: more starts keep the spacing near a few hundred metres.
        count = self.spec.init_grid_points * (BLIND_GRID_FACTOR if region is not None else 1)
        for point in _start_grid(around, count):
            start = np.zeros(n_param)
            start[:2] = point
            starts.append(start)
            names.append("grid")
        params, cost, position_std = fit_constant_velocity_track(
            np.array(starts), time_rel, position, velocity, doppler, sigma, self.context
        )
        best = int(np.argmin(cost))
        offset = float(params[best, 4]) if n_param > 4 else 0.0
        return InitialFit(params[best, :4].copy(), offset, float(cost[best]), float(position_std[best]), names[best])

    def _initial_priors(
        self, candidates, record: EpochRecord, fit: InitialFit, blind: bool = False
    ) -> list[gtsam.NonlinearFactor]:
        """Prior on the current state: the fused upstream position, its std the reported one plus the spread
        of the per-UAV fixes around it (floored); after a blind search, the fit with half the search radius."""
        named = dict(candidates)
        fused = named.get("weighted") or named.get("arithmetic")
        if fused is None:
            fused = Estimate(record.time_s, fit.state, np.full((4, 4), np.nan))
        per_uav = np.array([e.position_m for n, e in candidates if ":" in n]).reshape(-1, 2)
        spread = np.mean(np.sum((per_uav - fused.position_m) ** 2, axis=1)) / 2 if len(per_uav) > 1 else 0.0
        reported = np.trace(fused.covariance[:2, :2]) / 2
        variance = spread + (reported if np.isfinite(reported) else 0.0)
        position_std = max(np.sqrt(variance), self.spec.init_position_std_floor_m)
        if blind:
            position_std = max(position_std, 0.5 * self.spec.init_search_radius_m)
        speed_std = STATIONARY_TIE_SIGMA if self.context.stationary else self.context.spec.ekf.initial_speed_sigma_mps
        mean = np.array([*fused.position_m, 0.0, 0.0])
        sigmas = np.array([position_std, position_std, speed_std, speed_std])
        priors: list[gtsam.NonlinearFactor] = [
            gtsam.PriorFactorVector(state_key(record.index), mean, gtsam.noiseModel.Diagonal.Sigmas(sigmas))
        ]
        if record.offset_key is not None:
            noise = gtsam.noiseModel.Isotropic.Sigma(1, self.context.spec.carrier_offset_sigma_hz)
            priors.append(gtsam.PriorFactorDouble(record.offset_key, 0.0, noise))
        return priors

    def _track_values(self, fit: InitialFit, records: list[EpochRecord], now_s: float) -> gtsam.Values:
        """Initial values along the fitted straight track (biases at zero)."""
        values = gtsam.Values()
        for record in records:
            for key, kind in record.new_keys.items():
                if kind == "state":
                    dt = record.time_s - now_s
                    values.insert(key, np.array([*(fit.state[:2] + dt * fit.state[2:4]), *fit.state[2:4]]))
                elif kind == "offset":
                    values.insert(key, fit.carrier_offset_hz)
                else:
                    values.insert(key, 0.0)
            if record.offset_key is not None and not values.exists(record.offset_key):
                values.insert(record.offset_key, fit.carrier_offset_hz)
        return values

    # -- batch smoother
    def finish(self) -> dict[str, Track]:
        """Batch smoothing over the whole record: ``{"smoother": Track}`` (empty if never initialised)."""
        if self.init_fit is None:
            return {}
        return {"smoother": self.smooth()}

    def smooth(self) -> Track:
        """Levenberg-Marquardt over every factor, from the online estimates; marginals at every epoch."""
        records = self.book.records
        values = self._track_values(self.init_fit, records, self.init_record.time_s)
        for index, estimate in self._online_estimates.items():
            values.update(state_key(index), estimate.state)
            record = records[index]
            if record.offset_key is not None and record.new_keys.get(record.offset_key) == "offset":
                values.update(record.offset_key, estimate.carrier_offset_hz)
        base = gtsam.NonlinearFactorGraph()
        stop_and_go = self.spec.manoeuvre_rate_per_s > 0 and not self.context.stationary
        steps: tuple[list, list, list] = ([], [], [])
        for previous, record in zip([None, *records[:-1]], records, strict=True):
            motion = record.motion
            if stop_and_go and previous is not None:
                # Max-mixture motion: the batch relinearises every factor at every iteration, so the
                # choice of component is always made at the current estimate.
                steps[0].append(state_key(previous.index))
                steps[1].append(state_key(record.index))
                steps[2].append(
                    manoeuvre_components(
                        round(max(record.time_s - previous.time_s, 1e-6), 9), self.context.spec.accel_sigma,
                        self.spec.manoeuvre_rate_per_s, self.spec.manoeuvre_velocity_sigma_mps,
                    )
                )  # fmt: skip
                motion = None
            for factor in (motion, record.offset_link, *record.bias_factors):
                if factor is not None:
                    base.add(factor)
        mixture = MixtureMotion(*steps) if stop_and_go else None
        for factor in self.priors:
            base.add(factor)
        schedule = [(self.spec.robust_loss, self.spec.robust_threshold)]
        if self.spec.robust_loss in NON_CONVEX_LOSSES:
            schedule.insert(0, ("huber", WARM_START_HUBER_K))
        # One model evaluation over every row of the record per pass, and no Python callback per DFS.
        rows = DopplerRows.concatenate([r.rows for r in records])
        sigma = np.concatenate([r.sigma_hz for r in records])
        additive = [extra for r in records for extra in r.additive_keys]
        for loss, threshold in schedule:
            problem = BatchProblem(base, rows, sigma, additive, loss, threshold, mixture)
            values, _ = levenberg_marquardt(problem, values)
        return self._track_from(problem, values, records)

    def _track_from(self, problem: BatchProblem, values: gtsam.Values, records: list[EpochRecord]) -> Track:
        try:
            marginals = gtsam.Marginals(problem.linearize(values), values)
        except RuntimeError:
            marginals = None
        estimates = []
        for record in records:
            key = state_key(record.index)
            covariance = marginals.marginalCovariance(key) if marginals is not None else np.full((4, 4), np.nan)
            offset, offset_std = float("nan"), float("nan")
            if record.offset_key is not None:
                offset = values.atDouble(record.offset_key)
                if marginals is not None:
                    offset_std = float(np.sqrt(marginals.marginalCovariance(record.offset_key)[0, 0]))
            estimates.append(Estimate(record.time_s, values.atVector(key), covariance, offset, offset_std))
        return Track.from_estimates("smoother", estimates)
