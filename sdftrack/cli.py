"""The ``sdftrack`` command: parse, call one library function, print or save its result.

Bad input (a scenario field, a log line, an option) is reported as one message
naming the file and the field or line, with exit status 2 and no traceback.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from sdftrack.methods import METHODS, methods_help

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Locate and track a moving radio emitter from the Doppler shifts measured by cooperating UAVs.",
)

EXIT_BAD_INPUT = 2


class OptionError(ValueError):
    """A command-line option with a value the command cannot use."""


def _fail(message: str) -> None:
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
            _fail(str(error))

    return wrapper


def _check_option(option: str, model, field: str, value):
    """An option's value checked against the schema field it sets (same limits as in a scenario file)."""
    from sdftrack.scenario.load import check_field_value

    try:
        return check_field_value(model, field, value)
    except ValueError as error:
        raise OptionError(f"{option}: {error}") from None


def _check_runs(runs: int | None) -> None:
    from sdftrack.scenario.schema import Scenario

    if runs is not None:
        _check_option("--runs", Scenario, "runs", runs)


def _parse_origin(text: str | None) -> tuple[float, float, float] | None:
    if text is None:
        return None
    from sdftrack.io.geodetic import parse_origin

    try:
        return parse_origin(text)
    except ValueError as error:
        raise OptionError(f"--origin: {error}") from None


class _RunProgress:
    """Runs done and time left on a rich bar (on stderr), shown once the work has taken ``delay_s``.

    Nothing is drawn with ``quiet`` or when stderr is not a terminal; notices (retried
    runs) are printed either way.
    """

    def __init__(self, quiet: bool, label: str = "runs", delay_s: float = 2.0) -> None:
        self._bar = None
        self._task = None
        self._timer = None
        self._first = True
        if quiet or not sys.stderr.isatty():
            return
        import threading

        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn, TimeRemainingColumn

        self._bar = Progress(
            label, BarColumn(), MofNCompleteColumn(), "elapsed", TimeElapsedColumn(), "left", TimeRemainingColumn(),
            console=Console(stderr=True), transient=True,
        )  # fmt: skip
        self._task = self._bar.add_task(label, total=None)
        self._timer = threading.Timer(delay_s, self._bar.start)
        self._timer.daemon = True

    def __enter__(self) -> _RunProgress:
        if self._timer:
            self._timer.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._timer:
            self._timer.cancel()
        if self._bar:
            self._bar.stop()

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


def _run_executor(workers: int | None, scheduler: str | None, retries: int):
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


def _report_no_estimate(command: str, reasons: dict[str, str]) -> None:
    """Name on stderr every track without a single estimate, with the reason (never silent)."""
    for name, reason in reasons.items():
        typer.echo(f"sdftrack {command}: {name}: no estimate: {reason}", err=True)


def _check_store_options(resume: bool, fresh: bool) -> None:
    if resume and fresh:
        raise OptionError("--resume and --fresh exclude each other: continue from the kept runs, or discard them")


def _run_guarded(compute, store, keys: list[str], command: str):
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


