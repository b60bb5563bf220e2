"""Per-UAV extended (or unscented) Kalman filter of the emitter from one UAV's DFSs.

Each UAV gets its own filter on the emitter's planar state ``[x, y, vx, vy]``
(plus the transmitter's carrier offset [Hz] when the carrier is not known, and a
Gauss-Markov NLOS DFS bias [Hz]), driven only by that UAV's DFSs through
:func:`sdftrack.doppler.planar_doppler_hz` and its analytic Jacobian. The filters
are initialised, and re-initialised after a divergence, from the classic windowed
SDF solver (``windowed:<uav>`` upstream).

The SDF geometry has a mirror ambiguity: a UAV flying straight sees exactly the
same Doppler curve from the emitter and from its mirror image about the UAV's
track. Every (re-)initialisation therefore starts both (each split into a few
tangential-velocity components); all are filtered in parallel, a hypothesis is
dropped once its accumulated log-likelihood falls ``EkfSpec.mirror_llr_threshold``
below the best one, and the most likely is reported meanwhile.

See ``docs/ekf.md`` for the model, the gate, the divergence tests and measured
accuracy and speed.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from sdftrack.doppler import (
    STATE_OFFSET,
    planar_doppler_and_jacobian,
    planar_doppler_hz,
    planar_doppler_jacobian,
)
from sdftrack.estimate.base import EpochInput, TrackingContext
from sdftrack.scenario.schema import EkfSpec
from sdftrack.types import Estimate, Propagation, Track

#: Prefix of the method names this module produces (``ekf:<uav id>``).
METHOD_PREFIX = "ekf"

_LOG_TWO_PI = math.log(2.0 * math.pi)
#: Log-likelihood margin below which hypotheses count as tied (the windowed side is reported) [nats].
_TIE_BREAK_NATS = 1e-6
#: ``Propagation.NLOS`` as a plain int: numpy compares an int array with it 3x faster than with the IntEnum.
_NLOS = int(Propagation.NLOS)
#: The velocity components span the prior over +- this many sigmas [-].
_VELOCITY_SPAN_SIGMAS = 2.0


# --- consistency statistics -------------------------------------------------------


def normalized_estimation_error_squared(
    state: ArrayLike, covariance: ArrayLike, true_state: ArrayLike
) -> NDArray[np.float64]:
    """NEES ``(x - x_true)^T P^-1 (x - x_true)`` per step [-].

    Parameters
    ----------
    state, true_state : array_like, shape (..., n)
        Estimated and true states (any consistent units, e.g. [m, m, m/s, m/s]).
    covariance : array_like, shape (..., n, n)
        Covariance of ``state``.

    Returns
    -------
    ndarray, shape (...)
        Chi-square distributed with ``n`` degrees of freedom for a consistent filter.
    """
    error = np.asarray(state, float) - np.asarray(true_state, float)
    solved = np.linalg.solve(np.asarray(covariance, float), error[..., None])[..., 0]
    return np.sum(error * solved, axis=-1)


def normalized_innovation_squared(innovation_hz: ArrayLike, innovation_variance_hz2: ArrayLike) -> NDArray[np.float64]:
    """NIS ``y^2 / S`` of scalar DFS innovations [-] (chi-square, 1 dof, when consistent).

    Parameters
    ----------
    innovation_hz : array_like
        Measured minus predicted DFS [Hz].
    innovation_variance_hz2 : array_like
        Predicted innovation variance ``H P H^T + R`` [Hz^2].
    """
    return np.asarray(innovation_hz, float) ** 2 / np.asarray(innovation_variance_hz2, float)


# --- state layout and motion model --------------------------------------------------


@dataclass(frozen=True)
class StateLayout:
    """Which components the filter state holds.

    A moving emitter has ``[x, y, vx, vy]``; a stationary one only ``[x, y]``
    (its velocities are held at exactly zero, with zero covariance). The carrier
    offset [Hz] follows when the carrier is unknown, then the NLOS DFS bias [Hz]
    (always the last component) when it is carried.

    Attributes
    ----------
    moving : bool
        Velocities are states (motion ``cv``).
    has_offset : bool
        The carrier offset is a state.
    has_nlos_bias : bool
        The DFS bias of the current NLOS stretch is a state.
    """

    moving: bool
    has_offset: bool
    has_nlos_bias: bool = False

    @property
    def kinematic_dim(self) -> int:
        return 4 if self.moving else 2

    @property
    def dim(self) -> int:
        return self.kinematic_dim + int(self.has_offset) + int(self.has_nlos_bias)

    @property
    def full_dim(self) -> int:
        """Length of the planar state of :mod:`sdftrack.doppler` (4, or 5 with the offset)."""
        return 4 + int(self.has_offset)

    @property
    def offset_index(self) -> int | None:
        return self.kinematic_dim if self.has_offset else None

    @property
    def nlos_bias_index(self) -> int | None:
        return self.dim - 1 if self.has_nlos_bias else None

    @property
    def full_index(self) -> NDArray[np.intp]:
        """Index in the planar state of :mod:`sdftrack.doppler` of each filter component but the NLOS bias."""
        kinematic = [0, 1, 2, 3] if self.moving else [0, 1]
        return np.array(kinematic + ([STATE_OFFSET] if self.has_offset else []), dtype=np.intp)

    def to_full(self, state: NDArray[np.float64]) -> NDArray[np.float64]:
        """Planar state(s) ``(..., 4|5)`` for :func:`planar_doppler_hz` (zero velocity when stationary)."""
        if self.moving:
            # The NLOS bias, when carried, is the last component: a view without it.
            return state[..., :-1] if self.has_nlos_bias else state
        full = np.zeros(state.shape[:-1] + (self.full_dim,))
        full[..., self.full_index] = state[..., : len(self.full_index)]
        return full

    def estimate(self, time_s: float, state: NDArray[np.float64], covariance: NDArray[np.float64]) -> Estimate:
        """The :class:`Estimate` of a filter state: kinematics [m, m/s] and carrier offset [Hz]."""
        if self.moving:
            full_state, full_covariance = state[:4].copy(), covariance[:4, :4].copy()
        else:
            full_state, full_covariance = np.zeros(4), np.zeros((4, 4))
            full_state[:2], full_covariance[:2, :2] = state[:2], covariance[:2, :2]
        if self.has_offset:
            i = self.offset_index
            offset, offset_std = float(state[i]), math.sqrt(max(float(covariance[i, i]), 0.0))
        else:
            offset, offset_std = math.nan, math.nan
        return Estimate(time_s, full_state, full_covariance, offset, offset_std)


class MotionModel:
    """Transition ``F`` and process noise ``Q`` of the filter state, cached per time step.

    Nearly-constant velocity: white acceleration of spectral density
    ``q = accel_sigma^2`` per axis, discretised exactly over the step ``dt``:
    ``Q_axis = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]``. A stationary emitter has
    ``F = I`` and no process noise on its position. The carrier offset is a
    random walk: variance ``offset_walk^2 dt`` per step. The NLOS DFS bias (when
    carried) is a first-order Gauss-Markov process of correlation time
    ``nlos_bias_correlation_s``.

    Parameters
    ----------
    layout : StateLayout
    accel_sigma : float
        sqrt of the white-acceleration spectral density [m/s^1.5].
    offset_walk_hz_per_sqrt_s : float
        Random-walk intensity of the carrier offset [Hz/sqrt(s)].
    nlos_bias_sigma_hz, nlos_bias_correlation_s : float
        Stationary std [Hz] and correlation time [s] of the NLOS DFS bias.
    """

    _CACHE_SIZE = 64

    def __init__(
        self,
        layout: StateLayout,
        accel_sigma: float,
        offset_walk_hz_per_sqrt_s: float,
        nlos_bias_sigma_hz: float = 0.0,
        nlos_bias_correlation_s: float = 30.0,
    ) -> None:
        self.layout = layout
        self.spectral_density = accel_sigma**2
        self.offset_walk_variance = offset_walk_hz_per_sqrt_s**2
        self.nlos_bias_variance = nlos_bias_sigma_hz**2
        self.nlos_bias_correlation_s = nlos_bias_correlation_s
        self._cache: dict[float, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        # The last step asked for and its matrices: consecutive calls (every hypothesis of a UAV) share it.
        self._last: tuple[float, tuple[NDArray[np.float64], NDArray[np.float64]]] = (math.nan, (None, None))

    def matrices(self, dt_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(F, Q)`` for a step of ``dt_s`` [s]; the arrays are shared: do not modify them."""
        last_dt_s, last = self._last
        if dt_s == last_dt_s:
            return last
        key = round(dt_s, 9)
        cached = self._cache.get(key)
        if cached is None:
            if len(self._cache) >= self._CACHE_SIZE:
                self._cache.clear()
            cached = self._cache[key] = self._build(key)
        self._last = (dt_s, cached)
        return cached

    def _build(self, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        n = self.layout.dim
        transition, noise = np.eye(n), np.zeros((n, n))
        if self.layout.moving:
            q = self.spectral_density
            for position, velocity in ((0, 2), (1, 3)):
                transition[position, velocity] = dt
                noise[position, position] = q * dt**3 / 3
                noise[position, velocity] = noise[velocity, position] = q * dt**2 / 2
                noise[velocity, velocity] = q * dt
        if self.layout.has_offset:
            i = self.layout.offset_index
            noise[i, i] = self.offset_walk_variance * dt
        if self.layout.has_nlos_bias:
            # First-order Gauss-Markov: decays towards zero, stationary variance nlos_bias_sigma^2.
            i = self.layout.nlos_bias_index
            decay = math.exp(-dt / self.nlos_bias_correlation_s)
            transition[i, i] = decay
            noise[i, i] = self.nlos_bias_variance * (1.0 - decay * decay)
        transition.flags.writeable = False
        noise.flags.writeable = False
        return transition, noise


# --- one filter (one hypothesis) ------------------------------------------------------


@dataclass(frozen=True)
class FilterConfig:
    """What every filter of a bank shares.

    Attributes
    ----------
    layout : StateLayout
    motion : MotionModel
    carrier_hz : float
        Nominal carrier f0 [Hz].
    emitter_altitude_m : float
        Height of the emitter's plane [m].
    gate_nis : float
        Chi-square gate on the NIS (``chi2.ppf(gate_probability, 1)``) [-].
    outlier_inflation : float
        Variance factor on a gated DFS [-].
    ukf_alpha : float
        Sigma-point spread of the UKF variant [-].
    """

    layout: StateLayout
    motion: MotionModel
    carrier_hz: float
    emitter_altitude_m: float
    gate_nis: float
    outlier_inflation: float
    ukf_alpha: float = 1.0
    nlos_bias_sigma_hz: float = 0.0

    @classmethod
    def from_context(cls, context: TrackingContext) -> FilterConfig:
        spec = context.spec
        ekf = spec.ekf
        layout = StateLayout(
            moving=not context.stationary,
            has_offset=context.estimates_offset,
            has_nlos_bias=ekf.nlos_bias_sigma_hz > 0,
        )
        return cls(
            layout=layout,
            motion=MotionModel(
                layout,
                spec.accel_sigma,
                spec.carrier_offset_walk_hz_per_sqrt_s,
                ekf.nlos_bias_sigma_hz,
                ekf.nlos_bias_correlation_s,
            ),
            carrier_hz=context.carrier_hz,
            emitter_altitude_m=context.emitter_altitude_m,
            gate_nis=float(chi2.ppf(ekf.gate_probability, 1)),
            outlier_inflation=ekf.outlier_inflation,
            ukf_alpha=ekf.ukf_alpha,
            nlos_bias_sigma_hz=ekf.nlos_bias_sigma_hz,
        )

    def doppler_hz(
        self, points: NDArray[np.float64], uav_position_m, uav_velocity_mps, nlos: ArrayLike = False
    ) -> NDArray[np.float64]:
        """``h`` at filter states ``(..., dim)`` [Hz]; ``nlos`` (per point) adds the NLOS bias state."""
        values = planar_doppler_hz(
            self.layout.to_full(points), uav_position_m, uav_velocity_mps, self.carrier_hz, self.emitter_altitude_m
        )
        if self.layout.has_nlos_bias:
            values = values + points[..., -1] * nlos
        return values

    def doppler_jacobian(
        self, points: NDArray[np.float64], uav_position_m, uav_velocity_mps, nlos: ArrayLike = False
    ) -> NDArray[np.float64]:
        """``dh/dx`` at filter states ``(..., dim)`` w.r.t. the filter components [Hz per unit]."""
        full = planar_doppler_jacobian(
            self.layout.to_full(points), uav_position_m, uav_velocity_mps, self.carrier_hz, self.emitter_altitude_m
        )
        return self._filter_jacobian(full, points.shape, nlos)

    def doppler_and_jacobian(
        self, points: NDArray[np.float64], uav_position_m, uav_velocity_mps, nlos: ArrayLike = False
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`doppler_hz` [Hz] and :meth:`doppler_jacobian` [Hz per unit] from one pass of the model.

        One call of :func:`sdftrack.doppler.planar_doppler_and_jacobian` instead of two: on the
        bank's few points numpy's per-call overhead, not the arithmetic, sets the cost.
        """
        values, full = planar_doppler_and_jacobian(
            self.layout.to_full(points), uav_position_m, uav_velocity_mps, self.carrier_hz, self.emitter_altitude_m
        )
        if self.layout.has_nlos_bias:
            values = values + points[..., -1] * nlos
        return values, self._filter_jacobian(full, points.shape, nlos)

    def _filter_jacobian(
        self, full: NDArray[np.float64], shape: tuple[int, ...], nlos: ArrayLike
    ) -> NDArray[np.float64]:
        """The Jacobian w.r.t. the planar state of :mod:`sdftrack.doppler` mapped onto the filter components."""
        layout = self.layout
        if layout.moving and not layout.has_nlos_bias:
            return full
        jacobian = np.empty(shape)
        if layout.moving:
            jacobian[..., :-1] = full
        else:
            jacobian[..., : len(layout.full_index)] = full[..., layout.full_index]
        if layout.has_nlos_bias:
            jacobian[..., -1] = nlos
        return jacobian


class UpdateRecord(NamedTuple):
    """What one DFS update did (immutable).

    A named tuple rather than a frozen dataclass: one is built per hypothesis and DFS, and a
    frozen dataclass takes four times as long to build.

    Attributes
    ----------
    time_s : float
        DFS time [s].
    innovation_hz : float
        Measured minus predicted DFS [Hz].
    innovation_variance_hz2 : float
        ``H P H^T + R`` with the nominal ``R = sigma^2`` [Hz^2].
    nis : float
        ``innovation^2 / innovation_variance`` with the nominal R [-].
    gated : bool
        The DFS fell outside the chi-square gate and was down-weighted.
    log_likelihood : float
        Log density of the innovation under the R actually used [-].
    """

    time_s: float
    innovation_hz: float
    innovation_variance_hz2: float
    nis: float
    gated: bool
    log_likelihood: float


def _return_precomputed(_state, value):
    """``HJacobian``/``Hx`` for filterpy that hands back what the bank computed in one batched call."""
    return value


def _next_precomputed(_sigma_point, values):
    """UKF ``hx``: filterpy visits the sigma points in order, so hand back the batched values in turn."""
    return next(values)


def _linear_transition(state, _dt, transition_matrix):
    return transition_matrix @ state


class _GatedFilter:
    """Shared parts of the EKF and UKF hypotheses: time, prediction bookkeeping and the gate."""

    def __init__(self, config: FilterConfig, time_s: float) -> None:
        self.config = config
        self.time_s = float(time_s)

    def _gate(self, innovation_hz: float, predicted_variance_hz2: float, sigma_hz: float) -> tuple[float, UpdateRecord]:
        """Nominal ``R = sigma^2``; inflated by ``outlier_inflation`` when the NIS is beyond the gate."""
        nominal_r = sigma_hz * sigma_hz
        nominal_s = predicted_variance_hz2 + nominal_r
        nis = innovation_hz * innovation_hz / nominal_s
        gated = nis > self.config.gate_nis
        used_r = nominal_r * self.config.outlier_inflation if gated else nominal_r
        used_s = predicted_variance_hz2 + used_r
        log_likelihood = -0.5 * (_LOG_TWO_PI + math.log(used_s) + innovation_hz * innovation_hz / used_s)
        return used_r, UpdateRecord(self.time_s, innovation_hz, nominal_s, nis, gated, log_likelihood)

    def predicted(self, time_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """State and covariance predicted to ``time_s`` without changing the filter."""
        transition, noise = self.config.motion.matrices(max(time_s - self.time_s, 0.0))
        return transition @ self.state, transition @ self.covariance @ transition.T + noise

    def estimate(self, time_s: float | None = None) -> Estimate:
        """The filter's :class:`Estimate` now, or predicted to ``time_s``."""
        if time_s is None or time_s <= self.time_s:
            return self.config.layout.estimate(self.time_s, self.state, self.covariance)
        state, covariance = self.predicted(time_s)
        return self.config.layout.estimate(time_s, state, covariance)

    def assimilate(
        self,
        time_s: float,
        doppler_hz: float,
        sigma_hz: float,
        uav_position_m: ArrayLike,
        uav_velocity_mps: ArrayLike,
        nlos: bool = False,
    ) -> UpdateRecord:
        """Predict to ``time_s`` and update with one DFS (the model evaluated for this filter alone).

        Parameters
        ----------
        time_s : float
            DFS time [s], not before the filter's time.
        doppler_hz, sigma_hz : float
            Measured DFS and its assumed standard deviation [Hz].
        uav_position_m, uav_velocity_mps : array_like (3,)
            UAV position [m] and velocity [m/s].
        nlos : bool
            The DFS was sensed NLOS: it carries the NLOS bias state (when the layout has one).
        """
        self.predict(time_s)
        if self.needs_jacobian:
            # One filter alone: the EKF's single point as a 1-D state (cheaper in numpy than a 1-row batch).
            value, jacobian = self.config.doppler_and_jacobian(self.state, uav_position_m, uav_velocity_mps, nlos)
            return self.update(float(doppler_hz), sigma_hz, float(value), jacobian[None, :])
        values = self.config.doppler_hz(self.measurement_points(), uav_position_m, uav_velocity_mps, nlos)
        return self.update(doppler_hz, sigma_hz, values)

    def reset_nlos_bias(self) -> None:
        """A new NLOS stretch starts: its bias is a fresh draw, independent of the rest of the state."""
        i = self.config.layout.nlos_bias_index
        if i is None:
            return
        covariance = self.covariance.copy()
        covariance[i, :] = covariance[:, i] = 0.0
        covariance[i, i] = self.config.nlos_bias_sigma_hz**2
        state = self.state.copy()
        state[i] = 0.0
        self._set(state, covariance)


class DopplerEkf(_GatedFilter):
    """One extended Kalman filter (one hypothesis) on one UAV's DFSs, wrapping filterpy.

    filterpy's :class:`~filterpy.kalman.ExtendedKalmanFilter` does the predict and the
    Joseph-form update; this class owns it, sets all of it here and per step
    (``F``, ``Q`` from the cached :class:`MotionModel`), and gates each DFS first.

    Parameters
    ----------
    config : FilterConfig
    state : array_like (dim,)
        Initial filter state (layout ``config.layout``) [m, m, m/s, m/s, Hz].
    covariance : array_like (dim, dim)
        Initial covariance.
    time_s : float
        Time of the initial state [s].
    """

    needs_jacobian = True

    def __init__(self, config: FilterConfig, state: ArrayLike, covariance: ArrayLike, time_s: float) -> None:
        super().__init__(config, time_s)
        n = config.layout.dim
        kf = ExtendedKalmanFilter(dim_x=n, dim_z=1)
        kf.x = np.array(state, float).reshape(n)
        kf.P = np.array(covariance, float).reshape(n, n)
        kf.F, kf.Q = config.motion.matrices(0.0)
        self._kf = kf
        # Reused for filterpy's R (it does not keep R): one array build per DFS saved.
        self._r = np.zeros((1, 1))

    @property
    def state(self) -> NDArray[np.float64]:
        return self._kf.x

    @property
    def covariance(self) -> NDArray[np.float64]:
        return self._kf.P

    def predict(self, time_s: float) -> None:
        """Propagate to ``time_s`` [s] with the step's cached ``F`` and ``Q``."""
        dt = time_s - self.time_s
        if dt > 0:
            kf = self._kf
            kf.F, kf.Q = self.config.motion.matrices(dt)
            kf.predict()
            self.time_s = float(time_s)

    def measurement_points(self) -> NDArray[np.float64]:
        """Where ``h`` and its Jacobian are needed: the prior mean, shape (1, dim)."""
        return self._kf.x[None, :]

    def update(
        self,
        doppler_hz: float,
        sigma_hz: float,
        predicted_hz: float,
        jacobian: NDArray[np.float64],
        predicted_variance_hz2: float | None = None,
    ) -> UpdateRecord:
        """Gate and assimilate one DFS.

        Parameters
        ----------
        doppler_hz, sigma_hz : float
            Measured DFS and its standard deviation [Hz].
        predicted_hz : float
            ``h`` at :meth:`measurement_points` [Hz].
        jacobian : ndarray (1, dim)
            ``dh/dx`` there, handed to filterpy as its ``H`` as it is.
        predicted_variance_hz2 : float, optional
            ``H P H^T`` [Hz^2] when the caller has it (the bank computes it for all hypotheses in one call).
        """
        kf = self._kf
        if predicted_variance_hz2 is None:
            h = jacobian[0]
            predicted_variance_hz2 = float(h.dot(kf.P.dot(h)))  # .dot: less call overhead than @
        used_r, record = self._gate(doppler_hz - predicted_hz, predicted_variance_hz2, sigma_hz)
        r = self._r
        r[0, 0] = used_r
        # z as a float: filterpy's scalar path for dim_z = 1 costs less than its test of an array.
        kf.update(doppler_hz, _return_precomputed, _return_precomputed, R=r, args=(jacobian,), hx_args=(predicted_hz,))
        return record

    def _set(self, state: NDArray[np.float64], covariance: NDArray[np.float64]) -> None:
        self._kf.x, self._kf.P = state, covariance


class DopplerUkf(_GatedFilter):
    """One unscented Kalman filter (one hypothesis), wrapping filterpy's UKF.

    Same interface as :class:`DopplerEkf`; the measurement is evaluated at the
    Merwe scaled sigma points (alpha ``config.ukf_alpha``, beta 2, kappa 0).
    """

    needs_jacobian = False

    def __init__(self, config: FilterConfig, state: ArrayLike, covariance: ArrayLike, time_s: float) -> None:
        super().__init__(config, time_s)
        n = config.layout.dim
        points = MerweScaledSigmaPoints(n, alpha=config.ukf_alpha, beta=2.0, kappa=0.0)
        kf = UnscentedKalmanFilter(dim_x=n, dim_z=1, dt=1.0, hx=_next_precomputed, fx=_linear_transition, points=points)
        kf.x = np.array(state, float).reshape(n)
        kf.P = np.array(covariance, float).reshape(n, n)
        self._kf = kf

    @property
    def state(self) -> NDArray[np.float64]:
        return self._kf.x

    @property
    def covariance(self) -> NDArray[np.float64]:
        return self._kf.P

    def predict(self, time_s: float) -> None:
        """Propagate the sigma points to ``time_s`` [s] (also redraws them when ``dt = 0``)."""
        dt = max(time_s - self.time_s, 0.0)
        transition, noise = self.config.motion.matrices(dt)
        self._kf.Q = noise
        self._kf.predict(dt=dt, transition_matrix=transition)
        self.time_s = max(float(time_s), self.time_s)

    def measurement_points(self) -> NDArray[np.float64]:
        """The prior's sigma points, shape (2 dim + 1, dim)."""
        return self._kf.sigmas_f

    def update(
        self,
        doppler_hz: float,
        sigma_hz: float,
        predicted_hz: NDArray[np.float64],
        jacobian: NDArray[np.float64] | None = None,
        predicted_variance_hz2: float | None = None,
    ) -> UpdateRecord:
        """Gate and assimilate one DFS; ``predicted_hz`` is ``h`` at each sigma point [Hz].

        ``jacobian`` and ``predicted_variance_hz2`` are not used (the spread of the sigma points gives the variance).
        """
        kf = self._kf
        values = np.asarray(predicted_hz, float).reshape(-1)
        predicted_mean = float(kf.Wm @ values)
        spread = values - predicted_mean
        used_r, record = self._gate(float(doppler_hz) - predicted_mean, float(kf.Wc @ (spread * spread)), sigma_hz)
        kf.update(np.array([doppler_hz], float), R=np.array([[used_r]]), values=iter(values.reshape(-1, 1)))
        # filterpy's UKF does not re-symmetrise; keep P symmetric so the next Cholesky holds.
        kf.P = 0.5 * (kf.P + kf.P.T)
        return record

    def _set(self, state: NDArray[np.float64], covariance: NDArray[np.float64]) -> None:
        # The next predict draws the sigma points afresh from x and P.
        self._kf.x, self._kf.P = state, covariance


_FILTER_CLASSES = {"ekf": DopplerEkf, "ukf": DopplerUkf}


# --- hypotheses of one UAV ---------------------------------------------------------


class _Hypothesis:
    """One filter with its accumulated log-likelihood and its recent NIS (for the divergence test)."""

    def __init__(self, label: str, filter_: _GatedFilter, divergence_window: int) -> None:
        self.label = label
        self.filter = filter_
        self.log_likelihood = 0.0
        self.recent_nis: deque[float] = deque(maxlen=divergence_window)


#: Up to this many hypotheses the pair bound of :func:`_close_pairs` is cheaper in Python floats than in numpy [-].
_PYTHON_PAIRS_MAX = 4
#: Relative margin on that bound: keeps every pair the solve, with its rounding, could place below the threshold [-].
_BOUND_MARGIN = 1e-6


@functools.lru_cache(maxsize=64)
def _upper_triangle(count: int) -> NDArray[np.bool_]:
    """``mask[i, j] = i < j`` for ``count`` items (read-only, shared)."""
    mask = np.triu(np.ones((count, count), dtype=bool), 1)
    mask.flags.writeable = False
    return mask


def _close_pairs(
    states: list[NDArray[np.float64]], covariances: list[NDArray[np.float64]], distance2: float
) -> set[tuple[int, int]]:
    """Pairs ``(i, j)``, ``i < j``, whose squared Mahalanobis distance under ``P_i + P_j`` is below ``distance2``.

    ``d^T A^-1 d >= d_k^2 / A_kk`` for every component ``k`` (Cauchy-Schwarz): a pair beyond
    ``distance2`` on one component alone needs no solve (nearly 90% of the pairs on paper.yaml).
    That bound is checked first (in Python floats for a few hypotheses, by numpy broadcasting
    for more), and the remaining pairs are solved in one batched call (a fresh start has dozens
    of hypotheses; one ``np.linalg.solve`` per pair made the pruning a quarter of the bank's time).

    Parameters
    ----------
    states : list of ndarray (n,)
        Filter states (any consistent units).
    covariances : list of ndarray (n, n)
        Their covariances.
    distance2 : float
        Squared Mahalanobis threshold [-].

    Returns
    -------
    set of (int, int)
        The close pairs: ``d^T (P_j + P_i)^-1 d < distance2`` with ``d = x_j - x_i``.
    """
    count = len(states)
    limit = distance2 * (1.0 + _BOUND_MARGIN)
    if count <= _PYTHON_PAIRS_MAX:
        rows = [state.tolist() for state in states]
        variances = [covariance.diagonal().tolist() for covariance in covariances]
        pairs = [
            (i, j)
            for j in range(1, count)
            for i in range(j)
            if all(
                (b - a) * (b - a) <= limit * (vb + va)
                for a, b, va, vb in zip(rows[i], rows[j], variances[i], variances[j], strict=True)
            )
        ]
        if not pairs:
            return set()
        difference = np.array([states[j] - states[i] for i, j in pairs])
        covariance = np.array([covariances[j] + covariances[i] for i, j in pairs])
    else:
        stacked = np.array(states)
        variances = np.array([covariance.diagonal() for covariance in covariances])
        difference = stacked[None, :, :] - stacked[:, None, :]  # [i, j] = x_j - x_i
        bound = (difference * difference / (variances[None, :, :] + variances[:, None, :])).max(axis=2)
        first, second = ((bound <= limit) & _upper_triangle(count)).nonzero()
        if len(first) == 0:
            return set()
        pairs = list(zip(first.tolist(), second.tolist(), strict=True))
        difference = difference[first, second]
        stacked_covariances = np.array(covariances)
        covariance = stacked_covariances[second] + stacked_covariances[first]
    solved = np.linalg.solve(covariance, difference[:, :, None])[:, :, 0]
    close = (np.einsum("ij,ij->i", difference, solved) < distance2).tolist()
    return {pair for pair, near in zip(pairs, close, strict=True) if near}


def mirror_about_track(
    position_m: NDArray[np.float64],
    position_covariance: NDArray[np.float64],
    uav_position_m: ArrayLike,
    uav_velocity_mps: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Reflect a planar position and its covariance about the UAV's track.

    The track is the horizontal line through the UAV's position along its
    horizontal velocity.

    Parameters
    ----------
    position_m : ndarray (2,)
        Emitter position (x, y) [m].
    position_covariance : ndarray (2, 2)
        Its covariance [m^2].
    uav_position_m, uav_velocity_mps : array_like (3,)
        UAV position [m] and velocity [m/s].

    Returns
    -------
    (ndarray (2,), ndarray (2, 2)) or None
        The mirrored position and covariance; None when the UAV has no horizontal velocity.
    """
    velocity = np.asarray(uav_velocity_mps, float)[:2]
    speed = float(np.hypot(*velocity))
    if speed < 1e-6:
        return None
    direction = velocity / speed
    reflection = 2.0 * np.outer(direction, direction) - np.eye(2)
    origin = np.asarray(uav_position_m, float)[:2]
    mirrored = origin + reflection @ (np.asarray(position_m, float) - origin)
    return mirrored, reflection @ position_covariance @ reflection.T


def tangential_velocity_components(
    speed_sigma_mps: float, count: int
) -> tuple[NDArray[np.float64], float, NDArray[np.float64]]:
    """A Gaussian sum for the zero-mean velocity prior along one axis.

    Parameters
    ----------
    speed_sigma_mps : float
        Std of the prior being split [m/s].
    count : int
        Number of components (odd; 1: no split).

    Returns
    -------
    means_mps : ndarray (count,)
        Component means, evenly spaced over +-2 sigma [m/s].
    sigma_mps : float
        Std of each component [m/s].
    log_weights : ndarray (count,)
        Normalised log weights; truncated at +-2 sigma, the mixture keeps about 0.85 of the prior's variance.
    """
    if count <= 1:
        return np.zeros(1), speed_sigma_mps, np.zeros(1)
    spacing = 2 * _VELOCITY_SPAN_SIGMAS * speed_sigma_mps / (count - 1)
    # Neighbours overlap at one sigma; never as wide as the prior itself (few components).
    sigma = min(0.5 * spacing, speed_sigma_mps / math.sqrt(2.0))
    means = (np.arange(count) - (count - 1) / 2) * spacing
    log_weights = -0.5 * means**2 / (speed_sigma_mps**2 - sigma**2)
    log_weights -= np.log(np.sum(np.exp(log_weights)))
    return means, sigma, log_weights


class _UavTracker:
    """The hypotheses of one UAV: windowed solution and mirror, each split over the tangential velocity."""

    def __init__(self, uav: str, config: FilterConfig, spec: EkfSpec, context: TrackingContext) -> None:
        self.uav = uav
        self.config = config
        self.spec = spec
        self.context = context
        self.hypotheses: list[_Hypothesis] = []
        self.diverged = False
        self.in_nlos = False
        self.disagreeing_epochs = 0
        self.method_name = f"{METHOD_PREFIX}:{uav}"
        self.windowed_name = f"windowed:{uav}"
        self._windowed_floor_m2 = spec.windowed_position_floor_m**2
        # The most likely hypothesis, kept until a log-likelihood or the set of hypotheses changes.
        self._best: _Hypothesis | None = None

    @property
    def best(self) -> _Hypothesis:
        """The most likely hypothesis; on a tie (a straight flight: exact symmetry) the windowed solver's side."""
        if self._best is None:
            self._best = max(
                self.hypotheses, key=lambda h: h.log_likelihood + (_TIE_BREAK_NATS if h.label == "windowed" else 0)
            )
        return self._best

    def initialise(self, time_s: float, windowed: Estimate, uav_position_m, uav_velocity_mps) -> bool:
        """Start the hypotheses from a windowed estimate; False when it has no usable position."""
        position = np.asarray(windowed.state[:2], float)
        if not np.all(np.isfinite(position)):
            return False
        position_covariance = np.asarray(windowed.covariance, float)[:2, :2]
        if not (np.all(np.isfinite(position_covariance)) and np.all(np.linalg.eigvalsh(position_covariance) > 0)):
            position_covariance = np.eye(2) * self.spec.initial_position_sigma_m**2
        # The windowed fit assumes a stationary emitter and white DFS errors: its covariance is
        # often optimistic by an order of magnitude, so it is floored before the filter trusts it.
        position_covariance = position_covariance + np.eye(2) * self.spec.windowed_position_floor_m**2
        starts = [("windowed", position, position_covariance, 0.0)]
        mirrored = mirror_about_track(position, position_covariance, uav_position_m, uav_velocity_mps)
        if mirrored is not None:
            starts.append(("mirror", *mirrored, -self.spec.mirror_prior_log_odds))
        filter_class = _FILTER_CLASSES[self.spec.variant]
        self.hypotheses = []
        for label, start_position, start_covariance, start_log_weight in starts:
            for state, covariance, log_weight in self._initial_states(
                start_position, start_covariance, windowed, np.asarray(uav_position_m, float)
            ):
                hypothesis = _Hypothesis(
                    label, filter_class(self.config, state, covariance, time_s), self.spec.divergence_window
                )
                hypothesis.log_likelihood = start_log_weight + log_weight
                self.hypotheses.append(hypothesis)
        self._best = None
        self.diverged = False
        self.disagreeing_epochs = 0
        return True

    def _initial_states(self, position, position_covariance, windowed: Estimate, uav_position_m):
        """Initial (state, covariance, log weight) of each velocity component at one start position.

        The velocity prior (zero mean, ``initial_speed_sigma_mps``) is split along the
        horizontal direction across the line of sight: the DFS fixes the radial velocity at
        once, but the position information hinges on the tangential one, and a single wide
        Gaussian there is far too curved for a linearised update.
        """
        layout = self.config.layout
        state, covariance = np.zeros(layout.dim), np.zeros((layout.dim, layout.dim))
        state[:2], covariance[:2, :2] = position, position_covariance
        if layout.has_offset:
            i = layout.offset_index
            offset, offset_std = windowed.carrier_offset_hz, windowed.carrier_offset_std_hz
            if np.isfinite(offset) and np.isfinite(offset_std) and offset_std > 0:
                state[i], covariance[i, i] = offset, offset_std**2
            else:
                state[i], covariance[i, i] = 0.0, self.context.spec.carrier_offset_sigma_hz**2
        if layout.has_nlos_bias:
            i = layout.nlos_bias_index
            covariance[i, i] = self.config.nlos_bias_sigma_hz**2
        if not layout.moving:
            return [(state, covariance, 0.0)]
        sigma_v = self.spec.initial_speed_sigma_mps
        line_of_sight = position - uav_position_m[:2]
        radial = line_of_sight / max(float(np.hypot(*line_of_sight)), 1e-9)
        tangential = np.array([-radial[1], radial[0]])
        means, sigma_t, log_weights = tangential_velocity_components(sigma_v, self.spec.velocity_hypotheses)
        velocity_covariance = sigma_v**2 * np.outer(radial, radial) + sigma_t**2 * np.outer(tangential, tangential)
        components = []
        for mean, log_weight in zip(means, log_weights, strict=True):
            component_state, component_covariance = state.copy(), covariance.copy()
            component_state[2:4] = mean * tangential
            component_covariance[2:4, 2:4] = velocity_covariance
            components.append((component_state, component_covariance, float(log_weight)))
        return components

    def assimilated(self, updates: list[UpdateRecord]) -> UpdateRecord:
        """Book one DFS's updates (one per hypothesis, in order), prune, and run divergence test 1.

        Returns the update of the reported hypothesis (the most likely one before this DFS).
        """
        reported = updates[self.hypotheses.index(self.best)]
        clip = self.spec.divergence_nis_clip
        for hypothesis, update in zip(self.hypotheses, updates, strict=True):
            hypothesis.log_likelihood += update.log_likelihood
            # Clipped so a single gross outlier cannot trip the divergence test on its own (min()'s rule, inline).
            hypothesis.recent_nis.append(clip if clip < update.nis else update.nis)
        if len(self.hypotheses) > 1:  # a lone hypothesis stays the best one
            self._best = None
            self.prune()
        self.check_divergence()
        return reported

    def prune(self) -> None:
        """Drop hypotheses ruled out by the log-likelihood ratio, and duplicates of a more likely one."""
        if len(self.hypotheses) < 2:
            self._best = self.hypotheses[0] if self.hypotheses else None
            return
        best = self.best
        floor = best.log_likelihood - self.spec.mirror_llr_threshold
        ranked = sorted(
            (h for h in self.hypotheses if h is not best and h.log_likelihood >= floor),
            key=lambda h: -h.log_likelihood,
        )
        kept = [best]
        if ranked:
            candidates = [best, *ranked]
            # Full state: positions alone can look close along a long range-uncertainty axis.
            close = _close_pairs(
                [h.filter.state for h in candidates],
                [h.filter.covariance for h in candidates],
                self.spec.hypothesis_merge_sigma**2,
            )
            kept_index = [0]
            for j in range(1, len(candidates)):
                if not any((i, j) in close for i in kept_index):
                    kept_index.append(j)
            kept = [candidates[i] for i in kept_index]
        self.hypotheses = kept
        # Still the most likely: it heads the list, so max() finds it first on a tie too.
        self._best = best

    def check_divergence(self) -> None:
        """Test 1: the mean clipped NIS of the reported hypothesis over a full window exceeds ``divergence_nis``."""
        recent = self.best.recent_nis
        if len(recent) == recent.maxlen and sum(recent) / len(recent) > self.spec.divergence_nis:
            self.diverged = True

    def compare_with_windowed(self, windowed: Estimate) -> None:
        """Test 2: the reported position sits outside the windowed fix for ``divergence_window`` LOS epochs running.

        A Doppler-only filter far off can still fit every DFS (the rotation and mirror families of
        SDF geometry), so its NIS stays small: this test catches it. The distance is the Mahalanobis
        distance under both position covariances, the windowed one floored by
        ``windowed_position_floor_m``; only epochs the caller judged LOS/OLOS count.
        """
        # In Python floats: on 2x2 blocks numpy's per-call overhead is ten times the arithmetic.
        x, y = np.asarray(windowed.state)[:2].tolist()
        (w00, w01), (w10, w11) = np.asarray(windowed.covariance)[:2, :2].tolist()
        if not all(map(math.isfinite, (x, y, w00, w01, w10, w11))):
            return
        best = self.best.filter
        (p00, p01), (p10, p11) = best.covariance[:2, :2].tolist()
        best_x, best_y = best.state[:2].tolist()
        floor = self._windowed_floor_m2
        a, b, c, d = p00 + w00 + floor, p01 + w01, p10 + w10, p11 + w11 + floor
        dx, dy = best_x - x, best_y - y
        distance2 = (d * dx * dx - (b + c) * dx * dy + a * dy * dy) / (a * d - b * c)
        apart = distance2 > self.spec.windowed_disagreement_sigma**2
        self.disagreeing_epochs = self.disagreeing_epochs + 1 if apart else 0
        if self.disagreeing_epochs >= self.spec.divergence_window:
            self.diverged = True


# --- the bank --------------------------------------------------------------------------


class EkfBank:
    """Per-UAV Kalman filters producing ``ekf:<uav>`` estimates (the pipeline's method ``ekf``).

    Each UAV's filter starts at the first epoch with a usable ``windowed:<uav>``
    estimate upstream, as hypotheses: that estimate and its mirror about the UAV's
    track, each with ``velocity_hypotheses`` components of the zero-mean velocity
    prior (std ``initial_speed_sigma_mps``). Per DFS: predict with the
    nearly-constant-velocity model over the actual step, gate (``R = sigma_hz^2``,
    inflated by ``outlier_inflation`` beyond the ``gate_probability`` chi-square
    gate), update. Hypotheses more than ``mirror_llr_threshold`` below the best in
    accumulated log-likelihood are dropped, duplicates merged; the most likely is
    reported. A UAV is re-initialised from the current windowed estimate when its
    reported hypothesis diverges: mean clipped NIS over the last
    ``divergence_window`` DFSs above ``divergence_nis``, or its position outside the
    windowed fix (``windowed_disagreement_sigma``) for ``divergence_window`` LOS
    epochs running.

    Parameters
    ----------
    context : TrackingContext

    Attributes
    ----------
    nis_history : dict str -> list of (time [s], nis [-], dof [-])
        NIS of every DFS update of each UAV's reported hypothesis (chosen before
        the update, nominal R), for consistency checks.
    reinitialisation_times_s : dict str -> list of float
        Times each UAV's filter was re-initialised after a divergence [s].
    """

    def __init__(self, context: TrackingContext) -> None:
        self.context = context
        self.spec = context.spec.ekf
        self.config = FilterConfig.from_context(context)
        self._fallback_sigma_hz = context.spec.noise.nlos_sigma_hz
        self._trackers: dict[str, _UavTracker] = {}
        self.nis_history: dict[str, list[tuple[float, float, int]]] = {}
        self.reinitialisation_times_s: dict[str, list[float]] = {}

    @staticmethod
    def method_name(uav: str) -> str:
        return f"{METHOD_PREFIX}:{uav}"

    def hypothesis_count(self, uav: str) -> int:
        """How many hypotheses the UAV's filter currently runs (0 before initialisation)."""
        tracker = self._trackers.get(uav)
        return len(tracker.hypotheses) if tracker else 0

    def step(self, epoch: EpochInput) -> dict[str, Estimate]:
        """Assimilate this epoch's DFSs; answer ``ekf:<uav>`` for every UAV with an initialised filter."""
        rows = epoch.measurements
        # Rows as Python values once per epoch: on a handful of rows, numpy's per-call overhead dominates.
        uavs = [str(uav) for uav in rows.uav.tolist()]
        doppler_hz, positions_m = rows.doppler_hz.tolist(), rows.position_m.tolist()
        nlos_mask = np.asarray(epoch.sensed_state) == _NLOS
        nlos_rows = nlos_mask.tolist()
        pending: list[tuple[_UavTracker, int]] = []
        started_now: set[str] = set()
        for row, uav in enumerate(uavs):
            if not (math.isfinite(doppler_hz[row]) and all(map(math.isfinite, positions_m[row]))):
                continue
            if uav in started_now:
                continue
            tracker = self._trackers.get(uav)
            if tracker is not None:
                pending.append((tracker, row))
                continue
            windowed = epoch.upstream.get(f"windowed:{uav}")
            if windowed is None:
                continue
            candidate = _UavTracker(uav, self.config, self.spec, self.context)
            if candidate.initialise(epoch.time_s, windowed, rows.position_m[row], rows.velocity_mps[row]):
                # The windowed estimate already holds this epoch's DFS: the filter starts after it.
                self._trackers[uav] = candidate
                self.nis_history[uav] = []
                self.reinitialisation_times_s[uav] = []
                started_now.add(uav)
        if pending:
            self._assimilate(epoch, pending, nlos_mask)
        sensed_nlos = {uav for uav, nlos in zip(uavs, nlos_rows, strict=True) if nlos}
        for uav, tracker in self._trackers.items():
            windowed = epoch.upstream.get(tracker.windowed_name)
            if windowed is not None and uav not in started_now and uav not in sensed_nlos:
                tracker.compare_with_windowed(windowed)
            if tracker.diverged:
                self._reinitialise(tracker, epoch)
        return {tracker.method_name: tracker.best.filter.estimate(epoch.time_s) for tracker in self._trackers.values()}

    def finish(self) -> dict[str, Track]:
        """The filters answer online only: nothing more at the end."""
        return {}

    def _assimilate(
        self, epoch: EpochInput, pending: list[tuple[_UavTracker, int]], nlos_mask: NDArray[np.bool_]
    ) -> None:
        """Predict and update every hypothesis, the Doppler model evaluated in one call per round.

        A round holds at most one DFS per UAV; a UAV with several DFSs in one epoch takes several rounds.
        ``nlos_mask`` tells per row whether sensing called it NLOS.
        """
        rows = epoch.measurements
        times_s, doppler_hz = rows.time_s.tolist(), rows.doppler_hz.tolist()
        sigmas_hz = np.asarray(epoch.sigma_hz, float).tolist()
        nlos_rows = nlos_mask.tolist()
        while pending:
            round_rows, later, in_round = [], [], set()
            for tracker, row in pending:
                (later if tracker.uav in in_round else round_rows).append((tracker, row))
                in_round.add(tracker.uav)
            pending = later
            # Every hypothesis's filter of the round, predicted, with its DFS row and sigma.
            filters, filter_rows, filter_sigmas = [], [], []
            for tracker, row in round_rows:
                sigma = sigmas_hz[row]
                if not (math.isfinite(sigma) and sigma > 0):
                    sigma = self._fallback_sigma_hz
                starts_nlos = nlos_rows[row] and not tracker.in_nlos
                tracker.in_nlos = nlos_rows[row]
                for hypothesis in tracker.hypotheses:
                    if starts_nlos:
                        hypothesis.filter.reset_nlos_bias()
                    hypothesis.filter.predict(times_s[row])
                    filters.append(hypothesis.filter)
                count = len(tracker.hypotheses)
                filter_rows += [row] * count
                filter_sigmas += [sigma] * count
            if not filters:
                return
            if self.spec.variant == "ekf":
                # One point per hypothesis, its prior mean: stacked directly (no concatenate, no np.repeat).
                points, row_of_point = np.array([f.state for f in filters]), np.array(filter_rows)
            else:
                point_sets = [f.measurement_points() for f in filters]
                counts = [len(points) for points in point_sets]
                points, row_of_point = np.concatenate(point_sets), np.repeat(filter_rows, counts)
            uav_position, uav_velocity = rows.position_m[row_of_point], rows.velocity_mps[row_of_point]
            nlos = nlos_mask[row_of_point]
            if self.spec.variant == "ekf":
                values, jacobians = self.config.doppler_and_jacobian(points, uav_position, uav_velocity, nlos)
                # H P H^T of every hypothesis in one call, for the gates.
                covariances = np.array([f.covariance for f in filters])
                variances = np.einsum("ij,ijk,ik->i", jacobians, covariances, jacobians).tolist()
                # Per hypothesis: h as a float, and the (1, dim) Jacobian row filterpy takes as its H.
                predictions = zip(values.tolist(), jacobians[:, None, :], variances, strict=True)
            else:
                values = self.config.doppler_hz(points, uav_position, uav_velocity, nlos)
                predictions = ((part, None, None) for part in np.split(values, np.cumsum(counts)[:-1]))
            updates = [
                f.update(doppler_hz[row], sigma, predicted, jacobian, variance)
                for f, row, sigma, (predicted, jacobian, variance) in zip(
                    filters, filter_rows, filter_sigmas, predictions, strict=True
                )
            ]
            # Each tracker's hypotheses are consecutive in the round, in their order.
            start = 0
            for tracker, _ in round_rows:
                stop = start + len(tracker.hypotheses)
                reported = tracker.assimilated(updates[start:stop])
                self.nis_history[tracker.uav].append((reported.time_s, reported.nis, 1))
                start = stop

    def _reinitialise(self, tracker: _UavTracker, epoch: EpochInput) -> None:
        """Restart a diverged UAV from this epoch's windowed estimate (kept diverged until one exists)."""
        windowed = epoch.upstream.get(f"windowed:{tracker.uav}")
        rows = epoch.measurements
        index = np.flatnonzero(rows.uav == tracker.uav)
        if windowed is None or len(index) == 0:
            return
        row = index[-1]
        if tracker.initialise(epoch.time_s, windowed, rows.position_m[row], rows.velocity_mps[row]):
            self.reinitialisation_times_s[tracker.uav].append(epoch.time_s)
