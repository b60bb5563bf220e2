"""Every bad input of issue #13 part B, tried as a new user would, through the CLI.

Each must stop with exit status 2 and one message naming the file and the field or line (and
what was expected), with no traceback and nothing written. The few that are valid input
(markup characters in names, millisecond-looking times, CR line ends) must run and say so.
"""

from __future__ import annotations

import copy
import csv
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from sdftrack.cli import app
from sdftrack.io.log import read_measurements
from sdftrack.io.plausibility import MAX_UAV_SPEED_MPS
from sdftrack.methods import METHODS
from sdftrack.scenario.limits import MAX_RUNS

runner = CliRunner()

#: Two UAVs, 20 s, a stationary emitter: the smallest scenario that evaluates in a few seconds.
TINY: dict[str, Any] = {
    "name": "tiny",
    "seed": 3,
    "runs": 1,
    "carrier_hz": 900.0e6,
    "duration_s": 20,
    "emitter": {"altitude_m": 1.5, "position_m": [1400, 1700]},
    "uavs": [
        {
            "id": "U1",
            "start_m": [0, 0],
            "altitude_m": 300,
            "speed_mps": 25,
            "legs": [{"heading_deg": 20, "duration_s": 20}],
            "schedule": [{"state": "LOS", "until_s": 10}, {"state": "NLOS", "until_s": 20}],
        },
        {
            "id": "U2",
            "start_m": [0, 0],
            "altitude_m": 300,
            "speed_mps": 25,
            "legs": [{"heading_deg": 60, "duration_s": 20}],
            "schedule": [{"state": "LOS", "until_s": 20}],
        },
    ],
}
CARRIER = ("--carrier-hz", "900e6")


def tiny(**changes: Any) -> dict[str, Any]:
    data = copy.deepcopy(TINY)
    data.update(changes)
    return data


def invoke(*args: Any):
    return runner.invoke(app, [str(a) for a in args])


def listing(folder: Path) -> set[str]:
    """Every path under ``folder`` (hidden temporary files included)."""
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def assert_refused(result, *fragments: str) -> None:
    """Exit status 2, one ``sdftrack: error:`` message containing every fragment, no traceback."""
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and "Traceback" not in result.stderr
    lines = result.stderr.strip().split("\n")
    assert lines[0].startswith("sdftrack: error: "), result.stderr
    # One message: any further lines are its indented continuation (one problem per field).
    assert all(line.startswith("  ") for line in lines[1:]), result.stderr
    for fragment in fragments:
        assert fragment in result.stderr, (fragment, result.stderr)


