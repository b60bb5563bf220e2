"""One gated Kalman filter (one hypothesis) on one UAV's DFSs: the EKF and the UKF variant, wrapping filterpy."""

from __future__ import annotations

import copy
import math
from typing import ClassVar, NamedTuple

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter
from numpy.typing import ArrayLike, NDArray

from sdftrack.estimate.ekf.model import FilterConfig
from sdftrack.types import Estimate

_LOG_TWO_PI = math.log(2.0 * math.pi)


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


class ScalarDopplerEkf(ExtendedKalmanFilter):
    """filterpy's :class:`~filterpy.kalman.ExtendedKalmanFilter` with a cheaper path for one scalar DFS.

    :meth:`update_scalar` is filterpy's ``update`` for ``dim_z = 1`` written out on 1-D arrays, the
    same numbers to the last bit: filterpy's ``linalg.inv`` of the 1x1 ``S`` is ``1 / S``, and its
    products with a (1, 1) or a rank-one operand are single multiplications, so they are written as
    such; the gemv/gemm products (``P H^T``, ``H P H^T``, ``(I - K H) P (I - K H)^T``) are the same
    numpy calls. What it skips is what sdftrack never reads: the ``deepcopy`` of ``z``, and the
    copies into ``x_post``/``P_post`` (and, in :meth:`predict`, ``x_prior``/``P_prior``), which
    here refer to the arrays themselves: ``x`` and ``P`` are replaced at every step, never modified
    in place. ``y``, ``S``, ``SI`` and ``K`` are set as filterpy sets them (``K`` as a 1-D array).
    The profile on a one-hour five-UAV log: filterpy's ``update`` (``scipy.linalg.inv`` of a 1x1
    matrix with its input checks, the deepcopy, two isinstance tests per call) was 1.7 s of
    34k calls; the bank's filters no longer take the callback route.

    ``B`` stays 0 (no control input): :meth:`predict` is ``x = F x``, ``P = F P F^T + Q``.
    """

    #: One freshly constructed filter per state dimension, copied by :meth:`new`.
    _fresh: ClassVar[dict[int, ScalarDopplerEkf]] = {}

    @classmethod
    def new(cls, dim_x: int) -> ScalarDopplerEkf:
        """A filter as ``ScalarDopplerEkf(dim_x, 1)`` constructs it, as a shallow copy of a constructed one.

        filterpy's constructor builds a dozen arrays (a re-initialisation makes dozens of filters);
        sharing them is safe because this class, like filterpy's own ``predict``/``update``, replaces
        its arrays at every step and never writes into them.
        """
        fresh = cls._fresh.get(dim_x)
        if fresh is None:
            fresh = cls._fresh[dim_x] = cls(dim_x=dim_x, dim_z=1)
        return copy.copy(fresh)

    def predict(self, u=None) -> None:
        if u is not None:  # a control input: filterpy's own predict (sdftrack never passes one)
            super().predict(u)
            return
        self.x = self.F.dot(self.x)
        self.P = self.F.dot(self.P).dot(self.F.T) + self.Q
        self.x_prior, self.P_prior = self.x, self.P

    def update_scalar(self, z: float, jacobian: NDArray[np.float64], hx: float, r: float) -> None:
        """Assimilate one scalar measurement ``z`` with ``H = jacobian`` (dim,), ``h(x) = hx`` and variance ``r``."""
        p = self.P
        pht = p.dot(jacobian)
        s = float(jacobian.dot(pht)) + r
        si = 1.0 / s
        gain = pht * si
        y = z - hx
        self.x = self.x + gain * y
        # Outer products by broadcasting (np.outer's own Python costs more than the product).
        i_kh = self._I - gain[:, None] * jacobian
        self.P = i_kh.dot(p).dot(i_kh.T) + (gain * r)[:, None] * gain
        self.y, self.S, self.SI, self.K, self.z = y, s, si, gain, z
        self._log_likelihood = self._likelihood = self._mahalanobis = None
        self.x_post, self.P_post = self.x, self.P

    @staticmethod
    def predict_many(
        filters: list[ScalarDopplerEkf],
        transitions: list[NDArray[np.float64]],
        noises: list[NDArray[np.float64]],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`predict` of several filters of one dimension with their own ``F`` and ``Q``, in stacked calls.

        ``np.matmul`` on a stack runs the BLAS product of each matrix, the one ``dot`` runs on it
        alone: the numbers are :meth:`predict`'s (checked bit for bit in tests/test_ekf.py).
        Returns the stacked predicted states (N, dim) and covariances (N, dim, dim); each filter's
        ``x`` and ``P`` are rows of them.
        """
        transition = np.array(transitions)
        states = np.matmul(transition, np.array([f.x for f in filters])[:, :, None])[:, :, 0]
        covariances = np.matmul(np.matmul(transition, np.array([f.P for f in filters])), transition.transpose(0, 2, 1))
        covariances += np.array(noises)
        for f, x, p, f_matrix, q_matrix in zip(filters, states, covariances, transitions, noises, strict=True):
            f.x = f.x_prior = x
            f.P = f.P_prior = p
            f.F, f.Q = f_matrix, q_matrix
        return states, covariances

    @staticmethod
    def update_many(
        filters: list[ScalarDopplerEkf],
        states: NDArray[np.float64],
        covariances: NDArray[np.float64],
        z: list[float],
        jacobians: NDArray[np.float64],
        hx: NDArray[np.float64],
        r: list[float],
    ) -> None:
        """:meth:`update_scalar` of several filters in stacked calls (the same numbers, as :meth:`predict_many`).

        ``states``, ``covariances``: the filters' ``x`` and ``P`` stacked (N, dim), (N, dim, dim);
        ``z``, ``hx``, ``r`` per filter; ``jacobians`` (N, dim).
        """
        r_array = np.array(r)
        pht = np.matmul(covariances, jacobians[:, :, None])
        s = np.matmul(jacobians[:, None, :], pht)[:, 0, 0] + r_array
        pht = pht[:, :, 0]
        si = 1.0 / s
        gain = pht * si[:, None]
        y = np.array(z) - hx
        states = states + gain * y[:, None]
        i_kh = filters[0]._I - gain[:, :, None] * jacobians[:, None, :]
        covariances = np.matmul(np.matmul(i_kh, covariances), i_kh.transpose(0, 2, 1))
        covariances += (gain * r_array[:, None])[:, :, None] * gain[:, None, :]
        rows = zip(filters, states, covariances, gain, y.tolist(), s.tolist(), si.tolist(), z, strict=True)
        for f, x, p, k, y_f, s_f, si_f, z_f in rows:
            f.x = f.x_post = x
            f.P = f.P_post = p
            f.y, f.S, f.SI, f.K, f.z = y_f, s_f, si_f, k, z_f
            f._log_likelihood = f._likelihood = f._mahalanobis = None


def _next_precomputed(_sigma_point, values):
    """UKF ``hx``: filterpy visits the sigma points in order, so hand back the batched values in turn."""
    return next(values)


def _linear_transition(state, _dt, transition_matrix):
    return transition_matrix @ state


class GatedFilter:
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
            return self.update(float(doppler_hz), sigma_hz, float(value), jacobian)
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


class DopplerEkf(GatedFilter):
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
        kf = ScalarDopplerEkf.new(n)
        kf.x = np.array(state, float).reshape(n)
        kf.P = np.array(covariance, float).reshape(n, n)
        kf.F, kf.Q = config.motion.matrices(0.0)
        self._kf = kf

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
        jacobian : ndarray (dim,) or (1, dim)
            ``dh/dx`` there (filterpy's ``H``).
        predicted_variance_hz2 : float, optional
            ``H P H^T`` [Hz^2] when the caller has it (the bank computes it for all hypotheses in one call).
        """
        kf = self._kf
        h = jacobian.reshape(-1)
        if predicted_variance_hz2 is None:
            predicted_variance_hz2 = float(h.dot(kf.P.dot(h)))  # .dot: less call overhead than @
        used_r, record = self._gate(doppler_hz - predicted_hz, predicted_variance_hz2, sigma_hz)
        kf.update_scalar(doppler_hz, h, predicted_hz, used_r)
        return record

    def _set(self, state: NDArray[np.float64], covariance: NDArray[np.float64]) -> None:
        self._kf.x, self._kf.P = state, covariance

    @staticmethod
    def predict_many(
        filters: list[DopplerEkf], times_s: list[float]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`predict` of each filter to its DFS time [s], in stacked calls; their states and covariances stacked.

        A filter already at (or past) its time is not predicted, as in :meth:`predict`.
        """
        moving = [(f, time_s) for f, time_s in zip(filters, times_s, strict=True) if time_s - f.time_s > 0]
        if not moving:
            return np.array([f.state for f in filters]), np.array([f.covariance for f in filters])
        matrices = [f.config.motion.matrices(time_s - f.time_s) for f, time_s in moving]
        stacks = ScalarDopplerEkf.predict_many(
            [f._kf for f, _ in moving], [m[0] for m in matrices], [m[1] for m in matrices]
        )
        for f, time_s in moving:
            f.time_s = float(time_s)
        if len(moving) == len(filters):
            return stacks
        return np.array([f.state for f in filters]), np.array([f.covariance for f in filters])

    @staticmethod
    def update_many(
        filters: list[DopplerEkf],
        states: NDArray[np.float64],
        covariances: NDArray[np.float64],
        doppler_hz: list[float],
        sigmas_hz: list[float],
        predicted_hz: NDArray[np.float64],
        jacobians: NDArray[np.float64],
        predicted_variances_hz2: list[float],
    ) -> list[UpdateRecord]:
        """:meth:`update` of several filters (``states``, ``covariances`` stacked), filterpy's part in stacked calls."""
        gated = [
            f._gate(z - h, variance, sigma)
            for f, z, sigma, h, variance in zip(
                filters, doppler_hz, sigmas_hz, predicted_hz.tolist(), predicted_variances_hz2, strict=True
            )
        ]
        ScalarDopplerEkf.update_many(
            [f._kf for f in filters], states, covariances, doppler_hz, jacobians, predicted_hz, [g[0] for g in gated]
        )
        return [g[1] for g in gated]


class DopplerUkf(GatedFilter):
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


FILTER_CLASSES = {"ekf": DopplerEkf, "ukf": DopplerUkf}
