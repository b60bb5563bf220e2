"""The bound's DFS std per true propagation state against the rows' realised errors (docs/graph.md, PCRLB).

Run from the repository root::

    python docs/scripts/bound_rows.py scenarios/suite/t08-signal-3uav.yaml [--run 0]

Prints, per true state: the rows, the std and robust std (1.4826 MAD) of the realised DFS errors
against the true DFS, the median reported ``doppler_sigma_hz``, the median navigation term
(:func:`sdftrack.evaluate.pcrlb.navigation_sigma_hz`) and the median std the bound uses
(:func:`~sdftrack.evaluate.pcrlb.measurement_sigma_for_bound`; for error-model NLOS rows its white form,
noise plus bias variance, while ``evaluate``'s bound keeps the bias as a state). Check-half files are refused.
"""

from __future__ import annotations

import argparse

import numpy as np

from sdftrack.evaluate.pcrlb import measurement_sigma_for_bound, navigation_sigma_hz
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import simulate
from sdftrack.types import Propagation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("--run", type=int, default=0)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    if scenario.suite is not None and scenario.suite.split == "check":
        raise SystemExit(f"{args.scenario}: a check-half scenario; it is only measured, by evaluate")
    simulation = simulate(scenario, args.run)
    rows = simulation.measurements
    error = rows.doppler_hz - simulation.true_doppler_hz
    state = np.asarray(simulation.true_propagation)
    bound_sigma = measurement_sigma_for_bound(simulation)
    navigation = navigation_sigma_hz(simulation)
    reported = np.asarray(rows.doppler_sigma_hz, float)
    print(f"{scenario.name} run {args.run} ({scenario.measurement.model} measurements) [Hz]")
    print("state  rows  error std  robust std  reported  navigation  bound's std")
    for value in np.unique(state):
        mine = state == value
        e = error[mine]
        robust = 1.4826 * np.median(np.abs(e - np.median(e)))
        shown = f"{np.nanmedian(reported[mine]):.4f}" if np.isfinite(reported[mine]).any() else "-"
        print(
            f"{Propagation(value).name:5s} {mine.sum():5d} {np.std(e):10.3f} {robust:11.4f} {shown:>9s} "
            f"{np.median(navigation[mine]):11.3f} {np.median(bound_sigma[mine]):12.4f}"
        )


if __name__ == "__main__":
    main()
