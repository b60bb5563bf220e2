"""Robust (Huber) nonlinear least squares on arrays: weights, cost, and one batched Levenberg-Marquardt routine.

The routine fits many independent problems at once (one per start or window, the leading axis), each
with its own damping, accepting a step only where it lowers that problem's robust cost. It knows
nothing of the model: the caller gives the normalised residuals and their design matrix.

Users: the factor graph's multi-start fit (:func:`sdftrack.estimate.graph.initialise.fit_constant_velocity_track`).
Two other loops stay, each for a reason given where it is: the windowed solver's step-limited
Gauss-Newton (:func:`sdftrack.estimate.windowed.refine`) and the batch smoother's Levenberg-Marquardt on
GTSAM graphs (:func:`sdftrack.estimate.graph.batch.levenberg_marquardt`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["LeastSquaresFit", "huber_cost", "huber_weights", "robust_levenberg_marquardt", "weighted_normal"]


def huber_weights(residual: NDArray[np.float64], k: float) -> NDArray[np.float64]:
    """Iteratively-reweighted least-squares weights of the Huber loss at threshold ``k`` [sigmas]: ``min(1, k/|r|)``."""
    magnitude = np.abs(residual)
    return np.where(magnitude <= k, 1.0, k / np.maximum(magnitude, 1e-12))


def huber_cost(residual: NDArray[np.float64], k: float) -> NDArray[np.float64]:
    """Huber ``rho`` summed over the last axis of normalised residuals ``residual`` (threshold ``k`` [sigmas]) [-]."""
    magnitude = np.abs(residual)
    return np.sum(np.where(magnitude <= k, 0.5 * residual**2, k * (magnitude - 0.5 * k)), axis=-1)


def weighted_normal(design: NDArray[np.float64], weight: NDArray[np.float64]) -> NDArray[np.float64]:
    """Normal matrices ``A^T W A`` (B, m, m) of designs ``A`` (B, n, m) with row weights ``W`` (B, n)."""
    return np.einsum("cni,cn,cnj->cij", design, weight, design)


@dataclass(frozen=True)
class LeastSquaresFit:
    """Outcome of :func:`robust_levenberg_marquardt`, per problem (leading axis B).

    Attributes
    ----------
    params : ndarray (B, p)
        Fitted parameters.
    residual : ndarray (B, n)
        Normalised residuals ``(z - h) / sigma`` at them [-].
    model : ndarray (B, ...)
        What ``evaluate`` returned beside the residuals at them (e.g. the model's Jacobian).
    cost : ndarray (B,)
        Robust cost ``sum rho(residual)`` [-].
    """

    params: NDArray[np.float64]
    residual: NDArray[np.float64]
    model: NDArray[np.float64]
    cost: NDArray[np.float64]


def robust_levenberg_marquardt(
    evaluate: Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]],
    design_of: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]],
    params: NDArray[np.float64],
    free: NDArray[np.bool_],
    iterations: int,
    huber_k: float,
    initial_damping: float = 1e-3,
) -> LeastSquaresFit:
    """Huber-reweighted Levenberg-Marquardt (Marquardt's diagonal scaling) of a batch of problems at once.

    Each iteration solves ``(A^T W A + lambda (diag(A^T W A) + 1e-9)) dp = A^T W r`` per problem, with
    ``W`` the Huber weights at the current residuals, and keeps the step where it lowers the robust cost
    (then ``lambda *= 0.3``, else ``lambda *= 10``).

    Parameters
    ----------
    evaluate : callable
        ``params (B, p) -> (residual (B, n), model (B, ...))``: normalised residuals ``(z - h) / sigma`` and
        whatever the design needs (e.g. the model's Jacobian), both indexable by problem.
    design_of : callable
        ``(model, residual) -> A (B, n, m)``: derivative of ``h / sigma`` by the ``m`` free parameters.
    params : ndarray (B, p)
        Start parameters (not modified).
    free : ndarray (p,) of bool
        The parameters fitted (``m`` of them); the others stay as given.
    iterations : int
        Iterations, each one trial step per problem [-].
    huber_k : float
        Huber threshold [sigmas].
    initial_damping : float
        Starting lambda of every problem [-].
    """
    params = np.array(params, float)
    eye = np.eye(int(free.sum()))
    r, model = evaluate(params)
    cost = huber_cost(r, huber_k)
    damping = np.full(len(params), initial_damping)
    for _ in range(iterations):
        design = design_of(model, r)
        weight = huber_weights(r, huber_k)
        normal = weighted_normal(design, weight)
        gradient = np.einsum("cni,cn,cn->ci", design, weight, r)
        diagonal = np.einsum("cii->ci", normal)
        lhs = normal + (damping[:, None] * (diagonal + 1e-9))[:, :, None] * eye
        step = np.linalg.solve(lhs, gradient[..., None])[..., 0]
        trial = params.copy()
        trial[:, free] += step
        trial_r, trial_model = evaluate(trial)
        trial_cost = huber_cost(trial_r, huber_k)
        better = trial_cost < cost
        params[better], model[better], r[better], cost[better] = (
            trial[better],
            trial_model[better],
            trial_r[better],
            trial_cost[better],
        )
        damping = np.where(better, damping * 0.3, damping * 10.0)
    return LeastSquaresFit(params, r, model, cost)
