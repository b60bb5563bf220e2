"""What the filters of one bank model: which components the state holds, how it moves, what a DFS sees of it.

:class:`StateLayout` places the kinematics, the carrier offset and the NLOS bias in the state;
:class:`MotionModel` gives the transition and process noise of that state; :class:`FilterConfig`
holds what every filter of a bank shares, the Doppler model on filter states among it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gammaincinv

from sdftrack.doppler import (
    STATE_OFFSET,
    planar_doppler_and_jacobian,
    planar_doppler_hz,
    planar_doppler_jacobian,
)
from sdftrack.estimate.base import TrackingContext
from sdftrack.motion import STATE_DIM, constant_velocity_model
from sdftrack.types import Estimate


def chi_square_one_quantile(probability: float) -> float:
    """The ``probability`` quantile of chi-square with one degree of freedom [-].

    ``scipy.stats.chi2.ppf(probability, 1)`` is ``2 * gammaincinv(1/2, probability)`` times a unit
    scale plus zero: the same number (tests/test_ekf.py), without importing scipy.stats (about
    0.6 s of CPU, docs/performance.md "Session 9").
    """
    return float(2 * gammaincinv(0.5, probability))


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

    def kinematics(
        self, states: NDArray[np.float64], covariances: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``[x, y, vx, vy]`` (..., 4) and covariances (..., 4, 4) of filter states (zero velocity if stationary)."""
        if self.moving:
            return states[..., :4], covariances[..., :4, :4]
        full_states, full_covariances = np.zeros(states.shape[:-1] + (4,)), np.zeros(states.shape[:-1] + (4, 4))
        full_states[..., :2], full_covariances[..., :2, :2] = states[..., :2], covariances[..., :2, :2]
        return full_states, full_covariances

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

    Nearly-constant velocity: :func:`sdftrack.motion.constant_velocity_model` (white
    acceleration of spectral density ``q = accel_sigma^2`` per axis, discretised exactly
    over the step ``dt``) on the kinematic block. A stationary emitter has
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

    #: Distinct steps kept (an implementation bound on memory, not a model constant) [-].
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
        self.accel_sigma = accel_sigma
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
            cv = slice(0, STATE_DIM)
            transition[cv, cv], noise[cv, cv] = constant_velocity_model(dt, self.accel_sigma)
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
        Chi-square gate on the NIS (:func:`chi_square_one_quantile` of ``gate_probability``) [-].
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
            gate_nis=chi_square_one_quantile(ekf.gate_probability),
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
