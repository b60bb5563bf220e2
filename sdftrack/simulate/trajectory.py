"""True trajectories of the emitter and the UAVs.

Trajectories are sampled on a fine time grid and interpolated; turns are
integrated exactly per grid step at the UAV's turn rate, so velocity stays
continuous through a turn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sdftrack.scenario.schema import UAV, Emitter, Leg, Route, UAVFleet

#: Step of the trajectory grid [s]: fine enough that linear interpolation of an
#: arc at 30 m/s and 6 deg/s is off by well under a millimetre.
GRID_STEP_S = 0.02


@dataclass(frozen=True)
class SampledTrajectory:
    """A trajectory sampled on a regular grid, interpolated linearly in between.

    Attributes
    ----------
    time_s : ndarray (M,)
        Grid times [s], ascending.
    position_m, velocity_mps : ndarray (M, 3)
        Position [m] and velocity [m/s] on the grid (ENU).
    """

    time_s: NDArray[np.float64]
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]

    def state_at(self, time_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position [m] and velocity [m/s] at any times, shape ``time_s.shape + (3,)``."""
        t = np.asarray(time_s, float)
        flat = t.ravel()
        position = np.stack([np.interp(flat, self.time_s, self.position_m[:, i]) for i in range(3)], axis=-1)
        velocity = np.stack([np.interp(flat, self.time_s, self.velocity_mps[:, i]) for i in range(3)], axis=-1)
        return position.reshape(t.shape + (3,)), velocity.reshape(t.shape + (3,))


def _grid(duration_s: float) -> NDArray[np.float64]:
    n = int(np.ceil(duration_s / GRID_STEP_S)) + 2
    return np.arange(n) * GRID_STEP_S


def emitter_trajectory(emitter: Emitter, duration_s: float) -> SampledTrajectory:
    """Trajectory of a stationary emitter or of one driving its street route."""
    time_s = _grid(duration_s)
    if emitter.route is None:
        x, y = emitter.position_m  # type: ignore[misc]
        position = np.tile([x, y, emitter.altitude_m], (len(time_s), 1))
        return SampledTrajectory(time_s, position, np.zeros_like(position))
    knot_time, knot_xy = route_knots(emitter.route, duration_s)
    xy = np.stack([np.interp(time_s, knot_time, knot_xy[:, i]) for i in range(2)], axis=-1)
    # Velocity from the knot polyline itself, not from differencing the grid.
    segment = np.clip(np.searchsorted(knot_time, time_s, side="right") - 1, 0, len(knot_time) - 2)
    dt = np.diff(knot_time)
    segment_velocity = np.where(dt[:, None] > 0, np.diff(knot_xy, axis=0) / np.maximum(dt, 1e-12)[:, None], 0.0)
    velocity_xy = segment_velocity[segment]
    velocity_xy[time_s >= knot_time[-1]] = 0.0
    position = np.column_stack([xy, np.full(len(time_s), emitter.altitude_m)])
    velocity = np.column_stack([velocity_xy, np.zeros(len(time_s))])
    return SampledTrajectory(time_s, position, velocity)


