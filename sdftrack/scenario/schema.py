"""The scenario schema: every parameter of a run, with its unit and meaning.

Each field is declared once here (pydantic v2); ``docs/scenario.md`` is generated
from these declarations (``python -m sdftrack.scenario.docs``). Coordinates are a
local ENU frame: x east, y north, z up [m]. Headings are degrees clockwise from
north (0 = north, 90 = east).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Discriminator, Field, Tag, model_validator

from sdftrack.scenario.channel_schema import MultipathSpread, Outage
from sdftrack.scenario.city_schema import CitySpec
from sdftrack.scenario.estimation_schema import (
    BoundSpec,
    EkfSpec,
    EstimationSpec,
    GraphSpec,
    NoiseSpec,
    SensingSpec,
    WindowedSpec,
)
from sdftrack.scenario.guidance_schema import GuidanceSpec
from sdftrack.scenario.limits import (
    MAX_ALTITUDE_M,
    MAX_CARRIER_HZ,
    MAX_EPOCHS,
    MAX_RUNS,
    MAX_SAMPLES_PER_INTERVAL,
    StrictModel,
)
from sdftrack.scenario.signal_schema import SignalSpec
from sdftrack.scenario.suite_schema import CHECK_SEED_START, SuiteSpec

# The estimation sections live in estimation_schema.py; they are importable from here with the rest of the scenario.
__all__ = [
    "UAV",
    "XY",
    "BoundSpec",
    "CarrierOffset",
    "EkfSpec",
    "Emitter",
    "EstimationSpec",
    "GaussianError",
    "GraphSpec",
    "Leg",
    "MarkovPropagation",
    "MeasurementSpec",
    "NavigationError",
    "NlosError",
    "NoiseSpec",
    "Pause",
    "PowerModel",
    "PropagationName",
    "PropagationSpec",
    "RelativeLeg",
    "Route",
    "Scenario",
    "ScheduleEntry",
    "SensingSpec",
    "Strict",
    "UAVFleet",
    "WindowedSpec",
    "epoch_count",
]

XY = Annotated[tuple[float, float], Field(description="(x, y) [m]")]
PropagationName = Literal["LOS", "OLOS", "NLOS"]


class Strict(StrictModel):
    """A section of the scenario: unknown fields, inf/NaN and out-of-limit values are refused (limits.py)."""


def epoch_count(duration_s: float, interval_s: float) -> int:
    """Number of whole DFS integration intervals in a flight [-] (the tolerance absorbs float rounding)."""
    return math.floor(duration_s / interval_s + 1e-9)


# --- emitter -------------------------------------------------------------------


class Pause(Strict):
    at_waypoint: int = Field(ge=0, description="Index of the route waypoint where the emitter stops [-].")
    duration_s: float = Field(gt=0, description="How long it stands there [s].")


class Route(Strict):
    waypoints_m: list[XY] = Field(min_length=2, description="Street route as (x, y) waypoints [m], driven in order.")
    speed_mps: float = Field(gt=0, description="Driving speed between waypoints [m/s].")
    pauses: list[Pause] = Field(default_factory=list, description="Stops at waypoints (traffic lights, parking).")
    loop: bool = Field(False, description="Drive the route again from the first waypoint when it ends.")

    @model_validator(mode="after")
    def _pauses_on_route(self) -> Route:
        for i, pause in enumerate(self.pauses):
            if pause.at_waypoint >= len(self.waypoints_m):
                raise ValueError(
                    f"pauses[{i}].at_waypoint is {pause.at_waypoint}, but the route's waypoints are numbered "
                    f"0 to {len(self.waypoints_m) - 1}"
                )
        return self


class CarrierOffset(Strict):
    offset_hz: float = Field(0.0, description="Transmitter carrier offset from the nominal carrier at t = 0 [Hz].")
    drift_hz_per_s: float = Field(0.0, description="Linear drift of the offset [Hz/s].")
    random_walk_hz_per_sqrt_s: float = Field(
        0.0, ge=0, description="Random-walk intensity of the offset: std of its change over 1 s [Hz/sqrt(s)]."
    )


class Emitter(Strict):
    altitude_m: float = Field(
        1.5,
        ge=-MAX_ALTITUDE_M,
        le=MAX_ALTITUDE_M,
        description="Antenna height of the emitter above the ground plane z = 0 [m].",
    )
    position_m: XY | None = Field(
        None, description="Position of a stationary emitter [m]; give this, `route`, or a `city.route`."
    )
    route: Route | None = Field(
        None, description="Street route of a moving emitter as waypoints; give this, `position_m`, or a `city.route`."
    )
    carrier_offset: CarrierOffset = Field(default_factory=CarrierOffset, description="Transmitter carrier error.")

    @model_validator(mode="after")
    def _one_motion(self) -> Emitter:
        if self.position_m is not None and self.route is not None:
            raise ValueError("give only one of `position_m` (stationary) or `route` (moving)")
        return self


# --- UAVs ----------------------------------------------------------------------


class Leg(Strict):
    heading_deg: float = Field(description="Heading flown on this leg [deg clockwise from north].")
    duration_s: float = Field(gt=0, description="Duration of the leg, turn included [s].")


class ScheduleEntry(Strict):
    state: PropagationName = Field(description="Propagation state LOS, OLOS or NLOS.")
    until_s: float = Field(gt=0, description="Time up to which this state holds [s]; the last entry holds to the end.")


class UAV(Strict):
    id: str = Field(min_length=1, description="Receiver id, as written in logs and method names.")
    start_m: XY = Field(description="Launch point (x, y) [m].")
    altitude_m: float = Field(gt=0, le=MAX_ALTITUDE_M, description="Flight altitude above the ground plane [m].")
    speed_mps: float = Field(gt=0, description="Ground speed [m/s].")
    legs: list[Leg] | None = Field(
        None, description="Path as headings flown for durations; give this or `waypoints_m`."
    )
    waypoints_m: list[XY] | None = Field(None, description="Path as (x, y) waypoints [m] flown in order.")
    turn_rate_deg_s: float = Field(6.0, gt=0, description="Turn rate of the coordinated turns between legs [deg/s].")
    schedule: list[ScheduleEntry] | None = Field(
        None, description="LOS/OLOS/NLOS schedule of this UAV (used when `propagation.model` is `schedule`)."
    )

    @model_validator(mode="after")
    def _one_path(self) -> UAV:
        if (self.legs is None) == (self.waypoints_m is None):
            raise ValueError("give exactly one of `legs` or `waypoints_m`")
        if self.waypoints_m is not None and len(self.waypoints_m) < 1:
            raise ValueError("`waypoints_m` needs at least one point")
        for i, (before, after) in enumerate(zip(self.schedule or [], (self.schedule or [])[1:], strict=False)):
            if after.until_s <= before.until_s:
                raise ValueError(
                    f"schedule[{i + 1}].until_s is {after.until_s!r}, not after schedule[{i}].until_s "
                    f"({before.until_s!r}): the entries must be in time order"
                )
        return self


class RelativeLeg(Strict):
    turn_deg: float = Field(description="Turn from the previous leg's heading [deg, positive clockwise].")
    duration_s: float = Field(gt=0, description="Duration of the leg [s].")


class UAVFleet(Strict):
    """UAVs launched together from one point and fanned out over a sector."""

    count: int = Field(ge=1, le=64, description="Number of UAVs [-]; ids are U1..Un.")
    start_m: XY = Field(description="Common launch point (x, y) [m].")
    altitude_m: float = Field(gt=0, le=MAX_ALTITUDE_M, description="Flight altitude [m].")
    speed_mps: float = Field(gt=0, description="Ground speed [m/s].")
    first_heading_deg: float = Field(description="Initial heading of U1 [deg clockwise from north].")
    sector_deg: float = Field(90.0, ge=0, le=360, description="Initial headings spread evenly over this sector [deg].")
    legs: list[RelativeLeg] = Field(min_length=1, description="Search pattern flown by every UAV, relative turns.")
    turn_rate_deg_s: float = Field(6.0, gt=0, description="Turn rate [deg/s].")


# --- propagation and measurement ------------------------------------------------


class MarkovPropagation(Strict):
    mean_los_s: float = Field(60.0, gt=0, description="Mean duration of a LOS/OLOS stretch [s].")
    mean_nlos_s: float = Field(60.0, gt=0, description="Mean duration of a NLOS stretch [s].")
    olos_share: float = Field(0.3, ge=0, le=1, description="Share of the LOS stretches that are OLOS [-].")
    start_state: PropagationName = Field("NLOS", description="State at t = 0.")


class PropagationSpec(Strict):
    model: Literal["schedule", "markov", "city"] = Field(
        "schedule",
        description="`schedule`: each UAV's `schedule`; `markov`: random two-state switching; "
        "`city`: from the building geometry in `city`.",
    )
    markov: MarkovPropagation = Field(default_factory=MarkovPropagation, description="Parameters of `markov`.")


class GaussianError(Strict):
    sigma_hz: float = Field(gt=0, description="Standard deviation of the DFS error [Hz].")


class NlosError(Strict):
    sigma_hz: float = Field(3.0, gt=0, description="White DFS noise in NLOS [Hz].")
    bias_sigma_hz: float = Field(
        4.0,
        ge=0,
        description="Std of the bias of an NLOS stretch at its start; `gauss_markov` keeps it as its stationary "
        "std [Hz].",
    )
    bias_correlation_s: float = Field(
        30.0, gt=0, description="Correlation time of the NLOS bias (`bias_kind: gauss_markov`) [s]."
    )
    bias_kind: Literal["gauss_markov", "constant", "random_walk"] = Field(
        "gauss_markov",
        description="How the bias of an NLOS stretch evolves: `gauss_markov` (first-order, `bias_correlation_s`), "
        "`constant` (one value per stretch), `random_walk` (from its start value with increments of "
        "`bias_walk_hz_per_sqrt_s`); each stretch starts afresh from N(0, `bias_sigma_hz`^2).",
    )
    bias_walk_hz_per_sqrt_s: float = Field(
        1.0,
        ge=0,
        description="Random-walk intensity of the bias (`bias_kind: random_walk`): std of its change over 1 s "
        "[Hz/sqrt(s)]; 1.0 drifts a few Hz over a 30-60 s stretch, half the 2 Hz/sqrt(s) the graph assumes "
        "(`estimation.graph.nlos_bias_walk_hz_per_sqrt_s`).",
    )
    outlier_probability: float = Field(0.05, ge=0, le=1, description="Probability that an NLOS DFS is a gross outlier.")
    outlier_sigma_hz: float = Field(20.0, gt=0, description="Std of a gross outlier's error [Hz].")
    multipath: MultipathSpread | None = Field(
        None, description="Doppler spread of NLOS multipath (model `error` only); none: the direct-path DFS."
    )


class PowerModel(Strict):
    transmit_power_dbm: float = Field(37.0, description="Transmitter EIRP [dBm] (37 dBm = 5 W).")
    receive_gain_db: float = Field(0.0, description="UAV antenna gain [dB].")
    path_loss_exponent: float = Field(2.0, gt=0, description="Distance exponent of the path loss (2 = free space).")
    olos_excess_loss_db: float = Field(6.0, ge=0, description="Extra loss when the path is obstructed (OLOS) [dB].")
    nlos_excess_loss_db: float = Field(25.0, ge=0, description="Extra loss when there is no line of sight [dB].")
    shadowing_sigma_db: float = Field(2.0, ge=0, description="Log-normal shadowing std per measurement [dB].")
    noise_floor_dbm: float = Field(-130.0, description="Receiver noise power in the channel [dBm].")


class NavigationError(Strict):
    position_sigma_m: float = Field(0.0, ge=0, description="Std of the reported UAV position error per axis [m].")
    velocity_sigma_mps: float = Field(0.0, ge=0, description="Std of the reported UAV velocity error per axis [m/s].")


class MeasurementSpec(Strict):
    model: Literal["error", "signal"] = Field(
        "error", description="`error`: true DFS plus the error model below; `signal`: estimated from simulated samples."
    )
    interval_s: float = Field(1.0, gt=0, description="DFS integration interval: one DFS per interval per UAV [s].")
    los: GaussianError = Field(default_factory=lambda: GaussianError(sigma_hz=0.3), description="LOS DFS error.")
    olos: GaussianError = Field(default_factory=lambda: GaussianError(sigma_hz=0.8), description="OLOS DFS error.")
    nlos: NlosError = Field(default_factory=NlosError, description="NLOS DFS error: bias + noise + outliers.")
    power: PowerModel = Field(default_factory=PowerModel, description="Received-power model.")
    navigation: NavigationError = Field(default_factory=NavigationError, description="UAV navigation errors.")
    signal: SignalSpec = Field(default_factory=SignalSpec, description="Signal-level simulation (model `signal`).")
    outages: list[Outage] = Field(
        default_factory=list,
        description="Windows in which a UAV reports no DFS (its rows are left out of the log; truth and the other "
        "UAVs unchanged); a DFS interval whose centre lies in [`from_s`, `until_s`) is dropped.",
    )

    @model_validator(mode="after")
    def _samples_fit(self) -> MeasurementSpec:
        if self.model == "signal" and self.signal.sample_rate_hz * self.interval_s > MAX_SAMPLES_PER_INTERVAL:
            raise ValueError(
                f"signal.sample_rate_hz x interval_s is {self.signal.sample_rate_hz * self.interval_s:g} samples "
                f"per interval; at most {MAX_SAMPLES_PER_INTERVAL:g}"
            )
        return self


class Scenario(Strict):
    name: str = Field("scenario", description="Name used in reports.")
    seed: int = Field(0, ge=0, description="Seed of the first Monte Carlo run; runs use seeds spawned from it.")
    runs: int = Field(1, ge=1, le=MAX_RUNS, description="Number of Monte Carlo runs [-].")
    carrier_hz: float = Field(gt=0, le=MAX_CARRIER_HZ, description="Nominal carrier frequency f0 [Hz].")
    duration_s: float = Field(
        gt=0,
        description="Length of the simulated flight [s]; it must hold at least one `measurement.interval_s`.",
    )
    emitter: Emitter = Field(description="The emitter and its motion.")
    uavs: Annotated[
        Annotated[list[UAV], Tag("List")] | Annotated[UAVFleet, Tag("Fleet")],
        # Chosen by the input's shape, so a bad UAV is not also reported as a bad fleet.
        Discriminator(lambda value: "List" if isinstance(value, list) else "Fleet"),
    ] = Field(description="The receivers: a list of UAVs or a fleet fanned out from one point.")
    propagation: PropagationSpec = Field(default_factory=PropagationSpec, description="Propagation-state model.")
    measurement: MeasurementSpec = Field(default_factory=MeasurementSpec, description="DFS and power measurement.")
    estimation: EstimationSpec = Field(default_factory=EstimationSpec, description="What the trackers assume.")
    city: CitySpec | None = Field(None, description="Building geometry (used when `propagation.model` is `city`).")
    guidance: GuidanceSpec = Field(
        default_factory=GuidanceSpec,
        description="Closed-loop guidance of the UAVs from the fused estimate (off by default: the paper's open loop).",
    )
    suite: SuiteSpec | None = Field(
        None, description="Which half of a scenario suite this file belongs to (docs/suite.md); none: not in a suite."
    )

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        epochs = epoch_count(self.duration_s, self.measurement.interval_s)
        if epochs < 1:
            raise ValueError(
                f"duration_s ({self.duration_s!r} s) is shorter than one measurement.interval_s "
                f"({self.measurement.interval_s!r} s): the flight would have no DFS epoch"
            )
        if epochs > MAX_EPOCHS:
            raise ValueError(
                f"duration_s / measurement.interval_s is {epochs} epochs; at most {MAX_EPOCHS} "
                "(a longer interval or a shorter flight)"
            )
        if isinstance(self.uavs, list):
            if not self.uavs:
                raise ValueError("`uavs` needs at least one UAV")
            ids = [u.id for u in self.uavs]
            if len(set(ids)) != len(ids):
                raise ValueError("UAV ids must be unique")
            if self.propagation.model == "schedule":
                for i, uav in enumerate(self.uavs):
                    if not uav.schedule:
                        raise ValueError(f"uavs[{i}].schedule is required when propagation.model is 'schedule'")
        elif self.propagation.model == "schedule":
            raise ValueError("a UAV fleet has no schedules: use propagation.model 'markov' or 'city'")
        if self.propagation.model == "city" and self.city is None:
            raise ValueError("propagation.model 'city' needs a `city` section")
        city_route = self.city is not None and self.city.route is not None
        if self.emitter.position_m is None and self.emitter.route is None and not city_route:
            raise ValueError("emitter: give one of `position_m` (stationary), `route` (moving), or a `city.route`")
        if city_route and (self.emitter.position_m is not None or self.emitter.route is not None):
            raise ValueError("emitter: `city.route` drives the emitter; remove `emitter.position_m`/`emitter.route`")
        self._check_outages()
        nlos = self.measurement.nlos
        if nlos.multipath is not None and self.measurement.model != "error":
            raise ValueError("measurement.nlos.multipath: used by measurement.model 'error' only")
        self._check_suite_seed()
        return self

    def _check_outages(self) -> None:
        if not self.measurement.outages:
            return
        if isinstance(self.uavs, list):
            ids = [u.id for u in self.uavs]
        else:
            ids = [f"U{i + 1}" for i in range(self.uavs.count)]
        for i, outage in enumerate(self.measurement.outages):
            if outage.uav not in ids:
                raise ValueError(f"measurement.outages[{i}].uav: no UAV {outage.uav!r} (UAVs: {', '.join(ids)})")
        if self.guidance.enabled:
            raise ValueError("measurement.outages: not simulated in closed loop (guidance.enabled)")

    def _check_suite_seed(self) -> None:
        if self.suite is None:
            return
        if self.suite.split == "tune" and self.seed >= CHECK_SEED_START:
            raise ValueError(f"seed: a `suite.split: tune` scenario needs a seed below {CHECK_SEED_START}")
        if self.suite.split == "check" and self.seed < CHECK_SEED_START:
            raise ValueError(f"seed: a `suite.split: check` scenario needs a seed of {CHECK_SEED_START} or above")