@app.command()
@reports_bad_input
def evaluate(
    scenario_path: Annotated[
        Path, typer.Argument(metavar="SCENARIO.yaml", help="Scenario file, or a suite folder (docs/suite.md).")
    ],
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Folder for metrics, CSVs, figures.")] = None,
    runs: Annotated[int | None, typer.Option("--runs", help="Monte Carlo runs (default: the scenario's).")] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Seed (default: the scenario's).")] = None,
    methods: Annotated[str, typer.Option("--methods", help=METHODS_LIST_HELP)] = "all",
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    resume: ResumeOption = False,
    fresh: FreshOption = False,
    retries: RetriesOption = 2,
    figures: Annotated[bool, typer.Option("--figures/--no-figures", help="Draw the PNG figures.")] = True,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar.")] = False,
    split: Annotated[
        str | None, typer.Option("--split", help="Suite folder only: run the tune or the check half.")
    ] = None,
) -> None:
    """Simulate a scenario, run every estimator, print the error table and write the results.

    The runs execute in parallel (a local process pool, or a Dask cluster with
    --scheduler); each finished run is kept in OUTPUT/run-store at once, so an
    interrupted evaluation continues with --resume (--fresh discards the kept
    runs; with neither, kept runs stop the command). Results do not depend on
    --workers.
    """
    from rich.console import Console

    from sdftrack.evaluate.runner import evaluate as run_evaluation
    from sdftrack.evaluate.runner import results_key
    from sdftrack.evaluate.store import RunStore
    from sdftrack.io.paths import check_output_folder, safe_name
    from sdftrack.methods import validate_methods
    from sdftrack.report.files import write_evaluation
    from sdftrack.report.table import error_table
    from sdftrack.scenario.load import load_scenario

    _check_runs(runs)
    if seed is not None and seed < 0:
        raise OptionError(f"--seed: must be >= 0, got {seed}")
    _check_store_options(resume, fresh)
    if scenario_path.is_dir():
        options = dict(runs=runs, seed=seed, methods=methods, resume=resume, fresh=fresh, figures=figures, quiet=quiet)
        return _evaluate_suite(scenario_path, output, split, _run_executor(workers, scheduler, retries), **options)
    if split is not None:
        raise OptionError("--split: only for a suite folder")
    executor = _run_executor(workers, scheduler, retries)
    scenario = load_scenario(scenario_path)
    if seed is not None:
        scenario = scenario.model_copy(update={"seed": seed})
    requested = [m.strip() for m in methods.split(",") if m.strip()]
    if not requested:
        raise OptionError("--methods: no method given (all, or names separated by commas)")
    method_list = validate_methods(requested)
    folder = check_output_folder(output or Path("results") / safe_name(scenario.name))
    store = RunStore.in_output(folder)
    with _RunProgress(quiet) as bar:
        result = _run_guarded(
            lambda: run_evaluation(
                scenario, method_list, runs=runs, progress=bar.update, executor=executor, store=store,
                resume=resume, fresh=fresh, on_retry=bar.retried,
            ),
            store, [results_key(scenario, method_list)], "evaluate",
        )  # fmt: skip
    summary = result.summary()
    Console().print(error_table(summary))
    _report_no_estimate("evaluate", result.no_estimate)
    if result.resumed_runs:
        typer.echo(f"resumed: {result.resumed_runs} run(s) taken from {store.folder}", err=True)
    if result.retried_runs:
        typer.echo(f"retried after a worker died: run(s) {', '.join(map(str, result.retried_runs))}", err=True)
    written = write_evaluation(result, folder, figures=figures)
    typer.echo(f"wrote {len(written)} files to {folder}")


def _evaluate_suite(
    folder: Path, output, split, executor, *, runs, seed, methods, resume, fresh, figures, quiet
) -> None:
    """``evaluate`` of a suite folder: every scenario file (or one half), one row each, suite.json."""
    from rich.console import Console

    from sdftrack.estimate.pipeline import validate_methods
    from sdftrack.evaluate.runner import results_key
    from sdftrack.evaluate.store import RunStore
    from sdftrack.evaluate.suite import SPLITS, evaluate_suite, load_suite
    from sdftrack.report.suite import suite_table, write_suite

    if split is not None and split not in SPLITS:
        raise OptionError(f"--split: must be tune or check, got {split!r}")
    entries = load_suite(folder, split, seed)
    method_list = validate_methods([m.strip() for m in methods.split(",") if m.strip()] or [""])
    target = output or Path("results") / folder.resolve().name
    store = RunStore.in_output(target)
    keys = [results_key(entry.scenario, method_list) for entry in entries]
    with _RunProgress(quiet) as bar:
        result = _run_guarded(
            lambda: evaluate_suite(
                entries, method_list, runs, executor=executor, store=store, resume=resume, fresh=fresh,
                progress=bar.update, on_retry=bar.retried,
            ),
            store, keys, "evaluate",
        )  # fmt: skip
    # One row per scenario stays one line in a log too (rich wraps at 80 columns without a terminal).
    console = Console() if sys.stdout.isatty() else Console(width=200)
    console.print(suite_table(result.summary()))
    for entry, scenario_result in zip(result.entries, result.results, strict=True):
        if scenario_result is not None:
            _report_no_estimate(f"evaluate {entry.name}", scenario_result.no_estimate)
    if result.resumed_runs:
        typer.echo(f"resumed: {result.resumed_runs} run(s) taken from {store.folder}", err=True)
    if result.retried_runs:
        retried = ", ".join(f"{name} run {run}" for name, run in result.retried_runs)
        typer.echo(f"retried after a worker died: {retried}", err=True)
    written = write_suite(result, target, figure=figures)
    typer.echo(f"wrote {len(written)} files to {target}")
    for name, reason in result.failures.items():
        typer.echo(f"sdftrack evaluate: error: scenario {name} failed: {reason}", err=True)
    if result.failures:
        raise typer.Exit(1)


@app.command()
@reports_bad_input
def sweep(
    sweep_path: Annotated[Path, typer.Argument(metavar="SWEEP.yaml", help="Sweep file.")],
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Folder for sweep.csv, sweep.png.")] = None,
    runs: Annotated[int | None, typer.Option("--runs", help="Runs per point (default: the sweep's).")] = None,
    methods: Annotated[str | None, typer.Option("--methods", help=f"{METHODS_LIST_HELP} Default: the sweep's.")] = None,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None,
    resume: ResumeOption = False,
    fresh: FreshOption = False,
    retries: RetriesOption = 2,
    figure: Annotated[bool, typer.Option("--figure/--no-figure", help="Draw sweep.png.")] = True,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar.")] = False,
) -> None:
    """Evaluate a base scenario over one or two parameters; write the error table, sweep.csv and sweep.png.

    Every run of every point is kept in OUTPUT/run-store as it finishes; an
    interrupted sweep continues with --resume (--fresh discards the kept runs).
    """
    from rich.console import Console

    from sdftrack.evaluate.runner import results_key
    from sdftrack.evaluate.store import RunStore
    from sdftrack.evaluate.sweep import load_sweep, run_sweep
    from sdftrack.io.paths import check_output_folder, safe_name
    from sdftrack.methods import validate_methods
    from sdftrack.report.sweep import sweep_table, write_sweep

    _check_runs(runs)
    _check_store_options(resume, fresh)
    executor = _run_executor(workers, scheduler, retries)
    definition = load_sweep(sweep_path)
    names = definition.spec.methods if methods is None else [m.strip() for m in methods.split(",") if m.strip()]
    method_list = validate_methods(names)
    folder = check_output_folder(output or Path("results") / safe_name(definition.spec.name, fallback="sweep"))
    store = RunStore.in_output(folder)
    keys = [results_key(point.scenario, method_list) for point in definition.points]
    with _RunProgress(quiet) as bar:
        result = _run_guarded(
            lambda: run_sweep(
                definition, runs, method_list, executor=executor, store=store, resume=resume, fresh=fresh,
                progress=bar.update, on_retry=bar.retried,
            ),
            store, keys, "sweep",
        )  # fmt: skip
    Console().print(sweep_table(result))
    resumed = sum(r.resumed_runs for r in result.results)
    if resumed:
        typer.echo(f"resumed: {resumed} run(s) taken from {store.folder}", err=True)
    if result.retried_runs:
        retried = ", ".join(f"{label} run {run}" for label, run in result.retried_runs)
        typer.echo(f"retried after a worker died: {retried}", err=True)
    written = write_sweep(result, folder, figure=figure)
    typer.echo(f"wrote {len(written)} files to {folder}")


@app.command()
@reports_bad_input
def simulate(
    scenario_path: Annotated[Path, typer.Argument(metavar="SCENARIO.yaml", help="Scenario file.")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Measurement log to write (CSV).")],
    truth: Annotated[Path | None, typer.Option("--truth", help="Also write the emitter's true trajectory.")] = None,
    geodetic: Annotated[bool, typer.Option("--geodetic", help="Write WGS84 lat/lon/alt instead of ENU.")] = False,
    origin: Annotated[str | None, typer.Option("--origin", help="LAT,LON,ALT of the ENU origin.")] = None,
    run: Annotated[int, typer.Option("--run", help="Monte Carlo run index to simulate.")] = 0,
) -> None:
    """Simulate a scenario and write its measurements in the log format `track` reads."""
    from sdftrack.io.log import write_measurements, write_truth
    from sdftrack.io.paths import check_distinct, check_output_file
    from sdftrack.scenario.load import load_scenario
    from sdftrack.simulate.run import simulate as run_simulation

    geo_origin = _parse_origin(origin)
    if geodetic and geo_origin is None:
        raise OptionError("--geodetic needs --origin LAT,LON,ALT")
    if geo_origin is not None and not geodetic:
        raise OptionError("--origin is only used with --geodetic")
    if run < 0:
        raise OptionError(f"--run: must be >= 0, got {run}")
    scenario = load_scenario(scenario_path)
    check_distinct({"--output": output, "--truth": truth})
    for path in (output, truth):
        if path is not None:
            check_output_file(path, inputs=[scenario_path])
    simulation = run_simulation(scenario, run)
    write_measurements(output, simulation.measurements, origin=geo_origin)
    if truth is not None:
        t = simulation.truth
        write_truth(truth, t.time_s, t.emitter_position_m, t.emitter_velocity_mps, origin=geo_origin)
    typer.echo(f"wrote {len(simulation.measurements)} measurements to {output}", err=True)


@app.command()
@reports_bad_input
def track(
    log_path: Annotated[Path, typer.Argument(metavar="LOG.csv", help="DFS measurement log.")],
    carrier_hz: Annotated[float, typer.Option("--carrier-hz", help=escape("Nominal carrier f0 [Hz]."))],
    method: Annotated[str, typer.Option("--method", help=methods_help() + ".")] = "all",
    emitter_altitude_m: Annotated[
        float, typer.Option("--emitter-altitude-m", help=escape("Emitter plane height [m]."))
    ] = 0.0,
    carrier_offset_sigma_hz: Annotated[
        float, typer.Option("--carrier-offset-sigma-hz", help=escape("Prior std of an unknown carrier offset [Hz]."))
    ] = 0.0,
    motion: Annotated[str, typer.Option("--motion", help="cv (nearly constant velocity) or stationary.")] = "cv",
    accel_sigma: Annotated[
        float | None, typer.Option("--accel-sigma", help=escape("sqrt of the cv white-acceleration density [m/s^1.5]."))
    ] = None,
    origin: Annotated[
        str | None, typer.Option("--origin", help="LAT,LON,ALT of the ENU origin (geodetic logs).")
    ] = None,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Estimates CSV (default: stdout).")] = None,
) -> None:
    """Run the trackers on a measurement log and write their estimates."""
    from sdftrack.estimate.tracker import Tracker
    from sdftrack.io.estimates import write_estimates
    from sdftrack.io.log import read_measurements
    from sdftrack.io.paths import check_output_file
    from sdftrack.methods import validate_methods
    from sdftrack.scenario.schema import EstimationSpec, Scenario

    _check_option("--carrier-hz", Scenario, "carrier_hz", carrier_hz)
    _check_option("--emitter-altitude-m", EstimationSpec, "emitter_altitude_m", emitter_altitude_m)
    _check_option("--carrier-offset-sigma-hz", EstimationSpec, "carrier_offset_sigma_hz", carrier_offset_sigma_hz)
    _check_option("--motion", EstimationSpec, "motion", motion)
    if accel_sigma is not None:
        _check_option("--accel-sigma", EstimationSpec, "accel_sigma", accel_sigma)
    methods = validate_methods(method)
    geo_origin = _parse_origin(origin)
    if output is not None:
        check_output_file(output, inputs=[log_path])
    log = read_measurements(log_path, origin=geo_origin)
    for warning in log.warnings:
        typer.echo(f"sdftrack: warning: {warning}", err=True)
    settings = {"motion": motion, "carrier_offset_sigma_hz": carrier_offset_sigma_hz}
    if accel_sigma is not None:
        settings["accel_sigma"] = accel_sigma
    tracker = Tracker(
        carrier_hz, methods=methods, emitter_altitude_m=emitter_altitude_m, settings=EstimationSpec(**settings)
    )
    tracker.add(log.measurements)
    write_estimates(output, tracker.finish(), origin=log.origin)
    _report_no_estimate("track", tracker.no_estimate())


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
