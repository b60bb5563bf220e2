"""The ``sdftrack`` command: parse, call one library function, print or save its result.

Bad input (a scenario field, a log line, an option) is reported as one message
naming the file and the field or line, with exit status 2 and no traceback.
"""

from __future__ import annotations

import gc
import sys
from pathlib import Path
from typing import Annotated

import typer

# Help texts are rich markup: a bracket that reads as a tag is escaped (\[m]).
from sdftrack.cli.common import (
    METHODS_LIST_HELP,
    FreshOption,
    OptionError,
    ResumeOption,
    RetriesOption,
    SchedulerOption,
    WorkersOption,
    check_option,
    check_runs,
    check_store_options,
    parse_origin,
    report_no_estimate,
    reports_bad_input,
    run_executor,
    run_guarded,
)
from sdftrack.cli.progress import RunProgress, TrackProgress
from sdftrack.methods import methods_help

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Locate and track a moving radio emitter from the Doppler shifts measured by cooperating UAVs.",
)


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

    check_runs(runs)
    if seed is not None and seed < 0:
        raise OptionError(f"--seed: must be >= 0, got {seed}")
    check_store_options(resume, fresh)
    if scenario_path.is_dir():
        options = dict(runs=runs, seed=seed, methods=methods, resume=resume, fresh=fresh, figures=figures, quiet=quiet)
        return _evaluate_suite(scenario_path, output, split, run_executor(workers, scheduler, retries), **options)
    if split is not None:
        raise OptionError("--split: only for a suite folder")
    executor = run_executor(workers, scheduler, retries)
    scenario = load_scenario(scenario_path)
    if seed is not None:
        scenario = scenario.model_copy(update={"seed": seed})
    requested = [m.strip() for m in methods.split(",") if m.strip()]
    if not requested:
        raise OptionError("--methods: no method given (all, or names separated by commas)")
    method_list = validate_methods(requested)
    folder = check_output_folder(output or Path("results") / safe_name(scenario.name))
    store = RunStore.in_output(folder)
    result = _run_with_progress(
        quiet, store, [results_key(scenario, method_list)], "evaluate",
        lambda progress, on_retry: run_evaluation(
            scenario, method_list, runs=runs, progress=progress, executor=executor, store=store,
            resume=resume, fresh=fresh, on_retry=on_retry,
        ),
    )  # fmt: skip
    summary = result.summary()
    Console().print(error_table(summary))
    report_no_estimate("evaluate", result.no_estimate)
    retried = f"run(s) {', '.join(map(str, result.retried_runs))}" if result.retried_runs else ""
    _report_reuse(result.resumed_runs, store, retried)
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
    result = _run_with_progress(
        quiet, store, keys, "evaluate",
        lambda progress, on_retry: evaluate_suite(
            entries, method_list, runs, executor=executor, store=store, resume=resume, fresh=fresh,
            progress=progress, on_retry=on_retry,
        ),
    )  # fmt: skip
    # One row per scenario stays one line in a log too (rich wraps at 80 columns without a terminal).
    console = Console() if sys.stdout.isatty() else Console(width=200)
    console.print(suite_table(result.summary()))
    for entry, scenario_result in zip(result.entries, result.results, strict=True):
        if scenario_result is not None:
            report_no_estimate(f"evaluate {entry.name}", scenario_result.no_estimate)
    _report_reuse(result.resumed_runs, store, ", ".join(f"{name} run {run}" for name, run in result.retried_runs))
    written = write_suite(result, target, figure=figures)
    typer.echo(f"wrote {len(written)} files to {target}")
    for name, reason in result.failures.items():
        typer.echo(f"sdftrack evaluate: error: scenario {name} failed: {reason}", err=True)
    if result.failures:
        raise typer.Exit(1)


def _run_with_progress(quiet: bool, store, keys: list[str], command: str, work):
    """``work(progress, on_retry)`` under a progress bar, guarded by :func:`run_guarded` (the kept runs of ``keys``)."""
    with RunProgress(quiet) as bar:
        return run_guarded(lambda: work(bar.update, bar.retried), store, keys, command)


