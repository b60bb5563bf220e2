"""Issue #14's targets on the check half of the scenario suite (docs/suite.md), computed here.

The check half (``scenarios/suite/c*.yaml``, seeds 100 and above) is never tuned on: these tests
only measure it. They run ``TEST_RUNS`` Monte Carlo runs per scenario (docs/suite.md's table has
10) and assert each target with a stated margin for the Monte Carlo noise of so few runs:
ratios may exceed their target by ``RATIO_MARGIN``, shares miss theirs by ``SHARE_MARGIN``.

A target the current build misses is marked ``xfail(strict=True)`` with the value measured here,
so it cannot pass unnoticed: once it is met, the test reports XPASS as a failure and the mark
must go.
"""

from __future__ import annotations

import statistics
from pathlib import Path

import pytest

from sdftrack.evaluate.parallel import local_executor
from sdftrack.evaluate.runner import evaluate
from sdftrack.evaluate.suite import evaluate_suite, load_suite
from sdftrack.methods import EKF, WINDOWED, method_of
from sdftrack.report.suite import suite_rows, uav_coverage_keys
from sdftrack.scenario.load import load_scenario

pytestmark = pytest.mark.accuracy

ROOT = Path(__file__).resolve().parents[1]
SUITE_FOLDER = ROOT / "scenarios" / "suite"
#: Runs per scenario in this test (runs 0 and 1 of each scenario's own seed); the docs table has 10.
TEST_RUNS = 2
#: Every method, as docs/suite.md's table runs them (the graph's stages need nearly all anyway), so
#: these runs are runs 0 and 1 of that table.
METHODS = "all"
#: A ratio target t is asserted as <= t * RATIO_MARGIN (Monte Carlo noise of TEST_RUNS runs).
RATIO_MARGIN = 1.05
#: A share target is asserted this much looser [-].
SHARE_MARGIN = 0.02
CHECK_NAMES = [entry.name for entry in load_suite(SUITE_FOLDER, "check")]


def _runs_note(values: str) -> str:
    return f"#14 target not met yet: measured {values} on runs 0-{TEST_RUNS - 1} of each check scenario"


#: The graph's 2σ coverage target 85-98 %, asserted with the margin (at most 99 %: 100 % is a
#: covariance too wide to be honest).
COVERAGE_RANGE = (0.85 - SHARE_MARGIN, 0.98 + SHARE_MARGIN / 2)

# Measured misses of the current build on runs 0-1 (docs/suite.md has runs 0-9), per target and
# scenario: "graph in 2σ" and "NLOS recall / false alarms" of suite.json.
COVERAGE_MISSES: dict[str, str] = {
    "c01-stationary-2uav-unknown-carrier": "100.0% in 2σ",
    "c02-stopgo-8uav-nlos-heavy": "65.5% in 2σ",
    "c03-corners-uturn-5uav-spell": "62.0% in 2σ",
    "c04-fast-3uav-drift": "74.3% in 2σ",
    "c05-dropouts-4uav": "39.0% in 2σ",
    "c07-farfield-5uav": "100.0% in 2σ",
    "c08-signal-5uav-stopgo": "100.0% in 2σ",
}
#: #14 F: every windowed and EKF track's 2σ coverage 80-98 %, asserted with the margin.
UAV_COVERAGE_RANGE = (0.80 - SHARE_MARGIN, 0.98 + SHARE_MARGIN / 2)
#: Measured misses of the per-UAV methods on runs 0-1: (scenario, method) -> the range over the UAVs.
UAV_COVERAGE_MISSES: dict[tuple[str, str], str] = {
    ("c01-stationary-2uav-unknown-carrier", WINDOWED): "windowed in 2σ 66% (one UAV with a fix)",
    ("c03-corners-uturn-5uav-spell", WINDOWED): "windowed in 2σ 73-96% over the UAVs",
    ("c04-fast-3uav-drift", WINDOWED): "windowed in 2σ 29-78% over the UAVs",
    ("c05-dropouts-4uav", WINDOWED): "windowed in 2σ 46-92% over the UAVs",
    ("c07-farfield-5uav", WINDOWED): "windowed in 2σ 0-56% over the UAVs",
    ("c02-stopgo-8uav-nlos-heavy", EKF): "EKF in 2σ 69-95% over the UAVs",
    ("c03-corners-uturn-5uav-spell", EKF): "EKF in 2σ 66-84% over the UAVs",
    ("c04-fast-3uav-drift", EKF): "EKF in 2σ 43-78% over the UAVs",
    ("c05-dropouts-4uav", EKF): "EKF in 2σ 46-79% over the UAVs",
    ("c07-farfield-5uav", EKF): "EKF in 2σ 11-68% over the UAVs",
    ("c08-signal-5uav-stopgo", EKF): "EKF in 2σ 69-95% over the UAVs",
}
SENSING_MISSES: dict[str, str] = {}


