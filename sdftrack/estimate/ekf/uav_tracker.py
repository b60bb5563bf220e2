"""The filter of one UAV: its hypotheses, their pruning, and the two divergence tests."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.ekf.filters import FILTER_CLASSES, GatedFilter, UpdateRecord
from sdftrack.estimate.ekf.hypotheses import (
    Hypothesis,
    close_pairs,
    mirror_about_track,
    tangential_velocity_components,
)
from sdftrack.estimate.ekf.model import FilterConfig
from sdftrack.estimate.windowed_bank import fit_covariance
from sdftrack.methods import ekf_name, windowed_name
from sdftrack.scenario.schema import EkfSpec
from sdftrack.types import Estimate


def windowed_velocity_gain(windowed: Estimate) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How the windowed fix depends on the emitter's velocity: ``(K, P_given_v, P_pp)``.

    The windowed solver's covariance holds what its stationary fit leaves out, the emitter's
    velocity among it: the velocity prior in its velocity block, the cross terms beside it. The
    fix of an emitter moving at ``v`` is then ``p + K v`` with ``K = P_pv P_vv^-1`` (2, 2) [s], of
    covariance ``P_pp - K P_vp`` [m^2]; ``P_pp`` is the fix's whole error. Without a usable velocity
    block ``K = 0`` and both covariances are ``P_pp``.
    """
    covariance = np.asarray(fit_covariance(windowed), float)
    position = covariance[:2, :2]
    velocity, cross = covariance[2:4, 2:4], covariance[:2, 2:4]
    if not (np.all(np.isfinite(velocity)) and np.all(np.isfinite(cross))) or np.linalg.det(velocity) <= 0:
        return np.zeros((2, 2)), position, position
    gain = np.linalg.solve(velocity, cross.T).T
    return gain, position - gain @ cross.T, position


