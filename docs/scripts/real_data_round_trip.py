"""Round trip simulate --sigmf -> dfs -> track against the in-memory signal-mode run, same seeds.

    python docs/scripts/real_data_round_trip.py scenarios/paper.yaml --runs 0-9 [--rate-hz 16000]

For each run: the signal-mode simulation (``measurement.model`` set to ``signal``)
tracked in memory, as ``sdftrack evaluate`` tracks it, and the same run written as
SigMF recordings and MAVLink tlogs, turned back into a DFS log by
:func:`sdftrack.measure.recording.extract_dfs`, written and read as the CSV ``track``
reads (its ``propagation_cue`` column included), and tracked. A third way, the CSV
with its ``propagation_cue`` column emptied, shows what the cue is worth. Prints each
method's RMS position error [m] over each run and over all runs and epochs (the
``rmse_m`` of ``evaluate``'s metrics.json), both ways.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np

from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.pipeline import run_methods
from sdftrack.evaluate.metrics import errors_on_grid, summarise_errors
from sdftrack.io.log import read_measurements, write_measurements
from sdftrack.measure.recording import UavRecording, extract_dfs
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.sigmf_writer import DEFAULT_START_UTC, RecordingSpec, write_sigmf_simulation
from sdftrack.types import PROPAGATION_UNKNOWN

METHODS = ["weighted", "graph"]
KINDS = ("memory", "recordings", "recordings, no cue")


def round_trip_errors(scenario, run: int, rate_hz: float) -> dict[tuple[str, str], np.ndarray]:
    """Position errors on the truth's grid [m] of each (way, method) for one run."""
    altitude = scenario.estimation.emitter_altitude_m
    context = TrackingContext(
        scenario.carrier_hz, scenario.emitter.altitude_m if altitude is None else altitude,
        scenario.measurement.interval_s, scenario.estimation,
    )  # fmt: skip
    spec = RecordingSpec(sample_rate_hz=rate_hz, centre_offset_hz=rate_hz / 4)
    with tempfile.TemporaryDirectory() as folder:
        simulation, _ = write_sigmf_simulation(scenario, folder, run, spec)
        uavs = [UavRecording(u, Path(folder) / f"{u}.sigmf-meta", Path(folder) / f"{u}.tlog")
                for u in simulation.truth.uav_position_m]  # fmt: skip
        extraction = extract_dfs(uavs, scenario.carrier_hz, scenario.measurement.signal,
                                 scenario.measurement.interval_s, spec.origin, DEFAULT_START_UTC)  # fmt: skip
        log = Path(folder) / "dfs.csv"
        write_measurements(log, extraction.measurements, origin=spec.origin)
        from_csv = read_measurements(log, origin=spec.origin).measurements
    no_cue = dataclasses.replace(from_csv, propagation_cue=np.full(len(from_csv), PROPAGATION_UNKNOWN, np.int64))
    inputs = {"memory": simulation.measurements, "recordings": from_csv, "recordings, no cue": no_cue}
    errors = {}
    for kind, measurements in inputs.items():
        tracks = run_methods(measurements, context, METHODS).tracks
        for method in METHODS:
            errors[kind, method] = errors_on_grid(tracks[method], simulation.truth)
    return errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", type=Path)
    parser.add_argument("--runs", default="0-2", help="FIRST-LAST")
    parser.add_argument("--rate-hz", type=float, default=16000.0)
    args = parser.parse_args()
    base = load_scenario(args.scenario)
    scenario = base.model_copy(update={"measurement": base.measurement.model_copy(update={"model": "signal"})})
    first, last = (int(v) for v in args.runs.split("-"))
    pooled: dict[tuple[str, str], list[np.ndarray]] = {(k, m): [] for k in KINDS for m in METHODS}
    for run in range(first, last + 1):
        errors = round_trip_errors(scenario, run, args.rate_hz)
        line = [f"run {run}:"]
        for method in METHODS:
            rms = {kind: summarise_errors(errors[kind, method])["rmse_m"] for kind in KINDS}
            line.append(f"{method} " + ", ".join(f"{kind} {value:.2f} m" for kind, value in rms.items()) + ";")
            for kind in KINDS:
                pooled[kind, method].append(errors[kind, method])
        print(" ".join(line), flush=True)
    for method in METHODS:
        rms = {kind: summarise_errors(np.stack(pooled[kind, method]))["rmse_m"] for kind in KINDS}
        print(f"RMSE over runs {first}-{last} and epochs, {method}: "
              + ", ".join(f"{kind} {value:.2f} m" for kind, value in rms.items())
              + f"; recordings / memory {rms['recordings'] / rms['memory']:.3f}, no cue / memory "
              f"{rms['recordings, no cue'] / rms['memory']:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
