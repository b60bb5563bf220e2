"""The NLOS rows' DFS bias against the truth, while the emitter moves and while it stands (docs/graph.md, Session 12).

Usage::

    python docs/scripts/nlos_bias_speed.py SCENARIO [--runs 4]

``SCENARIO`` is a tune-half file or another file that is not in the check half (docs/suite.md, "The rule"). For
each run it prints, over the rows whose true propagation is NLOS, the mean and std of the DFS error against the
true LOS Doppler (``sdftrack.doppler.doppler_shift_hz`` at the true states, the carrier offset included), split by
the emitter's true horizontal speed (above or below ``--speed-mps``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sdftrack.doppler import doppler_shift_hz
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import simulate
from sdftrack.types import Propagation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", type=Path)
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--speed-mps", type=float, default=1.0, help="moving above this speed [m/s]")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    if scenario.suite is not None and scenario.suite.split == "check":
        raise SystemExit(f"{args.scenario}: the check half is only measured (docs/suite.md, 'The rule')")
    for run in range(args.runs):
        simulation = simulate(scenario, run)
        rows, truth = simulation.measurements, simulation.truth
        at = np.searchsorted(truth.time_s, rows.time_s)
        nlos = np.flatnonzero(np.asarray(simulation.true_propagation) == int(Propagation.NLOS))
        errors = {True: [], False: []}
        for i in nlos:
            uav, k = str(rows.uav[i]), at[i]
            los = doppler_shift_hz(
                truth.emitter_position_m[k], truth.emitter_velocity_mps[k], truth.uav_position_m[uav][k],
                truth.uav_velocity_mps[uav][k], scenario.carrier_hz, truth.carrier_offset_hz[k],
            )  # fmt: skip
            moving = float(np.linalg.norm(truth.emitter_velocity_mps[k, :2])) > args.speed_mps
            errors[moving].append(rows.doppler_hz[i] - los)
        parts = []
        for moving, label in ((True, "moving"), (False, "standing")):
            values = np.array(errors[moving])
            summary = f"mean {values.mean():+.1f} Hz std {values.std():.1f} Hz" if len(values) else "-"
            parts.append(f"{label}: {len(values)} rows, {summary}")
        print(f"run {run}: NLOS rows " + " | ".join(parts))


if __name__ == "__main__":
    main()
