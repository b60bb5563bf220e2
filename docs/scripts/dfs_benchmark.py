"""Speed and memory of ``sdftrack dfs`` on one UAV's recording at 1 MS/s.

    python docs/scripts/dfs_benchmark.py [--seconds 60] [--rate-hz 1e6] [--folder /tmp/dfs-bench]

Writes a complex float32 recording (a carrier with a slow Doppler ramp in white
noise) and a 10 Hz tlog, then times :func:`sdftrack.measure.recording.extract_dfs`
on it in this process and prints the real-time factor and the peak resident memory
(``ru_maxrss``, which includes the Python interpreter and the libraries).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import resource
import time
from pathlib import Path

import numpy as np

from sdftrack.measure.recording import UavRecording, extract_dfs
from sdftrack.simulate.sigmf_writer import write_flight_tlog

START = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
CARRIER_HZ = 900e6
OFFSET_HZ = 100e3


def write_inputs(folder: Path, seconds: float, rate_hz: float) -> tuple[Path, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    meta, data = folder / "bench.sigmf-meta", folder / "bench.sigmf-data"
    rng = np.random.default_rng(1)
    chunk = int(rate_hz)  # one second at a time
    with data.open("wb") as handle:
        for second in range(int(seconds)):
            n = second * chunk + np.arange(chunk)
            doppler = 50.0 + 0.2 * n / rate_hz
            phase = 2 * np.pi * ((OFFSET_HZ + doppler) * n / rate_hz)
            noise = (rng.standard_normal(chunk) + 1j * rng.standard_normal(chunk)) * 0.05
            handle.write((np.exp(1j * phase) * 0.01 + noise).astype("<c8").tobytes())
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rate-hz", type=float, default=1e6)
    parser.add_argument("--folder", type=Path, default=Path("/tmp/dfs-bench"))
    args = parser.parse_args()
    meta, tlog = write_inputs(args.folder, args.seconds, args.rate_hz)
    before_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    # First call cold (imports, metadata validation, the file read from disk), then again warm.
    for label in ("cold", "warm"):
        start = time.perf_counter()
        process_start = time.process_time()
        result = extract_dfs([UavRecording("U1", meta, tlog)], CARRIER_HZ)
        elapsed, cpu = time.perf_counter() - start, time.process_time() - process_start
        peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"{label}: {len(result.measurements)} intervals of {args.seconds:g} s at {args.rate_hz:g} S/s in "
              f"{elapsed:.2f} s wall ({args.seconds / elapsed:.1f}x real time), {cpu:.2f} s CPU "
              f"({args.seconds / cpu:.1f}x); peak RSS {peak_mb:.0f} MB (before dfs {before_mb:.0f} MB); "
              f"median DFS {np.median(result.measurements.doppler_hz):.2f} Hz")  # fmt: skip


if __name__ == "__main__":
    main()
