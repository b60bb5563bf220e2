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
        from sdftrack.estimate.pipeline import UnknownMethodError
        from sdftrack.io.errors import InputError
        from sdftrack.scenario.load import ScenarioError

        try:
            return command(*args, **kwargs)
        except (ScenarioError, InputError, UnknownMethodError, OptionError) as error:
            _fail(str(error))

    return wrapper


def _parse_origin(text: str | None) -> tuple[float, float, float] | None:
    if text is None:
        return None
    from sdftrack.io.geodetic import parse_origin

    try:
        return parse_origin(text)
    except ValueError as error:
        raise OptionError(f"--origin: {error}") from None


def _progress(quiet: bool):
    """A rich progress bar on a terminal, nothing otherwise."""
    if quiet or not sys.stderr.isatty():
        return None, None
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    bar = Progress("runs", BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), transient=True)
    task = bar.add_task("runs", total=None)
    return bar, lambda done, total: bar.update(task, completed=done, total=total)


@app.command()
@reports_bad_input
def evaluate(
    scenario_path: Annotated[Path, typer.Argument(metavar="SCENARIO.yaml", help="Scenario file.")],
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Folder for metrics, CSVs, figures.")] = None,
    runs: Annotated[int | None, typer.Option("--runs", help="Monte Carlo runs (default: the scenario's).")] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Seed (default: the scenario's).")] = None,
    methods: Annotated[str, typer.Option("--methods", help="Comma-separated method names, or all.")] = "all",
    workers: Annotated[int, typer.Option("--workers", help="Worker processes for the runs.")] = 1,
    figures: Annotated[bool, typer.Option("--figures/--no-figures", help="Draw the PNG figures.")] = True,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar.")] = False,
) -> None:
    """Simulate a scenario, run every estimator, print the error table and write the results."""
    from rich.console import Console

    from sdftrack.evaluate.runner import evaluate as run_evaluation
    from sdftrack.report.files import write_evaluation
    from sdftrack.report.table import error_table
    from sdftrack.scenario.load import load_scenario

    if runs is not None and runs < 1:
        raise OptionError(f"--runs: must be >= 1, got {runs}")
    if seed is not None and seed < 0:
        raise OptionError(f"--seed: must be >= 0, got {seed}")
    if workers < 1:
        raise OptionError(f"--workers: must be >= 1, got {workers}")
    scenario = load_scenario(scenario_path)
    if seed is not None:
        scenario = scenario.model_copy(update={"seed": seed})
    method_list = [m.strip() for m in methods.split(",") if m.strip()]
    folder = output or Path("results") / scenario.name
    bar, progress = _progress(quiet)
    if bar:
        bar.start()
    try:
        result = run_evaluation(scenario, method_list, runs=runs, workers=workers, progress=progress)
    finally:
        if bar:
            bar.stop()
    summary = result.summary()
    Console().print(error_table(summary))
    written = write_evaluation(result, folder, figures=figures)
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
    from sdftrack.scenario.load import load_scenario
    from sdftrack.simulate.run import simulate as run_simulation

    geo_origin = _parse_origin(origin)
    if geodetic and geo_origin is None:
        raise OptionError("--geodetic needs --origin LAT,LON,ALT")
    if geo_origin is not None and not geodetic:
        raise OptionError("--origin is only used with --geodetic")
    if run < 0:
        raise OptionError(f"--run: must be >= 0, got {run}")
    simulation = run_simulation(load_scenario(scenario_path), run)
    write_measurements(output, simulation.measurements, origin=geo_origin)
    if truth is not None:
        t = simulation.truth
        write_truth(truth, t.time_s, t.emitter_position_m, t.emitter_velocity_mps, origin=geo_origin)
    typer.echo(f"wrote {len(simulation.measurements)} measurements to {output}", err=True)


@app.command()
@reports_bad_input
def track(
    log_path: Annotated[Path, typer.Argument(metavar="LOG.csv", help="DFS measurement log.")],
    carrier_hz: Annotated[float, typer.Option("--carrier-hz", help="Nominal carrier f0 [Hz].")],
    method: Annotated[
        str, typer.Option("--method", help="all|windowed|ekf|arithmetic|weighted|graph|smoother")
    ] = "all",
    emitter_altitude_m: Annotated[float, typer.Option("--emitter-altitude-m", help="Emitter plane height [m].")] = 0.0,
    carrier_offset_sigma_hz: Annotated[
        float, typer.Option("--carrier-offset-sigma-hz", help="Prior std of an unknown carrier offset [Hz].")
    ] = 0.0,
    motion: Annotated[str, typer.Option("--motion", help="cv (nearly constant velocity) or stationary.")] = "cv",
    accel_sigma: Annotated[
        float | None, typer.Option("--accel-sigma", help="sqrt of the cv white-acceleration density [m/s^1.5].")
    ] = None,
    origin: Annotated[
        str | None, typer.Option("--origin", help="LAT,LON,ALT of the ENU origin (geodetic logs).")
    ] = None,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Estimates CSV (default: stdout).")] = None,
) -> None:
    """Run the trackers on a measurement log and write their estimates."""
    from sdftrack.estimate.pipeline import validate_methods
    from sdftrack.estimate.tracker import Tracker
    from sdftrack.io.estimates import write_estimates
    from sdftrack.io.log import read_measurements
    from sdftrack.scenario.schema import EstimationSpec

    if not carrier_hz > 0:
        raise OptionError(f"--carrier-hz: must be > 0, got {carrier_hz}")
    if not carrier_offset_sigma_hz >= 0:
        raise OptionError(f"--carrier-offset-sigma-hz: must be >= 0, got {carrier_offset_sigma_hz}")
    if motion not in ("cv", "stationary"):
        raise OptionError(f"--motion: must be cv or stationary, got {motion!r}")
    if accel_sigma is not None and not accel_sigma > 0:
        raise OptionError(f"--accel-sigma: must be > 0, got {accel_sigma}")
    methods = validate_methods(method)
    geo_origin = _parse_origin(origin)
    log = read_measurements(log_path, origin=geo_origin)
    settings = {"motion": motion, "carrier_offset_sigma_hz": carrier_offset_sigma_hz}
    if accel_sigma is not None:
        settings["accel_sigma"] = accel_sigma
    tracker = Tracker(
        carrier_hz, methods=methods, emitter_altitude_m=emitter_altitude_m, settings=EstimationSpec(**settings)
    )
    tracker.add(log.measurements)
    write_estimates(output, tracker.finish(), origin=log.origin)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
