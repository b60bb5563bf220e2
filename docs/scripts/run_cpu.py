"""CPU time of each whole Monte Carlo run of a scenario, one after the other in this process (docs/performance.md).

Run 0 is computed first, untimed (imports and caches). Start two copies at once to see
what two workers cost each other on this machine::

    .venv/bin/python docs/scripts/run_cpu.py --first 0 --last 16
    .venv/bin/python docs/scripts/run_cpu.py --first 0 --last 6       # alone, then both at once:
    .venv/bin/python docs/scripts/run_cpu.py --first 0 --last 6 &
    .venv/bin/python docs/scripts/run_cpu.py --first 6 --last 12
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from sdftrack.evaluate.runner import evaluate_run
from sdftrack.methods import METHODS
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import Geometry

ROOT = Path(__file__).resolve().parents[2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper.yaml")
    parser.add_argument("--first", type=int, default=0)
    parser.add_argument("--last", type=int, default=16, help="one past the last run")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    geometry = Geometry(scenario)
    evaluate_run(scenario, 0, METHODS, geometry)
    cpu_s = []
    for run in range(args.first, args.last):
        start = time.process_time()
        evaluate_run(scenario, run, METHODS, geometry)
        cpu_s.append(time.process_time() - start)
    print(" ".join(f"{c:.2f}" for c in cpu_s), f"mean {sum(cpu_s) / len(cpu_s):.2f} s")


if __name__ == "__main__":
    main()
