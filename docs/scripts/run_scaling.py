"""Time one Monte Carlo run against the flight length and the number of UAVs (docs/performance.md).

Each point is one run (simulate, every method, score, PCRLB) of the base scenario of
``scenarios/sweep-uav-count.yaml`` with the fleet's search pattern repeated to fill the
flight. CPU time (``time.process_time``) is reported, so other load on the machine
does not inflate it; the trajectory set-up (:class:`~sdftrack.simulate.run.Geometry`),
computed once per worker in a Monte Carlo evaluation, is timed apart.

Run::

    /tmp/venv/bin/python docs/scripts/run_scaling.py            # writes docs/figures/scaling.png
    /tmp/venv/bin/python docs/scripts/run_scaling.py --methods windowed,arithmetic,weighted

and paste the printed table into docs/performance.md.
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import numpy as np
import yaml

from sdftrack.estimate.pipeline import validate_methods
from sdftrack.evaluate.runner import evaluate_run
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.simulate.run import Geometry

ROOT = Path(__file__).resolve().parents[2]
SWEEP = ROOT / "scenarios" / "sweep-uav-count.yaml"
FIGURE = ROOT / "docs" / "figures" / "scaling.png"

DURATIONS_S = (60, 120, 240, 480)
UAV_COUNTS = (1, 2, 4, 8)
FIXED_UAVS = 4
FIXED_DURATION_S = 240


def scenario_for(base: dict, duration_s: float, uavs: int):
    """The base scenario flown for ``duration_s`` [s] by ``uavs`` UAVs, its loop repeated to fill the flight."""
    data = copy.deepcopy(base)
    data["duration_s"] = duration_s
    data["uavs"]["count"] = uavs
    transit, *loop = data["uavs"]["legs"]
    legs, flown = [transit], transit["duration_s"]
    while flown < duration_s:
        for leg in loop:
            legs.append(leg)
            flown += leg["duration_s"]
    data["uavs"]["legs"] = legs
    # The emitter keeps driving: its route is extended straight on past the last waypoint.
    route = data["emitter"]["route"]
    last, before = np.array(route["waypoints_m"][-1], float), np.array(route["waypoints_m"][-2], float)
    direction = (last - before) / np.linalg.norm(last - before)
    far = last + direction * route["speed_mps"] * duration_s
    route["waypoints_m"] = [*route["waypoints_m"], far.round(1).tolist()]
    return scenario_from_dict(data, f"scaling {duration_s} s, {uavs} UAVs")


def time_run(scenario, methods, repeats: int) -> tuple[float, float]:
    """(geometry CPU time, best CPU time of one run over ``repeats``) [s]."""
    start = time.process_time()
    geometry = Geometry(scenario)
    geometry_s = time.process_time() - start
    best = np.inf
    for run in range(repeats):
        start = time.process_time()
        evaluate_run(scenario, run + 1, methods, geometry)
        best = min(best, time.process_time() - start)
    return geometry_s, best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default="all", help="Comma-separated method names, or all.")
    parser.add_argument("--repeats", type=int, default=1, help="Runs timed per point (the fastest is kept).")
    parser.add_argument("--figure", type=Path, default=FIGURE)
    args = parser.parse_args()
    methods = validate_methods(args.methods.split(","))
    base = yaml.safe_load(SWEEP.read_text())["scenario"]
    time_run(scenario_for(base, 60, 2), methods, 1)  # warm-up: lazy imports, first allocations
    rows = []
    for label, duration_s, uavs in [
        *(("length", d, FIXED_UAVS) for d in DURATIONS_S),
        *(("uavs", FIXED_DURATION_S, n) for n in UAV_COUNTS),
    ]:
        geometry_s, run_s = time_run(scenario_for(base, duration_s, uavs), methods, args.repeats)
        per_unit_ms = 1000 * run_s / (duration_s * uavs)
        rows.append((label, duration_s, uavs, geometry_s, run_s, per_unit_ms))
        print(
            f"{label:6s} {duration_s:5.0f} s {uavs} UAVs: geometry {geometry_s:6.2f} s, run {run_s:7.2f} s", flush=True
        )

    print(f"\nmethods: {', '.join(methods)}; fastest of {args.repeats} run(s) per point\n")
    print("| varied | flight [s] | UAVs | geometry CPU [s] | run CPU [s] | run CPU per UAV-epoch [ms] |")
    print("|---|---:|---:|---:|---:|---:|")
    for label, duration_s, uavs, geometry_s, run_s, per_unit_ms in rows:
        print(f"| {label} | {duration_s} | {uavs} | {geometry_s:.2f} | {run_s:.2f} | {per_unit_ms:.1f} |")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, label, column, xlabel, unit in (
        (axes[0], "length", 1, f"flight length [s] ({FIXED_UAVS} UAVs)", "s of flight"),
        (axes[1], "uavs", 2, f"number of UAVs ({FIXED_DURATION_S} s flight)", "UAV"),
    ):
        picked = [r for r in rows if r[0] == label]
        x = np.array([r[column] for r in picked], float)
        y = np.array([r[4] for r in picked])
        ax.plot(x, y, "o", label="one run (CPU)")
        slope, intercept = np.polyfit(x, y, 1)
        line = np.linspace(0, x.max(), 50)
        ax.plot(line, intercept + slope * line, "k:", label=f"linear fit: {intercept:.2f} s + {slope:.3g} s per {unit}")
        print(f"{label}: linear fit {intercept:.2f} s + {slope:.4g} s x {xlabel}")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("CPU time [s]")
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"One Monte Carlo run: {', '.join(methods)}", fontsize=9)
    fig.tight_layout()
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.figure, dpi=110)
    print(f"\nwrote {args.figure}")


if __name__ == "__main__":
    main()
