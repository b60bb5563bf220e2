"""Speed of the windowed SDF solver: one epoch, and a whole run, of the 5-UAV bank of scenarios/paper.yaml.

Run: ``/tmp/venv/bin/pytest tests/benchmarks/test_windowed_benchmark.py --benchmark-enable``; by
default (``--benchmark-disable`` in the pytest options, as CI runs it) each benchmark runs once, untimed.
The CPU time of each call is recorded in the benchmark's extra info; speed is measured, never asserted.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np
import pytest

from sdftrack.estimate.base import EpochInput
from sdftrack.estimate.windowed import WindowedSolverBank
from sdftrack.evaluate.runner import tracking_context
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import simulate
from sdftrack.types import Propagation

pytestmark = pytest.mark.benchmark

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper.yaml"
#: Epochs fed to the bank before the timed one (its windows are full) [-].
WARM_EPOCHS = 100


def epoch_inputs(duration_s: float):
    """The tracking context and the epochs of paper.yaml run 0, cut to ``duration_s`` [s]."""
    scenario = load_scenario(PAPER)
    scenario = scenario.model_copy(update={"duration_s": duration_s})
    simulation = simulate(scenario, 0)
    context = tracking_context(scenario)
    spec = context.spec.noise
    inputs = []
    for time_s, rows in simulation.measurements.epochs():
        # The true state as the sensed one: this benchmark times the solver, not the sensing.
        state = simulation.true_propagation[np.isin(simulation.measurements.time_s, [time_s])]
        sigma = np.where(state == Propagation.NLOS, spec.nlos_sigma_hz, spec.los_sigma_hz)
        inputs.append(EpochInput(time_s, rows, state, sigma, {}))
    return context, inputs


@pytest.fixture(scope="module")
def warm_bank():
    """The bank after ``WARM_EPOCHS`` epochs of paper.yaml run 0, and the next epoch's input."""
    # Only the first epochs are used: a shorter flight keeps the trajectory set-up quick.
    context, inputs = epoch_inputs(float(WARM_EPOCHS + 5))
    bank = WindowedSolverBank(context)
    for epoch in inputs[:WARM_EPOCHS]:
        bank.step(epoch)
    return bank, inputs[WARM_EPOCHS]


def test_windowed_bank_one_epoch(benchmark, warm_bank):
    """One epoch on a deep copy of the warm bank (the copy's fresh arrays make it slower than a step in sequence)."""
    bank, epoch = warm_bank
    assert len(epoch.measurements) == 5
    cpu_s: list[float] = []

    def one_epoch(fresh):
        start = time.process_time()
        estimates = fresh.step(epoch)
        cpu_s.append(time.process_time() - start)
        return estimates

    # Each round steps a fresh copy of the warm bank, so every round times the same epoch.
    estimates = benchmark.pedantic(
        one_epoch, setup=lambda: ((copy.deepcopy(bank),), {}), rounds=30, warmup_rounds=2, iterations=1
    )
    assert sorted(estimates) == [f"windowed:U{i}" for i in range(1, 6)]
    benchmark.extra_info["median_cpu_s"] = float(np.median(cpu_s))


def test_windowed_bank_whole_paper_run(benchmark):
    """The bank over all 400 epochs of paper.yaml run 0 (compiled kernels already loaded by a first run)."""
    context, inputs = epoch_inputs(400.0)
    cpu_s: list[float] = []

    def whole_run():
        bank = WindowedSolverBank(context)
        start = time.process_time()
        for epoch in inputs:
            estimates = bank.step(epoch)
        cpu_s.append(time.process_time() - start)
        return estimates

    estimates = benchmark.pedantic(whole_run, rounds=5, warmup_rounds=1, iterations=1)
    assert sorted(estimates) == [f"windowed:U{i}" for i in range(1, 6)]
    benchmark.extra_info["median_cpu_s"] = float(np.median(cpu_s))
    benchmark.extra_info["cpu_per_epoch_s"] = float(np.median(cpu_s)) / len(inputs)
    benchmark.extra_info["real_time_factor"] = 400.0 / float(np.median(cpu_s))
