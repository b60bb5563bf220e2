"""Speed of ``sdftrack track`` on a 600 s log of five UAVs with every method.

Run: ``.venv/bin/python -m pytest tests/benchmarks/test_track_benchmark.py --benchmark-enable``; by
default (``--benchmark-disable``, as CI runs it) the command runs once, untimed. It times what the
command does: read the log, stream it through the tracker, write the estimates CSV.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from sdftrack.cli import app
from sdftrack.io.log import write_measurements
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.simulate.run import simulate

pytestmark = pytest.mark.benchmark

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper.yaml"


@pytest.fixture(scope="module")
def log_600s(tmp_path_factory):
    data = yaml.safe_load(PAPER.read_text())
    data["duration_s"] = 600
    scenario = scenario_from_dict(data)
    path = tmp_path_factory.mktemp("track") / "log.csv"
    write_measurements(path, simulate(scenario, 0).measurements)
    return path, scenario


def test_track_600s_five_uavs_all_methods(benchmark, log_600s, tmp_path):
    from typer.testing import CliRunner

    path, scenario = log_600s
    output = tmp_path / "estimates.csv"
    args = ["track", str(path), "--carrier-hz", str(scenario.carrier_hz), "--emitter-altitude-m", "1.5"]
    args += ["--method", "all", "-o", str(output)]
    result = benchmark.pedantic(lambda: CliRunner().invoke(app, args), rounds=1, iterations=1)
    assert result.exit_code == 0, result.output
    lines = output.read_text().splitlines()
    assert lines[0] == "time_s,method,x_m,y_m,vx_mps,vy_mps,std_x_m,std_y_m"
    methods = {line.split(",")[1] for line in lines[1:]}
    assert {"graph", "smoother", "weighted", "arithmetic", "ekf:U1", "windowed:U1"} <= methods
