"""The online graph over scenarios/paper.yaml run 0, N times in one process: for a whole-process before/after timing.

Usage::

    python docs/scripts/online_fusion_cpu.py [N]

Run from a checkout's root (it reads ``tests/benchmarks/test_graph_benchmark.py``'s ``online_run`` there, and
imports the ``sdftrack`` of the current directory). The set-up (simulating the run, recording the upstream stages
the graph reads) is in the process too, once; the N online runs (default 4) are what differs between builds. Time
two checkouts against each other with ``farm-bench`` (docs/graph.md, Session 13, "Cost").
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path.cwd() / "tests" / "benchmarks"))
from test_graph_benchmark import PAPER, online_run

from sdftrack.estimate.pipeline import stage_inputs
from sdftrack.evaluate.runner import tracking_context
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import simulate


def main(repeats: int) -> None:
    scenario = load_scenario(PAPER)
    context = tracking_context(scenario)
    inputs = stage_inputs(simulate(scenario, 0).measurements, context, "graph")
    for _ in range(repeats):
        online_run(context, inputs)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 4)
