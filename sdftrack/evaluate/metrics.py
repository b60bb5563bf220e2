"""Error metrics of tracks against the truth, per run and over Monte Carlo runs."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sdftrack.types import Propagation, Track, Truth

#: chi-square(2) quantile of the 2-sigma (95 %) ellipse of a 2-D position.
CHI2_2D_95 = 5.991464547107979


def errors_on_grid(track: Track, truth: Truth) -> NDArray[np.float64]:
    """Horizontal position error on the truth's epoch grid [m]; NaN where the track has no estimate."""
    errors = np.full(len(truth.time_s), np.nan)
    if len(track) == 0:
        return errors
    index = np.clip(np.searchsorted(truth.time_s, track.time_s - 1e-6), 0, len(truth.time_s) - 1)
    on_grid = np.abs(truth.time_s[index] - track.time_s) < 1e-6
    index, positions = index[on_grid], track.position_m[on_grid]
    errors[index] = np.linalg.norm(positions - truth.emitter_position_m[index, :2], axis=1)
    return errors


def inside_two_sigma_on_grid(track: Track, truth: Truth) -> NDArray[np.float64]:
    """1 where the true position lies inside the track's reported 2-sigma ellipse, 0 outside, NaN unknown."""
    inside = np.full(len(truth.time_s), np.nan)
    if len(track) == 0:
        return inside
    index = np.clip(np.searchsorted(truth.time_s, track.time_s - 1e-6), 0, len(truth.time_s) - 1)
    on_grid = np.abs(truth.time_s[index] - track.time_s) < 1e-6
    covariance = track.covariance[on_grid][:, :2, :2]
    error = track.position_m[on_grid] - truth.emitter_position_m[index[on_grid], :2]
    known = np.all(np.isfinite(covariance), axis=(1, 2))
    mahalanobis = np.full(len(error), np.nan)
    if known.any():
        solved = np.linalg.solve(covariance[known], error[known][..., None])[..., 0]
        mahalanobis[known] = np.sum(error[known] * solved, axis=1)
    inside[index[on_grid]] = np.where(np.isfinite(mahalanobis), (mahalanobis <= CHI2_2D_95).astype(float), np.nan)
    return inside


def confusion_counts(true_state: NDArray[np.int64], sensed_state: NDArray[np.int64]) -> dict[str, int]:
    """NLOS-detection counts: true NLOS/LOS (OLOS counted as LOS) against sensed."""
    true_nlos = true_state == Propagation.NLOS
    sensed_nlos = sensed_state == Propagation.NLOS
    return {
        "nlos_sensed_nlos": int(np.sum(true_nlos & sensed_nlos)),
        "nlos_sensed_los": int(np.sum(true_nlos & ~sensed_nlos)),
        "los_sensed_nlos": int(np.sum(~true_nlos & sensed_nlos)),
        "los_sensed_los": int(np.sum(~true_nlos & ~sensed_nlos)),
    }


def summarise_errors(errors: NDArray[np.float64]) -> dict[str, float]:
    """Summary of an error array (runs, epochs) with NaN where no estimate.

    ``mean_error_m``: mean over runs and epochs; ``rmse_m``: root mean square over
    runs and epochs; ``coverage``: share of (run, epoch) with an estimate.
    """
    finite = np.isfinite(errors)
    if not finite.any():
        return {"mean_error_m": float("nan"), "rmse_m": float("nan"), "median_error_m": float("nan"), "coverage": 0.0}
    values = errors[finite]
    return {
        "mean_error_m": float(values.mean()),
        "rmse_m": float(np.sqrt(np.mean(values**2))),
        "median_error_m": float(np.median(values)),
        "coverage": float(finite.mean()),
    }


def rms_over_runs(errors: NDArray[np.float64]) -> NDArray[np.float64]:
    """RMS error over Monte Carlo runs at each epoch (NaN where no run has an estimate) [m]."""
    finite = np.isfinite(errors)
    squared = np.where(finite, errors**2, 0.0).sum(axis=0)
    count = finite.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.sqrt(squared / np.maximum(count, 1)), np.nan)
