"""The streaming tracker: feed measurements one at a time or in batches, ask for estimates at any time."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence

import numpy as np

from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.pipeline import Pipeline, validate_methods
from sdftrack.methods import ALL, GRAPH
from sdftrack.motion import constant_velocity_model
from sdftrack.scenario.schema import EstimationSpec
from sdftrack.types import Estimate, Measurement, MeasurementSet, Track


def predict_constant_velocity(estimate: Estimate, time_s: float, accel_sigma: float) -> Estimate:
    """An estimate moved to ``time_s`` [s] under the nearly-constant-velocity model of :mod:`sdftrack.motion`.

    ``accel_sigma`` is the sqrt of the white-acceleration spectral density [m/s^1.5].

    Estimates without a velocity (the windowed solver, the mean fusions) are
    returned unchanged apart from their time.
    """
    dt = time_s - estimate.time_s
    if dt == 0:
        return estimate
    state, covariance = estimate.state.copy(), estimate.covariance.copy()
    if np.all(np.isfinite(state[2:])) and np.all(np.isfinite(covariance)):
        transition, process = constant_velocity_model(dt, accel_sigma)
        state = transition @ state
        covariance = transition @ covariance @ transition.T + process
    return Estimate(time_s, state, covariance, estimate.carrier_offset_hz, estimate.carrier_offset_std_hz)


def time_ordered_batches(
    measurements: MeasurementSet, time_tolerance_s: float = 1e-6
) -> Iterator[tuple[int, MeasurementSet]]:
    """The rows of each epoch in time order, with the count of rows yielded so far (this epoch's included).

    As :meth:`MeasurementSet.epochs` (times closer than ``time_tolerance_s`` [s] are one epoch),
    but without a time-sorted copy of the whole set: only the sort order is kept, so feeding a
    long log to a :class:`Tracker` holds the log's rows once.
    """
    order = np.lexsort((measurements.uav, measurements.time_s))
    if not len(order):
        return
    breaks = np.flatnonzero(np.diff(measurements.time_s[order]) > time_tolerance_s) + 1
    for stop, rows in zip([*breaks.tolist(), len(order)], np.split(order, breaks), strict=True):
        yield stop, measurements.take(rows)


def _epochs(rows: MeasurementSet) -> Iterator[tuple[float, MeasurementSet]]:
    """:meth:`MeasurementSet.epochs` of ``rows``; one epoch already in its order is given as it is, not copied."""
    times = rows.time_s
    if len(times) and (times == times[0]).all() and (len(times) < 2 or (rows.uav[:-1] <= rows.uav[1:]).all()):
        yield float(times[0]), rows
        return
    yield from rows.epochs()


class Tracker:
    """Online tracking of one emitter from a stream of DFS measurements.

    Measurements may arrive slightly out of order across UAVs: an epoch is
    processed once a measurement ``reorder_window_s`` later has arrived (or on
    :meth:`flush`). A measurement for an epoch already processed is dropped and
    counted in :attr:`late_measurements`.

    For a long stream, pass ``on_epoch`` to receive each epoch's estimates as they
    are made and ``keep_history=False``: the tracker then keeps only the latest
    estimate of each track, and the pipeline only what its online methods still
    need (the batch smoother, when asked for, still keeps the whole record), so
    memory does not grow with the stream (see :attr:`retained_records`).

    Parameters
    ----------
    carrier_hz : float
        Nominal carrier f0 [Hz].
    methods : str or sequence of str
        Methods to run (``"all"`` or names from :data:`sdftrack.methods.METHODS`).
    emitter_altitude_m : float
        Height of the plane the emitter moves on [m].
    settings : EstimationSpec, optional
        Estimator settings (defaults as documented in docs/scenario.md).
    interval_s : float
        Nominal DFS interval [s].
    reorder_window_s : float
        How long to wait for the other UAVs' measurements of an epoch [s].
    on_epoch : callable, optional
        Called as ``on_epoch(time_s, estimates)`` after each processed epoch, with the
        epoch time [s] and ``{track name: Estimate}`` of the requested methods (possibly empty).
    keep_history : bool
        Keep every estimate (for :meth:`history`, :meth:`estimate` at past times and the
        online tracks of :meth:`finish`). With False only the latest estimate per track
        is kept: :meth:`history` answers at most that one, and :meth:`finish` returns
        only the whole-record tracks (the smoother); the online ones went to ``on_epoch``.
    """

    def __init__(
        self,
        carrier_hz: float,
        *,
        methods: str | Sequence[str] = ALL,
        emitter_altitude_m: float = 0.0,
        settings: EstimationSpec | None = None,
        interval_s: float = 1.0,
        reorder_window_s: float = 2.0,
        on_epoch: Callable[[float, dict[str, Estimate]], None] | None = None,
        keep_history: bool = True,
    ) -> None:
        if not carrier_hz > 0:
            raise ValueError("carrier_hz must be > 0")
        self.context = TrackingContext(carrier_hz, emitter_altitude_m, interval_s, settings or EstimationSpec())
        self.methods = validate_methods(methods)
        self._pipeline = Pipeline(self.context, self.methods)
        self._reorder_window_s = reorder_window_s
        self._pending: list[MeasurementSet] = []  # rows waiting for their epoch, in arrival order
        self._processed_until_s = -np.inf
        self._latest_seen_s = -np.inf
        self._estimates: dict[str, list[Estimate]] = {}
        self._on_epoch = on_epoch
        self.keep_history = keep_history
        self._finished: dict[str, Track] | None = None
        self._judged_rows: list[MeasurementSet] = []
        self._judged_states: list[np.ndarray] = []
        self.late_measurements = 0
        #: Epochs processed so far [-].
        self.epochs_processed = 0

    def add(self, measurements: Measurement | MeasurementSet | Iterable[Measurement]) -> None:
        """Feed one measurement, a batch, or any iterable of measurements."""
        if self._finished is not None:
            raise RuntimeError("the tracker has finished; make a new one for new measurements")
        if isinstance(measurements, MeasurementSet):
            rows = measurements
        else:
            records = [measurements] if isinstance(measurements, Measurement) else list(measurements)
            rows = MeasurementSet.from_records(records)
        # Column arrays throughout: no per-row Python objects on the way to the pipeline.
        late = rows.time_s <= self._processed_until_s
        if late.any():
            self.late_measurements += int(late.sum())
            rows = rows.take(~late)
        if len(rows):
            self._pending.append(rows)
            self._latest_seen_s = max(self._latest_seen_s, float(np.max(rows.time_s)))
        self._process_until(self._latest_seen_s - self._reorder_window_s)

    def _process_until(self, time_s: float) -> None:
        # Each waiting batch is split, not the whole of them joined first: a batch is usually one epoch.
        ready_parts: list[MeasurementSet] = []
        waiting: list[MeasurementSet] = []
        for part in self._pending:
            times = part.time_s
            if times.max() <= time_s:
                ready_parts.append(part)
            elif times.min() > time_s:
                waiting.append(part)
            else:  # split (a NaN time is never ready, as with the mask alone)
                is_ready = times <= time_s
                ready_parts.append(part.take(is_ready))
                waiting.append(part.take(~is_ready))
        self._pending = waiting
        if not ready_parts:
            return
        ready = ready_parts[0] if len(ready_parts) == 1 else MeasurementSet.concatenate(ready_parts)
        for epoch_time, rows in _epochs(ready):
            estimates, sensed = self._pipeline.step(epoch_time, rows)
            if self.keep_history:  # only the maps read the judgements, and they need the whole history
                self._judged_rows.append(rows)
                self._judged_states.append(np.asarray(sensed, dtype=np.int64))
            for name, estimate in estimates.items():
                history = self._estimates.setdefault(name, [])
                if self.keep_history:
                    history.append(estimate)
                else:
                    history[:] = [estimate]
            self._processed_until_s = max(self._processed_until_s, epoch_time)
            self.epochs_processed += 1
            if self._on_epoch is not None:
                self._on_epoch(epoch_time, estimates)

    def flush(self) -> None:
        """Process every buffered measurement now (no more are expected for those epochs)."""
        self._process_until(np.inf)

    def estimate(self, method: str = GRAPH, time_s: float | None = None) -> Estimate | None:
        """The method's estimate at ``time_s`` (default: the latest processed epoch).

        Measurements up to ``time_s`` are processed first. A request between
        epochs is answered by moving the last earlier estimate forward with the
        constant-velocity model (covariance grown accordingly).
        """
        if time_s is not None:
            self._process_until(time_s)
        history = self._estimates.get(method)
        if not history:
            return None
        if time_s is None:
            return history[-1]
        times = np.array([e.time_s for e in history])
        index = int(np.searchsorted(times, time_s, side="right")) - 1
        if index < 0:
            return None
        return predict_constant_velocity(history[index], time_s, self.context.spec.accel_sigma)

    def history(self, method: str) -> tuple[Estimate, ...]:
        """Every estimate the method has produced so far, one per processed epoch, in time order.

        With ``keep_history=False``: only the latest one.
        """
        return tuple(self._estimates.get(method, ()))

    @property
    def retained_records(self) -> int:
        """Per-epoch records held now: estimates kept by the tracker plus the pipeline's epoch records.

        Grows with every epoch when the history is kept (or the smoother asked for);
        stays bounded with ``keep_history=False`` and no smoother.
        """
        kept = sum(len(history) for history in self._estimates.values())
        return kept + self._pipeline.retained_records

    @property
    def method_names(self) -> list[str]:
        """Track names that have produced estimates so far (``windowed:U1``, ``graph``, ...)."""
        return list(self._estimates)

    def judgements(self) -> tuple[MeasurementSet, np.ndarray]:
        """The measurement rows processed so far (time order) and the LOS/NLOS judgement made for each.

        The judgements are :class:`~sdftrack.types.Propagation` values, -1 for a row
        without received power. With ``keep_history=False`` none are kept (empty).
        """
        if not self._judged_rows:
            return MeasurementSet.from_records([]), np.zeros(0, dtype=np.int64)
        return MeasurementSet.concatenate(self._judged_rows), np.concatenate(self._judged_states)

    def finish(self) -> dict[str, Track]:
        """Process everything, run the whole-record methods (the smoother), return every track.

        With ``keep_history=False`` only the whole-record tracks are returned.
        """
        if self._finished is None:
            self.flush()
            tracks: dict[str, Track] = {}
            if self.keep_history:
                tracks = {name: Track.from_estimates(name, items) for name, items in self._estimates.items()}
            tracks.update(self._pipeline.finish())
            self._finished = tracks
        return self._finished

    def no_estimate(self) -> dict[str, str]:
        """After :meth:`finish`: the tracks of the requested methods without a single estimate, with the reason."""
        return self._pipeline.no_estimate([*self._estimates, *self.finish()])
