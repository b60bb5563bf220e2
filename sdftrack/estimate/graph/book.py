"""Bookkeeping of epochs: each epoch's variables and factors, and the NLOS stretches' biases as events.

A record is written once, when its epoch arrives. Sensing reacts late, so the UAV's LOS-sensed DFSs of
the last ``nlos_lookback_s`` before a new NLOS stretch also get a bias (their own, linked to the stretch's):
that is an event (:class:`BackdatedBias`) the book keeps, not an edit of the earlier record. The rows' assignment in
force (which offset and bias each DFS carries, and its std) is the record's own with the events
applied, :meth:`FactorBook.assignment`; both solvers build their Doppler factors from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray

from sdftrack.estimate.base import EpochInput, TrackingContext, doppler_sigma_hz
from sdftrack.estimate.graph.archive import EpochRecords
from sdftrack.estimate.graph.error_model import DopplerErrorModel
from sdftrack.estimate.graph.factors import DopplerRows, doppler_factors, epoch_doppler_factor
from sdftrack.estimate.graph.keys import bias_key, drift_key, offset_key, state_key
from sdftrack.estimate.graph.motion_factors import carrier_drift_link, motion_factor
from sdftrack.estimate.graph.record import BackdatedBias, EpochRecord, RowAssignment
from sdftrack.types import Propagation

__all__ = ["BackdatedBias", "EpochRecord", "FactorBook", "RowAssignment"]

#: Propagation.NLOS as a plain int (an enum attribute lookup per DFS row costs more than the comparison).
_NLOS = int(Propagation.NLOS)


@dataclass
class _Stretch:
    key: int
    block_start_s: float
    last_time_s: float
    opened_s: float  # when sensing opened the stretch [s]


class FactorBook:
    """Creates the variables and factors of every epoch as it arrives, for both solvers.

    Parameters
    ----------
    context : TrackingContext
    """

    def __init__(self, context: TrackingContext) -> None:
        self.context = context
        self.spec = context.spec.graph
        #: Every record kept, in epoch order: those past the online window compact (:meth:`archive_before`).
        self.records = EpochRecords(context, EpochRecord, RowAssignment)
        self._epoch_count = 0
        #: Every :class:`BackdatedBias` so far (of the records kept, after :meth:`forget_before`), in order.
        self.events: list[BackdatedBias] = []
        self._events_of: dict[int, list[BackdatedBias]] = {}
        self._assignments: dict[int, tuple[int, RowAssignment]] = {}
        self._stretches: dict[str, _Stretch] = {}
        self._bias_count = 0
        self._stretch_gap_s = self.spec.nlos_stretch_gap_intervals * context.interval_s
        self._revised: list[EpochRecord] = []
        self._new_links: list[tuple[int, int, float]] = []
        # Bias blocks opened within `nlos_bias_onset_s` of their stretch's start (linked by the bias's std).
        self._onset_links: set[int] = set()
        # The first block of each stretch (its bias has the prior, no link): with the onset blocks, still unsettled.
        self._first_blocks: set[int] = set()
        # Per UAV with an open stretch: the bias of its look-back rows (kept alive with the stretch).
        self._look_back_keys: dict[str, int] = {}
        #: The DFS error model learned from the residuals (fed by the online smoother).
        self.error_model = DopplerErrorModel(self.spec, context.spec.noise, context.interval_s)
        # Learned LOS scale each recent record's LOS rows carry (index -> scale), while it may be in the online
        # window; and how many times the rows were re-scaled (the assignment cache's version).
        self._los_scale_of: dict[int, float] = {}
        # Records whose LOS rows were re-scaled: index -> the scale they carry since (kept with the record).
        self._rescaled_scale: dict[int, float] = {}
        # The NLOS velocity share the factors of each recent record with biased rows were built with (index -> share).
        self._share_of: dict[int, float] = {}

    def assignment(self, record: EpochRecord) -> RowAssignment:
        """The rows' std and additive keys in force: the record's own with its events applied in order.

        Its LOS rows carry the learned LOS scale of its last re-scaling (:meth:`_rescale_window`), if any.
        """
        events = self._events_of.get(record.index, ())
        rescaled = self._rescaled_scale.get(record.index)
        if not events and rescaled is None:
            return record.arrival
        version = (len(events), rescaled)
        cached = self._assignments.get(record.index)
        if cached is not None and cached[0] == version:
            return cached[1]
        additive_keys = list(record.arrival.additive_keys)
        sigma_hz = record.arrival.sigma_hz.copy()
        biased = record.arrival.biased.copy()
        if rescaled is not None:
            plain = record.scaled & ~biased
            sigma_hz[plain] = rescaled * record.los_sigma_hz[plain]
        for event in events:
            for row in event.rows:
                additive_keys[row] = (*additive_keys[row], event.bias_key)
                sigma_hz[row] = max(sigma_hz[row], event.sigma_hz)
                biased[row] = True
        current = RowAssignment(sigma_hz, tuple(additive_keys), biased)
        self._assignments[record.index] = (version, current)
        return current

    def doppler_factors(self, record: EpochRecord, loss: str, threshold: float) -> list[gtsam.CustomFactor]:
        """The Doppler factors of ``record``'s rows (their assignment in force) with the given robust loss.

        One factor for the epoch (``doppler_factor_grouping: epoch``, per-row robust weights inside it),
        else one per row. The rows with a bias variable carry the error model's NLOS velocity share as it is now
        (:meth:`velocity_share`; :meth:`_reshare_window` re-adds them when it moves).
        """
        assignment = self.assignment(record)
        share = self.velocity_share(record)
        if assignment.biased.any():
            self._share_of[record.index] = self.error_model.nlos_velocity_share
        arguments = (assignment.sigma_hz, assignment.additive_keys, loss, threshold, share)
        if self.spec.doppler_factor_grouping == "row":
            return doppler_factors(record.rows, *arguments)
        if not len(record.rows):
            return []
        return [epoch_doppler_factor(record.rows, *arguments)]

    def settled_bias(self, record: EpochRecord) -> NDArray[np.bool_]:
        """The record's rows whose bias is past its stretch's onset [-]: a block linked to the one before by the walk
        (not a stretch's first block, an onset block of ``nlos_bias_onset_s`` or a look-back bias, each linked
        loosely if at all). Over such rows a bias changes slowly, which the velocity share's filter assumes."""
        assignment = self.assignment(record)
        onset, first = self._onset_links, self._first_blocks
        rows = zip(assignment.biased, assignment.additive_keys, strict=True)
        return np.array([biased and keys[-1] not in onset and keys[-1] not in first for biased, keys in rows], bool)

    def velocity_share(self, record: EpochRecord) -> NDArray[np.float64]:
        """Share of the emitter's velocity each of the record's rows carries [-]: the error model's NLOS share on
        the rows with a bias variable (its assignment in force), 1 on the others."""
        return np.where(self.assignment(record).biased, self.error_model.nlos_velocity_share, 1.0)

    def add(self, epoch: EpochInput) -> EpochRecord:
        """Create the record of a new epoch (keys, link factors, bias stretches)."""
        context, spec = self.context, self.spec
        measurements = epoch.measurements
        usable = np.isfinite(measurements.doppler_hz) & np.isfinite(epoch.sigma_hz) & (epoch.sigma_hz > 0)
        usable &= np.all(np.isfinite(measurements.position_m), axis=1)
        usable &= np.all(np.isfinite(measurements.velocity_mps), axis=1)
        index = self._epoch_count
        self._epoch_count += 1
        time_s = float(epoch.time_s)
        previous = self.records[-1] if self.records else None
        dt_s = time_s - previous.time_s if previous is not None else 0.0
        # A stationary emitter is one state variable for the run (kept alive by its stamp), not a chain of ties.
        key = state_key(0 if context.stationary else index)
        new_keys = {key: "state"} if index == 0 or not context.stationary else {}
        stamp_keys = [key]
        motion = None
        if previous is not None and not context.stationary:
            motion = motion_factor(previous.state_key, key, max(dt_s, 1e-6), context.spec.accel_sigma)
        # Carrier offset: a per-epoch random walk (with a drift rate when modelled), or one variable for the run.
        the_offset_key, offset_link, the_drift_key = None, None, None
        if context.estimates_offset:
            walk = context.spec.carrier_offset_walk_hz_per_sqrt_s
            drifts = spec.carrier_drift_sigma_hz_per_s > 0
            if walk > 0 or drifts:
                the_offset_key = offset_key(index)
                new_keys[the_offset_key] = "offset"
                if drifts:
                    the_drift_key = drift_key(index)
                    new_keys[the_drift_key] = "drift"
                    stamp_keys.append(the_drift_key)
                if previous is not None and drifts:
                    offset_link = carrier_drift_link(
                        previous.offset_key, previous.drift_key, the_offset_key, the_drift_key, max(dt_s, 1e-6),
                        walk, spec.carrier_drift_walk_hz_per_s_per_sqrt_s,
                    )  # fmt: skip
                elif previous is not None:
                    noise = gtsam.noiseModel.Isotropic.Sigma(1, walk * np.sqrt(max(dt_s, 1e-6)))
                    offset_link = gtsam.BetweenFactorDouble(previous.offset_key, the_offset_key, 0.0, noise)
            else:
                the_offset_key = offset_key(0)
                if previous is None:
                    new_keys[the_offset_key] = "offset"
            stamp_keys.append(the_offset_key)
        bias_factors: list[gtsam.NonlinearFactor] = []
        bias_previous: dict[int, int] = {}
        additive_keys: list[tuple[int, ...]] = []
        uav_ids = measurements.uav[usable]
        sensed = np.asarray(epoch.sensed_state)[usable]
        sigma_hz = np.asarray(epoch.sigma_hz, float)[usable].copy()
        reported = np.asarray(measurements.doppler_sigma_hz, float)[usable]
        los_sigma_hz = doppler_sigma_hz(reported, np.zeros(len(reported), bool), context.spec.noise)
        scaled = sensed != _NLOS
        if self.error_model.adaptive:
            sigma_hz[scaled] = self.error_model.los_sigma_hz(los_sigma_hz[scaled])
            self._rescale_window(time_s)
            self._reshare_window(time_s)
        for row, (uav, state) in enumerate(zip(uav_ids, sensed, strict=True)):
            extra = () if the_offset_key is None else (the_offset_key,)
            uav = str(uav)
            if spec.nlos_bias and state == _NLOS:
                stretch = self._stretch_for(uav, time_s, bias_factors, new_keys, bias_previous)
                extra = (*extra, stretch.key)
                sigma_hz[row] = self._white_sigma(sigma_hz[row], los_sigma_hz[row])
            else:
                self._stretches.pop(uav, None)
                self._look_back_keys.pop(uav, None)
            additive_keys.append(extra)
        if spec.nlos_bias and epoch.rejudged:
            stamp_keys.extend(self._rejudged_nlos(epoch.rejudged, bias_factors, new_keys))
        # Stretches of silent UAVs close after a gap; open ones stay alive in the smoother.
        for uav in [u for u, s in self._stretches.items() if time_s - s.last_time_s > self._stretch_gap_s]:
            del self._stretches[uav]
            self._look_back_keys.pop(uav, None)
        stamp_keys.extend(s.key for s in self._stretches.values())
        # A look-back bias lives as long as its stretch: marginalised apart from it, gtsam 4.3.0's fixed-lag
        # smoother can leave it orphaned (borglab/gtsam#1752; sdftrack.estimate.graph.errors).
        stamp_keys.extend(self._look_back_keys.values())
        record = EpochRecord(
            index=index,
            state_key=key,
            time_s=time_s,
            rows=DopplerRows(
                [key],
                np.zeros(int(usable.sum()), np.int64),
                measurements.position_m[usable],
                measurements.velocity_mps[usable],
                measurements.doppler_hz[usable],
                context.carrier_hz,
                context.emitter_altitude_m,
            ),
            arrival=RowAssignment(
                sigma_hz,
                tuple(additive_keys),
                np.array([len(extra) > (the_offset_key is not None) for extra in additive_keys], bool),
            ),
            uav=uav_ids,
            offset_key=the_offset_key,
            motion=motion,
            offset_link=offset_link,
            bias_factors=bias_factors,
            new_keys=new_keys,
            stamp_keys=list(dict.fromkeys(stamp_keys)),
            bias_previous=bias_previous,
            los_sigma_hz=los_sigma_hz,
            scaled=scaled,
            bias_links=tuple(self._new_links),
            drift_key=the_drift_key,
        )
        self._new_links = []
        self.records.append(record)
        if self.error_model.adaptive:
            self._los_scale_of[index] = self.error_model.los_scale
        return record

    def _rescale_window(self, time_s: float) -> None:
        """Give the LOS rows of the records of the last ``lag_s`` the learned LOS scale, when it has moved.

        A factor keeps the std it entered with; while the scale is being learned (a poor receiver: 2.5 times
        the nominal std) the window then holds rows weighted as if the receiver were better than it is, and
        the reported covariance is too small by as much. When the learned scale differs from the one a
        record's LOS rows carry by more than ``error_model_rescale_ratio``, every record of the window gets
        the learned scale (as revised records: the online smoother re-adds their factors).
        """
        scale = self.error_model.los_scale
        ratio = self.spec.error_model_rescale_ratio
        live_after_s = self._window_start(time_s, self._los_scale_of)
        stale = [
            index for index, carried in self._los_scale_of.items() if max(scale / carried, carried / scale) > ratio
        ]
        if not stale:
            return
        for record in self.records.from_time(live_after_s):
            if record.index in self._los_scale_of and record.scaled is not None and record.scaled.any():
                self._los_scale_of[record.index] = scale
                self._rescaled_scale[record.index] = scale
                self._revised.append(record)

    def _window_start(self, time_s: float, carried: dict[int, float]) -> float:
        """Start of the online window at ``time_s`` [s]; what ``carried`` holds for older records is forgotten."""
        live_after_s = time_s - self.spec.lag_s
        oldest = next(iter(self.records.from_time(live_after_s)), None)
        if oldest is not None:
            for index in [i for i in carried if i < oldest.index]:
                del carried[index]
        return live_after_s

    def _reshare_window(self, time_s: float) -> None:
        """Re-add the factors of the last ``lag_s``'s records with biased rows when the learned NLOS velocity share
        has moved by more than ``error_model_velocity_share_step`` from the one they were built with (as revised
        records: the online smoother re-adds their factors, with the share then)."""
        share = self.error_model.nlos_velocity_share
        live_after_s = self._window_start(time_s, self._share_of)
        step = self.spec.error_model_velocity_share_step
        if not any(abs(share - carried) > step for carried in self._share_of.values()):
            return
        for record in self.records.from_time(live_after_s):
            if record.index in self._share_of:
                self._revised.append(record)

    @property
    def epoch_count(self) -> int:
        """Epochs added so far, those dropped by :meth:`forget_before` included [-]."""
        return self._epoch_count

    def forget_before(self, time_s: float) -> None:
        """Drop the records older than ``time_s`` [s] and their bias events.

        For runs without the batch smoother (the only user of the whole record): the online
        smoother and the look-back of new stretches need only the last ``lag_s`` and
        ``nlos_lookback_s``. The newest record is always kept.
        """
        count = 0
        while count < len(self.records) - 1 and self.records[count].time_s < time_s:
            count += 1
        if count == 0:
            return
        oldest = self.records[count].index
        del self.records[:count]
        self._drop_events_before(oldest)

    def drop_before(self, time_s: float) -> None:
        """Drop the records older than ``time_s`` [s] (but the newest of them), archived or not, and their events.

        For a run whose smoother has solved every block before ``time_s`` (``smoother_blocks_during_run``).
        """
        if not self.records.drop_before(time_s):
            return
        oldest = self.records[0].index
        self._drop_events_before(oldest)

    def _drop_events_before(self, oldest: int) -> None:
        """Forget the events, assignments and re-scalings of the records before epoch ``oldest``."""
        for index in [i for i in self._events_of if i < oldest]:
            del self._events_of[index]
            self._assignments.pop(index, None)
        for index in [i for i in self._rescaled_scale if i < oldest]:
            del self._rescaled_scale[index]
            self._assignments.pop(index, None)
        for index in [i for i in self._share_of if i < oldest]:
            del self._share_of[index]
        if self.events and self.events[0].record_index < oldest:
            self.events = [event for event in self.events if event.record_index >= oldest]

    def archive_before(self, time_s: float) -> None:
        """Keep the records older than ``time_s`` [s] compact (:class:`~sdftrack.estimate.graph.archive.RecordArchive`).

        For runs with the batch smoother: the records past what the online smoother and the look-back of
        new stretches still touch are read again only by the smoother, and cost a tenth of the memory as
        columns. They read back equal; the newest record always stays an object.
        """
        self.records.archive_before(time_s)

    def _stretch_for(self, uav, time_s, bias_factors, new_keys, bias_previous) -> _Stretch:
        spec = self.spec
        stretch = self._stretches.get(uav)
        if stretch is None or time_s - stretch.last_time_s > self._stretch_gap_s:
            stretch = _Stretch(self._new_bias_key(), time_s, time_s, time_s)
            self._first_blocks.add(stretch.key)
            new_keys[stretch.key] = "bias"
            bias_factors.append(self.bias_prior(stretch.key))
            self._stretches[uav] = stretch
            self._look_back(uav, stretch.key, time_s, bias_factors, new_keys)
        elif self._walk() > 0 and time_s - stretch.block_start_s >= spec.nlos_bias_block_s:
            # A new block of a slowly varying bias, tied to the previous block by a random walk; while the
            # bias is not settled yet, by its own std instead.
            onset = time_s - stretch.opened_s <= spec.nlos_bias_onset_s
            key = self._linked_bias(stretch.key, time_s - stretch.block_start_s, onset, bias_factors, new_keys)
            bias_previous[key] = stretch.key
            stretch = _Stretch(key, time_s, time_s, stretch.opened_s)
            self._stretches[uav] = stretch
        stretch.last_time_s = time_s
        return stretch

    def _look_back(self, uav: str, key: int, time_s: float, bias_factors, new_keys) -> None:
        """Give the UAV's LOS-sensed DFSs of the last ``nlos_lookback_s`` a bias of their own (as events).

        Sensing reacts late (a median over past epochs, hysteresis, and no LOS reference at
        start-up), so the DFSs just before a stretch was sensed may be NLOS already, or may not. Their
        bias is a variable linked to the new stretch's ``key`` by the bias's own std (as a stretch's onset
        blocks are, ``nlos_bias_onset_s``), not the stretch's bias itself: tied to it, rows that were LOS
        after all (bias zero) pull the stretch's bias to a compromise that the position absorbs (t03 with the
        true propagation as the cue and the channel as assumed: NEES 4-8 tied, 1-3 linked; docs/graph.md).
        """
        noise = self.context.spec.noise
        sigma = self._white_sigma(noise.nlos_sigma_hz, noise.los_sigma_hz)
        earlier = []
        for record in reversed(self.records):
            if time_s - record.time_s > self.spec.nlos_lookback_s:
                break
            rows = np.flatnonzero(record.uav == uav)
            if self.assignment(record).biased[rows].any():
                break  # the UAV's previous stretch
            if len(rows):
                earlier.append((record, rows))
        if not earlier:
            return
        own = self._linked_bias(key, 0.0, True, bias_factors, new_keys)
        self._look_back_keys[uav] = own
        for record, rows in earlier:
            self._backdate(record, rows, own, sigma)

    def _linked_bias(self, previous: int, span_s: float, onset: bool, bias_factors, new_keys) -> int:
        """A new bias variable linked to ``previous``: by the walk over ``span_s`` [s], or (``onset``) by the bias's
        own std (:meth:`_link_factor`; the link is rebuilt from :attr:`EpochRecord.bias_links` when the model is
        re-learned). Returns its key."""
        key = self._new_bias_key()
        if onset:
            self._onset_links.add(key)
        bias_factors.append(self._link_factor(previous, key, span_s))
        self._new_links.append((previous, key, span_s))
        new_keys[key] = "bias"
        return key

    def _backdate(self, record: EpochRecord, rows, key: int, sigma_hz: float) -> None:
        """Give ``rows`` of an earlier ``record`` the bias ``key``; its factors get revised."""
        event = BackdatedBias(record.index, tuple(int(r) for r in rows), key, sigma_hz)
        self.events.append(event)
        self._events_of.setdefault(record.index, []).append(event)
        self._revised.append(record)

    def _rejudged_nlos(self, rejudged, bias_factors, new_keys) -> list[int]:
        """Give the rows sensing re-judged NLOS (:attr:`EpochInput.rejudged`) a bias, as :class:`BackdatedBias`.

        The bias is the UAV's open stretch's when it has one, else a new one (with a new stretch's
        prior) for the re-judged rows alone. Rows that already carry a bias are left as they are, and
        so are rows re-judged LOS (they keep their NLOS weighting: the safe side). Returns the new keys.
        """
        times_of: dict[str, set[float]] = {}
        for judgement in rejudged:
            if judgement.state == _NLOS:
                times_of.setdefault(judgement.uav, set()).add(float(judgement.time_s))
        noise = self.context.spec.noise
        sigma = self._white_sigma(noise.nlos_sigma_hz, noise.los_sigma_hz)
        created: list[int] = []
        for uav, times in times_of.items():
            key = None
            for record in self.records.from_time(min(times)):
                if record.time_s not in times:
                    continue
                rows = np.flatnonzero((record.uav == uav) & ~self.assignment(record).biased)
                if not len(rows):
                    continue
                if key is None:
                    stretch = self._stretches.get(uav)
                    key = stretch.key if stretch is not None else self._new_bias_key()
                    if stretch is None:
                        new_keys[key] = "bias"
                        bias_factors.append(self.bias_prior(key))
                        created.append(key)
                self._backdate(record, rows, key, sigma)
        return created

    def _white_sigma(self, sensed_sigma_hz: float, los_sigma_hz: float) -> float:
        """DFS std of a row whose bias is a variable [Hz]: the configured one, the learned one, else the sensed std.

        With the fixed error model the sensed NLOS std is kept whole rather than split into bias and
        noise: when the biases are larger than sensing assumes, a split leaves the factors
        overconfident (measured in docs/graph.md). The adaptive model learns the split from the
        residuals' variogram; its white std is at least the row's learned LOS std.
        """
        if self.spec.nlos_white_sigma_hz is not None:
            return self.spec.nlos_white_sigma_hz
        model = self.error_model
        if model.adaptive:
            return max(model.nlos_white_sigma_hz, float(model.los_sigma_hz(los_sigma_hz)))
        return sensed_sigma_hz

    def _walk(self) -> float:
        """Random-walk intensity of new NLOS bias blocks [Hz/sqrt(s)]: the learned one, else the schema's."""
        if self.error_model.adaptive:
            return self.error_model.nlos_walk_hz_per_sqrt_s
        return self.spec.nlos_bias_walk_hz_per_sqrt_s

    def bias_prior(self, key: int) -> gtsam.PriorFactorDouble:
        """Prior of a new NLOS stretch's bias: zero mean, std the learned one (else ``nlos_bias_prior_hz``)."""
        noise = gtsam.noiseModel.Isotropic.Sigma(1, self.error_model.nlos_bias_sigma_hz)
        return gtsam.PriorFactorDouble(key, 0.0, noise)

    def _link_factor(
        self, previous: int, key: int, span_s: float, walk: float | None = None
    ) -> gtsam.BetweenFactorDouble:
        """The link of bias block ``key`` to the one before: the walk over ``span_s`` [s], or within a stretch's
        onset the bias's own std (``nlos_bias_onset_s``); ``walk`` [Hz/sqrt(s)] defaults to :meth:`_walk`."""
        if key in self._onset_links:
            noise = gtsam.noiseModel.Isotropic.Sigma(1, self.error_model.nlos_bias_sigma_hz)
            return gtsam.BetweenFactorDouble(previous, key, 0.0, noise)
        return self._walk_factor(previous, key, span_s, self._walk() if walk is None else walk)

    @staticmethod
    def _walk_factor(previous: int, key: int, span_s: float, walk: float) -> gtsam.BetweenFactorDouble:
        noise = gtsam.noiseModel.Isotropic.Sigma(1, walk * np.sqrt(span_s))
        return gtsam.BetweenFactorDouble(previous, key, 0.0, noise)

    def current_model(self, record: EpochRecord) -> tuple[NDArray[np.float64], list[gtsam.NonlinearFactor]]:
        """The record's row stds and bias factors under the error model as learned now (for the batch smoother).

        With the fixed model: its assignment's stds and its own bias factors. With the adaptive one:
        LOS-sensed rows at the learned LOS std, biased rows at the learned white std, and the bias
        walks at the learned intensity.
        """
        assignment = self.assignment(record)
        if not self.error_model.adaptive or record.los_sigma_hz is None:
            return assignment.sigma_hz, record.bias_factors
        model = self.error_model
        sigma_hz = assignment.sigma_hz.copy()
        plain = record.scaled & ~assignment.biased
        sigma_hz[plain] = model.los_sigma_hz(record.los_sigma_hz[plain])
        sigma_hz[assignment.biased] = np.maximum(
            model.nlos_white_sigma_hz, model.los_sigma_hz(record.los_sigma_hz[assignment.biased])
        )
        factors = [self.bias_prior(f.keys()[0]) for f in record.bias_factors if len(f.keys()) == 1]
        walk = model.nlos_walk_hz_per_sqrt_s
        factors += [self._link_factor(previous, key, span_s, walk) for previous, key, span_s in record.bias_links]
        return sigma_hz, factors

    def pop_revised(self) -> list[EpochRecord]:
        """Records given a :class:`BackdatedBias` since the last call (each once, in the order first revised)."""
        revised, self._revised = self._revised, []
        return list({id(r): r for r in revised}.values())

    def _new_bias_key(self) -> int:
        self._bias_count += 1
        return bias_key(self._bias_count - 1)
