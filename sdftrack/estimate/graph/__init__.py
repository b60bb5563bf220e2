"""Factor-graph fusion of every UAV's DFSs (GTSAM): an online fixed-lag smoother and a batch smoother.

:class:`GraphFusion` is the one entry (methods ``graph`` and ``smoother``); the concerns live in:

``keys``
    the variables: ``x<k>`` the emitter state ``[x, y, vx, vy]`` at epoch ``k`` [m, m, m/s, m/s] (a
    stationary emitter: ``x0`` for the whole run);
    ``o<k>`` the carrier offset [Hz] when the carrier is not known (one per epoch as a random
    walk, with a drift rate ``d<k>`` [Hz/s] when ``carrier_drift_sigma_hz_per_s > 0``, or one for the whole
    run when neither walks nor drifts); ``b<j>`` the DFS bias [Hz]
    of one UAV over one sensed NLOS stretch (constant over the stretch, or piecewise constant over
    blocks linked by a random walk).
``factors``
    a Doppler factor per DFS (a :class:`gtsam.CustomFactor` on the project's one Doppler model,
    :func:`sdftrack.doppler.planar_doppler_and_jacobian`: value and analytic Jacobian), its sigma
    from sensing, wrapped in a robust M-estimator (Huber by default; non-convex ones warm-started
    from Huber).
``motion_factors``
    linear constant-velocity motion factors between consecutive epochs (:mod:`sdftrack.motion`), the
    max-mixture of CV, a stop-and-go velocity jump and a turn scaled by the speed, and the carrier's
    offset-and-drift step.
``book``
    each epoch's variables and factors (random walks of the offset and the biases, bias priors), and
    the NLOS stretches' back-dated biases as events.
``error_model``
    the DFS error model learned online from the residuals: the LOS std (a scale on each row's nominal
    std), the outlier share, and the NLOS bias's white std, level and random-walk intensity.
``search``, ``initialise``
    the global start: a coarse-to-fine search over all UAVs' DFSs out to 100 km, a multi-start robust fit
    of a straight track, its acceptance against the geometry's own resolution, the first prior (the fit's).
``online``, ``manoeuvre``
    :class:`gtsam.IncrementalFixedLagSmoother` (iSAM2 over the last ``lag_s``), whose estimate at ``t``
    uses only the DFSs up to ``t`` (restarted from the buffered epochs if an update is ill-posed), and
    its manoeuvre search.
``batch``
    Levenberg-Marquardt (driven from Python) over every factor of the whole record (a record longer than
    ``smoother_block_s``: in overlapping blocks, each solved during the run once the online pass is past it),
    from the online estimates, with the DFSs evaluated and linearised as arrays.

Both solvers report marginal covariances. Design, measurements and the defaults' reasons: docs/graph.md.
"""

from __future__ import annotations

import warnings

import gtsam
import numpy as np

from sdftrack.estimate.base import EpochInput, TrackingContext
from sdftrack.estimate.graph.archive import EpochRecords, RecordArchive
from sdftrack.estimate.graph.batch import BatchProblem, BlockSmoother, levenberg_marquardt, smooth
from sdftrack.estimate.graph.book import BackdatedBias, EpochRecord, FactorBook, RowAssignment
from sdftrack.estimate.graph.error_model import DopplerErrorModel
from sdftrack.estimate.graph.errors import online_failure
from sdftrack.estimate.graph.estimate_columns import EstimateColumns
from sdftrack.estimate.graph.factors import (
    M_ESTIMATORS,
    NON_CONVEX_LOSSES,
    DopplerRows,
    EpochRowsPlan,
    doppler_error,
    doppler_factor,
    doppler_factors,
    doppler_noise_model,
    epoch_doppler_error,
    epoch_doppler_factor,
    robust_loss_and_weight,
    scattered_doppler_and_jacobian,
)
from sdftrack.estimate.graph.initialise import (
    InitialFit,
    first_motion_factors,
    fit_constant_velocity_track,
    initial_priors,
    insert_track_values,
    manoeuvring_start,
    multi_start_fit,
    start_refusal,
    track_values,
    upstream_candidates,
)
from sdftrack.estimate.graph.keys import STATE_DIM, bias_key, drift_key, offset_key, state_key
from sdftrack.estimate.graph.manoeuvre import ManoeuvreDecision, ManoeuvreSearch, MotionStep
from sdftrack.estimate.graph.motion_factors import (
    MixtureMotion,
    MotionComponent,
    carrier_drift_link,
    component_costs,
    manoeuvre_components,
    manoeuvre_motion_factor,
    mixture_motion_error,
    motion_factor,
    turn_sigma_mps,
)
from sdftrack.estimate.graph.online import OnlineGraph, relinearize_thresholds
from sdftrack.types import Estimate, Track

