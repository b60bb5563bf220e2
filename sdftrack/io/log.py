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

Optional columns: ``power_dbm`` [dBm] and ``doppler_sigma_hz`` [Hz]; a missing column or an
empty field reads as NaN. Every other numeric value must be a finite number. Rows of
different UAVs may come in any order, but within one UAV time must strictly increase.

Any violation raises :class:`~sdftrack.io.errors.InputError`; when a file has several
problems, the one on the earliest line is reported.
"""

from __future__ import annotations

import csv
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from itertools import repeat
from typing import TextIO

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sdftrack.io.atomic import atomic_open
from sdftrack.io.errors import InputError
from sdftrack.io.geodetic import Origin, check_origin, enu_from_geodetic, geodetic_from_enu
from sdftrack.types import MeasurementSet

__all__ = [
    "GEODETIC_COLUMNS",
    "MEASUREMENT_COLUMNS_ENU",
    "MEASUREMENT_COLUMNS_GEODETIC",
    "TRUTH_COLUMNS",
    "MeasurementLog",
    "read_measurements",
    "read_truth",
    "write_measurements",
    "write_truth",
]

ENU_COLUMNS = ("x_m", "y_m", "z_m")
GEODETIC_COLUMNS = ("lat_deg", "lon_deg", "alt_m")
VELOCITY_COLUMNS = ("vx_mps", "vy_mps", "vz_mps")
OPTIONAL_COLUMNS = ("power_dbm", "doppler_sigma_hz")
MEASUREMENT_COLUMNS_ENU = ("time_s", "uav", *ENU_COLUMNS, *VELOCITY_COLUMNS, "doppler_hz", *OPTIONAL_COLUMNS)
MEASUREMENT_COLUMNS_GEODETIC = ("time_s", "uav", *GEODETIC_COLUMNS, *VELOCITY_COLUMNS, "doppler_hz", *OPTIONAL_COLUMNS)
TRUTH_COLUMNS = ("time_s", *ENU_COLUMNS, *VELOCITY_COLUMNS)


# --------------------------------------------------------------------------------------------
# Shared CSV machinery (also used by sdftrack.io.estimates)
# --------------------------------------------------------------------------------------------


class FirstError:
    """Keeps the input problem that comes first in the file (by row, then by column position)."""

    def __init__(self) -> None:
        self._key: tuple[int, int] | None = None
        self.error: InputError | None = None

    def offer(self, row_index: int, column_position: int, error: InputError) -> None:
        key = (row_index, column_position)
        if self._key is None or key < self._key:
            self._key, self.error = key, error

    @property
    def row_index(self) -> int | None:
        """Data row index of the kept problem (None if there is none)."""
        return None if self._key is None else self._key[0]

    def raise_if_any(self) -> None:
        if self.error is not None:
            raise self.error


@dataclass
class CsvTable:
    """A CSV file split into a header and column-wise data fields, with physical line numbers.

    The data stop before the first row with the wrong number of fields (or a quoted field
    spanning lines); that problem, if any, is already in ``errors``, so every kept row has one
    field per header column and any problem found in them comes earlier in the file.

    Attributes
    ----------
    path : str
        The file, as named by the caller.
    header : list of str
        Column names (surrounding spaces stripped).
    header_line : int
        Physical line number of the header.
    columns : list of list of str
        Raw fields of each header column, one per kept data row.
    line_numbers : list of int
        Physical line number of each kept data row.
    errors : FirstError
        The earliest problem found so far.
    has_more_rows : bool
        True when rows were cut at a malformed row.
    """

    path: str
    header: list[str]
    header_line: int
    columns: list[list[str]]
    line_numbers: list[int]
    errors: FirstError = field(default_factory=FirstError)
    has_more_rows: bool = False

    def __contains__(self, name: str) -> bool:
        return name in self.header

    def __len__(self) -> int:
        return len(self.line_numbers)

    def position(self, name: str) -> int:
        return self.header.index(name)

    def error(self, message: str, row_index: int | None = None, column: str | None = None) -> InputError:
        """An InputError located at a data row (or at the header when ``row_index`` is None)."""
        line = self.header_line if row_index is None else self.line_numbers[row_index]
        return InputError(message, path=self.path, line=line, column=column)

    def require(self, names: Sequence[str]) -> None:
        """Raise InputError for the first of ``names`` missing from the header."""
        for name in names:
            if name not in self.header:
                shown = ",".join(self.header)
                raise self.error(f"missing required column {name} (header is: {shown})", column=name)

    def strings(self, name: str) -> list[str]:
        """The raw fields of column ``name``."""
        return self.columns[self.position(name)]

    def text_column(self, name: str, allow_empty: bool = False) -> NDArray[np.str_]:
        """Column ``name`` as stripped strings; an empty field is recorded as a problem unless allowed."""
        if not len(self):
            return np.array([], dtype=str)
        values = np.char.strip(np.array(self.strings(name), dtype=str))
        if not allow_empty:
            empty = np.flatnonzero(values == "")
            if len(empty):
                row_index = int(empty[0])
                self.errors.offer(row_index, self.position(name), self.error("empty field", row_index, name))
        return values

    def float_column(
        self,
        name: str,
        required: bool = True,
        valid: Callable[[NDArray[np.float64]], NDArray[np.bool_]] | None = None,
        valid_text: str = "",
    ) -> NDArray[np.float64]:
        """Column ``name`` as floats; problems are recorded in ``errors``.

        Parameters
        ----------
        name : str
            Column name. A column absent from the header reads as all NaN.
        required : bool
            If True every field must be a finite number; if False an empty field reads as NaN
            (but a non-empty field must still be a finite number).
        valid : callable, optional
            Extra check on the finite values, returning a mask of the acceptable ones.
        valid_text : str
            What ``valid`` requires, for the message (e.g. ``"a latitude in [-90, 90] degrees"``).

        Returns
        -------
        ndarray (N,)
            The values; NaN where empty or bad.
        """
        n = len(self)
        if name not in self.header:
            return np.full(n, np.nan)
        strings = self.strings(name)
        values, empty, unparsable = _parse_floats(strings, allow_empty=not required)
        finite = np.isfinite(values)
        bad = unparsable | (~finite & ~empty) | (empty & required)
        if valid is not None:
            bad |= finite & ~valid(np.where(finite, values, 0.0))
        if bad.any():
            row_index = int(np.argmax(bad))
            got = "an empty field" if empty[row_index] else repr(strings[row_index])
            if finite[row_index] and valid_text:
                expected = valid_text
            else:
                expected = "a finite number" if required else "a finite number or an empty field"
            self.errors.offer(
                row_index, self.position(name), self.error(f"expected {expected}, got {got}", row_index, name)
            )
            values = np.where(bad, np.nan, values)
        return values

    def clean_row_count(self) -> int:
        """Number of leading rows in which no problem has been found so far."""
        first = self.errors.row_index
        return len(self) if first is None else first


def _parse_floats(strings: list[str], allow_empty: bool) -> tuple[NDArray, NDArray[np.bool_], NDArray[np.bool_]]:
    """Parse fields as floats.

    Returns the values (NaN where empty or unparsable), the empty-field mask and the
    unparsable mask. Empty means blank after stripping spaces.
    """
    n = len(strings)
    nan = float("nan")
    try:
        # Fast path: Python's float() in C loops; the usual file has no bad field.
        if allow_empty:
            values = np.fromiter((float(s) if s else nan for s in strings), float, count=n)
            empty = np.fromiter((not s for s in strings), bool, count=n)
        else:
            values, empty = np.fromiter(map(float, strings), float, count=n), np.zeros(n, dtype=bool)
        return values, empty, np.zeros(n, dtype=bool)
    except ValueError:
        pass
    # Slow path, only for a file with a bad (or blank-but-spaced) field: find which ones.
    values = np.full(n, np.nan)
    empty = np.zeros(n, dtype=bool)
    unparsable = np.zeros(n, dtype=bool)
    for index, item in enumerate(strings):
        if not item.strip():
            empty[index] = True
            continue
        try:
            values[index] = float(item)
        except ValueError:
            unparsable[index] = True
    return values, empty, unparsable


def _is_data_line(line: str) -> bool:
    stripped = line.strip()
    return bool(stripped) and stripped[0] != "#"


def read_csv_table(path: str | os.PathLike[str]) -> CsvTable:
    """Split a CSV file into header and column-wise fields, skipping comments and blank lines.

    Parameters
    ----------
    path : str or path-like
        The file.

    Returns
    -------
    CsvTable
        With any wrong-field-count problem already recorded in its ``errors``.

    Raises
    ------
    InputError
        If the file cannot be read, is not UTF-8 text, has no header row or repeats a column.
    """
    shown_path = os.fspath(path)
    try:
        with open(path, "rb") as stream:
            data = stream.read()
    except OSError as exc:
        raise InputError(f"cannot read the file: {exc.strerror or exc}", path=shown_path) from exc
    try:
        # utf-8-sig: tolerate the byte-order mark spreadsheet programs write.
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise InputError(f"not UTF-8 text (byte {data[exc.start]:#04x}: {exc.reason})", shown_path, line) from exc

    lines = text.replace("\r\n", "\n").split("\n")
    # Most lines are data: test the first character and only look closer when it is a space.
    kept_index = [
        index
        for index, line in enumerate(lines)
        if line and line[0] != "#" and (not line[0].isspace() or _is_data_line(line))
    ]
    if not kept_index:
        raise InputError("empty file: no header row", path=shown_path)
    kept_lines = [lines[index] for index in kept_index]
    line_numbers = [index + 1 for index in kept_index]

    if '"' in text:
        header, columns, cut_at, cut_message = _split_quoted(shown_path, kept_lines, line_numbers)
    else:
        header, columns, cut_at, cut_message = _split_plain(kept_lines)
    header = [name.strip() for name in header]
    n_rows = len(kept_lines) - 1 if cut_at is None else cut_at
    table = CsvTable(
        path=shown_path,
        header=header,
        header_line=line_numbers[0],
        columns=columns,
        line_numbers=line_numbers[1 : n_rows + 1],
    )
    seen: set[str] = set()
    for name in header:
        if name and name in seen:
            raise table.error("column appears more than once in the header", column=name)
        seen.add(name)
    if cut_at is not None:
        cut_error = InputError(cut_message, path=shown_path, line=line_numbers[1 + cut_at])
        table.errors.offer(cut_at, -1, cut_error)
        table.has_more_rows = True
    return table


def _field_count_message(n_header: int, n_fields: int) -> str:
    return f"expected {n_header} fields as in the header, got {n_fields}"


def _split_plain(lines: list[str]) -> tuple[list[str], list[list[str]], int | None, str]:
    """Split unquoted CSV lines (header first) into columns; fast: no per-row lists."""
    header = lines[0].split(",")
    n_columns = len(header)
    body = lines[1:]
    comma_counts = np.fromiter(map(str.count, body, repeat(",")), dtype=np.int64, count=len(body))
    wrong = np.flatnonzero(comma_counts != n_columns - 1)
    cut_at = int(wrong[0]) if len(wrong) else None
    n_rows = len(body) if cut_at is None else cut_at
    fields = ",".join(body[:n_rows]).split(",") if n_rows else []
    columns = [fields[position::n_columns] for position in range(n_columns)]
    message = "" if cut_at is None else _field_count_message(n_columns, int(comma_counts[cut_at]) + 1)
    return header, columns, cut_at, message


def _split_quoted(
    path: str, lines: list[str], line_numbers: list[int]
) -> tuple[list[str], list[list[str]], int | None, str]:
    """Split CSV lines that use quoting with the csv module, one record per line."""
    reader = csv.reader(lines)
    rows: list[list[str]] = []
    cut_at, message = None, ""
    try:
        for row in reader:
            if reader.line_num != len(rows) + 1:
                message = "quoted field is not closed on this line (a field cannot span lines)"
            elif rows and len(row) != len(rows[0]):
                message = _field_count_message(len(rows[0]), len(row))
            else:
                rows.append(row)
                continue
            if not rows:
                raise InputError(f"header: {message}", path=path, line=line_numbers[0])
            cut_at = len(rows) - 1  # a data row index
            break
    except csv.Error as exc:
        raise InputError(f"not readable as CSV: {exc}", path=path, line=line_numbers[len(rows)]) from exc
    header, body = rows[0], rows[1:]
    columns = [list(column) for column in zip(*body, strict=True)] if body else [[] for _ in header]
    return header, columns, cut_at, message


def format_floats(values: ArrayLike) -> list[str]:
    """Fields for floats at full precision (the shortest repr that round-trips); NaN -> empty field."""
    array = np.asarray(values, float).ravel()
    fields = list(map(repr, array.tolist()))
    for index in np.flatnonzero(np.isnan(array)).tolist():
        fields[index] = ""
    return fields


def _check_written_values(name: str, values: NDArray, allow_nan: bool) -> None:
    """Refuse to write a value the readers would reject (before any output is made)."""
    ok = np.isfinite(values) | (np.isnan(values) if allow_nan else False)
    if not np.all(ok):
        index = np.unravel_index(int(np.argmax(~ok.ravel())), values.shape)
        allowed = "finite or NaN" if allow_nan else "finite"
        raise ValueError(f"{name} must be {allowed}; element {tuple(map(int, index))} is {values[index]!r}")


_NEEDS_QUOTING = re.compile(r'[",\r\n]')


def write_csv_rows(stream: TextIO, header: Sequence[str], columns: Sequence[Sequence[str]]) -> None:
    """Write a header and column-wise fields as CSV to an open text stream."""
    if any(_NEEDS_QUOTING.search("".join(fields)) for fields in (header, *columns)):
        writer = csv.writer(stream, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(zip(*columns, strict=True))
        return
    # Nothing to quote (the usual case): join directly, several times faster than csv.writer.
    stream.write(",".join(header) + "\n")
    if columns and len(columns[0]):
        stream.write("\n".join(map(",".join, zip(*columns, strict=True))) + "\n")


def write_csv_file(path: str | os.PathLike[str], header: Sequence[str], columns: Sequence[Sequence[str]]) -> None:
    """Write a header and column-wise fields as a CSV file, atomically."""
    with atomic_open(path, "w", newline="") as stream:
        write_csv_rows(stream, header, columns)


# --------------------------------------------------------------------------------------------
# Measurement logs
# --------------------------------------------------------------------------------------------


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
    """

    measurements: MeasurementSet
    origin: Origin | None
    path: str


