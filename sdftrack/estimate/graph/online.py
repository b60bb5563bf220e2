"""The online smoother: iSAM2 over the last ``lag_s`` of a :class:`~sdftrack.estimate.graph.book.FactorBook`.

Only the bookkeeping of the incremental smoother lives here: which factors enter at each epoch,
where they sit in iSAM2 (to switch a loss, revise a record's rows or swap a motion step later), the
timestamps that decide marginalisation, and the innovations that scale the reported covariance. The
manoeuvre decisions are :class:`~sdftrack.estimate.graph.manoeuvre.ManoeuvreSearch`'s.
"""

from __future__ import annotations

from collections import deque

import gtsam
import numpy as np
from numpy.typing import NDArray

from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.graph.book import EpochRecord, FactorBook
from sdftrack.estimate.graph.factors import NON_CONVEX_LOSSES
from sdftrack.estimate.graph.keys import state_key
from sdftrack.estimate.graph.manoeuvre import ManoeuvreSearch
from sdftrack.estimate.graph.motion_factors import motion_factor, prediction_model
from sdftrack.types import Estimate


def relinearize_thresholds(spec) -> gtsam.ISAM2ThresholdMap:
    """Per-kind iSAM2 relinearisation thresholds from a :class:`~sdftrack.scenario.schema.GraphSpec`.

    The Doppler model is linear in the velocity, the offset and the bias, and curves on the scale
    of the emitter-UAV range in position, so positions tolerate metres before a relinearisation.
    """
    thresholds = gtsam.ISAM2ThresholdMap()
    position, velocity = spec.relinearize_position_m, spec.relinearize_velocity_mps
    thresholds.insert(("x", np.array([position, position, velocity, velocity])))
    thresholds.insert(("o", np.array([spec.relinearize_frequency_hz])))
    thresholds.insert(("b", np.array([spec.relinearize_frequency_hz])))
    thresholds.insert(("d", np.array([spec.relinearize_frequency_hz])))  # linear: any threshold is exact
    return thresholds


