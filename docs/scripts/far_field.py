"""The far field's two targets of issue #14: estimates from the first minute, and the end against the bound.

Usage::

    python docs/scripts/far_field.py scenarios/suite/t07-farfield-4uav.yaml [--runs 2] [--workers 1]

Prints, over runs 0..N-1: the time of the graph's first estimate in each run; the share of epochs
after the first minute with a graph estimate; and, at the last epoch, the RMS over the runs of the
online graph's and the smoother's position errors against the PCRLB's RMS there (the bound given
all the data of the run) [m]. The check-half far field (c07) is run by the lead only (docs/suite.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sdftrack.evaluate.runner import evaluate
from sdftrack.scenario.load import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario")
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    scenario = load_scenario(Path(args.scenario))
    result = evaluate(scenario, ["graph", "smoother"], runs=args.runs, workers=args.workers)
    time_s = result.time_s
    graph = result.errors("graph")  # (runs, K)
    smoother = result.errors("smoother")
    bound_end = float(result.bound_m[-1])  # RMS over the runs, at the last epoch
    first = [float(time_s[np.flatnonzero(np.isfinite(row))[0]]) if np.isfinite(row).any() else np.nan for row in graph]
    after_minute = time_s >= time_s[0] + 60.0
    covered = float(np.mean(np.isfinite(graph[:, after_minute])))
    graph_end = float(np.sqrt(np.nanmean(np.square(graph[:, -1]))))
    smoother_end = float(np.sqrt(np.nanmean(np.square(smoother[:, -1]))))
    print(f"{scenario.name}, runs 0-{args.runs - 1}")
    print(f"first graph estimate [s]: {', '.join(f'{t:.1f}' for t in first)}")
    print(f"epochs after the first minute with a graph estimate: {covered:.1%}")
    print(
        f"last epoch: bound RMS {bound_end:.1f} m; graph RMS {graph_end:.1f} m ({graph_end / bound_end:.2f}x); "
        f"smoother RMS {smoother_end:.1f} m ({smoother_end / bound_end:.2f}x)"
    )


if __name__ == "__main__":
    main()
