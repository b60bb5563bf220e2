"""Spectrum sensing shared by the UAVs: which paths are LOS/OLOS and which NLOS, from received power.

The cue needs no known transmit power. In free space the received power falls
as 20 log10(range), so the range-normalised power ``q = P + 20 log10(r)`` sits
in one upper cluster for every UAV in LOS/OLOS, whatever its distance; an NLOS
path loses more. A UAV whose (median-smoothed) ``q`` falls further below the
LOS level than the threshold's drop is judged NLOS, with ``hysteresis_db``
around the threshold. The drop is learned from the data: the emptiest point of
the density of the remembered values (a Gaussian kernel of
``valley_bandwidth_db``) between ``min_margin_db`` below the level and the NLOS
cluster's mode (searched down to ``nlos_search_db``; at most ``margin_db``),
i.e. where the LOS/OLOS cluster ends and the NLOS one begins in this log.

The range comes from an :class:`EmitterReference`: the best fused estimate of the emitter
there is (the pipeline passes the online factor graph's previous estimate; while the graph
waits to start, its last start fit of every UAV's DFSs; else the per-UAV windowed fixes with
their spread as covariance) carried to the row's time by the CV model. The range's std, to
first order ``σ_r = sqrt(dᵀ P d) / r`` (``d`` the horizontal offset
emitter→UAV), is a std of ``q`` of ``20/ln 10 · σ_r / r`` dB:

- a row whose smoothed ``q`` std exceeds ``max_normalised_std_db`` does not feed
  the LOS level, and is judged only when ``uncertain_z`` stds clear of the
  threshold; otherwise sensing abstains (the UAV keeps its previous judgement,
  or is reported not yet judged, ``-1``);
- the rows of the last ``rejudge_window_s`` are judged again when the reference
  has become better than it was when they were judged (by more than
  ``rejudge_gain_db`` of ``q`` std), with the emitter taken back along its
  estimated velocity; the changes are handed out by :meth:`PowerSensor.pop_rejudged`
  (the pipeline gives the rows re-judged NLOS their bias in the factor graph,
  and records each row's last judgement);
- each row is judged once more ``smoothing // 2`` epochs later, on the median
  centred on it: the first judgement's trailing median lags a change of state.

The LOS level is the median of the upper cluster (the values within
``min_margin_db`` of the k-th largest) of the last ``level_memory`` smoothed
confident values: a fixed-size ring, so memory stays flat however long the log,
and values normalised with an uncertain (for a moving emitter, typically
over-estimated) range never enter it, so it cannot drift up with them. A stand-in
reference's std (a start fit whose model does not hold) can be far too small, so once
the ring holds values normalised with the fused estimate, the level is theirs. While the
values in the ring spread over no more than ``min_margin_db`` (all LOS, or all
NLOS in a long spell), the level found last is kept; until one has been found,
every confidently judged UAV is LOS/OLOS: the LOS-weighted mean is then the
arithmetic mean, which is the founding paper's rule for the all-NLOS case.

With a :class:`~sdftrack.measure.doppler_evidence.DopplerEvidence` and each row's DFS residual
against the fused prediction, a confident level inside the hysteresis band (within
``hysteresis_db / 2`` of the threshold, where power alone keeps the previous state) is judged by the
DFS instead: the summed NLOS-over-LOS log-likelihood ratio of the smoothing window's rows and the
learned stretch prior. Rows without a prediction are judged by power alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sdftrack.measure.doppler_evidence import DopplerEvidence, DopplerPrediction
from sdftrack.measure.sensing_history import RowHistory
from sdftrack.measure.sensing_level import LevelRing
from sdftrack.motion import constant_velocity_process_noises, constant_velocity_transitions
from sdftrack.scenario.schema import SensingSpec
from sdftrack.types import PROPAGATION_UNKNOWN, Propagation

#: dB of q per unit relative range error: d(20 log10 r)/dr · r = 20 / ln 10 [dB].
DB_PER_RELATIVE_RANGE = 20.0 / np.log(10.0)

_LOS, _NLOS = int(Propagation.LOS), int(Propagation.NLOS)


def normalised_power_db(power_dbm: NDArray[np.float64], range_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Range-normalised received power ``P + 20 log10(r)`` [dB(mW m^2)]."""
    return power_dbm + 20 * np.log10(np.maximum(range_m, 1.0))


