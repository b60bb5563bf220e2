"""CPU seconds of one signal-mode Monte Carlo run by stage, without a profiler (docs/performance.md).

    python docs/scripts/signal_run_stages.py paper-signal.yaml [--runs 0 2]

A warm-up run first (``--warm-up``, default run 1) (numba caches, lazy imports), then each run of ``--runs``:
``time.process_time`` around the simulation, the signal source's channel samples
(``simulate_samples``), its receiver chain (``receive``) and the estimators
(``run_methods``). cProfile's per-call overhead inflates Python loops of many
small calls, so these are the figures to compare.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from sdftrack.evaluate import runner
from sdftrack.methods import METHODS
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate import signal


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", type=Path)
    parser.add_argument("--runs", type=int, nargs="+", default=[0, 2])
    parser.add_argument("--warm-up", type=int, default=1, help="The run made first, untimed.")
    args = parser.parse_args()
    totals: dict[str, float] = {}

    def timed(module, name: str, label: str) -> None:
        original = getattr(module, name)

        def wrapper(*args, **kwargs):
            start = time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                totals[label] = totals.get(label, 0.0) + time.process_time() - start

        setattr(module, name, wrapper)

    timed(runner, "simulate", "simulate (all)")
    timed(signal, "simulate_samples", "signal: simulate_samples")
    timed(signal, "receive", "signal: receive")
    timed(runner, "run_methods", "run_methods")
    scenario = load_scenario(args.scenario)
    runner.evaluate_run(scenario, args.warm_up, list(METHODS))
    for run in args.runs:
        totals.clear()
        start = time.process_time()
        runner.evaluate_run(scenario, run, list(METHODS))
        stages = "; ".join(f"{label} {seconds:.2f} s" for label, seconds in totals.items())
        print(f"run {run}: {time.process_time() - start:.2f} s CPU; {stages}", flush=True)


if __name__ == "__main__":
    main()
