"""The scenario schema: every parameter of a run, with its unit and meaning.

Each field is declared once here (pydantic v2); ``docs/scenario.md`` is generated
from these declarations (``python -m sdftrack.scenario.docs``). Coordinates are a
local ENU frame: x east, y north, z up [m]. Headings are degrees clockwise from
north (0 = north, 90 = east).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, model_validator

from sdftrack.scenario.city_schema import CitySpec
from sdftrack.scenario.guidance_schema import GuidanceSpec
from sdftrack.scenario.signal_schema import SignalSpec

XY = Annotated[tuple[float, float], Field(description="(x, y) [m]")]
PropagationName = Literal["LOS", "OLOS", "NLOS"]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


# --- emitter -------------------------------------------------------------------


class Pause(Strict):
    at_waypoint: int = Field(ge=0, description="Index of the route waypoint where the emitter stops [-].")
    duration_s: float = Field(gt=0, description="How long it stands there [s].")


class Route(Strict):
    waypoints_m: list[XY] = Field(min_length=2, description="Street route as (x, y) waypoints [m], driven in order.")
    speed_mps: float = Field(gt=0, description="Driving speed between waypoints [m/s].")
    pauses: list[Pause] = Field(default_factory=list, description="Stops at waypoints (traffic lights, parking).")
    loop: bool = Field(False, description="Drive the route again from the first waypoint when it ends.")


class CarrierOffset(Strict):
    offset_hz: float = Field(0.0, description="Transmitter carrier offset from the nominal carrier at t = 0 [Hz].")
    drift_hz_per_s: float = Field(0.0, description="Linear drift of the offset [Hz/s].")
    random_walk_hz_per_sqrt_s: float = Field(
        0.0, ge=0, description="Random-walk intensity of the offset: std of its change over 1 s [Hz/sqrt(s)]."
    )


class Emitter(Strict):
    altitude_m: float = Field(1.5, description="Antenna height of the emitter above the ground plane z = 0 [m].")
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
    altitude_m: float = Field(gt=0, description="Flight altitude above the ground plane [m].")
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
        return self


class RelativeLeg(Strict):
    turn_deg: float = Field(description="Turn from the previous leg's heading [deg, positive clockwise].")
    duration_s: float = Field(gt=0, description="Duration of the leg [s].")


class UAVFleet(Strict):
    """UAVs launched together from one point and fanned out over a sector."""

    count: int = Field(ge=1, le=64, description="Number of UAVs [-]; ids are U1..Un.")
    start_m: XY = Field(description="Common launch point (x, y) [m].")
    altitude_m: float = Field(gt=0, description="Flight altitude [m].")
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
        4.0, ge=0, description="Std of the slowly varying bias of an NLOS stretch (Gauss-Markov) [Hz]."
    )
    bias_correlation_s: float = Field(30.0, gt=0, description="Correlation time of the NLOS bias [s].")
    outlier_probability: float = Field(0.05, ge=0, le=1, description="Probability that an NLOS DFS is a gross outlier.")
    outlier_sigma_hz: float = Field(20.0, gt=0, description="Std of a gross outlier's error [Hz].")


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


# --- estimation ------------------------------------------------------------------


class SensingSpec(Strict):
    """The power cue: P + 20 log10(predicted range) sits in one upper cluster for LOS."""

    margin_db: float = Field(
        12.0,
        gt=0,
        description="A UAV is judged NLOS when its range-normalised power is this far below the LOS level [dB].",
    )
    hysteresis_db: float = Field(3.0, ge=0, description="Hysteresis around the threshold [dB].")
    smoothing: int = Field(3, ge=1, description="Median over this many past epochs of the normalised power [-].")
    reference_rank: int = Field(
        5, ge=1, description="The k-th largest normalised power seen so far sets the LOS level [-]."
    )


class NoiseSpec(Strict):
    """DFS standard deviations the trackers assume per sensed propagation state."""

    los_sigma_hz: float = Field(0.4, gt=0, description="Assumed DFS std when sensed LOS/OLOS [Hz].")
    nlos_sigma_hz: float = Field(5.0, gt=0, description="Assumed DFS std when sensed NLOS [Hz].")


class BoundSpec(Strict):
    """Prior of the PCRLB (:mod:`sdftrack.evaluate.pcrlb`); its velocity prior is ``ekf.initial_speed_sigma_mps``."""

    initial_position_sigma_m: float = Field(
        1000.0,
        gt=0,
        description="Position std per axis of the bound's diffuse initial prior J_0: wider than the search area "
        "about the emitter, so the first epochs' DFSs, not the prior, set the bound (docs/graph.md) [m].",
    )


class WindowedSpec(Strict):
    window: int = Field(20, ge=4, description="Number of most recent DFSs per solve [-].")
    min_pair_separation: int = Field(5, ge=1, description="Smallest index gap of a closed-form pair [-].")
    max_position_std_m: float = Field(
        1000.0, gt=0, description="A solve whose position std exceeds this is reported as no estimate [m]."
    )
    max_range_m: float = Field(20000.0, gt=0, description="Solutions farther than this from the UAV are rejected [m].")


class EkfSpec(Strict):
    gate_probability: float = Field(
        0.999, gt=0, lt=1, description="Chi-square innovation gate; a DFS outside it is down-weighted [-]."
    )
    outlier_inflation: float = Field(
        100.0, ge=1, description="Variance factor applied to a gated DFS instead of dropping it [-]."
    )
    initial_speed_sigma_mps: float = Field(8.0, gt=0, description="Std of the weak velocity prior at start [m/s].")
    divergence_nis: float = Field(
        12.0,
        gt=0,
        description="Mean NIS over the last `divergence_window` DFSs above this re-initialises the filter [-].",
    )
    divergence_window: int = Field(10, ge=2, description="Epochs averaged by the divergence test [-].")
    variant: Literal["ekf", "ukf"] = Field("ekf", description="Filter: extended or unscented Kalman filter.")
    divergence_nis_clip: float = Field(
        50.0,
        gt=0,
        description="Each DFS's NIS is clipped at this before the divergence mean, so one gross outlier cannot "
        "trigger a re-initialisation on its own [-].",
    )
    mirror_llr_threshold: float = Field(
        10.0,
        gt=0,
        description="A hypothesis (the windowed solution's mirror about the UAV track, or a velocity component) is "
        "dropped once its accumulated log-likelihood is this far below the best one's [nats].",
    )
    hypothesis_merge_sigma: float = Field(
        2.0,
        ge=0,
        description="Two hypotheses are merged (the less likely dropped) when their states differ by less than this "
        "Mahalanobis distance under the sum of their covariances [-].",
    )
    mirror_prior_log_odds: float = Field(
        0.0,
        ge=0,
        description="Prior log odds of the windowed solver's side over its mirror: the mirror hypothesis starts "
        "this far behind [nats].",
    )
    windowed_position_floor_m: float = Field(
        20.0,
        ge=0,
        description="Std added per axis to the windowed estimate's position covariance wherever the filter uses it "
        "(initialisation, divergence test 2): that fit assumes a stationary emitter and white errors [m].",
    )
    windowed_disagreement_sigma: float = Field(
        5.0,
        gt=0,
        description="Divergence test 2: the filter is re-initialised when its position is farther than this from "
        "the windowed fix (Mahalanobis, both covariances) for `divergence_window` LOS epochs running [-].",
    )
    velocity_hypotheses: int = Field(
        15,
        ge=1,
        description="Components the zero-mean velocity prior is split into along the direction across the line "
        "of sight, at each start position (a Gaussian sum; 1: one wide Gaussian) [-].",
    )
    velocity_span_sigmas: float = Field(
        2.0,
        gt=0,
        description="The velocity components' means span the prior over +- this many of its stds (at 2, the "
        "truncated mixture keeps about 0.85 of the prior's variance; docs/ekf.md) [-].",
    )
    tie_break_nats: float = Field(
        1e-6,
        ge=0,
        description="Hypotheses whose log-likelihoods differ by less than this count as tied, and the windowed "
        "solver's side is reported: far below what one DFS changes, it decides only the exact ties of a straight "
        "flight's mirror symmetry [nats].",
    )
    merge_bound_margin: float = Field(
        1e-6,
        ge=0,
        description="Relative margin on the per-component bound that skips the Mahalanobis solve of a hypothesis "
        "pair when merging: keeps every pair the solve, with its rounding, could place inside "
        "`hypothesis_merge_sigma` (a numerical safeguard, not a model choice) [-].",
    )
    initial_position_sigma_m: float = Field(
        500.0,
        gt=0,
        description="Position std used at initialisation when the windowed estimate has no finite covariance [m].",
    )
    nlos_bias_sigma_hz: float = Field(
        4.0,
        ge=0,
        description="Std of the DFS bias of a sensed-NLOS stretch, carried as a Gauss-Markov state reset at each "
        "stretch's start (0: no bias state) [Hz].",
    )
    nlos_bias_correlation_s: float = Field(30.0, gt=0, description="Correlation time of that NLOS bias state [s].")
    ukf_alpha: float = Field(
        1.0, gt=0, le=1, description="Spread alpha of the UKF's Merwe scaled sigma points (beta 2, kappa 0) [-]."
    )


class GraphSpec(Strict):
    """Factor-graph fusion (``graph`` online, ``smoother`` batch); measurements behind the defaults in docs/graph.md."""

    # Robust losses.
    robust_loss: Literal["none", "huber", "cauchy", "geman_mcclure", "dcs", "tukey"] = Field(
        "huber",
        description="M-estimator wrapped around each Doppler factor's noise model (non-convex ones start from "
        "Huber); comparison in docs/graph.md.",
    )
    robust_threshold: float = Field(
        1.345,
        gt=0,
        description="M-estimator threshold in sigmas (DCS: in squared sigmas); usual: huber 1.345, cauchy 2.385, "
        "geman_mcclure 1, dcs 1, tukey 4.685 [-].",
    )
    warm_start_s: float = Field(
        5.0,
        ge=0,
        description="Non-convex losses (cauchy, geman_mcclure, dcs, tukey): a DFS factor enters with Huber and "
        "switches to the chosen loss this long after it entered (the first system: once solved under Huber) [s].",
    )
    warm_start_huber_threshold: float = Field(
        1.345,
        gt=0,
        description="Huber threshold of that warm start (online entry, and the batch smoother's first pass) "
        "[sigmas]; 1.345, Huber's 95 %-efficiency constant, as `robust_threshold`'s default.",
    )
    # Stop-and-go motion.
    manoeuvre_rate_per_s: float = Field(
        0.005,
        ge=0,
        description="Rate of abrupt velocity changes of the emitter (starts, stops, turns) in the graph's motion "
        "model: each step is CV or CV plus a velocity jump, whichever is likelier (max-mixture); 0: CV only [1/s].",
    )
    manoeuvre_velocity_sigma_mps: float = Field(
        0.7, gt=0, description="Std per axis of the velocity change of one manoeuvre [m/s]."
    )
    manoeuvre_nis_threshold: float = Field(
        6.0,
        gt=0,
        description="Online: a step is tried as a manoeuvre when the normalised innovation squared of a row "
        "without an NLOS bias, divided by its UAV's recent level, exceeds this (above 25 only if the next "
        "epoch alarms too) [-].",
    )
    manoeuvre_outlier_nis: float = Field(
        25.0,
        gt=0,
        description="Above this scaled NIS the alarm may be one gross outlier: a manoeuvre is then tried only when "
        "the next epoch alarms too [-]. Chosen on paper.yaml runs 0-9 against 100 (online RMSE/PCRLB 1.456, "
        "outlier growth +16.2 % against +19.4 %; docs/graph.md, how the online rule was arrived at).",
    )
    manoeuvre_probation_s: float = Field(
        3.0,
        ge=0,
        description="A tried manoeuvre step keeps the manoeuvre component at least this long before the estimate "
        "decides to keep or drop it (the data after it must speak first) [s]. Part of the rule chosen on "
        "paper.yaml runs 0-9 (docs/graph.md, same table).",
    )
    manoeuvre_blind_epochs: int = Field(
        3,
        ge=1,
        description="At the first bias-free DFS after this many epochs without any, the steps of that blind stretch "
        "are tried as a manoeuvre group [-]. Set with that group, which took paper.yaml runs 0-9 from 1.490 to "
        "1.455 online RMSE/PCRLB (docs/graph.md's table; the 3 itself was not swept there).",
    )
    manoeuvre_search_steps: int = Field(
        15,
        ge=1,
        description="A blind-stretch group reaches at most this many steps back [-]; longer than paper.yaml's "
        "10 s with no LOS UAV (300-310 s), set with the stop-and-go model and not tuned.",
    )
    nis_level_s: float = Field(
        10.0,
        gt=0,
        description="Time constant of each UAV's running NIS level, by which its NIS is divided for the manoeuvre "
        "alarm [s]. Chosen with the per-UAV scaling on paper.yaml runs 0-9 (docs/graph.md).",
    )
    nis_clip: float = Field(
        9.0,
        gt=0,
        description="A row's normalised innovation squared counts at most this much in the variance factor and in "
        "its UAV's NIS level (gross outliers are the robust loss's business) [-]; 9, a 3-sigma innovation, "
        "since the first graph and not tuned.",
    )
    # NLOS biases.
    nlos_bias: bool = Field(True, description="One bias variable per UAV per sensed NLOS stretch.")
    nlos_bias_prior_hz: float = Field(
        10.0, gt=0, description="Prior std of an NLOS stretch's DFS bias (err on the large side) [Hz]."
    )
    nlos_bias_walk_hz_per_sqrt_s: float = Field(
        2.0,
        ge=0,
        description="Random-walk intensity of an NLOS bias inside its stretch; 0: one constant bias per stretch "
        "[Hz/sqrt(s)].",
    )
    nlos_bias_block_s: float = Field(
        5.0, gt=0, description="Length of the piecewise-constant blocks of a random-walk NLOS bias [s]."
    )
    nlos_white_sigma_hz: float | None = Field(
        None,
        gt=0,
        description="DFS std of a row that has an NLOS bias variable (the noise about the bias); default: "
        "the sensed NLOS std [Hz].",
    )
    nlos_lookback_s: float = Field(
        5.0,
        ge=0,
        description="A new NLOS stretch's bias also covers the UAV's LOS-sensed DFSs of this long before it "
        "(sensing reacts late) [s].",
    )
    nlos_stretch_gap_intervals: float = Field(
        5.0,
        gt=0,
        description="A UAV silent for more than this many DFS intervals starts a new NLOS stretch (a new bias) "
        "when heard again [-]; since the first graph, not tuned.",
    )
    # Online solver.
    lag_s: float = Field(30.0, gt=0, description="Window of the online fixed-lag smoother [s].")
    doppler_factor_grouping: Literal["epoch", "row"] = Field(
        "epoch",
        description="Online Doppler factors: one per epoch (all its DFSs, robust weights per row, one Python call "
        "per linearisation) or one per DFS (the build before; the same linear systems, summed in another order; "
        "docs/graph.md).",
    )
    marginalise_every_s: float = Field(
        10.0,
        ge=0,
        description="The online smoother marginalises the epochs older than `lag_s` in blocks this long; "
        "0: every epoch [s].",
    )
    relinearize_position_m: float = Field(
        3.0, gt=0, description="iSAM2 relinearises a state whose position moved more than this [m]."
    )
    relinearize_velocity_mps: float = Field(
        0.5, gt=0, description="iSAM2 relinearises a state whose velocity changed more than this [m/s]."
    )
    relinearize_frequency_hz: float = Field(
        2.0, gt=0, description="iSAM2 relinearises an offset or bias that changed more than this [Hz]."
    )
    relinearize_skip: int = Field(
        1, ge=1, description="iSAM2 checks which variables to relinearise every this many updates [-]."
    )
    online_iterations: int = Field(1, ge=1, description="iSAM2 updates (Gauss-Newton iterations) per epoch [-].")
    covariance_inflation: bool = Field(
        True,
        description="Scale the reported online covariance by the variance factor (>= 1) of the LOS rows' "
        "normalised innovations over the last `lag_s`.",
    )
    init_max_iterations: int = Field(
        10,
        ge=1,
        description="Most iSAM2 updates that iterate the first online system towards convergence [-]; since the "
        "first graph, not tuned.",
    )
    init_step_tolerance_m: float = Field(
        0.1,
        gt=0,
        description="Those updates stop once the newest state's position moves less than this [m]; since the first "
        "graph, not tuned.",
    )
    stationary_tie_sigma: float = Field(
        1e-3,
        gt=0,
        description="Stationary emitter: std of the motion factor tying consecutive positions [m] and velocities "
        "[m/s], and of the initial speed prior [m/s]; 1 mm, tight against any DFS, since the first graph.",
    )
    # Batch smoother.
    batch_max_iterations: int = Field(
        50, ge=1, description="Most accepted Levenberg-Marquardt steps of the batch smoother, per loss [-]."
    )
    batch_relative_tolerance: float = Field(
        1e-3,
        gt=0,
        description="The batch smoother stops when an accepted step lowers its error by less than this fraction "
        "[-]: robust losses converge linearly (IRLS), and 0.1 % was as accurate on paper.yaml as 1e-5 at a "
        "third of the time (docs/graph.md, batch smoother).",
    )
    batch_initial_damping: float = Field(
        1e-5, gt=0, description="Starting Levenberg-Marquardt lambda of the batch smoother [-]; not tuned."
    )
    # Initialisation.
    init_min_epochs: int = Field(
        10, ge=1, description="Epochs buffered before the graph initialises from the upstream estimates [-]."
    )
    init_max_position_std_m: float = Field(
        300.0,
        gt=0,
        description="The graph initialises once the multi-start fit's worst-direction position std is below this [m].",
    )
    init_grid_points: int = Field(
        144, ge=0, description="Grid starts added to the upstream estimates in the multi-start fit [-]."
    )
    init_grid_margin_m: float = Field(
        1000.0,
        ge=0,
        description="The start grid's half-width is the candidates' largest offset from their median plus this "
        "margin [m], clipped to [`init_grid_min_half_width_m`, `init_grid_max_half_width_m`]; since the first "
        "graph, not tuned.",
    )
    init_grid_min_half_width_m: float = Field(1500.0, gt=0, description="Least half-width of the start grid [m].")
    init_grid_max_half_width_m: float = Field(
        8000.0, gt=0, description="Largest half-width of the start grid (upstream fixes may be km off) [m]."
    )
    init_fit_iterations: int = Field(
        12, ge=1, description="Levenberg-Marquardt iterations of the multi-start straight-track fit [-]; not tuned."
    )
    init_fit_huber_threshold: float = Field(
        2.0,
        gt=0,
        description="Huber threshold of that fit [sigmas]; 2, as the windowed solver's refinement, not tuned.",
    )
    init_blind_after_epochs: int = Field(
        30,
        ge=1,
        description="With no upstream estimate after this many epochs, initialise from a grid search round the "
        "UAVs [-].",
    )
    init_search_radius_m: float = Field(
        5000.0, gt=0, description="Half-width of that blind search square round the UAVs' centre [m]."
    )
    init_blind_grid_factor: int = Field(
        4,
        ge=1,
        description="A blind search uses this many times `init_grid_points` starts over its wider square, keeping "
        "their spacing near a few hundred metres [-]; set with the blind search, not tuned.",
    )
    init_blind_prior_fraction: float = Field(
        0.5,
        gt=0,
        description="After a blind search the initial position prior's std is at least this fraction of "
        "`init_search_radius_m` [-]; set with the blind search, not tuned.",
    )
    init_position_std_floor_m: float = Field(
        200.0, gt=0, description="Smallest position std of the initial prior from the upstream estimates [m]."
    )

    @model_validator(mode="after")
    def _grid_bounds(self) -> GraphSpec:
        if self.init_grid_min_half_width_m > self.init_grid_max_half_width_m:
            raise ValueError("init_grid_min_half_width_m must not exceed init_grid_max_half_width_m")
        return self


class EstimationSpec(Strict):
    emitter_altitude_m: float | None = Field(
        None, description="Emitter height the trackers assume [m]; default: the emitter's true altitude."
    )
    motion: Literal["cv", "stationary"] = Field("cv", description="Emitter motion model the trackers assume.")
    accel_sigma: float = Field(
        0.5, gt=0, description="sqrt of the CV model's white-acceleration spectral density q [m/s^1.5]."
    )
    carrier_offset_sigma_hz: float = Field(
        0.0, ge=0, description="Prior std of an unknown carrier offset [Hz]; 0: carrier known exactly."
    )
    carrier_offset_walk_hz_per_sqrt_s: float = Field(
        0.02, ge=0, description="Random-walk intensity the trackers assume for the offset [Hz/sqrt(s)]."
    )
    sensing: SensingSpec = Field(default_factory=SensingSpec, description="Power-based LOS/NLOS sensing.")
    noise: NoiseSpec = Field(default_factory=NoiseSpec, description="DFS noise the trackers assume.")
    windowed: WindowedSpec = Field(default_factory=WindowedSpec, description="Classic windowed SDF solver.")
    ekf: EkfSpec = Field(default_factory=EkfSpec, description="Per-UAV Kalman filter.")
    graph: GraphSpec = Field(default_factory=GraphSpec, description="Factor-graph fusion.")
    bound: BoundSpec = Field(default_factory=BoundSpec, description="Posterior Cramér-Rao lower bound (PCRLB).")


class Scenario(Strict):
    name: str = Field("scenario", description="Name used in reports.")
    seed: int = Field(0, ge=0, description="Seed of the first Monte Carlo run; runs use seeds spawned from it.")
    runs: int = Field(1, ge=1, description="Number of Monte Carlo runs [-].")
    carrier_hz: float = Field(gt=0, description="Nominal carrier frequency f0 [Hz].")
    duration_s: float = Field(gt=0, description="Length of the simulated flight [s].")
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

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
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
        return self
