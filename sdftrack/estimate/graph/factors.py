"""The Doppler factors: DFS rows, the error function and its Jacobian, noise models and robust losses.

A Doppler factor is a :class:`gtsam.CustomFactor` on the project's one Doppler model,
:func:`sdftrack.doppler.planar_doppler_and_jacobian` (value and analytic Jacobian), bound to its row
with :func:`functools.partial` (GTSAM's ``CustomFactorExample``); its sigma comes from sensing and is
wrapped in a robust M-estimator (Huber by default; non-convex ones warm-started from Huber).
"""

from __future__ import annotations

import functools

import gtsam
import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import SPEED_OF_LIGHT_MPS, planar_doppler_and_jacobian
from sdftrack.estimate.graph.keys import unit_noise

_ONE_BY_ONE = np.ones((1, 1))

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
        "_receiver",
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
        # The receiver's columns for the one-state model (built at its first use).
        self._receiver: tuple[NDArray[np.float64], ...] | None = None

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
        if len(self.state_keys) == 1:  # an epoch's rows: one state
            return self.evaluate_state(values.atVector(self.state_keys[0]))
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

    def evaluate_state(self, state: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`evaluate` of rows that all observe one state, at ``state`` (n,) [m, m, m/s, m/s].

        The operations of :func:`~sdftrack.doppler.planar_doppler_and_jacobian` on the state's components as
        scalars, with the receiver's terms that do not depend on the state computed once: each row's value and
        Jacobian are the same IEEE operations on the same operands, so equal to the bit (tests/test_graph.py).
        """
        tag = state.tobytes()
        cached = self._cache
        if cached is not None and cached[0][0] == tag:
            return cached[1], cached[2]
        receiver = self._receiver
        if receiver is None:
            position, velocity = self.uav_position_m, self.uav_velocity_mps
            dz = self.emitter_altitude_m - position[:, 2]
            receiver = self._receiver = (
                position[:, 0].copy(), position[:, 1].copy(), dz, dz * dz,
                velocity[:, 0].copy(), velocity[:, 1].copy(), -velocity[:, 2],
            )  # fmt: skip
        x, y, dz, dz2, vx, vy, rvz = receiver
        inverse_wavelength = self.carrier_hz / SPEED_OF_LIGHT_MPS
        dx = state[0] - x
        dy = state[1] - y
        inverse_range = 1.0 / np.sqrt(dx * dx + dy * dy + dz2)
        ux, uy, uz = dx * inverse_range, dy * inverse_range, dz * inverse_range
        rvx = state[2] - vx
        rvy = state[3] - vy
        radial = ux * rvx + uy * rvy + uz * rvz
        predicted = -radial * inverse_wavelength
        scale = -inverse_wavelength * inverse_range
        jacobian = np.empty((len(predicted), 4))
        jacobian[:, 0] = scale * (rvx - ux * radial)
        jacobian[:, 1] = scale * (rvy - uy * radial)
        jacobian[:, 2] = -ux * inverse_wavelength
        jacobian[:, 3] = -uy * inverse_wavelength
        self._cache = ([tag], predicted, jacobian)
        return predicted, jacobian


def scattered_doppler_and_jacobian(
    states: NDArray[np.float64],
    uav_position_m: NDArray[np.float64],
    uav_velocity_mps: NDArray[np.float64],
    carrier_hz: float,
    emitter_altitude_m: float,
    velocity_share: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The project's Doppler model with the emitter's velocity scaled by ``velocity_share`` [-], per row.

    ``(f0/c) (v_uav - s v_emitter) . u``: the DFS of a path scattered near the emitter keeps only the share ``s``
    of the emitter's own motion along ``u`` (``s = 1``: the direct path; ``s = 0``: scatterers all round the emitter,
    whose Doppler spread has a zero mean, Clarke's model). :func:`~sdftrack.doppler.planar_doppler_and_jacobian`
    at the scaled state, the velocity columns of its Jacobian times ``s`` (the chain rule).

    Parameters
    ----------
    states : ndarray (n, 4)
        Emitter state per row [m, m, m/s, m/s].
    uav_position_m, uav_velocity_mps : ndarray (n, 3)
        Receiver positions [m] and velocities [m/s].
    carrier_hz, emitter_altitude_m : float
        Nominal carrier [Hz]; height of the emitter's plane [m].
    velocity_share : ndarray (n,)
        Share of the emitter's velocity each row's DFS carries [-].

    Returns
    -------
    doppler_hz : ndarray (n,)
        The DFS [Hz].
    jacobian : ndarray (n, 4)
        By the state [Hz/m, Hz/(m/s)].
    """
    share = np.asarray(velocity_share, float)
    states = np.asarray(states, float).reshape(-1, 4)
    scaled = states.copy()
    scaled[:, 2:4] *= share[:, None]
    predicted, jacobian = planar_doppler_and_jacobian(
        scaled, uav_position_m, uav_velocity_mps, carrier_hz, emitter_altitude_m
    )
    jacobian[:, 2:4] *= share[:, None]
    return predicted, jacobian


def scattered_rows(velocity_share) -> tuple[NDArray[np.int64], NDArray[np.float64]] | None:
    """The rows whose velocity share is not 1 and their shares, or None when every row carries the whole velocity."""
    if velocity_share is None:
        return None
    share = np.asarray(velocity_share, float)
    index = np.flatnonzero(share != 1.0)
    return (index, share[index]) if len(index) else None


def doppler_error(
    rows: DopplerRows,
    row: int,
    additive_keys: tuple[int, ...],
    this: gtsam.CustomFactor,
    values: gtsam.Values,
    H: list[NDArray[np.float64]] | None,
    velocity_share: float = 1.0,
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
    velocity_share : float
        Share of the emitter's velocity the DFS carries [-] (:func:`scattered_doppler_and_jacobian`; 1: the
        direct path).
    """
    if velocity_share == 1.0:
        predicted, jacobian = rows.evaluate(values, row)
        value, partial = predicted[row], jacobian[row : row + 1]
    else:
        state = values.atVector(rows.state_keys[rows.row_state[row]])
        value, partial = scattered_doppler_and_jacobian(
            state[None], rows.uav_position_m[row : row + 1], rows.uav_velocity_mps[row : row + 1], rows.carrier_hz,
            rows.emitter_altitude_m, np.array([velocity_share]),
        )  # fmt: skip
        value = value[0]
    error = value - rows.doppler_hz[row]
    for key in additive_keys:
        error += values.atDouble(key)
    if H is not None:
        H[0] = partial
        for i in range(1, len(additive_keys) + 1):
            H[i] = _ONE_BY_ONE
    return np.array([error])


def doppler_factor(
    rows: DopplerRows, row: int, additive_keys: tuple[int, ...], noise: gtsam.noiseModel.Base, velocity_share=1.0
) -> gtsam.CustomFactor:
    """The Doppler factor of one DFS on ``[state, *additive_keys]``."""
    error_fn = functools.partial(doppler_error, rows, row, additive_keys, velocity_share=velocity_share)
    return gtsam.CustomFactor(noise, [rows.state_keys[rows.row_state[row]], *additive_keys], error_fn)


class EpochRowsPlan:
    """The rows of one epoch as one factor: their keys, whitening and robust loss, for :func:`epoch_doppler_error`.

    Parameters
    ----------
    rows : DopplerRows
        The epoch's rows (all on one state, ``rows.state_keys[0]``).
    sigma_hz : ndarray (n,)
        DFS std per row [Hz].
    additive_keys : sequence of tuple of int
        Offset and bias keys added to each row's DFS, in the order :func:`doppler_error` adds them.
    loss : str
        Robust loss by name (``none`` or a key of :data:`M_ESTIMATORS`), applied per row.
    threshold : float
        Its threshold [sigmas] (DCS: squared sigmas).
    velocity_share : ndarray (n,), optional
        Share of the emitter's velocity each row's DFS carries [-] (:func:`scattered_doppler_and_jacobian`);
        default 1 for every row.
    """

    __slots__ = ("additive", "columns", "inv_sigma", "inv_sigma_column", "keys", "loss", "rows", "scalar_keys",
                 "scattered", "threshold")  # fmt: skip

    def __init__(
        self, rows: DopplerRows, sigma_hz, additive_keys, loss: str, threshold: float, velocity_share=None
    ) -> None:
        self.rows = rows
        #: The rows of a share other than 1 and their shares (None: none).
        self.scattered = scattered_rows(velocity_share)
        self.loss = loss
        self.threshold = float(threshold)
        # GTSAM's Isotropic model whitens by multiplying with 1 / sigma: the same product here.
        self.inv_sigma = 1.0 / np.asarray(sigma_hz, float)
        self.inv_sigma_column = self.inv_sigma[:, None]
        #: Offset and bias keys in first-use order; the factor's keys are the state, then these.
        self.scalar_keys = list(dict.fromkeys(k for keys in additive_keys for k in keys))
        self.keys = [rows.state_keys[0], *self.scalar_keys]
        if not self.scalar_keys:  # the usual LOS epoch with a known carrier: nothing added
            self.additive, self.columns = None, []
            return
        position = {k: i for i, k in enumerate(self.scalar_keys)}
        depth = max(map(len, additive_keys))
        padding = len(self.scalar_keys)
        # additive[j, row]: index into the scalar values of the j-th term added to a row, or the
        # padding slot (value 0.0) past the last; summed term by term as doppler_error does.
        additive = [[padding] * len(rows) for _ in range(depth)]
        # Each scalar variable's Jacobian column before whitening: 1 on the rows that carry it.
        carried = np.zeros((padding, len(rows)))
        for row, keys in enumerate(additive_keys):
            for j, key in enumerate(keys):
                additive[j][row] = slot = position[key]
                carried[slot, row] = 1.0
        self.additive = np.array(additive, np.int64)
        #: (n, 1) column of each scalar variable's Jacobian before whitening: 1 on the rows that carry it.
        self.columns = list(carried[:, :, None])


def epoch_doppler_error(
    plan: EpochRowsPlan, this: gtsam.CustomFactor, values: gtsam.Values, H: list[NDArray[np.float64]] | None
) -> NDArray[np.float64]:
    """Whitened, robustly weighted errors of one epoch's DFSs, shape (n,) [-], for a factor with a unit noise model.

    Row ``i`` gives ``sqrt(w_i) (h(state, uav_i) + offset + bias_i - z_i) / sigma_i`` with ``w_i`` the
    M-estimator's weight at that row's whitened error, and Jacobian rows scaled alike, so the linear
    factor GTSAM builds from it is, row for row, what :func:`doppler_factor` with
    ``noiseModel.Robust`` linearises to (``NoiseModelFactor::linearize``: whiten by ``1/sigma``,
    then ``Robust::reweight`` by ``sqrt(weight(|b|))``; the same products in the same order, so
    equal to the last bit in tests/test_graph.py). The weight is a constant of each linearisation in
    both (IRLS; GTSAM does not differentiate it either), so iSAM2, which only ever linearises
    factors, solves the same systems at the same points. What differs: the factor's nonlinear
    ``error()`` is ``0.5 sum w_i e_i^2`` at the weights of the point asked, not ``sum rho(e_i)``;
    Gauss-Newton iSAM2 (as used online) never reads it.
    """
    rows = plan.rows
    state = values.atVector(plan.keys[0])
    predicted, jacobian = rows.evaluate_state(state)
    if plan.scattered is not None:
        # Copies: the shared evaluation's cache holds the direct path's values.
        index, share = plan.scattered
        predicted, jacobian = predicted.copy(), jacobian.copy()
        predicted[index], jacobian[index] = scattered_doppler_and_jacobian(
            np.broadcast_to(state, (len(index), 4)), rows.uav_position_m[index], rows.uav_velocity_mps[index],
            rows.carrier_hz, rows.emitter_altitude_m, share,
        )  # fmt: skip
    error = predicted - rows.doppler_hz
    if plan.additive is not None:
        scalars = np.array([*map(values.atDouble, plan.scalar_keys), 0.0])
        for term in plan.additive:
            error += scalars[term]
    whitened = error * plan.inv_sigma
    scale = _sqrt_weight(plan, whitened)
    if scale is not None:
        whitened *= scale
    if H is not None:
        if scale is None:
            H[0] = jacobian * plan.inv_sigma_column
            for i, column in enumerate(plan.columns, start=1):
                H[i] = column * plan.inv_sigma_column
        else:
            row_scale = scale[:, None]
            H[0] = jacobian * plan.inv_sigma_column * row_scale
            for i, column in enumerate(plan.columns, start=1):
                H[i] = column * plan.inv_sigma_column * row_scale
    return whitened


def _sqrt_weight(plan: EpochRowsPlan, whitened: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """``sqrt(w)`` of each row's M-estimator weight at its whitened error (None: Gaussian, weight 1)."""
    if plan.loss == "none":
        return None
    if plan.loss == "huber":
        # GTSAM's Huber weight, 1 inside k and k/|e| beyond (k/max(|e|, k) is exactly 1.0 inside).
        return np.sqrt(plan.threshold / np.maximum(np.abs(whitened), plan.threshold))
    return np.sqrt(robust_loss_and_weight(np.abs(whitened), plan.loss, plan.threshold)[1])


def epoch_doppler_factor(
    rows: DopplerRows, sigma_hz, additive_keys, loss: str, threshold: float, velocity_share=None
) -> gtsam.CustomFactor:
    """All DFSs of one epoch in one factor (one Python call per linearisation instead of one per row)."""
    plan = EpochRowsPlan(rows, sigma_hz, additive_keys, loss, threshold, velocity_share)
    error_fn = functools.partial(epoch_doppler_error, plan)
    return gtsam.CustomFactor(unit_noise(len(rows)), plan.keys, error_fn)


@functools.lru_cache(maxsize=1024)
def doppler_noise_model(sigma_hz: float, loss: str, threshold: float) -> gtsam.noiseModel.Base:
    """Noise model of one DFS: ``sigma_hz`` [Hz] wrapped in the named M-estimator (threshold in sigmas)."""
    base = gtsam.noiseModel.Isotropic.Sigma(1, sigma_hz)
    if loss == "none":
        return base
    return gtsam.noiseModel.Robust.Create(M_ESTIMATORS[loss].Create(threshold), base)


def doppler_factors(
    rows: DopplerRows, sigma_hz, additive_keys, loss: str, threshold: float, velocity_share=None
) -> list:
    """One Doppler factor per row of ``rows`` with the given robust loss (and velocity share per row, default 1)."""
    share = np.ones(len(rows)) if velocity_share is None else np.asarray(velocity_share, float)
    return [
        doppler_factor(rows, row, extra, doppler_noise_model(float(sigma), loss, threshold), float(kept))
        for row, (sigma, extra, kept) in enumerate(zip(sigma_hz, additive_keys, share, strict=True))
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
