"""Speed of the signal-level source: all DFSs of scenarios/paper.yaml, and one interval.

Run: ``/tmp/venv/bin/pytest tests/benchmarks/test_signal_benchmark.py --benchmark-enable``
(the default options disable timing: each benchmark then runs once, as a test). The CPU time is
recorded in the benchmark's extra info; speed is measured, never asserted.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from sdftrack.scenario.load import load_scenario
from sdftrack.scenario.schema import MeasurementSpec, Scenario
from sdftrack.simulate.measurement import UavKinematics
from sdftrack.simulate.run import Geometry, simulate
from sdftrack.simulate.signal import SignalSource
from sdftrack.simulate.trajectory import SampledTrajectory
from sdftrack.types import Propagation

pytestmark = pytest.mark.benchmark

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper.yaml"
#: Bound on the CPU time of the fastest whole-scenario round [s] (the target of the issue).
#: Bound on the CPU time of the fastest one-interval round [s].


def cpu_timed(function, cpu_s: list[float]):
    """``function`` that also appends the CPU time of each call to ``cpu_s``."""

    def timed(*args, **kwargs):
        start = time.process_time()
        result = function(*args, **kwargs)
        cpu_s.append(time.process_time() - start)
        return result

    return timed


def signal_scenario() -> Scenario:
    scenario = load_scenario(PAPER)
    return scenario.model_copy(
        update={"measurement": scenario.measurement.model_copy(update={"model": "signal"}), "runs": 1}
    )


def test_paper_scenario_at_signal_level(benchmark):
    scenario = signal_scenario()
    geometry = Geometry(scenario)
    if not benchmark.disabled:
        simulate(scenario, geometry=geometry)  # warm-up: imports and first allocations
    cpu_s: list[float] = []
    result = benchmark.pedantic(
        cpu_timed(simulate, cpu_s), args=(scenario,), kwargs={"geometry": geometry}, rounds=3, iterations=1
    )
    assert len(result.measurements) == len(geometry.time_s) * len(geometry.uavs)
    benchmark.extra_info["intervals"] = len(result.measurements)
    benchmark.extra_info["min_cpu_s"] = min(cpu_s)


def test_one_interval(benchmark):
    grid = np.arange(0, 2.04, 0.02)
    uav = SampledTrajectory(
        grid, np.column_stack([-1000 + 25 * grid, np.full_like(grid, -2000.0), np.full_like(grid, 300.0)]),
        np.tile([25.0, 0.0, 0.0], (len(grid), 1)),
    )  # fmt: skip
    emitter = SampledTrajectory(grid, np.tile([0.0, 0.0, 1.5], (len(grid), 1)), np.zeros((len(grid), 3)))
    time_s = np.array([0.5])
    position, velocity = uav.state_at(time_s)
    emitter_position, emitter_velocity = emitter.state_at(time_s)
    kinematics = UavKinematics(
        time_s, position, velocity, emitter_position, emitter_velocity, np.zeros(1),
        np.array([Propagation.NLOS]), uav, emitter,
    )  # fmt: skip
    source = SignalSource(MeasurementSpec(model="signal"), 900e6)
    cpu_s: list[float] = []
    output = benchmark(cpu_timed(source.measure, cpu_s), kinematics, np.random.default_rng(0))
    assert np.isfinite(output.doppler_hz).all()
    benchmark.extra_info["min_cpu_s"] = min(cpu_s)
