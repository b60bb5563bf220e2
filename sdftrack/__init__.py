"""sdftrack: locate and track a moving radio emitter from the Doppler shifts measured by cooperating UAVs.

The data flow, one subpackage per stage::

    scenario -> simulate -> measure -> estimate -> evaluate -> report

Quick use::

    import sdftrack
    scenario = sdftrack.load_scenario("scenarios/paper.yaml")
    result = sdftrack.evaluate_scenario(scenario, runs=5)
    log = sdftrack.read_measurements("flight.csv")
"""

from __future__ import annotations

__version__ = "0.1.0"

from sdftrack.doppler import SPEED_OF_LIGHT_MPS, doppler_shift_hz, planar_doppler_hz, planar_doppler_jacobian
from sdftrack.types import Estimate, Measurement, MeasurementSet, Propagation, Track, Truth

__all__ = [
    "SPEED_OF_LIGHT_MPS",
    "Estimate",
    "Measurement",
    "MeasurementSet",
    "Propagation",
    "Track",
    "Tracker",
    "Truth",
    "__version__",
    "doppler_shift_hz",
    "evaluate_scenario",
    "load_scenario",
    "planar_doppler_hz",
    "planar_doppler_jacobian",
    "read_measurements",
    "run_methods",
    "simulate_scenario",
]


def __getattr__(name: str):
    # Later stages are imported on first use, so `import sdftrack` stays light. The functions
    # carry their own names (not `simulate`/`evaluate`): those are the stages' subpackages.
    if name == "load_scenario":
        from sdftrack.scenario.load import load_scenario

        return load_scenario
    if name == "simulate_scenario":
        from sdftrack.simulate.run import simulate

        return simulate
    if name == "run_methods":
        from sdftrack.estimate.pipeline import run_methods

        return run_methods
    if name == "evaluate_scenario":
        from sdftrack.evaluate.runner import evaluate

        return evaluate
    if name == "read_measurements":
        from sdftrack.io.log import read_measurements

        return read_measurements
    if name == "Tracker":
        from sdftrack.estimate.tracker import Tracker

        return Tracker
    raise AttributeError(f"module 'sdftrack' has no attribute {name!r}")
