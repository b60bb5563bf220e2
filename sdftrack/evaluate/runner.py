"""Monte Carlo evaluation: simulate, run every estimator, compare with the truth and the bound.

A Monte Carlo run is a pure function of (scenario, run index, methods): run ``i`` draws
its random streams from the ``i``-th seed spawned from the scenario seed
(:func:`~sdftrack.simulate.run.run_seed`). So runs can execute in any order, on any
process or machine (:mod:`sdftrack.evaluate.parallel`), be stored as they finish and
be resumed (:mod:`sdftrack.evaluate.store`), and the result is bit-identical whatever
the number of workers.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import threading
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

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
from sdftrack.simulate.run import Geometry, Simulation, epoch_times, simulate

if TYPE_CHECKING:
    from sdftrack.evaluate.parallel import Executor, Retry
    from sdftrack.evaluate.store import RunStore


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
    simulation, tracking = simulate_and_track(scenario, run, methods, geometry)
    return score_run(run, simulation, tracking, context)


def simulate_and_track(
    scenario: Scenario, run: int, methods: Sequence[str], geometry: Geometry | None = None
) -> tuple[Simulation, TrackingResult]:
    """One run's simulation and tracks: open loop, or closed loop when the scenario's guidance is on."""
    if scenario.guidance.enabled:
        from sdftrack.evaluate.closed_loop import simulate_closed_loop

        return simulate_closed_loop(scenario, run, methods, geometry)
    simulation = simulate(scenario, run, geometry)
    return simulation, run_methods(simulation.measurements, tracking_context(scenario), methods)


# --- identity of a scenario's runs ----------------------------------------------------------------


def scenario_digest(scenario: Scenario) -> str:
    """Hash of everything in a scenario that a run's result depends on (``runs`` excluded) [hex]."""
    content = scenario.model_dump(mode="json", exclude={"runs"})
    text = json.dumps(content, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def results_key(scenario: Scenario, methods: Sequence[str]) -> str:
    """Key of the runs of ``scenario`` evaluated with ``methods``: scenario hash, methods, sdftrack version."""
    text = json.dumps([scenario_digest(scenario), list(methods), __version__], separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:20]


# --- one run as a unit of work ---------------------------------------------------------------------


@dataclass(frozen=True)
class RunTask:
    """One Monte Carlo run to execute somewhere (picklable; sent to a worker).

    Attributes
    ----------
    scenario : Scenario
    digest : str
        :func:`scenario_digest` of ``scenario`` (the worker's geometry cache key).
    run : int
        Run index.
    methods : tuple[str, ...]
        Validated method names.
    keep_example : bool
        Also return the run's simulation and tracks in full (for figures).
    """

    scenario: Scenario
    digest: str
    run: int
    methods: tuple[str, ...]
    keep_example: bool = False

    @property
    def name(self) -> str:
        """A readable unique label, e.g. ``paper-1a2b3c4d-run17``."""
        return f"{self.scenario.name}-{self.digest[:8]}-run{self.run}"


@dataclass(frozen=True)
class RunOutput:
    """What a worker sends back for one :class:`RunTask`."""

    result: RunResult
    example: tuple[Simulation, TrackingResult] | None = None


_GEOMETRY_CACHE_SIZE = 8
_geometries: OrderedDict[str, Geometry] = OrderedDict()
_geometries_lock = threading.Lock()


def _geometry(digest: str, scenario: Scenario) -> Geometry:
    """The scenario's trajectories, computed once per worker process (they can take seconds)."""
    with _geometries_lock:
        if digest in _geometries:
            _geometries.move_to_end(digest)
            return _geometries[digest]
    geometry = Geometry(scenario)
    with _geometries_lock:
        _geometries[digest] = geometry
        while len(_geometries) > _GEOMETRY_CACHE_SIZE:
            _geometries.popitem(last=False)
    return geometry


def run_task(task: RunTask) -> RunOutput:
    """Execute one Monte Carlo run (the function the executors call in their workers)."""
    scenario = task.scenario
    context = tracking_context(scenario)
    simulation, tracking = simulate_and_track(scenario, task.run, task.methods, _geometry(task.digest, scenario))
    result = score_run(task.run, simulation, tracking, context)
    return RunOutput(result, (simulation, tracking) if task.keep_example else None)


# --- the result of many runs -------------------------------------------------------------------------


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
    example : tuple[Simulation, TrackingResult] or None
        Run 0 in full, for figures (None when not asked for, as in a sweep).
    retried_runs : tuple[int, ...]
        Runs whose worker died and that were executed again.
    resumed_runs : int
        Runs taken from the results store instead of computed.
    """

    scenario: Scenario
    methods: tuple[str, ...]
    time_s: NDArray[np.float64]
    runs: list[RunResult]
    example: tuple[Simulation, TrackingResult] | None = field(default=None, repr=False)
    retried_runs: tuple[int, ...] = ()
    resumed_runs: int = 0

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


# --- running many runs -------------------------------------------------------------------------------

ProgressCallback = Callable[[int, int], None]


@dataclass(frozen=True)
class RetriedRuns:
    """Runs executed again because the worker running them died.

    Attributes
    ----------
    runs : tuple[tuple[str, int], ...]
        (scenario name, run index) of each run that was in flight on the lost worker(s).
    attempt : int
        The attempt now starting (2 = first retry).
    reason : str
        What happened, e.g. ``"a worker process died (BrokenProcessPool)"``.
    """

    runs: tuple[tuple[str, int], ...]
    attempt: int
    reason: str


RetryCallback = Callable[[RetriedRuns], None]


def evaluate_many(
    scenarios: Sequence[Scenario],
    methods: str | Sequence[str] = "all",
    runs: int | None = None,
    *,
    executor: Executor | None = None,
    store: RunStore | None = None,
    resume: bool = False,
    keep_example: bool = False,
    progress: ProgressCallback | None = None,
    on_retry: RetryCallback | None = None,
) -> list[EvaluationResult]:
    """Monte Carlo evaluation of several scenarios, all their runs sharing one executor.

    Parameters
    ----------
    scenarios : sequence of Scenario
    methods : str or sequence of str
        Method names or ``"all"``.
    runs : int, optional
        Runs per scenario (default: each scenario's ``runs``).
    executor : Executor, optional
        Where the runs execute (default: in this process). See :mod:`sdftrack.evaluate.parallel`.
    store : RunStore, optional
        Each finished run is saved to it at once, so an interruption loses no finished run.
    resume : bool
        Take the runs already in ``store`` instead of computing them again; without it
        the stored runs of these scenarios are discarded first.
    keep_example : bool
        Keep run 0 of each scenario in full (simulation and tracks), for figures.
    progress : callable(done, total), optional
        Called with the number of finished runs, first with those taken from the store.
    on_retry : callable(RetriedRuns), optional
        Called when runs are executed again after their worker died.

    Returns
    -------
    list of EvaluationResult
        One per scenario, in the order given.
    """
    from sdftrack.evaluate.parallel import SerialExecutor

    methods = validate_methods(methods)
    counts = [scenario.runs if runs is None else runs for scenario in scenarios]
    if any(count < 1 for count in counts):
        raise ValueError("runs must be >= 1")
    executor = executor or SerialExecutor()
    digests = [scenario_digest(s) for s in scenarios]
    keys = [results_key(s, methods) for s in scenarios]
    finished: list[dict[int, RunResult]] = [{} for _ in scenarios]
    if store is not None:
        for point, key in enumerate(keys):
            if resume:
                stored = store.load(key)
                finished[point] = {run: result for run, result in stored.items() if run < counts[point]}
            else:
                store.clear(key)
            store.describe(key, scenarios[point], methods)
    resumed = [len(f) for f in finished]
    tasks: list[tuple[int, RunTask]] = []
    for point, scenario in enumerate(scenarios):
        for run in range(counts[point]):
            example_needed = keep_example and run == 0
            if run not in finished[point] or example_needed:
                tasks.append((point, RunTask(scenario, digests[point], run, methods, example_needed)))
    total = sum(counts)
    done = sum(resumed)
    if progress:
        progress(done, total)
    examples: list[tuple[Simulation, TrackingResult] | None] = [None] * len(scenarios)
    retried: list[set[int]] = [set() for _ in scenarios]

    def retry(notice: Retry) -> None:
        lost = [tasks[i] for i in notice.tasks]
        for point, task in lost:
            retried[point].add(task.run)
        if on_retry:
            runs_lost = tuple((task.scenario.name, task.run) for _, task in lost)
            on_retry(RetriedRuns(runs_lost, notice.attempt, notice.reason))

    outputs = executor.map_unordered(run_task, [task for _, task in tasks], on_retry=retry)
    # closing(): an exception here (Ctrl-C, a full disk) stops the executor's workers at once.
    with contextlib.closing(outputs):
        for index, output in outputs:
            point, task = tasks[index]
            if output.example is not None:
                examples[point] = output.example
            if task.run in finished[point]:
                continue  # run 0 computed again for its example; already stored
            finished[point][task.run] = output.result
            if store is not None:
                store.save(keys[point], output.result)
            done += 1
            if progress:
                progress(done, total)
    return [
        EvaluationResult(
            scenario,
            methods,
            epoch_times(scenario),
            [finished[point][run] for run in range(counts[point])],
            examples[point],
            tuple(sorted(retried[point])),
            resumed[point],
        )
        for point, scenario in enumerate(scenarios)
    ]


def evaluate(
    scenario: Scenario,
    methods: str | Sequence[str] = "all",
    runs: int | None = None,
    workers: int = 1,
    progress: ProgressCallback | None = None,
    *,
    executor: Executor | None = None,
    store: RunStore | None = None,
    resume: bool = False,
    on_retry: RetryCallback | None = None,
) -> EvaluationResult:
    """Monte Carlo evaluation of every requested method on a scenario.

    Parameters
    ----------
    scenario : Scenario
    methods : str or sequence of str
        Method names or ``"all"``.
    runs : int, optional
        Number of runs (default: ``scenario.runs``). Run i uses the i-th seed spawned
        from ``scenario.seed``, so results do not depend on ``workers`` or the executor.
    workers : int
        Local processes to run the Monte Carlo runs on (1: in this process); ignored
        when ``executor`` is given.
    progress : callable(done, total), optional
        Called as runs finish.
    executor : Executor, optional
        Where the runs execute, e.g. :class:`~sdftrack.evaluate.parallel.DaskExecutor`.
    store : RunStore, optional
        Saves each run as it finishes (see :func:`evaluate_many`).
    resume : bool
        Take the runs already in ``store``.
    on_retry : callable(RetriedRuns), optional
        Told of runs executed again after their worker died.

    Returns
    -------
    EvaluationResult
        With run 0 in full as ``example``.
    """
    from sdftrack.evaluate.parallel import local_executor

    executor = executor or local_executor(workers)
    (result,) = evaluate_many(
        [scenario],
        methods,
        runs,
        executor=executor,
        store=store,
        resume=resume,
        keep_example=True,
        progress=progress,
        on_retry=on_retry,
    )
    return result
