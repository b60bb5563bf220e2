"""Speed of ``sdftrack track`` on a long log of five UAVs: every method, the graph, the windowed solver.

Run: ``.venv/bin/python -m pytest tests/benchmarks/test_track_benchmark.py --benchmark-enable``; by
default (``--benchmark-disable``, as CI runs it) each command runs once, untimed. It times what the
command does: read the log, stream it through the tracker, write the estimates CSV.

The log is paper.yaml stretched to ``SDFTRACK_BENCH_LOG_S`` seconds (default 600 s, 3000 rows, so
the normal test run stays short); issue 16's day of five UAVs is
``SDFTRACK_BENCH_LOG_S=86400 .venv/bin/python -m pytest tests/benchmarks/test_track_benchmark.py --benchmark-enable``
(432 000 rows; simulating it takes a minute or two). Each benchmark records the command's CPU time
and its real-time factor (log seconds / CPU seconds) in ``extra_info``; speed is never asserted.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
import yaml

from sdftrack.cli import app
from sdftrack.io.log import write_measurements
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.simulate.run import simulate

pytestmark = pytest.mark.benchmark

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper.yaml"
#: Length of the benchmark log [s] (environment variable SDFTRACK_BENCH_LOG_S; default 600).
LOG_S = int(os.environ.get("SDFTRACK_BENCH_LOG_S", "600"))


@pytest.fixture(scope="module")
def long_log(tmp_path_factory):
    data = yaml.safe_load(PAPER.read_text())
    data["duration_s"] = LOG_S
    scenario = scenario_from_dict(data)
    path = tmp_path_factory.mktemp("track") / "log.csv"
    write_measurements(path, simulate(scenario, 0).measurements)
    return path, scenario


@pytest.mark.parametrize(
    "method, expected",
    [
        ("all", {"graph", "smoother", "weighted", "arithmetic", "ekf:U1", "windowed:U1"}),
        ("graph", {"graph"}),
        ("windowed", {"windowed:U1", "windowed:U5"}),
    ],
)
def test_track_five_uavs(benchmark, long_log, tmp_path, method, expected):
    from typer.testing import CliRunner

    path, scenario = long_log
    output = tmp_path / "estimates.csv"
    args = ["track", str(path), "--carrier-hz", str(scenario.carrier_hz), "--emitter-altitude-m", "1.5"]
    args += ["--method", method, "--quiet", "-o", str(output)]
    cpu_s: list[float] = []

    def run():
        start = time.process_time()
        result = CliRunner().invoke(app, args)
        cpu_s.append(time.process_time() - start)
        return result

    result = benchmark.pedantic(run, rounds=1, iterations=1)
    assert result.exit_code == 0, result.output
    with open(output) as stream:
        assert stream.readline().strip() == "time_s,method,x_m,y_m,vx_mps,vy_mps,std_x_m,std_y_m"
        methods = {line.split(",", 2)[1] for line in stream}
    assert expected <= methods
    benchmark.extra_info.update(log_s=LOG_S, cpu_s=min(cpu_s), real_time_factor_cpu=LOG_S / min(cpu_s))
