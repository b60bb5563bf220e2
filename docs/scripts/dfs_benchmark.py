"""Speed and memory of ``sdftrack dfs`` on one UAV's recording at 1 MS/s (default 10 minutes, 4.8 GB).

    python docs/scripts/dfs_benchmark.py [--seconds 600] [--rate-hz 1e6] [--folder /tmp/dfs-bench] [--keep]

Writes a complex float32 recording (a carrier with a slow Doppler ramp in white
noise), streamed to disk one second at a time, and a 10 Hz tlog; then runs the
command ``sdftrack dfs`` on it as a child process and reports the child's wall
time, CPU time (user + system) and peak resident memory (``ru_maxrss`` of
``getrusage(RUSAGE_CHILDREN)``, the whole process: interpreter, libraries and
data). The load average before and after is printed, since the machine may be
shared. The recording is deleted afterwards unless ``--keep``.

The file was just written, so it is read from the page cache if the machine has
the memory for it (the script says how much was free); a recording fresh from an
SD card is read at the disk's speed instead.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from sdftrack.simulate.sigmf_writer import write_flight_tlog

START = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
CARRIER_HZ = 900e6
OFFSET_HZ = 100e3


def write_inputs(folder: Path, seconds: int, rate_hz: float) -> tuple[Path, Path]:
    """The recording (one second of samples in memory at a time) and its tlog."""
    folder.mkdir(parents=True, exist_ok=True)
    meta, data = folder / "bench.sigmf-meta", folder / "bench.sigmf-data"
    rng = np.random.default_rng(1)
    chunk = int(rate_hz)
    # Eight seconds of noise, used in turn (drawing 1 M normals a second would make writing the slow part).
    noises = rng.standard_normal((8, chunk, 2), np.float32).view(np.complex64)[..., 0] * np.float32(0.05)
    with data.open("wb") as handle:
        for second in range(seconds):
            n = second * chunk + np.arange(chunk)
            doppler = 50.0 + 0.2 * n / rate_hz
            cycles = (OFFSET_HZ + doppler) * n / rate_hz
            carrier = np.exp(2j * np.pi * (cycles - np.floor(cycles))).astype(np.complex64)
            handle.write((carrier * np.float32(0.01) + noises[second % 8]).astype("<c8").tobytes())
    meta.write_text(json.dumps({
        "global": {"core:datatype": "cf32_le", "core:sample_rate": rate_hz, "core:version": "1.2.0"},
        "captures": [{"core:sample_start": 0, "core:frequency": CARRIER_HZ - OFFSET_HZ,
                      "core:datetime": START.strftime("%Y-%m-%dT%H:%M:%SZ")}],
        "annotations": [],
    }))  # fmt: skip
    times = START.timestamp() + np.arange(0, seconds + 0.05, 0.1)
    k = len(times)
    write_flight_tlog(folder / "bench.tlog", times, np.full(k, 52.23), np.linspace(21.01, 21.02, k),
                      np.full(k, 400.0), np.tile([20.0, 0.0, 0.0], (k, 1)), START.timestamp() - 5)  # fmt: skip
    return meta, folder / "bench.tlog"


def available_memory_gb() -> float:
    with open("/proc/meminfo") as handle:
        for line in handle:
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 2**20
    return float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=600)
    parser.add_argument("--rate-hz", type=float, default=1e6)
    parser.add_argument("--folder", type=Path, default=Path("/tmp/dfs-bench"))
    parser.add_argument("--keep", action="store_true", help="Keep the recording.")
    args = parser.parse_args()
    start = time.perf_counter()
    meta, tlog = write_inputs(args.folder, args.seconds, args.rate_hz)
    size_gb = (args.folder / "bench.sigmf-data").stat().st_size / 1e9
    print(f"wrote {size_gb:.2f} GB in {time.perf_counter() - start:.0f} s; memory available "
          f"{available_memory_gb():.1f} GiB; load average {os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip
    command = [str(Path(sys.executable).with_name("sdftrack")), "dfs", f"--uav=U1,{meta},{tlog}",
               "--carrier-hz", str(CARRIER_HZ), "-o", str(args.folder / "dfs.csv"), "--quiet"]  # fmt: skip
    try:
        start = time.perf_counter()
        subprocess.run(command, check=True)
        wall = time.perf_counter() - start
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = usage.ru_utime + usage.ru_stime
        rows = len((args.folder / "dfs.csv").read_text().splitlines()) - 1
        print(f"sdftrack dfs: {rows} intervals of a {args.seconds} s recording at {args.rate_hz:g} S/s: "
              f"wall {wall:.1f} s ({args.seconds / wall:.1f}x real time), CPU {cpu:.1f} s "
              f"({args.seconds / cpu:.1f}x; user {usage.ru_utime:.1f} s, system {usage.ru_stime:.1f} s), "
              f"peak RSS {usage.ru_maxrss / 1024:.0f} MB; load average after {os.getloadavg()[0]:.1f}")  # fmt: skip
    finally:
        if not args.keep:
            shutil.rmtree(args.folder)


if __name__ == "__main__":
    main()
