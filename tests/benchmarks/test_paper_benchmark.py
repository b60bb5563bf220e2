"""Speed of one whole Monte Carlo run of scenarios/paper.yaml: simulate, every estimator, score, PCRLB.

Run: ``/tmp/venv/bin/pytest tests/benchmarks/test_paper_benchmark.py --benchmark-enable``; by
default (``--benchmark-disable`` in the pytest options, as CI runs it) the run executes once, untimed.
All methods run. The trajectories (:class:`~sdftrack.simulate.run.Geometry`)
are computed once outside the timing, as the Monte Carlo runner does once per worker.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from sdftrack.evaluate.runner import evaluate_run
from sdftrack.methods import METHODS
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import Geometry

pytestmark = pytest.mark.benchmark

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper.yaml"


@pytest.fixture(scope="module")
def paper():
    scenario = load_scenario(PAPER)
    return scenario, Geometry(scenario)


def test_one_paper_run(benchmark, paper):
    scenario, geometry = paper
    methods = METHODS
    cpu_s: list[float] = []

    def one_run():
        start = time.process_time()
        result = evaluate_run(scenario, 1, methods, geometry)
        cpu_s.append(time.process_time() - start)
        return result

    result = benchmark.pedantic(one_run, rounds=3, iterations=1)
    benchmark.extra_info["methods"] = list(methods)
    benchmark.extra_info["min_cpu_s"] = min(cpu_s)
    fused = [name for name in result.errors_m if ":" not in name]
    assert fused, "no fused track"
    assert all(np.isfinite(result.errors_m[name]).any() for name in fused)
