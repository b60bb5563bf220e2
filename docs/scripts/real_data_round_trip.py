"""Round trip simulate --sigmf -> dfs -> track against the in-memory signal-mode run, same seeds.

    python docs/scripts/real_data_round_trip.py scenarios/paper.yaml --runs 0-2 [--rate-hz 16000]

For each run: the signal-mode simulation (``measurement.model`` set to ``signal``)
tracked in memory, and the same run written as SigMF recordings and MAVLink tlogs,
turned back into a DFS log by :func:`sdftrack.measure.recording.extract_dfs`, written
and read as the CSV ``track`` reads (which carries no propagation cue), and tracked.
Prints each method's RMS position error [m] over the run, both ways.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np

from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.pipeline import run_methods
from sdftrack.io.log import read_measurements, write_measurements
from sdftrack.measure.recording import UavRecording, extract_dfs
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.sigmf_writer import DEFAULT_START_UTC, RecordingSpec, write_sigmf_simulation

METHODS = ["weighted", "graph"]


def rms_error_m(track, truth) -> float:
    index = np.searchsorted(truth.time_s, track.time_s - 1e-6)
    error = np.linalg.norm(track.position_m - truth.emitter_position_m[index, :2], axis=1)
    return float(np.sqrt(np.nanmean(error**2)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", type=Path)
    parser.add_argument("--runs", default="0-2", help="FIRST-LAST")
    parser.add_argument("--rate-hz", type=float, default=16000.0)
    args = parser.parse_args()
    base = load_scenario(args.scenario)
    scenario = base.model_copy(update={"measurement": base.measurement.model_copy(update={"model": "signal"})})
    altitude = scenario.estimation.emitter_altitude_m
    context = TrackingContext(
        scenario.carrier_hz, scenario.emitter.altitude_m if altitude is None else altitude,
        scenario.measurement.interval_s, scenario.estimation,
    )  # fmt: skip
    spec = RecordingSpec(sample_rate_hz=args.rate_hz, centre_offset_hz=args.rate_hz / 4)
    first, last = (int(v) for v in args.runs.split("-"))
    kinds = ("memory", "memory, no cue", "recordings")
    totals = {(kind, m): [] for kind in kinds for m in METHODS}
    for run in range(first, last + 1):
        with tempfile.TemporaryDirectory() as folder:
            simulation, _ = write_sigmf_simulation(scenario, folder, run, spec)
            uavs = [UavRecording(u, Path(folder) / f"{u}.sigmf-meta", Path(folder) / f"{u}.tlog")
                    for u in simulation.truth.uav_position_m]  # fmt: skip
            extraction = extract_dfs(uavs, scenario.carrier_hz, scenario.measurement.signal,
                                     scenario.measurement.interval_s, spec.origin, DEFAULT_START_UTC)  # fmt: skip
            log = Path(folder) / "dfs.csv"
            write_measurements(log, extraction.measurements, origin=spec.origin)
            from_csv = read_measurements(log, origin=spec.origin).measurements
        # The CSV has no propagation-cue column: the in-memory rows without their cue, for comparison.
        measurements = simulation.measurements
        no_cue = dataclasses.replace(measurements, propagation_cue=np.full(len(measurements), -1, dtype=np.int64))
        tracks = {
            "memory": run_methods(measurements, context, METHODS).tracks,
            "memory, no cue": run_methods(no_cue, context, METHODS).tracks,
            "recordings": run_methods(from_csv, context, METHODS).tracks,
        }
        line = [f"run {run}:"]
        for method in METHODS:
            for kind in kinds:
                totals[kind, method].append(rms_error_m(tracks[kind][method], simulation.truth))
            line.append(f"{method} " + ", ".join(f"{kind} {totals[kind, method][-1]:.2f} m" for kind in kinds) + ";")
        print(" ".join(line), flush=True)
    for method in METHODS:
        means = {kind: np.mean(totals[kind, method]) for kind in kinds}
        print(f"mean over runs, {method}: " + ", ".join(f"{kind} {value:.2f} m" for kind, value in means.items())
              + f"; recordings / memory {means['recordings'] / means['memory']:.3f}, recordings / memory without "
              f"cue {means['recordings'] / means['memory, no cue']:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
