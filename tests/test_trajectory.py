"""True trajectories: UAV legs and waypoints, emitter routes with pauses, fleets."""

from __future__ import annotations

import numpy as np
import pytest

from sdftrack.scenario.schema import UAV, Emitter, UAVFleet
from sdftrack.simulate.trajectory import GRID_STEP_S, emitter_trajectory, expand_fleet, uav_trajectory


def headings_deg(velocity_mps: np.ndarray) -> np.ndarray:
    """Heading clockwise from north [deg] of ENU velocities."""
    return np.degrees(np.arctan2(velocity_mps[..., 0], velocity_mps[..., 1]))


def wrap_deg(angle: np.ndarray | float) -> np.ndarray:
    return (np.asarray(angle) + 180.0) % 360.0 - 180.0


def legs_uav(legs, turn_rate_deg_s=6.0, speed_mps=25.0, start=(100.0, -50.0), altitude_m=300.0) -> UAV:
    return UAV(
        id="A",
        start_m=start,
        altitude_m=altitude_m,
        speed_mps=speed_mps,
        legs=[{"heading_deg": h, "duration_s": d} for h, d in legs],
        turn_rate_deg_s=turn_rate_deg_s,
    )


# --- legs ---------------------------------------------------------------------------------


LEG_CASES = [
    # (legs, turn rate): right turns, left turns, a turn across north, a U-turn.
    ([(20, 60), (110, 60), (200, 60)], 6.0),
    ([(90, 40), (0, 40), (-90, 40)], 6.0),
    ([(350, 50), (30, 50)], 3.0),
    ([(45, 40), (45 + 179, 80)], 10.0),
]


@pytest.mark.parametrize(("legs", "rate"), LEG_CASES)
def test_legs_constant_speed_turn_rate_and_headings(legs, rate):
    uav = legs_uav(legs, turn_rate_deg_s=rate)
    duration = sum(d for _, d in legs)
    trajectory = uav_trajectory(uav, duration)
    t, p, v = trajectory.time_s, trajectory.position_m, trajectory.velocity_mps

    # Starts where it should, at its altitude, stays there.
    np.testing.assert_allclose(p[0], [*uav.start_m, uav.altitude_m])
    np.testing.assert_allclose(p[:, 2], uav.altitude_m)
    np.testing.assert_allclose(v[:, 2], 0.0)

    # Constant ground speed, both in the velocity and in the position increments.
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), uav.speed_mps, rtol=1e-12)
    step = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)
    np.testing.assert_allclose(step, uav.speed_mps * GRID_STEP_S, rtol=1e-9)

    # The turn rate is never exceeded.
    heading = headings_deg(v)
    turn_per_step = np.abs(wrap_deg(np.diff(heading)))
    assert turn_per_step.max() <= rate * GRID_STEP_S * (1 + 1e-9) + 1e-9

    # Each leg's heading is reached once its turn is over, and held to the leg's end.
    leg_start = 0.0
    previous = legs[0][0]
    for heading_deg, leg_duration in legs:
        turn = abs(float(wrap_deg(heading_deg - previous)))
        turn_done = leg_start + turn / rate
        assert turn_done < leg_start + leg_duration, "test case must leave time to finish the turn"
        held = (t > turn_done + GRID_STEP_S) & (t < leg_start + leg_duration - GRID_STEP_S)
        assert held.any()
        np.testing.assert_allclose(wrap_deg(heading[held] - heading_deg), 0.0, atol=1e-6)
        # During the turn, the heading changes at the full rate (the turn takes no longer).
        turning = (t > leg_start + GRID_STEP_S) & (t < turn_done - GRID_STEP_S)
        if turning.any():
            rate_seen = np.abs(wrap_deg(np.diff(heading[turning]))) / GRID_STEP_S
            np.testing.assert_allclose(rate_seen, rate, rtol=1e-6)
        leg_start += leg_duration
        previous = heading_deg


def test_turn_takes_the_shorter_way():
    # 350 -> 30 is 40 degrees to the right (through north), not 320 to the left.
    uav = legs_uav([(350, 20), (30, 40)], turn_rate_deg_s=4.0)
    trajectory = uav_trajectory(uav, 60)
    heading = headings_deg(trajectory.velocity_mps)
    turning = (trajectory.time_s > 20.1) & (trajectory.time_s < 29.9)
    assert np.all(wrap_deg(np.diff(heading[turning])) > 0)  # clockwise


