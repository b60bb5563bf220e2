"""Errors raised for bad input files."""

from __future__ import annotations

import os


class InputError(Exception):
    """A problem with an input file, located as precisely as known.

    Parameters
    ----------
    message : str
        What is wrong, e.g. ``"expected a finite number, got 'abc'"``.
    path : str or path-like, optional
        The file, as the caller named it.
    line : int, optional
        Physical line number in the file (1-based, comment lines counted).
    column : str, optional
        Column name from the header.

    Attributes
    ----------
    path : str or None
    line : int or None
    column : str or None
    message : str

    Examples
    --------
    >>> str(InputError("expected a finite number, got 'abc'", path="log.csv", line=7, column="doppler_hz"))
    "log.csv, line 7, column doppler_hz: expected a finite number, got 'abc'"
    """

    def __init__(
        self,
        message: str,
        path: str | os.PathLike[str] | None = None,
        line: int | None = None,
        column: str | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.path = None if path is None else os.fspath(path)
        self.line = line
        self.column = column

    def __str__(self) -> str:
        location = [part for part in (self.path,) if part]
        if self.line is not None:
            location.append(f"line {self.line}")
        if self.column is not None:
            location.append(f"column {self.column}")
        return f"{', '.join(location)}: {self.message}" if location else self.message

    def __reduce__(self):
        # Keep path/line/column when pickled (e.g. sent back from a worker process).
        return (type(self), (self.message, self.path, self.line, self.column))