__all__ = [
    "M_ESTIMATORS",
    "NON_CONVEX_LOSSES",
    "STATE_DIM",
    "BackdatedBias",
    "BatchProblem",
    "BlockSmoother",
    "DopplerErrorModel",
    "DopplerRows",
    "EpochRecord",
    "EpochRecords",
    "EpochRowsPlan",
    "EstimateColumns",
    "FactorBook",
    "GraphFusion",
    "InitialFit",
    "ManoeuvreDecision",
    "ManoeuvreSearch",
    "MixtureMotion",
    "MotionComponent",
    "MotionStep",
    "OnlineGraph",
    "RecordArchive",
    "RowAssignment",
    "bias_key",
    "carrier_drift_link",
    "component_costs",
    "doppler_error",
    "doppler_factor",
    "doppler_factors",
    "doppler_noise_model",
    "drift_key",
    "epoch_doppler_error",
    "epoch_doppler_factor",
    "fit_constant_velocity_track",
    "insert_track_values",
    "levenberg_marquardt",
    "manoeuvre_components",
    "manoeuvre_motion_factor",
    "mixture_motion_error",
    "motion_factor",
    "offset_key",
    "relinearize_thresholds",
    "robust_loss_and_weight",
    "scattered_doppler_and_jacobian",
    "state_key",
    "turn_sigma_mps",
]