def windowed_position_covariances(windowed: list[Estimate]) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(P_given_v, P_pp)`` of :func:`windowed_velocity_gain` for several windowed fixes, in batched calls.

    numpy's ``det``, ``solve`` and ``matmul`` on a stack run the same LAPACK/BLAS call per matrix
    as on one matrix, so the numbers are :func:`windowed_velocity_gain`'s; the stack saves
    numpy.linalg's per-call checks (most of the cost on 2x2 blocks).
    """
    covariances = np.array([fit_covariance(estimate) for estimate in windowed], float)
    positions = covariances[:, :2, :2]
    velocities, crosses = covariances[:, 2:4, 2:4], covariances[:, :2, 2:4]
    # Rows 0-3 of columns 2-3: the cross and the velocity blocks, checked in one call.
    finite = np.isfinite(covariances[:, :4, 2:4]).all(axis=(1, 2))
    usable = np.zeros(len(windowed), bool)
    if finite.any():
        usable[finite] = np.linalg.det(velocities[finite]) > 0
    given_velocity = positions.copy()
    if usable.any():
        cross = crosses[usable]
        gains = np.linalg.solve(velocities[usable], cross.transpose(0, 2, 1)).transpose(0, 2, 1)
        given_velocity[usable] = positions[usable] - gains @ cross.transpose(0, 2, 1)
    return list(zip(given_velocity, positions, strict=True))


def excess_covariances(trackers: list[UavTracker]) -> list[np.ndarray]:
    """:attr:`UavTracker.excess_covariance` of several trackers, the eigendecompositions in one batched call.

    The positive part of each window's mean ``(e e^T - P_filter - P_windowed)`` (2, 2) [m^2]; numpy's
    ``eigh`` and ``matmul`` on a stack run the same LAPACK/BLAS call per matrix as on one matrix.
    """
    zero = np.zeros((2, 2))
    zero.flags.writeable = False
    means = [tracker.matching_mean for tracker in trackers]
    known = [mean for mean in means if mean is not None]
    if not known:
        return [zero] * len(trackers)
    values, vectors = np.linalg.eigh(np.array([[[xx, xy], [xy, yy]] for xx, xy, yy in known]))
    excess = list((vectors * np.maximum(values, 0.0)[:, None, :]) @ vectors.transpose(0, 2, 1))
    for matrix in excess:
        matrix.flags.writeable = False
    return [zero if mean is None else excess.pop(0) for mean in means]


class UavTracker:
    """The hypotheses of one UAV: windowed solution and mirror, each split over the tangential velocity."""

    def __init__(self, uav: str, config: FilterConfig, spec: EkfSpec, context: TrackingContext) -> None:
        self.uav = uav
        self.config = config
        self.spec = spec
        self.context = context
        self.hypotheses: list[Hypothesis] = []
        self.diverged = False
        self.in_nlos = False
        self.disagreeing_epochs = 0
        self.method_name = ekf_name(uav)
        self.windowed_name = windowed_name(uav)
        self._windowed_floor_m2 = spec.windowed_position_floor_m**2
        # The most likely hypothesis, kept until a log-likelihood or the set of hypotheses changes.
        self._best: Hypothesis | None = None
        # Covariance matching against the windowed fix: per recent LOS epoch the upper triangles of
        # e e^T - P_windowed - P_filter [m^2] (e: filter minus windowed position), bounded.
        self._matching: deque[tuple[float, float, float]] = deque(maxlen=spec.consistency_window)
        self._matching_sums = [0.0, 0.0, 0.0]
        self._excess: np.ndarray | None = None
        self._has_excess = False  # any nonzero entry in _excess (kept with it)

    @property
    def best(self) -> Hypothesis:
        """The most likely hypothesis; on a tie (a straight flight: exact symmetry) the windowed solver's side."""
        if self._best is None:
            tie_break = self.spec.tie_break_nats
            self._best = max(
                self.hypotheses, key=lambda h: h.log_likelihood + (tie_break if h.label == "windowed" else 0)
            )
        return self._best

    def initialise(self, time_s: float, windowed: Estimate, uav_position_m, uav_velocity_mps) -> bool:
        """Start the hypotheses from a windowed estimate; False when it has no usable position."""
        position = np.asarray(windowed.state[:2], float)
        if not np.all(np.isfinite(position)):
            return False
        # Given the velocity: the filter carries the velocity itself (docs/ekf.md).
        _, position_covariance, _ = windowed_velocity_gain(windowed)
        if not (np.all(np.isfinite(position_covariance)) and np.all(np.linalg.eigvalsh(position_covariance) > 0)):
            position_covariance = np.eye(2) * self.spec.initial_position_sigma_m**2
        # The windowed fit assumes a stationary emitter and white DFS errors: its covariance is
        # often optimistic by an order of magnitude, so it is floored before the filter trusts it.
        position_covariance = position_covariance + np.eye(2) * self.spec.windowed_position_floor_m**2
        starts = [("windowed", position, position_covariance, 0.0)]
        mirrored = mirror_about_track(position, position_covariance, uav_position_m, uav_velocity_mps)
        if mirrored is not None:
            starts.append(("mirror", *mirrored, -self.spec.mirror_prior_log_odds))
        filter_class = FILTER_CLASSES[self.spec.variant]
        self.hypotheses = []
        for label, start_position, start_covariance, start_log_weight in starts:
            for state, covariance, log_weight in self._initial_states(
                start_position, start_covariance, windowed, np.asarray(uav_position_m, float)
            ):
                hypothesis = Hypothesis(
                    label, filter_class(self.config, state, covariance, time_s), self.spec.divergence_window
                )
                hypothesis.log_likelihood = start_log_weight + log_weight
                self.hypotheses.append(hypothesis)
        self._best = None
        self.diverged = False
        self.disagreeing_epochs = 0
        self._matching.clear()
        self._matching_sums = [0.0, 0.0, 0.0]
        self._excess = None
        return True

    @property
    def excess_covariance(self) -> np.ndarray:
        """Position covariance (2, 2) [m^2] the filter's own misses, learned by matching it against the windowed fixes.

        Over the last ``consistency_window`` LOS epochs with a windowed fix, the differences ``e`` of
        the filter's and the windowed positions should have ``E[e e^T] = P_filter + P_windowed``
        (independent errors, both honest; the windowed covariance includes what its stationary fit
        leaves out). The excess ``mean(e e^T - P_filter - P_windowed)``, its positive part, is what the
        filter's covariance lacks (covariance matching; cf. Watson et al., RA-L 2020). The two share
        DFSs, so their errors correlate positively and the excess errs low. Zero until the window
        holds ``consistency_min_epochs``. Kept until the window changes (read-only, shared).
        """
        if self._excess is None:
            self.set_excess(excess_covariances([self])[0])
        return self._excess

    @property
    def excess_is_stale(self) -> bool:
        """The covariance-matching window changed since :attr:`excess_covariance` was last computed."""
        return self._excess is None

    def set_excess(self, excess: np.ndarray) -> None:
        """Store :attr:`excess_covariance` computed by the caller (:func:`excess_covariances`, batched)."""
        self._excess = excess
        self._has_excess = bool(excess.any())

    @property
    def matching_mean(self) -> tuple[float, float, float] | None:
        """Mean (xx, xy, yy) [m^2] of the covariance-matching window; None while it holds too few epochs."""
        count = len(self._matching)
        if count < self.spec.consistency_min_epochs:
            return None
        return tuple(total / count for total in self._matching_sums)

    def reported_estimate(self, time_s: float) -> Estimate:
        """The most likely hypothesis's estimate at ``time_s`` with the spread of all hypotheses' covariance.

        The mean is the most likely hypothesis's; the covariance is the hypothesis mixture's second
        moment about it, ``sum_i w_i (P_i + d_i d_i^T)`` (``w_i`` from the accumulated log-likelihoods,
        ``d_i`` the difference of means), so a mirror or velocity component still alive widens it, then
        plus :attr:`excess_covariance` on the position.

        The mixture is summed over stacked arrays, one numpy call per term for all hypotheses
        (the same sums, in the same order, as one :class:`Estimate` per hypothesis gave).
        """
        best = self.best
        hypotheses = self.hypotheses
        if len(hypotheses) > 1 and all(h.filter.time_s >= time_s for h in hypotheses):
            state, covariance, offset, offset_std = self._mixture(best)
            time_s = best.filter.time_s
        else:
            estimate = best.filter.estimate(time_s)
            time_s, state, covariance = estimate.time_s, estimate.state, estimate.covariance
            offset, offset_std = estimate.carrier_offset_hz, estimate.carrier_offset_std_hz
            if len(hypotheses) > 1:
                covariance, offset_std = self._predicted_mixture(best, estimate, time_s)
            else:
                offset_std = math.sqrt(offset_std**2)  # as the mixture's variance gave it (can differ by an ulp)
        excess = self.excess_covariance
        if self._has_excess:
            covariance = covariance.copy()
            covariance[:2, :2] += excess
        return Estimate(time_s, state, covariance, offset, offset_std)

    def _weights(self, best: Hypothesis) -> list[float]:
        """Normalised mixture weights of the hypotheses from their accumulated log-likelihoods."""
        top = best.log_likelihood
        weights = np.array([math.exp(h.log_likelihood - top) for h in self.hypotheses])
        weights /= weights.sum()
        return weights.tolist()

    def _mixture(self, best: Hypothesis) -> tuple[np.ndarray, np.ndarray, float, float]:
        """State, mixture covariance, offset and offset std [Hz] about ``best``, every filter at its own time."""
        layout = self.config.layout
        states = np.array([h.filter.state for h in self.hypotheses])
        covariances = np.array([h.filter.covariance for h in self.hypotheses])
        weights = self._weights(best)
        index = self.hypotheses.index(best)
        full_states, full_covariances = layout.kinematics(states, covariances)
        state = full_states[index]
        difference = full_states - state
        terms = np.array(weights)[:, None, None] * (full_covariances + difference[:, :, None] * difference[:, None, :])
        covariance = terms.sum(axis=0)
        if not layout.has_offset:
            return state, covariance, math.nan, math.nan
        i = layout.offset_index
        offsets = states[:, i].tolist()
        stds = [math.sqrt(max(v, 0.0)) for v in covariances[:, i, i].tolist()]
        offset = offsets[index]
        offset_variance = 0.0
        for weight, other_offset, other_std in zip(weights, offsets, stds, strict=True):
            shift = other_offset - offset
            offset_variance += weight * (other_std**2 + shift**2)
        return state, covariance, offset, math.sqrt(offset_variance)

    def _predicted_mixture(self, best: Hypothesis, estimate: Estimate, time_s: float) -> tuple[np.ndarray, float]:
        """Mixture covariance and offset std [Hz] with the hypotheses predicted to ``time_s`` one by one."""
        covariance = np.zeros_like(estimate.covariance)
        offset_variance = 0.0
        for weight, hypothesis in zip(self._weights(best), self.hypotheses, strict=True):
            other = estimate if hypothesis is best else hypothesis.filter.estimate(time_s)
            difference = other.state - estimate.state
            covariance += weight * (other.covariance + np.outer(difference, difference))
            if math.isfinite(offset_variance):
                offset_shift = other.carrier_offset_hz - estimate.carrier_offset_hz
                offset_variance += weight * (other.carrier_offset_std_hz**2 + offset_shift**2)
        return covariance, math.sqrt(offset_variance)

    def _initial_states(self, position, position_covariance, windowed: Estimate, uav_position_m):
        """Initial (state, covariance, log weight) of each velocity component at one start position.

        The velocity prior (zero mean, ``initial_speed_sigma_mps``) is split along the
        horizontal direction across the line of sight: the DFS fixes the radial velocity at
        once, but the position information hinges on the tangential one, and a single wide
        Gaussian there is far too curved for a linearised update.
        """
        layout = self.config.layout
        state, covariance = np.zeros(layout.dim), np.zeros((layout.dim, layout.dim))
        state[:2], covariance[:2, :2] = position, position_covariance
        if layout.has_offset:
            i = layout.offset_index
            offset, offset_std = windowed.carrier_offset_hz, windowed.carrier_offset_std_hz
            if np.isfinite(offset) and np.isfinite(offset_std) and offset_std > 0:
                state[i], covariance[i, i] = offset, offset_std**2
            else:
                state[i], covariance[i, i] = 0.0, self.context.spec.carrier_offset_sigma_hz**2
        if layout.has_nlos_bias:
            i = layout.nlos_bias_index
            covariance[i, i] = self.config.nlos_bias_sigma_hz**2
        if not layout.moving:
            return [(state, covariance, 0.0)]
        sigma_v = self.spec.initial_speed_sigma_mps
        line_of_sight = position - uav_position_m[:2]
        radial = line_of_sight / max(float(np.hypot(*line_of_sight)), 1e-9)
        tangential = np.array([-radial[1], radial[0]])
        means, sigma_t, log_weights = tangential_velocity_components(
            sigma_v, self.spec.velocity_hypotheses, self.spec.velocity_span_sigmas
        )
        velocity_covariance = sigma_v**2 * np.outer(radial, radial) + sigma_t**2 * np.outer(tangential, tangential)
        components = []
        for mean, log_weight in zip(means, log_weights, strict=True):
            component_state, component_covariance = state.copy(), covariance.copy()
            component_state[2:4] = mean * tangential
            component_covariance[2:4, 2:4] = velocity_covariance
            components.append((component_state, component_covariance, float(log_weight)))
        return components

    def enter_dfs(self, nlos: bool) -> list[GatedFilter]:
        """Before a DFS (``nlos``: sensed NLOS): reset the NLOS bias on a new NLOS stretch; the filters, in order.

        The caller predicts them (:meth:`DopplerEkf.predict_many`); :meth:`predict` does both.
        """
        starts_nlos = nlos and not self.in_nlos
        self.in_nlos = nlos
        if starts_nlos:
            for hypothesis in self.hypotheses:
                hypothesis.filter.reset_nlos_bias()
        return [hypothesis.filter for hypothesis in self.hypotheses]

    def predict(self, time_s: float, nlos: bool) -> list[GatedFilter]:
        """Predict every hypothesis's filter to a DFS at ``time_s`` [s], in order, and return the filters.

        ``nlos``: sensing called this DFS NLOS; the first of a stretch resets the NLOS bias state first.
        """
        starts_nlos = nlos and not self.in_nlos
        self.in_nlos = nlos
        filters = []
        for hypothesis in self.hypotheses:
            if starts_nlos:
                hypothesis.filter.reset_nlos_bias()
            hypothesis.filter.predict(time_s)
            filters.append(hypothesis.filter)
        return filters

    def assimilated(self, updates: list[UpdateRecord]) -> UpdateRecord:
        """Book one DFS's updates (one per hypothesis, in order), prune, and run divergence test 1.

        Returns the update of the reported hypothesis (the most likely one before this DFS).
        """
        reported = updates[self.hypotheses.index(self.best)]
        clip = self.spec.divergence_nis_clip
        for hypothesis, update in zip(self.hypotheses, updates, strict=True):
            hypothesis.log_likelihood += update.log_likelihood
            # Clipped so a single gross outlier cannot trip the divergence test on its own (min()'s rule, inline).
            hypothesis.recent_nis.append(clip if clip < update.nis else update.nis)
        if len(self.hypotheses) > 1:  # a lone hypothesis stays the best one
            self._best = None
            self.prune()
        self.check_divergence()
        return reported

    def prune(self) -> None:
        """Drop hypotheses ruled out by the log-likelihood ratio, and duplicates of a more likely one."""
        if len(self.hypotheses) < 2:
            self._best = self.hypotheses[0] if self.hypotheses else None
            return
        best = self.best
        floor = best.log_likelihood - self.spec.mirror_llr_threshold
        ranked = sorted(
            (h for h in self.hypotheses if h is not best and h.log_likelihood >= floor),
            key=lambda h: -h.log_likelihood,
        )
        kept = [best]
        if ranked:
            candidates = [best, *ranked]
            # Full state: positions alone can look close along a long range-uncertainty axis.
            close = close_pairs(
                [h.filter.state for h in candidates],
                [h.filter.covariance for h in candidates],
                self.spec.hypothesis_merge_sigma**2,
                self.spec.merge_bound_margin,
            )
            kept_index = [0]
            for j in range(1, len(candidates)):
                if not any((i, j) in close for i in kept_index):
                    kept_index.append(j)
            kept = [candidates[i] for i in kept_index]
        self.hypotheses = kept
        # Still the most likely: it heads the list, so max() finds it first on a tie too.
        self._best = best

    def check_divergence(self) -> None:
        """Test 1: the mean clipped NIS of the reported hypothesis over a full window exceeds ``divergence_nis``."""
        recent = self.best.recent_nis
        if len(recent) == recent.maxlen and sum(recent) / len(recent) > self.spec.divergence_nis:
            self.diverged = True

    def compare_with_windowed(
        self, windowed: Estimate, position_covariances: tuple[np.ndarray, np.ndarray] | None = None
    ) -> None:
        """Test 2: the reported position sits outside the windowed fix for ``divergence_window`` LOS epochs running.

        A Doppler-only filter far off can still fit every DFS (the rotation and mirror families of
        SDF geometry), so its NIS stays small: this test catches it. The distance is the Mahalanobis
        distance under both position covariances, the windowed one floored by
        ``windowed_position_floor_m``; only epochs the caller judged LOS/OLOS count.
        ``position_covariances``: the fix's ``(P_given_v, P_pp)`` when the caller has them
        (:func:`windowed_position_covariances`, batched over the UAVs).
        """
        # In Python floats: on 2x2 blocks numpy's per-call overhead is ten times the arithmetic.
        x, y = np.asarray(windowed.state)[:2].tolist()
        if position_covariances is None:
            position_covariances = windowed_velocity_gain(windowed)[1:]
        given_velocity, whole = position_covariances
        (w00, w01), (w10, w11) = given_velocity.tolist()
        (f00, f01), (_, f11) = whole.tolist()
        if not all(map(math.isfinite, (x, y, w00, w01, w10, w11, f00, f01, f11))):
            return
        best = self.best.filter
        (p00, p01), (p10, p11) = best.covariance[:2, :2].tolist()
        best_x, best_y = best.state[:2].tolist()
        floor = self._windowed_floor_m2
        a, b, c, d = p00 + w00 + floor, p01 + w01, p10 + w10, p11 + w11 + floor
        dx, dy = best_x - x, best_y - y
        self._match((dx * dx - f00 - p00, dx * dy - f01 - p01, dy * dy - f11 - p11))
        distance2 = (d * dx * dx - (b + c) * dx * dy + a * dy * dy) / (a * d - b * c)
        apart = distance2 > self.spec.windowed_disagreement_sigma**2
        self.disagreeing_epochs = self.disagreeing_epochs + 1 if apart else 0
        if self.disagreeing_epochs >= self.spec.divergence_window:
            self.diverged = True

    def _match(self, entry: tuple[float, float, float]) -> None:
        """Add one epoch's excess (xx, xy, yy) [m^2] to the covariance-matching window (running sums)."""
        sums = self._matching_sums
        if len(self._matching) == self._matching.maxlen:
            old = self._matching[0]
            for i in range(3):
                sums[i] -= old[i]
        self._matching.append(entry)
        for i in range(3):
            sums[i] += entry[i]
        self._excess = None