def _report_reuse(resumed: int, store, retried: str) -> None:
    """On stderr: how many runs came from the run store, and which were retried after a worker died."""
    if resumed:
        typer.echo(f"resumed: {resumed} run(s) taken from {store.folder}", err=True)
    if retried:
        typer.echo(f"retried after a worker died: {retried}", err=True)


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

    check_runs(runs)
    check_store_options(resume, fresh)
    executor = run_executor(workers, scheduler, retries)
    definition = load_sweep(sweep_path)
    names = definition.spec.methods if methods is None else [m.strip() for m in methods.split(",") if m.strip()]
    method_list = validate_methods(names)
    folder = check_output_folder(output or Path("results") / safe_name(definition.spec.name, fallback="sweep"))
    store = RunStore.in_output(folder)
    keys = [results_key(point.scenario, method_list) for point in definition.points]
    result = _run_with_progress(
        quiet, store, keys, "sweep",
        lambda progress, on_retry: run_sweep(
            definition, runs, method_list, executor=executor, store=store, resume=resume, fresh=fresh,
            progress=progress, on_retry=on_retry,
        ),
    )  # fmt: skip
    Console().print(sweep_table(result))
    resumed = sum(r.resumed_runs for r in result.results)
    _report_reuse(resumed, store, ", ".join(f"{label} run {run}" for label, run in result.retried_runs))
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
    sigmf: Annotated[
        Path | None,
        typer.Option("--sigmf", metavar="DIR", help="Also write each UAV's SigMF recording and MAVLink tlog here."),
    ] = None,
    sigmf_rate_hz: Annotated[
        float, typer.Option("--sigmf-rate-hz", help="Sample rate of the SigMF recordings [Hz].")
    ] = 250e3,
    sigmf_offset_hz: Annotated[
        float, typer.Option("--sigmf-offset-hz", help="Carrier minus the recordings' centre frequency [Hz].")
    ] = 25e3,
) -> None:
    """Simulate a scenario and write its measurements in the log format `track` reads.

    With --sigmf (signal-mode scenarios) the run is also written as an SDR and an
    autopilot would give it, for `sdftrack dfs`: DIR/<uav>.sigmf-meta, .sigmf-data
    and .tlog; scenario time 0 is 2026-01-01T00:00:00Z and --origin (default
    52.23,21.01,100) places the flight.
    """
    from sdftrack.io.log import write_measurements, write_truth
    from sdftrack.io.paths import check_distinct, check_output_file
    from sdftrack.scenario.load import load_scenario
    from sdftrack.simulate.run import simulate as run_simulation

    geo_origin = parse_origin(origin)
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
    if sigmf is not None:
        from sdftrack.simulate.sigmf_writer import RecordingSpec, write_sigmf_simulation

        if not sigmf.is_dir():
            raise OptionError(f"--sigmf: folder {str(sigmf)!r} does not exist")
        spec = RecordingSpec(sample_rate_hz=sigmf_rate_hz, centre_offset_hz=sigmf_offset_hz)
        if geo_origin is not None:
            spec = RecordingSpec(sample_rate_hz=sigmf_rate_hz, centre_offset_hz=sigmf_offset_hz, origin=geo_origin)
        try:
            simulation, written = write_sigmf_simulation(scenario, sigmf, run, spec)
        except ValueError as error:
            raise OptionError(f"--sigmf: {error}") from None
        typer.echo(f"wrote {len(written)} files to {sigmf}", err=True)
    else:
        simulation = run_simulation(scenario, run)
    write_measurements(output, simulation.measurements, origin=geo_origin)
    if truth is not None:
        t = simulation.truth
        write_truth(truth, t.time_s, t.emitter_position_m, t.emitter_velocity_mps, origin=geo_origin)
    typer.echo(f"wrote {len(simulation.measurements)} measurements to {output}", err=True)


