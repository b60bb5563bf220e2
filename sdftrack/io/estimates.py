"""Estimates CSV: every method's emitter estimates, one row per (time, method).

Columns, in this order::

    time_s,method,x_m,y_m,vx_mps,vy_mps,std_x_m,std_y_m[,lat_deg,lon_deg]

- ``x_m, y_m`` [m] and ``vx_mps, vy_mps`` [m/s]: the estimated state in the local ENU frame.
- ``std_x_m, std_y_m`` [m]: square roots of the diagonal of the position covariance.
- ``lat_deg, lon_deg`` [deg] (only when an origin is given): WGS84 latitude and longitude of
  the ENU point ``(x, y, 0)``, i.e. of the estimate placed on the ENU plane through the
  origin (the estimate is 2-D, so it has no altitude of its own).

Unknown values (NaN: e.g. a method without velocity or covariance) are empty fields, never
zeros. Rows are sorted by time, then by method in the order the methods were given.
"""

from __future__ import annotations

import io
import os
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from typing import TextIO

import numpy as np
from numpy.typing import NDArray

from sdftrack.io.csv_table import format_floats, read_csv_table, write_csv_file, write_csv_rows
from sdftrack.io.geodetic import geodetic_from_enu
from sdftrack.types import Estimate, Track

__all__ = ["ESTIMATE_COLUMNS", "ESTIMATE_GEODETIC_COLUMNS", "EstimateStream", "read_estimates", "write_estimates"]

ESTIMATE_COLUMNS = ("time_s", "method", "x_m", "y_m", "vx_mps", "vy_mps", "std_x_m", "std_y_m")
ESTIMATE_GEODETIC_COLUMNS = ("lat_deg", "lon_deg")


def write_estimates(
    path: str | os.PathLike[str] | None,
    tracks: Mapping[str, Track] | Sequence[Track],
    origin: Sequence[float] | None = None,
    stream: TextIO | None = None,
) -> None:
    """Write the estimates CSV (format in the module docstring).

    Parameters
    ----------
    path : str or path-like or None
        Destination file, written atomically. If None, write to ``stream``.
    tracks : dict str -> Track, or list of Track
        The methods' tracks, in the order their rows should follow at equal times. For a
        dict the keys are the method names written; for a list, each ``Track.method``.
    origin : sequence of 3 floats, optional
        ENU origin (lat [deg], lon [deg], alt [m]); when given, ``lat_deg,lon_deg`` are added.
    stream : text stream, optional
        Output when ``path`` is None (default ``sys.stdout``).

    Raises
    ------
    ValueError
        If an estimate time is not finite.
    """
    header, columns = _estimate_table(tracks, origin)
    if path is None:
        write_csv_rows(sys.stdout if stream is None else stream, header, columns)
    else:
        write_csv_file(path, header, columns)


def _estimate_header(origin: Sequence[float] | None) -> list[str]:
    return [*ESTIMATE_COLUMNS, *(ESTIMATE_GEODETIC_COLUMNS if origin is not None else ())]


def _estimate_table(
    tracks: Mapping[str, Track] | Sequence[Track], origin: Sequence[float] | None
) -> tuple[list[str], list[list[str]]]:
    """Header and column-wise fields of the tracks' rows, sorted by time, then track order."""
    return next(_estimate_table_parts(tracks, origin, None))


def _estimate_table_parts(
    tracks: Mapping[str, Track] | Sequence[Track], origin: Sequence[float] | None, part_rows: int | None
) -> Iterator[tuple[list[str], list[list[str]]]]:
    """:func:`_estimate_table` in parts of at most ``part_rows`` rows, in order (None: one part)."""
    named_tracks = list(tracks.items()) if isinstance(tracks, Mapping) else [(t.method, t) for t in tracks]
    time_parts, method_order, row_in_track, method_names = [], [], [], []
    state_parts, variance_parts = [], []
    for method_index, (method, track) in enumerate(named_tracks):
        k = len(track)
        time_parts.append(_finite_times(method, np.asarray(track.time_s, float).reshape(k)))
        method_order.append(np.full(k, method_index))
        row_in_track.append(np.arange(k))
        method_names.append(str(method))
        state_parts.append(np.asarray(track.state, float).reshape(k, 4))
        covariance = np.asarray(track.covariance, float)
        variance_parts.append(np.stack([covariance[:, 0, 0], covariance[:, 1, 1]], axis=-1).reshape(k, 2))
    if not named_tracks:
        return _estimate_row_parts(
            np.empty(0), np.empty(0, int), np.empty(0, int), [], np.empty((0, 4)), np.empty((0, 2)), origin, None
        )
    return _estimate_row_parts(
        np.concatenate(time_parts), np.concatenate(method_order), np.concatenate(row_in_track), method_names,
        np.concatenate(state_parts), np.concatenate(variance_parts), origin, part_rows,
    )  # fmt: skip


