"""DFS measurement logs and truth files (CSV).

Measurement log format
----------------------
One row per DFS measurement, a header row, commas. Lines whose first non-blank character is
``#`` are comments and blank lines are skipped; line numbers in error messages are physical
line numbers of the file (comments and blank lines counted). A quoted field may not span lines.

Required columns (any order; unknown columns are ignored):

- ``time_s`` -- centre of the DFS integration interval [s]
- ``uav`` -- receiver id (surrounding spaces are stripped)
- position, exactly one of: ``x_m, y_m, z_m`` (local ENU [m]) or ``lat_deg, lon_deg, alt_m``
  (WGS84 latitude [deg], longitude [deg], altitude above the ellipsoid [m])
- ``vx_mps, vy_mps, vz_mps`` -- velocity, ENU [m/s]
- ``doppler_hz`` -- measured received frequency minus the nominal carrier [Hz]

Optional columns: ``power_dbm`` [dBm] and ``doppler_sigma_hz`` [Hz, > 0]; a missing column or an
empty field reads as NaN. ``propagation_cue``: the receiver's own LOS/NLOS judgement from the signal,
``LOS``, ``OLOS`` or ``NLOS``; a missing column or an empty field reads as none (-1). Every other
numeric value must be a finite number, and a UAV's speed at most
:data:`~sdftrack.io.plausibility.MAX_UAV_SPEED_MPS`. Lines may end in LF, CRLF or CR. Rows of
different UAVs may come in any order, but within one UAV time must strictly increase.

Any violation raises :class:`~sdftrack.io.errors.InputError`; when a file has several
problems, the one on the earliest line is reported.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sdftrack.io.columns import (
    ENU_COLUMNS,
    GEODETIC_COLUMNS,
    MEASUREMENT_COLUMNS_ENU,
    MEASUREMENT_COLUMNS_GEODETIC,
    TRUTH_COLUMNS,
    VELOCITY_COLUMNS,
)
from sdftrack.io.csv_table import (
    CsvChunks,
    CsvTable,
    FirstError,
    check_written_values,
    format_floats,
    read_csv_table,
    write_csv_file,
    write_csv_rows,
)
from sdftrack.io.errors import InputError
from sdftrack.io.geodetic import Origin, check_origin, enu_from_geodetic, geodetic_from_enu
from sdftrack.io.plausibility import check_speeds, time_step_warnings
from sdftrack.io.truth import read_truth, write_truth
from sdftrack.types import PROPAGATION_UNKNOWN, MeasurementSet, Propagation

#: Size of the slices a measurement log is read in [bytes] (about 6 000 rows): the peak memory of
#: reading is one slice's text fields (some 10 MB) plus the whole log's numbers.
LOG_CHUNK_BYTES = 1 << 20

__all__ = [
    "GEODETIC_COLUMNS",
    "MEASUREMENT_COLUMNS_ENU",
    "MEASUREMENT_COLUMNS_GEODETIC",
    "TRUTH_COLUMNS",
    "CsvTable",
    "FirstError",
    "MeasurementLog",
    "format_floats",
    "read_csv_table",
    "read_measurements",
    "read_truth",
    "write_csv_file",
    "write_csv_rows",
    "write_measurements",
    "write_truth",
]


@dataclass(frozen=True)
class MeasurementLog:
    """A measurement log as read from a file.

    Attributes
    ----------
    measurements : MeasurementSet
        The rows in file order; positions [m] and velocities [m/s] in the local ENU frame.
    origin : tuple of 3 floats or None
        Latitude [deg], longitude [deg], altitude [m] of the ENU origin when the log was
        geodetic; None when it was already ENU.
    path : str
        The file read.
    warnings : tuple of str
        Doubts about the file that do not stop it being read (e.g. times that look like
        milliseconds), each naming the file and line; the CLI prints them on stderr.
    """

    measurements: MeasurementSet
    origin: Origin | None
    path: str
    warnings: tuple[str, ...] = ()


def read_measurements(path: str | os.PathLike[str], origin: Sequence[float] | None = None) -> MeasurementLog:
    """Read a DFS measurement log (format in the module docstring).

    Parameters
    ----------
    path : str or path-like
        The CSV file.
    origin : sequence of 3 floats, optional
        ENU origin (lat [deg], lon [deg], alt [m]) for a geodetic log. Default: the first data row's
        latitude and longitude at altitude 0 (of the log's altitude datum, so the emitter plane's height
        is given in that datum). Not used for an ENU log (whose positions are already local).

    Returns
    -------
    MeasurementLog

    Raises
    ------
    InputError
        For any bad input (missing column, bad value, time not increasing within a UAV, empty
        file, wrong field count, ...); the problem on the earliest line is reported.
    ValueError
        If ``origin`` itself is invalid.
    """
    explicit_origin = None if origin is None else check_origin(origin)
    # A slice of rows at a time: the fields of a long log as text would take ten times its numbers.
    chunks = CsvChunks(path, chunk_bytes=LOG_CHUNK_BYTES)
    header_table = chunks.table()

    has_enu = any(name in header_table for name in ENU_COLUMNS)
    has_geodetic = any(name in header_table for name in GEODETIC_COLUMNS)
    if has_enu and has_geodetic:
        raise header_table.error(
            "both ENU (x_m,y_m,z_m) and geodetic (lat_deg,lon_deg,alt_m) position columns are present; give one"
        )
    if not has_enu and not has_geodetic:
        raise header_table.error("no position columns: need x_m,y_m,z_m (ENU) or lat_deg,lon_deg,alt_m (geodetic)")
    position_columns = GEODETIC_COLUMNS if has_geodetic else ENU_COLUMNS
    header_table.require(("time_s", "uav", *position_columns, *VELOCITY_COLUMNS, "doppler_hz"))

    parts = [_parse_rows(chunk, has_geodetic) for chunk in chunks]
    table = chunks.table()
    if not len(table) and not table.has_more_rows:
        raise InputError("no data rows after the header", path=table.path)
    columns = {
        name: np.concatenate([part[name] for part in parts]) if parts else empty
        for name, empty in _parse_rows(None, has_geodetic).items()
    }
    time_s, uav, velocity_mps = columns["time_s"], columns["uav"], columns["velocity_mps"]
    _check_time_order(table, time_s, uav)
    check_speeds(table, velocity_mps)
    table.errors.raise_if_any()
    warnings = time_step_warnings(table, time_s, uav)

    log_origin = None
    if has_geodetic:
        latitude, longitude, altitude = columns["lat_deg"], columns["lon_deg"], columns["alt_m"]
        # Default: under the first row at altitude 0 of the log's own datum, so the UAVs keep their height
        # above the emitter plane (--emitter-altitude-m, in that datum); at the first row's altitude the
        # plane would sit at flight height, a degenerate geometry.
        log_origin = explicit_origin or (float(latitude[0]), float(longitude[0]), 0.0)
        position_m = enu_from_geodetic(latitude, longitude, altitude, log_origin)
    else:
        position_m = columns["position_m"]
    measurements = MeasurementSet(
        time_s=time_s,
        uav=uav,
        position_m=position_m.reshape(-1, 3),
        velocity_mps=velocity_mps.reshape(-1, 3),
        doppler_hz=columns["doppler_hz"],
        power_dbm=columns["power_dbm"],
        doppler_sigma_hz=columns["doppler_sigma_hz"],
        propagation_cue=columns["propagation_cue"],
    )
    return MeasurementLog(measurements=measurements, origin=log_origin, path=table.path, warnings=tuple(warnings))


def _propagation_cue_column(table: CsvTable) -> NDArray[np.int64]:
    """The optional ``propagation_cue`` column as :class:`Propagation` values, -1 where empty or absent."""
    n = len(table)
    if "propagation_cue" not in table:
        return np.full(n, PROPAGATION_UNKNOWN, dtype=np.int64)
    labels = table.text_column("propagation_cue", allow_empty=True)
    cue = np.full(n, PROPAGATION_UNKNOWN, dtype=np.int64)
    known = labels == ""
    for state in Propagation:
        cue[labels == state.label] = int(state)
        known |= labels == state.label
    if not known.all():
        row = int(np.argmin(known))
        message = f"expected LOS, OLOS, NLOS or an empty field, got {str(labels[row])!r}"
        table.errors.offer(row, table.position("propagation_cue"), table.error(message, row, "propagation_cue"))
    return cue


def _parse_rows(table: CsvTable | None, geodetic: bool) -> dict[str, NDArray]:
    """One slice's columns as arrays (problems recorded in ``table.errors``); None: empty arrays."""
    if table is None:
        empty = np.empty(0)
        positions = (
            {"lat_deg": empty, "lon_deg": empty, "alt_m": empty} if geodetic else {"position_m": np.empty((0, 3))}
        )
        return {
            "time_s": empty, "uav": np.array([], dtype=str), **positions, "velocity_mps": np.empty((0, 3)),
            "doppler_hz": empty, "power_dbm": empty, "doppler_sigma_hz": empty,
            "propagation_cue": np.empty(0, dtype=np.int64),
        }  # fmt: skip
    columns: dict[str, NDArray] = {"time_s": table.float_column("time_s"), "uav": table.text_column("uav")}
    if geodetic:
        columns["lat_deg"] = table.float_column(
            "lat_deg", valid=lambda v: (v >= -90.0) & (v <= 90.0), valid_text="a latitude in [-90, 90] degrees"
        )
        columns["lon_deg"] = table.float_column(
            "lon_deg", valid=lambda v: (v >= -180.0) & (v < 360.0), valid_text="a longitude in [-180, 360) degrees"
        )
        columns["alt_m"] = table.float_column("alt_m")
    else:
        columns["position_m"] = np.column_stack([table.float_column(name) for name in ENU_COLUMNS]).reshape(-1, 3)
    columns["velocity_mps"] = np.column_stack([table.float_column(name) for name in VELOCITY_COLUMNS]).reshape(-1, 3)
    columns["doppler_hz"] = table.float_column("doppler_hz")
    columns["power_dbm"] = table.float_column("power_dbm", required=False)
    columns["doppler_sigma_hz"] = table.float_column(
        "doppler_sigma_hz", required=False, valid=lambda v: v > 0, valid_text="a standard deviation > 0 [Hz]"
    )
    columns["propagation_cue"] = _propagation_cue_column(table)
    return columns