@app.command()
@reports_bad_input
def dfs(
    uav: Annotated[
        list[str],
        typer.Option(
            "--uav",
            metavar="ID,REC.sigmf-meta,FLIGHT.tlog",
            help="A UAV: id, SigMF recording, flight log .tlog/.bin/.ulg (repeat).",
        ),
    ],
    carrier_hz: Annotated[float, typer.Option("--carrier-hz", help="Nominal carrier f0 [Hz].")],
    output: Annotated[Path, typer.Option("-o", "--output", help="DFS measurement log to write (CSV).")],
    interval_s: Annotated[float, typer.Option("--interval-s", help="DFS interval [s].")] = 1.0,
    rate_hz: Annotated[
        float | None, typer.Option("--rate-hz", help="Estimator sample rate after decimation [Hz] (default 1000).")
    ] = None,
    receiver: Annotated[
        Path | None,
        typer.Option("--receiver", metavar="SCENARIO.yaml", help="Take the receiver settings (measurement.signal)."),
    ] = None,
    origin: Annotated[
        str | None, typer.Option("--origin", help="LAT,LON,ALT: write ENU about it (default: geodetic).")
    ] = None,
    time_zero: Annotated[
        str | None,
        typer.Option("--time-zero", help="UTC of time_s = 0, ISO 8601 (default: earliest recording, whole s)."),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar.")] = False,
) -> None:
    """Measure DFS from SigMF recordings and flight logs (one of each per UAV); write a DFS log for `track`."""
    from sdftrack.measure.recording import UavRecording, extract_dfs

    settings = _receiver_settings(receiver, rate_hz)
    geo_origin = parse_origin(origin)
    zero = _parse_utc("--time-zero", time_zero)
    if not carrier_hz > 0:
        raise OptionError(f"--carrier-hz: must be > 0, got {carrier_hz}")
    if not interval_s > 0:
        raise OptionError(f"--interval-s: must be > 0, got {interval_s}")
    uavs = []
    for text in uav:
        parts = [part.strip() for part in text.split(",")]
        if len(parts) != 3 or not all(parts):
            raise OptionError(f"--uav: expected ID,REC.sigmf-meta,FLIGHT.tlog, got {text!r}")
        uavs.append(UavRecording(parts[0], Path(parts[1]), Path(parts[2])))
    from sdftrack.io.paths import check_output_file

    check_output_file(output, inputs=[p for u in uavs for p in (u.recording, u.flight_log)])
    with RunProgress(quiet, label="intervals") as bar:
        try:
            result = extract_dfs(uavs, carrier_hz, settings, interval_s, geo_origin, zero, progress=bar.update)
        except ValueError as error:
            raise OptionError(str(error)) from None
    from sdftrack.io.log import write_measurements

    write_measurements(output, result.measurements, origin=None if geo_origin else result.origin)
    clocks = ", ".join(f"{name}: {clock}" for name, clock in result.clocks.items())
    typer.echo(
        f"wrote {len(result.measurements)} measurements to {output}; time 0 s is "
        f"{result.time_zero_utc.isoformat()}; flight-log clocks: {clocks}",
        err=True,
    )


def _receiver_settings(scenario_path: Path | None, rate_hz: float | None):
    from sdftrack.scenario.signal_schema import SignalSpec

    spec = SignalSpec()
    if scenario_path is not None:
        from sdftrack.scenario.load import load_scenario

        spec = load_scenario(scenario_path).measurement.signal
    if rate_hz is not None:
        if not rate_hz > 0:
            raise OptionError(f"--rate-hz: must be > 0, got {rate_hz}")
        spec = spec.model_copy(update={"sample_rate_hz": rate_hz})
    return spec


def _parse_utc(option: str, text: str | None):
    if text is None:
        return None
    import datetime as dt

    try:
        value = dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        raise OptionError(f"{option}: expected an ISO 8601 UTC time, e.g. 2026-01-01T00:00:00Z, got {text!r}") from None
    if value.tzinfo is None:
        raise OptionError(f"{option}: give the time zone (Z for UTC), got {text!r}")
    return value.astimezone(dt.UTC)


@app.command()
@reports_bad_input
def track(
    log_path: Annotated[Path, typer.Argument(metavar="LOG.csv", help="DFS measurement log.")],
    carrier_hz: Annotated[float, typer.Option("--carrier-hz", help="Nominal carrier f0 [Hz].")],
    method: Annotated[str, typer.Option("--method", help=methods_help() + ". Several: separated by commas.")] = "all",
    emitter_altitude_m: Annotated[
        float, typer.Option("--emitter-altitude-m", help=r"Emitter plane height \[m].")
    ] = 0.0,
    carrier_offset_sigma_hz: Annotated[
        float, typer.Option("--carrier-offset-sigma-hz", help="Prior std of an unknown carrier offset [Hz].")
    ] = 0.0,
    motion: Annotated[str, typer.Option("--motion", help="cv (nearly constant velocity) or stationary.")] = "cv",
    accel_sigma: Annotated[
        float | None, typer.Option("--accel-sigma", help=r"sqrt of the cv white-acceleration density \[m/s^1.5].")
    ] = None,
    origin: Annotated[
        str | None, typer.Option("--origin", help="LAT,LON,ALT of the ENU origin (geodetic logs).")
    ] = None,
    output: Annotated[Path | None, typer.Option("-o", "--output", help="Estimates CSV (default: stdout).")] = None,
    geojson: Annotated[
        Path | None, typer.Option("--geojson", help="Also write the tracks as a GeoJSON FeatureCollection (WGS84).")
    ] = None,
    kml: Annotated[Path | None, typer.Option("--kml", help="Also write the tracks as KML (Google Earth).")] = None,
    web_map: Annotated[
        Path | None, typer.Option("--map", metavar="FILE.html", help="Also write an interactive web map.")
    ] = None,
    truth: Annotated[
        Path | None, typer.Option("--truth", help="Emitter truth CSV to draw on the maps (from simulate --truth).")
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar.")] = False,
) -> None:
    """Run the trackers on a measurement log and write their estimates as they are made.

    The log is read and checked whole first; then the estimate rows are written
    (to OUTPUT or stdout) while tracking runs, whole lines at a time, so a run that
    is stopped leaves a valid CSV of what it made. The batch smoother's rows,
    which need the whole record, follow at the end.

    --geojson and --kml need WGS84 positions: a geodetic log or --origin. The maps
    need the whole tracks: they are written at the end.
    """
    from sdftrack.estimate.tracker import Tracker, time_ordered_batches
    from sdftrack.io.estimates import EstimateStream
    from sdftrack.io.log import read_measurements
    from sdftrack.io.paths import check_distinct, check_output_file
    from sdftrack.methods import validate_methods
    from sdftrack.report.maps import MapOutputs
    from sdftrack.scenario.schema import EstimationSpec, Scenario

    check_option("--carrier-hz", Scenario, "carrier_hz", carrier_hz)
    check_option("--emitter-altitude-m", EstimationSpec, "emitter_altitude_m", emitter_altitude_m)
    check_option("--carrier-offset-sigma-hz", EstimationSpec, "carrier_offset_sigma_hz", carrier_offset_sigma_hz)
    check_option("--motion", EstimationSpec, "motion", motion)
    if accel_sigma is not None:
        check_option("--accel-sigma", EstimationSpec, "accel_sigma", accel_sigma)
    methods = validate_methods([m.strip() for m in method.split(",")])
    geo_origin = parse_origin(origin)
    if output is not None:
        check_output_file(output, inputs=[log_path])
    # Every check of the input (the whole log included) comes before the first row is written.
    log = read_measurements(log_path, origin=geo_origin)
    for warning in log.warnings:
        typer.echo(f"sdftrack: warning: {warning}", err=True)
    maps = MapOutputs(geojson=geojson, kml=kml, html=web_map)
    map_origin = geo_origin or log.origin
    if maps.needs_origin and map_origin is None:
        raise OptionError(f"--{maps.needs_origin[0]} needs WGS84 positions: a geodetic log or --origin LAT,LON,ALT")
    check_distinct({"--output": output, "--geojson": geojson, "--kml": kml, "--map": web_map})
    for path in (geojson, kml, web_map):
        if path is not None:
            check_output_file(path, inputs=[p for p in (log_path, truth) if p is not None])
    settings = {"motion": motion, "carrier_offset_sigma_hz": carrier_offset_sigma_hz}
    if accel_sigma is not None:
        settings["accel_sigma"] = accel_sigma
    spec = EstimationSpec(**settings)
    try:
        writer = EstimateStream(output, origin=log.origin)
    except OSError as error:
        raise OptionError(f"-o/--output: cannot write {output}: {error.strerror}") from None
    measurements = log.measurements
    del log  # the rows are fed from `measurements` alone, so no second copy of them is held
    with writer, TrackProgress(quiet, len(measurements)) as bar:
        tracker = Tracker(
            carrier_hz, methods=methods, emitter_altitude_m=emitter_altitude_m, settings=spec,
            on_epoch=writer.add_epoch, keep_history=maps.wanted,  # the maps need the whole tracks
        )  # fmt: skip
        for rows_fed, rows in time_ordered_batches(measurements):
            tracker.add(rows)
            bar.update(rows_fed, tracker.epochs_processed)
        # The whole-record tracks (the smoother) only: the online ones are written already.
        streamed = set(tracker.method_names)
        writer.add_tracks({name: t for name, t in tracker.finish().items() if name not in streamed})
    report_no_estimate("track", tracker.no_estimate())
    if maps.wanted:
        from sdftrack.report.map_files import write_maps
        from sdftrack.report.maps import tracker_map_layers

        layers = tracker_map_layers(tracker, tracker.finish(), map_origin, emitter_altitude_m, truth)
        for path in write_maps(layers, maps, title=f"sdftrack: {log_path.name}"):
            typer.echo(f"wrote {path}", err=True)


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    finally:
        _leave_the_heap_to_the_exit()


def _leave_the_heap_to_the_exit() -> None:
    """Collect the garbage there is now, then exempt every object left from the collector.

    The interpreter's shutdown ends with a garbage collection over every object the command
    made and its imports left (numba's typing registries above all, once a kernel has run):
    about 0.6 s of CPU, a sixth of ``track --method windowed`` on a one-hour log
    (docs/performance.md, "Session 9"). Collecting first runs the finalisers of what is garbage
    already, as that last collection would; what the shutdown itself frees by reference counting
    is freed as before, and the rest goes with the process.
    """
    gc.collect()
    gc.freeze()