def _finite_times(method: str, time_s: NDArray[np.float64]) -> NDArray[np.float64]:
    if not np.all(np.isfinite(time_s)):
        raise ValueError(f"track {method!r} has a non-finite estimate time")
    return time_s


def _estimate_row_parts(
    time_s: NDArray[np.float64],
    method_index: NDArray[np.int64],
    arrival: NDArray[np.int64],
    method_names: Sequence[str],
    state: NDArray[np.float64],
    variance: NDArray[np.float64],
    origin: Sequence[float] | None,
    part_rows: int | None,
) -> Iterator[tuple[list[str], list[list[str]]]]:
    """Header and fields of estimate rows (time, track index, arrival order within the track, state, position
    variances), sorted by time, then track index, then arrival, in parts of at most ``part_rows`` rows (None:
    one part)."""
    order = np.lexsort((arrival, method_index, time_s))
    header = _estimate_header(origin)
    step = max(len(order), 1) if part_rows is None else part_rows
    for start in range(0, max(len(order), 1), step):
        part = order[start : start + step]
        with np.errstate(invalid="ignore"):  # a negative variance reads as an unknown std
            std_m = np.sqrt(variance[part])
        part_state = state[part]
        columns = [
            format_floats(time_s[part]),
            [method_names[i] for i in method_index[part].tolist()],
            *(format_floats(part_state[:, i]) for i in range(4)),
            *(format_floats(std_m[:, i]) for i in range(2)),
        ]
        if origin is not None:
            plane_points = np.column_stack([part_state[:, 0], part_state[:, 1], np.zeros(len(part_state))])
            latitude, longitude, _ = geodetic_from_enu(plane_points, origin)
            columns += [format_floats(latitude), format_floats(longitude)]
        yield header, columns


