"""The scenario suite: loading a folder, the seed rule, `sdftrack evaluate FOLDER`, suite.json, the regimes."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from sdftrack.cli import app
from sdftrack.evaluate.runner import evaluate
from sdftrack.evaluate.suite import load_suite
from sdftrack.report.files import write_evaluation
from sdftrack.report.suite import ROW_KEYS, suite_markdown, suite_row
from sdftrack.scenario.load import ScenarioError
from sdftrack.scenario.suite_schema import CHECK_SEED_START

SUITE_FOLDER = Path(__file__).resolve().parents[1] / "scenarios" / "suite"
METHODS = "weighted,graph,smoother"
runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def _make_suite_folder(folder: Path, make_scenario_dict) -> Path:
    """Two tune scenarios and one check scenario (the small 100 s scenario, moving and stationary)."""
    folder.mkdir()
    for name, split, seed, moving in (("a-tune", "tune", 3, False), ("b-tune", "tune", 99, True),
                                      ("c-check", "check", 100, True)):  # fmt: skip
        data = make_scenario_dict(moving=moving)
        data.update(name=name, seed=seed, runs=1, suite={"split": split})
        (folder / f"{name}.yaml").write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    (folder / "notes.txt").write_text("not a scenario\n")
    return folder


@pytest.fixture
def suite_folder(tmp_path, scenario_dict_factory) -> Path:
    """A fresh suite folder the test may change."""
    return _make_suite_folder(tmp_path / "suite", scenario_dict_factory)


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory, scenario_dict_factory):
    """`sdftrack evaluate FOLDER` of the small suite: (suite folder, output folder, printed text)."""
    base = tmp_path_factory.mktemp("evaluated")
    folder, output = _make_suite_folder(base / "suite", scenario_dict_factory), base / "out"
    result = invoke("evaluate", folder, "-o", output, "--methods", METHODS, "--workers", 1, "--quiet")
    assert result.exit_code == 0, result.output
    return folder, output, result.output


def test_load_suite_reads_every_scenario_file_in_name_order(suite_folder):
    entries = load_suite(suite_folder)
    assert [e.name for e in entries] == ["a-tune", "b-tune", "c-check"]
    assert [e.split for e in entries] == ["tune", "tune", "check"]
    assert [e.name for e in load_suite(suite_folder, "check")] == ["c-check"]


def test_a_seed_override_keeps_to_the_half(suite_folder):
    assert [e.scenario.seed for e in load_suite(suite_folder, "check", seed=250)] == [250]
    assert [e.scenario.seed for e in load_suite(suite_folder, "tune", seed=42)] == [42, 42]
    with pytest.raises(ScenarioError, match=r"c-check\.yaml \(--seed\):.*needs a seed of 100 or above"):
        load_suite(suite_folder, "check", seed=CHECK_SEED_START - 1)
    with pytest.raises(ScenarioError, match=r"a-tune\.yaml \(--seed\):.*needs a seed below 100"):
        load_suite(suite_folder, seed=CHECK_SEED_START)


def test_suite_json_holds_each_scenarios_metrics_and_split(evaluated, tmp_path):
    suite_folder, output, _ = evaluated
    assert sorted(p.name for p in output.iterdir() if p.is_file()) == ["suite.csv", "suite.json", "suite.png"]
    suite = json.loads((output / "suite.json").read_text())
    assert list(suite) == ["scenarios"]
    assert sorted(suite["scenarios"]) == ["a-tune", "b-tune", "c-check"]
    # Each entry is exactly what `evaluate SCENARIO.yaml` writes to metrics.json, plus the split.
    entry = load_suite(suite_folder, "check")[0]
    single = tmp_path / "single"
    write_evaluation(evaluate(entry.scenario, METHODS.split(","), runs=1), single, figures=False)
    metrics = json.loads((single / "metrics.json").read_text())
    assert suite["scenarios"]["c-check"] == {"split": "check", **metrics}
    assert suite["scenarios"]["a-tune"]["split"] == "tune"
    assert set(suite["scenarios"]["a-tune"]["methods"]) == {"weighted", "graph", "smoother"}


def test_suite_csv_and_table_have_one_row_per_scenario(evaluated):
    _, output, printed = evaluated
    with open(output / "suite.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [r["scenario"] for r in rows] == ["a-tune", "b-tune", "c-check"]
    assert list(rows[0]) == ["scenario", "split", *ROW_KEYS, "failed"]
    assert all(row["failed"] == "" for row in rows)
    suite = json.loads((output / "suite.json").read_text())
    for row in rows:
        metrics = suite["scenarios"][row["scenario"]]
        graph, weighted = metrics["methods"]["graph"], metrics["methods"]["weighted"]
        assert float(row["graph_rmse_over_bound"]) == pytest.approx(graph["rmse_over_bound"], rel=1e-5)
        assert float(row["graph_over_weighted"]) == pytest.approx(graph["rmse_m"] / weighted["rmse_m"], rel=1e-5)
        assert float(row["nlos_recall"]) == pytest.approx(metrics["nlos_sensing"]["recall"], rel=1e-5)
    for name in ("a-tune", "b-tune", "c-check"):
        assert name in printed


def test_split_option_runs_one_half(tmp_path, suite_folder):
    # Only the check scenario's single run is computed (with the cheapest method).
    output = tmp_path / "check"
    result = invoke("evaluate", suite_folder, "-o", output, "--methods", "weighted", "--split", "check",
                    "--no-figures", "--quiet")  # fmt: skip
    assert result.exit_code == 0, result.output
    suite = json.loads((output / "suite.json").read_text())
    assert list(suite["scenarios"]) == ["c-check"]
    assert not (output / "suite.png").exists()


def test_suite_row_marks_what_was_not_measured():
    row = suite_row({"split": "check", "methods": {"graph": {"rmse_m": float("nan"), "coverage": 0.0}}})
    assert row["split"] == "check"
    assert row["graph_rmse_over_bound"] is None
    assert row["graph_over_weighted"] is None
    assert row["graph_coverage"] == 0.0
    assert row["windowed_inside_two_sigma_lowest"] is None
    assert row["ekf_inside_two_sigma_highest"] is None


def test_suite_row_gives_the_range_of_the_per_uav_coverages():
    methods = {
        "windowed:U1": {"inside_two_sigma": 0.81},
        "windowed:U2": {"inside_two_sigma": 0.97},
        "windowed:U3": {"inside_two_sigma": None},
        "ekf:U1": {"inside_two_sigma": 0.5},
        "weighted": {"inside_two_sigma": 0.1},
        "graph": {"inside_two_sigma": 0.2, "rmse_m": 1.0},
    }
    row = suite_row({"split": "tune", "methods": methods})
    assert (row["windowed_inside_two_sigma_lowest"], row["windowed_inside_two_sigma_highest"]) == (0.81, 0.97)
    assert (row["ekf_inside_two_sigma_lowest"], row["ekf_inside_two_sigma_highest"]) == (0.5, 0.5)
    markdown = suite_markdown({"scenarios": {"s": {"split": "tune", "runs": 1, "methods": methods}}})
    assert markdown.splitlines()[2].endswith("| 81-97% | 50% |")


@pytest.mark.parametrize(
    ("case", "options", "message"),
    [
        ("split", ["--split", "both"], "--split: must be tune or check"),
        ("seed", ["--split", "check", "--seed", "5"], "needs a seed of 100 or above"),
        ("no-suite", [], "suite: required in a suite folder"),
        ("empty", [], "no scenario files"),
        ("same-name", [], "is also the name in"),
        ("file-split", ["--split", "tune"], "--split: only for a suite folder"),
    ],
)
def test_bad_suite_input_is_one_message_and_status_2(tmp_path, suite_folder, write_yaml, case, options, message):
    target = suite_folder
    if case == "no-suite":
        data = json.loads(json.dumps(load_suite(suite_folder)[0].scenario.model_dump(mode="json")))
        del data["suite"]
        write_yaml(suite_folder, data, "z-plain.yaml")
    elif case == "empty":
        target = tmp_path / "empty"
        target.mkdir()
    elif case == "same-name":
        data = load_suite(suite_folder)[0].scenario.model_dump(mode="json")
        write_yaml(suite_folder, data, "z-copy.yaml")
    elif case == "file-split":
        target = suite_folder / "a-tune.yaml"
    output = tmp_path / "out"
    result = invoke("evaluate", target, "-o", output, "--methods", "weighted", "--quiet", *options)
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert "Traceback" not in result.output
    assert not (output / "suite.json").exists()


# --- the suite in scenarios/suite -----------------------------------------------------------------


@pytest.fixture(scope="module")
def halves():
    entries = load_suite(SUITE_FOLDER)
    return {split: [e.scenario for e in entries if e.split == split] for split in ("tune", "check")}


def test_the_suite_has_two_even_halves_on_their_seeds(halves):
    assert len(halves["tune"]) == len(halves["check"]) >= 8
    assert all(s.seed < CHECK_SEED_START for s in halves["tune"])
    assert all(s.seed >= CHECK_SEED_START for s in halves["check"])


@pytest.mark.parametrize("split", ["tune", "check"])
def test_each_half_spans_the_regimes(halves, split):
    from sdftrack.simulate.run import scenario_uavs

    scenarios = halves[split]
    uav_counts = {len(scenario_uavs(s)) for s in scenarios}
    assert {2, 3, 5, 8} <= uav_counts
    nlos = [s.measurement.nlos for s in scenarios if s.measurement.model == "error"]
    assert {"constant", "random_walk"} <= {n.bias_kind for n in nlos}
    assert any(n.multipath is not None for n in nlos)
    assert any(s.measurement.outages for s in scenarios)
    assert any(s.propagation.model == "city" for s in scenarios)
    assert any(s.measurement.model == "signal" for s in scenarios)
    assert any(s.measurement.model == "error" for s in scenarios)
    assert any(s.estimation.carrier_offset_sigma_hz == 0 for s in scenarios)  # carrier known
    assert any(s.emitter.carrier_offset.drift_hz_per_s != 0 for s in scenarios)  # drifting
    los = [s.measurement.los.sigma_hz for s in scenarios]
    assert min(los) <= 0.2 and max(los) >= 1.0
    margins = [s.measurement.power.nlos_excess_loss_db for s in scenarios if s.propagation.model != "city"]
    assert min(margins) <= 12 and max(margins) >= 25
    speeds = []
    for s in scenarios:
        if s.emitter.position_m is not None:
            speeds.append(0.0)
        elif s.emitter.route is not None:
            speeds.append(s.emitter.route.speed_mps)
    assert 0.0 in speeds and max(speeds) >= 25 and any(8 <= v <= 15 for v in speeds)
    assert any(s.emitter.route is not None and s.emitter.route.pauses for s in scenarios)  # stop-and-go
    # A far field: an emitter 30-60 km from the UAVs' start, carrier near 1 GHz, unknown offset.
    far = [s for s in scenarios if s.emitter.position_m is not None and s.estimation.carrier_offset_sigma_hz > 0]
    far = [s for s in far if np.hypot(*np.subtract(s.emitter.position_m, scenario_uavs(s)[0].start_m)) > 30e3]
    assert far and all(0.9e9 <= s.carrier_hz <= 1.3e9 for s in far)
    assert min(u.speed_mps for u in scenario_uavs(far[0])) >= 100


def test_kept_runs_stop_a_suite_before_any_work(evaluated):
    folder, output, _ = evaluated
    before = (output / "suite.json").read_text()
    result = invoke("evaluate", folder, "-o", output, "--methods", METHODS, "--workers", 1, "--quiet")
    assert result.exit_code == 2, result.output
    assert "--resume" in result.output and "--fresh" in result.output
    assert (output / "suite.json").read_text() == before
    resumed = invoke("evaluate", folder, "-o", output, "--methods", METHODS, "--resume", "--no-figures", "--quiet")
    assert resumed.exit_code == 0, resumed.output
    assert json.loads((output / "suite.json").read_text()) == json.loads(before)