def normalised_power_std_db(range_m: NDArray[np.float64], range_std_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """First-order std of ``P + 20 log10(r)`` from the range's std: ``20/ln 10 · σ_r / r`` [dB]."""
    return DB_PER_RELATIVE_RANGE * np.asarray(range_std_m, float) / np.maximum(np.asarray(range_m, float), 1.0)


@dataclass(frozen=True)
class EmitterReference:
    """Where the emitter is believed to be, for the range normalisation.

    Attributes
    ----------
    time_s : float
        Time of the estimate [s].
    state : ndarray (4,)
        ``[x, y, vx, vy]`` [m, m, m/s, m/s]; velocities NaN when unknown (then taken as zero).
    covariance : ndarray (4, 4)
        Covariance of ``state``; a NaN velocity block: velocity unknown (the position's alone is
        used), a NaN position block: position unknown (every row uncertain).
    altitude_m : float
        Emitter altitude [m].
    accel_sigma : float
        White-acceleration intensity with which the covariance grows away from ``time_s`` [m/s^1.5].
    source : str
        Which estimate it is (``graph``, ``graph start``, ``windowed``), for the record.
    fused : bool
        Whether it is the running fused estimate (the online graph's posterior). False for a stand-in while there
        is none (the graph's start fit, the mean of the windowed fixes), whose covariance can be far too small
        where its model does not hold; once the level ring holds values normalised with fused references, the LOS
        level is theirs (:class:`~sdftrack.measure.sensing_level.LevelRing`).
    """

    time_s: float
    state: NDArray[np.float64]
    covariance: NDArray[np.float64]
    altitude_m: float
    accel_sigma: float = 0.0
    source: str = ""
    fused: bool = True

    def __post_init__(self) -> None:
        # The velocity the position is carried along (NaN: unknown, taken as zero), once.
        object.__setattr__(self, "_velocity", np.nan_to_num(np.asarray(self.state[2:4], float)))

    def position_at(self, time_s: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """Horizontal emitter position carried along the estimated velocity to ``time_s`` [m], shape (..., 2)."""
        dt = np.asarray(time_s, float)[..., None] - self.time_s
        return self.state[:2] + dt * self._velocity

    def position_covariance_at(self, time_s: float) -> NDArray[np.float64]:
        """Horizontal position covariance carried by the CV model to ``time_s`` [m^2] (NaN if unknown)."""
        return self.position_covariances_at(np.array([float(time_s)]))[0]

    def position_covariances_at(self, time_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`position_covariance_at` at each of the times ``time_s`` (m,) at once [m^2], shape (m, 2, 2)."""
        dt = np.asarray(time_s, float).reshape(-1) - self.time_s
        # The process noise grows with the step's length, either way in time.
        process = constant_velocity_process_noises(np.abs(dt), self.accel_sigma)
        covariance = np.asarray(self.covariance, float)
        if np.isfinite(covariance).all():
            transition = constant_velocity_transitions(dt)
            return (transition @ covariance @ transition.transpose(0, 2, 1) + process)[:, :2, :2]
        return covariance[:2, :2] + process[:, :2, :2]

    def ranges(
        self, uav_position_m: NDArray[np.float64], time_s: NDArray[np.float64] | float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Slant ranges from the emitter to UAVs at ``uav_position_m`` (n, 3) at ``time_s`` and their std [m].

        The std is to first order ``sqrt(dᵀ P d) / r`` with ``d`` the horizontal offset
        emitter→UAV and ``P`` the position covariance at that time; inf where it is unknown.
        One covariance per distinct time, all in one stacked product.
        """
        position = np.asarray(uav_position_m, float)
        times = np.asarray(time_s, float)
        times = np.full(len(position), times) if times.ndim == 0 else times
        offset = position[:, :2] - self.position_at(times)
        height = position[:, 2] - self.altitude_m
        range_m = np.sqrt(np.sum(offset**2, axis=1) + height**2)
        if not len(times):
            return range_m, np.empty(0)
        ordered = np.sort(times)
        distinct = ordered[np.concatenate([[True], ordered[1:] != ordered[:-1]])]
        which = np.searchsorted(distinct, times)
        covariances = self.position_covariances_at(distinct)
        known = np.isfinite(covariances).all(axis=(1, 2))[which]
        variance = np.full(len(position), np.inf)
        c, d = covariances[which[known]], offset[known]
        # dᵀ P d summed in the order np.einsum("ni,ij,nj->n") sums it (row by row of P).
        variance[known] = (
            (d[:, 0] * c[:, 0, 0] * d[:, 0] + d[:, 0] * c[:, 0, 1] * d[:, 1]) + d[:, 1] * c[:, 1, 0] * d[:, 0]
        ) + d[:, 1] * c[:, 1, 1] * d[:, 1]
        return range_m, np.sqrt(np.maximum(variance, 0.0)) / np.maximum(range_m, 1.0)


@dataclass(frozen=True)
class Rejudgement:
    """A row of an earlier epoch judged again with a better reference.

    Attributes
    ----------
    time_s : float
        Time of the row [s].
    uav : str
        Its UAV.
    previous : int
        The judgement it had (:class:`~sdftrack.types.Propagation` value, ``-1`` not judged).
    state : int
        The new judgement.
    """

    time_s: float
    uav: str
    previous: int
    state: int


def _median(values: list[float]) -> float:
    """The median as :func:`statistics.median` gives it (the mean of the middle two of an even count)."""
    ordered = sorted(values)
    middle = len(ordered) // 2
    return ordered[middle] if len(ordered) % 2 else (ordered[middle - 1] + ordered[middle]) / 2


class PowerSensor:
    """Causal LOS/NLOS judgement per UAV from the received powers all UAVs share.

    :meth:`observe` is the pipeline's entry (ranges from an :class:`EmitterReference`,
    re-judgement of recent rows); :meth:`update` judges rows whose ranges are given.
    """

    def __init__(self, spec: SensingSpec, evidence: DopplerEvidence | None = None) -> None:
        self._spec = spec
        # The DFS residuals' evidence (None: power alone; also power alone for rows without a prediction).
        self._evidence = evidence
        self._rows = RowHistory()
        # The last `level_memory` smoothed confident levels: a ring, so memory is flat on long logs.
        self._ring = LevelRing(spec)
        # Until confident values show a LOS level, every value, however uncertain its range, in a ring
        # of its own: the judgement before the first good estimate (re-judged once there is one).
        self._provisional: LevelRing | None = LevelRing(spec)
        self._provisional_level: tuple[float, float] | None = None
        self._los_level: float | None = None
        self._drop_db = spec.margin_db  # the NLOS threshold's drop below the LOS level [dB]
        self._state: dict[str, int] = {}
        self._rejudged: list[Rejudgement] = []
        # Whether the ranges being normalised with are the fused estimate's (EmitterReference.fused).
        self._fused_reference = True

    @property
    def los_level_db(self) -> float | None:
        """The LOS level of ``q`` found so far [dB(mW m^2)] (None: no LOS cluster seen yet)."""
        return self._los_level

    @property
    def retained_values(self) -> int:
        """Values held now: the level ring's size plus the rows kept per UAV [-]; bounded, whatever the log length."""
        provisional = len(self._provisional) if self._provisional is not None else 0
        return len(self._ring) + provisional + self._rows.retained

    @property
    def threshold_drop_db(self) -> float:
        """How far below the LOS level a smoothed value is judged NLOS (before hysteresis) [dB]."""
        return self._drop_db

    def pop_rejudged(self) -> list[Rejudgement]:
        """The rows whose judgement changed when judged again, since the last call (oldest first)."""
        rejudged, self._rejudged = self._rejudged, []
        return rejudged

    def update(
        self,
        uav: NDArray[np.str_],
        power_dbm: NDArray[np.float64],
        range_m: NDArray[np.float64] | None,
        range_std_m: NDArray[np.float64] | None = None,
        doppler: DopplerPrediction | None = None,
    ) -> NDArray[np.int64]:
        """Judge one epoch's rows; ``range_m`` per row (None: no estimate yet), ``range_std_m`` its std [m].

        ``doppler``: the rows' DFS residuals against a fused prediction, as in :meth:`observe`.

        Without ``range_std_m`` the ranges are taken as exact; without ``range_m`` every row is
        uncertain. Returns the sensed :class:`~sdftrack.types.Propagation` per row (``OLOS`` is
        reported as ``LOS``: power cannot tell them apart), or ``-1`` where the row has no power,
        or its range is too uncertain and the UAV has not been judged before.
        """
        count = len(uav)
        if range_m is None:
            ranges, stds = np.full(count, 1.0), np.full(count, np.inf)
        else:
            ranges = np.asarray(range_m, float)
            stds = np.zeros(count) if range_std_m is None else np.asarray(range_std_m, float)
        time_s = (self._rows.latest_time() or 0.0) + 1.0
        return self._judge(time_s, uav, np.asarray(power_dbm, float), None, ranges, stds, doppler)

    def observe(
        self,
        time_s: float,
        uav: NDArray[np.str_],
        power_dbm: NDArray[np.float64],
        uav_position_m: NDArray[np.float64],
        reference: EmitterReference | None,
        doppler: DopplerPrediction | None = None,
    ) -> NDArray[np.int64]:
        """Judge one epoch's rows with ranges from ``reference`` (None: no estimate yet), as :meth:`update`.

        First the recent rows judged with a worse reference are judged again (:meth:`pop_rejudged`).
        ``doppler``: the rows' DFS residuals against the fused prediction (with a
        :class:`DopplerEvidence` given at construction, they decide where power is in doubt).
        """
        position = np.asarray(uav_position_m, float)
        if reference is None:
            ranges, stds = np.full(len(uav), 1.0), np.full(len(uav), np.inf)
        else:
            self._fused_reference = reference.fused
            # One call of the reference for the rows to judge again and this epoch's rows.
            picked = self._rejudge_candidates(time_s)
            ranges, stds = reference.ranges(
                np.concatenate([self._rows.position_m[picked], position]),
                np.concatenate([self._rows.time_s[picked], np.full(len(position), float(time_s))]),
            )
            count = len(picked[0])
            self._rejudge(picked, ranges[:count], stds[:count])
            ranges, stds = ranges[count:], stds[count:]
        return self._judge(float(time_s), uav, np.asarray(power_dbm, float), position, ranges, stds, doppler)

    # --- internals ---------------------------------------------------------------------------

    def _judge(self, time_s, uav, power_dbm, position, ranges, stds, doppler=None) -> NDArray[np.int64]:
        spec = self._spec
        llr = np.full(len(uav), np.nan)
        if doppler is not None and self._evidence is not None:
            llr = self._evidence.log_likelihood_ratio(doppler)
        level = normalised_power_db(power_dbm, ranges)
        level_std = normalised_power_std_db(ranges, stds)
        smoothed = np.full(len(uav), np.nan)
        smoothed_std = np.full(len(uav), np.inf)
        names = [str(name) for name in uav]
        heard = np.flatnonzero(np.isfinite(power_dbm)).tolist()
        keep = max(spec.smoothing, 1)
        history = self._rows
        for i in heard:
            u = history.row_of(names[i])
            history.append(
                u, time_s, power_dbm[i], None if position is None else position[i], level[i], level_std[i], llr[i]
            )
            history.trim(u, time_s, keep, spec.rejudge_window_s)
            smoothed[i], smoothed_std[i] = self._smoothed(u, history.stop[u])
        confident = np.isfinite(smoothed) & (smoothed_std <= spec.max_normalised_std_db)
        for i in np.flatnonzero(confident).tolist():
            u = history.index[names[i]]
            history.counted[u, history.stop[u] - 1] = True
        self._remember(smoothed[confident])
        if self._provisional is not None:
            values = smoothed[np.isfinite(smoothed)]
            if len(values):  # an unchanged ring shows the level it showed
                self._provisional.add(values)
                self._provisional_level = self._provisional.level_and_drop() or self._provisional_level
        states = np.full(len(uav), PROPAGATION_UNKNOWN, dtype=np.int64)
        changed = counted = 0
        for i in heard:
            name = names[i]
            if not np.isfinite(smoothed[i]):
                continue
            u = history.index[name]
            evidence = self._window_evidence(u, history.stop[u])
            verdict = self._verdict(self._state.get(name, _LOS), smoothed[i], smoothed_std[i], evidence)
            if verdict is not None and name in self._state:
                changed, counted = changed + int(verdict != self._state[name]), counted + 1
            if verdict is None:
                # Too uncertain a range: abstain, keeping the UAV's previous judgement where it has one.
                states[i] = self._state.get(name, PROPAGATION_UNKNOWN)
            else:
                states[i] = self._state[name] = verdict
            history.state[u, history.stop[u] - 1] = states[i]
        if doppler is not None and self._evidence is not None:
            self._learn_evidence(doppler, smoothed, smoothed_std, changed, counted)
        for name in dict.fromkeys(names):
            self._settle(name)
        return states

    def _learn_evidence(self, doppler, smoothed, smoothed_std, changed: int, counted: int) -> None:
        """Teach the DFS evidence from the rows whose power is beyond doubt, and the verdicts' change rate."""
        evidence, spec = self._evidence, self._spec
        evidence.count_verdicts(changed, counted)
        if self._los_level is None:
            return
        threshold = self._los_level - self._drop_db
        confident = np.isfinite(smoothed) & (smoothed_std <= spec.max_normalised_std_db)
        with np.errstate(invalid="ignore"):
            los = confident & (smoothed > threshold + spec.hysteresis_db / 2)
            nlos = confident & (smoothed < threshold - spec.hysteresis_db / 2)
        evidence.learn(doppler, los, nlos)

    def _window_evidence(self, u: int, end: int) -> float:
        """The summed DFS evidence of the rows of :meth:`_smoothed`'s window (NaN when none has any)."""
        window = self._rows.doppler_llr[u, max(self._rows.start[u], end - self._spec.smoothing) : end]
        finite = window[np.isfinite(window)]
        return float(finite.sum()) if len(finite) else float("nan")

    def _settle(self, name: str) -> None:
        """Judge again, with a centred median, the row ``smoothing // 2`` rows back of UAV ``name``.

        A row is first judged on the median of the rows up to it (causal), which lags a change of
        state by ``smoothing // 2`` rows: on tune scenario t06 (a city, where the state changes
        every few seconds) every false alarm was the first row after an NLOS stretch and every miss
        the first row of one. Once the rows after it are in, the median centred on it has no lag;
        a changed judgement is handed out as a :class:`Rejudgement`.
        """
        delay = self._spec.smoothing // 2
        history = self._rows
        u = history.row_of(name)  # (a UAV heard without power has a row too, as it had an entry)
        index = history.stop[u] - 1 - delay
        if delay < 1 or index < history.start[u] or history.state[u, index] == PROPAGATION_UNKNOWN:
            return
        before = int(history.state[u, index - 1]) if index > history.start[u] else PROPAGATION_UNKNOWN
        smoothed, smoothed_std = self._smoothed(u, history.stop[u])
        evidence = self._window_evidence(u, history.stop[u])
        new = self._verdict(_LOS if before == PROPAGATION_UNKNOWN else before, smoothed, smoothed_std, evidence)
        state = int(history.state[u, index])
        if new is not None and new != state:
            self._rejudged.append(Rejudgement(float(history.time_s[u, index]), name, state, new))
            history.state[u, index] = new

    def _verdict(self, previous: int, smoothed_db: float, std_db: float, evidence: float = float("nan")) -> int | None:
        """NLOS or LOS for one smoothed level of std ``std_db``, or None to abstain.

        A confident level (std up to ``max_normalised_std_db``) is judged with hysteresis about
        the UAV's previous state; a less certain one only when it is more than ``uncertain_z``
        stds clear of the threshold. Where a LOS level is known, the level is confident and inside
        the hysteresis band (within ``hysteresis_db / 2`` of the threshold, where power alone only
        keeps the previous state: an OLOS cluster a few dB above a shallow NLOS one), and the
        window's rows have DFS evidence (``evidence``, their summed NLOS-over-LOS log-likelihood
        ratio, :mod:`sdftrack.measure.doppler_evidence`), the verdict is the more likely state
        given that evidence and the learned stretch prior (the pull towards the previous state).
        """
        spec = self._spec
        confident = std_db <= spec.max_normalised_std_db
        if self._los_level is None:
            if self._provisional_level is None:
                return _LOS
            # Before the first confident level: judged as before sensing knew its ranges' stds.
            level, drop = self._provisional_level
            confident, threshold = True, level - drop
        else:
            threshold = self._los_level - self._drop_db
            if (
                confident
                and np.isfinite(evidence)
                and self._evidence is not None
                and abs(smoothed_db - threshold) <= spec.hysteresis_db / 2
            ):
                stay = self._evidence.stay_log_odds
                return _NLOS if evidence + (stay if previous == _NLOS else -stay) > 0 else _LOS
        if confident:
            shift = spec.hysteresis_db / 2 if previous != _NLOS else -spec.hysteresis_db / 2
            return _NLOS if smoothed_db < threshold - shift else _LOS
        clearance = spec.uncertain_z * std_db
        if smoothed_db + clearance < threshold:
            return _NLOS
        if smoothed_db - clearance > threshold:
            return _LOS
        return None

    def _smoothed(self, u: int, end: int) -> tuple[float, float]:
        """UAV ``u``'s median level of the ``smoothing`` rows before column ``end``, and their largest std."""
        window = slice(max(self._rows.start[u], end - self._spec.smoothing), end)
        return _median(self._rows.level_db[u, window].tolist()), max(self._rows.level_std_db[u, window].tolist())

    def _remember(self, values: NDArray[np.float64]) -> None:
        """Add confident smoothed levels to the ring and update the LOS level and threshold from it."""
        if not len(values):  # an unchanged ring shows the level and threshold it showed
            return
        self._ring.add(values, fused=self._fused_reference)
        found = self._ring.level_and_drop()
        if found is not None:
            self._los_level, self._drop_db = found
            self._provisional = None

    def _rejudge_candidates(self, time_s: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """The rows that could be judged again at ``time_s``: (UAV rows, columns), UAV by UAV, oldest first.

        Only rows judged with a std above the gain can gain from any reference.
        """
        spec, history = self._spec, self._rows
        chosen = history.live() & history.located & (history.level_std_db > spec.rejudge_gain_db)
        chosen &= time_s - history.time_s <= spec.rejudge_window_s
        return np.nonzero(chosen)

    def _rejudge(
        self,
        picked: tuple[NDArray[np.int64], NDArray[np.int64]],
        ranges: NDArray[np.float64],
        range_stds: NDArray[np.float64],
    ) -> None:
        """Judge again the ``picked`` rows (:meth:`_rejudge_candidates`) whose range is now better known.

        ``ranges`` and ``range_stds`` are theirs from the new reference [m]. Rows that become
        confident join the level ring first, so the LOS level can be found from rows that
        arrived before any good estimate did.
        """
        spec, history = self._spec, self._rows
        if not len(ranges):
            return
        new_std = normalised_power_std_db(ranges, range_stds)
        better = new_std + spec.rejudge_gain_db < history.level_std_db[picked]
        if not better.any():
            return
        uavs, columns = picked[0][better], picked[1][better]
        history.level_db[uavs, columns] = history.power_dbm[uavs, columns] + 20 * np.log10(
            np.maximum(ranges[better], 1.0)
        )
        history.level_std_db[uavs, columns] = new_std[better]
        # Each affected UAV from its first improved row on (the picked rows are in UAV, then time order).
        affected = [(int(u), int(columns[np.argmax(uavs == u)])) for u in np.unique(uavs)]
        names = history.names
        smoothed_of: list[list[tuple[float, float]]] = []
        newly_confident: list[float] = []
        for u, first in affected:
            smoothed_of.append([self._smoothed(u, j + 1) for j in range(first, history.stop[u])])
            for j, (smoothed, smoothed_std) in enumerate(smoothed_of[-1], start=first):
                if smoothed_std <= spec.max_normalised_std_db and not history.counted[u, j]:
                    newly_confident.append(smoothed)
                    history.counted[u, j] = True
        self._remember(np.array(newly_confident))
        if self._los_level is None:
            return
        for (u, first), smoothed_rows in zip(affected, smoothed_of, strict=True):
            state = int(history.state[u, first - 1]) if first > history.start[u] else PROPAGATION_UNKNOWN
            for j, (smoothed, smoothed_std) in enumerate(smoothed_rows, start=first):
                row_state = int(history.state[u, j])
                evidence = self._window_evidence(u, j + 1)
                new = self._verdict(_LOS if state == PROPAGATION_UNKNOWN else state, smoothed, smoothed_std, evidence)
                if new is None:
                    state = row_state if row_state != PROPAGATION_UNKNOWN else state
                    continue
                if new != row_state:
                    self._rejudged.append(Rejudgement(float(history.time_s[u, j]), names[u], row_state, new))
                    history.state[u, j] = new
                state = new
            if state != PROPAGATION_UNKNOWN:
                self._state[names[u]] = state
