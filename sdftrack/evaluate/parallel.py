"""Where the Monte Carlo runs execute: in this process, on a local process pool, or on a Dask cluster.

Every executor answers one verb, :meth:`Executor.map_unordered`: call a function on
each task and yield ``(task index, result)`` as results arrive, in whatever order
they finish. The tasks are independent (a run is a pure function of its task), so
the order does not change any result.

A worker that dies (killed, out of memory, a crash in native code) does not lose its
runs silently: the runs that were in flight on it are executed again, on a fresh
pool or another Dask worker, and reported through ``on_retry``; a run that loses its
worker ``max_attempts`` times raises :class:`WorkerLostError`. An ordinary exception
raised by the function is not retried (it would only happen again): it propagates.

Dask is optional (``pip install sdftrack[dask]``) and imported only by
:class:`DaskExecutor`.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

#: Times a task may be started before a worker death on it is fatal [-].
DEFAULT_MAX_ATTEMPTS = 3

#: Modules the fork server imports once, so pool workers start warm.
_PRELOAD = ["sdftrack.evaluate.runner", "sdftrack.estimate.pipeline"]


@dataclass(frozen=True)
class Retry:
    """Tasks started again because their worker died.

    Attributes
    ----------
    tasks : tuple[int, ...]
        Indices (into the task sequence) of the tasks that were in flight.
    attempt : int
        The attempt now starting (2 = first retry).
    reason : str
        What was observed.
    """

    tasks: tuple[int, ...]
    attempt: int
    reason: str


RetryCallback = Callable[[Retry], None]


class WorkerLostError(RuntimeError):
    """Tasks whose worker died on every one of their attempts.

    Attributes
    ----------
    tasks : tuple[int, ...]
        Indices of the tasks given up on.
    """

    def __init__(self, tasks: Sequence[int], attempts: int, reason: str) -> None:
        self.tasks = tuple(tasks)
        super().__init__(f"task(s) {list(self.tasks)} lost their worker {attempts} times ({reason}); giving up")


class DaskUnavailableError(ImportError):
    """``dask.distributed`` is not installed."""


class SchedulerConnectionError(ConnectionError):
    """The Dask scheduler cannot be reached."""


class Executor(Protocol):
    """Runs a function over independent tasks."""

    def map_unordered(
        self, function: Callable[[Any], Any], tasks: Sequence[Any], on_retry: RetryCallback | None = None
    ) -> Iterator[tuple[int, Any]]:
        """Yield ``(index, function(tasks[index]))`` for every task, as each finishes."""
        ...


def available_cores() -> int:
    """CPU cores this process may run on [-]."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class SerialExecutor:
    """Every task in this process, one after the other (no crash recovery: a crash ends the process)."""

    workers = 1

    def map_unordered(
        self, function: Callable[[Any], Any], tasks: Sequence[Any], on_retry: RetryCallback | None = None
    ) -> Iterator[tuple[int, Any]]:
        for index, task in enumerate(tasks):
            yield index, function(task)


#: How often a worker checks that the process that started its pool is alive [s].
_PARENT_POLL_S = 0.5
_PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>


def _process_start_ticks(pid: int) -> str | None:
    """Start time of a live, non-zombie process (Linux /proc), else None; ``""`` where /proc is absent."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return None if Path("/proc/self/stat").exists() else ""
    except OSError:
        return ""
    # fields[0] is the state, fields[19] the start time in clock ticks (proc(5), counted after the name).
    return None if fields[0] in ("Z", "X") else fields[19]


def _owner_alive(pid: int, start_ticks: str | None) -> bool:
    """Whether the process ``pid`` that started at ``start_ticks`` still runs (a reused pid does not count)."""
    ticks = _process_start_ticks(pid)
    if ticks == "" or start_ticks == "":
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True
    return ticks is not None and ticks == start_ticks


def _watch_owner(owner_pid: int, start_ticks: str | None, parent_pid: int) -> None:
    while _owner_alive(owner_pid, start_ticks) and os.getppid() == parent_pid:
        time.sleep(_PARENT_POLL_S)
    # The evaluation that started this pool is gone (killed, even with SIGKILL): nobody will
    # read this worker's results, so end at once rather than wait on the task queue forever.
    os._exit(1)


def _die_with_parent() -> None:
    """Ask Linux to kill this process when its parent (the fork server or the owner) dies."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)


