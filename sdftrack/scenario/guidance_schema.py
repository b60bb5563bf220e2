"""Scenario fields of the closed-loop guidance of the UAVs (section ``guidance``).

Off by default: the UAVs fly their scenario paths (the founding paper's open loop,
each UAV on its own search direction). When ``enabled``, each UAV flies its path
until the fused estimate is good enough, then steers by the law of
:mod:`sdftrack.simulate.guidance`: orbit the estimated emitter outside a stand-off
distance, flying abeam of it, the UAVs spread around it. Law and choices: ``docs/city.md``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from sdftrack.methods import ARITHMETIC, ARITHMETIC_EKF, GRAPH, WEIGHTED, WEIGHTED_EKF
from sdftrack.scenario.limits import StrictModel

#: The word that lets the closed loop choose the fused estimate to steer by.
AUTO_STEERING = "auto"
#: What ``steering_method`` accepts: the online fused methods of :mod:`sdftrack.methods` (the batch
#: smoother answers only at the end), or ``auto``.
STEERING_METHODS: tuple[str, ...] = (AUTO_STEERING, GRAPH, WEIGHTED, WEIGHTED_EKF, ARITHMETIC, ARITHMETIC_EKF)
SteeringMethod = Literal[STEERING_METHODS]  # built from the registry at import: same values, same pydantic message


class GuidanceSpec(StrictModel):
    """Closed-loop guidance: each UAV's heading commanded from the fused estimate and its covariance."""

    enabled: bool = Field(
        False,
        description="Steer the UAVs from the fused estimate (closed loop); false: every UAV flies its scenario path "
        "(the founding paper's open loop) [-].",
    )
    steering_method: SteeringMethod = Field(
        AUTO_STEERING,
        description="Fused estimate the UAVs steer by; `auto`: `graph` when it is among the evaluated methods and "
        "has an estimate at the epoch, else `weighted` [-].",
    )
    start_s: float = Field(
        0.0,
        ge=0,
        description="Earliest time guidance may take over from the scenario paths (the search phase) [s].",
    )
    engage_position_std_m: float = Field(
        300.0,
        gt=0,
        description="An estimate steers the UAVs only if the std of its position along its worst direction is "
        "below this; until the first such estimate the UAVs fly their scenario paths, later worse ones are "
        "ignored (the UAVs keep steering by the last accepted one) [m].",
    )
    update_interval_s: float = Field(
        1.0,
        gt=0,
        description="The heading commands are recomputed this often and held in between; the UAV turns towards "
        "its command at its turn-rate limit [s].",
    )
    turn_rate_deg_s: float | None = Field(
        None,
        gt=0,
        description="Turn-rate limit of the commanded turns [deg/s]; default: each UAV's own `turn_rate_deg_s`.",
    )
    standoff_m: float = Field(
        300.0,
        ge=0,
        description="Minimum stand-off distance from the estimated emitter (horizontal) [m]; a UAV inside the "
        "effective stand-off flies straight away from the estimate.",
    )
    standoff_sigma_gain: float = Field(
        0.5,
        ge=0,
        description="The effective stand-off is `standoff_m` plus this many stds of the estimate along its worst "
        "direction, so that the UAVs keep the stand-off from the true emitter too [-]. 0.5 was chosen on "
        "city.yaml cut to 300 s, seeds 6 and 7, 2 runs each (docs/city.md, 'Stand-off gain'): the mean "
        "errors of arithmetic/weighted fell from 372/425 and 359/389 m at 2 to 244/248 and 221/224 m; "
        "2 dated from when the fused stds were 5-10x too small, and with honest stds it put the UAVs "
        "1.1 km out, in more NLOS.",
    )
    orbit_factor: float = Field(
        1.25,
        ge=1,
        description="Orbit radius as a multiple of the larger of the effective stand-off and the UAV's turn radius "
        "(speed / turn rate) [-]; above 1 it leaves room to converge onto the orbit and to spread the UAVs.",
    )
    spread_gain: float = Field(
        0.3,
        ge=0,
        lt=1,
        description="Spreading of the UAVs' bearings to the emitter: a UAV crowded from behind on the orbit "
        "tightens its orbit radius by up to this fraction (flying round faster), one crowded from ahead "
        "widens it; 0: no spreading [-].",
    )
    orbit_direction: Literal["clockwise", "counterclockwise"] = Field(
        "clockwise", description="Sense in which every UAV orbits the estimated emitter, seen from above [-]."
    )