def test_a_leg_shorter_than_its_turn_hands_on_the_heading_reached():
    # 90 degrees at 6 deg/s needs 15 s; the second leg lasts 5 s, so only 30 degrees are turned.
    uav = legs_uav([(0, 10), (90, 5), (30, 30)], turn_rate_deg_s=6.0)
    trajectory = uav_trajectory(uav, 45)
    heading = headings_deg(trajectory.velocity_mps)
    at_15 = np.argmin(np.abs(trajectory.time_s - 15.0))
    assert heading[at_15] == pytest.approx(30.0, abs=0.2)
    # The third leg's heading is already reached: it flies straight on at 30 degrees.
    after = trajectory.time_s > 15.5
    np.testing.assert_allclose(heading[after], 30.0, atol=1e-6)


def test_velocity_is_the_derivative_of_position():
    uav = legs_uav([(20, 30), (110, 30), (-60, 30)])
    trajectory = uav_trajectory(uav, 90)
    times = np.arange(1.25, 89.0, 0.5)  # away from the kinks where a turn starts or ends
    step_s = 0.05
    plus, _ = trajectory.state_at(times + step_s)
    minus, _ = trajectory.state_at(times - step_s)
    _, velocity = trajectory.state_at(times)
    np.testing.assert_allclose((plus - minus) / (2 * step_s), velocity, atol=0.01)


def test_state_at_interpolates_and_keeps_shape():
    trajectory = uav_trajectory(legs_uav([(90, 100)]), 100)
    position, velocity = trajectory.state_at(np.array([[0.0, 10.0], [20.5, 40.0]]))
    assert position.shape == velocity.shape == (2, 2, 3)
    np.testing.assert_allclose(position[1, 0], [100 + 25 * 20.5, -50, 300], atol=1e-6)
    np.testing.assert_allclose(velocity[1, 1], [25, 0, 0], atol=1e-12)


def test_trajectory_covers_the_duration():
    trajectory = uav_trajectory(legs_uav([(0, 33.3)]), 33.3)
    assert trajectory.time_s[0] == 0.0
    assert trajectory.time_s[-1] >= 33.3
    np.testing.assert_allclose(np.diff(trajectory.time_s), GRID_STEP_S)


# --- waypoints ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "waypoints",
    [
        [(1000, 0), (1000, 1000), (0, 1000)],
        [(-800, 600), (400, 1500), (1500, 200)],
        [(0, 2000)],
    ],
)
def test_waypoint_path_passes_near_each_waypoint_in_order(waypoints):
    speed, rate = 25.0, 6.0
    uav = UAV(id="W", start_m=(0, 0), altitude_m=200, speed_mps=speed, waypoints_m=waypoints, turn_rate_deg_s=rate)
    trajectory = uav_trajectory(uav, 250)
    xy = trajectory.position_m[:, :2]
    # The waypoint counts as reached within half a turn radius.
    capture_m = 0.5 * speed / np.radians(rate)
    last_time = -1.0
    for point in waypoints:
        distance = np.linalg.norm(xy - np.asarray(point, float), axis=1)
        later = trajectory.time_s > last_time
        closest = np.argmin(np.where(later, distance, np.inf))
        assert distance[closest] < capture_m + speed * GRID_STEP_S
        last_time = trajectory.time_s[closest]
    np.testing.assert_allclose(np.linalg.norm(trajectory.velocity_mps, axis=1), speed, rtol=1e-12)
    heading = headings_deg(trajectory.velocity_mps)
    assert np.abs(wrap_deg(np.diff(heading))).max() <= rate * GRID_STEP_S * (1 + 1e-9) + 1e-9


def test_waypoint_path_starts_towards_the_first_waypoint():
    uav = UAV(id="W", start_m=(0, 0), altitude_m=200, speed_mps=20, waypoints_m=[(-1000, 1000)])
    trajectory = uav_trajectory(uav, 20)
    assert headings_deg(trajectory.velocity_mps[0]) == pytest.approx(-45.0, abs=1e-9)


# --- emitter ------------------------------------------------------------------------------


def test_stationary_emitter():
    emitter = Emitter(position_m=(1234.0, -567.0), altitude_m=2.0)
    trajectory = emitter_trajectory(emitter, 60)
    position, velocity = trajectory.state_at(np.array([0.0, 17.3, 60.0]))
    np.testing.assert_allclose(position, [[1234.0, -567.0, 2.0]] * 3)
    np.testing.assert_allclose(velocity, 0.0)


ROUTE = {
    "waypoints_m": [[0, 0], [400, 0], [400, 300]],
    "speed_mps": 8.0,
    "pauses": [{"at_waypoint": 1, "duration_s": 20}],
}


