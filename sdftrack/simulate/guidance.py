"""Closed-loop guidance: each UAV's commanded heading from the fused estimate, and rate-limited flight.

Headings are radians clockwise from north (0 = north, pi/2 = east); positions are
the horizontal (x east, y north) of the local ENU frame [m].

The law (:func:`guidance_command`), for one UAV at horizontal range ``rho`` from the
estimated emitter, seen from it at bearing ``phi`` (the UAV's bearing *from* the
estimate; the UAV's bearing *to* it is ``phi + pi``):

* **Stand-off.** ``R_s = standoff_m + standoff_sigma_gain * sigma_max``, ``sigma_max`` the
  std of the estimate along its worst direction (largest eigenvalue of the 2x2 position
  covariance): the stand-off widens with the uncertainty so that the true emitter stays
  outside it too. Inside ``R_s`` the UAV is commanded straight away from the estimate.
* **Abeam orbit.** Elsewhere the command follows the Lyapunov guidance vector field of a
  circle of radius ``R`` round the estimate (Lawrence 2003; Frew, Lawrence & Morris 2008):
  ``heading = phi + s (pi/2 + alpha)``, ``tan(alpha) = (rho^2 - R^2) / (2 rho R)``, with
  ``s = +1`` clockwise, ``-1`` counterclockwise. On the circle ``alpha = 0``: the UAV flies
  perpendicular to its bearing to the emitter, which keeps the emitter abeam and maximises
  the Doppler rate (the DFS is most sensitive to the emitter's cross-range position there);
  far out ``alpha -> pi/2`` (it closes in along a spiral), near the centre
  ``alpha -> -pi/2`` (it backs out). ``R_0 = orbit_factor * max(R_s, turn radius)``, so the
  circle is flyable and lies outside the stand-off.
* **Bearing spread.** The UAVs' bearings seen from the emitter repel each other like
  charges on a circle: the spacing force on this UAV is
  ``F = mean_j sign(d_j) (pi - |d_j|) / pi`` with ``d_j = wrap(phi - phi_j)``, in [-1, 1],
  zero when the UAVs are evenly spread round the emitter (its unique equilibrium; the 1-D
  periodic Coulomb force). Speed is fixed, so a UAV moves round faster by orbiting tighter:
  ``R = R_0 (1 - spread_gain * s * F)``, kept above ``R_s``. Even bearings spread the
  directions along which each UAV's DFS informs the position, which lowers the geometric
  dilution of the fused estimate.

The turn-rate limit is applied by the flight model (:func:`fly_toward`), not by the law: a
UAV turns towards its held command at its rate limit, the shorter way round.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sdftrack.scenario.guidance_schema import GuidanceSpec


def wrap_angle_rad(angle_rad: ArrayLike) -> NDArray[np.float64] | float:
    """Angle wrapped into [-pi, pi) [rad]."""
    wrapped = (np.asarray(angle_rad, float) + np.pi) % (2 * np.pi) - np.pi
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def bearing_rad(from_m: ArrayLike, to_m: ArrayLike) -> NDArray[np.float64] | float:
    """Bearing of ``to_m`` seen from ``from_m`` [rad clockwise from north]; (..., 2) inputs broadcast."""
    offset = np.asarray(to_m, float)[..., :2] - np.asarray(from_m, float)[..., :2]
    angle = np.arctan2(offset[..., 0], offset[..., 1])
    return float(angle) if np.ndim(angle) == 0 else angle


def worst_position_std_m(covariance_m2: ArrayLike) -> float:
    """Std of a position estimate along its worst direction: sqrt of the largest eigenvalue of the 2x2 block [m].

    NaN when the covariance is missing or not finite.
    """
    block = np.asarray(covariance_m2, float)[:2, :2]
    if not np.all(np.isfinite(block)):
        return float("nan")
    return float(np.sqrt(max(np.linalg.eigvalsh(0.5 * (block + block.T))[-1], 0.0)))


def spread_force(bearing_from_emitter_rad: float, other_bearings_from_emitter_rad: ArrayLike) -> float:
    """Spacing force on one UAV from the others' bearings seen from the emitter [-], in [-1, 1].

    ``mean_j sign(d_j) (pi - |d_j|) / pi``, ``d_j = wrap(phi - phi_j)``: positive when the others
    crowd it from smaller bearings (it should move clockwise), zero when all are evenly spread.
    """
    others = np.asarray(other_bearings_from_emitter_rad, float).reshape(-1)
    if len(others) == 0:
        return 0.0
    gap = np.asarray(wrap_angle_rad(bearing_from_emitter_rad - others)).reshape(-1)
    # sign(0) = 0: a UAV on the very same bearing (or exactly opposite) exerts no force.
    return float(np.mean(np.sign(gap) * (np.pi - np.abs(gap)) / np.pi))


@dataclass(frozen=True)
class GuidanceCommand:
    """What the law commands one UAV, with the quantities it used.

    Attributes
    ----------
    heading_rad : float
        Commanded heading [rad clockwise from north], in [-pi, pi).
    range_m : float
        Horizontal distance from the estimate [m].
    standoff_m : float
        Effective stand-off ``R_s`` (grown by the estimate's uncertainty) [m].
    orbit_radius_m : float
        Orbit radius ``R`` the UAV is steered onto (spacing included) [m].
    spread_force : float
        Spacing force ``F`` [-].
    backing_out : bool
        True when the UAV is inside the stand-off and commanded straight out.
    """

    heading_rad: float
    range_m: float
    standoff_m: float
    orbit_radius_m: float
    spread_force: float
    backing_out: bool


def guidance_command(
    uav_position_m: ArrayLike,
    estimate_m: ArrayLike,
    covariance_m2: ArrayLike,
    other_bearings_rad: ArrayLike,
    spec: GuidanceSpec,
    turn_radius_m: float = 0.0,
) -> GuidanceCommand:
    """Heading command of one UAV (a pure function; the law is in the module docstring).

    Parameters
    ----------
    uav_position_m : array_like (2,) or (3,)
        The UAV's position [m] (only x, y are used).
    estimate_m : array_like (2,)
        Fused estimate of the emitter position (x, y) [m].
    covariance_m2 : array_like (2, 2) or larger
        Covariance of the estimate; its upper-left 2x2 block is the position's [m^2]. Not finite:
        taken as exact (no widening of the stand-off).
    other_bearings_rad : array_like (n,)
        Bearings from each other UAV to the estimated emitter [rad clockwise from north].
    spec : GuidanceSpec
        Stand-off, orbit and spreading settings.
    turn_radius_m : float
        The UAV's turn radius, speed / turn rate [m]: the orbit is kept at least this wide.

    Returns
    -------
    GuidanceCommand
    """
    position = np.asarray(uav_position_m, float)[:2]
    estimate = np.asarray(estimate_m, float)[:2]
    sigma_max = worst_position_std_m(covariance_m2)
    standoff = spec.standoff_m + spec.standoff_sigma_gain * (0.0 if np.isnan(sigma_max) else sigma_max)
    range_m = float(np.hypot(*(position - estimate)))
    phi = float(bearing_rad(estimate, position)) if range_m > 0 else 0.0
    # The others' bearings to the emitter, turned into bearings seen from it.
    others_from_emitter = np.asarray(other_bearings_rad, float).reshape(-1) + np.pi
    force = spread_force(phi, others_from_emitter)
    sense = 1.0 if spec.orbit_direction == "clockwise" else -1.0
    base_radius = spec.orbit_factor * max(standoff, turn_radius_m)
    # Tighter (faster round) when crowded from behind in the orbit sense, wider when crowded from ahead.
    radius = max(base_radius * (1.0 - spec.spread_gain * sense * force), 1.05 * standoff, turn_radius_m, 1e-9)
    if range_m < standoff:
        return GuidanceCommand(float(wrap_angle_rad(phi)), range_m, standoff, radius, force, True)
    alpha = float(np.arctan2(range_m**2 - radius**2, 2.0 * range_m * radius))
    heading = phi + sense * (np.pi / 2 + alpha)
    return GuidanceCommand(float(wrap_angle_rad(heading)), range_m, standoff, radius, force, False)


def fly_toward(
    start_xy_m: ArrayLike,
    start_heading_rad: float,
    command_rad: float,
    speed_mps: float,
    turn_rate_rad_s: float,
    steps: int,
    step_s: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fly at constant speed, turning towards a held heading command at the turn-rate limit.

    The heading changes by at most ``turn_rate_rad_s * step_s`` per step, the shorter way round,
    and then holds the command; positions integrate the midpoint heading of each step (exact to
    second order through a constant-rate turn, as :mod:`sdftrack.simulate.trajectory` does).

    Parameters
    ----------
    start_xy_m : array_like (2,)
        Position at step 0 [m].
    start_heading_rad : float
        Heading at step 0 [rad clockwise from north] (any branch; the result continues it).
    command_rad : float
        Commanded heading [rad].
    speed_mps : float
        Ground speed [m/s].
    turn_rate_rad_s : float
        Turn-rate limit [rad/s].
    steps : int
        Steps to fly.
    step_s : float
        Step length [s].

    Returns
    -------
    heading_rad : ndarray (steps + 1,)
        Heading at steps 0..steps [rad], continuous (not wrapped).
    xy_m : ndarray (steps + 1, 2)
        Position at steps 0..steps [m].
    """
    turn = float(wrap_angle_rad(command_rad - start_heading_rad))
    elapsed = np.arange(steps + 1) * step_s
    heading = start_heading_rad + np.sign(turn) * np.minimum(turn_rate_rad_s * elapsed, abs(turn))
    mid = 0.5 * (heading[1:] + heading[:-1])
    step_xy = speed_mps * step_s * np.column_stack([np.sin(mid), np.cos(mid)])
    start = np.asarray(start_xy_m, float)[:2]
    xy = np.vstack([start, start + np.cumsum(step_xy, axis=0)])
    return heading, xy
