"""Speed of the factor-graph fusion on scenarios/paper.yaml: online (five UAVs, 1 Hz), batch, one factor.

Run: ``/tmp/venv/bin/pytest tests/benchmarks/test_graph_benchmark.py --benchmark-enable``. The
epochs the graph sees (with the sensing verdicts and the upstream windowed/EKF/mean estimates) are
recorded once from the pipeline outside the timing, so only :class:`GraphFusion` is timed. The CPU
time of the fastest round (``time.process_time``, which does not grow when other processes share the
two cores) is recorded in ``extra_info``, not asserted. Target of the issue: the 400 epochs x 5 DFSs
of a paper run online in well under 1.33 s (300x real time).
"""

from __future__ import annotations

import time
from pathlib import Path

import gtsam
import numpy as np
import pytest

import sdftrack.estimate.graph as graph_module
from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.graph import (
    GraphFusion,
    doppler_factor,
    doppler_factors,
    doppler_noise_model,
    epoch_doppler_factor,
    state_key,
)
from sdftrack.estimate.pipeline import stage_inputs
from sdftrack.evaluate.runner import tracking_context
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import simulate

pytestmark = pytest.mark.benchmark

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper.yaml"


@pytest.fixture(scope="module")
def paper_epochs():
    scenario = load_scenario(PAPER)
    context = tracking_context(scenario)
    simulation = simulate(scenario, 0)
    return context, stage_inputs(simulation.measurements, context, "graph")


def cpu_timed(function, cpu_s: list[float]):
    def timed(*args, **kwargs):
        start = time.process_time()
        result = function(*args, **kwargs)
        cpu_s.append(time.process_time() - start)
        return result

    return timed


def online_run(context, inputs) -> GraphFusion:
    fusion = GraphFusion(context)
    for epoch in inputs:
        fusion.step(epoch)
    return fusion


def with_grouping(context, grouping: str) -> TrackingContext:
    graph = context.spec.graph.model_copy(update={"doppler_factor_grouping": grouping})
    spec = context.spec.model_copy(update={"graph": graph})
    return TrackingContext(context.carrier_hz, context.emitter_altitude_m, context.interval_s, spec)


@pytest.mark.parametrize("grouping", ["epoch", "row"])
def test_online_fusion_of_the_paper_scenario(benchmark, paper_epochs, grouping):
    context, inputs = paper_epochs
    context = with_grouping(context, grouping)
    cpu_s: list[float] = []
    fusion = benchmark.pedantic(cpu_timed(online_run, cpu_s), args=(context, inputs), rounds=3, iterations=1)
    rows = sum(len(e.measurements) for e in inputs)
    real_time = inputs[-1].time_s - inputs[0].time_s + context.interval_s
    benchmark.extra_info.update(
        epochs=len(inputs), dfs=rows, min_cpu_s=min(cpu_s), times_real_time=real_time / min(cpu_s)
    )
    assert fusion.online.initialised


def test_batch_smoother_of_the_paper_scenario(benchmark, paper_epochs):
    context, inputs = paper_epochs
    fusion = online_run(context, inputs)
    cpu_s: list[float] = []
    track = benchmark.pedantic(cpu_timed(fusion.smooth, cpu_s), rounds=2, iterations=1)
    benchmark.extra_info["min_cpu_s"] = min(cpu_s)
    assert len(track) == len(inputs)


def test_one_doppler_factor_linearisation(benchmark, paper_epochs):
    _, inputs = paper_epochs
    epoch = inputs[100]
    rows = graph_module.DopplerRows(
        [state_key(0)], np.zeros(len(epoch.measurements), np.int64), epoch.measurements.position_m,
        epoch.measurements.velocity_mps, epoch.measurements.doppler_hz, 900e6, 1.5,
    )  # fmt: skip
    factor = doppler_factor(rows, 0, (), doppler_noise_model(0.4, "geman_mcclure", 1.0))
    states = [np.array([1000.0 + i, 1500.0, 1.0, 0.0]) for i in range(2)]
    values = [gtsam.Values() for _ in states]
    for v, s in zip(values, states, strict=True):
        v.insert(state_key(0), s)
    cpu_s: list[float] = []

    def linearise_fresh(count=200):
        # Alternate two states so that every call evaluates the model (no shared-evaluation hit).
        start = time.process_time()
        for i in range(count):
            factor.linearize(values[i % 2])
        cpu_s.append((time.process_time() - start) / count)

    benchmark.pedantic(linearise_fresh, rounds=5, iterations=1)
    benchmark.extra_info["min_cpu_s_per_linearisation"] = min(cpu_s)
    assert factor.linearize(values[0]).rows() == 1


@pytest.mark.parametrize("grouping", ["epoch", "row"])
def test_one_epochs_doppler_linearisation(benchmark, paper_epochs, grouping):
    """Linearising the five DFSs of one epoch (Huber, model re-evaluated each time): one factor or five."""
    _, inputs = paper_epochs
    epoch = inputs[100]
    n = len(epoch.measurements)
    rows = graph_module.DopplerRows(
        [state_key(0)], np.zeros(n, np.int64), epoch.measurements.position_m,
        epoch.measurements.velocity_mps, epoch.measurements.doppler_hz, 900e6, 1.5,
    )  # fmt: skip
    sigma, additive = np.full(n, 0.4), [()] * n
    if grouping == "epoch":
        factors = [epoch_doppler_factor(rows, sigma, additive, "huber", 1.345)]
    else:
        factors = doppler_factors(rows, sigma, additive, "huber", 1.345)
    values = [gtsam.Values() for _ in range(2)]
    for i, v in enumerate(values):
        v.insert(state_key(0), np.array([1000.0 + i, 1500.0, 1.0, 0.0]))
    cpu_s: list[float] = []

    def linearise_epoch(count=200):
        start = time.process_time()
        for i in range(count):
            for factor in factors:
                factor.linearize(values[i % 2])
        cpu_s.append((time.process_time() - start) / count)

    benchmark.pedantic(linearise_epoch, rounds=5, iterations=1)
    benchmark.extra_info["min_cpu_s_per_epoch"] = min(cpu_s)
    assert sum(f.linearize(values[0]).rows() for f in factors) == n
