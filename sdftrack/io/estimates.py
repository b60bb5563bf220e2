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

import os
import sys
from collections.abc import Mapping, Sequence
from typing import TextIO

import numpy as np

from sdftrack.io.csv_table import format_floats, read_csv_table, write_csv_file, write_csv_rows
from sdftrack.io.geodetic import geodetic_from_enu
from sdftrack.types import Track

__all__ = ["ESTIMATE_COLUMNS", "ESTIMATE_GEODETIC_COLUMNS", "read_estimates", "write_estimates"]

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
    named_tracks = list(tracks.items()) if isinstance(tracks, Mapping) else [(t.method, t) for t in tracks]
    time_parts, method_order, row_in_track, method_names = [], [], [], []
    state_parts, std_parts = [], []
    for method_index, (method, track) in enumerate(named_tracks):
        k = len(track)
        time_s = np.asarray(track.time_s, float).reshape(k)
        if not np.all(np.isfinite(time_s)):
            raise ValueError(f"track {method!r} has a non-finite estimate time")
        time_parts.append(time_s)
        method_order.append(np.full(k, method_index))
        row_in_track.append(np.arange(k))
        method_names.append(str(method))
        state_parts.append(np.asarray(track.state, float).reshape(k, 4))
        with np.errstate(invalid="ignore"):  # a negative variance reads as an unknown std
            std_parts.append(np.asarray(track.position_std_m, float).reshape(k, 2))

    if named_tracks:
        time_s = np.concatenate(time_parts)
        method_index = np.concatenate(method_order)
        state = np.concatenate(state_parts)
        std_m = np.concatenate(std_parts)
        order = np.lexsort((np.concatenate(row_in_track), method_index, time_s))
        time_s, method_index, state, std_m = time_s[order], method_index[order], state[order], std_m[order]
    else:
        time_s, method_index, state, std_m = np.empty(0), np.empty(0, int), np.empty((0, 4)), np.empty((0, 2))

    header = list(ESTIMATE_COLUMNS)
    columns = [
        format_floats(time_s),
        [method_names[i] for i in method_index.tolist()],
        *(format_floats(state[:, i]) for i in range(4)),
        *(format_floats(std_m[:, i]) for i in range(2)),
    ]
    if origin is not None:
        header += ESTIMATE_GEODETIC_COLUMNS
        plane_points = np.column_stack([state[:, 0], state[:, 1], np.zeros(len(state))])
        latitude, longitude, _ = geodetic_from_enu(plane_points, origin)
        columns += [format_floats(latitude), format_floats(longitude)]

    if path is None:
        write_csv_rows(sys.stdout if stream is None else stream, header, columns)
    else:
        write_csv_file(path, header, columns)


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
