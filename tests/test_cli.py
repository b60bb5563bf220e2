"""The sdftrack command: evaluate, simulate and track, their outputs, and their bad-input reports."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from sdftrack import __version__
from sdftrack.cli import app
from sdftrack.estimate.pipeline import run_methods
from sdftrack.io.log import read_measurements
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import simulate

CARRIER_HZ = 900.0e6
EMITTER_ALTITUDE_M = 1.5
ORIGIN = "47.3769,8.5417,408"
ESTIMATE_HEADER = ["time_s", "method", "x_m", "y_m", "vx_mps", "vy_mps", "std_x_m", "std_y_m"]
FIGURES = ("propagation.png", "doppler.png", "single_uav_errors.png", "fusion_errors.png", "map.png")

runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(app, [str(a) for a in args])


def read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        return list(reader.fieldnames or []), list(reader)


def track_args(log: Path, *extra: str) -> list[str]:
    return ["track", str(log), "--carrier-hz", str(CARRIER_HZ), "--emitter-altitude-m", str(EMITTER_ALTITUDE_M), *extra]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cli")


@pytest.fixture(scope="module")
def scenario_path(workdir, scenario_dict_factory) -> Path:
    import yaml

    path = workdir / "small.yaml"
    path.write_text(yaml.safe_dump(scenario_dict_factory(), sort_keys=False))
    return path


# --- evaluate -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def evaluation(workdir, scenario_path):
    output = workdir / "evaluation"
    result = invoke("evaluate", scenario_path, "--runs", 1, "--methods", "windowed,arithmetic,weighted", "-o", output)
    return result, output


def test_evaluate_writes_every_file(evaluation):
    result, output = evaluation
    assert result.exit_code == 0, result.output
    names = {p.name for p in output.iterdir()}
    assert {"metrics.json", "errors.csv", "runs.csv", *FIGURES} <= names
    assert f"files to {output}" in result.stdout
    for name in FIGURES:
        data = (output / name).read_bytes()
        assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 5000, name
    # Nothing half-written is left beside the folder.
    assert not [p for p in output.parent.iterdir() if p.name.startswith(".evaluation")]


def test_evaluate_metrics_json(evaluation, scenario_path):
    _, output = evaluation
    metrics = json.loads((output / "metrics.json").read_text())
    assert metrics["sdftrack_version"] == __version__
    assert metrics["runs"] == 1
    assert metrics["scenario"]["name"] == "small"
    assert metrics["scenario"] == json.loads(load_scenario(scenario_path).model_dump_json())
    assert set(metrics["methods"]) == {"windowed:U1", "windowed:U2", "windowed:U3", "arithmetic", "weighted"}
    for name, entry in metrics["methods"].items():
        assert entry["mean_error_m"] > 0, name
        assert entry["rmse_m"] >= entry["mean_error_m"], name
        assert 0 < entry["coverage"] <= 1, name
    assert {"recall", "false_alarm_rate", "nlos_sensed_nlos"} <= set(metrics["nlos_sensing"])


def test_evaluate_errors_and_runs_csv(evaluation):
    _, output = evaluation
    metrics = json.loads((output / "metrics.json").read_text())
    header, rows = read_rows(output / "errors.csv")
    assert header == ["time_s", "method", "error_m"]
    assert {r["method"] for r in rows} == {*metrics["methods"], "bound"}
    arithmetic = np.array([float(r["error_m"]) for r in rows if r["method"] == "arithmetic"])
    # One run: the RMS over runs is the error itself, so its mean is the reported mean error.
    assert arithmetic.mean() == pytest.approx(metrics["methods"]["arithmetic"]["mean_error_m"], rel=1e-4)
    header, rows = read_rows(output / "runs.csv")
    assert header == ["run", "method", "mean_error_m", "rmse_m"]
    assert {r["run"] for r in rows} == {"0"}
    for row in rows:
        entry = metrics["methods"][row["method"]]
        assert float(row["mean_error_m"]) == pytest.approx(entry["mean_error_m"], rel=1e-4)
        assert float(row["rmse_m"]) == pytest.approx(entry["rmse_m"], rel=1e-4)


def test_evaluate_without_figures(tmp_path, scenario_path):
    output = tmp_path / "out"
    result = invoke("evaluate", scenario_path, "--runs", "1", "--methods", "arithmetic", "--no-figures", "-o", output)
    assert result.exit_code == 0, result.output
    names = {p.name for p in output.iterdir()}
    assert {"errors.csv", "metrics.json", "runs.csv"} <= names
    assert not [name for name in names if name.endswith(".png")]
    # The fusion needs the windowed fixes, but only the requested method is reported.
    assert set(json.loads((output / "metrics.json").read_text())["methods"]) == {"arithmetic"}


def test_evaluate_prints_the_error_table(evaluation):
    result, _ = evaluation
    for text in ("windowed:U1", "arithmetic", "weighted", "bound (PCRLB)"):
        assert text in result.stdout


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (("--runs", "0"), "--runs: must be >= 1, got 0"),
        (("--methods", "nonsense"), "unknown method 'nonsense'"),
        (("--methods", "windowed,nonsense"), "unknown method 'nonsense'"),
        (("--workers", "0"), "--workers: must be >= 1"),
        (("--seed", "-1"), "--seed: must be >= 0"),
    ],
)
def test_evaluate_bad_options(tmp_path, scenario_path, options, message):
    output = tmp_path / "out"
    result = invoke("evaluate", scenario_path, *options, "-o", output)
    assert result.exit_code == 2
    assert result.stderr.startswith("sdftrack: error: ")
    assert message in result.stderr
    assert "Traceback" not in result.output
    assert not output.exists()


def test_evaluate_without_any_method_is_an_error(tmp_path, scenario_path):
    """An empty --methods list should be refused, not evaluated as nothing."""
    output = tmp_path / "out"
    result = invoke("evaluate", scenario_path, "--runs", "1", "--methods", ",", "--no-figures", "-o", output)
    assert result.exit_code == 2
    assert "--methods" in result.stderr
    assert not output.exists()


# --- simulate -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def simulated(workdir, scenario_path):
    log, truth = workdir / "log.csv", workdir / "truth.csv"
    result = invoke("simulate", scenario_path, "-o", log, "--truth", truth)
    assert result.exit_code == 0, result.output
    return log, truth, result


def test_simulate_writes_the_log_and_the_truth(simulated, scenario_path):
    log, truth, result = simulated
    assert "wrote 300 measurements" in result.stderr
    header, rows = read_rows(log)
    assert header[:11] == [
        "time_s", "uav", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "doppler_hz", "power_dbm",
        "doppler_sigma_hz",
    ]  # fmt: skip
    assert len(rows) == 300
    header, truth_rows = read_rows(truth)
    assert header == ["time_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps"]
    assert len(truth_rows) == 100
    assert {(r["x_m"], r["y_m"]) for r in truth_rows} == {("1400.0", "1700.0")}
    # The log is the library's simulation, at full precision.
    expected = simulate(load_scenario(scenario_path), 0).measurements
    got = read_measurements(log).measurements
    np.testing.assert_array_equal(got.doppler_hz, expected.doppler_hz)
    np.testing.assert_array_equal(got.position_m, expected.position_m)
    np.testing.assert_array_equal(got.power_dbm, expected.power_dbm)


def test_simulate_run_option_gives_another_run(tmp_path, scenario_path, simulated):
    log = tmp_path / "run3.csv"
    assert invoke("simulate", scenario_path, "-o", log, "--run", "3").exit_code == 0
    assert log.read_text() != simulated[0].read_text()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (("--geodetic",), "--geodetic needs --origin"),
        (("--origin", ORIGIN), "--origin is only used with --geodetic"),
        (("--geodetic", "--origin", "100,0,0"), "--origin: origin latitude must be in [-90, 90]"),
        (("--geodetic", "--origin", "1,2"), "--origin: origin must be"),
        (("--run", "-1"), "--run: must be >= 0"),
    ],
)
def test_simulate_bad_options(tmp_path, scenario_path, options, message):
    log = tmp_path / "log.csv"
    result = invoke("simulate", scenario_path, "-o", log, *options)
    assert result.exit_code == 2
    assert message in result.stderr
    assert not log.exists()


# --- track --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tracked(workdir, simulated):
    log = simulated[0]
    out = {}
    for method in ("windowed", "arithmetic", "weighted"):
        path = workdir / f"estimates-{method}.csv"
        result = invoke(*track_args(log, "--method", method, "-o", path))
        assert result.exit_code == 0, result.output
        out[method] = path
    return out


def test_track_estimates_csv_format(tracked):
    for method, path in tracked.items():
        header, rows = read_rows(path)
        assert header == ESTIMATE_HEADER
        assert rows, method
        names = {r["method"] for r in rows}
        if method == "windowed":
            assert names == {"windowed:U1", "windowed:U2", "windowed:U3"}
        else:
            assert names == {method}
        for row in rows:
            # Windowed fixes and their means have no velocity: empty fields, never zeros.
            assert row["vx_mps"] == "" and row["vy_mps"] == ""
            assert float(row["std_x_m"]) > 0 and float(row["std_y_m"]) > 0
        times = [float(r["time_s"]) for r in rows]
        assert times == sorted(times)


def test_track_round_trip_recovers_the_truth(tracked, simulated):
    _, truth_path, _ = simulated
    _, truth_rows = read_rows(truth_path)
    truth = {float(r["time_s"]): np.array([float(r["x_m"]), float(r["y_m"])]) for r in truth_rows}
    _, rows = read_rows(tracked["weighted"])
    errors = np.array([np.linalg.norm([float(r["x_m"]), float(r["y_m"])] - truth[float(r["time_s"])]) for r in rows])
    assert len(errors) >= 60
    # A stationary emitter, where the windowed solver is accurate to tens of metres.
    assert np.median(errors) < 100.0
    assert np.mean(errors[-20:] < 200.0) > 0.75  # settled by the end of the flight


def test_track_matches_the_library_run(tracked, simulated, scenario_path):
    from sdftrack.evaluate.runner import tracking_context

    log = read_measurements(simulated[0]).measurements
    context = tracking_context(load_scenario(scenario_path))
    expected = run_methods(log, context, ["arithmetic"]).tracks["arithmetic"]
    _, rows = read_rows(tracked["arithmetic"])
    np.testing.assert_array_equal([float(r["time_s"]) for r in rows], expected.time_s)
    np.testing.assert_allclose([[float(r["x_m"]), float(r["y_m"])] for r in rows], expected.position_m, atol=1e-9)


def test_track_writes_to_stdout_without_output(simulated):
    result = invoke(*track_args(simulated[0], "--method", "arithmetic"))
    assert result.exit_code == 0
    lines = result.stdout.splitlines()
    assert lines[0] == ",".join(ESTIMATE_HEADER)
    assert all(line.split(",")[1] == "arithmetic" for line in lines[1:])


def test_geodetic_and_enu_logs_give_the_same_estimates(tmp_path, scenario_path, tracked):
    log = tmp_path / "geo.csv"
    result = invoke("simulate", scenario_path, "-o", log, "--geodetic", "--origin", ORIGIN)
    assert result.exit_code == 0, result.output
    header, _ = read_rows(log)
    assert {"lat_deg", "lon_deg", "alt_m"} <= set(header) and "x_m" not in header
    estimates = tmp_path / "geo-estimates.csv"
    result = invoke(*track_args(log, "--method", "weighted", "--origin", ORIGIN, "-o", estimates))
    assert result.exit_code == 0, result.output
    header, geo_rows = read_rows(estimates)
    assert header == [*ESTIMATE_HEADER, "lat_deg", "lon_deg"]
    _, enu_rows = read_rows(tracked["weighted"])
    assert [r["time_s"] for r in geo_rows] == [r["time_s"] for r in enu_rows]
    geo_xy = np.array([[float(r["x_m"]), float(r["y_m"])] for r in geo_rows])
    enu_xy = np.array([[float(r["x_m"]), float(r["y_m"])] for r in enu_rows])
    assert np.max(np.abs(geo_xy - enu_xy)) < 0.1
    lat = np.array([float(r["lat_deg"]) for r in geo_rows])
    lon = np.array([float(r["lon_deg"]) for r in geo_rows])
    assert np.all(np.abs(lat - 47.3769) < 0.1) and np.all(np.abs(lon - 8.5417) < 0.1)


# Bad logs: a function of the good log's lines -> the bad file's text, and what the message must say.
def _replace_field(lines, line_index, column, value):
    header = lines[0].split(",")
    fields = lines[line_index].split(",")
    fields[header.index(column)] = value
    return [*lines[:line_index], ",".join(fields), *lines[line_index + 1 :]]


def _drop_columns(lines, columns):
    header = lines[0].split(",")
    keep = [i for i, name in enumerate(header) if name not in columns]
    return [",".join(line.split(",")[i] for i in keep) for line in lines]


BAD_LOGS = {
    "missing column": (
        lambda lines: _drop_columns(lines, {"doppler_hz"}),
        "line 1, column doppler_hz: missing required column doppler_hz",
    ),
    "non-numeric value": (
        lambda lines: _replace_field(lines, 6, "doppler_hz", "abc"),
        "line 7, column doppler_hz: expected a finite number, got 'abc'",
    ),
    "non-finite value": (
        lambda lines: _replace_field(lines, 9, "y_m", "inf"),
        "line 10, column y_m: expected a finite number, got 'inf'",
    ),
    "nan value": (
        lambda lines: _replace_field(lines, 4, "vx_mps", "nan"),
        "line 5, column vx_mps: expected a finite number, got 'nan'",
    ),
    "time going backwards": (
        # U1's rows at 0.5, 1.5, 2.5 s are lines 2, 5, 8: put the 2.5 s row first, the 0.5 s row in its place.
        lambda lines: [lines[0], lines[7], *lines[2:7], lines[1], *lines[8:]],
        "line 5, column time_s: time goes backwards for uav 'U1': 1.5 s after 2.5 s on line 2",
    ),
    "empty file": (lambda lines: [], "empty file"),
    "header only": (lambda lines: lines[:1], "no data rows after the header"),
    "both coordinate systems": (
        lambda lines: [lines[0] + ",lat_deg,lon_deg,alt_m"] + [line + ",47,8,400" for line in lines[1:]],
        "line 1: both ENU (x_m,y_m,z_m) and geodetic (lat_deg,lon_deg,alt_m) position columns are present",
    ),
    "no coordinates": (
        lambda lines: _drop_columns(lines, {"x_m", "y_m", "z_m"}),
        "line 1: no position columns",
    ),
    "wrong field count": (
        lambda lines: [*lines[:3], lines[3] + ",1", *lines[4:]],
        "line 4: expected 12 fields as in the header, got 13",
    ),
}


@pytest.mark.parametrize("kind", list(BAD_LOGS))
def test_track_bad_logs(tmp_path, simulated, kind):
    make, message = BAD_LOGS[kind]
    lines = simulated[0].read_text().splitlines()[:31]
    log = tmp_path / "bad.csv"
    text = "\n".join(make(lines))
    log.write_text(text + "\n" if text else "")
    output = tmp_path / "estimates.csv"
    result = invoke(*track_args(log, "--method", "arithmetic", "-o", output))
    assert result.exit_code == 2, result.output
    assert result.stderr.startswith(f"sdftrack: error: {log}")
    assert message in result.stderr
    assert result.stderr.count("\n") == 1
    assert "Traceback" not in result.output
    assert not output.exists()
    assert list(tmp_path.iterdir()) == [log]  # no partial or temporary file either


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (("--carrier-hz", "-1"), "--carrier-hz: must be > 0, got -1.0"),
        (("--carrier-hz", "0"), "--carrier-hz: must be > 0"),
        (("--carrier-hz", "nan"), "--carrier-hz: must be a finite number, got nan"),
        (("--carrier-hz", "900e6", "--motion", "fast"), "--motion: must be one of 'cv' or 'stationary', got 'fast'"),
        (("--carrier-hz", "900e6", "--origin", "100,0,0"), "--origin: origin latitude must be in [-90, 90]"),
        (("--carrier-hz", "900e6", "--origin", "a,b,c"), "--origin: origin must be"),
        (("--carrier-hz", "900e6", "--method", "bogus"), "unknown method 'bogus'"),
        (("--carrier-hz", "900e6", "--accel-sigma", "0"), "--accel-sigma: must be > 0"),
        (("--carrier-hz", "900e6", "--carrier-offset-sigma-hz", "-2"), "--carrier-offset-sigma-hz: must be >= 0"),
    ],
)
def test_track_bad_options(tmp_path, simulated, options, message):
    output = tmp_path / "estimates.csv"
    result = invoke("track", simulated[0], *options, "-o", output)
    assert result.exit_code == 2
    assert result.stderr.startswith("sdftrack: error: ")
    assert message in result.stderr
    assert "Traceback" not in result.output
    assert not output.exists()


def test_track_missing_log(tmp_path):
    output = tmp_path / "estimates.csv"
    log = tmp_path / "absent.csv"
    result = invoke(*track_args(log, "--method", "windowed", "-o", output))
    assert result.exit_code == 2
    assert f"{log}: cannot read the file" in result.stderr
    assert not output.exists()


def test_track_in_a_real_process_reports_a_bad_line(tmp_path, simulated):
    lines = _replace_field(simulated[0].read_text().splitlines()[:10], 6, "doppler_hz", "abc")
    log = tmp_path / "bad.csv"
    log.write_text("\n".join(lines) + "\n")
    output = tmp_path / "estimates.csv"
    completed = subprocess.run(
        [sys.executable, "-m", "sdftrack.cli", *track_args(log, "--method", "windowed", "-o", str(output))],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert completed.returncode == 2
    expected = f"sdftrack: error: {log}, line 7, column doppler_hz: expected a finite number, got 'abc'\n"
    assert completed.stderr == expected
    assert completed.stdout == ""
    assert not output.exists()


def test_the_console_entry_exits_with_the_command_s_status_and_a_frozen_heap(monkeypatch, capsys):
    """``main`` runs the command, then exempts the heap from the shutdown's last collection (gc.freeze)."""
    import gc

    from sdftrack.cli import main

    monkeypatch.setattr(sys, "argv", ["sdftrack", "--help"])
    gc.unfreeze()
    try:
        with pytest.raises(SystemExit) as exit_info:
            main()
        assert exit_info.value.code in (0, None)
        assert "track" in capsys.readouterr().out
        assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()