class GraphFusion:
    """Factor-graph fusion of all UAVs: method ``graph`` (online) and ``smoother`` (batch).

    Parameters
    ----------
    context : TrackingContext
        Carrier, emitter altitude and the estimator settings (``context.spec.graph``).
    """

    def __init__(self, context: TrackingContext) -> None:
        self.context = context
        self.spec = context.spec.graph
        self.book = FactorBook(context)
        self.online = OnlineGraph(context, self.book)
        self.priors: list[gtsam.NonlinearFactor] = []
        self.init_fit: InitialFit | None = None
        self.init_record: EpochRecord | None = None
        self._online_estimates = EstimateColumns()  # compact: the smoother's start (of its blocks to come)
        self._whole_record = True
        # smoother_blocks_during_run: the blocks solved as the run goes (None until the first record is handed over).
        self._blocks: BlockSmoother | None = None
        # A record is handed to the smoother once nothing revises it: past the look-back of a new NLOS stretch, the
        # rows sensing may judge again and the online window (whose re-scaling the smoother does not read).
        self._settle_s = (
            max(self.spec.lag_s, self.spec.nlos_lookback_s, context.spec.sensing.rejudge_window_s)
            + 2 * context.interval_s
        )
        self._first_time_s: float | None = None  # of the first record
        #: Times the online smoother was restarted after an ill-posed update [-].
        self.restarts = 0
        # Why the last attempt to initialise did not (for no_estimate_reason).
        self._not_started = "no epoch with measurements"
        # The last start attempt's fitted solutions, and the attempts so far (the global search's schedule).
        self._solutions = None
        self._attempts = 0
        self._track = None  # the last attempt's manoeuvring fit (warm start of the next)
        # While the start waits: the last attempt's fit and its epoch's time, sensing's fused reference.
        self._waiting: tuple[float, InitialFit] | None = None
        # Each waiting attempt's fitted state and offset at its epoch, by record index: the smoother's start values
        # for the records older than the accepted start's fitted span (a straight extrapolation over minutes of a
        # turning track lands km off, and Levenberg-Marquardt stays there).
        self._waiting_states: dict[int, tuple[np.ndarray, float]] = {}
        self._fitted_from_s = -np.inf  # first epoch the accepted start fitted [s]

    @property
    def online_estimates(self) -> dict[int, Estimate]:
        """The online estimate of every epoch answered so far, by epoch index (a copy; empty after
        :meth:`drop_whole_record`; with ``smoother_blocks_during_run``, from the smoother's current block on)."""
        return dict(self._online_estimates.items())

    def drop_whole_record(self) -> None:
        """Keep only what the online smoother needs: :meth:`finish` (the smoother) will not be called.

        Records older than ``lag_s`` and ``nlos_lookback_s`` are dropped as new epochs arrive, and
        the online estimates are not kept; the online answers are the same.
        """
        self._whole_record = False
        self._online_estimates.clear()
        self._waiting_states.clear()

    @property
    def retained_records(self) -> int:
        """Epoch records and online estimates held now [-]."""
        return len(self.book.records) + len(self._online_estimates)

    def step(self, epoch: EpochInput) -> dict[str, Estimate]:
        """Add one epoch; answer the online estimate ``{"graph": Estimate}`` once initialised."""
        events = len(self.book.events)
        record = self.book.add(epoch)
        if self._first_time_s is None:
            self._first_time_s = record.time_s
        if self._blocks is not None:
            self._check_settled(self.book.events[events:])
        keep_s = max(self.spec.lag_s, self.spec.nlos_lookback_s)
        if not self.online.initialised:
            keep_s = max(keep_s, self.spec.init_buffer_s)  # the start buffer may grow past the lag
        if self._whole_record:
            self.book.archive_before(record.time_s - keep_s)  # kept for the smoother, compact
        else:
            self.book.forget_before(record.time_s - keep_s)
        if not self.online.initialised:
            if not self._try_initialise(epoch, record):
                return {}
            try:
                estimate = self.online.estimate(record)
            except RuntimeError as error:
                failure = online_failure(error)
                if failure is None:
                    raise
                return self._restart(epoch, record, failure, "its marginal covariance")
        else:
            try:
                self.online.add(record, self.book.pop_revised())
                estimate = self.online.estimate(record)
            except RuntimeError as error:
                failure = online_failure(error)
                if failure is None:
                    raise
                return self._restart(epoch, record, failure, "the update")
        if self._whole_record:
            self._online_estimates[record.index] = estimate
            self._hand_over(record.time_s - self._settle_s, record.time_s - keep_s)
        return {"graph": estimate}

    def _hand_over(self, settled_s: float, online_from_s: float) -> None:
        """Give the smoother the records up to ``settled_s`` [s] (``smoother_blocks_during_run``), and drop those no
        later block reads and the online side (from ``online_from_s`` [s]) does not need."""
        if not self.spec.smoother_blocks_during_run or self.init_fit is None:
            return
        if self._blocks is None and settled_s < self._first_time_s + self.spec.smoother_block_s:
            # A record within one block is solved whole at the end (from the last start's fit, as it always was).
            return
        if self._blocks is None:
            self._blocks = BlockSmoother(self.context, self.book, gtsam.Values(), self._block_prior)
        blocks = self._blocks
        start_s = blocks.start_s
        last = blocks.last_index
        for record in self.book.records.from_index(0 if last is None else last + 1):
            if record.time_s > settled_s:
                break
            blocks.add(record, self.priors, self._start_values)
        if blocks.start_s > start_s:  # a block was solved: its records before the next one's start are not needed
            self.book.drop_before(min(blocks.start_s, online_from_s))
            self._online_estimates.drop_before(self.book.records[0].index)

    def _check_settled(self, events: list) -> None:
        """Say so if ``events`` (of the epoch just added) give a bias to rows of a record handed to the smoother."""
        last = self._blocks.last_index
        late = [e for e in events if last is not None and e.record_index <= last]
        if late:
            warnings.warn(
                f"smoother: {len(late)} DFS(s) of epoch {late[0].record_index} got an NLOS bias after the epoch was "
                "handed to the smoother's blocks; the block solved keeps their earlier assignment",
                RuntimeWarning,
                stacklevel=3,
            )

    def _start_values(self, record: EpochRecord) -> None:
        """A record's start values in the smoother's blocks (:meth:`_insert_start_values`)."""
        self._insert_start_values(self._blocks.values, record, self._online_estimates.get(record.index))

    def _insert_start_values(self, values: gtsam.Values, record: EpochRecord, estimate: Estimate | None) -> None:
        """A record's start values in the smoother: along the start's fit; before that fit's span, where the
        waiting attempt at its epoch fitted it; its online ``estimate`` where it has one."""
        insert_track_values(values, self.init_fit, record, self.init_record.time_s)
        waiting = self._waiting_states.get(record.index) if record.time_s < self._fitted_from_s else None
        if waiting is not None:
            state, offset = waiting
            if record.new_keys.get(record.state_key) == "state":
                values.update(record.state_key, state)
            if record.offset_key is not None and record.new_keys.get(record.offset_key) == "offset":
                values.update(record.offset_key, offset)
        if estimate is not None:
            values.update(record.state_key, estimate.state)
            if record.offset_key is not None and record.new_keys.get(record.offset_key) == "offset":
                values.update(record.offset_key, estimate.carrier_offset_hz)

    def _restart(self, epoch: EpochInput, record: EpochRecord, failure: str, where: str) -> dict[str, Estimate]:
        """Start the online graph afresh from the buffered epochs after an expected GTSAM failure.

        ``failure`` says which (:func:`~sdftrack.estimate.graph.errors.online_failure`): an indeterminate
        system (seen with the Gaussian loss and gross outliers) or the fixed-lag smoother's orphaned key.
        The restart is announced (RuntimeWarning) and counted (:attr:`restarts`). If the fresh start
        fails too, this epoch has no estimate.
        """
        self.restarts += 1
        warnings.warn(
            f"graph: {failure} in {where} at t = {record.time_s:g} s; restarting the online graph from the "
            "buffered epochs",
            RuntimeWarning,
            stacklevel=3,
        )
        self.online = OnlineGraph(self.context, self.book)
        if not self._try_initialise(epoch, record):
            return {}
        try:
            estimate = self.online.estimate(record)
        except RuntimeError as error:
            failure = online_failure(error)
            if failure is None:
                raise
            self.online = OnlineGraph(self.context, self.book)
            self._not_started = f"the restarted graph's marginal covariance failed: {failure}"
            return {}
        if self._whole_record:
            self._online_estimates[record.index] = estimate
        return {"graph": estimate}

    def _buffer(self, now_s: float) -> list[EpochRecord]:
        """The start buffer: the records of the last ``init_buffer_s`` (more than ``lag_s`` when the start is slow)."""
        # The newest records, read from the end (older ones may be archived: building them costs time).
        buffered = []
        for record in reversed(self.book.records):
            if now_s - record.time_s >= self.spec.init_buffer_s:
                break
            buffered.append(record)
        return buffered[::-1]

    def _try_initialise(self, epoch: EpochInput, record: EpochRecord) -> bool:
        """Initialise the online smoother on the start buffer once the global start's fit is accepted."""
        candidates = upstream_candidates(epoch.upstream)
        buffered = self._buffer(record.time_s)
        if len(buffered) < self.spec.init_min_epochs:
            self._not_started = f"fewer than init_min_epochs ({self.spec.init_min_epochs}) epochs buffered"
            return False
        # The whole search every init_search_every_epochs attempts; in between, the last solutions are refit.
        search = self._solutions is None or self._attempts % self.spec.init_search_every_epochs == 0
        self._attempts += 1
        fit = multi_start_fit(
            self.context, self.book, candidates, buffered, record.time_s, self._solutions, search=search
        )
        if fit is not None:
            self._solutions = fit.solutions
        refusal = start_refusal(fit, self.spec)
        track = None
        full = record.time_s - buffered[0].time_s >= self.spec.init_buffer_s - self.context.interval_s - 1e-9
        if (
            refusal is not None
            and fit is not None
            and full
            and fit.variance_factor > self.spec.init_track_max_variance_factor
        ):
            # The straight track, given its whole buffer, refused and does not explain the data (a turn in the
            # buffer widens it): the manoeuvring track, on its own spread. Before that the straight one has its
            # chance (the more informative model while it holds; tried earlier, t03 and t06 started earlier and
            # worse). One the data merely do not resolve yet waits, as before.
            track = manoeuvring_start(self.context, self.book, buffered, record.time_s, fit, self._track, search)
            self._track = track.track if track is not None else None
            track_refusal = start_refusal(track, self.spec) if track is not None else None
            if track is not None and track_refusal is None:
                fit, refusal = track, None
            elif track is not None:
                refusal = f"{refusal}; manoeuvring track: {track_refusal}"
        if refusal is not None:
            self._not_started = refusal
            self._wait_with(record, track if track is not None else fit)
            return False
        self._waiting = None
        previous = self.init_fit, self.init_record, self.priors
        self.init_fit = fit
        self.init_record = record
        self.priors = initial_priors(self.context, record, fit)
        if fit.track is not None:  # the manoeuvring start's horizon: the first system holds what it fitted
            buffered = [r for r in buffered if record.time_s - r.time_s < self.spec.init_track_horizon_s]
        values = track_values(fit, buffered, record.time_s)
        fitted_from_s = self._fitted_from_s
        self._fitted_from_s = buffered[0].time_s
        try:
            motion = first_motion_factors(self.context, fit, buffered, record.time_s)
            self.online.initialise(buffered, values, self.priors, motion)
        except RuntimeError as error:
            failure = online_failure(error)
            if failure is None:
                raise
            # A first system GTSAM could not solve (ill-posed, or the smoother's orphaned key): wait for more data.
            self.online = OnlineGraph(self.context, self.book)
            self.init_fit, self.init_record, self.priors = previous
            self._fitted_from_s = fitted_from_s
            self._not_started = f"the first system failed: {failure}"
            return False
        self.book.pop_revised()  # the first system already holds the revised rows
        return True

    def _wait_with(self, record: EpochRecord, fit: InitialFit | None) -> None:
        """Keep a refused attempt's fit (the manoeuvring one when it was tried): sensing's reference while the start
        waits, and its state at this epoch as the smoother's start value there."""
        self._waiting = None if fit is None else (record.time_s, fit)
        if fit is not None and self._whole_record:
            self._waiting_states[record.index] = (np.asarray(fit.state, float).copy(), fit.carrier_offset_hz)

    def start_estimate(self) -> Estimate | None:
        """While the online graph waits to start: the last start attempt's fit of every UAV's DFSs, at that
        attempt's epoch, with its position covariance (its variance factor applied; velocity block NaN).

        None once started, before any fit, or while the fit is ambiguous (another basin nearly as cheap:
        its covariance then says nothing of where the emitter is).
        """
        if self._waiting is None or self.online.initialised:
            return None
        time_s, fit = self._waiting
        if fit.ambiguity_cost < self.spec.init_ambiguity_cost or not np.isfinite(fit.position_covariance).all():
            return None
        covariance = np.full((STATE_DIM, STATE_DIM), np.nan)
        covariance[:2, :2] = fit.position_covariance
        return Estimate(time_s, np.asarray(fit.state, float).copy(), covariance)

    def no_estimate_reason(self, track: str) -> str | None:
        """Why ``graph`` or ``smoother`` has no estimate: why the online smoother never initialised."""
        if track not in ("graph", "smoother") or self.online.initialised or self.init_fit is not None:
            return None
        return f"the factor graph never initialised: {self._not_started}"

    def finish(self) -> dict[str, Track]:
        """Batch smoothing over the whole record: ``{"smoother": Track}`` (empty if never initialised)."""
        if not self._whole_record:
            raise RuntimeError("the whole record was dropped (drop_whole_record): the smoother cannot run")
        if self.init_fit is None:
            return {}
        return {"smoother": self.smooth()}

    def smooth(self) -> Track:
        """Levenberg-Marquardt over every factor, from the online estimates; marginals at every epoch.

        With ``smoother_blocks_during_run`` the blocks solved during the run, and the rest now.
        """
        if self.spec.smoother_blocks_during_run:
            self._hand_over(np.inf, np.inf)
            return self._blocks.finish(self.priors)
        values = gtsam.Values()
        online = iter(self._online_estimates.items())
        upcoming = next(online, None)

        def start_from(record: EpochRecord) -> None:
            # In the smoother's one pass over the records (the archived ones are built as they are read).
            nonlocal upcoming
            estimate = None
            if upcoming is not None and record.index == upcoming[0]:
                estimate = upcoming[1]
                upcoming = next(online, None)
            self._insert_start_values(values, record, estimate)

        return smooth(self.context, self.book, self.priors, values, visit=start_from, block_prior=self._block_prior)

    def _block_prior(self, records: list[EpochRecord]) -> list[gtsam.NonlinearFactor]:
        """A smoother block's prior: the online estimate at its first epoch that has one (the data before it).

        That epoch's own DFSs are then counted twice: one epoch of a block's (about 3 600).
        """
        for record in records:
            estimate = self._online_estimates.get(record.index)
            if estimate is None:
                continue
            noise = gtsam.noiseModel.Gaussian.Covariance(estimate.covariance)
            factors: list[gtsam.NonlinearFactor] = [gtsam.PriorFactorVector(record.state_key, estimate.state, noise)]
            if record.offset_key is not None and estimate.carrier_offset_std_hz > 0:
                offset_noise = gtsam.noiseModel.Isotropic.Sigma(1, estimate.carrier_offset_std_hz)
                factors.append(gtsam.PriorFactorDouble(record.offset_key, estimate.carrier_offset_hz, offset_noise))
            return factors
        return []
