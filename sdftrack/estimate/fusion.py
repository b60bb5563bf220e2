"""Fusion baselines of the founding paper: the arithmetic and the LOS-weighted mean of per-UAV positions."""

from __future__ import annotations

import numpy as np

from sdftrack.estimate.base import EpochInput, TrackingContext
from sdftrack.methods import method_of, track_name
from sdftrack.types import Estimate, Propagation, Track


def mean_estimate(time_s: float, estimates: list[Estimate]) -> Estimate:
    """Mean position of several UAVs' estimates, covariance ``sum(P_i) / M``: an upper bound whatever their correlation.

    The per-UAV errors are not independent (every windowed fit absorbs the same emitter motion, every
    UAV's NLOS stretch the same streets), so ``sum(P_i) / M^2`` was optimistic. Without the cross
    covariances, ``Cov(mean) = sum_ij C_ij / M^2 <= sum(P_i) / M`` holds for any correlation (the
    difference is ``sum_i Cov(x_i - mean) / M >= 0``), with equality for fully correlated errors.
    """
    # In Python floats, summed in order from the first: the numbers numpy's mean and sum give, without
    # their per-call cost on a handful of 2-vectors.
    count = len(estimates)
    x, y = estimates[0].state[:2].tolist()
    (c00, c01), (c10, c11) = estimates[0].covariance[:2, :2].tolist()
    for estimate in estimates[1:]:
        ex, ey = estimate.state[:2].tolist()
        (e00, e01), (e10, e11) = estimate.covariance[:2, :2].tolist()
        x, y, c00, c01, c10, c11 = x + ex, y + ey, c00 + e00, c01 + e01, c10 + e10, c11 + e11
    covariance = np.full((4, 4), np.nan)
    covariance[:2, :2] = ((c00 / count, c01 / count), (c10 / count, c11 / count))
    return Estimate(time_s, np.array([x / count, y / count, np.nan, np.nan]), covariance)


class MeanFusion:
    """Arithmetic mean of the current per-UAV positions of one source (``windowed`` or ``ekf``).

    ``source`` is a per-UAV method of :mod:`sdftrack.methods`, ``name`` the fused track's name.

    With ``los_only`` it is the paper's weighted mean: only the UAVs that sensing
    judges LOS/OLOS at this epoch (or that report no power) take part; when every
    UAV is judged NLOS it falls back to the arithmetic mean of all.
    """

    def __init__(self, context: TrackingContext, source: str, name: str, los_only: bool) -> None:
        self._source, self._name, self._los_only = source, name, los_only
        self._last_state: dict[str, int] = {}
        self._is_source: dict[str, bool] = {}  # track name -> one of the source's (names recur every epoch)
        self._track_of: dict[str, str] = {}  # UAV id -> the source's track name of it

    def step(self, epoch: EpochInput) -> dict[str, Estimate]:
        is_source = self._is_source
        for name in epoch.upstream.keys() - is_source.keys():
            is_source[name] = method_of(name) == self._source
        current = {name: e for name, e in epoch.upstream.items() if is_source[name]}
        if not current:
            return {}
        chosen = list(current.values())
        if self._los_only:
            # Keyed by the source's track name of each UAV, as ``current`` is.
            track_of = self._track_of
            uavs, states = np.asarray(epoch.measurements.uav).tolist(), np.asarray(epoch.sensed_state).tolist()
            for uav, state in zip(uavs, states, strict=True):
                track = track_of.get(uav)
                if track is None:
                    track = track_of[uav] = track_name(self._source, str(uav))
                # A UAV not heard this epoch keeps the state it was last sensed in.
                self._last_state[track] = state
            los = [e for name, e in current.items() if self._last_state.get(name, Propagation.LOS) != Propagation.NLOS]
            chosen = los or chosen
        return {self._name: mean_estimate(epoch.time_s, chosen)}

    def no_estimate_reason(self, track: str) -> str | None:
        """A mean has nothing only when no UAV ever had an estimate to average."""
        return f"no {self._source} estimate of any UAV to average"

    def finish(self) -> dict[str, Track]:
        return {}