@pytest.fixture
def work(tmp_path, monkeypatch) -> Path:
    """An empty working folder, the current directory (so default outputs land inside it)."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def write_yaml(path: Path, data: Any) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def log_file(tmp_path_factory) -> Path:
    """A measurement log of the tiny scenario, written by `simulate`."""
    folder = tmp_path_factory.mktemp("log")
    scenario = write_yaml(folder / "tiny.yaml", tiny())
    log = folder / "log.csv"
    result = invoke("simulate", scenario, "-o", log)
    assert result.exit_code == 0, result.output
    return log


def edited_log(source: Path, target: Path, column: str, value) -> Path:
    """``source`` with every field of ``column`` replaced by ``value(old)``."""
    with open(source, newline="") as handle:
        rows = list(csv.reader(handle))
    position = rows[0].index(column)
    for row in rows[1:]:
        row[position] = value(row[position])
    with open(target, "w", newline="") as handle:
        csv.writer(handle, lineterminator="\n").writerows(rows)
    return target


# --- scenario and sweep files -----------------------------------------------------------------------


def _command(kind: str, path: Path) -> list[Any]:
    return {
        "evaluate": ["evaluate", path, "--quiet", "--workers", "1"],
        "simulate": ["simulate", path, "-o", "log.csv"],
        "sweep": ["sweep", path, "--quiet", "--workers", "1"],
    }[kind]


@pytest.mark.parametrize("kind", ["evaluate", "simulate", "sweep"])
def test_non_utf8_scenario_or_sweep_file(work, kind):
    data: dict[str, Any] = tiny(name="caf\u00e9")
    if kind == "sweep":
        data = {"scenario": data, "parameters": [{"path": "seed", "values": [1]}]}
    text = yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
    path = work / "latin1.yaml"
    path.write_bytes(text.encode("latin-1"))
    line = 1 + text[: text.index("\u00e9")].count("\n")
    before = listing(work)
    assert_refused(invoke(*_command(kind, path)), "latin1.yaml", f"line {line}", "not UTF-8 text", "0xe9")
    assert listing(work) == before


@pytest.mark.parametrize(
    ("changes", "fragment"),
    [
        ({"duration_s": 0.001}, "duration_s (0.001 s) is shorter than one measurement.interval_s (1.0 s)"),
        (
            {"measurement": {"interval_s": 30.0}},
            "duration_s (20.0 s) is shorter than one measurement.interval_s (30.0 s)",
        ),
    ],
)
@pytest.mark.parametrize("kind", ["evaluate", "simulate"])
def test_scenario_without_epochs(work, changes, fragment, kind):
    path = write_yaml(work / "short.yaml", tiny(**changes))
    before = listing(work)
    assert_refused(invoke(*_command(kind, path)), "short.yaml", fragment, "no DFS epoch")
    # No empty run-store under results/, no header-only log.
    assert listing(work) == before


def test_runs_have_an_upper_limit(work):
    path = write_yaml(work / "many.yaml", tiny(runs=10**12))
    points = [{"path": "seed", "values": [1]}]
    sweep = write_yaml(work / "sweep.yaml", {"scenario": tiny(), "runs": 10**12, "parameters": points})
    before = listing(work)
    assert_refused(invoke("evaluate", path, "--quiet"), "many.yaml", f"runs: must be <= {MAX_RUNS}")
    assert_refused(
        invoke("evaluate", work / "many.yaml", "--runs", 10**12, "--quiet"), f"--runs: must be <= {MAX_RUNS}"
    )
    assert_refused(invoke("sweep", sweep, "--quiet"), "sweep.yaml", f"runs: must be <= {MAX_RUNS}")
    assert_refused(invoke("sweep", sweep, "--runs", 10**12, "--quiet"), f"--runs: must be <= {MAX_RUNS}")
    assert listing(work) == before


def test_duplicate_yaml_key(work):
    text = yaml.safe_dump(tiny(), sort_keys=False) + "duration_s: 30\n"
    path = work / "twice.yaml"
    path.write_text(text)
    line = text.count("\n")
    first = 1 + text[: text.index("duration_s")].count("\n")
    before = listing(work)
    assert_refused(
        invoke("simulate", path, "-o", "log.csv"),
        f"twice.yaml: line {line}, column 1: duplicate key 'duration_s' (first given on line {first})",
    )
    assert listing(work) == before


def test_duplicate_key_in_a_sweep_file(work):
    path = work / "sweep.yaml"
    path.write_text("name: a\nname: b\nscenario: {}\nparameters: []\n")
    assert_refused(invoke("sweep", path, "--quiet"), "sweep.yaml: line 2, column 1: duplicate key 'name'")


def _pause_beyond(data):
    data["emitter"] = {"route": {"waypoints_m": [[0, 0], [100, 0]], "speed_mps": 1.5}}
    data["emitter"]["route"]["pauses"] = [{"at_waypoint": 2, "duration_s": 5}]


def _schedule_backwards(data):
    data["uavs"][0]["schedule"] = [{"state": "LOS", "until_s": 15}, {"state": "NLOS", "until_s": 5}]


def _sigma_overflow(data):
    data["measurement"] = {"los": {"sigma_hz": 1e300}}


def _sigma_inf(data):
    data["measurement"] = {"nlos": {"sigma_hz": float("inf")}}


def _runs_true(data):
    data["runs"] = True


def _seed_false(data):
    data["seed"] = False


@pytest.mark.parametrize(
    ("edit", "fragments"),
    [
        (_runs_true, ["runs: expected a number, not true/false, got True"]),
        (_seed_false, ["seed: expected a number, not true/false, got False"]),
        (_pause_beyond, ["emitter.route: pauses[0].at_waypoint is 2, but the route's waypoints are numbered 0 to 1"]),
        (_schedule_backwards, ["uavs[0]: schedule[1].until_s is 5.0, not after schedule[0].until_s (15.0)"]),
        (_sigma_overflow, ["measurement.los.sigma_hz: must be at most 1e+12 in magnitude, got 1e+300"]),
        (_sigma_inf, ["measurement.nlos.sigma_hz: must be a finite number, got inf"]),
    ],
)
def test_refused_scenario_values(work, edit, fragments):
    data = tiny()
    edit(data)
    path = write_yaml(work / "bad.yaml", data)
    before = listing(work)
    assert_refused(invoke("simulate", path, "-o", "log.csv"), "bad.yaml", *fragments)
    assert listing(work) == before


@pytest.mark.parametrize(("name", "folder"), [("/tmp/x", "tmp-x"), ("../", "scenario"), ("../../up", "up")])
def test_scenario_name_cannot_escape_results(work, name, folder):
    path = write_yaml(work / "named.yaml", tiny(name=name))
    result = invoke("evaluate", path, "--quiet", "--workers", "1", "--methods", "windowed", "--no-figures")
    assert result.exit_code == 0, result.output
    assert (work / "results" / folder / "metrics.json").is_file()
    # Nothing outside results/ beside the scenario itself.
    assert {p.name for p in work.iterdir()} == {"named.yaml", "results"}
    assert [p.name for p in (work / "results").iterdir()] == [folder]


def test_markup_in_names_is_printed_verbatim(work):
    data = tiny(name="a[/]b [bold]x")
    data["uavs"][1]["id"] = "U[/]2"  # the UAV in LOS throughout: it has estimates
    path = write_yaml(work / "markup.yaml", data)
    result = invoke("evaluate", path, "-o", "out", "--quiet", "--workers", "1", "--methods", "windowed", "--no-figures")
    assert result.exit_code == 0, result.output
    assert "a[/]b [bold]x: 1 run(s)" in result.stdout
    assert "windowed:U[/]2" in result.stdout
    # The units of the headers are not eaten as markup either.
    assert "mean error [m]" in result.stdout and "RMSE [m]" in result.stdout
    assert (work / "out" / "metrics.json").is_file()


def test_mathtext_in_names_does_not_break_the_figures(work):
    data = tiny(name="a$\\frac$ b")
    data["uavs"][1]["id"] = "U$\\x$"  # not a formula matplotlib can parse
    path = write_yaml(work / "dollar.yaml", data)
    result = invoke("evaluate", path, "-o", "out", "--quiet", "--workers", "1", "--methods", "windowed")
    assert result.exit_code == 0, result.output
    assert {"map.png", "single_uav_errors.png", "metrics.json"} <= {p.name for p in (work / "out").iterdir()}


# --- outputs ---------------------------------------------------------------------------------------


def _read_only_folder() -> Path:
    """A folder in which even root cannot create a file (sysfs), or skip where there is none."""
    folder = Path("/sys")
    try:
        descriptor, name = tempfile.mkstemp(dir=folder)
    except OSError:
        return folder
    os.close(descriptor)
    os.unlink(name)
    pytest.skip("/sys takes new files here: no read-only folder to test with")


def test_simulate_output_checked_before_the_work(work):
    scenario = write_yaml(work / "tiny.yaml", tiny())
    (work / "folder").mkdir()
    (work / "plain").write_text("x")
    before = listing(work)
    cases = [
        (("-o", "missing/log.csv"), ["missing/log.csv: the folder missing does not exist"]),
        (("-o", "folder"), ["folder: is a folder; give a file name"]),
        (("-o", "plain/log.csv"), ["plain/log.csv: plain is a file, not a folder"]),
        (("-o", "log.csv", "--truth", "missing/truth.csv"), ["missing/truth.csv: the folder missing does not exist"]),
        (("-o", "same.csv", "--truth", "same.csv"), ["same.csv: --truth and --output name the same file"]),
        (("-o", "tiny.yaml"), ["tiny.yaml: is the input file", "give another output file"]),
    ]
    for options, fragments in cases:
        result = invoke("simulate", scenario, *options)
        assert_refused(result, *fragments)
        assert "measurements" not in result.stderr  # nothing was simulated
        assert listing(work) == before, options


def test_output_in_a_read_only_folder(work):
    read_only = _read_only_folder()
    scenario = write_yaml(work / "tiny.yaml", tiny())
    assert_refused(invoke("simulate", scenario, "-o", read_only / "log.csv"), f"cannot create files in {read_only}")
    result = invoke("evaluate", scenario, "-o", read_only / "out", "--quiet", "--workers", "1")
    assert_refused(result, f"{read_only / 'out'}: cannot create files in {read_only}")
    assert "run(s)" not in result.stdout  # refused before the runs


def test_evaluate_and_sweep_output_folder_checked_before_the_work(work):
    scenario = write_yaml(work / "tiny.yaml", tiny())
    sweep = write_yaml(work / "sweep.yaml", {"scenario": "tiny.yaml", "parameters": [{"path": "seed", "values": [1]}]})
    (work / "plain").write_text("x")
    before = listing(work)
    for command, path in (("evaluate", scenario), ("sweep", sweep)):
        result = invoke(command, path, "-o", "plain", "--quiet", "--workers", "1")
        assert_refused(result, "plain: is a file, not a folder")
        result = invoke(command, path, "-o", "plain/sub", "--quiet", "--workers", "1")
        assert_refused(result, "plain/sub: is inside plain, which is a file, not a folder")
        assert listing(work) == before


def test_track_refuses_to_overwrite_its_input(tmp_path, log_file):
    log = tmp_path / "X.csv"
    log.write_bytes(log_file.read_bytes())
    assert_refused(invoke("track", log, *CARRIER, "-o", log), "X.csv: is the input file")
    # Another spelling of the same file is the same file.
    assert_refused(invoke("track", log, *CARRIER, "-o", tmp_path / "." / "X.csv"), "is the input file")
    assert log.read_bytes() == log_file.read_bytes()
    assert [p.name for p in tmp_path.iterdir()] == ["X.csv"]


def test_track_output_checked_before_the_work(tmp_path, log_file):
    (tmp_path / "folder").mkdir()
    assert_refused(invoke("track", log_file, *CARRIER, "-o", tmp_path / "missing" / "e.csv"), "does not exist")
    assert_refused(invoke("track", log_file, *CARRIER, "-o", tmp_path / "folder"), "is a folder; give a file name")
    assert [p.name for p in tmp_path.iterdir()] == ["folder"]
    assert not list((tmp_path / "folder").iterdir())


# --- track options and logs --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("options", "fragment"),
    [
        (("--carrier-hz", "inf"), "--carrier-hz: must be a finite number, got inf"),
        (("--carrier-hz", "1e15"), "--carrier-hz: must be <= 300000000000, got 1000000000000000.0"),
        ((*CARRIER, "--emitter-altitude-m", "nan"), "--emitter-altitude-m: must be a finite number, got nan"),
        ((*CARRIER, "--emitter-altitude-m", "1e9"), "--emitter-altitude-m: must be <= 100000, got 1000000000.0"),
        ((*CARRIER, "--accel-sigma", "inf"), "--accel-sigma: must be a finite number, got inf"),
        ((*CARRIER, "--accel-sigma", "1e6"), "--accel-sigma: must be <= 100, got 1000000.0"),
        ((*CARRIER, "--carrier-offset-sigma-hz", "inf"), "--carrier-offset-sigma-hz: must be a finite number"),
        ((*CARRIER, "--carrier-offset-sigma-hz", "1e300"), "--carrier-offset-sigma-hz: must be at most 1e+12"),
    ],
)
def test_track_refuses_non_finite_and_out_of_range_options(tmp_path, log_file, options, fragment):
    output = tmp_path / "estimates.csv"
    assert_refused(invoke("track", log_file, *options, "-o", output), fragment)
    assert not output.exists()


@pytest.mark.parametrize("sigma", ["0", "-1", "0.0"])
def test_log_doppler_sigma_must_be_positive(tmp_path, log_file, sigma):
    log = edited_log(log_file, tmp_path / "sigma.csv", "doppler_sigma_hz", lambda _: sigma)
    result = invoke("track", log, *CARRIER, "-o", tmp_path / "e.csv")
    assert_refused(result, "sigma.csv, line 2, column doppler_sigma_hz: expected a standard deviation > 0", repr(sigma))
    assert not (tmp_path / "e.csv").exists()


def test_log_uav_speed_above_the_limit(tmp_path, log_file):
    log = edited_log(log_file, tmp_path / "fast.csv", "vy_mps", lambda _: "1e9")
    result = invoke("track", log, *CARRIER, "-o", tmp_path / "e.csv")
    assert_refused(
        result, "fast.csv, line 2, column vy_mps: UAV speed 1e+09 m/s", f"limit of {MAX_UAV_SPEED_MPS:g} m/s"
    )
    assert not (tmp_path / "e.csv").exists()


def test_log_times_in_milliseconds_give_a_warning_naming_the_line(tmp_path, log_file):
    log = edited_log(log_file, tmp_path / "ms.csv", "time_s", lambda t: repr(float(t) * 1000))
    result = invoke("track", log, *CARRIER, "--method", "windowed", "-o", tmp_path / "e.csv")
    assert result.exit_code == 0, result.output
    # simulate writes U1's rows and U2's rows alternately: U1's second row is line 4.
    assert "sdftrack: warning: " in result.stderr
    assert "ms.csv, line 4, column time_s: uav 'U1'" in result.stderr
    assert "looks like milliseconds" in result.stderr
    plain = invoke("track", log_file, *CARRIER, "--method", "windowed", "-o", tmp_path / "plain.csv")
    assert plain.exit_code == 0 and "warning" not in plain.stderr


def test_log_with_cr_only_line_ends_reads_as_lines(tmp_path, log_file):
    log = tmp_path / "cr.csv"
    log.write_bytes(log_file.read_bytes().replace(b"\n", b"\r"))
    from_cr = invoke("track", log, *CARRIER, "-o", tmp_path / "cr-estimates.csv")
    from_lf = invoke("track", log_file, *CARRIER, "-o", tmp_path / "lf-estimates.csv")
    assert from_cr.exit_code == 0, from_cr.output
    assert from_lf.exit_code == 0, from_lf.output
    estimates = (tmp_path / "cr-estimates.csv").read_text()
    assert estimates == (tmp_path / "lf-estimates.csv").read_text()
    assert estimates.count("\n") > 1
    # Every row read, on the same line numbers as the LF file.
    cr_log, lf_log = read_measurements(log), read_measurements(log_file)
    assert len(cr_log.measurements) == len(lf_log.measurements) == 40
    np.testing.assert_array_equal(cr_log.measurements.doppler_hz, lf_log.measurements.doppler_hz)


def test_cr_line_end_inside_a_row_names_its_line(tmp_path, log_file):
    lines = log_file.read_text().split("\n")
    lines[3] = lines[3].replace(",", ",\r", 1)  # a stray CR splits line 4 in two
    log = tmp_path / "stray.csv"
    log.write_text("\n".join(lines))
    assert_refused(invoke("track", log, *CARRIER, "-o", tmp_path / "e.csv"), "stray.csv, line 4", "expected 12 fields")


# --- help ----------------------------------------------------------------------------------------------


def _help(*command: str) -> str:
    environment = {**os.environ, "COLUMNS": "80", "TERM": "dumb"}
    environment.pop("NO_COLOR", None)
    result = subprocess.run(
        [sys.executable, "-m", "sdftrack.cli", *command, "--help"],
        capture_output=True,
        text=True,
        env=environment,
        check=True,
    )
    return result.stdout


def test_track_help_shows_units_and_every_method():
    text = _help("track")
    for unit in ("[m]", "[m/s^1.5]", "[Hz]"):
        assert unit in text, unit
    for method in METHODS:
        assert f" {method}," in text or f" {method}." in text, method


@pytest.mark.parametrize("command", ["evaluate", "sweep"])
def test_evaluate_and_sweep_help_list_every_method(command):
    text = _help(command)
    for method in METHODS:
        assert f" {method}," in text or f" {method}." in text, method
