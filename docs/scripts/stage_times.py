"""CPU time of one Monte Carlo run of a scenario, split by stage (docs/performance.md).

Simulates a few runs, then times each estimator stage on the same measurements: a
stage's time is the difference between running it with the stages it needs and
running those alone (the windowed bank feeds everything; the graph needs the EKF
and the mean fusions for its start). Prints a markdown table of the fastest of the
runs, in CPU seconds (``time.process_time``, which other processes on the machine
affect much less than wall time).

Run::

    .venv/bin/python docs/scripts/stage_times.py                 # scenarios/paper.yaml, runs 1-3
    .venv/bin/python docs/scripts/stage_times.py --scenario scenarios/paper.yaml --runs 1 2 3 4
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from sdftrack.estimate.pipeline import run_methods
from sdftrack.evaluate.runner import evaluate_run, score_run, tracking_context
from sdftrack.methods import METHODS
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import Geometry, simulate

ROOT = Path(__file__).resolve().parents[2]

#: Cumulative method sets: each row adds a stage to the one above.
LADDER = (
    ("windowed SDF (5 UAVs) + sensing", ["windowed"]),
    ("+ arithmetic and weighted means", ["windowed", "arithmetic", "weighted"]),
    ("+ EKF bank and its means", ["windowed", "arithmetic", "weighted", "ekf", "arithmetic_ekf", "weighted_ekf"]),
    ("+ online factor graph", [m for m in METHODS if m != "smoother"]),
    ("+ batch smoother", list(METHODS)),
)


def cpu_s(function) -> tuple[float, object]:
    start = time.process_time()
    result = function()
    return time.process_time() - start, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper.yaml")
    parser.add_argument("--runs", type=int, nargs="+", default=[1, 2, 3])
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    context = tracking_context(scenario)
    geometry = Geometry(scenario)
    simulations = {run: simulate(scenario, run, geometry) for run in args.runs}
    run_methods(simulations[args.runs[0]].measurements, context, "all")  # imports and caches, untimed

    simulate_s = min(cpu_s(lambda r=run: simulate(scenario, r, geometry))[0] for run in args.runs)
    rows = []
    previous = 0.0
    for label, methods in LADDER:
        best = min(
            cpu_s(lambda s=s, m=methods: run_methods(s.measurements, context, m))[0] for s in simulations.values()
        )
        rows.append((label, best, best - previous))
        previous = best
    tracking = {run: run_methods(s.measurements, context, "all") for run, s in simulations.items()}
    score_s = min(cpu_s(lambda r=run: score_run(r, simulations[r], tracking[r], context))[0] for run in args.runs)
    whole_s = min(cpu_s(lambda r=run: evaluate_run(scenario, r, METHODS, geometry))[0] for run in args.runs)

    print(f"`{args.scenario.name}`, runs {args.runs}, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("(CPU seconds, fastest run)\n")
    print("| stage | cumulative [s] | this stage [s] |")
    print("|---|---:|---:|")
    print(f"| simulate (truth, propagation, DFS) | | {simulate_s:.2f} |")
    for label, cumulative, own in rows:
        print(f"| {label} | {cumulative:.2f} | {own:.2f} |")
    print(f"| score (errors, calibration, PCRLB) | | {score_s:.2f} |")
    print(f"| **whole run** (`evaluate_run`: all of the above) | | **{whole_s:.2f}** |")


if __name__ == "__main__":
    main()
