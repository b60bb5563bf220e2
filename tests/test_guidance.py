"""Closed-loop guidance: the law, the rate-limited flight, the closed-loop runner, and that it pays off."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from sdftrack.estimate.pipeline import run_methods
from sdftrack.evaluate.closed_loop import simulate_closed_loop, steering_methods
from sdftrack.evaluate.runner import evaluate, tracking_context
from sdftrack.evaluate.store import RunStore
from sdftrack.scenario.guidance_schema import GuidanceSpec
from sdftrack.scenario.load import load_scenario, scenario_from_dict
from sdftrack.scenario.schema import MeasurementSpec
from sdftrack.simulate.guidance import (
    bearing_rad,
    fly_toward,
    guidance_command,
    spread_force,
    worst_position_std_m,
    wrap_angle_rad,
)
from sdftrack.simulate.measurement import ErrorModelSource, UavKinematics
from sdftrack.simulate.run import Geometry, simulate
from sdftrack.simulate.trajectory import GRID_STEP_S, SampledTrajectory
from sdftrack.types import Propagation

CITY_YAML = Path(__file__).parents[1] / "scenarios" / "city.yaml"
FAST_METHODS = ["windowed", "arithmetic", "weighted"]
SPEED_MPS = 30.0
TURN_RATE_RAD_S = np.radians(6.0)
TURN_RADIUS_M = SPEED_MPS / TURN_RATE_RAD_S  # ~286 m
EXACT = np.zeros((2, 2))


def spec(**overrides) -> GuidanceSpec:
    return GuidanceSpec(enabled=True, **overrides)


def fly_guided_tracks(starts_m, headings_rad, guidance: GuidanceSpec, duration_s: float, covariance=EXACT):
    """UAVs steered round a known emitter at the origin: every grid point, positions (U, M, 2), headings (U, M)."""
    emitter = np.zeros(2)
    position = np.array(starts_m, float)
    heading = np.array(headings_rad, float)
    steps = round(guidance.update_interval_s / GRID_STEP_S)
    track_xy, track_heading = [position[:, None].copy()], [heading[:, None].copy()]
    for _ in range(round(duration_s / guidance.update_interval_s)):
        bearings = np.array([bearing_rad(p, emitter) for p in position])
        xy_parts, heading_parts = [], []
        for u in range(len(position)):
            command = guidance_command(
                position[u], emitter, covariance, np.delete(bearings, u), guidance, TURN_RADIUS_M
            )
            h, xy = fly_toward(
                position[u], heading[u], command.heading_rad, SPEED_MPS, TURN_RATE_RAD_S, steps, GRID_STEP_S
            )
            xy_parts.append(xy[1:])
            heading_parts.append(h[1:])
        position = np.array([xy[-1] for xy in xy_parts])
        heading = np.array([h[-1] for h in heading_parts])
        track_xy.append(np.stack(xy_parts))
        track_heading.append(np.stack(heading_parts))
    return np.concatenate(track_xy, axis=1), np.concatenate(track_heading, axis=1)


# --- schema ---------------------------------------------------------------------------------------


def test_guidance_is_off_by_default_and_strict(small_scenario):
    assert small_scenario.guidance == GuidanceSpec()
    assert not GuidanceSpec().enabled
    with pytest.raises(ValidationError, match="standof_m"):
        GuidanceSpec(standof_m=100.0)  # misspelt: extra fields are refused
    with pytest.raises(ValidationError, match="spread_gain"):
        GuidanceSpec(spread_gain=1.5)
    with pytest.raises(ValidationError):
        GuidanceSpec().enabled = True  # frozen
    for name, field in GuidanceSpec.model_fields.items():
        assert field.description and "[" in field.description, name


def test_scenario_takes_a_guidance_section(small_scenario_dict):
    small_scenario_dict["guidance"] = {"enabled": True, "standoff_m": 250.0}
    scenario = scenario_from_dict(small_scenario_dict)
    assert scenario.guidance.enabled and scenario.guidance.standoff_m == 250.0


# --- flight at the turn-rate limit ------------------------------------------------------------------


def test_fly_toward_respects_the_turn_rate_limit_and_turns_the_short_way():
    start = np.radians(10.0)
    heading, xy = fly_toward((0.0, 0.0), start, np.radians(-60.0), SPEED_MPS, TURN_RATE_RAD_S, 1000, GRID_STEP_S)
    step_turn = np.diff(heading)
    assert np.all(np.abs(step_turn) <= TURN_RATE_RAD_S * GRID_STEP_S * (1 + 1e-12))
    assert np.all(step_turn <= 0)  # left, the short way (70 deg), not right (290 deg)
    assert wrap_angle_rad(heading[-1] - np.radians(-60.0)) == pytest.approx(0.0, abs=1e-12)
    # 70 deg at 6 deg/s: the turn takes 11.7 s, then the heading holds.
    assert np.flatnonzero(step_turn < 0)[-1] * GRID_STEP_S == pytest.approx(70.0 / 6.0, abs=2 * GRID_STEP_S)
    np.testing.assert_allclose(np.linalg.norm(np.diff(xy, axis=0), axis=1), SPEED_MPS * GRID_STEP_S, rtol=1e-6)


def test_fly_toward_turns_on_a_circle_of_the_turn_radius():
    heading, xy = fly_toward((0.0, 0.0), 0.0, np.pi - 1e-9, SPEED_MPS, TURN_RATE_RAD_S, 1500, GRID_STEP_S)
    # Half a right turn from north: ends 2 turn radii east, flying south.
    turned = np.flatnonzero(np.abs(np.diff(heading)) > 0)[-1] + 1
    np.testing.assert_allclose(xy[turned], (2 * TURN_RADIUS_M, 0.0), atol=0.05)


def test_closed_loop_paths_respect_the_turn_rate_limit(small_scenario):
    scenario = small_scenario.model_copy(update={"guidance": spec(engage_position_std_m=5000.0, start_s=10.0)})
    simulation, _ = simulate_closed_loop(scenario, 0, FAST_METHODS)
    interval_s = scenario.measurement.interval_s
    for uav in scenario.uavs:
        velocity = simulation.truth.uav_velocity_mps[uav.id]
        heading = np.unwrap(np.arctan2(velocity[:, 0], velocity[:, 1]))
        assert np.all(np.abs(np.diff(heading)) <= np.radians(uav.turn_rate_deg_s) * interval_s * (1 + 1e-9))
        np.testing.assert_allclose(np.linalg.norm(velocity[:, :2], axis=1), uav.speed_mps)


# --- the law ------------------------------------------------------------------------------------------


def test_single_uav_on_its_orbit_flies_abeam():
    guidance = spec(standoff_m=300.0, orbit_factor=1.5)
    radius_m = 1.5 * 300.0
    for bearing_deg in (0.0, 37.0, 135.0, 250.0):
        phi = np.radians(bearing_deg)
        uav = radius_m * np.array([np.sin(phi), np.cos(phi)])
        command = guidance_command(uav, (0.0, 0.0), EXACT, [], guidance, TURN_RADIUS_M * 0.5)
        to_emitter = bearing_rad(uav, (0.0, 0.0))
        assert command.orbit_radius_m == pytest.approx(radius_m)
        # Perpendicular to the bearing, the emitter on the right (clockwise orbit).
        assert wrap_angle_rad(command.heading_rad - to_emitter) == pytest.approx(-np.pi / 2, abs=1e-9)
    ccw_spec = spec(standoff_m=300.0, orbit_factor=1.5, orbit_direction="counterclockwise")
    ccw = guidance_command(uav, (0.0, 0.0), EXACT, [], ccw_spec, 0.0)
    assert wrap_angle_rad(ccw.heading_rad - bearing_rad(uav, (0.0, 0.0))) == pytest.approx(np.pi / 2, abs=1e-9)


def test_single_uav_closes_in_from_afar_and_backs_out_from_close():
    guidance = spec(standoff_m=300.0)
    far = guidance_command((0.0, 5000.0), (0.0, 0.0), EXACT, [], guidance, TURN_RADIUS_M)
    towards = np.cos(far.heading_rad - bearing_rad((0.0, 5000.0), (0.0, 0.0)))
    assert towards > 0.9  # nearly straight in from ten orbit radii
    between = guidance_command((0.0, 350.0), (0.0, 0.0), EXACT, [], guidance, TURN_RADIUS_M)
    assert np.cos(between.heading_rad - bearing_rad((0.0, 350.0), (0.0, 0.0))) < 0  # outward, still turning round
    assert not between.backing_out


def test_stand_off_grows_with_the_uncertainty_and_inside_it_the_uav_backs_out():
    guidance = spec(standoff_m=300.0, standoff_sigma_gain=2.0)
    covariance = np.diag([100.0**2, 40.0**2])
    assert worst_position_std_m(covariance) == pytest.approx(100.0)
    assert np.isnan(worst_position_std_m(np.full((4, 4), np.nan)))
    command = guidance_command((0.0, 450.0), (0.0, 0.0), covariance, [], guidance, TURN_RADIUS_M)
    assert command.standoff_m == pytest.approx(500.0)
    assert command.backing_out
    assert wrap_angle_rad(command.heading_rad - 0.0) == pytest.approx(0.0, abs=1e-12)  # due north: straight away
    assert command.orbit_radius_m >= command.standoff_m


@pytest.mark.parametrize(
    ("start_m", "heading_deg"),
    [((4000.0, 0.0), 270.0), ((0.0, 3000.0), 180.0), ((0.0, 3000.0), 0.0), ((-2500.0, -2500.0), 45.0),
     ((1500.0, 200.0), 250.0)],
)  # fmt: skip
def test_stand_off_is_kept_when_closing_in_at_the_turn_rate_limit(start_m, heading_deg):
    guidance = spec(standoff_m=300.0, update_interval_s=1.0)
    xy, _ = fly_guided_tracks([start_m], [np.radians(heading_deg)], guidance, 600.0)
    range_m = np.linalg.norm(xy[0], axis=1)
    assert range_m.min() >= 300.0
    # ... and settles on an orbit round the emitter, outside the stand-off.
    assert range_m[-3000:].min() > 300.0 and range_m[-3000:].max() < 1.5 * 300.0 * 1.25


def test_stand_off_with_uncertainty_is_kept_too():
    covariance = np.diag([80.0**2, 80.0**2])
    guidance = spec(standoff_m=250.0, standoff_sigma_gain=2.0)
    xy, _ = fly_guided_tracks([(0.0, 3000.0)], [np.pi], guidance, 500.0, covariance=covariance)
    assert np.linalg.norm(xy[0], axis=1).min() >= 250.0 + 2 * 80.0


def test_spread_force_vanishes_for_even_bearings_and_pushes_crowded_ones_apart():
    for n in (2, 3, 5):
        bearings = np.linspace(0, 2 * np.pi, n, endpoint=False) + 0.3
        for i in range(n):
            assert spread_force(bearings[i], np.delete(bearings, i)) == pytest.approx(0.0, abs=1e-12)
    assert spread_force(0.0, []) == 0.0
    # Neighbours just counterclockwise of it (smaller bearings) push it clockwise, and vice versa.
    assert spread_force(0.2, [0.0, 0.1]) > 0.5
    assert spread_force(-0.2, [0.0, 0.1]) < -0.5


def test_crowded_uavs_split_their_orbit_radii():
    guidance = spec(standoff_m=300.0, spread_gain=0.3)
    emitter = np.zeros(2)
    radius_m = 450.0
    phis = np.radians([40.0, 50.0, 60.0])  # three UAVs bunched on the orbit
    uavs = radius_m * np.stack([np.sin(phis), np.cos(phis)], axis=1)
    bearings = np.array([bearing_rad(p, emitter) for p in uavs])
    commands = [guidance_command(uavs[u], emitter, EXACT, np.delete(bearings, u), guidance, 0.0) for u in range(3)]
    radii = [c.orbit_radius_m for c in commands]
    # Clockwise orbit: the one ahead (largest bearing) tightens and runs away, the one behind widens.
    assert radii[2] < radii[1] < radii[0]
    assert radii[2] >= commands[2].standoff_m


def test_several_uavs_spread_their_bearings_round_the_emitter():
    guidance = spec(standoff_m=300.0, spread_gain=0.3)
    phis = np.radians([200.0, 210.0, 215.0])
    starts = 800.0 * np.stack([np.sin(phis), np.cos(phis)], axis=1)
    xy, _ = fly_guided_tracks(starts, phis + np.pi, guidance, 900.0)

    def smallest_gap_deg(points):
        angles = np.sort(np.mod(np.degrees(np.arctan2(points[:, 0], points[:, 1])), 360.0))
        return float(np.min(np.diff(np.concatenate([angles, angles[:1] + 360.0]))))

    assert smallest_gap_deg(starts) < 10.0
    assert smallest_gap_deg(xy[:, -1]) > 90.0  # evenly spread would be 120
    assert np.linalg.norm(xy, axis=2).min() >= 300.0


def test_steering_prefers_the_graph_when_it_runs():
    assert steering_methods(GuidanceSpec(), ["windowed", "weighted"]) == ("weighted",)
    assert steering_methods(GuidanceSpec(), ["graph"]) == ("graph", "weighted")
    assert steering_methods(GuidanceSpec(steering_method="arithmetic"), ["graph"]) == ("arithmetic",)


# --- the closed-loop runner ---------------------------------------------------------------------------


def test_error_model_one_epoch_at_a_time_draws_what_the_batch_source_draws():
    spec_ = MeasurementSpec()
    n = 400
    rng = np.random.default_rng(3)
    # Stretches of every state, NLOS ones long enough for the correlated bias.
    states = np.repeat(rng.integers(0, 3, size=40), rng.integers(1, 20, size=40))[:n]
    n = len(states)
    time_s = np.arange(n) + 0.5
    uav = np.column_stack([30.0 * time_s, 500.0 + 0 * time_s, 300.0 + 0 * time_s])
    uav_velocity = np.tile([30.0, 0.0, 0.0], (n, 1))
    emitter = np.tile([1000.0, 1500.0, 1.5], (n, 1))
    still = np.zeros((n, 3))
    offset = np.zeros(n)
    dummy = SampledTrajectory(time_s, uav, uav_velocity)
    batch = ErrorModelSource(spec_, 900e6).measure(
        UavKinematics(time_s, uav, uav_velocity, emitter, still, offset, states, dummy, dummy),
        np.random.default_rng(11),
    )
    epochs = ErrorModelSource(spec_, 900e6).run(n, np.random.default_rng(11))
    one_by_one = []
    for k in range(n):
        epoch = slice(k, k + 1)
        kinematics = UavKinematics(
            time_s[epoch], uav[epoch], uav_velocity[epoch], emitter[epoch], still[epoch], offset[epoch], states[epoch],
            dummy, dummy,
        )  # fmt: skip
        one_by_one.append(epochs.measure(kinematics))
    np.testing.assert_array_equal(np.concatenate([o.doppler_hz for o in one_by_one]), batch.doppler_hz)
    np.testing.assert_array_equal(np.concatenate([o.power_dbm for o in one_by_one]), batch.power_dbm)
    assert np.sum(states == Propagation.NLOS) > 50


@pytest.mark.parametrize("fixture", ["small_scenario", "small_moving_scenario"])
def test_closed_loop_without_guidance_is_the_open_loop_run(request, fixture):
    scenario = request.getfixturevalue(fixture)
    geometry = Geometry(scenario)
    open_simulation = simulate(scenario, 1, geometry)
    open_tracking = run_methods(open_simulation.measurements, tracking_context(scenario), FAST_METHODS)
    simulation, tracking = simulate_closed_loop(scenario, 1, FAST_METHODS, geometry)
    for field in ("time_s", "uav", "position_m", "velocity_mps", "doppler_hz", "power_dbm", "propagation_cue"):
        np.testing.assert_array_equal(
            getattr(simulation.measurements, field), getattr(open_simulation.measurements, field)
        )
    np.testing.assert_array_equal(simulation.true_doppler_hz, open_simulation.true_doppler_hz)
    np.testing.assert_array_equal(simulation.true_propagation, open_simulation.true_propagation)
    np.testing.assert_array_equal(tracking.sensed_state, open_tracking.sensed_state)
    assert list(tracking.tracks) == list(open_tracking.tracks)
    for name, track in open_tracking.tracks.items():
        np.testing.assert_array_equal(tracking.tracks[name].state, track.state)


def test_closed_loop_without_guidance_is_the_open_loop_run_in_the_city():
    scenario = load_scenario(CITY_YAML).model_copy(update={"duration_s": 60.0})
    open_simulation = simulate(scenario, 0)
    simulation, _ = simulate_closed_loop(scenario, 0, ["windowed"])
    np.testing.assert_array_equal(simulation.measurements.doppler_hz, open_simulation.measurements.doppler_hz)
    np.testing.assert_array_equal(simulation.true_propagation, open_simulation.true_propagation)


def test_closed_loop_steers_and_reports_like_the_open_loop(small_scenario, tmp_path):
    from sdftrack.report.figures import write_figures

    # The stand-off is not widened by the estimate's std here: with the fused stds honest (wider since
    # issue 14 F) the stand-off grew and one UAV's windowed solver got no fix in the guided runs, and
    # this test compares what is reported, not how far out the UAVs orbit.
    guidance = spec(engage_position_std_m=2000.0, start_s=20.0, standoff_sigma_gain=0.0)
    guided = small_scenario.model_copy(update={"guidance": guidance})
    result = evaluate(guided, FAST_METHODS, runs=2)
    baseline = evaluate(small_scenario, FAST_METHODS, runs=2)
    assert result.track_names == baseline.track_names
    assert set(result.summary()["methods"]) == set(baseline.summary()["methods"])
    truth, open_truth = result.example[0].truth, baseline.example[0].truth
    before = truth.time_s < 20.0
    moved = False
    for uav, position in truth.uav_position_m.items():
        np.testing.assert_array_equal(position[before], open_truth.uav_position_m[uav][before])  # search phase
        moved |= not np.allclose(position[~before], open_truth.uav_position_m[uav][~before])
    assert moved
    assert len(write_figures(result, tmp_path)) >= 1


def test_closed_loop_runs_through_the_runner_store_resume_and_workers(small_scenario, tmp_path):
    """A guided scenario interrupted and resumed, on two workers, gives the uninterrupted serial result."""
    # The stand-off is not widened by the estimate's std here: with the fused stds honest (wider since
    # issue 14 F) the stand-off grew and one UAV's windowed solver got no fix in the guided runs, and
    # this test compares what is reported, not how far out the UAVs orbit.
    guidance = spec(engage_position_std_m=2000.0, start_s=20.0, standoff_sigma_gain=0.0)
    guided = small_scenario.model_copy(update={"guidance": guidance})
    serial = evaluate(guided, FAST_METHODS, runs=3)
    store = RunStore(tmp_path / "run-store")

    def interrupt_after_one(done: int, total: int) -> None:
        if done >= 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        evaluate(guided, FAST_METHODS, runs=3, store=store, progress=interrupt_after_one)
    resumed = evaluate(guided, FAST_METHODS, runs=3, workers=2, store=store, resume=True)
    assert resumed.resumed_runs >= 1
    assert json.dumps(resumed.summary()) == json.dumps(serial.summary())
    moved = any(
        not np.array_equal(position, serial.example[0].truth.uav_position_m[uav])
        for uav, position in evaluate(small_scenario, FAST_METHODS, runs=1).example[0].truth.uav_position_m.items()
    )
    assert moved  # the runs were closed loop: the steered paths differ from the scenario paths


def test_closed_loop_takes_the_signal_level_source(small_scenario_dict):
    small_scenario_dict["measurement"]["model"] = "signal"
    small_scenario_dict["measurement"]["signal"] = {"sample_rate_hz": 2000.0}
    small_scenario_dict["duration_s"] = 20
    for uav in small_scenario_dict["uavs"]:
        uav["legs"] = [{"heading_deg": leg["heading_deg"], "duration_s": 10} for leg in uav["legs"]]
        uav["schedule"] = [{"state": "LOS", "until_s": 20}]
    small_scenario_dict["guidance"] = {"enabled": True, "engage_position_std_m": 1e6}
    scenario = scenario_from_dict(small_scenario_dict)
    simulation, _ = simulate_closed_loop(scenario, 0, ["windowed"])
    assert len(simulation.measurements) == 20 * 3
    assert np.isfinite(simulation.measurements.doppler_hz).mean() > 0.9


# --- it pays off -------------------------------------------------------------------------------------


@pytest.mark.accuracy
def test_closed_loop_beats_open_loop_in_the_city():
    """Same seeds, a shortened city scenario: the steered UAVs reach a lower time-averaged error."""
    scenario = load_scenario(CITY_YAML).model_copy(update={"duration_s": 300.0, "seed": 5})
    guidance = scenario.guidance
    open_loop = scenario.model_copy(update={"guidance": guidance.model_copy(update={"enabled": False})})
    closed_loop = scenario.model_copy(update={"guidance": guidance.model_copy(update={"enabled": True})})
    open_summary = evaluate(open_loop, FAST_METHODS, runs=2).summary()["methods"]
    closed_summary = evaluate(closed_loop, FAST_METHODS, runs=2).summary()["methods"]
    for name in ("arithmetic", "weighted"):
        assert closed_summary[name]["mean_error_m"] < open_summary[name]["mean_error_m"], name
