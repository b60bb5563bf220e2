"""Parameter sweeps: the sweep file, field paths, statistics, outputs, and resuming a killed sweep."""

from __future__ import annotations

import copy
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from sdftrack.cli import app
from sdftrack.evaluate.store import RunStore
from sdftrack.evaluate.sweep import (
    SweepError,
    apply_path,
    load_sweep,
    method_statistics,
    parse_path,
    run_sweep,
    sweep_from_dict,
)
from sdftrack.report.sweep import COLUMNS, write_sweep

DATA = Path(__file__).parent / "data"
SMALL_SWEEP = DATA / "sweep-small.yaml"
SDFTRACK = Path(sys.executable).with_name("sdftrack")


@pytest.fixture
def small_sweep_dict() -> dict:
    return yaml.safe_load(SMALL_SWEEP.read_text())


def one_parameter(data: dict, runs: int = 2) -> dict:
    """The small sweep cut to its first parameter with two runs per point (fast)."""
    data = copy.deepcopy(data)
    data["parameters"] = data["parameters"][:1]
    data["runs"] = runs
    return data


# --- paths ---------------------------------------------------------------------------------------------


def test_parse_path():
    assert parse_path("uavs.count") == ["uavs", "count"]
    assert parse_path("uavs[1].legs[0].duration_s") == ["uavs", 1, "legs", 0, "duration_s"]
    with pytest.raises(ValueError, match="not a field path"):
        parse_path("uavs..count")


def test_apply_path_sets_creates_and_copies():
    base = {"uavs": [{"speed_mps": 20}], "measurement": {}}
    changed = apply_path(base, "measurement.nlos.bias_sigma_hz", 6.0)
    assert changed["measurement"] == {"nlos": {"bias_sigma_hz": 6.0}}
    assert apply_path(base, "uavs[0].speed_mps", 25)["uavs"][0]["speed_mps"] == 25
    assert base == {"uavs": [{"speed_mps": 20}], "measurement": {}}  # the base is untouched


def test_apply_path_errors():
    with pytest.raises(ValueError, match="no index"):
        apply_path({"uavs": [{}]}, "uavs[3].speed_mps", 1)
    with pytest.raises(ValueError, match="not a mapping"):
        apply_path({"carrier_hz": 9e8}, "carrier_hz.value", 1)


# --- the sweep file ---------------------------------------------------------------------------------------


def test_small_sweep_points_in_grid_order():
    sweep = load_sweep(SMALL_SWEEP)
    assert [p.values for p in sweep.points] == [
        {"uavs.count": 2, "measurement.nlos.bias_sigma_hz": 2.0},
        {"uavs.count": 2, "measurement.nlos.bias_sigma_hz": 8.0},
        {"uavs.count": 3, "measurement.nlos.bias_sigma_hz": 2.0},
        {"uavs.count": 3, "measurement.nlos.bias_sigma_hz": 8.0},
    ]
    assert sweep.points[2].scenario.uavs.count == 3
    assert sweep.points[1].scenario.measurement.nlos.bias_sigma_hz == 8.0


def test_base_scenario_path_is_relative_to_the_sweep_file(tmp_path, small_sweep_dict):
    folder = tmp_path / "sweeps"
    folder.mkdir()
    (tmp_path / "base.yaml").write_text(yaml.safe_dump(small_sweep_dict["scenario"]))
    small_sweep_dict["scenario"] = "../base.yaml"
    (folder / "s.yaml").write_text(yaml.safe_dump(small_sweep_dict))
    assert len(load_sweep(folder / "s.yaml").points) == 4


def test_missing_base_scenario_file(tmp_path, small_sweep_dict):
    small_sweep_dict["scenario"] = "nowhere.yaml"
    with pytest.raises(SweepError, match=r"nowhere\.yaml: cannot read the file"):
        sweep_from_dict(small_sweep_dict, "s.yaml", tmp_path)


def test_bad_value_names_the_field(small_sweep_dict):
    small_sweep_dict["parameters"][0]["values"] = [2, 0]
    with pytest.raises(SweepError) as caught:
        sweep_from_dict(small_sweep_dict, "s.yaml")
    message = str(caught.value)
    assert "uavs.count=0" in message and "uavs.count: must be >= 1, got 0" in message


def test_bad_path_names_the_field(small_sweep_dict):
    small_sweep_dict["parameters"][1]["path"] = "measurement.nlso.bias_sigma_hz"
    with pytest.raises(SweepError, match=r"measurement\.nlso: unknown field"):
        sweep_from_dict(small_sweep_dict, "s.yaml")


def test_sweep_schema_is_validated(small_sweep_dict):
    del small_sweep_dict["parameters"]
    small_sweep_dict["run"] = 3
    with pytest.raises(SweepError) as caught:
        sweep_from_dict(small_sweep_dict, "s.yaml")
    assert caught.value.problems == ["parameters: required field is missing", "run: unknown field"]
    small_sweep_dict["parameters"] = [{"path": "seed", "values": [1]}] * 3
    del small_sweep_dict["run"]
    with pytest.raises(SweepError, match="parameters"):
        sweep_from_dict(small_sweep_dict, "s.yaml")