def _per_scenario(misses: dict[str, str]) -> list:
    return [
        pytest.param(name, marks=pytest.mark.xfail(strict=True, reason=_runs_note(misses[name])))
        if name in misses
        else name
        for name in CHECK_NAMES
    ]


def _per_uav_method(misses: dict[tuple[str, str], str]) -> list:
    cases = [(name, method) for name in CHECK_NAMES for method in (WINDOWED, EKF)]
    return [
        pytest.param(*case, marks=pytest.mark.xfail(strict=True, reason=_runs_note(misses[case])))
        if case in misses
        else case
        for case in cases
    ]


@pytest.fixture(scope="module")
def check_summary() -> dict:
    """The suite summary (suite.json) of the check half, TEST_RUNS runs each, on two worker processes."""
    entries = load_suite(SUITE_FOLDER, "check")
    return evaluate_suite(entries, METHODS, runs=TEST_RUNS, executor=local_executor(2)).summary()


@pytest.fixture(scope="module")
def check_rows(check_summary) -> dict[str, dict]:
    """The suite rows of the check half."""
    return suite_rows(check_summary)


def _ratio(row: dict, key: str) -> float:
    """A scenario's ratio; a failed scenario or a method without estimate counts as infinite."""
    value = None if "failed" in row else row[key]
    return float("inf") if value is None else value


def test_every_check_scenario_evaluates(check_rows):
    failed = {name: row["failed"] for name, row in check_rows.items() if "failed" in row}
    assert not failed


@pytest.mark.xfail(strict=True, reason=_runs_note("graph RMSE/bound median 2.25"))
def test_graph_median_ratio_to_the_bound(check_rows):
    median = statistics.median(_ratio(row, "graph_rmse_over_bound") for row in check_rows.values())
    assert median <= 1.2 * RATIO_MARGIN


@pytest.mark.xfail(strict=True, reason=_runs_note("graph RMSE/bound worst 5.20 (c03)"))
def test_graph_worst_ratio_to_the_bound(check_rows):
    assert max(_ratio(row, "graph_rmse_over_bound") for row in check_rows.values()) <= 2.0 * RATIO_MARGIN


def test_smoother_worst_ratio_to_the_bound(check_rows):
    assert max(_ratio(row, "smoother_rmse_over_bound") for row in check_rows.values()) <= 0.8 * RATIO_MARGIN


@pytest.mark.parametrize("name", _per_scenario(COVERAGE_MISSES))
def test_graph_two_sigma_coverage(check_rows, name):
    row = check_rows[name]
    assert "failed" not in row, row.get("failed")
    low, high = COVERAGE_RANGE
    assert low <= row["graph_inside_two_sigma"] <= high


@pytest.mark.parametrize(("name", "method"), _per_uav_method(UAV_COVERAGE_MISSES))
def test_per_uav_two_sigma_coverage(check_summary, check_rows, name, method):
    row = check_rows[name]
    assert "failed" not in row, row.get("failed")
    lowest, highest = (row[key] for key in uav_coverage_keys(method))
    if lowest is None:
        # No track of this method estimated: each must say why in metrics.json (never silent).
        tracks = {n: e for n, e in check_summary["scenarios"][name]["methods"].items() if method_of(n) == method}
        assert tracks and all("no_estimate" in entry for entry in tracks.values()), tracks
        return
    low, high = UAV_COVERAGE_RANGE
    assert low <= lowest and highest <= high


@pytest.mark.parametrize("name", _per_scenario(SENSING_MISSES))
def test_nlos_sensing(check_rows, name):
    row = check_rows[name]
    assert "failed" not in row, row.get("failed")
    assert row["nlos_recall"] >= 0.95 - SHARE_MARGIN
    assert row["nlos_false_alarm_rate"] <= 0.03 + SHARE_MARGIN


@pytest.fixture(scope="module")
def paper_methods() -> dict[str, dict]:
    scenario = load_scenario(ROOT / "scenarios" / "paper.yaml")
    return evaluate(scenario, METHODS, runs=TEST_RUNS, workers=2).summary()["methods"]


def test_paper_graph_within_its_bound(paper_methods):
    assert paper_methods["graph"]["rmse_over_bound"] <= 1.5 * RATIO_MARGIN


def test_paper_graph_ten_times_better_than_the_weighted_mean(paper_methods):
    assert paper_methods["weighted"]["rmse_m"] / paper_methods["graph"]["rmse_m"] >= 10 / RATIO_MARGIN
