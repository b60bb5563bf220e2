"""The graph stage alone on recorded inputs: a plain loop to count instructions, and finish()'s memory by step.

Usage::

    python docs/scripts/graph_at_scale.py record --duration-s 3600 --inputs /tmp/inputs3600.pkl
    valgrind --tool=cachegrind --cache-sim=no python docs/scripts/graph_cost.py loop /tmp/inputs3600.pkl
    python docs/scripts/graph_cost.py memory /tmp/inputs14400.pkl

``loop`` runs ``GraphFusion.step`` over every recorded epoch and then ``finish()``, printing nothing but the
CPU time, so that valgrind's instruction count is of the graph (plus the imports and the inputs' loading,
the same for any build). ``memory`` runs the same, then prints the process's RSS and its high-water mark
(``VmHWM``, reset after the online pass) after each Levenberg-Marquardt solve, after ``gtsam.Marginals`` and
at the end of ``finish()`` (docs/performance.md, "Session 7"). With ``PYTHONPATH`` set to another build's
tree it measures that build.
"""

from __future__ import annotations

import argparse
import gc
import pickle
import time
from pathlib import Path


def status_mb(field: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def report(stage: str) -> None:
    print(f"{stage}: RSS {status_mb('VmRSS'):.1f} MB, peak {status_mb('VmHWM'):.1f} MB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("mode", choices=["loop", "memory"])
    parser.add_argument("inputs", type=Path)
    options = parser.parse_args()
    import gtsam

    from sdftrack.estimate.graph import GraphFusion, batch

    context, recorded = pickle.loads(options.inputs.read_bytes())
    fusion = GraphFusion(context)
    start = time.process_time()
    for epoch in recorded:
        fusion.step(epoch)
    if options.mode == "memory":
        gc.collect()
        report("after the online pass")
        Path("/proc/self/clear_refs").write_text("5")  # resets VmHWM to the current RSS
        solve, marginals = batch._solve, gtsam.Marginals

        def reported_solve(*args):
            solved = solve(*args)
            report("after a Levenberg-Marquardt solve")
            return solved

        class ReportedMarginals:
            def __init__(self, *args):
                self._marginals = marginals(*args)
                report("after gtsam.Marginals")

            def marginalCovariance(self, key):  # noqa: N802 (GTSAM's name)
                return self._marginals.marginalCovariance(key)

        class GtsamWithReportedMarginals:
            Marginals = ReportedMarginals

            def __getattr__(self, name):
                return getattr(gtsam, name)

        batch._solve = reported_solve
        batch.gtsam = GtsamWithReportedMarginals()
    fusion.finish()
    if options.mode == "memory":
        report("end of finish()")
    print(f"cpu {time.process_time() - start:.2f} s")


if __name__ == "__main__":
    main()
