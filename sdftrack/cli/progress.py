"""Progress bars of the commands, on stderr: runs of ``evaluate``/``sweep``, rows and epochs of ``track``."""

from __future__ import annotations

import sys
import threading
import time

import typer


class _DelayedBar:
    """A rich bar on stderr, started once the work has taken ``delay_s``; nothing with ``quiet`` or no terminal.

    ``columns()`` gives the bar's columns: rich is imported only when a bar is drawn.
    """

    def __init__(self, quiet: bool, delay_s: float, columns) -> None:
        self._bar = None
        self._timer = None
        if quiet or not sys.stderr.isatty():
            return
        from rich.console import Console
        from rich.progress import Progress

        self._bar = Progress(*columns(), console=Console(stderr=True), transient=True)
        self._timer = threading.Timer(delay_s, self._bar.start)
        self._timer.daemon = True

    def __enter__(self):
        if self._timer:
            self._timer.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._timer:
            self._timer.cancel()
        if self._bar:
            self._bar.stop()


class RunProgress(_DelayedBar):
    """Runs done and time left, shown once the work has taken ``delay_s``.

    Nothing is drawn with ``quiet`` or when stderr is not a terminal; notices (retried
    runs) are printed either way.
    """

    def __init__(self, quiet: bool, label: str = "runs", delay_s: float = 2.0) -> None:
        def columns():
            from rich.progress import BarColumn, MofNCompleteColumn, TimeElapsedColumn, TimeRemainingColumn

            return (
                label, BarColumn(), MofNCompleteColumn(), "elapsed", TimeElapsedColumn(), "left", TimeRemainingColumn()
            )  # fmt: skip

        super().__init__(quiet, delay_s, columns)
        self._first = True
        self._task = None if self._bar is None else self._bar.add_task(label, total=None)

    def update(self, done: int, total: int) -> None:
        """Progress callback: ``done`` of ``total`` runs finished (the first call may count stored runs)."""
        if self._bar is None:
            return
        if self._first:
            # Runs taken from the store are not speed: start the time estimate from here.
            self._bar.reset(self._task, total=total, completed=done)
            self._first = False
        else:
            self._bar.update(self._task, completed=done, total=total)

    def notice(self, message: str) -> None:
        """A warning line, above the bar when it is shown."""
        if self._bar is not None and self._bar.live.is_started:
            self._bar.console.print(f"sdftrack: warning: {message}", markup=False, highlight=False)
        else:
            typer.echo(f"sdftrack: warning: {message}", err=True)

    def retried(self, notice) -> None:
        """``on_retry`` callback: report runs executed again after their worker died."""
        runs = ", ".join(f"{name} run {run}" for name, run in notice.runs)
        self.notice(f"{notice.reason}; running again (attempt {notice.attempt}): {runs}")


class TrackProgress(_DelayedBar):
    """Rows fed, epochs done and their rate, shown once tracking has taken ``delay_s``.

    Nothing is drawn with ``quiet`` or when stderr is not a terminal.
    """

    def __init__(self, quiet: bool, total_rows: int, delay_s: float = 1.0) -> None:
        def columns():
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

            return (
                "track", BarColumn(), MofNCompleteColumn(), "rows", TextColumn("{task.fields[epochs]}"),
                "elapsed", TimeElapsedColumn(),
            )  # fmt: skip

        super().__init__(quiet, delay_s, columns)
        self._clock = time.monotonic
        self._start_s = self._clock()
        self._task = None if self._bar is None else self._bar.add_task("track", total=total_rows, epochs="")

    def update(self, rows: int, epochs: int) -> None:
        """``rows`` measurement rows fed so far, ``epochs`` epochs estimated."""
        if self._bar is None:
            return
        elapsed_s = max(self._clock() - self._start_s, 1e-9)
        text = f"{epochs} epochs ({epochs / elapsed_s:.0f}/s)"
        self._bar.update(self._task, completed=rows, epochs=text)
