"""The graph's estimate at time t from the DFSs up to t only, online and as a batch, on a tune file or a variant.

Usage::

    python docs/scripts/batch_to_time.py TUNE_FILE RUN TIMES [--true-cue] [--graph JSON] [--ideal] [--straight]
        [--constant-offset] [--known-carrier] [--offset-walk HZ_PER_SQRT_S] [--all-los]

For each time in ``TIMES`` (comma-separated, [s]) the log is cut after that time and the online graph and the
batch smoother are run on what is left; their last estimate is compared with the truth: position error,
the reported std (per axis, the root of half the trace) and NEES (2 dof), and the carrier offset with its std
against the true one. The batch estimate at the cut is the filtering MAP of the model; where it is off by
more than its std says, the model (not the online machinery) is wrong (docs/graph.md, "Session 10").

Variants (built in memory from the tune file; a check-half file or a seed of 100 or more is refused):
``--ideal`` the receivers' channel as the trackers assume it: OLOS as accurate as LOS, no NLOS outliers, no
navigation error, and ``estimation.noise`` the simulated LOS and NLOS stds; ``--straight`` the emitter on one
straight 3 km leg from its route's start; ``--constant-offset`` the carrier offset without drift or walk;
``--known-carrier`` no offset at all, and the trackers told so; ``--all-los`` every path LOS throughout;
``--offset-walk`` the trackers' assumed offset
walk (``estimation.carrier_offset_walk_hz_per_sqrt_s``). ``--true-cue`` gives the receivers the true
propagation state as their cue; ``--graph`` overrides fields of ``estimation.graph`` (JSON).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from sdftrack.estimate.pipeline import run_methods
from sdftrack.evaluate.scoring import tracking_context
from sdftrack.scenario.load import load_scenario
from sdftrack.scenario.schema import Scenario
from sdftrack.simulate.run import simulate


def _update(model, **fields):
    return model.model_copy(update=fields)


def _variant(path: Path, args: argparse.Namespace) -> Scenario:
    scenario = load_scenario(path)
    if scenario.suite is None or scenario.suite.split != "tune" or scenario.seed >= 100:
        raise SystemExit(f"{path}: variants are built from tune-half files, seeds below 100 (docs/suite.md)")
    measurement, estimation, emitter = scenario.measurement, scenario.estimation, scenario.emitter
    if args.ideal:
        measurement = _update(
            measurement,
            olos=_update(measurement.olos, sigma_hz=measurement.los.sigma_hz),
            nlos=_update(measurement.nlos, outlier_probability=0.0),
            navigation=_update(measurement.navigation, position_sigma_m=0.0, velocity_sigma_mps=0.0),
        )
        los_hz, nlos_hz = measurement.los.sigma_hz, measurement.nlos.sigma_hz
        noise = _update(estimation.noise, los_sigma_hz=los_hz, nlos_sigma_hz=nlos_hz)
        estimation = _update(estimation, noise=noise)
    if args.straight:
        start = emitter.route.waypoints_m[0]
        route = _update(emitter.route, waypoints_m=[start, (start[0] + 3000.0, start[1])])
        emitter = _update(emitter, route=route)
    if args.constant_offset:
        offset = _update(emitter.carrier_offset, drift_hz_per_s=0.0, random_walk_hz_per_sqrt_s=0.0)
        emitter = _update(emitter, carrier_offset=offset)
    if args.known_carrier:
        emitter = _update(emitter, carrier_offset=type(emitter.carrier_offset)())
        estimation = _update(estimation, carrier_offset_sigma_hz=0.0)
    propagation = scenario.propagation
    if args.all_los:
        markov = _update(propagation.markov, mean_los_s=1.0e6, mean_nlos_s=1.0, olos_share=0.0, start_state="LOS")
        propagation = _update(propagation, markov=markov)
    if args.offset_walk is not None:
        estimation = _update(estimation, carrier_offset_walk_hz_per_sqrt_s=args.offset_walk)
    graph = json.loads(args.graph)
    if graph:
        estimation = _update(estimation, graph=_update(estimation.graph, **graph))
    data = _update(
        scenario, measurement=measurement, estimation=estimation, emitter=emitter, propagation=propagation
    ).model_dump()
    return Scenario.model_validate(data)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", type=Path)
    parser.add_argument("run", type=int)
    parser.add_argument("times")
    parser.add_argument("--true-cue", action="store_true")
    parser.add_argument("--graph", default="{}")
    parser.add_argument("--ideal", action="store_true")
    parser.add_argument("--straight", action="store_true")
    parser.add_argument("--constant-offset", action="store_true")
    parser.add_argument("--known-carrier", action="store_true")
    parser.add_argument("--offset-walk", type=float, default=None)
    parser.add_argument("--all-los", action="store_true")
    args = parser.parse_args()
    scenario = _variant(args.scenario, args)
    context = tracking_context(scenario)
    simulation = simulate(scenario, args.run)
    rows, truth = simulation.measurements, simulation.truth
    if args.true_cue:
        rows = dataclasses.replace(rows, propagation_cue=np.asarray(simulation.true_propagation, dtype=np.int64))
    for cut_s in (float(t) for t in args.times.split(",")):
        result = run_methods(rows.take(rows.time_s <= cut_s), context, ["graph", "smoother"])
        parts = []
        for name in ("graph", "smoother"):
            track = result.tracks.get(name)
            if track is None:
                parts.append(f"{name}: no estimate ({result.no_estimate.get(name)})")
                continue
            at = np.searchsorted(truth.time_s, track.time_s[-1] - 1e-6)
            error = track.position_m[-1] - truth.emitter_position_m[at, :2]
            covariance = track.covariance[-1, :2, :2]
            nees = float(error @ np.linalg.solve(covariance, error))
            parts.append(
                f"{name} {np.linalg.norm(error):6.1f} m  std {np.sqrt(np.trace(covariance) / 2):5.1f} m  "
                f"NEES {nees:5.1f}  offset {track.carrier_offset_hz[-1]:6.2f} ± {track.carrier_offset_std_hz[-1]:4.2f} "
                f"Hz (true {truth.carrier_offset_hz[at]:6.2f})"
            )
        print(f"up to {cut_s:6.1f} s  " + "  |  ".join(parts))


if __name__ == "__main__":
    main()
