"""Never silent: a track without a single estimate over a run or a log is named, with the reason."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import make_small_scenario_dict
from typer.testing import CliRunner

from sdftrack.cli import app
from sdftrack.estimate.pipeline import Pipeline, run_methods
from sdftrack.evaluate.closed_loop import simulate_closed_loop
from sdftrack.evaluate.results import EvaluationResult, RunResult
from sdftrack.evaluate.scoring import tracking_context
from sdftrack.evaluate.store import RunStore
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.simulate.run import epoch_times, simulate

FAR_FIELD_CARRIER_HZ = 1.0e9


def far_field_dict(duration_s: float = 30.0) -> dict:
    """An emitter 50 km from three 100 m/s receivers at 1 GHz: beyond the windowed solver's range limit."""
    data = make_small_scenario_dict()
    data.update(name="far-field", carrier_hz=FAR_FIELD_CARRIER_HZ, duration_s=duration_s)
    data["emitter"] = {"altitude_m": 1.5, "position_m": [0, 50000]}
    for uav in data["uavs"]:
        uav["speed_mps"] = 100
        uav["legs"] = [{"heading_deg": uav["legs"][0]["heading_deg"] + 60, "duration_s": duration_s}]
        uav["schedule"] = [{"state": "LOS", "until_s": duration_s}]
    data["estimation"] = {"motion": "stationary"}
    return data


def test_track_names_a_graph_that_never_starts(tmp_path, write_yaml):
    """A log too short for the graph to start: `track` says so on stderr, not only an empty CSV. The far field of
    issue 14 (which used to give the same empty CSV) now estimates."""

    def track_far_field(duration_s):
        scenario_path = write_yaml(tmp_path, far_field_dict(duration_s))
        log = tmp_path / "far.csv"
        assert CliRunner().invoke(app, ["simulate", str(scenario_path), "-o", str(log)]).exit_code == 0
        estimates = tmp_path / "estimates.csv"
        outcome = CliRunner().invoke(
            app,
            ["track", str(log), "--carrier-hz", "1e9", "--method", "graph", "--motion", "stationary",
             "--carrier-offset-sigma-hz", "50", "-o", str(estimates)],
        )  # fmt: skip
        assert outcome.exit_code == 0, outcome.output
        return estimates.read_text().strip().count("\n"), outcome.stderr

    rows, stderr = track_far_field(8.0)  # fewer epochs than init_min_epochs (10)
    assert rows == 0  # the header only: nothing estimated
    assert "sdftrack track: graph: no estimate: " in stderr and "init_min_epochs" in stderr
    assert "smoother" not in stderr  # only the requested method is named
    rows, stderr = track_far_field(30.0)
    assert rows > 0 and "graph: no estimate" not in stderr


def test_evaluate_records_and_shows_tracks_without_estimate(tmp_path, write_yaml):
    path = write_yaml(tmp_path, far_field_dict())
    output = tmp_path / "out"
    outcome = CliRunner().invoke(
        app,
        ["evaluate", str(path), "-o", str(output), "--runs", "2", "--methods", "windowed,arithmetic",
         "--workers", "1", "--quiet", "--no-figures"],
    )  # fmt: skip
    assert outcome.exit_code == 0, outcome.output
    methods = json.loads((output / "metrics.json").read_text())["methods"]
    assert set(methods) == {"windowed:U1", "windowed:U2", "windowed:U3", "arithmetic"}
    assert methods["arithmetic"]["no_estimate"] == "no windowed estimate of any UAV to average"
    assert methods["arithmetic"]["coverage"] == 0.0 and methods["arithmetic"]["rmse_m"] is None
    for uav in ("U1", "U2", "U3"):
        reason = methods[f"windowed:{uav}"]["no_estimate"]
        assert "windowed fits was plausible" in reason and "20000 m" in reason  # the range limit it hit
        assert f"sdftrack evaluate: windowed:{uav}: no estimate: {reason}" in outcome.stderr
    assert "arithmetic: no estimate: no windowed estimate of any UAV to average" in outcome.stdout  # the table


def test_a_short_record_is_named_with_its_window(small_scenario):
    """One UAV heard on fewer epochs than the windowed solver's window: the others estimate, it is named."""
    measurements = simulate(small_scenario, 0).measurements
    window = small_scenario.estimation.windowed.window
    u1 = np.flatnonzero(measurements.uav == "U1")
    keep = np.sort(np.concatenate([np.flatnonzero(measurements.uav != "U1"), u1[: window - 1]]))
    tracking = run_methods(measurements.take(keep), tracking_context(small_scenario), ["windowed", "weighted"])
    assert "windowed:U2" in tracking.tracks and "weighted" in tracking.tracks
    assert tracking.no_estimate == {"windowed:U1": f"fewer DFSs ({window - 1}) than one window holds ({window})"}


