"""Atomic file output: a file is either completely written or not touched.

Output goes to a temporary file in the destination folder (so the final rename stays on one
file system) and is moved over the destination with :func:`os.replace` only after it has been
completely written and flushed. On any exception the temporary file is deleted and the
destination is left as it was.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, TextIO


def _default_file_mode() -> int:
    """Permission bits a plain ``open(path, "w")`` would give a new file."""
    # os.umask can only be read by setting it; do it once, at import.
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


_NEW_FILE_MODE = _default_file_mode()


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike[str],
    mode: str = "w",
    encoding: str | None = "utf-8",
    newline: str | None = None,
) -> Iterator[IO]:
    """Open ``path`` for writing so that it only appears once fully written.

    Parameters
    ----------
    path : str or path-like
        Destination file. Its folder must exist.
    mode : {"w", "wb"}
        Text or binary output.
    encoding : str, optional
        Text encoding (ignored for ``"wb"``).
    newline : str, optional
        As for :func:`open`; pass ``""`` when writing with the :mod:`csv` module.

    Yields
    ------
    file object
        The open temporary file. When the ``with`` block ends normally it is flushed,
        synced and renamed to ``path``; when it raises, it is deleted and ``path`` is untouched.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open supports modes 'w' and 'wb', got {mode!r}")
    target = Path(path)
    descriptor, temp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        if mode == "wb":
            stream = os.fdopen(descriptor, "wb")
        else:
            stream = os.fdopen(descriptor, "w", encoding=encoding, newline=newline)
        with stream:
            yield stream
            stream.flush()
            os.fsync(stream.fileno())
        # mkstemp creates 0600; give the file the permissions an ordinary write would.
        permissions = target.stat().st_mode & 0o7777 if target.exists() else _NEW_FILE_MODE
        os.chmod(temp_name, permissions)
        os.replace(temp_name, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temp_name)
        raise


def atomic_write_text(
    path: str | os.PathLike[str],
    content: str | Callable[[TextIO], object],
    encoding: str = "utf-8",
    newline: str | None = None,
) -> None:
    """Write text to ``path`` atomically (see :func:`atomic_open`).

    Parameters
    ----------
    path : str or path-like
        Destination file.
    content : str or callable
        The text, or a function called with the open text stream that writes it.
        If the function raises, ``path`` is left untouched.
    encoding : str
        Text encoding.
    newline : str, optional
        As for :func:`open`; pass ``""`` when ``content`` writes with the :mod:`csv` module.
    """
    with atomic_open(path, "w", encoding=encoding, newline=newline) as stream:
        if isinstance(content, str):
            stream.write(content)
        else:
            content(stream)
