"""Open loop against closed-loop guidance on a scenario (default ``scenarios/city.yaml``), same seeds.

Runs the scenario twice, with ``guidance.enabled`` off (every UAV flies its search loop, the
founding paper's open loop) and on (the UAVs steered from the fused estimate), over the same
Monte Carlo runs (run i uses the i-th seed spawned from the scenario seed in both), and prints the
time-averaged error of the fused methods, the LOS share and the UAVs' mean range to the emitter.

Usage::

    /tmp/venv/bin/python docs/scripts/city_open_vs_closed.py [SCENARIO.yaml] [--runs N]
        [--methods windowed,arithmetic,weighted] [--duration-s T] [--seed S] [--workers W]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from sdftrack.evaluate.results import EvaluationResult
from sdftrack.evaluate.runner import evaluate
from sdftrack.scenario.load import load_scenario
from sdftrack.types import Propagation

#: Fused methods reported, in this order, when they were run.
FUSED = ("arithmetic", "weighted", "arithmetic_ekf", "weighted_ekf", "graph", "smoother")


def run_shares(result: EvaluationResult) -> tuple[float, float]:
    """LOS share of the rays and mean horizontal UAV-emitter range [m] of run 0."""
    truth = result.example[0].truth
    states = np.concatenate(list(truth.propagation.values()))
    ranges = [np.linalg.norm(p[:, :2] - truth.emitter_position_m[:, :2], axis=1) for p in truth.uav_position_m.values()]
    return float(np.mean(states == Propagation.LOS)), float(np.mean(ranges))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", nargs="?", default=str(Path(__file__).parents[2] / "scenarios" / "city.yaml"))
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--methods", default="windowed,arithmetic,weighted")
    parser.add_argument("--duration-s", type=float, default=None, help="Shorten the scenario to this [s].")
    parser.add_argument("--seed", type=int, default=None, help="Seed (default: the scenario's).")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()

    scenario = load_scenario(args.scenario)
    if args.duration_s is not None:
        scenario = scenario.model_copy(update={"duration_s": args.duration_s})
    if args.seed is not None:
        scenario = scenario.model_copy(update={"seed": args.seed})
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    guidance = scenario.guidance
    open_loop = scenario.model_copy(update={"guidance": guidance.model_copy(update={"enabled": False})})
    closed_loop = scenario.model_copy(update={"guidance": guidance.model_copy(update={"enabled": True})})

    started = time.perf_counter()
    results = {
        "open loop": evaluate(open_loop, methods, runs=args.runs, workers=args.workers),
        "closed loop": evaluate(closed_loop, methods, runs=args.runs, workers=args.workers),
    }
    print(f"{scenario.name}: {args.runs} runs of {scenario.duration_s:g} s, seed {scenario.seed}, methods {methods}")
    header = f"{'':12s}" + "".join(f"{m:>16s}" for m in FUSED if m in results["open loop"].track_names)
    print(header + f"{'LOS share':>12s}{'mean range':>12s}")
    for label, result in results.items():
        summary = result.summary()["methods"]
        cells = "".join(
            f"{summary[m]['mean_error_m']:9.1f} ({summary[m]['rmse_m']:4.0f})" for m in FUSED if m in summary
        )
        los, range_m = run_shares(result)
        print(f"{label:12s}{cells}{los:12.2f}{range_m:10.0f} m")
    print("cells: time-averaged error over runs and epochs [m] (RMSE [m]); LOS share, mean range: run 0")
    print(f"elapsed {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
