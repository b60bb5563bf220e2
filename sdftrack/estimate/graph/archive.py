"""The whole record for the batch smoother, kept compact: epochs past the online window as columns of arrays.

The batch smoother needs every epoch's variables and factors, the online smoother only those of its
window. A :class:`~sdftrack.estimate.graph.book.EpochRecord` is a dozen small numpy arrays, dicts and
GTSAM factor objects (about 5 KB an epoch of five DFSs); once an epoch is older than what the online
smoother and the NLOS look-back still touch, :class:`RecordArchive` keeps its contents as rows of
growing arrays instead (about 0.5 KB an epoch) and builds the record again, equal field by field
(tests/test_graph_archive.py), when it is read. :class:`EpochRecords` is the book's sequence of
records: the archive, then the live records.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from itertools import chain
from typing import NamedTuple

import gtsam
import numpy as np
from numpy.typing import NDArray

from sdftrack.estimate.graph.factors import DopplerRows
from sdftrack.estimate.graph.motion_factors import carrier_drift_link, motion_factor

#: Variable kinds of ``EpochRecord.new_keys``, by code.
_KINDS = ("state", "offset", "bias", "drift")
_KIND_CODE = {kind: code for code, kind in enumerate(_KINDS)}
#: Bias factor kinds: a stretch's prior (one key), a block's random walk (two keys).
_PRIOR, _WALK = 0, 1
#: Most additive keys a row carries when its epoch arrives (the offset, then an NLOS bias).
_MAX_ADDITIVE = 2
#: Records archived together into the columns (one numpy call per column and block, not per record).
_BLOCK = 256
#: The fields of an EpochRecord the archive keeps and rebuilds (a new field must be added here too).
ARCHIVED_FIELDS = ("index", "state_key", "time_s", "rows", "arrival", "uav", "offset_key", "motion", "offset_link",
                   "bias_factors", "new_keys", "stamp_keys", "bias_previous", "los_sigma_hz", "scaled",
                   "bias_links", "drift_key")  # fmt: skip


class _Column:
    """A growing numpy array (rows of a fixed shape), doubling its capacity."""

    __slots__ = ("_data", "size")

    def __init__(self, dtype, shape: tuple[int, ...] = ()) -> None:
        self._data = np.empty((256, *shape), dtype)
        self.size = 0

    def extend(self, values) -> None:
        values = np.asarray(values, self._data.dtype).reshape(-1, *self._data.shape[1:])
        end = self.size + len(values)
        if end > len(self._data):
            grown = np.empty((max(end, 2 * len(self._data)), *self._data.shape[1:]), self._data.dtype)
            grown[: self.size] = self._data[: self.size]
            self._data = grown
        self._data[self.size : end] = values
        self.size = end

    def __getitem__(self, index):
        return self._data[: self.size][index]

    def at(self, position: int):
        """Row ``position`` (``0 <= position < size``, not checked: the archive's own reads)."""
        return self._data[position]

    def between(self, start: int, stop: int) -> NDArray:
        """Rows ``start:stop`` within the size (not checked)."""
        return self._data[start:stop]

    def drop_front(self, count: int) -> None:
        """Drop the first ``count`` rows (into a new array of the rows left, with room for as many again)."""
        left = self._data[count : self.size]
        self._data = np.empty((max(256, 2 * len(left)), *self._data.shape[1:]), self._data.dtype)
        self._data[: len(left)] = left
        self.size = len(left)

    @property
    def nbytes(self) -> int:
        return self._data.nbytes

    @property
    def dtype(self) -> np.dtype:
        return self._data.dtype

    @property
    def shape(self) -> tuple[int, ...]:
        """The shape of one row."""
        return self._data.shape[1:]


class _Table:
    """Variable-length rows per epoch (compressed sparse rows): columns and each epoch's offsets."""

    __slots__ = ("columns", "offsets")

    def __init__(self, *columns: _Column) -> None:
        self.columns = columns
        self.offsets = _Column(np.int64)
        self.offsets.extend([0])

    def extend(self, epochs: list[tuple]) -> None:
        """Append the rows of several epochs: ``epochs[i]`` holds one sequence per column."""
        counts = [len(values[0]) for values in epochs]
        total = sum(counts)
        for position, column in enumerate(self.columns):
            parts = [values[position] for values in epochs]
            if not total:
                continue
            if column.shape or isinstance(parts[0], np.ndarray):
                joined = np.concatenate([np.asarray(part).reshape(-1, *column.shape) for part in parts])
                column.extend(joined)
            else:
                column.extend(np.fromiter(chain.from_iterable(parts), column.dtype, total))
        self.offsets.extend(self.offsets[self.offsets.size - 1] + np.cumsum(counts))

    def drop_front(self, epochs: int) -> None:
        """Drop the rows of the first ``epochs`` epochs."""
        cut = int(self.offsets.at(epochs))
        for column in self.columns:
            column.drop_front(cut)
        self.offsets.drop_front(epochs)
        self.offsets._data[: self.offsets.size] -= cut

    def rows(self, epoch: int) -> list[NDArray]:
        offsets = self.offsets._data
        start, stop = offsets[epoch], offsets[epoch + 1]
        return [column._data[start:stop] for column in self.columns]

    @property
    def nbytes(self) -> int:
        return self.offsets.nbytes + sum(c.nbytes for c in self.columns)


class RecordArchive:
    """Epoch records as columns: appended in order from the run's first epoch, rebuilt on reading.

    Positions count from the oldest record kept (:meth:`drop_oldest` drops the oldest ones).

    Parameters
    ----------
    context : TrackingContext
        Carrier, emitter altitude and the motion model (to rebuild the motion factors).
    record_type, assignment_type : type
        :class:`~sdftrack.estimate.graph.book.EpochRecord` and its ``RowAssignment`` (given by the book, which
        imports this module).
    """

    def __init__(self, context, record_type, assignment_type) -> None:
        self.context = context
        fields = tuple(field.name for field in dataclasses.fields(record_type))
        if set(fields) != set(ARCHIVED_FIELDS):
            raise TypeError(
                f"the archive keeps the record fields {ARCHIVED_FIELDS}, the record has {fields}: "
                "teach RecordArchive the new ones (pack and record)"
            )
        self._record_type, self._assignment_type = record_type, assignment_type
        self._pending: list = []  # archived, not yet packed into the columns
        self._first = 0  # epoch index of the oldest record kept
        self._uav_names: list[str] = []
        self._uav_code: dict[str, int] = {}
        self._uav_dtype = np.dtype("<U1")
        self._uav_array: NDArray[np.str_] | None = None
        # Per epoch.
        self._index = _Column(np.int64)
        self._time_s = _Column(np.float64)
        self._state_key = _Column(np.uint64)
        self._offset_key = _Column(np.uint64)
        self._has_offset = _Column(np.bool_)
        self._has_motion = _Column(np.bool_)
        self._offset_link_sigma = _Column(np.float64)  # NaN: no offset random-walk link
        self._drift_key = _Column(np.uint64)
        self._has_drift = _Column(np.bool_)  # a drift-rate variable (then the offset link is the two-state step)
        self._has_los = _Column(np.bool_)  # los_sigma_hz and scaled are recorded
        # Per DFS row.
        self._rows = _Table(
            _Column(np.float64, (3,)),  # UAV position [m]
            _Column(np.float64, (3,)),  # UAV velocity [m/s]
            _Column(np.float64),  # DFS [Hz]
            _Column(np.float64),  # std on arrival [Hz]
            _Column(np.uint64, (_MAX_ADDITIVE,)),  # additive keys on arrival
            _Column(np.int8),  # how many of them
            _Column(np.bool_),  # biased on arrival
            _Column(np.int32),  # UAV code
            _Column(np.float64),  # nominal LOS std [Hz]
            _Column(np.bool_),  # sensed LOS
        )
        # Per epoch, variable length.
        self._new_keys = _Table(_Column(np.uint64), _Column(np.int8))
        self._stamp_keys = _Table(_Column(np.uint64))
        self._bias_previous = _Table(_Column(np.uint64), _Column(np.uint64))
        self._bias_links = _Table(_Column(np.uint64), _Column(np.uint64), _Column(np.float64))
        self._bias_factors = _Table(_Column(np.int8), _Column(np.uint64), _Column(np.uint64), _Column(np.float64))

    def __len__(self) -> int:
        return self._index.size + len(self._pending)

    @property
    def nbytes(self) -> int:
        """Bytes held by the archive's arrays (their capacity) [B]."""
        columns = (self._index, self._time_s, self._state_key, self._offset_key, self._has_offset,
                   self._has_motion, self._offset_link_sigma, self._has_los, self._drift_key,
                   self._has_drift)  # fmt: skip
        tables = (self._rows, self._new_keys, self._stamp_keys, self._bias_previous, self._bias_links,
                  self._bias_factors)  # fmt: skip
        return sum(c.nbytes for c in columns) + sum(t.nbytes for t in tables)

    @property
    def times_s(self) -> NDArray[np.float64]:
        """Epoch times of the archived records [s]."""
        return np.concatenate([self._time_s[:], [r.time_s for r in self._pending]])

    def first_at_or_after(self, time_s: float) -> int:
        """The position of the first archived record at or after ``time_s`` [s] (``len(self)``: none).

        ``searchsorted(times_s, time_s)`` over the records in time order, without joining the packed
        times and the pending ones into a new array (that copy grew with the log, at every epoch).
        """
        packed = self._time_s[:]
        position = int(np.searchsorted(packed, time_s, side="left"))
        if position < len(packed):
            return position
        return position + sum(1 for r in self._pending if not r.time_s >= time_s)  # as searchsorted orders NaN

    def append(self, record) -> None:
        """Archive ``record``, the epoch after the last archived one (packed into the columns in blocks)."""
        if record.index != self._first + len(self):
            raise ValueError(
                f"the archive holds epochs {self._first}..{self._first + len(self) - 1}: cannot append epoch "
                f"{record.index}"
            )
        self._pending.append(record)
        if len(self._pending) >= _BLOCK:
            self.pack()

    def drop_oldest(self, count: int) -> None:
        """Drop the ``count`` oldest records (the smoother's blocks are past them)."""
        if count <= 0:
            return
        self.pack()
        count = min(count, len(self))
        for column in (self._index, self._time_s, self._state_key, self._offset_key, self._has_offset,
                       self._has_motion, self._offset_link_sigma, self._has_los, self._drift_key,
                       self._has_drift):  # fmt: skip
            column.drop_front(count)
        for table in (self._rows, self._new_keys, self._stamp_keys, self._bias_previous, self._bias_links,
                      self._bias_factors):  # fmt: skip
            table.drop_front(count)
        self._first += count

    def _uav_lookup(self) -> NDArray[np.str_]:
        """The UAV names by code, as an array of the records' string type (cached until a new name)."""
        if self._uav_array is None or len(self._uav_array) != len(self._uav_names):
            self._uav_array = np.array(self._uav_names or [""], self._uav_dtype)
        return self._uav_array

    def pack(self) -> None:
        """Move the records archived since the last block into the columns now."""
        records, self._pending = self._pending, []
        if not records:
            return
        self._index.extend([r.index for r in records])
        self._time_s.extend([r.time_s for r in records])
        self._state_key.extend([r.state_key for r in records])
        self._has_offset.extend([r.offset_key is not None for r in records])
        self._offset_key.extend([r.offset_key if r.offset_key is not None else 0 for r in records])
        self._has_motion.extend([r.motion is not None for r in records])
        has_drift = [r.drift_key is not None for r in records]
        self._has_drift.extend(has_drift)
        self._drift_key.extend([r.drift_key if r.drift_key is not None else 0 for r in records])
        # The two-state step is rebuilt from the keys and the schema; a plain walk from its std.
        self._offset_link_sigma.extend(
            [
                _sigma(r.offset_link) if r.offset_link is not None and not d else np.nan
                for r, d in zip(records, has_drift, strict=True)
            ]
        )
        has_los = [r.los_sigma_hz is not None and r.scaled is not None for r in records]
        self._has_los.extend(has_los)
        rows, new_keys, stamp_keys, bias_previous, bias_links, bias_factors = [], [], [], [], [], []
        for record, los in zip(records, has_los, strict=True):
            n = len(record.rows)
            arrival = record.arrival
            keys = np.zeros((n, _MAX_ADDITIVE), np.uint64)
            counts = np.zeros(n, np.int8)
            for row, extra in enumerate(arrival.additive_keys):
                if extra:
                    if len(extra) > _MAX_ADDITIVE:
                        raise ValueError(f"a row carries {len(extra)} additive keys on arrival (the archive keeps two)")
                    keys[row, : len(extra)] = extra
                    counts[row] = len(extra)
            names = [str(name) for name in record.uav]
            for name in names:
                if name not in self._uav_code:
                    self._uav_code[name] = len(self._uav_names)
                    self._uav_names.append(name)
            if n and record.uav.dtype.itemsize > self._uav_dtype.itemsize:
                self._uav_dtype = record.uav.dtype
                self._uav_array = None
            doppler_rows = record.rows
            rows.append((
                doppler_rows.uav_position_m, doppler_rows.uav_velocity_mps, doppler_rows.doppler_hz,
                arrival.sigma_hz, keys, counts, arrival.biased, [self._uav_code[name] for name in names],
                record.los_sigma_hz if los else np.full(n, np.nan), record.scaled if los else np.zeros(n, bool),
            ))  # fmt: skip
            new_keys.append((list(record.new_keys), [_KIND_CODE[kind] for kind in record.new_keys.values()]))
            stamp_keys.append((record.stamp_keys,))
            bias_previous.append((list(record.bias_previous), list(record.bias_previous.values())))
            links = record.bias_links
            bias_links.append(([p for p, _, _ in links], [k for _, k, _ in links], [s for _, _, s in links]))
            bias_factors.append(_bias_factor_columns(record.bias_factors))
        self._rows.extend(rows)
        self._new_keys.extend(new_keys)
        self._stamp_keys.extend(stamp_keys)
        self._bias_previous.extend(bias_previous)
        self._bias_links.extend(bias_links)
        self._bias_factors.extend(bias_factors)

    def _links_of(self, position: int) -> _LinkEnd:
        """The keys and time of the packed record at ``position`` (the next one's links to it)."""
        return _LinkEnd(
            int(self._state_key.at(position)),
            float(self._time_s.at(position)),
            int(self._offset_key.at(position)) if self._has_offset.at(position) else None,
            int(self._drift_key.at(position)) if self._has_drift.at(position) else None,
        )

    def record(self, position: int, previous=None):
        """The archived record at ``position``, built again; ``previous``: the record before it, if at hand.

        The motion and offset-link factors need the record before's keys and time; without ``previous`` they are
        read from the columns (the oldest record kept has none before it: its links are not built).
        """
        if position < 0 or position >= len(self):
            raise IndexError(f"archived record {position} of {len(self)}")
        if position >= self._index.size:
            return self._pending[position - self._index.size]  # not packed yet: the record itself
        state_key = int(self._state_key.at(position))
        time_s = float(self._time_s.at(position))
        offset_key = int(self._offset_key.at(position)) if self._has_offset.at(position) else None
        drift_key = int(self._drift_key.at(position)) if self._has_drift.at(position) else None
        motion = offset_link = None
        has_motion, sigma = bool(self._has_motion.at(position)), float(self._offset_link_sigma.at(position))
        drift_link = drift_key is not None and position > 0
        if position == 0 and self._first > 0:
            has_motion, sigma, drift_link = False, np.nan, False  # the record before was dropped
        if has_motion or np.isfinite(sigma) or drift_link:
            if previous is None:
                previous = self._links_of(position - 1)
            if drift_link:
                spec = self.context.spec
                offset_link = carrier_drift_link(
                    previous.offset_key, previous.drift_key, offset_key, drift_key, max(time_s - previous.time_s, 1e-6),
                    spec.carrier_offset_walk_hz_per_sqrt_s, spec.graph.carrier_drift_walk_hz_per_s_per_sqrt_s,
                )  # fmt: skip
            if has_motion:
                dt_s = time_s - previous.time_s
                motion = motion_factor(previous.state_key, state_key, max(dt_s, 1e-6), self.context.spec.accel_sigma)
            if np.isfinite(sigma):
                noise = gtsam.noiseModel.Isotropic.Sigma(1, sigma)
                offset_link = gtsam.BetweenFactorDouble(previous.offset_key, offset_key, 0.0, noise)
        position_m, velocity_mps, doppler_hz, sigma_hz, keys, counts, biased, uav, los_sigma, scaled = self._rows.rows(
            position
        )
        additive_keys = tuple(
            tuple(row[:count]) if count else () for row, count in zip(keys.tolist(), counts.tolist(), strict=True)
        )
        has_los = bool(self._has_los.at(position))
        new_keys, kinds = self._new_keys.rows(position)
        (stamp_keys,) = self._stamp_keys.rows(position)
        bias_new, bias_old = self._bias_previous.rows(position)
        link_previous, link_key, link_span = self._bias_links.rows(position)
        factor_kinds, first, second, sigmas = self._bias_factors.rows(position)
        bias_factors: list[gtsam.NonlinearFactor] = []
        for kind, a, b, sigma in zip(factor_kinds, first, second, sigmas, strict=True):
            noise = gtsam.noiseModel.Isotropic.Sigma(1, float(sigma))
            if kind == _PRIOR:
                bias_factors.append(gtsam.PriorFactorDouble(int(a), 0.0, noise))
            else:
                bias_factors.append(gtsam.BetweenFactorDouble(int(a), int(b), 0.0, noise))
        return self._record_type(
            index=int(self._index.at(position)),
            state_key=state_key,
            time_s=time_s,
            rows=DopplerRows(
                [state_key],
                np.zeros(len(doppler_hz), np.int64),
                position_m.copy(),
                velocity_mps.copy(),
                doppler_hz.copy(),
                self.context.carrier_hz,
                self.context.emitter_altitude_m,
            ),
            arrival=self._assignment_type(sigma_hz.copy(), additive_keys, biased.copy()),
            uav=self._uav_lookup()[uav],
            offset_key=offset_key,
            drift_key=drift_key,
            motion=motion,
            offset_link=offset_link,
            bias_factors=bias_factors,
            new_keys={k: _KINDS[c] for k, c in zip(new_keys.tolist(), kinds.tolist(), strict=True)},
            stamp_keys=stamp_keys.tolist(),
            bias_previous=dict(zip(bias_new.tolist(), bias_old.tolist(), strict=True)),
            los_sigma_hz=los_sigma.copy() if has_los else None,
            scaled=scaled.copy() if has_los else None,
            bias_links=tuple(
                (int(p), int(k), float(s)) for p, k, s in zip(link_previous, link_key, link_span, strict=True)
            ),
        )


class _LinkEnd(NamedTuple):
    """What a record's motion and offset links read of the record before it."""

    state_key: int
    time_s: float
    offset_key: int | None
    drift_key: int | None


def _bias_factor_columns(factors) -> tuple[list, list, list, list]:
    """``(kinds, first keys, second keys, stds)`` of a record's bias factors (zero-mean priors and walks)."""
    kinds, first, second, sigmas = [], [], [], []
    for factor in factors:
        keys = list(factor.keys())
        if isinstance(factor, gtsam.PriorFactorDouble) and factor.prior() == 0.0:
            kinds.append(_PRIOR)
            first.append(keys[0])
            second.append(0)
        elif isinstance(factor, gtsam.BetweenFactorDouble) and factor.measured() == 0.0:
            kinds.append(_WALK)
            first.append(keys[0])
            second.append(keys[1])
        else:
            raise TypeError(f"the archive cannot keep a bias factor {type(factor).__name__} (zero prior or walk)")
        sigmas.append(_sigma(factor))
    return kinds, first, second, sigmas


def _sigma(factor) -> float:
    """The std of a one-dimensional factor's isotropic noise model [its unit]."""
    sigmas = factor.noiseModel().sigmas()
    if len(sigmas) != 1:
        raise TypeError(f"the archive keeps one-dimensional factors only, not {len(sigmas)}-dimensional")
    return float(sigmas[0])


class EpochRecords(Sequence):
    """The book's records in epoch order: the archived ones (built on reading), then the live ones (objects).

    Parameters
    ----------
    context : TrackingContext
    record_type, assignment_type : type
        As for :class:`RecordArchive`.
    """

    def __init__(self, context, record_type, assignment_type) -> None:
        self.archive = RecordArchive(context, record_type, assignment_type)
        self.live: list = []

    def __len__(self) -> int:
        return len(self.archive) + len(self.live)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        if index < 0:
            index += len(self)
        archived = len(self.archive)
        if index < archived:
            return self.archive.record(index)
        return self.live[index - archived]

    def __iter__(self) -> Iterator:
        previous = None
        for position in range(len(self.archive)):
            previous = self.archive.record(position, previous)
            yield previous
        yield from list(self.live)

    def __reversed__(self) -> Iterator:
        yield from reversed(list(self.live))
        for position in reversed(range(len(self.archive))):
            yield self.archive.record(position)

    def append(self, record) -> None:
        self.live.append(record)

    def __delitem__(self, index) -> None:
        """Drop the oldest live records (``del records[:count]``; the run keeps no archive then)."""
        if not isinstance(index, slice) or index.start not in (None, 0) or index.step not in (None, 1):
            raise TypeError("only the oldest records can be dropped (del records[:count])")
        if len(self.archive):
            raise ValueError("archived records cannot be dropped")
        del self.live[index]

    def from_time(self, time_s: float) -> Iterator:
        """The records at or after ``time_s`` [s], in order (only those are built)."""
        start = self.archive.first_at_or_after(time_s)
        previous = None
        for position in range(start, len(self.archive)):
            previous = self.archive.record(position, previous)
            yield previous
        yield from (r for r in list(self.live) if r.time_s >= time_s)

    def from_index(self, index: int) -> Iterator:
        """The records of epoch ``index`` and after, in order (only those are built)."""
        archive = self.archive
        archive.pack()
        start = int(np.searchsorted(archive._index[:], index, side="left"))
        previous = None
        for position in range(start, len(archive)):
            previous = archive.record(position, previous)
            yield previous
        yield from (r for r in list(self.live) if r.index >= index)

    def drop_before(self, time_s: float) -> int:
        """Drop the records older than ``time_s`` [s] but the newest of them (the next one's links read it), archived
        or live; the number dropped."""
        archive = self.archive
        archive.pack()
        archived = int(np.searchsorted(archive._time_s[:], time_s, side="left"))
        live = 0
        if archived == len(archive):
            while live < len(self.live) - 1 and self.live[live].time_s < time_s:
                live += 1
        older = archived + live
        count = max(older - 1, 0)
        archive.drop_oldest(min(count, len(archive)))
        if count > archived:
            del self.live[: count - archived]
            archive._first = self.live[0].index  # the archive, empty now, goes on from the oldest live record
        return count

    def archive_before(self, time_s: float) -> None:
        """Move the live records older than ``time_s`` [s] into the archive (the newest always stays live)."""
        count = 0
        while count < len(self.live) - 1 and self.live[count].time_s < time_s:
            count += 1
        for record in self.live[:count]:
            self.archive.append(record)
        del self.live[:count]
