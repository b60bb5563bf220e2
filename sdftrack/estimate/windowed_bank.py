"""The windowed SDF solver for every UAV: one compiled call per epoch (issue 16).

The solver itself (the closed form, the refinement, the choice among fits, the covariance) is
documented in :mod:`sdftrack.estimate.windowed`, which also re-exports :class:`WindowedSolverBank`.
This file holds the bank's state (per-UAV ring buffers and counters in arrays, one row per UAV
slot) and the Python around :func:`sdftrack.estimate.windowed_bank_kernel.epoch_kernel`: the UAV
slots, the held fixes, and the :class:`~sdftrack.types.Estimate` objects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sdftrack.estimate.base import EpochInput, TrackingContext
from sdftrack.estimate.windowed_hold import held_fix
from sdftrack.estimate.windowed_no_fix import no_fix_reason
from sdftrack.estimate.windowed_peers import PeerCovarianceMatching
from sdftrack.types import Estimate, Propagation, Track

__all__ = ["WindowedFix", "WindowedSolverBank", "fit_covariance"]


@dataclass(frozen=True)
class WindowedFix(Estimate):
    """A windowed fix as reported, with the covariance before the matching between UAVs.

    ``covariance`` is the reported one: the fit's, plus what its stationary model leaves out
    (the consider part), plus the excess learned from the other UAVs' fixes
    (:class:`~sdftrack.estimate.windowed_peers.PeerCovarianceMatching`). ``fit_covariance`` (4, 4)
    is the same without that excess: the EKF starts from it and tests against it, as before the
    matching, so the matching changes what is reported, not the filters.
    """

    fit_covariance: NDArray[np.float64] | None = None


def fit_covariance(estimate: Estimate) -> NDArray[np.float64]:
    """The covariance of a windowed fix before the matching between UAVs (any other estimate: its covariance)."""
    fit = getattr(estimate, "fit_covariance", None)
    return estimate.covariance if fit is None else fit


class WindowedSolverBank:
    """The windowed SDF solver for every UAV: estimates ``windowed:<uav>``.

    One epoch of all UAVs is one compiled call (:func:`windowed_bank_kernel.epoch_kernel`): the DFSs go
    into per-UAV ring buffers, the closed form proposes starts, all starts are refined in one batch,
    each UAV's fit is chosen and its consider covariance computed, with the numbers of
    :class:`WindowedSolver` (the same steps, one UAV at a time; tests/test_windowed.py checks the two
    agree to the bit). The state lives in arrays with one row per UAV slot, grown when a UAV appears.
    """

    def __init__(self, context: TrackingContext) -> None:
        # numba is imported (and its compiled code loaded) only when a windowed stage is built.
        from sdftrack.estimate import windowed_bank_kernel as kernel

        self._kernel = kernel.epoch_kernel
        self._context = context
        spec = context.spec.windowed
        self._spec = spec
        self._settings = (
            float(context.carrier_hz),
            float(context.emitter_altitude_m),
            int(spec.min_pair_separation),
            float(spec.max_normalised_doppler),
            math.radians(spec.straight_tolerance_deg),
            float(context.spec.carrier_offset_sigma_hz),
            int(spec.refine_iterations),
            float(spec.max_position_std_m),
            float(spec.max_range_m),
            float(spec.huber_threshold),
            float(spec.ambiguity_cost_margin),
            0.0 if context.stationary else float(context.spec.ekf.initial_speed_sigma_mps),
            int(spec.speed_min_fixes),
        )
        self._with_offset = context.spec.carrier_offset_sigma_hz > 0
        self._nlos_variance = context.spec.ekf.nlos_bias_sigma_hz**2
        self._horizon_s = spec.window * context.interval_s
        self._slot: dict[str, int] = {}  # UAV id -> its row in the state arrays
        self._names: list[str] = []  # per slot: the track name
        self._last: list[Estimate | None] = []  # per slot: the last new fix, at its solve's time
        self._last_heard_s: list[float] = []  # per slot: time of its latest DFS [s]
        self._slots_of: dict[tuple[str, ...], NDArray[np.int64]] = {}  # an epoch's UAVs -> their slots
        self._ring = np.zeros((0, spec.window, kernel.RING_COLUMNS))
        self._ints = np.zeros((0, kernel.INT_COLUMNS), dtype=np.int64)
        self._floats = np.zeros((0, kernel.FLOAT_COLUMNS))
        self._fixes = np.zeros((0, spec.speed_window, 3))
        self._int_columns = (kernel.INT_COUNT, kernel.INT_SOLVES, kernel.INT_UNSOLVABLE)
        self._peers = PeerCovarianceMatching(spec.peer_window, spec.peer_min_epochs, spec.peer_gate_probability)

    def _slots(self, uavs: list[str]) -> NDArray[np.int64]:
        key = tuple(uavs)
        slots = self._slots_of.get(key)
        if slots is None:
            for uav in uavs:
                if uav not in self._slot:
                    self._new_slot(uav)
            slots = self._slots_of[key] = np.array([self._slot[uav] for uav in uavs], dtype=np.int64)
        return slots

    def _new_slot(self, uav: str) -> None:
        slot = self._slot[uav] = len(self._names)
        self._names.append(f"windowed:{uav}")
        self._last.append(None)
        self._last_heard_s.append(-math.inf)
        if slot == len(self._ints):  # full: double the state arrays
            grow = max(slot, 4)
            self._ring = np.concatenate([self._ring, np.zeros((grow, *self._ring.shape[1:]))])
            self._ints = np.concatenate([self._ints, np.zeros((grow, self._ints.shape[1]), dtype=np.int64)])
            self._floats = np.concatenate([self._floats, np.zeros((grow, self._floats.shape[1]))])
            self._fixes = np.concatenate([self._fixes, np.zeros((grow, *self._fixes.shape[1:]))])

    def step(self, epoch: EpochInput) -> dict[str, Estimate]:
        time_s = epoch.time_s
        if len(epoch.measurements):
            self._solve(epoch)
        last = self._last
        # Every UAV heard within the last window keeps its current fix, so an epoch that
        # misses a UAV (unsynchronised receivers, a short gap) still carries its estimate.
        horizon_s = self._horizon_s
        current = [
            (name, held_fix(fix, time_s))
            for name, fix, heard_s in zip(self._names, last, self._last_heard_s, strict=True)
            if fix is not None and time_s - heard_s <= horizon_s
        ]
        if len(current) < 2:
            return dict(current)
        # What each fix leaves out, learned from the other UAVs' fixes (reported only: the held fixes,
        # their choice and the drift keep the fit's covariance plus the consider part).
        positions = np.array([fix.state[:2] for _, fix in current])
        covariances = np.array([fix.covariance[:2, :2] for _, fix in current])
        excess = self._peers.excess([name for name, _ in current], positions, covariances)
        out: dict[str, Estimate] = {}
        for (name, fix), extra in zip(current, excess, strict=True):
            covariance = fix.covariance
            if extra.any():
                covariance = covariance.copy()
                covariance[:2, :2] += extra
            out[name] = WindowedFix(
                time_s, fix.state, covariance, fix.carrier_offset_hz, fix.carrier_offset_std_hz, fix.covariance
            )
        return out

    def _solve(self, epoch: EpochInput) -> None:
        """Buffer the epoch's rows, solve, and update each UAV's current fix (new, or the last one held)."""
        rows = epoch.measurements
        time_s = epoch.time_s
        slots = self._slots(rows.uav.tolist())
        chosen, fix_xy, fix_covariance, offset, offset_std, speed_sigma, sensitivity = self._kernel(
            slots,
            float(time_s),
            np.ascontiguousarray(rows.position_m, dtype=np.float64),
            np.ascontiguousarray(rows.velocity_mps, dtype=np.float64),
            np.ascontiguousarray(rows.doppler_hz, dtype=np.float64),
            np.ascontiguousarray(epoch.sigma_hz, dtype=np.float64),
            (epoch.sensed_state == Propagation.NLOS).astype(np.float64),
            self._ring,
            self._ints,
            self._floats,
            self._fixes,
            *self._settings,
        )
        slot_list = slots.tolist()
        for slot in slot_list:
            # A UAV without a new fix holds its last one (``step`` reports it, carried to the epoch).
            self._last_heard_s[slot] = time_s
        if len(sensitivity):
            self._publish(
                time_s, slot_list, chosen, fix_xy, fix_covariance, offset, offset_std, speed_sigma, sensitivity
            )

    def _publish(self, time_s, slot_list, chosen, fix_xy, fix_covariance, offset, offset_std, speed_sigma, sensitivity):
        """The new fixes: each chosen fit, its covariance plus what the stationary fit leaves out.

        The velocity is not estimated (NaN) but its prior is part of the fix's error: the covariance
        carries it, so a user (the EKF's start) can condition on a velocity. As
        :meth:`WindowedSolver.publish`, in numpy over the epoch's fixes (the same BLAS products).
        """
        index = np.flatnonzero(chosen)
        speed_variance = [s**2 for s in speed_sigma[index].tolist()]
        variances = np.empty((len(index), 1, 3))
        variances[:, 0, 0] = variances[:, 0, 1] = speed_variance
        variances[:, 0, 2] = self._nlos_variance
        scaled = sensitivity * variances
        unmodelled = scaled @ sensitivity.transpose(0, 2, 1)
        covariance = np.full((len(index), 4, 4), np.nan)
        covariance[:, :2, :2] = fix_covariance[index] + unmodelled[:, :2, :2]
        covariance[:, :2, 2:] = scaled[:, :2, :2]
        covariance[:, 2:, :2] = scaled[:, :2, :2].transpose(0, 2, 1)
        covariance[:, 2, 2] = covariance[:, 3, 3] = speed_variance
        covariance[:, 2, 3] = covariance[:, 3, 2] = 0.0
        state = np.full((len(index), 4), np.nan)
        state[:, :2] = fix_xy[index]
        offsets = offset[index].tolist()
        offset_stds = offset_std[index].tolist()
        if self._with_offset:
            offset_stds = [math.sqrt(s**2 + u) for s, u in zip(offset_stds, unmodelled[:, 2, 2].tolist(), strict=True)]
        last = self._last
        for c, row in enumerate(index.tolist()):
            last[slot_list[row]] = Estimate(time_s, state[c], covariance[c], offsets[c], offset_stds[c])

    def no_estimate_reason(self, track: str) -> str | None:
        """Why ``windowed:<uav>`` has no estimate (see :meth:`WindowedSolver.no_fix_reason`)."""
        slot = self._slot.get(track.split(":", 1)[-1])
        if slot is None:
            return "no DFS from this UAV"
        count, solves, unsolvable = (int(self._ints[slot, column]) for column in self._int_columns)
        return no_fix_reason(self._spec, self._last[slot] is not None, count, solves, unsolvable)

    def finish(self) -> dict[str, Track]:
        return {}