class _Silent:
    """An estimator that never estimates and gives no reason."""

    def step(self, epoch):
        return {}

    def finish(self):
        return {}


class _Explains(_Silent):
    def no_estimate_reason(self, track: str) -> str | None:
        return f"{track} is switched off"


@pytest.mark.parametrize(
    ("estimator", "expected"),
    [(_Silent(), "no estimate at any of the 100 epoch(s) with measurements"), (_Explains(), "graph is switched off")],
    ids=["generic", "own reason"],
)
def test_pipeline_asks_the_estimator_and_falls_back_to_a_generic_reason(small_scenario, estimator, expected):
    pipeline = Pipeline(tracking_context(small_scenario), ["graph", "smoother"], estimators={"graph": estimator})
    for time_s, rows in simulate(small_scenario, 0).measurements.epochs():
        pipeline.step(time_s, rows)
    reasons = pipeline.no_estimate(pipeline.finish())
    assert reasons["graph"] == expected
    assert set(reasons) == {"graph", "smoother"}  # the requested ones only, not the stages they need


def test_per_uav_generic_reason_names_the_uav(small_scenario):
    pipeline = Pipeline(tracking_context(small_scenario), ["windowed"], estimators={"windowed": _Silent()})
    for time_s, rows in simulate(small_scenario, 0).measurements.epochs():
        pipeline.step(time_s, rows)
    assert pipeline.no_estimate({}) == {
        f"windowed:{uav}": f"no estimate at any of UAV {uav}'s 100 epoch(s) with measurements"
        for uav in ("U1", "U2", "U3")
    }


def _run(run: int, k: int, no_estimate: dict[str, str], estimated: bool = True) -> RunResult:
    errors = {"graph": np.full(k, 5.0)} if estimated else {}
    confusion = {"nlos_sensed_nlos": 0, "nlos_sensed_los": 0, "los_sensed_nlos": 0, "los_sensed_los": 0}
    return RunResult(run, errors, {}, {}, np.full(k, 2.0), confusion, no_estimate)


def test_summary_names_the_runs_unless_every_run_gives_the_reason(small_scenario):
    time_s = epoch_times(small_scenario)
    k = len(time_s)
    every = EvaluationResult(small_scenario, ("graph",), time_s, [_run(r, k, {"graph": "why"}, False) for r in (0, 1)])
    assert every.summary()["methods"]["graph"]["no_estimate"] == "why"
    assert every.summary()["methods"]["graph"]["coverage"] == 0.0
    some = EvaluationResult(small_scenario, ("graph",), time_s, [_run(0, k, {}), _run(1, k, {"graph": "why"}, False)])
    entry = some.summary()["methods"]["graph"]
    assert entry["no_estimate"] == "run 1: why"
    assert entry["coverage"] == 0.5 and entry["rmse_m"] == 5.0
    estimated = EvaluationResult(small_scenario, ("graph",), time_s, [_run(0, k, {})])
    assert "no_estimate" not in estimated.summary()["methods"]["graph"]


def test_the_run_store_keeps_the_reasons(tmp_path, small_scenario):
    k = len(epoch_times(small_scenario))
    store = RunStore(tmp_path)
    store.save("key", _run(3, k, {"windowed:U1": "fewer DFSs (3) than one window holds (20)"}))
    assert store.load("key")[3].no_estimate == {"windowed:U1": "fewer DFSs (3) than one window holds (20)"}


def test_closed_loop_accounts_for_the_requested_tracks_only(small_scenario_dict):
    """Every requested track has estimates or a reason; the steering method run besides is neither."""
    small_scenario_dict["guidance"] = {"enabled": True, "engage_position_std_m": 1e6}
    scenario = scenario_from_dict(small_scenario_dict)
    _, tracking = simulate_closed_loop(scenario, 0, ["windowed", "arithmetic"])  # steers by "weighted"
    expected = {f"windowed:{u}" for u in ("U1", "U2", "U3")} | {"arithmetic"}
    assert set(tracking.no_estimate) | set(tracking.tracks) == expected
    assert not set(tracking.no_estimate) & set(tracking.tracks)
