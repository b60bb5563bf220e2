"""Speed of ``sdftrack evaluate`` of scenarios/paper.yaml at signal level, one run (issue 16: < 5 s).

Run: ``.venv/bin/python -m pytest tests/benchmarks/test_evaluate_benchmark.py --benchmark-enable``; by
default (``--benchmark-disable``) the command runs once, untimed, as a test. It times the command as a
user runs it in one process (``--workers 1``, no figures): simulate the signal-level DFSs, run every
method, score, write the results. The CPU time is recorded in ``extra_info``, never asserted.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import yaml

from sdftrack.cli import app

pytestmark = pytest.mark.benchmark

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper.yaml"


def test_signal_mode_evaluate_of_the_paper_scenario(benchmark, tmp_path):
    from typer.testing import CliRunner

    data = yaml.safe_load(PAPER.read_text())
    data.setdefault("measurement", {})["model"] = "signal"
    scenario = tmp_path / "paper-signal.yaml"
    scenario.write_text(yaml.safe_dump(data))
    cpu_s: list[float] = []
    rounds = iter(range(100))

    def run():
        output = tmp_path / f"out{next(rounds)}"
        args = ["evaluate", str(scenario), "--runs", "1", "--workers", "1", "--quiet", "--no-figures"]
        start = time.process_time()
        result = CliRunner().invoke(app, [*args, "-o", str(output)])
        cpu_s.append(time.process_time() - start)
        return result, output

    result, output = benchmark.pedantic(run, rounds=2, iterations=1)
    assert result.exit_code == 0, result.output
    metrics = json.loads((output / "metrics.json").read_text())
    assert metrics
    benchmark.extra_info["min_cpu_s"] = min(cpu_s)
