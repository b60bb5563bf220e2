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
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sdftrack import __version__
from sdftrack.estimate.pipeline import TrackingResult, run_methods, validate_methods
from sdftrack.evaluate.closed_loop import simulate_closed_loop
from sdftrack.evaluate.results import (
    EvaluationResult,
    ProgressCallback,
    RetriedRuns,
    RetryCallback,
    RunResult,
)
from sdftrack.evaluate.scoring import score_run, tracking_context
from sdftrack.scenario.schema import Scenario
from sdftrack.simulate.run import Geometry, Simulation, epoch_times, simulate

if TYPE_CHECKING:
    from sdftrack.evaluate.parallel import Executor, Retry
    from sdftrack.evaluate.store import RunStore

__all__ = [
    "EvaluationResult",
    "ProgressCallback",
    "RetriedRuns",
    "RetryCallback",
    "RunResult",
    "RunTask",
    "StoredRunsError",
    "evaluate",
    "evaluate_many",
    "evaluate_run",
    "results_key",
    "scenario_digest",
    "score_run",
    "simulate_and_track",
    "tracking_context",
]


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


# --- running many runs -------------------------------------------------------------------------------


class StoredRunsError(ValueError):
    """Runs of this evaluation are already stored, and neither resuming nor discarding them was asked for.

    Attributes
    ----------
    folder : Path
        The run store's folder.
    count : int
        Stored runs of the evaluation's scenarios and methods [-].
    """

    def __init__(self, folder, count: int) -> None:
        self.folder, self.count = folder, count
        super().__init__(
            f"{folder} holds {count} finished run(s) of this evaluation: resume from them, or discard them"
        )


def evaluate_many(
    scenarios: Sequence[Scenario],
    methods: str | Sequence[str] = "all",
    runs: int | None = None,
    *,
    executor: Executor | None = None,
    store: RunStore | None = None,
    resume: bool = False,
    fresh: bool = False,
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
        Take the runs already in ``store`` instead of computing them again.
    fresh : bool
        Discard the runs of these scenarios already in ``store`` first. With neither
        ``resume`` nor ``fresh``, stored runs raise :class:`StoredRunsError` before any
        work (so they are never deleted unasked).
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
    if resume and fresh:
        raise ValueError("resume and fresh exclude each other")
    if store is not None:
        stored_count = sum(store.count(key) for key in dict.fromkeys(keys))
        if stored_count and not (resume or fresh):
            raise StoredRunsError(store.folder, stored_count)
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
    fresh: bool = False,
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
    fresh : bool
        Discard the runs already in ``store`` (see :func:`evaluate_many`).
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
        fresh=fresh,
        keep_example=True,
        progress=progress,
        on_retry=on_retry,
    )
    return result
