"""Where ``sdftrack track`` spends its CPU time, by stage (docs/performance.md, "Profile of track").

Usage::

    python docs/scripts/track_profile.py LOG.csv METHOD [--top 25] [--save PROFILE]

Runs the ``track`` command in this process under cProfile with ``time.process_time`` as its
clock (CPU seconds, so other work on the machine distorts it less), on LOG.csv with paper.yaml's
carrier and emitter height, and prints the stage table (cumulative CPU seconds of each stage's
entry point, and its share of the command) and then the ``--top`` functions by own time.
Profiling slows Python calls, so the absolute figures are above those of a plain run; the
shares are what to read.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time
from pathlib import Path

#: (label, file suffix, function name) of each stage's entry point.
STAGES = (
    ("read and check the log", "io/log.py", "read_measurements"),
    ("tracker: feeding and epochs (all below)", "estimate/tracker.py", "add"),
    ("  pipeline step", "estimate/pipeline.py", "step"),
    ("    sensing (power history, LOS/NLOS)", "measure/sensing.py", "observe"),
    ("    windowed bank", "estimate/windowed_bank.py", "step"),
    ("    EKF bank", "ekf/bank.py", "step"),
    ("    mean fusions", "estimate/fusion.py", "step"),
    ("    online factor graph", "graph/__init__.py", "step"),
    ("      the book's new record (FactorBook.add)", "graph/book.py", "add"),
    ("      iSAM2 update (OnlineGraph._update, the factors' callbacks in it)", "graph/online.py", "_update"),
    ("      of which GTSAM's own update", "~", "<built-in method gtsam.gtsam.update>"),
    ("      innovations (OnlineGraph._track_innovations)", "graph/online.py", "_track_innovations"),
    ("      error model's learning (OnlineGraph._learn)", "graph/online.py", "_learn"),
    ("      estimate and its marginal (OnlineGraph.estimate)", "graph/online.py", "estimate"),
    ("      every iSAM2 marginal covariance", "~", "<built-in method gtsam.gtsam.marginalCovariance>"),
    ("  writing estimate rows", "io/estimates.py", "add_epoch"),
    ("batch smoother (finish)", "graph/__init__.py", "finish"),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("log")
    parser.add_argument("method")
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--save", default=None)
    options = parser.parse_args()
    from sdftrack.cli import app  # imports before the clock: the profile is of the command's work

    with tempfile.TemporaryDirectory() as folder:
        args = ["track", options.log, "--carrier-hz", "900e6", "--emitter-altitude-m", "1.5"]
        args += ["--method", options.method, "--quiet", "-o", str(Path(folder) / "estimates.csv")]
        profile = cProfile.Profile(time.process_time)
        start = time.process_time()
        try:
            profile.runcall(app, args, standalone_mode=False)
        finally:
            total_s = time.process_time() - start
    if options.save:
        profile.dump_stats(options.save)
    stats = pstats.Stats(profile)
    cumulative: dict[str, float] = {}
    for (filename, _, name), (_, _, _, cumtime, _) in stats.stats.items():
        for label, suffix, function in STAGES:
            if filename.endswith(suffix) and name == function:
                cumulative[label] = cumulative.get(label, 0.0) + cumtime
    print(f"`track --method {options.method}` on {options.log}: {total_s:.1f} s CPU under the profiler")
    print("| stage | CPU [s] | share |")
    print("|---|---:|---:|")
    for label, _, _ in STAGES:
        if label in cumulative:
            print(f"| {label} | {cumulative[label]:.2f} | {cumulative[label] / total_s:.0%} |")
    print()
    stats.sort_stats("tottime").print_stats(options.top)


if __name__ == "__main__":
    main()
