"""The estimation stage: methods chosen by validated name, run epoch by epoch in dependency order."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from math import isfinite

import numpy as np
from numpy.typing import NDArray

from sdftrack.estimate.base import EpochInput, Estimator, TrackingContext, doppler_sigma_hz, no_estimate_reason
from sdftrack.estimate.fusion import MeanFusion
from sdftrack.estimate.windowed import WindowedSolverBank
from sdftrack.measure.doppler_evidence import DopplerEvidence, DopplerPrediction, predict_doppler
from sdftrack.measure.sensing import EmitterReference, PowerSensor, Rejudgement
from sdftrack.methods import (
    ARITHMETIC,
    ARITHMETIC_EKF,
    EKF,
    GRAPH,
    PER_UAV_METHODS,
    SMOOTHER,
    WEIGHTED,
    WEIGHTED_EKF,
    WINDOWED,
    UnknownMethodError,
    method_of,
    track_name,
    validate_methods,
)
from sdftrack.types import PROPAGATION_UNKNOWN, Estimate, MeasurementSet, Propagation, Track

#: Sensing's reference while the graph waits to start: its last start fit (:meth:`Pipeline.reference`).
GRAPH_START = "graph start"


def _ekf(context: TrackingContext) -> Estimator:
    from sdftrack.estimate.ekf import EkfBank

    return EkfBank(context)


def _graph(context: TrackingContext) -> Estimator:
    from sdftrack.estimate.graph import GraphFusion

    return GraphFusion(context)


@dataclass(frozen=True)
class Stage:
    """One estimator in the pipeline: the method names it answers and what it needs before it.

    ``batch_produces`` are the methods its ``finish`` alone makes (a batch smoother): when none
    of them is asked for, ``finish`` is not called, so their cost is not paid.
    """

    name: str
    build: Callable[[TrackingContext], Estimator]
    needs: tuple[str, ...]
    produces: tuple[str, ...]
    batch_produces: tuple[str, ...] = ()


def _mean(source: str, name: str, los_only: bool) -> Callable[[TrackingContext], Estimator]:
    """Builder of the mean fusion ``name`` of the per-UAV method ``source``."""
    return lambda context: MeanFusion(context, source, name, los_only)


#: Every stage, in dependency order; each stage is named after the first method it produces.
STAGES: tuple[Stage, ...] = (
    Stage(WINDOWED, WindowedSolverBank, (), (WINDOWED,)),
    Stage(EKF, _ekf, (WINDOWED,), (EKF,)),
    Stage(ARITHMETIC, _mean(WINDOWED, ARITHMETIC, False), (WINDOWED,), (ARITHMETIC,)),
    Stage(WEIGHTED, _mean(WINDOWED, WEIGHTED, True), (WINDOWED,), (WEIGHTED,)),
    Stage(ARITHMETIC_EKF, _mean(EKF, ARITHMETIC_EKF, False), (EKF,), (ARITHMETIC_EKF,)),
    Stage(WEIGHTED_EKF, _mean(EKF, WEIGHTED_EKF, True), (EKF,), (WEIGHTED_EKF,)),
    Stage(GRAPH, _graph, (WINDOWED, ARITHMETIC, WEIGHTED), (GRAPH, SMOOTHER), (SMOOTHER,)),
)
#: The stage that produces each method.
_STAGE_OF_METHOD: dict[str, str] = {method: stage.name for stage in STAGES for method in stage.produces}


def _stages_for(methods: Sequence[str]) -> list[Stage]:
    wanted = {_STAGE_OF_METHOD[m] for m in methods}
    changed = True
    while changed:
        changed = False
        for stage in STAGES:
            if stage.name in wanted:
                for need in stage.needs:
                    if need not in wanted:
                        wanted.add(need)
                        changed = True
    return [stage for stage in STAGES if stage.name in wanted]


class Pipeline:
    """Sensing, then every requested estimator (and what it needs), one epoch at a time.

    Parameters
    ----------
    context : TrackingContext
        Carrier, emitter altitude and estimator settings.
    methods : sequence of str
        Validated method names (see :func:`validate_methods`).
    estimators : mapping of stage name to Estimator, optional
        Estimators to use instead of building those stages (see :func:`stage_inputs`).

    Notes
    -----
    A stage whose batch methods (``Stage.batch_produces``, the smoother) are not asked for
    is never finished, so nothing needs its whole record: an estimator with a
    ``drop_whole_record()`` method is told so before the first epoch and may keep only what
    its online method still needs. An estimator's ``retained_records`` (an int, where it has
    one) counts the per-epoch records it holds; :attr:`retained_records` sums them.
    """

    def __init__(
        self, context: TrackingContext, methods: Sequence[str], estimators: Mapping[str, Estimator] | None = None
    ) -> None:
        self.context = context
        self.methods = validate_methods(methods)
        given = dict(estimators or {})
        self._stages = [(stage, given.get(stage.name) or stage.build(context)) for stage in _stages_for(self.methods)]
        for stage, estimator in self._stages:
            drop = getattr(estimator, "drop_whole_record", None)
            if stage.batch_produces and not set(stage.batch_produces) & set(self.methods) and callable(drop):
                drop()
        spec = context.spec
        # The DFS residuals' evidence on the propagation state, unless turned off (docs/graph.md).
        evidence = None
        if spec.sensing.doppler_evidence:
            graph = spec.graph
            evidence = DopplerEvidence(
                graph.nlos_bias_prior_hz, graph.error_model_prior_rows, graph.error_model_memory_rows
            )
        self._sensor = PowerSensor(spec.sensing, evidence)
        # The emitter estimate the next epoch's powers are range-normalised with (see _reference).
        self._reference: EmitterReference | None = None
        # The graph stage's estimator, whose start fit is the reference while it waits to start (None: no graph).
        self._graph = next((e for stage, e in self._stages if stage.name == GRAPH), None)
        # The online graph's last estimate: the next epoch's DFSs are predicted from it (None: none yet).
        self._graph_estimate: Estimate | None = None
        self._cue_seen_s: dict[str, float] = {}  # last time each UAV reported its own propagation cue [s]
        self._last_rejudged: tuple[Rejudgement, ...] = ()
        self._noise = context.spec.noise
        self._epochs_heard: dict[str, int] = {}  # epochs with a row, per UAV id
        self._epochs = 0
        self._method_of: dict[str, str] = {}  # track name -> its method (the names recur every epoch)

    def step(self, time_s: float, rows: MeasurementSet) -> tuple[dict[str, Estimate], NDArray[np.int64]]:
        """Run one epoch; return the estimates of the requested methods and the sensed state per row."""
        self._epochs += 1
        for uav in dict.fromkeys(np.asarray(rows.uav).tolist()):
            self._epochs_heard[uav] = self._epochs_heard.get(uav, 0) + 1
        sensed, rejudged = self._sense(time_s, rows)
        self._last_rejudged = rejudged
        sigma = doppler_sigma_hz(rows.doppler_sigma_hz, sensed == Propagation.NLOS, self._noise)
        upstream: dict[str, Estimate] = {}
        for _, estimator in self._stages:
            upstream.update(estimator.step(EpochInput(time_s, rows, sensed, sigma, dict(upstream), rejudged)))
        methods = self._methods_of(upstream)
        self._reference = self._reference_from(time_s, upstream, methods) or self._reference
        graph = upstream.get(GRAPH)
        if graph is not None and np.isfinite(graph.state).all() and np.isfinite(graph.covariance).all():
            self._graph_estimate = graph
        return {name: e for name, e in upstream.items() if methods[name] in self.methods}, sensed

    def _methods_of(self, estimates: Mapping[str, Estimate]) -> dict[str, str]:
        """The method of each track name (:func:`~sdftrack.methods.method_of`), kept as the names recur."""
        known = self._method_of
        for name in estimates.keys() - known.keys():
            known[name] = method_of(name)
        return known

    @property
    def reference(self) -> EmitterReference | None:
        """The emitter estimate the next epoch's powers are range-normalised with (None: none yet).

        Its ``source`` says which: ``graph`` (the online graph's estimate), ``graph start`` (while the graph waits to
        start, its last start fit of every UAV's DFSs) or ``windowed`` (the mean of the per-UAV fixes).
        """
        return self._reference

    @property
    def rejudged(self) -> tuple[Rejudgement, ...]:
        """Rows of earlier epochs that sensing judged again at the last :meth:`step` (also handed to the stages)."""
        return self._last_rejudged

    @property
    def retained_records(self) -> int:
        """Per-epoch records the stages hold now (0 for a stage that keeps none)."""
        return sum(int(getattr(estimator, "retained_records", 0)) for _, estimator in self._stages)

    def _sense(self, time_s: float, rows: MeasurementSet) -> tuple[NDArray[np.int64], tuple[Rejudgement, ...]]:
        """The sensed state per row, and the earlier rows judged again (those with a receiver cue left out)."""
        sensed = self._sensor.observe(
            time_s, rows.uav, rows.power_dbm, rows.position_m, self._reference, self._doppler_prediction(time_s, rows)
        )
        cued = rows.propagation_cue != PROPAGATION_UNKNOWN
        for uav in rows.uav[cued]:
            self._cue_seen_s[str(uav)] = float(time_s)
        window_s = self.context.spec.sensing.rejudge_window_s
        rejudged = tuple(
            r
            for r in self._sensor.pop_rejudged()
            if r.uav not in self._cue_seen_s or r.time_s - self._cue_seen_s[r.uav] > window_s
        )
        # A receiver's own signal-based cue, where it reports one, takes precedence over power.
        return np.where(cued, rows.propagation_cue, sensed), rejudged

    def _doppler_prediction(self, time_s: float, rows: MeasurementSet) -> DopplerPrediction | None:
        """The rows' DFS residuals against the online graph's last estimate carried to ``time_s`` (None: none)."""
        if self._graph_estimate is None or not self.context.spec.sensing.doppler_evidence:
            return None
        nominal = doppler_sigma_hz(rows.doppler_sigma_hz, np.zeros(len(rows), dtype=bool), self._noise)
        context = self.context
        return predict_doppler(
            self._graph_estimate,
            time_s,
            rows.position_m,
            rows.velocity_mps,
            rows.doppler_hz,
            nominal,
            context.carrier_hz,
            context.emitter_altitude_m,
            context.spec.accel_sigma,
        )

    def _reference_from(
        self, time_s: float, upstream: Mapping[str, Estimate], methods: Mapping[str, str]
    ) -> EmitterReference | None:
        """The best fused estimate of this epoch, to range-normalise the next epoch's powers.

        The online graph's, with its covariance, when it has one; while the graph waits to start, its last
        start fit of every UAV's DFSs with that fit's covariance (a straight or manoeuvring track through all the
        data; the windowed fixes assume a stationary emitter and are km off a fast one: 40 % false alarms on the
        fast-t03 variant, docs/graph.md Session 11); else the mean of the per-UAV windowed fixes with, as its
        covariance, their spread about the mean plus their mean covariance (the fixes' errors are shared, not
        averaged out); else None (the previous reference is kept). ``methods`` gives each track's method.
        """
        altitude, accel = self.context.emitter_altitude_m, self.context.spec.accel_sigma
        graph = upstream.get(GRAPH)
        if graph is not None and np.isfinite(graph.position_m).all() and np.isfinite(graph.covariance[:2, :2]).all():
            return EmitterReference(graph.time_s, graph.state, graph.covariance, altitude, accel, GRAPH)
        # A stage standing in for the graph (stage_inputs' recorder) has no start fit.
        start = getattr(self._graph, "start_estimate", None)
        waiting = start() if start is not None else None
        if waiting is not None:
            return EmitterReference(
                waiting.time_s, waiting.state, waiting.covariance, altitude, accel, GRAPH_START, fused=False
            )
        fixes = [
            e for name, e in upstream.items() if methods[name] == WINDOWED and all(map(isfinite, e.position_m.tolist()))
        ]
        if not fixes:
            return None
        # np.cov(positions.T, bias=True) and the means, step by step as numpy takes them (the same numbers).
        count = len(fixes)
        positions = np.array([e.position_m for e in fixes])
        centre = np.add.reduce(positions, axis=0) / count
        covariance = np.full((4, 4), np.nan)
        spread = np.zeros((2, 2))
        if count > 1:
            centred = positions.T - centre[:, None]
            spread = np.dot(centred, centred.T)
            spread *= 1.0 / count
        covariance[:2, :2] = spread + np.add.reduce(np.array([e.covariance[:2, :2] for e in fixes]), axis=0) / count
        state = np.array([*centre.tolist(), np.nan, np.nan])
        return EmitterReference(float(time_s), state, covariance, altitude, accel, WINDOWED, fused=False)

    def no_estimate(self, produced: Iterable[str], methods: Sequence[str] | None = None) -> dict[str, str]:
        """The tracks of ``methods`` (default: the requested ones) not in ``produced``, with the reason.

        A per-UAV method has one track per UAV heard. The reason is the estimator's own
        (:meth:`~sdftrack.estimate.base.Estimator.no_estimate_reason`), else a generic one.
        """
        produced = set(produced)
        estimators = {method: estimator for stage, estimator in self._stages for method in stage.produces}
        missing: dict[str, str] = {}
        for method in self.methods if methods is None else methods:
            if method in PER_UAV_METHODS:
                heard = self._epochs_heard
                tracks = {track_name(method, uav): f"UAV {uav}'s {count}" for uav, count in heard.items()}
            else:
                tracks = {method: f"the {self._epochs}"}
            for track, epochs in tracks.items():
                if track in produced:
                    continue
                reason = no_estimate_reason(estimators[method], track) if method in estimators else None
                missing[track] = reason or f"no estimate at any of {epochs} epoch(s) with measurements"
        return missing

    def finish(self) -> dict[str, Track]:
        """Tracks that need the whole record (the batch smoother)."""
        out: dict[str, Track] = {}
        for stage, estimator in self._stages:
            if stage.batch_produces and not set(stage.batch_produces) & set(self.methods):
                continue
            out.update({k: v for k, v in estimator.finish().items() if method_of(k) in self.methods})
        return out


@dataclass(frozen=True)
class TrackingResult:
    """Output of :func:`run_methods`.

    Attributes
    ----------
    tracks : dict[str, Track]
        One track per method name (``windowed:<uav>``, ``arithmetic``, ``graph``, ...).
    measurements : MeasurementSet
        The measurements in the order they were processed (time order).
    sensed_state : ndarray (N,)
        Sensed propagation state per processed measurement row: its last judgement (a row judged
        again with a better emitter estimate, :attr:`Pipeline.rejudged`, has the new state).
    no_estimate : dict[str, str]
        Tracks of the requested methods without a single estimate, with the reason.
    """

    tracks: dict[str, Track]
    measurements: MeasurementSet
    sensed_state: NDArray[np.int64]
    no_estimate: dict[str, str] = field(default_factory=dict)


class SensedRecord:
    """Each processed row's last judgement: the epochs' sensed states with the later re-judgements applied."""

    def __init__(self) -> None:
        self._parts: list[NDArray[np.int64]] = []
        self._row_of: dict[tuple[float, str], tuple[int, int]] = {}  # (time, UAV) -> (epoch, row)

    def add(
        self, time_s: float, rows: MeasurementSet, sensed: NDArray[np.int64], rejudged: Iterable[Rejudgement]
    ) -> None:
        """Record one epoch's states, after applying ``rejudged`` (:attr:`Pipeline.rejudged`) to earlier rows."""
        for judgement in rejudged:
            where = self._row_of.get((judgement.time_s, judgement.uav))
            if where is not None:
                self._parts[where[0]][where[1]] = judgement.state
        self._row_of.update({(float(time_s), str(uav)): (len(self._parts), i) for i, uav in enumerate(rows.uav)})
        self._parts.append(np.array(sensed, dtype=np.int64))

    def states(self) -> NDArray[np.int64]:
        """The states of every row recorded, in order."""
        return np.concatenate(self._parts) if self._parts else np.zeros(0, dtype=np.int64)


def run_methods(measurements: MeasurementSet, context: TrackingContext, methods: str | Sequence[str]) -> TrackingResult:
    """Run the requested methods over a whole measurement batch, in time order."""
    pipeline = Pipeline(context, validate_methods(methods))
    collected: dict[str, list[Estimate]] = {}
    sensed_record = SensedRecord()
    row_parts = []
    for time_s, rows in measurements.epochs():
        estimates, sensed = pipeline.step(time_s, rows)
        for name, estimate in estimates.items():
            collected.setdefault(name, []).append(estimate)
        sensed_record.add(time_s, rows, sensed, pipeline.rejudged)
        row_parts.append(rows)
    tracks = {name: Track.from_estimates(name, items) for name, items in collected.items()}
    tracks.update(pipeline.finish())
    processed = MeasurementSet.concatenate(row_parts) if row_parts else measurements
    return TrackingResult(tracks, processed, sensed_record.states(), pipeline.no_estimate(tracks))


class _InputRecorder:
    """Stands in for one stage and keeps what the pipeline hands it each epoch."""

    def __init__(self) -> None:
        self.inputs: list[EpochInput] = []

    def step(self, epoch: EpochInput) -> dict[str, Estimate]:
        self.inputs.append(epoch)
        return {}

    def finish(self) -> dict[str, Track]:
        return {}


def stage_inputs(measurements: MeasurementSet, context: TrackingContext, stage: str) -> list[EpochInput]:
    """What the pipeline hands one stage at every epoch, without running that stage.

    The epochs carry the DFSs, the sensed states, the sigmas and every upstream
    estimate, as :func:`run_methods` would give them: a stage can then be timed
    alone, or variants of it run on the same inputs.

    Parameters
    ----------
    stage : str
        A stage name (``windowed``, ``ekf``, ``arithmetic``, ``weighted``,
        ``arithmetic_ekf``, ``weighted_ekf``, ``graph``).
    """
    if stage not in {s.name for s in STAGES}:
        raise UnknownMethodError(f"unknown stage {stage!r}: expected one of {', '.join(s.name for s in STAGES)}")
    recorder = _InputRecorder()
    pipeline = Pipeline(context, [stage], estimators={stage: recorder})
    for time_s, rows in measurements.epochs():
        pipeline.step(time_s, rows)
    return recorder.inputs
