"""Where the CPU goes before ``track``'s first estimate row, after the imports (docs/performance.md).

Usage: ``python docs/scripts/first_row_profile.py LOG.csv METHOD [--top 30]``. Imports the EKF and graph
packages, reads LOG.csv, then under cProfile (``time.process_time`` clock) feeds a :class:`Tracker` writing
to an :class:`EstimateStream` epoch by epoch until the first row is written, and prints the epochs fed,
the CPU seconds and the ``--top`` functions by cumulative time.
"""

from __future__ import annotations

import argparse
import cProfile
import importlib
import pstats
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("log")
    parser.add_argument("method")
    parser.add_argument("--top", type=int, default=30)
    options = parser.parse_args()
    for module in ("sdftrack.estimate.ekf", "sdftrack.estimate.graph"):
        importlib.import_module(module)
    from sdftrack.estimate.tracker import Tracker
    from sdftrack.io.estimates import EstimateStream
    from sdftrack.io.log import read_measurements
    from sdftrack.methods import validate_methods

    measurements = read_measurements(options.log).measurements
    methods = validate_methods([m.strip() for m in options.method.split(",")])
    fed = 0

    def run(output: Path) -> None:
        nonlocal fed
        with EstimateStream(output) as writer:
            tracker = Tracker(900e6, methods=methods, emitter_altitude_m=1.5, on_epoch=writer.add_epoch)
            for _, rows in measurements.epochs():
                tracker.add(rows)
                fed += 1
                if writer.rows_written:
                    break

    profile = cProfile.Profile(time.process_time)
    start = time.process_time()
    with tempfile.TemporaryDirectory() as folder:
        profile.runcall(run, Path(folder) / "estimates.csv")
    print(f"{fed} epochs fed until the first row; {time.process_time() - start:.2f} s CPU under the profiler")
    pstats.Stats(profile).sort_stats("cumtime").print_stats(options.top)


if __name__ == "__main__":
    main()
