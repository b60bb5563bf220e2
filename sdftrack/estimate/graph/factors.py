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

from sdftrack.doppler import planar_doppler_and_jacobian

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
