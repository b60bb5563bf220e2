"""The bank of per-UAV filters: the pipeline's method ``ekf``, its DFSs assimilated in batched model calls."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from sdftrack.estimate.base import EpochInput, TrackingContext
from sdftrack.estimate.ekf.filters import DopplerEkf, UpdateRecord
from sdftrack.estimate.ekf.hypotheses import Hypothesis
from sdftrack.estimate.ekf.model import FilterConfig
from sdftrack.estimate.ekf.uav_tracker import UavTracker, excess_covariances, windowed_position_covariances
from sdftrack.estimate.windowed_peers import PeerCovarianceMatching
from sdftrack.methods import ekf_name, windowed_name
from sdftrack.types import Estimate, Propagation, Track

#: ``Propagation.NLOS`` as a plain int: numpy compares an int array with it 3x faster than with the IntEnum.
_NLOS = int(Propagation.NLOS)


class EkfBank:
    """Per-UAV Kalman filters producing ``ekf:<uav>`` estimates (the pipeline's method ``ekf``).

    Each UAV's filter starts at the first epoch with a usable ``windowed:<uav>``
    estimate upstream, as hypotheses: that estimate and its mirror about the UAV's
    track, each with ``velocity_hypotheses`` components of the zero-mean velocity
    prior (std ``initial_speed_sigma_mps``). Per DFS: predict with the
    nearly-constant-velocity model over the actual step, gate (``R = sigma_hz^2``,
    inflated by ``outlier_inflation`` beyond the ``gate_probability`` chi-square
    gate), update. Hypotheses more than ``mirror_llr_threshold`` below the best in
    accumulated log-likelihood are dropped, duplicates merged; the most likely is
    reported. A UAV is re-initialised from the current windowed estimate when its
    reported hypothesis diverges: mean clipped NIS over the last
    ``divergence_window`` DFSs above ``divergence_nis``, or its position outside the
    windowed fix (``windowed_disagreement_sigma``) for ``divergence_window`` LOS
    epochs running.

    The bank's memory per UAV is bounded (issue 16): the hypotheses, each with its last
    ``divergence_window`` NIS values (all the divergence test needs), and the
    ``consistency_window`` epochs of covariance matching. A caller that wants every NIS
    (consistency checks) passes ``nis_observer`` and keeps what it needs.

    Parameters
    ----------
    context : TrackingContext
    nis_observer : callable (uav, time [s], nis [-]) -> None, optional
        Called with the NIS (dof 1, nominal R) of every DFS update of each UAV's reported
        hypothesis (chosen before the update).

    Attributes
    ----------
    reinitialisation_count : dict str -> int
        How often each UAV's filter was re-initialised after a divergence [-].
    first_reinitialisation_s : dict str -> float
        Time of each UAV's first re-initialisation [s] (absent: none yet).
    """

    def __init__(
        self, context: TrackingContext, nis_observer: Callable[[str, float, float], None] | None = None
    ) -> None:
        self.context = context
        self.spec = context.spec.ekf
        self.config = FilterConfig.from_context(context)
        self._fallback_sigma_hz = context.spec.noise.nlos_sigma_hz
        self._trackers: dict[str, UavTracker] = {}
        self._nis_observer = nis_observer
        self.reinitialisation_count: dict[str, int] = {}
        self.first_reinitialisation_s: dict[str, float] = {}
        self._peers = PeerCovarianceMatching(
            self.spec.peer_window, self.spec.peer_min_epochs, self.spec.peer_gate_probability
        )

    @staticmethod
    def method_name(uav: str) -> str:
        """Track name of one UAV's filter (``ekf:<uav>``, :func:`sdftrack.methods.ekf_name`)."""
        return ekf_name(uav)

    def hypothesis_count(self, uav: str) -> int:
        """How many hypotheses the UAV's filter currently runs (0 before initialisation)."""
        return len(self.hypotheses(uav))

    def hypotheses(self, uav: str) -> tuple[Hypothesis, ...]:
        """The hypotheses the UAV's filter currently runs, most likely first after a pruning (none before start)."""
        tracker = self._trackers.get(uav)
        return tuple(tracker.hypotheses) if tracker else ()

    def step(self, epoch: EpochInput) -> dict[str, Estimate]:
        """Assimilate this epoch's DFSs; answer ``ekf:<uav>`` for every UAV with an initialised filter."""
        rows = epoch.measurements
        # Rows as Python values once per epoch: on a handful of rows, numpy's per-call overhead dominates.
        uavs = [str(uav) for uav in rows.uav.tolist()]
        doppler_hz, positions_m = rows.doppler_hz.tolist(), rows.position_m.tolist()
        nlos_mask = np.asarray(epoch.sensed_state) == _NLOS
        nlos_rows = nlos_mask.tolist()
        pending: list[tuple[UavTracker, int]] = []
        started_now: set[str] = set()
        for row, uav in enumerate(uavs):
            if not (math.isfinite(doppler_hz[row]) and all(map(math.isfinite, positions_m[row]))):
                continue
            if uav in started_now:
                continue
            tracker = self._trackers.get(uav)
            if tracker is not None:
                pending.append((tracker, row))
                continue
            windowed = epoch.upstream.get(windowed_name(uav))
            if windowed is None:
                continue
            candidate = UavTracker(uav, self.config, self.spec, self.context)
            if candidate.initialise(epoch.time_s, windowed, rows.position_m[row], rows.velocity_mps[row]):
                # The windowed estimate already holds this epoch's DFS: the filter starts after it.
                self._trackers[uav] = candidate
                self.reinitialisation_count[uav] = 0
                started_now.add(uav)
        if pending:
            self._assimilate(epoch, pending, nlos_mask)
        sensed_nlos = {uav for uav, nlos in zip(uavs, nlos_rows, strict=True) if nlos}
        compared = []
        for uav, tracker in self._trackers.items():
            windowed = epoch.upstream.get(tracker.windowed_name)
            if windowed is not None and uav not in started_now and uav not in sensed_nlos:
                compared.append((tracker, windowed))
        if compared:
            # The windowed fixes' 2x2 solves of every UAV in one batched call (same numbers, fewer calls).
            gains = windowed_position_covariances([windowed for _, windowed in compared])
            for (tracker, windowed), covariances in zip(compared, gains, strict=True):
                tracker.compare_with_windowed(windowed, covariances)
        for tracker in self._trackers.values():
            if tracker.diverged:
                self._reinitialise(tracker, epoch)
        trackers = list(self._trackers.values())
        stale = [tracker for tracker in trackers if tracker.excess_is_stale]
        if stale:
            for tracker, excess in zip(stale, excess_covariances(stale), strict=True):
                tracker.set_excess(excess)
        reported = {tracker.method_name: tracker.reported_estimate(epoch.time_s) for tracker in trackers}
        if len(reported) < 2:
            return reported
        # What each filter's estimate leaves out, learned from the other UAVs' filters (reported only).
        names = list(reported)
        positions = np.array([estimate.state[:2] for estimate in reported.values()])
        covariances = np.array([estimate.covariance[:2, :2] for estimate in reported.values()])
        for name, extra in zip(names, self._peers.excess(names, positions, covariances), strict=True):
            if extra.any():
                estimate = reported[name]
                covariance = estimate.covariance.copy()
                covariance[:2, :2] += extra
                reported[name] = Estimate(
                    estimate.time_s,
                    estimate.state,
                    covariance,
                    estimate.carrier_offset_hz,
                    estimate.carrier_offset_std_hz,
                )
        return reported

    def finish(self) -> dict[str, Track]:
        """The filters answer online only: nothing more at the end."""
        return {}

    def _assimilate(
        self, epoch: EpochInput, pending: list[tuple[UavTracker, int]], nlos_mask: NDArray[np.bool_]
    ) -> None:
        """Predict and update every hypothesis, the Doppler model evaluated in one call per round.

        A round holds at most one DFS per UAV; a UAV with several DFSs in one epoch takes several rounds.
        ``nlos_mask`` tells per row whether sensing called it NLOS.
        """
        times_s = epoch.measurements.time_s.tolist()
        sigmas_hz = np.asarray(epoch.sigma_hz, float).tolist()
        nlos_rows = nlos_mask.tolist()
        while pending:
            round_rows, later, in_round = [], [], set()
            for tracker, row in pending:
                (later if tracker.uav in in_round else round_rows).append((tracker, row))
                in_round.add(tracker.uav)
            pending = later
            # Every hypothesis's filter of the round with its DFS row and sigma.
            filters, filter_rows, filter_sigmas = [], [], []
            batched = self.spec.variant == "ekf"
            for tracker, row in round_rows:
                sigma = sigmas_hz[row]
                if not (math.isfinite(sigma) and sigma > 0):
                    sigma = self._fallback_sigma_hz
                if batched:
                    filters += tracker.enter_dfs(nlos_rows[row])
                else:
                    filters += tracker.predict(times_s[row], nlos_rows[row])
                count = len(tracker.hypotheses)
                filter_rows += [row] * count
                filter_sigmas += [sigma] * count
            if not filters:
                return
            if batched:
                updates = self._update_ekfs(epoch, filters, filter_rows, filter_sigmas, nlos_mask)
            else:
                updates = self._update_ukfs(epoch, filters, filter_rows, filter_sigmas, nlos_mask)
            # Each tracker's hypotheses are consecutive in the round, in their order.
            start = 0
            for tracker, _ in round_rows:
                stop = start + len(tracker.hypotheses)
                reported = tracker.assimilated(updates[start:stop])
                if self._nis_observer is not None:
                    self._nis_observer(tracker.uav, reported.time_s, reported.nis)
                start = stop

    def _update_ekfs(self, epoch, filters, filter_rows, filter_sigmas, nlos_mask) -> list[UpdateRecord]:
        """Predict and update the round's EKFs: the model, ``H P H^T`` and filterpy's algebra each in one stacked call.

        One point per hypothesis, its prior mean (the stacked predicted states).
        """
        rows = epoch.measurements
        times_s, doppler_hz = rows.time_s.tolist(), rows.doppler_hz.tolist()
        row_of_point = np.array(filter_rows)
        states, covariances = DopplerEkf.predict_many(filters, [times_s[row] for row in filter_rows])
        uav_position, uav_velocity = rows.position_m[row_of_point], rows.velocity_mps[row_of_point]
        values, jacobians = self.config.doppler_and_jacobian(
            states, uav_position, uav_velocity, nlos_mask[row_of_point]
        )
        # H P H^T of every hypothesis in one call, for the gates.
        variances = np.einsum("ij,ijk,ik->i", jacobians, covariances, jacobians).tolist()
        measured = [doppler_hz[row] for row in filter_rows]
        return DopplerEkf.update_many(
            filters, states, covariances, measured, filter_sigmas, values, jacobians, variances
        )

    def _update_ukfs(self, epoch, filters, filter_rows, filter_sigmas, nlos_mask) -> list[UpdateRecord]:
        """Update the round's (predicted) UKFs, the model at every sigma point of the round in one call."""
        rows = epoch.measurements
        doppler_hz = rows.doppler_hz.tolist()
        point_sets = [f.measurement_points() for f in filters]
        counts = [len(points) for points in point_sets]
        points, row_of_point = np.concatenate(point_sets), np.repeat(filter_rows, counts)
        uav_position, uav_velocity = rows.position_m[row_of_point], rows.velocity_mps[row_of_point]
        values = self.config.doppler_hz(points, uav_position, uav_velocity, nlos_mask[row_of_point])
        parts = np.split(values, np.cumsum(counts)[:-1])
        return [
            f.update(doppler_hz[row], sigma, part)
            for f, row, sigma, part in zip(filters, filter_rows, filter_sigmas, parts, strict=True)
        ]

    def _reinitialise(self, tracker: UavTracker, epoch: EpochInput) -> None:
        """Restart a diverged UAV from this epoch's windowed estimate (kept diverged until one exists)."""
        windowed = epoch.upstream.get(tracker.windowed_name)
        rows = epoch.measurements
        index = np.flatnonzero(rows.uav == tracker.uav)
        if windowed is None or len(index) == 0:
            return
        row = index[-1]
        if tracker.initialise(epoch.time_s, windowed, rows.position_m[row], rows.velocity_mps[row]):
            self.reinitialisation_count[tracker.uav] += 1
            self.first_reinitialisation_s.setdefault(tracker.uav, epoch.time_s)
