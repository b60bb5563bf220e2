"""Monte Carlo evaluation: simulate, run every estimator, compare with the truth and the bound."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from sdftrack import __version__
from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.pipeline import TrackingResult, run_methods, validate_methods
from sdftrack.evaluate.metrics import (
    confusion_counts,
    errors_on_grid,
    inside_two_sigma_on_grid,
    rms_over_runs,
    summarise_errors,
)
from sdftrack.scenario.schema import Scenario
from sdftrack.simulate.run import Geometry, Simulation, simulate


def tracking_context(scenario: Scenario) -> TrackingContext:
    """What the trackers are told of a scenario: carrier, emitter plane, interval and settings."""
    altitude = scenario.estimation.emitter_altitude_m
    return TrackingContext(
        carrier_hz=scenario.carrier_hz,
        emitter_altitude_m=scenario.emitter.altitude_m if altitude is None else altitude,
        interval_s=scenario.measurement.interval_s,
        spec=scenario.estimation,
    )


@dataclass(frozen=True)
class RunResult:
    """What one Monte Carlo run contributes (small, picklable).

    Attributes
    ----------
    run : int
        Run index.
    errors_m : dict[str, ndarray (K,)]
        Position error per track name on the epoch grid [m], NaN where none.
    inside_two_sigma : dict[str, ndarray (K,)]
        1/0 where the truth is inside/outside the reported 2-sigma ellipse, NaN unknown.
    offset_error_hz : dict[str, ndarray (K,)]
        Carrier-offset error of the methods that estimate it [Hz].
    bound_m : ndarray (K,)
        PCRLB on the position RMSE along this run's truth [m].
    confusion : dict[str, int]
        NLOS-sensing confusion counts of this run.
    """

    run: int
    errors_m: dict[str, NDArray[np.float64]]
    inside_two_sigma: dict[str, NDArray[np.float64]]
    offset_error_hz: dict[str, NDArray[np.float64]]
    bound_m: NDArray[np.float64]
    confusion: dict[str, int]


def position_bound_m(simulation: Simulation, context: TrackingContext) -> NDArray[np.float64]:
    """PCRLB of the emitter position along the run's true trajectory [m]."""
    from sdftrack.evaluate.pcrlb import measurement_sigma_for_bound, pcrlb_position_m

    sigma = measurement_sigma_for_bound(simulation)
    return pcrlb_position_m(simulation.truth, simulation.measurements, sigma, context)


def score_run(run: int, simulation: Simulation, tracking: TrackingResult, context: TrackingContext) -> RunResult:
    """Compare one run's tracks with its truth."""
    truth = simulation.truth
    errors = {name: errors_on_grid(track, truth) for name, track in tracking.tracks.items()}
    inside = {name: inside_two_sigma_on_grid(track, truth) for name, track in tracking.tracks.items()}
    offsets = {}
    for name, track in tracking.tracks.items():
        if np.isfinite(track.carrier_offset_hz).any():
            grid = np.full(len(truth.time_s), np.nan)
            index = np.clip(np.searchsorted(truth.time_s, track.time_s - 1e-6), 0, len(truth.time_s) - 1)
            grid[index] = track.carrier_offset_hz - truth.carrier_offset_hz[index]
            offsets[name] = grid
    # Rows of the tracking result are in processing order; the simulation's are too (time, then UAV).
    confusion = confusion_counts(simulation.true_propagation, tracking.sensed_state)
    return RunResult(run, errors, inside, offsets, position_bound_m(simulation, context), confusion)


def evaluate_run(scenario: Scenario, run: int, methods: Sequence[str], geometry: Geometry | None = None) -> RunResult:
    """Simulate and score Monte Carlo run ``run`` (a pure function of its arguments)."""
    context = tracking_context(scenario)
    simulation = simulate(scenario, run, geometry)
    return score_run(run, simulation, run_methods(simulation.measurements, context, methods), context)