class EstimateStream:
    """The estimates CSV written while the estimates are made (format in the module docstring).

    The header is written on opening; :meth:`add_epoch` collects one epoch's estimates
    and writes the first ones at once, then at most every ``flush_every_s`` the collected rows, whole lines only, in
    one write, and flushes them, so a reader (or a run killed at any moment) sees a
    valid CSV: the header and every row up to the last line. :meth:`add_tracks` appends
    whole tracks (the batch smoother) after everything collected so far.

    Rows of the epochs are ordered by time, then by track in the order the tracks first
    appeared: the order :func:`write_estimates` gives the same online tracks. Use as a
    context manager: leaving the ``with`` block, normally or not, writes what was
    collected and closes the file.

    Parameters
    ----------
    path : str or path-like or None
        Destination file, created or truncated on opening and written in place (not
        atomically: a run that stops leaves a valid prefix). If None, write to ``stream``.
    origin : sequence of 3 floats, optional
        ENU origin (lat [deg], lon [deg], alt [m]); when given, ``lat_deg,lon_deg`` are added.
    stream : text stream, optional
        Output when ``path`` is None (default ``sys.stdout``); flushed after every write.
    flush_every_s : float
        Longest wait between two writes of collected rows [s] (wall-clock time); 0 writes
        every epoch at once.
    track_rows_per_write : int
        :meth:`add_tracks` formats and writes this many rows at a time [rows] (a day's track at once
        would hold every field as a Python string).
    """

    def __init__(
        self,
        path: str | os.PathLike[str] | None,
        origin: Sequence[float] | None = None,
        stream: TextIO | None = None,
        flush_every_s: float = 0.2,
        track_rows_per_write: int = 8192,
    ) -> None:
        if track_rows_per_write < 1:
            raise ValueError(f"track_rows_per_write must be >= 1, got {track_rows_per_write}")
        self._track_rows_per_write = track_rows_per_write
        self._origin = origin
        self._flush_every_s = flush_every_s
        self._file = None if path is None else open(path, "wb", buffering=0)  # noqa: SIM115 (closed in close())
        self._stream = (sys.stdout if stream is None else stream) if path is None else None
        self._index: dict[str, int] = {}  # track name -> its place in the order of first appearance
        # The collected rows, a list entry each: time, track index, state, position variances.
        self._times: list[float] = []
        self._tracks: list[int] = []
        self._states: list[NDArray[np.float64]] = []
        self._variances: list[tuple[float, float]] = []
        self._last_write_s = time.monotonic()
        #: Estimate rows written so far [-].
        self.rows_written = 0
        self._write(",".join(_estimate_header(origin)) + "\n")

    def __enter__(self) -> EstimateStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def add_epoch(self, time_s: float, estimates: Mapping[str, Estimate]) -> None:
        """Collect one epoch's estimates ``{track name: Estimate}`` (rows written at most ``flush_every_s`` later)."""
        if not np.isfinite(time_s):
            raise ValueError(f"epoch time must be finite, got {time_s!r}")
        index = self._index
        for name, estimate in estimates.items():
            track = index.get(name)
            if track is None:
                track = index[name] = len(index)
            covariance = estimate.covariance
            self._times.append(estimate.time_s)
            self._tracks.append(track)
            self._states.append(estimate.state)
            self._variances.append((covariance[0, 0], covariance[1, 1]))
        # The first rows go out at once (a user sees the tracking start), then at most every flush_every_s.
        if not self.rows_written or time.monotonic() - self._last_write_s >= self._flush_every_s:
            self.flush()

    def flush(self) -> None:
        """Write the collected rows now."""
        if self._times:
            count = len(self._times)
            tracks = np.array(self._tracks, dtype=np.int64)
            time_s = np.array(self._times, float)
            if not np.all(np.isfinite(time_s)):
                names = list(self._index)
                _finite_times(names[int(tracks[np.argmin(np.isfinite(time_s))])], time_s)
            state = np.array(self._states, float).reshape(count, 4)
            variance = np.array(self._variances, float).reshape(count, 2)
            self._times, self._tracks, self._states, self._variances = [], [], [], []
            rows = _estimate_row_parts(
                time_s, tracks, np.arange(count), list(self._index), state, variance, self._origin, None
            )
            self._write_table(*next(rows))
        self._last_write_s = time.monotonic()

    def add_tracks(self, tracks: Mapping[str, Track]) -> None:
        """Write whole tracks (sorted by time, then in the given order) after every row so far."""
        self.flush()
        if tracks:
            self._write_tracks(tracks)

    def close(self) -> None:
        """Write what was collected and close the file (a stream is left open)."""
        if self._file is None and self._stream is None:
            return
        try:
            self.flush()
        finally:
            if self._file is not None:
                self._file.close()
            self._file = self._stream = None

    def _write_tracks(self, tracks: Mapping[str, Track]) -> None:
        # In parts: a day's smoother track as one table of Python strings would cost about 70 MB at the end.
        for header, columns in _estimate_table_parts(tracks, self._origin, self._track_rows_per_write):
            self._write_table(header, columns)

    def _write_table(self, header: list[str], columns: list[list[str]]) -> None:
        text = io.StringIO()
        write_csv_rows(text, header, columns)
        # Drop the header line (fixed column names, never quoted): the rows follow the one written on opening.
        rows = text.getvalue().split("\n", 1)[1]
        self._write(rows)
        self.rows_written += len(columns[0])

    def _write(self, text: str) -> None:
        if not text:
            return
        if self._file is not None:
            data = memoryview(text.encode("utf-8"))
            while data:
                data = data[self._file.write(data) :]
        elif self._stream is not None:
            self._stream.write(text)
            self._stream.flush()


def read_estimates(path: str | os.PathLike[str]) -> dict[str, Track]:
    """Read an estimates CSV written by :func:`write_estimates`.

    Parameters
    ----------
    path : str or path-like
        The CSV file. ``lat_deg, lon_deg``, if present, are ignored (``x_m, y_m`` are exact).

    Returns
    -------
    dict str -> Track
        One track per method, in order of first appearance, rows in file order. Empty fields
        read as NaN. The covariance has ``std_x_m**2`` and ``std_y_m**2`` on its diagonal at
        (0, 0) and (1, 1); every other entry is NaN (unknown: the file does not carry the
        velocity variances or any correlations). Carrier offsets are NaN.

    Raises
    ------
    InputError
        For a missing column, a bad value or a malformed row.
    """
    table = read_csv_table(path)
    table.require(ESTIMATE_COLUMNS)
    time_s = table.float_column("time_s")
    method = table.text_column("method")
    state = np.column_stack([table.float_column(name, required=False) for name in ESTIMATE_COLUMNS[2:6]])
    std_m = np.column_stack([table.float_column(name, required=False) for name in ESTIMATE_COLUMNS[6:8]])
    table.errors.raise_if_any()

    tracks: dict[str, Track] = {}
    for name in dict.fromkeys(method.tolist()):
        rows = np.flatnonzero(method == name)
        covariance = np.full((len(rows), 4, 4), np.nan)
        covariance[:, 0, 0] = std_m[rows, 0] ** 2
        covariance[:, 1, 1] = std_m[rows, 1] ** 2
        tracks[name] = Track(
            method=name,
            time_s=time_s[rows],
            state=state[rows].reshape(-1, 4),
            covariance=covariance,
            carrier_offset_hz=np.full(len(rows), np.nan),
            carrier_offset_std_hz=np.full(len(rows), np.nan),
        )
    return tracks
