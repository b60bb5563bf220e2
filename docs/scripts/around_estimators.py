"""CPU time of the parts of ``sdftrack track`` around the estimators, by stage (docs/performance.md).

Usage::

    python docs/scripts/around_estimators.py LOG.csv METHOD

Runs the ``track`` command in this process under cProfile with ``time.process_time`` as its
clock, on LOG.csv with paper.yaml's carrier and emitter height, and prints the CPU seconds of
sensing, the mean fusions, the pipeline's own work (its step minus the stages and sensing),
the tracker's own work (feeding and splitting epochs, minus the pipeline), reading the log and
writing the estimate rows. The imports (the command's and the stages' the method needs) are
done first and their CPU time reported on its own line, unprofiled. Profiling slows Python
calls, so the absolute figures are above those of a plain run; compare before/after under the
same profiler.
To time an older checkout, run this script with ``PYTHONPATH`` set to its folder.
"""

from __future__ import annotations

import argparse
import cProfile
import importlib
import pstats
import tempfile
import time
from pathlib import Path

#: (label, file suffix, function name) of each part's entry point; cumulative CPU seconds.
PARTS = (
    ("read and check the log", "io/log.py", "read_measurements"),
    ("sensing (PowerSensor.observe)", "measure/sensing.py", "observe"),
    ("mean fusions (MeanFusion.step)", "estimate/fusion.py", "step"),
    ("writing estimate rows (EstimateStream)", "io/estimates.py", "add_epoch"),
    ("  + the smoother's rows and the last flush", "io/estimates.py", "close"),
)
#: The stages' step methods, subtracted from the pipeline's step to leave its own work.
STAGE_STEPS = (
    ("estimate/windowed.py", "step"),
    ("ekf/bank.py", "step"),
    ("graph/__init__.py", "step"),
    ("estimate/fusion.py", "step"),
    ("measure/sensing.py", "observe"),
)


def cumulative(stats: pstats.Stats, suffix: str, function: str) -> float:
    return sum(
        cumtime
        for (filename, _, name), (_, _, _, cumtime, _) in stats.stats.items()
        if filename.endswith(suffix) and name == function
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("log")
    parser.add_argument("method")
    options = parser.parse_args()
    start = time.process_time()
    from sdftrack.cli import app
    from sdftrack.estimate.pipeline import _stages_for
    from sdftrack.methods import validate_methods

    for stage in _stages_for(validate_methods(options.method.split(","))):
        module = {"ekf": "sdftrack.estimate.ekf", "graph": "sdftrack.estimate.graph"}.get(stage.name)
        if module:
            importlib.import_module(module)
    import_s = time.process_time() - start
    with tempfile.TemporaryDirectory() as folder:
        args = ["track", options.log, "--carrier-hz", "900e6", "--emitter-altitude-m", "1.5"]
        args += ["--method", options.method, "--quiet", "-o", str(Path(folder) / "estimates.csv")]
        profile = cProfile.Profile(time.process_time)
        start = time.process_time()
        profile.runcall(app, args, standalone_mode=False)
        total_s = time.process_time() - start
    stats = pstats.Stats(profile)
    step = cumulative(stats, "estimate/pipeline.py", "step")
    stages = sum(cumulative(stats, suffix, name) for suffix, name in STAGE_STEPS)
    writing = cumulative(stats, "io/estimates.py", "add_epoch")  # called from inside Tracker.add
    feeding = cumulative(stats, "estimate/tracker.py", "add") - step - writing
    rows = [(label, cumulative(stats, suffix, name)) for label, suffix, name in PARTS]
    rows.insert(3, ("pipeline's own work (step minus stages and sensing)", step - stages))
    rows.insert(4, ("tracker's own work (add minus the pipeline and the writing)", feeding))
    print(f"`track --method {options.method}` on {options.log}: {total_s:.2f} s CPU under the profiler")
    print(f"imports (cli and the stages' modules, not profiled): {import_s:.2f} s CPU")
    print("| part | CPU [s] |")
    print("|---|---:|")
    for label, seconds in rows:
        print(f"| {label} | {seconds:.2f} |")


if __name__ == "__main__":
    main()