def test_cli_bad_sweep_exits_2(tmp_path, small_sweep_dict):
    small_sweep_dict["parameters"][0]["values"] = [0]
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(small_sweep_dict))
    outcome = CliRunner().invoke(app, ["sweep", str(path), "-o", str(tmp_path / "out")])
    assert outcome.exit_code == 2
    assert "uavs.count: must be >= 1, got 0" in outcome.output


# --- statistics and outputs ----------------------------------------------------------------------------------


def test_method_statistics_student_t_interval():
    # Per-run means 1, 2, 3 (NaN epochs ignored); t(0.975, 2) = 4.302653.
    errors = np.array([[1.0, 1.0, np.nan], [2.0, np.nan, 2.0], [3.0, 3.0, 3.0], [np.nan] * 3])
    stats = method_statistics(errors)
    half = 4.302652729911275 * 1.0 / math.sqrt(3)
    assert stats.runs == 3
    assert stats.mean_error_m == pytest.approx(2.0)
    assert (stats.ci_low_m, stats.ci_high_m) == pytest.approx((2.0 - half, 2.0 + half))
    assert stats.rmse_m == pytest.approx(math.sqrt((1 + 1 + 4 + 4 + 9 * 3) / 7))
    assert stats.coverage == pytest.approx(7 / 12)
    single = method_statistics(errors[:1])
    assert single.runs == 1 and math.isnan(single.ci_low_m)


def test_sweep_rows_csv_and_plot(tmp_path, small_sweep_dict):
    result = run_sweep(sweep_from_dict(one_parameter(small_sweep_dict), "s.yaml"))
    rows = result.rows()
    assert [(r["uavs.count"], r["method"]) for r in rows] == [
        (count, method) for count in (2, 3) for method in ("windowed", "arithmetic", "weighted")
    ]
    for row in rows:
        assert row["runs"] == 2
        assert row["ci95_low_m"] <= row["mean_error_m"] <= row["ci95_high_m"]
        assert row["pcrlb_rms_m"] > 0
    written = write_sweep(result, tmp_path)
    assert sorted(p.name for p in written) == ["sweep.csv", "sweep.png"]
    lines = (tmp_path / "sweep.csv").read_text().splitlines()
    assert lines[0].split(",") == ["uavs.count", *COLUMNS]
    assert len(lines) == 1 + len(rows)


def test_cli_sweep_writes_outputs(tmp_path, small_sweep_dict):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(one_parameter(small_sweep_dict)))
    outcome = CliRunner().invoke(app, ["sweep", str(path), "-o", str(tmp_path / "out"), "--quiet", "--workers", "1"])
    assert outcome.exit_code == 0, outcome.output
    assert (tmp_path / "out" / "sweep.csv").is_file() and (tmp_path / "out" / "sweep.png").is_file()
    assert "PCRLB" in outcome.output


# --- interrupted sweeps ----------------------------------------------------------------------------------------


def test_interrupted_sweep_resumes_to_the_same_csv(tmp_path, small_sweep_dict):
    sweep = sweep_from_dict(one_parameter(small_sweep_dict, runs=3), "s.yaml")
    write_sweep(run_sweep(sweep), tmp_path / "whole", figure=False)
    store = RunStore(tmp_path / "parts" / "run-store")

    def stop_after_four(done: int, total: int) -> None:
        if done >= 4:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(sweep, store=store, progress=stop_after_four)
    resumed = run_sweep(sweep, store=store, resume=True)
    assert sum(r.resumed_runs for r in resumed.results) == 4
    write_sweep(resumed, tmp_path / "parts", figure=False)
    assert (tmp_path / "parts" / "sweep.csv").read_text() == (tmp_path / "whole" / "sweep.csv").read_text()


def _stored_runs(folder: Path) -> int:
    return len(list((folder / "run-store").glob("*/run-*.npz")))


@pytest.mark.accuracy
@pytest.mark.parametrize("signal_number", [signal.SIGKILL, signal.SIGINT], ids=["SIGKILL", "SIGINT"])
def test_killed_sweep_subprocess_resumes_to_the_same_csv(tmp_path, signal_number):
    """The sdftrack command killed halfway through a sweep, then run again with --resume."""
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    command = [str(SDFTRACK), "sweep", str(SMALL_SWEEP), "--workers", "2", "--quiet", "--no-figure"]
    subprocess.run([*command, "-o", str(whole)], check=True, capture_output=True, timeout=300)
    # Its own session, so the signal reaches the command and its worker processes, and nothing else.
    process = subprocess.Popen(
        [*command, "-o", str(parts)], start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 120
    while _stored_runs(parts) < 4 and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert process.poll() is None, "the sweep finished before it could be interrupted"
    os.killpg(process.pid, signal_number)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode != 0
    kept = _stored_runs(parts)
    assert 4 <= kept < 12
    if signal_number == signal.SIGINT:
        assert b"--resume" in stderr
    resumed = subprocess.run([*command, "-o", str(parts), "--resume"], capture_output=True, timeout=300, text=True)
    assert resumed.returncode == 0, resumed.stderr
    assert f"resumed: {kept} run(s)" in resumed.stderr
    assert (parts / "sweep.csv").read_text() == (whole / "sweep.csv").read_text()
