"""CSV machinery shared by the log, truth and estimate files: split with line numbers, parse, write.

Lines whose first non-blank character is ``#`` are comments and blank lines are skipped; line
numbers in error messages are physical line numbers of the file (comments and blank lines
counted). A quoted field may not span lines. The first problem found in a file is kept by
:class:`FirstError`, so a file with several problems reports the one on the earliest line.
"""

from __future__ import annotations

import csv
import itertools
import os
import re
from array import array
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from itertools import repeat
from typing import TextIO

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sdftrack.io.atomic import atomic_open
from sdftrack.io.errors import InputError


class FirstError:
    """Keeps the input problem that comes first in the file (by row, then by column position)."""

    def __init__(self) -> None:
        self._key: tuple[int, int] | None = None
        self.error: InputError | None = None

    def offer(self, row_index: int, column_position: int, error: InputError) -> None:
        key = (row_index, column_position)
        if self._key is None or key < self._key:
            self._key, self.error = key, error

    def merge(self, other: FirstError, row_offset: int) -> None:
        """Offer ``other``'s problem, its row index shifted by ``row_offset`` (a slice of a file)."""
        if other._key is not None and other.error is not None:
            self.offer(other._key[0] + row_offset, other._key[1], other.error)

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
    line_numbers : list of int (or an int array)
        Physical line number of each kept data row.
    errors : FirstError
        The earliest problem found so far.
    has_more_rows : bool
        True when rows were cut at a malformed row.
    row_offset : int
        File-wide index of the first row (a slice of a file read by :class:`CsvChunks`; else 0).
    """

    path: str
    header: list[str]
    header_line: int
    columns: list[list[str]]
    line_numbers: list[int]
    errors: FirstError = field(default_factory=FirstError)
    has_more_rows: bool = False
    row_offset: int = 0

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
    chunks = CsvChunks(path, chunk_bytes=None)
    tables = list(chunks)
    if tables:
        return tables[0]
    return CsvTable(chunks.path, chunks.header, chunks.header_line, [[] for _ in chunks.header], [])


class CsvChunks:
    """A CSV file split a slice of rows at a time, for files too large to hold as text fields.

    Iterating yields one :class:`CsvTable` per slice of about ``chunk_bytes`` bytes (whole
    lines), each with its own fields, physical line numbers and ``errors`` (row indices
    local to the slice; ``row_offset`` is the file-wide index of its first row). Slices stop
    after the one with a malformed row, as :func:`read_csv_table` stops there. After the
    iteration, :meth:`table` is the whole file without its fields: the header, every kept
    row's line number, and the earliest problem the slices' parsers recorded (file-wide row
    indices), so checks across rows (time order) can offer their own problems to it.

    The whole file is checked to be UTF-8 on opening, and the header found, so a bad byte
    anywhere or a bad header is reported before any row is parsed, as by
    :func:`read_csv_table`.

    Parameters
    ----------
    path : str or path-like
        The file.
    chunk_bytes : int or None
        Approximate size of one slice [bytes]; None reads the file as one slice.

    Raises
    ------
    InputError
        If the file cannot be read, is not UTF-8 text, has no header row or repeats a column.
    """

    def __init__(self, path: str | os.PathLike[str], chunk_bytes: int | None = 1 << 22) -> None:
        self.path = os.fspath(path)
        self._file_path = path
        self._chunk_bytes = chunk_bytes
        line = 1
        for start, piece in self._byte_ranges():  # a slice at a time: never the whole file as text
            try:
                # utf-8-sig: tolerate the byte-order mark spreadsheet programs write.
                piece.decode("utf-8-sig" if start == 0 else "utf-8")
            except UnicodeDecodeError as exc:
                line += piece.count(b"\n", 0, exc.start)
                raise InputError(
                    f"not UTF-8 text (byte {piece[exc.start]:#04x}: {exc.reason})", self.path, line
                ) from exc
            line += piece.count(b"\n")
        self._slices = self._line_slices()
        self.errors = FirstError()
        self.line_numbers = array("q")  # 8 bytes a row, not a Python int each
        self.has_more_rows = False
        self.header: list[str] = []
        self.header_line = 0
        self._header_text = ""
        self._waiting: tuple[list[str], list[int]] | None = None  # first slice's data lines, read with the header
        for lines, numbers in self._slices:
            if lines:
                self._header_text, self.header_line = lines[0], numbers[0]
                self._waiting = (lines[1:], numbers[1:])
                break
        else:
            raise InputError("empty file: no header row", path=self.path)
        header, _, _, _ = _split_lines(self.path, [self._header_text], [self.header_line])
        self.header = [name.strip() for name in header]
        seen: set[str] = set()
        for name in self.header:
            if name and name in seen:
                raise InputError(
                    "column appears more than once in the header", path=self.path, line=self.header_line, column=name
                )
            seen.add(name)

    def _byte_ranges(self) -> Iterator[tuple[int, bytes]]:
        """Offset and bytes of each slice of the file: whole lines of about ``chunk_bytes`` bytes."""
        try:
            with open(self._file_path, "rb") as stream:
                start = 0
                while True:
                    piece = stream.read() if self._chunk_bytes is None else stream.read(self._chunk_bytes)
                    if not piece:
                        return
                    if not piece.endswith(b"\n"):
                        piece += stream.readline()  # to the end of the line: a slice ends after a line feed
                    yield start, piece
                    start += len(piece)
        except OSError as exc:
            raise InputError(f"cannot read the file: {exc.strerror or exc}", path=self.path) from exc

    def _line_slices(self) -> Iterator[tuple[list[str], list[int]]]:
        """Kept (data or header) lines of each slice of the file, with their physical line numbers."""
        line_base = 0
        for start, piece in self._byte_ranges():
            text = piece.decode("utf-8-sig" if start == 0 else "utf-8")
            last = not text.endswith("\n")
            # LF, CRLF and CR-only (old Mac spreadsheet exports) all end a line.
            lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
            if not last:
                lines.pop()  # the empty piece after the slice's last line feed: the next slice's first line
            # Most lines are data: test the first character and only look closer when it is a space.
            kept_index = [
                index
                for index, line in enumerate(lines)
                if line and line[0] != "#" and (not line[0].isspace() or _is_data_line(line))
            ]
            yield [lines[index] for index in kept_index], [line_base + index + 1 for index in kept_index]
            line_base += len(lines)

    def __iter__(self) -> Iterator[CsvTable]:
        pending = [self._waiting] if self._waiting is not None else []
        self._waiting = None
        slices = itertools.chain(pending, self._slices)
        for lines, numbers in slices:
            if not lines:
                continue
            _, columns, cut_at, cut_message = _split_lines(
                self.path, [self._header_text, *lines], [self.header_line, *numbers]
            )
            n_rows = len(lines) if cut_at is None else cut_at
            table = CsvTable(
                path=self.path,
                header=self.header,
                header_line=self.header_line,
                columns=columns,
                line_numbers=numbers[:n_rows],
                row_offset=len(self.line_numbers),
            )
            if cut_at is not None:
                table.errors.offer(cut_at, -1, InputError(cut_message, path=self.path, line=numbers[cut_at]))
                table.has_more_rows = True
            yield table
            self.errors.merge(table.errors, table.row_offset)
            self.line_numbers.extend(table.line_numbers)
            if table.has_more_rows:
                self.has_more_rows = True
                return

    def table(self) -> CsvTable:
        """The whole file read so far, without its fields (``columns`` empty): header, line numbers, errors."""
        return CsvTable(
            path=self.path,
            header=self.header,
            header_line=self.header_line,
            columns=[],
            line_numbers=self.line_numbers,
            errors=self.errors,
            has_more_rows=self.has_more_rows,
        )


def _split_lines(
    path: str, lines: list[str], line_numbers: list[int]
) -> tuple[list[str], list[list[str]], int | None, str]:
    """Split kept lines (header first) into header and columns; see :func:`_split_plain`."""
    if any('"' in line for line in lines):
        return _split_quoted(path, lines, line_numbers)
    return _split_plain(lines)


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
    # An empty line after the last: a quote still open at the end runs into it and is reported
    # (the lines may be one slice of a file, whose next line is not here).
    reader = csv.reader([*lines, ""])
    rows: list[list[str]] = []
    cut_at, message = None, ""
    try:
        for row in reader:
            if reader.line_num > len(lines) and reader.line_num == len(rows) + 1:
                break  # the empty line alone: every line was one record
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


def check_written_values(name: str, values: NDArray, allow_nan: bool) -> None:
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