@dataclass(frozen=True)
class EvaluationResult:
    """Monte Carlo results of one scenario.

    Attributes
    ----------
    scenario : Scenario
    methods : tuple[str, ...]
        Requested method names.
    time_s : ndarray (K,)
        Epoch grid [s].
    runs : list[RunResult]
        Per-run results, in run order.
    example : tuple[Simulation, TrackingResult]
        Run 0 in full, for figures.
    """

    scenario: Scenario
    methods: tuple[str, ...]
    time_s: NDArray[np.float64]
    runs: list[RunResult]
    example: tuple[Simulation, TrackingResult] = field(repr=False)

    @property
    def track_names(self) -> list[str]:
        names = {name for r in self.runs for name in r.errors_m}
        order = {m: i for i, m in enumerate(("windowed", "ekf", "arithmetic", "weighted", "arithmetic_ekf",
                                             "weighted_ekf", "graph", "smoother"))}  # fmt: skip
        return sorted(names, key=lambda n: (order.get(n.split(":")[0], 99), n))

    def errors(self, name: str) -> NDArray[np.float64]:
        """Errors of one track name, (runs, K) [m]."""
        k = len(self.time_s)
        return np.array([r.errors_m.get(name, np.full(k, np.nan)) for r in self.runs])

    def rms_error_m(self, name: str) -> NDArray[np.float64]:
        """RMS error over runs at each epoch [m]."""
        return rms_over_runs(self.errors(name))

    @property
    def bound_m(self) -> NDArray[np.float64]:
        """PCRLB on the position RMSE at each epoch, averaged over runs in the square [m]."""
        return np.sqrt(np.mean(np.array([r.bound_m for r in self.runs]) ** 2, axis=0))

    def summary(self) -> dict:
        """The metrics.json content."""
        bound = self.bound_m
        methods: dict[str, dict] = {}
        for name in self.track_names:
            errors = self.errors(name)
            entry = summarise_errors(errors)
            # The ratio to the bound over the epochs the method covers.
            covered = np.isfinite(errors)
            bound_rms = (
                float(np.sqrt(np.mean(np.broadcast_to(bound**2, errors.shape)[covered]))) if covered.any() else 0
            )
            entry["rmse_over_bound"] = entry["rmse_m"] / bound_rms if bound_rms > 0 else float("nan")
            inside = np.array([r.inside_two_sigma.get(name, np.full(len(self.time_s), np.nan)) for r in self.runs])
            entry["inside_two_sigma"] = float(np.nanmean(inside)) if np.isfinite(inside).any() else None
            offsets = [r.offset_error_hz[name] for r in self.runs if name in r.offset_error_hz]
            if offsets:
                entry["carrier_offset_rmse_hz"] = float(np.sqrt(np.nanmean(np.array(offsets) ** 2)))
            methods[name] = entry
        confusion = {key: sum(r.confusion[key] for r in self.runs) for key in self.runs[0].confusion}
        true_nlos = confusion["nlos_sensed_nlos"] + confusion["nlos_sensed_los"]
        true_los = confusion["los_sensed_nlos"] + confusion["los_sensed_los"]
        return {
            "sdftrack_version": __version__,
            "scenario": self.scenario.model_dump(mode="json"),
            "runs": len(self.runs),
            "pcrlb_mean_m": float(np.mean(bound)),
            "pcrlb_rms_m": float(np.sqrt(np.mean(bound**2))),
            "methods": methods,
            "nlos_sensing": {
                **confusion,
                "recall": confusion["nlos_sensed_nlos"] / true_nlos if true_nlos else None,
                "false_alarm_rate": confusion["los_sensed_nlos"] / true_los if true_los else None,
            },
        }


ProgressCallback = Callable[[int, int], None]


def _evaluate_runs(scenario: Scenario, runs: Sequence[int], methods: tuple[str, ...]) -> list[RunResult]:
    geometry = Geometry(scenario)
    return [evaluate_run(scenario, run, methods, geometry) for run in runs]


def evaluate(
    scenario: Scenario,
    methods: str | Sequence[str] = "all",
    runs: int | None = None,
    workers: int = 1,
    progress: ProgressCallback | None = None,
) -> EvaluationResult:
    """Monte Carlo evaluation of every requested method on a scenario.

    Parameters
    ----------
    scenario : Scenario
    methods : str or sequence of str
        Method names or ``"all"``.
    runs : int, optional
        Number of runs (default: ``scenario.runs``). Run i uses the i-th seed spawned
        from ``scenario.seed``, so results do not depend on ``workers``.
    workers : int
        Processes to run the Monte Carlo runs on (1: in this process).
    progress : callable(done, total), optional
        Called as runs finish.
    """
    methods = validate_methods(methods)
    count = scenario.runs if runs is None else runs
    if count < 1:
        raise ValueError("runs must be >= 1")
    geometry = Geometry(scenario)
    context = tracking_context(scenario)
    example_simulation = simulate(scenario, 0, geometry)
    example_tracking = run_methods(example_simulation.measurements, context, methods)
    results = [score_run(0, example_simulation, example_tracking, context)]
    if progress:
        progress(1, count)
    remaining = list(range(1, count))
    if workers <= 1 or not remaining:
        for run in remaining:
            results.append(evaluate_run(scenario, run, methods, geometry))
            if progress:
                progress(len(results), count)
    else:
        # Runs are handed out in small chunks; each worker builds its own geometry once per chunk.
        chunk = max(1, min(8, len(remaining) // (4 * workers)))
        chunks = [remaining[i : i + chunk] for i in range(0, len(remaining), chunk)]
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for finished in pool.map(_evaluate_runs, [scenario] * len(chunks), chunks, [methods] * len(chunks)):
                results.extend(finished)
                if progress:
                    progress(len(results), count)
    results.sort(key=lambda r: r.run)
    return EvaluationResult(scenario, methods, geometry.time_s, results, (example_simulation, example_tracking))
