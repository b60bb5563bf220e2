"""The share of the emitter's velocity an NLOS DFS carries, learned from the graph's settled NLOS residuals.

A path scattered near the emitter keeps only a share ``s`` of the emitter's own motion along the line of sight:
its DFS is ``(f0/c) (v_uav - s v_emitter) . u`` (plus a bias). ``s = 1`` is the direct path's (a bias that does
not follow the emitter's motion: the measurement-mode simulator's); ``s = 0`` is scattering all round the emitter,
whose Doppler spread has a zero mean (Clarke's model: the signal-mode simulator's scatterers at uniform angles).
Against the direct-path model an NLOS row's residual at the estimate is

    ``r = b + (1 - s) m + w``,  ``m = (u . v_emitter) / lambda``,

with ``b`` the stretch's bias (a random walk) and ``w`` white. :class:`VelocityShareFilter` is a Kalman filter on
``[1 - s, b_1, ..., b_K]`` (one bias per UAV's current stretch, a walk of the learned intensity; ``1 - s`` constant,
its information forgotten as the error model's rows are): the likelihood of ``s`` with each stretch's bias
integrated out, so a bias that drifts with the geometry by chance over one stretch is not taken for a share.

Only rows whose bias is past its stretch's onset enter (the onset's blocks are linked loosely, a look-back bias may
be LOS). ``m`` is computed from the estimate, whose velocity error is in ``r`` too (``s`` times it): each row's
noise holds that error's variance under the estimate's velocity covariance (the effective-variance way with an
uncertain regressor), so a row whose ``m`` the estimate barely knows weighs little.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


class VelocityShareFilter:
    """Kalman filter on the lost share ``1 - s`` and the current bias of each UAV's NLOS stretch.

    Parameters
    ----------
    spec : GraphSpec
        ``nlos_velocity_share`` (the prior), ``error_model_velocity_share_sigma`` (its std),
        ``error_model_velocity_share_huber`` and ``error_model_memory_rows`` (the forgetting).
    interval_s : float
        Nominal DFS interval [s]: a UAV's stretch ends when it skips more than one.
    """

    def __init__(self, spec, interval_s: float) -> None:
        self._huber = float(spec.error_model_velocity_share_huber)
        self._forget = 1.0 - 1.0 / float(spec.error_model_memory_rows)
        self._gap_s = 1.5 * float(interval_s)
        # [1 - s, the UAVs' stretch biases...]: the prior of 1 - s first, a bias slot per UAV as it is first seen.
        self._mean = np.array([1.0 - float(spec.nlos_velocity_share)])
        self._covariance = np.array([[float(spec.error_model_velocity_share_sigma) ** 2]])
        self._slot: dict[str, int] = {}
        self._last_s: dict[str, float] = {}

    @property
    def lost_share(self) -> float:
        """The estimate of ``1 - s``, clipped to 0-1 [-]."""
        return min(max(float(self._mean[0]), 0.0), 1.0)

    def observe(
        self,
        time_s: float,
        uav: NDArray[np.str_],
        residual_hz: NDArray[np.float64],
        motion_hz: NDArray[np.float64],
        motion_variance_hz2: NDArray[np.float64],
        white_sigma_hz: float,
        walk_hz_per_sqrt_s: float,
        bias_sigma_hz: float,
    ) -> None:
        """One epoch's settled NLOS rows (those past their stretch's onset) at the estimate.

        Parameters
        ----------
        time_s : float
            The epoch [s].
        uav, residual_hz : ndarray (k,)
            Each row's UAV and residual ``z - h(x) - offset`` against the direct-path model [Hz].
        motion_hz, motion_variance_hz2 : ndarray (k,)
            Each row's ``m = (u . v) / lambda`` at the estimate [Hz] and its variance under the estimate's velocity
            covariance [Hz^2].
        white_sigma_hz, walk_hz_per_sqrt_s, bias_sigma_hz : float
            The error model's NLOS white std [Hz], bias walk [Hz/sqrt(s)] and bias std [Hz] as learned now.
        """
        white2 = max(white_sigma_hz, 1e-6) ** 2
        rows = zip(map(str, uav), residual_hz.tolist(), motion_hz.tolist(), motion_variance_hz2.tolist(), strict=True)
        for name, residual, motion, motion_variance in rows:
            if not np.isfinite(residual):
                continue
            slot = self._slot_for(name, time_s, walk_hz_per_sqrt_s, bias_sigma_hz)
            # The estimate's error in m is in the residual too (up to its whole size): the row's noise holds it.
            self._update(slot, motion, residual, white2 + motion_variance)
            self._last_s[name] = time_s

    def _slot_for(self, name: str, time_s: float, walk: float, bias_sigma_hz: float) -> int:
        """The state index of the UAV's stretch bias, predicted to ``time_s``: a new stretch after a break."""
        slot = self._slot.get(name)
        if slot is None:
            slot = len(self._mean)
            self._slot[name] = slot
            self._mean = np.append(self._mean, 0.0)
            grown = np.zeros((slot + 1, slot + 1))
            grown[:slot, :slot] = self._covariance
            self._covariance = grown
        last = self._last_s.get(name)
        if last is None or time_s - last > self._gap_s:
            # A new stretch: its bias is unknown, independent of everything so far.
            self._mean[slot] = 0.0
            self._covariance[slot, :] = 0.0
            self._covariance[:, slot] = 0.0
            self._covariance[slot, slot] = bias_sigma_hz**2
        else:
            self._covariance[slot, slot] += walk**2 * (time_s - last)
        # The share's information is forgotten as the error model's rows are.
        self._covariance[0, 0] /= self._forget
        return slot

    def _update(self, slot: int, motion: float, residual: float, white2: float) -> None:
        """Scalar update with ``r = (1 - s) m + b_slot + w``; a row whose innovation exceeds ``huber`` stds is
        down-weighted (its noise scaled up to keep that influence)."""
        gain_rows = self._covariance[:, 0] * motion + self._covariance[:, slot]
        variance = motion * gain_rows[0] + gain_rows[slot] + white2
        innovation = residual - (self._mean[0] * motion + self._mean[slot])
        ratio = abs(innovation) / np.sqrt(variance)
        if ratio > self._huber:
            variance += (ratio / self._huber - 1.0) * variance
        gain = gain_rows / variance
        self._mean = self._mean + gain * innovation
        self._covariance = self._covariance - np.outer(gain, gain_rows)
