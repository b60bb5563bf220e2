"""The progress bar of ``sdftrack track``: rows fed, epochs done and their rate, on stderr."""

from __future__ import annotations

import sys


class TrackProgress:
    """Rows fed, epochs done and their rate on a rich bar (on stderr), shown once tracking has taken ``delay_s``.

    Nothing is drawn with ``quiet`` or when stderr is not a terminal.
    """

    def __init__(self, quiet: bool, total_rows: int, delay_s: float = 1.0) -> None:
        self._bar = None
        self._timer = None
        if quiet or not sys.stderr.isatty():
            return
        import threading
        import time

        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self._clock = time.monotonic
        self._start_s = self._clock()
        self._bar = Progress(
            "track", BarColumn(), MofNCompleteColumn(), "rows", TextColumn("{task.fields[epochs]}"),
            "elapsed", TimeElapsedColumn(), console=Console(stderr=True), transient=True,
        )  # fmt: skip
        self._task = self._bar.add_task("track", total=total_rows, epochs="")
        self._timer = threading.Timer(delay_s, self._bar.start)
        self._timer.daemon = True

    def __enter__(self) -> TrackProgress:
        if self._timer:
            self._timer.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._timer:
            self._timer.cancel()
        if self._bar:
            self._bar.stop()

    def update(self, rows: int, epochs: int) -> None:
        """``rows`` measurement rows fed so far, ``epochs`` epochs estimated."""
        if self._bar is None:
            return
        elapsed_s = max(self._clock() - self._start_s, 1e-9)
        text = f"{epochs} epochs ({epochs / elapsed_s:.0f}/s)"
        self._bar.update(self._task, completed=rows, epochs=text)
