"""Parallel Monte Carlo: identical results whatever the executor, a results store that resumes, dead workers."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import make_small_scenario_dict
from typer.testing import CliRunner

from sdftrack.cli import app
from sdftrack.evaluate.parallel import (
    DaskExecutor,
    DaskUnavailableError,
    ProcessExecutor,
    Retry,
    SerialExecutor,
    WorkerLostError,
    make_executor,
)
from sdftrack.evaluate.results import EvaluationResult, RunResult
from sdftrack.evaluate.runner import StoredRunsError, evaluate, results_key, scenario_digest
from sdftrack.evaluate.store import RunStore, run_result_arrays, run_result_from_arrays
from sdftrack.scenario.load import scenario_from_dict

#: Fast methods: the tests are about execution, not accuracy.
METHODS = ("windowed", "arithmetic", "weighted")
RUNS = 4


def tiny_scenario_dict() -> dict:
    """The small moving-emitter scenario cut to 40 s (about 0.2 s per run)."""
    data = make_small_scenario_dict(moving=True)
    data["duration_s"] = 40
    return data


@pytest.fixture(scope="module")
def tiny_scenario():
    return scenario_from_dict(tiny_scenario_dict())


@pytest.fixture(scope="module")
def serial_result(tiny_scenario) -> EvaluationResult:
    return evaluate(tiny_scenario, METHODS, runs=RUNS, workers=1)


def assert_runs_identical(a: list[RunResult], b: list[RunResult]) -> None:
    """Bit-identical run results (NaN where NaN)."""
    assert [r.run for r in a] == [r.run for r in b]
    for ra, rb in zip(a, b, strict=True):
        for group in ("errors_m", "inside_two_sigma", "offset_error_hz"):
            da, db = getattr(ra, group), getattr(rb, group)
            assert da.keys() == db.keys()
            for name in da:
                np.testing.assert_array_equal(da[name], db[name], err_msg=f"run {ra.run} {group} {name}")
        np.testing.assert_array_equal(ra.bound_m, rb.bound_m)
        assert ra.confusion == rb.confusion


# --- executors -----------------------------------------------------------------------------------------


def square(x: int) -> int:
    return x * x


def die_once(task: tuple[str, int]) -> int:
    """Kill the worker process the first time a task is seen (a marker file remembers), then answer."""
    folder, value = task
    marker = Path(folder) / f"seen-{value}"
    if value == 1 and not marker.exists():
        marker.touch()
        os._exit(17)
    return value * 10


def always_die(task: int) -> int:
    os._exit(3)


def test_serial_executor_in_order():
    assert list(SerialExecutor().map_unordered(square, [1, 2, 3])) == [(0, 1), (1, 4), (2, 9)]


def test_process_executor_answers_every_task():
    answers = dict(ProcessExecutor(2).map_unordered(square, list(range(7))))
    assert answers == {i: i * i for i in range(7)}


def test_dead_worker_is_retried_and_reported(tmp_path):
    notices: list[Retry] = []
    tasks = [(str(tmp_path), value) for value in range(4)]
    answers = dict(ProcessExecutor(2).map_unordered(die_once, tasks, on_retry=notices.append))
    assert answers == {0: 0, 1: 10, 2: 20, 3: 30}
    assert len(notices) == 1
    assert 1 in notices[0].tasks and notices[0].attempt == 2
    assert "died" in notices[0].reason


def test_worker_lost_for_good_raises():
    with pytest.raises(WorkerLostError) as caught:
        list(ProcessExecutor(1, max_attempts=2).map_unordered(always_die, [5]))
    assert caught.value.tasks == (0,)


def test_make_executor_choices():
    assert isinstance(make_executor(1), SerialExecutor)
    assert isinstance(make_executor(3), ProcessExecutor) and make_executor(3).workers == 3
    assert isinstance(make_executor(None), SerialExecutor | ProcessExecutor)


# --- identical results -----------------------------------------------------------------------------------


def test_results_identical_for_any_worker_count(tiny_scenario, serial_result):
    pooled = evaluate(tiny_scenario, METHODS, runs=RUNS, workers=2)
    assert_runs_identical(serial_result.runs, pooled.runs)
    assert pooled.example is not None and pooled.retried_runs == ()
    # Through JSON: a method without an estimate has NaN errors, and NaN != NaN.
    assert json.dumps(pooled.summary()["methods"]) == json.dumps(serial_result.summary()["methods"])


def test_dask_cluster_gives_the_pool_results(tiny_scenario, serial_result):
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster,
    ):
        result = evaluate(tiny_scenario, METHODS, runs=RUNS, executor=DaskExecutor(cluster.scheduler_address))
    assert_runs_identical(serial_result.runs, result.runs)
    assert result.example is not None


def test_missing_dask_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(DaskUnavailableError, match=r"pip install 'sdftrack\[dask\]'"):
        DaskExecutor("tcp://127.0.0.1:8786")


def test_cli_missing_dask_exits_2(monkeypatch, tmp_path, write_yaml):
    monkeypatch.setitem(sys.modules, "distributed", None)
    path = write_yaml(tmp_path, tiny_scenario_dict())
    outcome = CliRunner().invoke(app, ["evaluate", str(path), "--scheduler", "tcp://127.0.0.1:1", "--quiet"])
    assert outcome.exit_code == 2
    assert "--scheduler" in outcome.output and "sdftrack[dask]" in outcome.output


def test_cli_rejects_workers_with_scheduler(tmp_path, write_yaml):
    path = write_yaml(tmp_path, tiny_scenario_dict())
    outcome = CliRunner().invoke(app, ["evaluate", str(path), "--scheduler", "tcp://x:1", "--workers", "2"])
    assert outcome.exit_code == 2 and "--workers" in outcome.output


# --- the results store -------------------------------------------------------------------------------------


def test_store_round_trip_is_exact(serial_result, tmp_path):
    run = serial_result.runs[1]
    assert_runs_identical([run], [run_result_from_arrays(run_result_arrays(run))])
    store = RunStore(tmp_path)
    store.save("key", run)
    assert_runs_identical([run], list(store.load("key").values()))
    assert store.count("key") == 1
    store.clear("key")
    assert store.load("key") == {}


def test_store_skips_unreadable_files(serial_result, tmp_path):
    store = RunStore(tmp_path)
    store.save("key", serial_result.runs[0])
    store.path("key", 1).write_bytes(b"not a zip file")
    assert list(store.load("key")) == [0]


def test_results_key_ignores_runs_only(tiny_scenario):
    more_runs = tiny_scenario.model_copy(update={"runs": 50})
    other_seed = tiny_scenario.model_copy(update={"seed": 8})
    assert results_key(more_runs, METHODS) == results_key(tiny_scenario, METHODS)
    assert scenario_digest(other_seed) != scenario_digest(tiny_scenario)
    assert results_key(tiny_scenario, ("windowed",)) != results_key(tiny_scenario, METHODS)


def test_interrupted_evaluation_resumes_to_the_same_result(tiny_scenario, serial_result, tmp_path):
    store = RunStore(tmp_path / "run-store")

    def interrupt_after_two(done: int, total: int) -> None:
        if done >= 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        evaluate(tiny_scenario, METHODS, runs=RUNS, workers=2, store=store, progress=interrupt_after_two)
    key = results_key(tiny_scenario, METHODS)
    kept = store.count(key)
    assert 2 <= kept < RUNS
    resumed = evaluate(tiny_scenario, METHODS, runs=RUNS, workers=2, store=store, resume=True)
    assert resumed.resumed_runs == kept
    assert_runs_identical(serial_result.runs, resumed.runs)
    assert store.count(key) == RUNS


def test_stored_runs_are_kept_unless_fresh_is_asked_for(tiny_scenario, tmp_path):
    store = RunStore(tmp_path)
    key = results_key(tiny_scenario, METHODS)
    evaluate(tiny_scenario, METHODS, runs=2, store=store)
    with pytest.raises(StoredRunsError, match="2 finished run"):
        evaluate(tiny_scenario, METHODS, runs=1, store=store)
    assert store.count(key) == 2
    again = evaluate(tiny_scenario, METHODS, runs=1, store=store, fresh=True)
    assert again.resumed_runs == 0
    assert store.count(key) == 1
    with pytest.raises(ValueError, match="exclude"):
        evaluate(tiny_scenario, METHODS, runs=1, store=store, fresh=True, resume=True)


def test_cli_evaluate_resume(tmp_path, write_yaml):
    path = write_yaml(tmp_path, tiny_scenario_dict())
    output = tmp_path / "out"
    common = ["evaluate", str(path), "-o", str(output), "--runs", "3", "--methods", ",".join(METHODS)]
    first = CliRunner().invoke(app, [*common, "--workers", "2", "--quiet", "--no-figures"])
    assert first.exit_code == 0, first.output
    metrics = (output / "metrics.json").read_text()
    assert len(list((output / "run-store").glob("*/run-*.npz"))) == 3
    second = CliRunner().invoke(app, [*common, "--workers", "1", "--quiet", "--no-figures", "--resume"])
    assert second.exit_code == 0, second.output
    assert "resumed: 3 run(s)" in second.output
    assert (output / "metrics.json").read_text() == metrics


# --- workers die with the evaluation -----------------------------------------------------------------------


def _descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (its children, theirs, ...), read from /proc or psutil."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        try:
            return {p.pid for p in psutil.Process(pid).children(recursive=True)}
        except psutil.NoSuchProcess:
            return set()
    parents: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = set(), [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def _alive(pid: int) -> bool:
    """A process that exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process tree from /proc")
def test_workers_exit_when_the_evaluation_is_killed(tmp_path, write_yaml):
    """SIGKILL to the sdftrack process alone: its fork server, resource tracker and workers follow."""
    data = tiny_scenario_dict()
    data["duration_s"] = 100  # long enough runs that the kill lands mid-evaluation
    path = write_yaml(tmp_path, data)
    command = [sys.executable, "-m", "sdftrack.cli", "evaluate", str(path), "-o", str(tmp_path / "out")]
    command += ["--runs", "40", "--workers", "2", "--methods", ",".join(METHODS), "--quiet", "--no-figures"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        # The fork server, the resource tracker and two workers (children of the fork server).
        while len(_descendants(process.pid)) < 4 and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        children = _descendants(process.pid)
        assert process.poll() is None, "the evaluation finished before it could be killed"
        assert len(children) >= 4, children
    finally:
        process.kill()  # SIGKILL to the main process only: nothing can clean up in it
        process.wait(timeout=30)
    deadline = time.monotonic() + 10
    while any(_alive(pid) for pid in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [pid for pid in children if _alive(pid)]
    for pid in left:  # do not leave them running if the test fails
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    assert not left, f"still running 10 s after the evaluation was killed: {left}"
