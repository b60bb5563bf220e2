"""Scenario schema and loading: every bad field is reported with its YAML path; the CLI exits 2 cleanly."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from sdftrack.cli import app
from sdftrack.scenario.limits import MAX_EPOCHS, MAX_RUNS
from sdftrack.scenario.load import (
    ScenarioError,
    UniqueKeyLoader,
    check_field_value,
    load_scenario,
    scenario_from_dict,
)
from sdftrack.scenario.schema import Scenario

FLEET = {
    "count": 3,
    "start_m": [0, 0],
    "altitude_m": 300,
    "speed_mps": 25,
    "first_heading_deg": 0,
    "sector_deg": 90,
    "legs": [{"turn_deg": 0, "duration_s": 50}, {"turn_deg": 90, "duration_s": 50}],
}


def problems_of(data) -> tuple[str, list[str]]:
    with pytest.raises(ScenarioError) as caught:
        scenario_from_dict(data, "small.yaml")
    return str(caught.value), caught.value.problems


# --- valid scenarios ----------------------------------------------------------------------


def test_small_scenario_is_valid(small_scenario):
    assert isinstance(small_scenario, Scenario)
    assert [u.id for u in small_scenario.uavs] == ["U1", "U2", "U3"]
    assert small_scenario.emitter.position_m == (1400.0, 1700.0)


def test_paper_scenario_loads():
    scenario = load_scenario(Path(__file__).parents[1] / "scenarios" / "paper.yaml")
    assert scenario.name == "paper"
    assert len(scenario.uavs) == 5
    assert scenario.emitter.route is not None


def test_yaml_round_trip(tmp_path, small_scenario_dict, write_yaml):
    path = write_yaml(tmp_path, small_scenario_dict)
    assert load_scenario(path) == scenario_from_dict(small_scenario_dict)


def test_defaults_fill_the_optional_sections(small_scenario_dict):
    for key in ("measurement", "estimation", "propagation", "name", "seed", "runs"):
        small_scenario_dict.pop(key)
    scenario = scenario_from_dict(small_scenario_dict)
    assert scenario.measurement.los.sigma_hz == 0.3
    assert scenario.estimation.windowed.window == 20
    assert scenario.propagation.model == "schedule"
    assert (scenario.seed, scenario.runs) == (0, 1)


def test_scenarios_are_frozen(small_scenario):
    with pytest.raises(ValueError, match="frozen"):
        small_scenario.seed = 3


# --- bad fields ---------------------------------------------------------------------------


def set_path(data, path, value):
    *parents, last = path
    for key in parents:
        data = data.setdefault(key, {}) if isinstance(data, dict) else data[key]
    data[last] = value


@pytest.mark.parametrize(
    ("path", "value", "expected"),
    [
        (("uavs", 2, "speed_mps"), 0, "uavs[2].speed_mps: must be > 0"),
        (("uavs", 0, "altitude_m"), -300, "uavs[0].altitude_m: must be > 0"),
        (("duration_s",), -1, "duration_s: must be > 0"),
        (("runs",), 0, "runs: must be >= 1"),
        (("measurement", "nlos", "outlier_probability"), 1.5, "measurement.nlos.outlier_probability: must be <= 1"),
        (("estimation", "windowed", "window"), 3, "estimation.windowed.window: must be >= 4"),
        (("duration_s",), "long", "duration_s: expected a number, got 'long'"),
        (("seed",), 1.5, "seed: expected a whole number"),
        (("name",), 5, "name: expected text"),
        (("uavs", 0, "start_m"), "here", "uavs[0].start_m: expected a list"),
        (("propagation", "model"), "raytrace", "propagation.model: must be one of 'schedule', 'markov' or 'city'"),
        (("uavs", 1, "schedule", 0, "state"), "FOG", "uavs[1].schedule[0].state: must be one of 'LOS', 'OLOS'"),
        (("estimation", "motion"), "fast", "estimation.motion: must be one of 'cv' or 'stationary'"),
        (("measurement", "model"), "magic", "measurement.model: must be one of 'error' or 'signal'"),
    ],
)
def test_bad_value_is_reported_with_its_yaml_path(small_scenario_dict, path, value, expected):
    set_path(small_scenario_dict, path, value)
    message, _ = problems_of(small_scenario_dict)
    assert expected in message
    assert message.startswith("small.yaml:")


def test_missing_required_field(small_scenario_dict):
    del small_scenario_dict["carrier_hz"]
    message, problems = problems_of(small_scenario_dict)
    assert problems == ["carrier_hz: required field is missing"]
    assert message == "small.yaml: carrier_hz: required field is missing"


@pytest.mark.parametrize(
    ("path", "expected"),
    [
        (("colour",), "colour: unknown field"),
        (("emitter", "colour"), "emitter.colour: unknown field"),
        (("uavs", 1, "sped_mps"), "uavs[1].sped_mps: unknown field"),
        (("measurement", "nlos", "sigma"), "measurement.nlos.sigma: unknown field"),
    ],
)
def test_unknown_field(small_scenario_dict, path, expected):
    set_path(small_scenario_dict, path, 1)
    message, _ = problems_of(small_scenario_dict)
    assert expected in message


def test_emitter_with_both_position_and_route(small_scenario_dict, small_moving_scenario_dict):
    small_scenario_dict["emitter"]["route"] = small_moving_scenario_dict["emitter"]["route"]
    _, problems = problems_of(small_scenario_dict)
    assert len(problems) == 1
    assert problems[0].startswith("emitter: give ")
    assert "`position_m`" in problems[0] and "`route`" in problems[0]


def test_emitter_with_neither_position_nor_route(small_scenario_dict):
    del small_scenario_dict["emitter"]["position_m"]
    _, problems = problems_of(small_scenario_dict)
    assert len(problems) == 1
    assert "emitter: give " in problems[0]
    assert "`position_m`" in problems[0] and "`route`" in problems[0]


def test_missing_schedule(small_scenario_dict):
    del small_scenario_dict["uavs"][1]["schedule"]
    message, problems = problems_of(small_scenario_dict)
    assert len(problems) == 1
    assert "uavs[1].schedule is required when propagation.model is 'schedule'" in message


def test_a_fleet_with_the_schedule_model(small_scenario_dict):
    small_scenario_dict["uavs"] = FLEET
    message, _ = problems_of(small_scenario_dict)
    assert "a UAV fleet has no schedules" in message
    small_scenario_dict["propagation"] = {"model": "markov"}
    assert scenario_from_dict(small_scenario_dict).uavs.count == 3


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (lambda d: d["uavs"][1].update(id="U1"), "UAV ids must be unique"),
        (lambda d: d.update(uavs=[]), "`uavs` needs at least one UAV"),
        (lambda d: d["uavs"][0].update(waypoints_m=[[0, 0]]), "uavs[0]: give exactly one of `legs` or `waypoints_m`"),
        (lambda d: d.update(propagation={"model": "city"}), "propagation.model 'city' needs a `city` section"),
        (
            lambda d: d["emitter"].update(position_m=None, route={"waypoints_m": [[0, 0]], "speed_mps": 5}),
            "emitter.route.waypoints_m: needs at least 2 items",
        ),
    ],
)
def test_cross_field_rules(small_scenario_dict, mutate, expected):
    mutate(small_scenario_dict)
    message, _ = problems_of(small_scenario_dict)
    assert expected in message


def test_several_problems_are_all_reported(small_scenario_dict):
    del small_scenario_dict["carrier_hz"]
    small_scenario_dict["uavs"][0]["speed_mps"] = -1
    small_scenario_dict["estimation"]["motion"] = "fast"
    message, problems = problems_of(small_scenario_dict)
    assert "carrier_hz: required field is missing" in problems
    assert any(p.startswith("uavs[0].speed_mps: must be > 0") for p in problems)
    assert any(p.startswith("estimation.motion: must be one of") for p in problems)
    assert message.splitlines()[0] == "small.yaml:"


def test_a_bad_uav_in_a_list_is_not_also_reported_as_a_bad_fleet(small_scenario_dict):
    """`uavs` is a list *or* a fleet; a problem inside a list of UAVs must not add a fleet complaint."""
    small_scenario_dict["uavs"][2]["speed_mps"] = 0
    _, problems = problems_of(small_scenario_dict)
    assert problems == ["uavs[2].speed_mps: must be > 0, got 0"]


def test_a_bad_fleet_is_not_also_reported_as_a_bad_list(small_scenario_dict):
    small_scenario_dict["propagation"] = {"model": "markov"}
    small_scenario_dict["uavs"] = {**FLEET, "count": 0}
    _, problems = problems_of(small_scenario_dict)
    assert problems == ["uavs.count: must be >= 1, got 0"]


NON_FINITE_CASES = [
    (("duration_s",), "duration_s: "),
    (("uavs", 0, "speed_mps"), "uavs[0].speed_mps: "),
    (("carrier_hz",), "carrier_hz: "),
]


@pytest.mark.parametrize(("path", "expected"), NON_FINITE_CASES)
def test_infinity_is_rejected(small_scenario_dict, path, expected):
    """YAML's .inf passes `gt=0`; an infinite duration then crashes the simulation (OverflowError)."""
    set_path(small_scenario_dict, path, float("inf"))
    message, _ = problems_of(small_scenario_dict)
    assert expected in message