def _check_time_order(table: CsvTable, time_s: NDArray[np.float64], uav: NDArray[np.str_]) -> None:
    """Record the first row whose time is not after the previous row of the same UAV."""
    # Only rows before the first problem found so far: their times and ids are all valid.
    n = table.clean_row_count()
    if n < 2:
        return
    _, uav_code = np.unique(uav[:n], return_inverse=True)
    order = np.argsort(uav_code, kind="stable")  # rows grouped by UAV, file order within each
    same_uav = uav_code[order[1:]] == uav_code[order[:-1]]
    not_after = same_uav & (np.diff(time_s[:n][order]) <= 0.0)
    if not not_after.any():
        return
    later_rows, earlier_rows = order[1:][not_after], order[:-1][not_after]
    pick = int(np.argmin(later_rows))
    row, previous = int(later_rows[pick]), int(earlier_rows[pick])
    time_now, time_before, uav_id = float(time_s[row]), float(time_s[previous]), str(uav[row])
    previous_line = table.line_numbers[previous]
    if time_now == time_before:
        message = f"duplicate time {time_now!r} s for uav {uav_id!r} (same as line {previous_line})"
    else:
        message = (
            f"time goes backwards for uav {uav_id!r}: {time_now!r} s after {time_before!r} s on line {previous_line}"
        )
    table.errors.offer(row, table.position("time_s"), table.error(message, row, "time_s"))