def _prepare_worker(owner_pid: int, owner_start_ticks: str | None) -> None:
    """Initialiser of every pool worker: ignore Ctrl-C, and exit when the owning process dies.

    A worker's parent is the fork server, which outlives a killed owner (its workers hold it
    alive), so the parent-death signal alone would not fire: a watchdog thread also polls
    the owner itself.
    """
    # Ctrl-C is the parent's to handle: it stops the pool. Workers ignore it, so they
    # do not print a traceback each.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent_pid = os.getppid()
    _die_with_parent()
    if not _owner_alive(owner_pid, owner_start_ticks) or os.getppid() != parent_pid:
        os._exit(1)
    threading.Thread(
        target=_watch_owner, args=(owner_pid, owner_start_ticks, parent_pid), name="owner-watchdog", daemon=True
    ).start()


def _pool_context() -> multiprocessing.context.BaseContext:
    # A fork server forks workers from a clean single-threaded process: safe while this
    # process runs threads (the progress bar's, Dask's), and workers start with the
    # modules already imported. Elsewhere (macOS, Windows) spawn is the safe choice.
    if sys.platform.startswith("linux"):
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(_PRELOAD)
        return context
    return multiprocessing.get_context("spawn")


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a pool at once: cancel what has not started and end the running workers."""
    pool.shutdown(wait=False, cancel_futures=True)
    # ProcessPoolExecutor has no public way to end running workers before Python 3.14.
    processes = getattr(pool, "_processes", None) or {}
    for process in list(processes.values()):
        with contextlib.suppress(Exception):
            process.terminate()
    for process in list(processes.values()):
        with contextlib.suppress(Exception):
            process.join(timeout=5)


class ProcessExecutor:
    """A local pool of worker processes; a pool broken by a dying worker is replaced.

    At most ``workers`` tasks are in flight at a time, so when a worker dies the runs
    it may have been running are known (at most ``workers`` of them) and only those
    are charged an attempt.

    Parameters
    ----------
    workers : int
        Worker processes [-].
    max_attempts : int
        Starts of a task before a worker death on it is fatal [-].
    """

    def __init__(self, workers: int, max_attempts: int = DEFAULT_MAX_ATTEMPTS) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        if max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {max_attempts}")
        self.workers = workers
        self.max_attempts = max_attempts

    def map_unordered(
        self, function: Callable[[Any], Any], tasks: Sequence[Any], on_retry: RetryCallback | None = None
    ) -> Iterator[tuple[int, Any]]:
        if not tasks:
            return
        pending = deque(range(len(tasks)))
        attempts = [0] * len(tasks)
        workers = min(self.workers, len(tasks))
        context = _pool_context()
        answered = False
        while pending:
            owner = (os.getpid(), _process_start_ticks(os.getpid()))
            pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_prepare_worker, initargs=owner)
            in_flight: dict[Future, int] = {}
            lost: list[int] = []
            completed = False
            try:
                while pending or in_flight:
                    while pending and len(in_flight) < workers and not lost:
                        index = pending.popleft()
                        attempts[index] += 1
                        in_flight[pool.submit(function, tasks[index])] = index
                    if not in_flight:
                        break
                    done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
                    for future in done:
                        index = in_flight.pop(future)
                        try:
                            result = future.result()
                        except BrokenProcessPool:
                            lost.append(index)
                            continue
                        answered = True
                        yield index, result
                completed = not lost
            finally:
                if completed:
                    pool.shutdown(wait=True)
                else:
                    _stop_pool(pool)
            if lost:
                lost.sort()
                reason = "a worker process died (BrokenProcessPool)"
                exhausted = [i for i in lost if attempts[i] >= self.max_attempts]
                if exhausted:
                    if not answered:
                        # Workers that never answer once are usually a script without a main guard.
                        reason += "; no task ever finished: a script must guard its entry point with "
                        reason += "`if __name__ == '__main__':` to use worker processes"
                    raise WorkerLostError(exhausted, self.max_attempts, reason)
                if on_retry:
                    on_retry(Retry(tuple(lost), max(attempts[i] for i in lost) + 1, reason))
                pending.extendleft(reversed(lost))


def local_executor(workers: int, max_attempts: int = DEFAULT_MAX_ATTEMPTS) -> SerialExecutor | ProcessExecutor:
    """In this process for one worker, else a :class:`ProcessExecutor` of ``workers`` processes."""
    return SerialExecutor() if workers <= 1 else ProcessExecutor(workers, max_attempts)


def _distributed():
    try:
        import distributed
    except ImportError:
        raise DaskUnavailableError(
            "running on a Dask cluster needs dask.distributed: pip install 'sdftrack[dask]'"
        ) from None
    return distributed


class DaskExecutor:
    """The tasks on a Dask distributed cluster (``dask.distributed.Client(address)``).

    Every worker needs sdftrack installed (the same version). Each task is one future;
    a task whose worker dies is rescheduled by Dask itself up to the scheduler's
    ``distributed.scheduler.allowed-failures``, after which it fails with
    ``KilledWorker``: that is retried here up to ``max_attempts`` and reported.

    Parameters
    ----------
    address : str
        Scheduler address, e.g. ``tcp://10.0.0.5:8786``.
    max_attempts : int
        Submissions of a task before ``KilledWorker`` is fatal [-].
    connect_timeout_s : float
        How long to try to reach the scheduler [s].
    """

    def __init__(self, address: str, max_attempts: int = DEFAULT_MAX_ATTEMPTS, connect_timeout_s: float = 10.0):
        _distributed()  # fail early, with the install hint, when Dask is missing
        self.address = address
        self.max_attempts = max_attempts
        self.connect_timeout_s = connect_timeout_s

    def map_unordered(
        self, function: Callable[[Any], Any], tasks: Sequence[Any], on_retry: RetryCallback | None = None
    ) -> Iterator[tuple[int, Any]]:
        if not tasks:
            return
        distributed = _distributed()
        try:
            client = distributed.Client(self.address, timeout=self.connect_timeout_s, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as error:
            raise SchedulerConnectionError(f"cannot reach the Dask scheduler at {self.address}: {error}") from None
        token = uuid.uuid4().hex[:8]
        attempts = [0] * len(tasks)

        def submit(index: int) -> Any:
            attempts[index] += 1
            name = getattr(tasks[index], "name", str(index))
            key = f"sdftrack-{name}-{token}-{attempts[index]}"
            return client.submit(function, tasks[index], key=key, pure=False)

        try:
            futures = {submit(index): index for index in range(len(tasks))}
            arrivals = distributed.as_completed(list(futures), loop=client.loop)
            for future in arrivals:
                index = futures.pop(future)
                try:
                    result = future.result()
                except distributed.KilledWorker as error:
                    reason = f"the Dask worker died ({type(error).__name__})"
                    if attempts[index] >= self.max_attempts:
                        raise WorkerLostError([index], attempts[index], reason) from None
                    if on_retry:
                        on_retry(Retry((index,), attempts[index] + 1, reason))
                    again = submit(index)
                    futures[again] = index
                    arrivals.add(again)
                    continue
                future.release()
                yield index, result
        finally:
            for future in list(futures):
                future.cancel()
            client.close()


def make_executor(
    workers: int | None = None, scheduler: str | None = None, max_attempts: int = DEFAULT_MAX_ATTEMPTS
) -> SerialExecutor | ProcessExecutor | DaskExecutor:
    """The executor for the command-line options.

    Parameters
    ----------
    workers : int, optional
        Local worker processes (default: every available core).
    scheduler : str, optional
        Dask scheduler address; when given, the runs execute on that cluster.
    max_attempts : int
        Starts of a run before a worker death on it is fatal [-].
    """
    if scheduler is not None:
        return DaskExecutor(scheduler, max_attempts)
    return local_executor(available_cores() if workers is None else workers, max_attempts)