def route_knots(route: Route, duration_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Times [s] and (x, y) [m] of the route's corners, pauses as repeated knots."""
    waypoints = np.asarray(route.waypoints_m, float)
    pause_at = {p.at_waypoint: p.duration_s for p in route.pauses}
    times, points = [0.0], [waypoints[0]]
    if 0 in pause_at:
        times.append(pause_at[0])
        points.append(waypoints[0])
    index = 0
    while times[-1] < duration_s:
        nxt = index + 1
        if nxt >= len(waypoints):
            if not route.loop:
                break
            nxt = 0
        leg = float(np.linalg.norm(waypoints[nxt] - waypoints[index]))
        times.append(times[-1] + leg / route.speed_mps)
        points.append(waypoints[nxt])
        if nxt in pause_at:
            times.append(times[-1] + pause_at[nxt])
            points.append(waypoints[nxt])
        index = nxt
    if times[-1] < duration_s:
        times.append(duration_s + 1.0)
        points.append(points[-1])
    return np.asarray(times), np.asarray(points)


def _integrate_headings(
    start_xy: tuple[float, float], altitude_m: float, speed_mps: float, heading_rad: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Positions and velocities from a heading history on the grid (exact per step)."""
    # Midpoint heading per step integrates a constant-rate turn to second order.
    mid = 0.5 * (heading_rad[1:] + heading_rad[:-1])
    step = speed_mps * GRID_STEP_S * np.column_stack([np.sin(mid), np.cos(mid)])
    xy = np.vstack([np.asarray(start_xy, float), np.asarray(start_xy, float) + np.cumsum(step, axis=0)])
    velocity_xy = speed_mps * np.column_stack([np.sin(heading_rad), np.cos(heading_rad)])
    n = len(heading_rad)
    return (
        np.column_stack([xy, np.full(n, altitude_m)]),
        np.column_stack([velocity_xy, np.zeros(n)]),
    )


def _wrap(angle_rad: NDArray[np.float64] | float) -> NDArray[np.float64] | float:
    return (np.asarray(angle_rad) + np.pi) % (2 * np.pi) - np.pi


def _headings_from_legs(legs: list[Leg], turn_rate_deg_s: float, n: int) -> NDArray[np.float64]:
    rate_rad_s = np.radians(turn_rate_deg_s)
    time_s = np.arange(n) * GRID_STEP_S
    heading = np.empty(n)
    current = np.radians(legs[0].heading_deg)
    leg_start = 0.0
    for i, leg in enumerate(legs):
        leg_end = leg_start + leg.duration_s if i < len(legs) - 1 else np.inf
        inside = (time_s >= leg_start) & (time_s < leg_end)
        turn = float(_wrap(np.radians(leg.heading_deg) - current))
        # The shorter turn at the rate limit, then straight on the leg's heading.
        progress = np.minimum(rate_rad_s * (time_s[inside] - leg_start), abs(turn))
        heading[inside] = current + np.sign(turn) * progress
        # A leg shorter than its turn hands the next leg the heading it reached.
        current += np.sign(turn) * min(rate_rad_s * (leg_end - leg_start), abs(turn))
        leg_start = leg_end
    return heading


def _headings_from_waypoints(
    start_xy: tuple[float, float],
    waypoints: list[tuple[float, float]],
    speed_mps: float,
    turn_rate_deg_s: float,
    n: int,
) -> NDArray[np.float64]:
    """Pursuit of each waypoint in turn at the turn-rate limit, heading on the grid [rad]."""
    # Plain floats and math: this loop runs once per grid step, numpy scalars would dominate it.
    step_s = GRID_STEP_S
    rate = math.radians(turn_rate_deg_s) * step_s
    turn_radius = speed_mps / math.radians(turn_rate_deg_s)
    capture_m = max(0.5 * turn_radius, 2 * speed_mps * step_s)
    x, y = float(start_xy[0]), float(start_xy[1])
    targets = [(float(w[0]), float(w[1])) for w in waypoints]
    dx, dy = targets[0][0] - x, targets[0][1] - y
    current = math.atan2(dx, dy) if math.hypot(dx, dy) > 0 else 0.0
    heading = [0.0] * n
    target_index = 0
    advance = speed_mps * step_s
    for i in range(n):
        if target_index < len(targets):
            dx, dy = targets[target_index][0] - x, targets[target_index][1] - y
            if math.hypot(dx, dy) < capture_m:
                target_index += 1
            else:
                error = (math.atan2(dx, dy) - current + math.pi) % (2 * math.pi) - math.pi
                current += min(max(error, -rate), rate)
        heading[i] = current
        x += advance * math.sin(current)
        y += advance * math.cos(current)
    return np.asarray(heading)


def uav_trajectory(uav: UAV, duration_s: float) -> SampledTrajectory:
    """True trajectory of one UAV flying its legs or waypoints."""
    time_s = _grid(duration_s)
    if uav.legs is not None:
        heading = _headings_from_legs(uav.legs, uav.turn_rate_deg_s, len(time_s))
    else:
        heading = _headings_from_waypoints(
            uav.start_m, uav.waypoints_m, uav.speed_mps, uav.turn_rate_deg_s, len(time_s)
        )
    position, velocity = _integrate_headings(uav.start_m, uav.altitude_m, uav.speed_mps, heading)
    return SampledTrajectory(time_s, position, velocity)


def expand_fleet(fleet: UAVFleet) -> list[UAV]:
    """The explicit UAVs of a fleet: U1..Un, initial headings spread over the sector."""
    if fleet.count == 1:
        first_headings = [fleet.first_heading_deg]
    else:
        full_circle = fleet.sector_deg >= 360
        step = fleet.sector_deg / (fleet.count if full_circle else fleet.count - 1)
        first_headings = [fleet.first_heading_deg + i * step for i in range(fleet.count)]
    uavs = []
    for i, first in enumerate(first_headings):
        heading, legs = first, []
        for leg in fleet.legs:
            heading += leg.turn_deg
            legs.append({"heading_deg": heading, "duration_s": leg.duration_s})
        uavs.append(
            UAV(
                id=f"U{i + 1}",
                start_m=fleet.start_m,
                altitude_m=fleet.altitude_m,
                speed_mps=fleet.speed_mps,
                legs=legs,
                turn_rate_deg_s=fleet.turn_rate_deg_s,
            )
        )
    return uavs
