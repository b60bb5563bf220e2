"""The city scenario end to end: scenarios/city.yaml loads, the emitter drives its street route,
propagation states come from the buildings, evaluation and the city map run."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
import shapely

from sdftrack.evaluate.runner import evaluate
from sdftrack.report.city_map import city_map, state_segments
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import Geometry, emitter_route_of, scenario_uavs, simulate
from sdftrack.simulate.trajectory import GRID_STEP_S
from sdftrack.types import Propagation

CITY_YAML = Path(__file__).parents[1] / "scenarios" / "city.yaml"
FAST_METHODS = ["windowed", "arithmetic", "weighted"]


@pytest.fixture(scope="module")
def city_scenario():
    return load_scenario(CITY_YAML)


def shortened(scenario, duration_s: float, **uav_updates):
    """The scenario cut to ``duration_s``, every UAV updated with ``uav_updates``."""
    uavs = [u.model_copy(update=uav_updates) for u in scenario_uavs(scenario)]
    return scenario.model_copy(update={"duration_s": duration_s, "uavs": uavs})


def los_share(simulation) -> float:
    return float(np.mean(simulation.true_propagation == Propagation.LOS))


# --- the scenario file ------------------------------------------------------------------------------


def test_city_yaml_is_the_papers_hypothetical_city(city_scenario):
    scenario = city_scenario
    grid = scenario.city.grid
    assert scenario.propagation.model == "city"
    assert scenario.measurement.model == "error"
    assert scenario.carrier_hz == pytest.approx(900e6)
    assert 300 <= grid.blocks_x * grid.blocks_y * grid.buildings_per_block <= 5000
    assert 15 <= grid.street_width_m <= 20
    assert grid.height_mean_m - grid.height_sigma_m >= 10 and grid.height_mean_m + grid.height_sigma_m <= 40
    assert scenario.city.route is not None
    assert scenario.emitter.position_m is None and scenario.emitter.route is None
    uavs = scenario_uavs(scenario)
    assert len(uavs) >= 3
    assert len({u.start_m for u in uavs}) == 1  # launched from one point
    geometry = Geometry(scenario)
    first_headings = [np.degrees(np.arctan2(*geometry.uav_trajectories[u.id].velocity_mps[0, :2])) for u in uavs]
    assert len({round(h) for h in first_headings}) == len(uavs)  # each its own search direction
    assert not scenario.guidance.enabled  # the paper's open loop unless switched on


def test_city_yaml_simulates_with_a_mix_of_states(city_scenario):
    scenario = shortened(city_scenario, 120.0)
    simulation = simulate(scenario, 0)
    n_uavs = len(scenario_uavs(scenario))
    assert len(simulation.measurements) == 120 * n_uavs
    assert np.all(np.isfinite(simulation.measurements.doppler_hz))
    shares = np.bincount(simulation.true_propagation, minlength=3) / len(simulation.true_propagation)
    assert np.all(shares > 0.02)  # LOS, OLOS and NLOS all occur
    # The reported state is the geometric one of each ray.
    geometry = Geometry(scenario)
    truth = simulation.truth
    for uav, states in truth.propagation.items():
        expected = geometry.city.propagation_states(truth.emitter_position_m, truth.uav_position_m[uav], 900e6)
        np.testing.assert_array_equal(states, expected)


def test_los_share_falls_as_the_uavs_fly_lower(city_scenario):
    shares = [los_share(simulate(shortened(city_scenario, 150.0, altitude_m=alt), 0)) for alt in (600, 300, 150, 80)]
    assert all(high > low for high, low in itertools.pairwise(shares)), shares
    assert shares[0] > 0.2 and shares[-1] < 0.1


def test_los_share_of_the_scenario_is_meaningful(city_scenario):
    simulation = simulate(shortened(city_scenario, 300.0), 0)
    assert 0.2 <= los_share(simulation) <= 0.6


# --- the emitter on the streets ----------------------------------------------------------------------


def test_emitter_drives_the_city_route_on_the_streets(city_scenario):
    geometry = Geometry(city_scenario)
    route = emitter_route_of(city_scenario, geometry)
    city = geometry.city
    spec = city_scenario.city.route
    np.testing.assert_allclose(route.waypoints_m[0], city.snap_to_street(spec.start_m))
    np.testing.assert_allclose(route.waypoints_m[-1], city.snap_to_street(spec.end_m))
    trajectory = geometry.emitter
    np.testing.assert_allclose(trajectory.position_m[0, :2], route.waypoints_m[0])
    np.testing.assert_allclose(trajectory.position_m[-1, :2], route.waypoints_m[-1])
    assert np.all(trajectory.position_m[:, 2] == city_scenario.emitter.altitude_m)

    # Every position of the fine trajectory grid is outside every footprint, at least a half street clear.
    footprints, _ = city.footprints()
    points = shapely.points(trajectory.position_m[:, :2])
    tree = shapely.STRtree(footprints)
    assert tree.query(points, predicate="intersects").size == 0
    grid = city_scenario.city.grid
    clearance_m = tree.query_nearest(points, return_distance=True)[1]
    assert clearance_m.min() >= grid.street_width_m / 2 + grid.setback_m - 1e-6
    # ... and on a street centre line: x or y is a centre line's.
    pitch_m = grid.block_size_m + grid.street_width_m
    offset = (trajectory.position_m[:, :2] - np.asarray(grid.origin_m)) / pitch_m
    on_line = np.isclose(offset, np.rint(offset), atol=1e-6).any(axis=1)
    assert on_line.all()


def test_emitter_stops_at_the_junctions(city_scenario):
    geometry = Geometry(city_scenario)
    route = emitter_route_of(city_scenario, geometry)
    spec = city_scenario.city.route
    assert len(route.pauses) >= 5 and all(p.duration_s == spec.stop_at_junctions_s for p in route.pauses)
    trajectory = geometry.emitter
    speed = np.linalg.norm(trajectory.velocity_mps, axis=1)
    driving = speed > 0
    np.testing.assert_allclose(speed[driving], spec.speed_mps)
    junctions = geometry.city.junctions_m
    for pause in route.pauses:
        waypoint = np.asarray(route.waypoints_m[pause.at_waypoint])
        assert np.min(np.linalg.norm(junctions - waypoint, axis=1)) < 1e-6  # a stop is at a junction
        standing = ~driving & np.all(np.abs(trajectory.position_m[:, :2] - waypoint) < 1e-6, axis=1)
        assert standing.sum() * GRID_STEP_S >= spec.stop_at_junctions_s - 2 * GRID_STEP_S


# --- evaluation and the map ---------------------------------------------------------------------------


def test_city_evaluation_runs_end_to_end_with_sane_errors(city_scenario, tmp_path):
    result = evaluate(shortened(city_scenario, 200.0), FAST_METHODS, runs=1)
    summary = result.summary()["methods"]
    for name in ("arithmetic", "weighted"):
        assert summary[name]["coverage"] > 0.8
        assert 5.0 < summary[name]["mean_error_m"] < 1000.0
    path = tmp_path / "city_map.png"
    city_map(result, path)
    assert path.stat().st_size > 10_000


def test_city_map_needs_a_city(small_scenario, tmp_path):
    result = evaluate(small_scenario, ["windowed"], runs=1)
    with pytest.raises(ValueError, match="city"):
        city_map(result, tmp_path / "x.png")


def test_state_segments_colour_each_epoch():
    position = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0]])
    segments, colours = state_segments(position, np.array([Propagation.LOS, Propagation.NLOS, Propagation.OLOS]))
    assert segments.shape == (2, 2, 2)
    assert colours == ["tab:green", "tab:red"]
