"""Round trip of paper.yaml in signal mode: simulate --sigmf -> dfs -> the DFS log CSV -> track, against the
in-memory run of the same seed (issue 15's target: graph and weighted mean within 10 %).

The figures and the command that measures more runs are in docs/real-data.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.pipeline import run_methods
from sdftrack.evaluate.metrics import errors_on_grid, summarise_errors
from sdftrack.io.log import read_measurements, write_measurements
from sdftrack.measure.recording import UavRecording, extract_dfs
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.sigmf_writer import DEFAULT_START_UTC, RecordingSpec, write_sigmf_simulation

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.yaml"
METHODS = ["weighted", "graph"]
RATE_HZ = 16000.0


@pytest.mark.accuracy
@pytest.mark.parametrize("run", [0, 1, 2])
def test_round_trip_accuracy_within_ten_percent(tmp_path, run):
    base = load_scenario(PAPER)
    scenario = base.model_copy(update={"measurement": base.measurement.model_copy(update={"model": "signal"})})
    altitude = scenario.estimation.emitter_altitude_m
    context = TrackingContext(
        scenario.carrier_hz,
        scenario.emitter.altitude_m if altitude is None else altitude,
        scenario.measurement.interval_s,
        scenario.estimation,
    )
    spec = RecordingSpec(sample_rate_hz=RATE_HZ, centre_offset_hz=RATE_HZ / 4)
    simulation, _ = write_sigmf_simulation(scenario, tmp_path, run, spec)
    uavs = [
        UavRecording(u, tmp_path / f"{u}.sigmf-meta", tmp_path / f"{u}.tlog") for u in simulation.truth.uav_position_m
    ]
    extraction = extract_dfs(
        uavs, scenario.carrier_hz, scenario.measurement.signal, scenario.measurement.interval_s, spec.origin,
        DEFAULT_START_UTC,
    )  # fmt: skip
    log = tmp_path / "dfs.csv"
    write_measurements(log, extraction.measurements, origin=spec.origin)
    from_log = read_measurements(log, origin=spec.origin).measurements
    assert np.any(from_log.propagation_cue >= 0)  # the receiver's cue came through the CSV
    memory = run_methods(simulation.measurements, context, METHODS).tracks
    recordings = run_methods(from_log, context, METHODS).tracks
    for method in METHODS:
        expected = summarise_errors(errors_on_grid(memory[method], simulation.truth))["rmse_m"]
        measured = summarise_errors(errors_on_grid(recordings[method], simulation.truth))["rmse_m"]
        assert measured == pytest.approx(expected, rel=0.10), method
