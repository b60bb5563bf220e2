"""The run store from the command line: kept runs are never discarded unasked (--resume or --fresh)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from conftest import make_small_scenario_dict
from typer.testing import CliRunner

from sdftrack.cli import app

METHODS = "windowed,arithmetic,weighted"
SMALL_SWEEP = Path(__file__).parent / "data" / "sweep-small.yaml"


def stored_runs(output: Path) -> list[Path]:
    return sorted((output / "run-store").glob("*/run-*.npz"))


@pytest.fixture
def evaluate_command(tmp_path, write_yaml) -> list[str]:
    data = make_small_scenario_dict(moving=True)
    data["duration_s"] = 40
    path = write_yaml(tmp_path, data)
    return ["evaluate", str(path), "-o", str(tmp_path / "out"), "--runs", "2", "--methods", METHODS]


def run(args: list[str]):
    return CliRunner().invoke(app, [*args, "--workers", "1", "--quiet"])


def test_rerun_without_resume_refuses_and_keeps_the_runs(tmp_path, evaluate_command):
    output = tmp_path / "out"
    assert run([*evaluate_command, "--no-figures"]).exit_code == 0
    kept = {path: path.read_bytes() for path in stored_runs(output)}
    metrics = (output / "metrics.json").read_bytes()
    assert len(kept) == 2
    again = run([*evaluate_command, "--no-figures"])
    assert again.exit_code == 2, again.output
    message = again.output
    assert str(output / "run-store") in message
    assert "2 finished run(s)" in message and "--resume" in message and "--fresh" in message
    assert "Traceback" not in message
    assert {path: path.read_bytes() for path in stored_runs(output)} == kept
    assert (output / "metrics.json").read_bytes() == metrics


def test_fresh_discards_the_kept_runs(tmp_path, evaluate_command):
    output = tmp_path / "out"
    assert run([*evaluate_command, "--no-figures"]).exit_code == 0
    metrics = (output / "metrics.json").read_text()
    fresh = run([*evaluate_command[:-4], "--runs", "1", "--methods", METHODS, "--no-figures", "--fresh"])
    assert fresh.exit_code == 0, fresh.output
    assert "resumed" not in fresh.output
    assert len(stored_runs(output)) == 1
    assert (output / "metrics.json").read_text() != metrics  # one run now, not two


def test_resume_and_fresh_together_are_refused(evaluate_command):
    outcome = run([*evaluate_command, "--resume", "--fresh"])
    assert outcome.exit_code == 2
    assert "--resume and --fresh" in outcome.output


def test_a_changed_scenario_does_not_count_as_stored(tmp_path, evaluate_command):
    """Runs of another scenario in the same store are not this evaluation's: no refusal, nothing removed."""
    output = tmp_path / "out"
    assert run([*evaluate_command, "--no-figures"]).exit_code == 0
    other = run([*evaluate_command, "--seed", "99", "--no-figures"])
    assert other.exit_code == 0, other.output
    assert len(stored_runs(output)) == 4


def test_sweep_rerun_refuses_then_fresh_runs_again(tmp_path):
    data = yaml.safe_load(SMALL_SWEEP.read_text())
    data["parameters"] = data["parameters"][:1]
    data["runs"] = 1
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(data))
    output = tmp_path / "out"
    command = ["sweep", str(path), "-o", str(output), "--no-figure"]
    assert run(command).exit_code == 0
    assert len(stored_runs(output)) == 2
    again = run(command)
    assert again.exit_code == 2, again.output
    assert str(output / "run-store") in again.output and "--fresh" in again.output
    assert len(stored_runs(output)) == 2
    fresh = run([*command, "--fresh"])
    assert fresh.exit_code == 0, fresh.output
    assert len(stored_runs(output)) == 2
