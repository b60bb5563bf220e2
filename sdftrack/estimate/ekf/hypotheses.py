"""The hypotheses a UAV's filter starts from: the mirror about the UAV's track, the velocity components, merging."""

from __future__ import annotations

import functools
import math
from collections import deque

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sdftrack.estimate.ekf.filters import GatedFilter


class Hypothesis:
    """One filter with its accumulated log-likelihood and its recent NIS (for the divergence test)."""

    def __init__(self, label: str, filter_: GatedFilter, divergence_window: int) -> None:
        self.label = label
        self.filter = filter_
        self.log_likelihood = 0.0
        self.recent_nis: deque[float] = deque(maxlen=divergence_window)


#: Up to this many hypotheses the pair bound of :func:`close_pairs` is cheaper in Python floats than in numpy [-].
#: Not a model constant: it picks between two exact implementations of the same test, for speed only.
_PYTHON_PAIRS_MAX = 4


@functools.lru_cache(maxsize=64)
def _upper_triangle(count: int) -> NDArray[np.bool_]:
    """``mask[i, j] = i < j`` for ``count`` items (read-only, shared)."""
    mask = np.triu(np.ones((count, count), dtype=bool), 1)
    mask.flags.writeable = False
    return mask


def close_pairs(
    states: list[NDArray[np.float64]],
    covariances: list[NDArray[np.float64]],
    distance2: float,
    bound_margin: float,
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
    bound_margin : float
        Relative margin on the bound (``EkfSpec.merge_bound_margin``): a pair within it is solved [-].

    Returns
    -------
    set of (int, int)
        The close pairs: ``d^T (P_j + P_i)^-1 d < distance2`` with ``d = x_j - x_i``.
    """
    count = len(states)
    limit = distance2 * (1.0 + bound_margin)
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
    if speed < 1e-6:  # a hovering UAV has no track to mirror about (a degenerate case, not a tuning choice)
        return None
    direction = velocity / speed
    reflection = 2.0 * np.outer(direction, direction) - np.eye(2)
    origin = np.asarray(uav_position_m, float)[:2]
    mirrored = origin + reflection @ (np.asarray(position_m, float) - origin)
    return mirrored, reflection @ position_covariance @ reflection.T


def tangential_velocity_components(
    speed_sigma_mps: float, count: int, span_sigmas: float
) -> tuple[NDArray[np.float64], float, NDArray[np.float64]]:
    """A Gaussian sum for the zero-mean velocity prior along one axis.

    Parameters
    ----------
    speed_sigma_mps : float
        Std of the prior being split [m/s].
    count : int
        Number of components (odd; 1: no split).
    span_sigmas : float
        The means span +- this many prior stds (``EkfSpec.velocity_span_sigmas``) [-].

    Returns
    -------
    means_mps : ndarray (count,)
        Component means, evenly spaced over +-``span_sigmas`` sigma [m/s].
    sigma_mps : float
        Std of each component [m/s].
    log_weights : ndarray (count,)
        Normalised log weights; truncated at +-2 sigma the mixture keeps about 0.85 of the prior's variance.
    """
    if count <= 1:
        return np.zeros(1), speed_sigma_mps, np.zeros(1)
    spacing = 2 * span_sigmas * speed_sigma_mps / (count - 1)
    # Neighbours overlap at one sigma; never as wide as the prior itself (few components).
    sigma = min(0.5 * spacing, speed_sigma_mps / math.sqrt(2.0))
    means = (np.arange(count) - (count - 1) / 2) * spacing
    log_weights = -0.5 * means**2 / (speed_sigma_mps**2 - sigma**2)
    log_weights -= np.log(np.sum(np.exp(log_weights)))
    return means, sigma, log_weights