class OnlineGraph:
    """iSAM2 fixed-lag smoother over the records of a :class:`FactorBook`.

    Parameters
    ----------
    context : TrackingContext
    book : FactorBook
        The records, and the rows' assignment in force (:meth:`FactorBook.assignment`).
    """

    def __init__(self, context: TrackingContext, book: FactorBook) -> None:
        self.context = context
        self.book = book
        self.spec = context.spec.graph
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(relinearize_thresholds(self.spec))
        params.relinearizeSkip = self.spec.relinearize_skip
        self.smoother = gtsam.IncrementalFixedLagSmoother(self.spec.lag_s, params)
        self.loss = self.spec.robust_loss
        self.threshold = self.spec.robust_threshold
        self.warm_start = self.loss in NON_CONVEX_LOSSES and self.spec.warm_start_s > 0
        self.entry_loss = "huber" if self.warm_start else self.loss
        self.entry_threshold = self.spec.warm_start_huber_threshold if self.warm_start else self.threshold
        self._stationary = context.stationary
        self.initialised = False
        self.last_record: EpochRecord | None = None
        self._last_state: NDArray[np.float64] | None = None
        self._last_offset = 0.0
        self._last_drift = 0.0
        # (time the Huber factors entered, record): due for the chosen loss ``warm_start_s`` later
        self._pending_switch: deque[tuple[float, EpochRecord]] = deque()
        # record index -> (iSAM2 indices of its Doppler factors, whether they carry the chosen loss)
        self._doppler_indices: dict[int, tuple[list[int], bool]] = {}
        self._window_epochs = int(np.ceil(self.spec.lag_s / context.interval_s)) + 2
        self._covariance: NDArray[np.float64] | None = None
        self._offset_variance = 0.0
        #: Innovation-based variance factor (EWMA of the LOS rows' clipped NIS over about ``lag_s``).
        self.variance_factor = 1.0
        #: The stop-and-go model's manoeuvre search (None with CV only or a stationary emitter).
        self.manoeuvres: ManoeuvreSearch | None = None
        if self.spec.manoeuvre_rate_per_s > 0 and not context.stationary:
            self.manoeuvres = ManoeuvreSearch(self.spec, context.spec.accel_sigma, context.interval_s)
        # record index -> iSAM2 index of the motion factor of the step into it (stop-and-go only)
        self._motion_indices: dict[int, int] = {}
        # Records waiting to settle before the error model learns from their residuals.
        self._to_learn: deque[EpochRecord] = deque()

    @property
    def manoeuvre_times_s(self) -> list[float]:
        """Times [s] of the epochs whose step into them was tried as a manoeuvre (kept or not)."""
        return list(self.manoeuvres.tried_times_s) if self.manoeuvres is not None else []

    @property
    def warm_start_epochs(self) -> list[int]:
        """Epochs whose Doppler factors are still under the warm-start Huber loss, due to switch [-]."""
        return [record.index for _, record in self._pending_switch]

    @property
    def final_loss_epochs(self) -> dict[int, bool]:
        """Epochs in the window -> whether their Doppler factors carry the chosen loss (else the warm start)."""
        return {index: final for index, (_, final) in self._doppler_indices.items()}

    # The first update: the buffered records, the priors, and initial values from the fit.
    def initialise(
        self,
        records: list[EpochRecord],
        initial_values: gtsam.Values,
        priors: list[gtsam.NonlinearFactor],
        motion: dict[int, gtsam.NonlinearFactor] | None = None,
    ) -> None:
        """Enter the buffered records with their priors and initial values, and solve to convergence.

        ``motion`` replaces the CV step into a record (by index) with another motion factor: the manoeuvres a
        manoeuvring start followed (:func:`~sdftrack.estimate.graph.initialise.first_motion_factors`).
        """
        motion = motion or {}
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        stamps: dict[int, float] = {}
        entries = []
        for position, record in enumerate(records):
            factors: list[gtsam.NonlinearFactor] = []
            if position > 0:
                factors += [f for f in (motion.get(record.index, record.motion), record.offset_link) if f is not None]
            for factor in record.bias_factors:
                factors.append(factor)
            for factor in factors:
                graph.add(factor)
            for key in record.new_keys:
                values.insert(
                    key,
                    initial_values.atVector(key) if record.new_keys[key] == "state" else initial_values.atDouble(key),
                )
            entries.append(self._add_doppler(graph, record))
            for key in record.stamp_keys:
                stamps[key] = self._stamp(record.time_s)
        for factor in priors:
            graph.add(factor)
        # Keys used here but created before the buffer: an open bias stretch, or the run's offset variable; and
        # keys kept alive whose factors all lay before it (an open stretch's look-back bias): given their prior.
        for key in [*graph.keyVector(), *stamps]:
            if values.exists(key):
                continue
            if gtsam.Symbol(key).chr() == ord("x"):
                # A stationary emitter's one state, created at the first epoch.
                values.insert(key, initial_values.atVector(key))
                continue
            values.insert(key, initial_values.atDouble(key) if initial_values.exists(key) else 0.0)
            if gtsam.Symbol(key).chr() == ord("b"):
                graph.add(self.book.bias_prior(key))
        # The buffered factors all enter under Huber (the warm start of a non-convex loss).
        self._update(graph, values, stamps, entries, [], records[-1].time_s)
        # iSAM2 takes one Gauss-Newton step per update: iterate the first system to convergence.
        key = records[-1].state_key
        self._converge(key)
        if self.warm_start:
            # The first system is solved to convergence anyway: finish its graduated schedule here (the
            # chosen loss from the Huber solution) rather than switch its factors warm_start_s later.
            graph = gtsam.NonlinearFactorGraph()
            entries, remove = [], []
            self._pending_switch.clear()
            live_after_s = records[-1].time_s - self.spec.lag_s + self.context.interval_s
            for record in records:
                # Records of a start buffer longer than the lag were marginalised in the first update.
                if record.time_s > live_after_s:
                    self._replace_doppler(graph, entries, remove, record, True)
            self._update(graph, gtsam.Values(), {}, entries, remove, records[-1].time_s)
            self._converge(key)
        self.initialised = True
        self.last_record = records[-1]
        self._refresh(records[-1])

    def _converge(self, key: int) -> None:
        """Update until the position of state ``key`` moves less than ``init_step_tolerance_m``."""
        previous = self.smoother.calculateEstimateVector(key)
        for _ in range(self.spec.init_max_iterations):
            self.smoother.update()
            current = self.smoother.calculateEstimateVector(key)
            if np.linalg.norm(current[:2] - previous[:2]) < self.spec.init_step_tolerance_m:
                break
            previous = current

    def _stamp(self, time_s: float) -> float:
        """Smoother timestamp of a variable last used at ``time_s`` [s].

        Stamps are floored to blocks of ``marginalise_every_s``: the smoother then marginalises a
        block of epochs at once, every that many seconds, instead of one epoch every step. Each
        marginalisation re-eliminates the whole window in one batch (every Doppler factor in it is
        linearised again), so this divides that cost by the block length; the window spans
        ``lag_s`` to ``lag_s + marginalise_every_s``.
        """
        block = self.spec.marginalise_every_s
        return float(np.floor(time_s / block + 1e-9) * block) if block > 0 else time_s

    def _add_doppler(self, graph: gtsam.NonlinearFactorGraph, record: EpochRecord, final: bool = False):
        """Append the record's Doppler factors (entry loss, or the chosen loss when ``final``)."""
        loss, threshold = (self.loss, self.threshold) if final else (self.entry_loss, self.entry_threshold)
        positions = []
        for factor in self.book.doppler_factors(record, loss, threshold):
            positions.append(graph.size())
            graph.add(factor)
        return record, positions, final or not self.warm_start

    def _update(self, graph, values, stamps, entries, remove, now_s: float) -> list[int]:
        """One smoother update with the new factors; returns their iSAM2 indices (in ``graph``'s order)."""
        self.smoother.update(graph, values, stamps, remove)
        # Read before the further iterations below, whose results hold no new factors.
        indices = list(self.smoother.getISAM2Result().getNewFactorsIndices())
        for record, positions, final in entries:
            # Where each record's Doppler factors sit in iSAM2, to switch or revise them later.
            self._doppler_indices[record.index] = ([indices[p] for p in positions], final)
            if not final and positions:
                self._pending_switch.append((now_s, record))
        for _ in range(self.spec.online_iterations - 1):
            self.smoother.update()
        return indices

    def _replace_doppler(self, graph, entries, remove, record: EpochRecord, final: bool) -> None:
        """Swap a live record's Doppler factors for new ones (another loss, or revised rows)."""
        indices, _ = self._doppler_indices.pop(record.index, (None, None))
        if indices is None:
            return
        remove.extend(indices)
        entries.append(self._add_doppler(graph, record, final))

    def add(self, record: EpochRecord, revised: list[EpochRecord] = ()) -> None:
        """Add one new epoch and update the smoother; ``revised`` records had rows re-assigned to a bias."""
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        for factor in (record.offset_link, *record.bias_factors):
            if factor is not None:
                graph.add(factor)
        dt_s = record.time_s - self.last_record.time_s
        predicted = self._last_state.copy()
        if not self._stationary:
            predicted[:2] += dt_s * predicted[2:4]
        for key, kind in record.new_keys.items():
            if kind == "state":
                values.insert(key, predicted)
            elif kind == "offset":
                values.insert(key, self._last_offset + dt_s * self._last_drift)
            elif kind == "drift":
                values.insert(key, self._last_drift)
            else:
                previous = record.bias_previous.get(key)
                start = self.smoother.calculateEstimateDouble(previous) if previous is not None else 0.0
                values.insert(key, start)
        largest_nis = self._track_innovations(record, predicted, dt_s)
        remove: list[int] = []
        # Records still well inside the window (older ones are being marginalised).
        live_after_s = record.time_s - self.spec.lag_s + self.context.interval_s
        switched: list[tuple[int, int]] = []
        motion = record.motion
        manoeuvres = self.manoeuvres
        step_s = max(dt_s, 1e-6)
        current = 0
        if manoeuvres is not None:
            decision = manoeuvres.decide(
                record.index,
                record.time_s,
                largest_nis,
                bool((~self.book.assignment(record).biased).any()),
                live_after_s,
                lambda index: self.smoother.calculateEstimateVector(state_key(index)),
            )
            for index, component in decision.swaps:
                remove.append(self._motion_indices[index])
                switched.append((index, graph.size()))
                graph.add(self._step_factor(index, manoeuvres.steps[index].dt_s, component))
            current = decision.current
            if current:
                motion = self._step_factor(record.index, step_s, current)
        motion_position = graph.size()
        if motion is not None:  # none for a stationary emitter (one state)
            graph.add(motion)
        entries = [self._add_doppler(graph, record)]
        stamps = dict.fromkeys(record.stamp_keys, self._stamp(record.time_s))
        for old in revised:
            if old.time_s > live_after_s and old.index != record.index:
                self._replace_doppler(graph, entries, remove, old, self._doppler_indices.get(old.index, (0, True))[1])
        # Graduated schedule: factors that have had warm_start_s under Huber move to the chosen loss.
        while self._pending_switch and record.time_s - self._pending_switch[0][0] >= self.spec.warm_start_s:
            _, old = self._pending_switch.popleft()
            if old.time_s > live_after_s and not self._doppler_indices.get(old.index, (0, True))[1]:
                self._replace_doppler(graph, entries, remove, old, True)
        indices = self._update(graph, values, stamps, entries, remove, record.time_s)
        if manoeuvres is not None:
            self._motion_indices[record.index] = indices[motion_position]
            manoeuvres.add_step(record.index, record.time_s, step_s, current)
            for index, position in switched:
                self._motion_indices[index] = indices[position]
            oldest = record.index - self._window_epochs
            for index in [i for i in self._motion_indices if i < oldest]:
                del self._motion_indices[index]
            manoeuvres.forget_before(oldest)
        for index in [i for i in self._doppler_indices if i < record.index - self._window_epochs]:
            del self._doppler_indices[index]
        self.last_record = record
        self._refresh(record)
        if self.book.error_model.adaptive and record.scaled is not None:
            self._to_learn.append(record)
            self._learn(record.time_s)

    def _learn(self, now_s: float) -> None:
        """Give the learned error model the residuals of the records ``error_model_settle_s`` old, at their smoothed
        estimates: the LOS rows' with their leverage ``H P H^T / sigma^2``, the biased rows' for the bias variogram."""
        model = self.book.error_model
        settle_s = self.spec.error_model_settle_s
        while self._to_learn and now_s - self._to_learn[0].time_s >= settle_s:
            record = self._to_learn.popleft()
            key = record.state_key  # a stationary emitter has one state for every record
            if not len(record.rows) or now_s - record.time_s > settle_s + self.spec.marginalise_every_s:
                continue  # old (after a gap): its state may have left the window
            state = self.smoother.calculateEstimateVector(key)
            predicted, jacobian = record.rows.evaluate_state(state)
            residual = record.rows.doppler_hz - predicted
            if record.offset_key is not None:
                residual = residual - self.smoother.calculateEstimateDouble(record.offset_key)
            assignment = self.book.assignment(record)
            biased = assignment.biased
            los = record.scaled & ~biased
            covariance = self._settled_covariance(key, record.offset_key) if los.any() or biased.any() else None
            if los.any():
                share = self._estimate_share(covariance, jacobian[los])
                model.observe_los(residual[los], share / assignment.sigma_hz[los] ** 2, record.los_sigma_hz[los])
            if biased.any():
                # The horizontal line of sight over the wavelength, u_h / lambda: minus the velocity columns.
                model.observe_nlos(
                    record.time_s, record.uav, biased, residual, -jacobian[:, 2:4], state[2:4], covariance[2:4, 2:4],
                    self.book.settled_bias(record),
                )  # fmt: skip
            else:
                model.observe_nlos(record.time_s, record.uav, biased, residual)

    def _settled_covariance(self, key: int, offset_key: int | None) -> NDArray[np.float64]:
        """The marginal covariance of state ``key`` (4, 4), or its joint one with the carrier offset (5, 5)."""
        if offset_key is None:
            return self.smoother.marginalCovariance(key)
        return self.smoother.getISAM2().jointMarginalCovariance([key, offset_key]).fullMatrix()

    @staticmethod
    def _estimate_share(covariance: NDArray[np.float64], jacobian: NDArray[np.float64]) -> NDArray[np.float64]:
        """Each row's variance of the estimate's prediction ``h(x) + offset`` [Hz^2]: ``g P g^T``, ``g = [H, 1]``.

        With an estimated carrier offset, from the joint marginal of the state and the offset (``covariance``
        (5, 5)): the two trade off (a common offset error is explained by a velocity error), so their covariance is
        strongly negative along ``g`` and the sum of the two marginals' shares over-states it, by up to a hundred
        times on t03 (docs/graph.md, Session 9).
        """
        if len(covariance) == 4:
            return np.einsum("ni,ij,nj->n", jacobian, covariance, jacobian)
        gradient = np.hstack([jacobian, np.ones((len(jacobian), 1))])
        return np.einsum("ni,ij,nj->n", gradient, covariance, gradient)

    def _step_factor(self, index: int, dt_s: float, component: int) -> gtsam.LinearContainerFactor:
        """The linear motion factor of the step into record ``index``: the steady, jump or turn component (the
        turn's std from the current estimate of the speed before the step)."""
        previous = self.smoother.calculateEstimateVector(state_key(index - 1)) if component == 2 else None
        jump = self.manoeuvres.jump_sigma_mps(component, previous)
        return motion_factor(state_key(index - 1), state_key(index), dt_s, self.context.spec.accel_sigma, jump)

    def _track_innovations(self, record: EpochRecord, predicted: NDArray[np.float64], dt_s: float) -> float:
        """Update :attr:`variance_factor` from the normalised innovations of the rows without a bias.

        ``nis = (z - h(x_pred) - offset)^2 / (H P_pred H^T + sigma^2 + var(offset))`` with
        ``P_pred = F P F^T + Q``, clipped at ``nis_clip`` (gross outliers are the robust loss's
        business) and averaged over about ``lag_s``. The Doppler model is evaluated at the predicted
        state the new factors are then linearised at, so the shared evaluation is reused. Returns the
        largest of those NIS scaled for the manoeuvre alarm (:meth:`ManoeuvreSearch.scaled_nis`) [-].
        """
        rows = record.rows
        assignment = self.book.assignment(record)
        plain = ~assignment.biased
        if self._covariance is None or not plain.any():
            return 0.0
        model, jacobian = rows.evaluate_state(predicted)
        transition, process = prediction_model(round(dt_s, 9), self.context.spec.accel_sigma, self._stationary)
        predicted_covariance = transition @ self._covariance @ transition.T + process
        variance = np.einsum("ni,ij,nj->n", jacobian, predicted_covariance, jacobian) + assignment.sigma_hz**2
        innovation = rows.doppler_hz - model
        if record.offset_key is not None:
            innovation -= self._last_offset + dt_s * self._last_drift
        nis = (innovation**2 / (variance + self._offset_variance))[plain]
        weight = min(1.0, self.context.interval_s / self.spec.lag_s)
        clipped = np.minimum(nis, self.spec.nis_clip)
        if self.spec.covariance_inflation:
            self.variance_factor = (1 - weight) * self.variance_factor + weight * float(np.mean(clipped))
        if self.manoeuvres is None:
            return 0.0
        return self.manoeuvres.scaled_nis(record.uav[plain], nis, clipped)

    def _refresh(self, record: EpochRecord) -> None:
        self._last_state = self.smoother.calculateEstimateVector(record.state_key)
        if record.offset_key is not None:
            self._last_offset = self.smoother.calculateEstimateDouble(record.offset_key)
        if record.drift_key is not None:
            self._last_drift = self.smoother.calculateEstimateDouble(record.drift_key)

    def estimate(self, record: EpochRecord) -> Estimate:
        """The current state estimate with its marginal covariance."""
        covariance = self.smoother.marginalCovariance(record.state_key)
        self._covariance = covariance
        offset, offset_std = float("nan"), float("nan")
        if record.offset_key is not None:
            offset = self._last_offset
            self._offset_variance = float(self.smoother.marginalCovariance(record.offset_key)[0, 0])
            offset_std = float(np.sqrt(self._offset_variance))
        # Reported (not used inside): the marginal scaled up when the innovations say it is optimistic.
        scale = max(1.0, self.variance_factor) if self.spec.covariance_inflation else 1.0
        return Estimate(record.time_s, self._last_state.copy(), covariance * scale, offset, offset_std * np.sqrt(scale))
