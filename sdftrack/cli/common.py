"""What every ``sdftrack`` command shares: the bad-input guard, option checks, the run progress and executor."""

from __future__ import annotations

import functools
from typing import Annotated

import typer

from sdftrack.methods import METHODS

EXIT_BAD_INPUT = 2


class OptionError(ValueError):
    """A command-line option with a value the command cannot use."""


def fail(message: str) -> None:
    typer.echo(f"sdftrack: error: {message}", err=True)
    raise typer.Exit(EXIT_BAD_INPUT)


def reports_bad_input(command):
    """Turn the library's bad-input errors into one message and exit status 2."""

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        from sdftrack.io.errors import InputError
        from sdftrack.methods import UnknownMethodError
        from sdftrack.scenario.load import ScenarioError

        try:
            return command(*args, **kwargs)
        except (ScenarioError, InputError, UnknownMethodError, OptionError) as error:
            fail(str(error))

    return wrapper


def check_option(option: str, model, field: str, value):
    """An option's value checked against the schema field it sets (same limits as in a scenario file)."""
    from sdftrack.scenario.load import check_field_value

    try:
        return check_field_value(model, field, value)
    except ValueError as error:
        raise OptionError(f"{option}: {error}") from None


def check_runs(runs: int | None) -> None:
    from sdftrack.scenario.schema import Scenario

    if runs is not None:
        check_option("--runs", Scenario, "runs", runs)


def parse_origin(text: str | None) -> tuple[float, float, float] | None:
    if text is None:
        return None
    from sdftrack.io.geodetic import parse_origin

    try:
        return parse_origin(text)
    except ValueError as error:
        raise OptionError(f"--origin: {error}") from None


def run_executor(workers: int | None, scheduler: str | None, retries: int):
    """The executor of --workers/--scheduler/--retries (checked; OptionError if unusable)."""
    from sdftrack.evaluate.parallel import DaskUnavailableError, make_executor

    if workers is not None and workers < 1:
        raise OptionError(f"--workers: must be >= 1, got {workers}")
    if retries < 0:
        raise OptionError(f"--retries: must be >= 0, got {retries}")
    if scheduler is not None and workers is not None:
        raise OptionError("--workers is for the local process pool; with --scheduler the cluster's workers run")
    try:
        return make_executor(workers, scheduler, max_attempts=retries + 1)
    except DaskUnavailableError as error:
        raise OptionError(f"--scheduler: {error}") from None


def report_no_estimate(command: str, reasons: dict[str, str]) -> None:
    """Name on stderr every track without a single estimate, with the reason (never silent)."""
    for name, reason in reasons.items():
        typer.echo(f"sdftrack {command}: {name}: no estimate: {reason}", err=True)


def check_store_options(resume: bool, fresh: bool) -> None:
    if resume and fresh:
        raise OptionError("--resume and --fresh exclude each other: continue from the kept runs, or discard them")


def run_guarded(compute, store, keys: list[str], command: str):
    """Call ``compute()``; on Ctrl-C or a lost worker, say how many runs are stored and how to resume."""
    from sdftrack.evaluate.parallel import SchedulerConnectionError, WorkerLostError
    from sdftrack.evaluate.runner import StoredRunsError

    def stored() -> str:
        count = sum(store.count(key) for key in keys)
        return f"{count} finished run(s) are kept in {store.folder}; run the same command with --resume to continue"

    try:
        return compute()
    except SchedulerConnectionError as error:
        raise OptionError(f"--scheduler: {error}") from None
    except StoredRunsError as error:
        raise OptionError(
            f"{error.folder} holds {error.count} finished run(s) of this {command}: run the same command "
            "with --resume to continue from them, or with --fresh to discard them"
        ) from None
    except KeyboardInterrupt:
        typer.echo(f"sdftrack {command}: interrupted; {stored()}", err=True)
        raise typer.Exit(130) from None
    except WorkerLostError as error:
        typer.echo(f"sdftrack {command}: error: {error}; {stored()}", err=True)
        raise typer.Exit(1) from None


METHODS_LIST_HELP = f"Comma-separated method names, or all: {', '.join(METHODS)}."

WorkersOption = Annotated[
    int | None, typer.Option("--workers", help="Local worker processes (default: every available core).")
]
SchedulerOption = Annotated[
    str | None,
    typer.Option("--scheduler", metavar="ADDRESS", help="Run on this Dask cluster (needs sdftrack\\[dask])."),
]
ResumeOption = Annotated[
    bool, typer.Option("--resume", help="Continue an interrupted run: reuse the runs kept in OUTPUT/run-store.")
]
FreshOption = Annotated[
    bool, typer.Option("--fresh", help="Discard the runs kept in OUTPUT/run-store and compute them again.")
]
RetriesOption = Annotated[int, typer.Option("--retries", help="Times a run is restarted after its worker dies.")]
