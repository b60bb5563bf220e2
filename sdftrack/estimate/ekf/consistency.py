"""Consistency measures of a Kalman filter: NEES of its state, NIS of its innovations."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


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
