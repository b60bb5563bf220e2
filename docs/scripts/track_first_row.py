"""Seconds from starting ``sdftrack track`` until its first estimate row is on disk (docs/performance.md).

Usage: ``python docs/scripts/track_first_row.py LOG.csv METHOD [SDFTRACK]``. Starts the command on LOG.csv
(paper.yaml's carrier and emitter height), polls the output file every 10 ms, prints the wall time to the
first row (and the CPU time the process had used by then, from /proc: on a loaded machine the wall time
is mostly waiting for a core), and
stops the run (SIGKILL: what it leaves is a valid prefix). Then times the same inside one process from the
start of tracking, with the imports done and the log read first.
"""

from __future__ import annotations

import importlib
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def cpu_s(pid: int) -> float:
    """User + system CPU time of a running process so far [s] (from /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def from_process_start(log: str, method: str, command: str, output: Path) -> tuple[float, float]:
    """Wall and CPU seconds from starting the command until its first estimate row is on disk."""
    start = time.monotonic()
    args = [command, "track", log, "--carrier-hz", "900e6", "--emitter-altitude-m", "1.5", "--method", method]
    process = subprocess.Popen([*args, "-o", str(output)], stderr=subprocess.DEVNULL)
    try:
        while process.poll() is None:
            if output.exists() and output.read_bytes().count(b"\n") >= 2:
                return time.monotonic() - start, cpu_s(process.pid)
            time.sleep(0.01)
        raise SystemExit("the run ended before writing a row")
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGKILL)
        process.wait()


def from_tracking_start(log: str, method: str, output: Path) -> tuple[float, float]:
    for module in ("sdftrack.estimate.ekf", "sdftrack.estimate.graph"):  # imported before the clock starts
        importlib.import_module(module)
    from sdftrack.estimate.tracker import Tracker
    from sdftrack.io.estimates import EstimateStream
    from sdftrack.io.log import read_measurements
    from sdftrack.methods import validate_methods

    start = time.monotonic()
    measurements = read_measurements(log).measurements
    read_s = time.monotonic() - start
    start = time.monotonic()
    with EstimateStream(output) as writer:
        tracker = Tracker(
            900e6, methods=validate_methods([m.strip() for m in method.split(",")]), emitter_altitude_m=1.5,
            on_epoch=writer.add_epoch, keep_history=False,
        )  # fmt: skip
        for _, rows in measurements.epochs():
            tracker.add(rows)
            if writer.rows_written:
                break
    return read_s, time.monotonic() - start


def main() -> None:
    log, method = sys.argv[1], sys.argv[2]
    command = sys.argv[3] if len(sys.argv) > 3 else "sdftrack"
    with tempfile.TemporaryDirectory() as folder:
        output = Path(folder) / "estimates.csv"
        wall_s, used_s = from_process_start(log, method, command, output)
        print(f"{method}: first row {wall_s:.2f} s after the process started ({used_s:.2f} s of its CPU)")
        os.unlink(output)
        read_s, first_s = from_tracking_start(log, method, output)
        print(f"{method}: log read in {read_s:.2f} s; first row {first_s:.2f} s after tracking started")
    print(f"load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