def test_route_timing_with_a_pause():
    # 400 m at 8 m/s: at the corner at 50 s, stands there to 70 s, then 300 m north (37.5 s), then stays.
    emitter = Emitter(route=ROUTE, altitude_m=1.5)
    trajectory = emitter_trajectory(emitter, 150)
    times = np.array([0.0, 25.0, 49.0, 55.0, 69.0, 80.0, 100.0, 107.5, 130.0, 150.0])
    position, velocity = trajectory.state_at(times)
    expected_xy = [[0, 0], [200, 0], [392, 0], [400, 0], [400, 0], [400, 80], [400, 240], [400, 300], [400, 300],
                   [400, 300]]  # fmt: skip
    np.testing.assert_allclose(position[:, :2], expected_xy, atol=1e-6)
    np.testing.assert_allclose(position[:, 2], 1.5)
    expected_v = [[8, 0], [8, 0], [8, 0], [0, 0], [0, 0], [0, 8], [0, 8], [0, 0], [0, 0], [0, 0]]
    np.testing.assert_allclose(velocity[:, :2], expected_v, atol=1e-9)


def test_route_with_a_pause_at_the_start_and_a_loop():
    route = {**ROUTE, "pauses": [{"at_waypoint": 0, "duration_s": 10}], "loop": True}
    trajectory = emitter_trajectory(Emitter(route=route), 300)
    # Waits 10 s, 50 s to the corner, 37.5 s north, then 500 m (62.5 s) back to the start at 160 s,
    # waits there again to 170 s and drives the route once more (at the corner at 220 s).
    position, velocity = trajectory.state_at(np.array([5.0, 35.0, 60.0, 97.5, 160.0, 165.0, 175.0, 225.0]))
    np.testing.assert_allclose(
        position[:, :2],
        [[0, 0], [200, 0], [400, 0], [400, 300], [0, 0], [0, 0], [40, 0], [400, 40]],
        atol=1e-6,
    )
    np.testing.assert_allclose(velocity[0, :2], 0.0)
    np.testing.assert_allclose(velocity[5, :2], 0.0)
    np.testing.assert_allclose(velocity[6, :2], [8, 0], atol=1e-9)
    np.testing.assert_allclose(velocity[7, :2], [0, 8], atol=1e-9)


def test_emitter_velocity_is_the_derivative_of_position_between_corners():
    trajectory = emitter_trajectory(Emitter(route=ROUTE), 150)
    times = np.array([10.0, 30.0, 60.0, 90.0, 120.0])
    step_s = 0.5
    plus, _ = trajectory.state_at(times + step_s)
    minus, _ = trajectory.state_at(times - step_s)
    _, velocity = trajectory.state_at(times)
    np.testing.assert_allclose((plus - minus) / (2 * step_s), velocity, atol=1e-9)


# --- fleets -------------------------------------------------------------------------------


@pytest.mark.parametrize(("count", "sector", "step"), [(5, 90.0, 22.5), (4, 360.0, 90.0), (3, 0.0, 0.0), (1, 90.0, 0)])
def test_fleet_expansion(count, sector, step):
    fleet = UAVFleet(
        count=count,
        start_m=(10.0, 20.0),
        altitude_m=250,
        speed_mps=22,
        first_heading_deg=30.0,
        sector_deg=sector,
        legs=[
            {"turn_deg": 0, "duration_s": 40},
            {"turn_deg": 90, "duration_s": 40},
            {"turn_deg": -45, "duration_s": 40},
        ],
        turn_rate_deg_s=5.0,
    )
    uavs = expand_fleet(fleet)
    assert [u.id for u in uavs] == [f"U{i + 1}" for i in range(count)]
    for i, uav in enumerate(uavs):
        first = 30.0 + i * step
        assert [leg.heading_deg for leg in uav.legs] == pytest.approx([first, first + 90, first + 45])
        assert [leg.duration_s for leg in uav.legs] == [40, 40, 40]
        assert uav.start_m == (10.0, 20.0)
        assert (uav.altitude_m, uav.speed_mps, uav.turn_rate_deg_s) == (250, 22, 5.0)
        assert uav.schedule is None
        trajectory = uav_trajectory(uav, 120)
        heading = headings_deg(trajectory.velocity_mps)
        assert wrap_deg(heading[0] - first) == pytest.approx(0.0, abs=1e-9)
        assert wrap_deg(heading[trajectory.time_s.searchsorted(75.0)] - (first + 90)) == pytest.approx(0, abs=1e-6)
    headings = [u.legs[0].heading_deg for u in uavs]
    assert len(set(np.round(wrap_deg(headings), 9))) == (1 if step == 0 else count)
