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
    positions = np.array([e.position_m for e in estimates])
    covariance = np.full((4, 4), np.nan)
    covariance[:2, :2] = sum(e.covariance[:2, :2] for e in estimates) / len(estimates)
    return Estimate(time_s, np.array([*positions.mean(axis=0), np.nan, np.nan]), covariance)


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

    def step(self, epoch: EpochInput) -> dict[str, Estimate]:
        current = {name: e for name, e in epoch.upstream.items() if method_of(name) == self._source}
        if not current:
            return {}
        chosen = list(current.values())
        if self._los_only:
            # Keyed by the source's track name of each UAV, as ``current`` is.
            sensed = {
                track_name(self._source, str(uav)): state
                for uav, state in zip(epoch.measurements.uav, epoch.sensed_state, strict=True)
            }
            # A UAV not heard this epoch keeps the state it was last sensed in.
            self._last_state.update(sensed)
            los = [e for name, e in current.items() if self._last_state.get(name, Propagation.LOS) != Propagation.NLOS]
            chosen = los or chosen
        return {self._name: mean_estimate(epoch.time_s, chosen)}

    def no_estimate_reason(self, track: str) -> str | None:
        """A mean has nothing only when no UAV ever had an estimate to average."""
        return f"no {self._source} estimate of any UAV to average"

    def finish(self) -> dict[str, Track]:
        return {}