@pytest.mark.parametrize(("path", "expected"), NON_FINITE_CASES)
def test_nan_is_rejected(small_scenario_dict, path, expected):
    set_path(small_scenario_dict, path, float("nan"))
    message, _ = problems_of(small_scenario_dict)
    assert expected in message


# --- files --------------------------------------------------------------------------------


@pytest.mark.parametrize("text", ["- 1\n- 2\n", "just a string\n", "", "42\n"])
def test_not_a_mapping(tmp_path, text):
    path = tmp_path / "list.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert str(caught.value) == f"{path}: expected a mapping of scenario fields at the top level"


def test_invalid_yaml_syntax_names_the_line(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\nseed: 1\ncarrier_hz: 1\n duration_s: 3\n")
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: line 4, column ")
    assert "not valid YAML" in message


def test_missing_file(tmp_path):
    path = tmp_path / "nope.yaml"
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert str(caught.value) == f"{path}: cannot read the file (No such file or directory)"


def test_bad_field_from_a_file_names_the_file(tmp_path, small_scenario_dict, write_yaml):
    small_scenario_dict["uavs"][2]["speed_mps"] = 0
    path = write_yaml(tmp_path, small_scenario_dict)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert str(caught.value).startswith(str(path))
    assert "uavs[2].speed_mps: must be > 0" in str(caught.value)


# --- through the CLI ----------------------------------------------------------------------


def bad_scenarios(tmp_path, base, write_yaml):
    """(path, text expected in the message) for each kind of bad scenario file."""
    cases = []
    speed = {**base, "uavs": [dict(u) for u in base["uavs"]]}
    speed["uavs"][2]["speed_mps"] = 0
    cases.append((write_yaml(tmp_path, speed, "speed.yaml"), "uavs[2].speed_mps: must be > 0"))
    missing = {k: v for k, v in base.items() if k != "carrier_hz"}
    cases.append((write_yaml(tmp_path, missing, "missing.yaml"), "carrier_hz: required field is missing"))
    unknown = {**base, "colour": "red"}
    cases.append((write_yaml(tmp_path, unknown, "unknown.yaml"), "colour: unknown field"))
    enum = {**base, "propagation": {"model": "raytrace"}}
    cases.append((write_yaml(tmp_path, enum, "enum.yaml"), "propagation.model: must be one of"))
    syntax = tmp_path / "syntax.yaml"
    syntax.write_text("name: x\nseed: 1\ncarrier_hz: 1\n duration_s: 3\n")
    cases.append((syntax, "line 4, column"))
    not_mapping = tmp_path / "list.yaml"
    not_mapping.write_text("- 1\n- 2\n")
    cases.append((not_mapping, "expected a mapping of scenario fields"))
    cases.append((tmp_path / "absent.yaml", "cannot read the file"))
    return cases


def test_cli_reports_bad_scenarios_with_exit_code_2(tmp_path, small_scenario_dict, write_yaml):
    runner = CliRunner()
    for path, expected in bad_scenarios(tmp_path, small_scenario_dict, write_yaml):
        output = tmp_path / f"out-{path.stem}"
        result = runner.invoke(app, ["evaluate", str(path), "--runs", "1", "--quiet", "-o", str(output)])
        assert result.exit_code == 2, (path, result.output)
        assert result.stderr.startswith("sdftrack: error: ")
        assert str(path) in result.stderr
        assert expected in result.stderr
        assert "Traceback" not in result.output
        assert result.exception is None or isinstance(result.exception, SystemExit)
        assert not output.exists()


def test_cli_simulate_reports_a_bad_scenario(tmp_path, small_scenario_dict, write_yaml):
    small_scenario_dict["uavs"][2]["speed_mps"] = 0
    path = write_yaml(tmp_path, small_scenario_dict)
    log = tmp_path / "log.csv"
    result = CliRunner().invoke(app, ["simulate", str(path), "-o", str(log)])
    assert result.exit_code == 2
    assert f"{path}" in result.stderr and "uavs[2].speed_mps" in result.stderr
    assert not log.exists()


def test_cli_in_a_real_process(tmp_path, small_scenario_dict, write_yaml):
    small_scenario_dict["uavs"][2]["speed_mps"] = 0
    path = write_yaml(tmp_path, small_scenario_dict)
    output = tmp_path / "out"
    completed = subprocess.run(
        [sys.executable, "-m", "sdftrack.cli", "evaluate", str(path), "--runs", "1", "-o", str(output)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert completed.returncode == 2
    assert str(path) in completed.stderr
    assert "uavs[2].speed_mps: must be > 0" in completed.stderr
    assert "Traceback" not in completed.stderr + completed.stdout
    assert completed.stdout == ""
    assert not output.exists()


def test_cli_infinite_duration_is_a_clean_error(tmp_path, small_scenario_dict, write_yaml):
    small_scenario_dict["duration_s"] = float("inf")
    path = write_yaml(tmp_path, small_scenario_dict)
    output = tmp_path / "out"
    result = CliRunner().invoke(app, ["evaluate", str(path), "--runs", "1", "--quiet", "-o", str(output)])
    assert result.exit_code == 2
    assert "duration_s" in result.stderr
    assert not output.exists()


# --- limits (sdftrack/scenario/limits.py) -------------------------------------------------


@pytest.mark.parametrize(
    ("path", "value", "expected"),
    [
        (("runs",), MAX_RUNS + 1, f"runs: must be <= {MAX_RUNS}"),
        (("runs",), True, "runs: expected a number, not true/false, got True"),
        (("duration_s",), True, "duration_s: expected a number, not true/false"),
        (("uavs", 0, "start_m"), [True, 0], "uavs[0].start_m: expected a number, not true/false"),
        (("uavs", 0, "start_m"), [0, 2e12], "uavs[0].start_m: each number must be at most 1e+12 in magnitude"),
        (("measurement", "nlos", "outlier_sigma_hz"), 1e13, "measurement.nlos.outlier_sigma_hz: must be at most 1e+12"),
        (("estimation", "windowed", "window"), 10**13, "estimation.windowed.window: must be at most 1e+12"),
        (("carrier_hz",), 1e12, "carrier_hz: must be <= 300000000000"),
        (("uavs", 0, "altitude_m"), 2e5, "uavs[0].altitude_m: must be <= 100000"),
        (("estimation", "accel_sigma"), 101, "estimation.accel_sigma: must be <= 100"),
    ],
)
def test_values_beyond_the_limits(small_scenario_dict, path, value, expected):
    set_path(small_scenario_dict, path, value)
    message, _ = problems_of(small_scenario_dict)
    assert expected in message


def test_a_seed_may_be_any_whole_number(small_scenario_dict):
    small_scenario_dict["seed"] = 2**80
    assert scenario_from_dict(small_scenario_dict).seed == 2**80


def test_epoch_count_limits(small_scenario_dict):
    small_scenario_dict["duration_s"] = 0.5
    message, _ = problems_of(small_scenario_dict)
    assert "no DFS epoch" in message
    small_scenario_dict["duration_s"] = 1.0  # exactly one interval: one epoch
    assert scenario_from_dict(small_scenario_dict).duration_s == 1.0
    small_scenario_dict["duration_s"] = MAX_EPOCHS + 1.0
    message, _ = problems_of(small_scenario_dict)
    assert f"{MAX_EPOCHS + 1} epochs; at most {MAX_EPOCHS}" in message


def test_signal_samples_per_interval_limit(small_scenario_dict):
    small_scenario_dict["measurement"]["model"] = "signal"
    small_scenario_dict["measurement"]["signal"] = {"sample_rate_hz": 1e8}
    message, _ = problems_of(small_scenario_dict)
    assert "at most 1e+07" in message


def test_pause_on_the_last_waypoint_is_allowed(small_moving_scenario_dict):
    route = small_moving_scenario_dict["emitter"]["route"]
    last = len(route["waypoints_m"]) - 1
    route["pauses"] = [{"at_waypoint": last, "duration_s": 5}]
    assert scenario_from_dict(small_moving_scenario_dict).emitter.route.pauses[0].at_waypoint == last
    route["pauses"] = [{"at_waypoint": last + 1, "duration_s": 5}]
    message, _ = problems_of(small_moving_scenario_dict)
    assert f"pauses[0].at_waypoint is {last + 1}" in message


def test_schedule_entries_must_increase(small_scenario_dict):
    schedule = small_scenario_dict["uavs"][0]["schedule"]
    schedule[1]["until_s"] = schedule[0]["until_s"]  # equal: a state that holds for no time
    message, _ = problems_of(small_scenario_dict)
    assert "uavs[0]: schedule[1].until_s" in message and "must be in time order" in message


def test_duplicate_keys_are_refused_at_any_depth(tmp_path):
    path = tmp_path / "dup.yaml"
    path.write_text("name: a\nemitter:\n  altitude_m: 1\n  altitude_m: 2\n")
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert str(caught.value) == f"{path}: line 4, column 3: duplicate key 'altitude_m' (first given on line 3)"


def test_merge_keys_may_still_be_overridden():
    text = "base: &b {speed_mps: 25, altitude_m: 300}\nuav:\n  <<: *b\n  speed_mps: 30\n"
    assert yaml.load(text, Loader=UniqueKeyLoader)["uav"] == {"speed_mps": 30, "altitude_m": 300}


def test_check_field_value_uses_the_schema_declaration():
    assert check_field_value(Scenario, "carrier_hz", 900e6) == 900e6
    with pytest.raises(ValueError, match="must be a finite number, got inf"):
        check_field_value(Scenario, "carrier_hz", float("inf"))
    with pytest.raises(ValueError, match="must be > 0, got -1"):
        check_field_value(Scenario, "carrier_hz", -1.0)
