"""Output paths: checked before any work is done, and safe folder names made from user text.

A run that can only fail at the end, when it writes, wastes the whole run: each command checks
its output paths first. Whether a folder takes new files is tried by creating (and removing) an
empty temporary file in it, since permission bits do not tell for root or for read-only mounts.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from collections.abc import Iterable
from pathlib import Path

from sdftrack.io.errors import InputError

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_name(text: str, fallback: str = "scenario") -> str:
    """A file name made from user text: letters, digits, ``.``, ``_``, ``-`` only, never ``..`` or hidden.

    >>> safe_name("../../etc"), safe_name("/tmp/x"), safe_name("paper 2 [v1]")
    ('etc', 'tmp-x', 'paper-2-v1')
    """
    name = _UNSAFE.sub("-", text).strip(".-")
    return name or fallback


def _probe_writable(folder: Path, shown: str) -> None:
    """Raise InputError unless a file can be created in the existing folder ``folder``."""
    try:
        descriptor, name = tempfile.mkstemp(prefix=".sdftrack-probe-", dir=folder)
    except OSError as error:
        raise InputError(f"cannot create files in {folder} ({error.strerror or error})", path=shown) from None
    os.close(descriptor)
    with contextlib.suppress(FileNotFoundError):
        os.unlink(name)


def _nearest_existing(path: Path) -> Path:
    """``path`` or its closest ancestor that exists."""
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path(".")


def check_output_file(path: str | os.PathLike[str], inputs: Iterable[str | os.PathLike[str]] = ()) -> Path:
    """Check that ``path`` can be written as a file and is none of ``inputs``.

    Parameters
    ----------
    path : str or path-like
        The output file; its folder must exist.
    inputs : iterable of str or path-like
        Files the command reads: writing over one of them is refused.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        Naming the output path and what is wrong with it.
    """
    target = Path(path)
    shown = os.fspath(path)
    if target.is_dir():
        raise InputError("is a folder; give a file name", path=shown)
    for source in inputs:
        if target.exists() and Path(source).exists() and os.path.samefile(target, source):
            raise InputError(f"is the input file {os.fspath(source)}; give another output file", path=shown)
    folder = target.parent
    if not folder.exists():
        raise InputError(f"the folder {folder} does not exist", path=shown)
    if not folder.is_dir():
        raise InputError(f"{folder} is a file, not a folder", path=shown)
    _probe_writable(folder, shown)
    return target


def check_output_folder(path: str | os.PathLike[str]) -> Path:
    """Check that ``path`` is, or can be made, a folder that takes new files (missing parents are made later).

    Raises
    ------
    InputError
        Naming the folder and what is wrong with it.
    """
    folder = Path(path)
    shown = os.fspath(path)
    existing = _nearest_existing(folder)
    if not existing.is_dir():
        what = "is a file" if existing == folder else f"is inside {existing}, which is a file"
        raise InputError(f"{what}, not a folder; give a folder for the outputs", path=shown)
    _probe_writable(existing, shown)
    return folder


def check_distinct(paths: dict[str, str | os.PathLike[str] | None]) -> None:
    """Refuse two outputs (option name -> path) that are the same file."""
    seen: dict[str, str] = {}
    for option, path in paths.items():
        if path is None:
            continue
        key = os.path.abspath(path)
        if key in seen:
            raise InputError(f"{option} and {seen[key]} name the same file", path=os.fspath(path))
        seen[key] = option