def write_measurements(
    path: str | os.PathLike[str], measurements: MeasurementSet, origin: Sequence[float] | None = None
) -> None:
    """Write a DFS measurement log, atomically.

    Parameters
    ----------
    path : str or path-like
        Destination file (replaced only once completely written).
    measurements : MeasurementSet
        Rows to write, in their order; positions [m] and velocities [m/s] in ENU.
    origin : sequence of 3 floats, optional
        If given, positions are written as WGS84 ``lat_deg,lon_deg,alt_m`` of the ENU
        positions about this origin (lat [deg], lon [deg], alt [m]); else as ``x_m,y_m,z_m``.

    Notes
    -----
    Floats are written at full precision; NaN power / DFS sigma and an unknown (-1) propagation cue are
    written as empty fields.
    Reading a geodetic log back needs the same ``origin`` to reproduce the ENU positions.

    Raises
    ------
    ValueError
        If a required value is not finite, an optional one is infinite, or an id is empty.
    """
    n = len(measurements)
    position_m = np.asarray(measurements.position_m, float).reshape(n, 3)
    velocity_mps = np.asarray(measurements.velocity_mps, float).reshape(n, 3)
    time_s = np.asarray(measurements.time_s, float)
    doppler_hz = np.asarray(measurements.doppler_hz, float)
    power_dbm = np.asarray(measurements.power_dbm, float)
    doppler_sigma_hz = np.asarray(measurements.doppler_sigma_hz, float)
    for name, values in (("time_s", time_s), ("position_m", position_m), ("velocity_mps", velocity_mps)):
        check_written_values(name, values, allow_nan=False)
    check_written_values("doppler_hz", doppler_hz, allow_nan=False)
    check_written_values("power_dbm", power_dbm, allow_nan=True)
    check_written_values("doppler_sigma_hz", doppler_sigma_hz, allow_nan=True)
    uav = [str(u) for u in np.asarray(measurements.uav).tolist()]
    if any(not u.strip() for u in uav):
        raise ValueError("uav ids must not be empty")

    if origin is None:
        header, position_fields = MEASUREMENT_COLUMNS_ENU, [format_floats(position_m[:, k]) for k in range(3)]
    else:
        header = MEASUREMENT_COLUMNS_GEODETIC
        position_fields = [format_floats(v) for v in geodetic_from_enu(position_m, origin)]
    columns = [
        format_floats(time_s),
        uav,
        *position_fields,
        *(format_floats(velocity_mps[:, k]) for k in range(3)),
        format_floats(doppler_hz),
        format_floats(power_dbm),
        format_floats(doppler_sigma_hz),
        _propagation_cue_labels(measurements.propagation_cue),
    ]
    write_csv_file(path, header, columns)


def _propagation_cue_labels(cue: NDArray[np.int64]) -> list[str]:
    labels = {int(state): state.label for state in Propagation} | {PROPAGATION_UNKNOWN: ""}
    try:
        return [labels[int(c)] for c in np.asarray(cue).tolist()]
    except KeyError as error:
        raise ValueError(f"propagation cue {error.args[0]} is none of -1, {', '.join(labels)}") from None