def read_measurements(path: str | os.PathLike[str], origin: Sequence[float] | None = None) -> MeasurementLog:
    """Read a DFS measurement log (format in the module docstring).

    Parameters
    ----------
    path : str or path-like
        The CSV file.
    origin : sequence of 3 floats, optional
        ENU origin (lat [deg], lon [deg], alt [m]) for a geodetic log. Default: the position
        of the first data row. Not used for an ENU log (whose positions are already local).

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
    table = read_csv_table(path)

    has_enu = any(name in table for name in ENU_COLUMNS)
    has_geodetic = any(name in table for name in GEODETIC_COLUMNS)
    if has_enu and has_geodetic:
        raise table.error(
            "both ENU (x_m,y_m,z_m) and geodetic (lat_deg,lon_deg,alt_m) position columns are present; give one"
        )
    if not has_enu and not has_geodetic:
        raise table.error("no position columns: need x_m,y_m,z_m (ENU) or lat_deg,lon_deg,alt_m (geodetic)")
    position_columns = GEODETIC_COLUMNS if has_geodetic else ENU_COLUMNS
    table.require(("time_s", "uav", *position_columns, *VELOCITY_COLUMNS, "doppler_hz"))
    if not len(table) and not table.has_more_rows:
        raise InputError("no data rows after the header", path=table.path)

    time_s = table.float_column("time_s")
    uav = table.text_column("uav")
    if has_geodetic:
        latitude = table.float_column(
            "lat_deg", valid=lambda v: (v >= -90.0) & (v <= 90.0), valid_text="a latitude in [-90, 90] degrees"
        )
        longitude = table.float_column(
            "lon_deg", valid=lambda v: (v >= -180.0) & (v < 360.0), valid_text="a longitude in [-180, 360) degrees"
        )
        altitude = table.float_column("alt_m")
    else:
        position_m = np.column_stack([table.float_column(name) for name in ENU_COLUMNS])
    velocity_mps = np.column_stack([table.float_column(name) for name in VELOCITY_COLUMNS])
    doppler_hz = table.float_column("doppler_hz")
    power_dbm = table.float_column("power_dbm", required=False)
    doppler_sigma_hz = table.float_column("doppler_sigma_hz", required=False)
    _check_time_order(table, time_s, uav)
    table.errors.raise_if_any()

    log_origin = None
    if has_geodetic:
        log_origin = explicit_origin or (float(latitude[0]), float(longitude[0]), float(altitude[0]))
        position_m = enu_from_geodetic(latitude, longitude, altitude, log_origin)
    measurements = MeasurementSet(
        time_s=time_s,
        uav=uav,
        position_m=position_m.reshape(-1, 3),
        velocity_mps=velocity_mps.reshape(-1, 3),
        doppler_hz=doppler_hz,
        power_dbm=power_dbm,
        doppler_sigma_hz=doppler_sigma_hz,
    )
    return MeasurementLog(measurements=measurements, origin=log_origin, path=table.path)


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
    Floats are written at full precision; NaN power / DFS sigma are written as empty fields.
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
        _check_written_values(name, values, allow_nan=False)
    _check_written_values("doppler_hz", doppler_hz, allow_nan=False)
    _check_written_values("power_dbm", power_dbm, allow_nan=True)
    _check_written_values("doppler_sigma_hz", doppler_sigma_hz, allow_nan=True)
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
    ]
    write_csv_file(path, header, columns)


# --------------------------------------------------------------------------------------------
# Truth files
# --------------------------------------------------------------------------------------------


def write_truth(
    path: str | os.PathLike[str],
    time_s: ArrayLike,
    position_m: ArrayLike,
    velocity_mps: ArrayLike,
    origin: Sequence[float] | None = None,
) -> None:
    """Write the true emitter trajectory as CSV, atomically.

    Columns ``time_s,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps`` (ENU), followed by
    ``lat_deg,lon_deg,alt_m`` (WGS84 of the ENU position about ``origin``) when ``origin`` is given.

    Parameters
    ----------
    path : str or path-like
        Destination file.
    time_s : array_like (K,)
        Times [s].
    position_m, velocity_mps : array_like (K, 3)
        ENU position [m] and velocity [m/s].
    origin : sequence of 3 floats, optional
        ENU origin: lat [deg], lon [deg], alt [m].

    Raises
    ------
    ValueError
        If the shapes disagree or a value is not finite.
    """
    time_s = np.asarray(time_s, float).ravel()
    k = len(time_s)
    position_m, velocity_mps = np.asarray(position_m, float), np.asarray(velocity_mps, float)
    for name, values in (("position_m", position_m), ("velocity_mps", velocity_mps)):
        if values.shape != (k, 3):
            raise ValueError(f"{name} must have shape ({k}, 3) to match time_s, got {values.shape}")
        _check_written_values(name, values, allow_nan=False)
    _check_written_values("time_s", time_s, allow_nan=False)
    header = list(TRUTH_COLUMNS)
    columns = [format_floats(time_s)]
    columns += [format_floats(position_m[:, i]) for i in range(3)]
    columns += [format_floats(velocity_mps[:, i]) for i in range(3)]
    if origin is not None:
        header += GEODETIC_COLUMNS
        columns += [format_floats(v) for v in geodetic_from_enu(position_m, origin)]
    write_csv_file(path, header, columns)


def read_truth(path: str | os.PathLike[str]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Read a truth CSV written by :func:`write_truth` (geodetic columns, if any, are ignored).

    Parameters
    ----------
    path : str or path-like
        The CSV file.

    Returns
    -------
    time_s : ndarray (K,)
        Times [s].
    position_m, velocity_mps : ndarray (K, 3)
        ENU position [m] and velocity [m/s].

    Raises
    ------
    InputError
        For a missing column, a value that is not a finite number or a malformed row.
    """
    table = read_csv_table(path)
    table.require(TRUTH_COLUMNS)
    time_s = table.float_column("time_s")
    position_m = np.column_stack([table.float_column(name) for name in ENU_COLUMNS]).reshape(-1, 3)
    velocity_mps = np.column_stack([table.float_column(name) for name in VELOCITY_COLUMNS]).reshape(-1, 3)
    table.errors.raise_if_any()
    return time_s, position_m, velocity_mps
