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
    totals = {("memory", m): [] for m in METHODS} | {("recordings", m): [] for m in METHODS}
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
        memory = run_methods(simulation.measurements, context, METHODS).tracks
        recordings = run_methods(from_csv, context, METHODS).tracks
        line = [f"run {run}:"]
        for method in METHODS:
            a, b = rms_error_m(memory[method], simulation.truth), rms_error_m(recordings[method], simulation.truth)
            totals["memory", method].append(a)
            totals["recordings", method].append(b)
            line.append(f"{method} memory {a:.2f} m, recordings {b:.2f} m;")
        print(" ".join(line), flush=True)
    for method in METHODS:
        a, b = np.mean(totals["memory", method]), np.mean(totals["recordings", method])
        print(f"mean over runs, {method}: memory {a:.2f} m, recordings {b:.2f} m, ratio {b / a:.3f}")


if __name__ == "__main__":
    main()
