"""Scoring one run: its tracks against its truth and the bound (PCRLB) along that truth."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.pipeline import TrackingResult
from sdftrack.evaluate.metrics import confusion_counts, errors_on_grid, inside_two_sigma_on_grid
from sdftrack.evaluate.results import RunResult
from sdftrack.scenario.schema import Scenario
from sdftrack.simulate.run import Simulation


def tracking_context(scenario: Scenario) -> TrackingContext:
    """What the trackers are told of a scenario: carrier, emitter plane, interval and settings."""
    altitude = scenario.estimation.emitter_altitude_m
    return TrackingContext(
        carrier_hz=scenario.carrier_hz,
        emitter_altitude_m=scenario.emitter.altitude_m if altitude is None else altitude,
        interval_s=scenario.measurement.interval_s,
        spec=scenario.estimation,
    )


def position_bound_m(simulation: Simulation, context: TrackingContext) -> NDArray[np.float64]:
    """PCRLB of the emitter position along the run's true trajectory [m]."""
    from sdftrack.evaluate.pcrlb import pcrlb_for_simulation

    return pcrlb_for_simulation(simulation, context)


def score_run(run: int, simulation: Simulation, tracking: TrackingResult, context: TrackingContext) -> RunResult:
    """Compare one run's tracks with its truth; the tracks without any estimate keep their reason."""
    truth = simulation.truth
    errors = {name: errors_on_grid(track, truth) for name, track in tracking.tracks.items()}
    inside = {name: inside_two_sigma_on_grid(track, truth) for name, track in tracking.tracks.items()}
    offsets = {}
    for name, track in tracking.tracks.items():
        if np.isfinite(track.carrier_offset_hz).any():
            grid = np.full(len(truth.time_s), np.nan)
            index = np.clip(np.searchsorted(truth.time_s, track.time_s - 1e-6), 0, len(truth.time_s) - 1)
            grid[index] = track.carrier_offset_hz - truth.carrier_offset_hz[index]
            offsets[name] = grid
    # Rows of the tracking result are in processing order; the simulation's are too (time, then UAV).
    confusion = confusion_counts(simulation.true_propagation, tracking.sensed_state)
    bound = position_bound_m(simulation, context)
    return RunResult(run, errors, inside, offsets, bound, confusion, dict(tracking.no_estimate))
