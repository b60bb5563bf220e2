"""The scenario's ``estimation`` section: what the trackers assume, every tuning constant with its unit and source.

Split from :mod:`sdftrack.scenario.schema` (which re-exports every name) so that each file holds
one concern: the world that is simulated there, the estimators' settings here. ``docs/scenario.md``
is generated from both.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from sdftrack.scenario.limits import MAX_ACCEL_SIGMA, MAX_ALTITUDE_M, StrictModel


class SensingSpec(StrictModel):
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


class NoiseSpec(StrictModel):
    """DFS standard deviations the trackers assume per sensed propagation state."""

    los_sigma_hz: float = Field(0.4, gt=0, description="Assumed DFS std when sensed LOS/OLOS [Hz].")
    nlos_sigma_hz: float = Field(5.0, gt=0, description="Assumed DFS std when sensed NLOS [Hz].")


class BoundSpec(StrictModel):
    """Prior of the PCRLB (:mod:`sdftrack.evaluate.pcrlb`); its velocity prior is ``ekf.initial_speed_sigma_mps``."""

    initial_position_sigma_m: float = Field(
        1000.0,
        gt=0,
        description="Position std per axis of the bound's diffuse initial prior J_0: wider than the search area "
        "about the emitter, so the first epochs' DFSs, not the prior, set the bound (docs/graph.md) [m].",
    )


class WindowedSpec(StrictModel):
    window: int = Field(20, ge=4, description="Number of most recent DFSs per solve [-].")
    min_pair_separation: int = Field(5, ge=1, description="Smallest index gap of a closed-form pair [-].")
    max_position_std_m: float = Field(
        1000.0, gt=0, description="A solve whose position std exceeds this is reported as no estimate [m]."
    )
    max_range_m: float = Field(20000.0, gt=0, description="Solutions farther than this from the UAV are rejected [m].")


class EkfSpec(StrictModel):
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


class GraphSpec(StrictModel):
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
    stationary_velocity_sigma_mps: float = Field(
        1e-3,
        gt=0,
        description="Stationary emitter: the graph has one state variable for the whole run (no motion factors, "
        "no tie between epochs), and this is the std of its zero-velocity prior [m/s]; 1 mm/s, tight against any "
        "DFS yet a single prior (information 1e6 per (m/s)^2 against about 1e2 per DFS at 1 GHz and 0.3 Hz), "
        "not a chain of near-singular ties; the value of the tie it replaced (docs/graph.md, initialisation).",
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
    # Initialisation (the global start; docs/graph.md, initialisation).
    init_min_epochs: int = Field(
        10, ge=1, description="Epochs buffered before the graph first tries to start [-]; since the first graph."
    )
    init_buffer_s: float = Field(
        120.0,
        gt=0,
        description="The start is fitted to the DFSs of the last this long (more than `lag_s`: a slow start, as "
        "in the far field, gathers information while it waits) [s]; 4 `lag_s`, the straight-track fit's model "
        "holds over it only for a stationary emitter, so a moving one starts as soon as the fit "
        "allows; not swept.",
    )
    init_search_min_range_m: float = Field(
        100.0, gt=0, description="Least range of the polar start-search grid round the UAVs' centre [m]; not tuned."
    )
    init_search_max_range_m: float = Field(
        100000.0,
        gt=0,
        description="Largest range of that grid [m]; 100 km, issue #14's reach (the far fields are 30-60 km).",
    )
    init_search_range_ratio: float = Field(
        1.15,
        gt=1,
        description="Ratio of consecutive ranges of that grid [-]: geometric steps, as the Doppler changes on the "
        "scale of the range; 44 ranges from 100 m to 100 km; not tuned.",
    )
    init_search_bearings: int = Field(180, ge=8, description="Bearings of that grid (2 degrees apart) [-]; not tuned.")
    init_search_candidates: int = Field(
        12,
        ge=1,
        description="The lowest local minima of the coarse grid's cost that are refined (mirror and range "
        "ambiguities are distinct minima) [-]; not tuned.",
    )
    init_search_refine_points: int = Field(
        7,
        ge=2,
        description="Points per axis (range and bearing) of the finer grid over a minimum's neighbouring cells "
        "[-]; not tuned.",
    )
    init_search_every_epochs: int = Field(
        5,
        ge=1,
        description="While the graph waits to start, the whole grid is searched again every this many epochs; in "
        "between, only the last attempt's solutions are fitted again to the grown buffer [-]; a cost bound, "
        "not tuned.",
    )
    init_max_relative_std: float = Field(
        0.01,
        gt=0,
        description="The start is accepted once the fit's worst-direction position std (scaled by its variance "
        "factor) is below this fraction of the mean slant range [-]: the Doppler curves on the scale of "
        "the range, so the fit's Gaussian holds well within it. 0.1 started paper.yaml run 0 at 12 s, 69 m off "
        "(graph 1.77x the bound), 0.03 at 11-16 s (runs 0-2: 1.95x); 0.01 at 23 s (runs 1, 2: 1.29x, 1.75x); "
        "t07 run 0 starts at 9 s with each (docs/graph.md).",
    )
    init_ambiguity_cost: float = Field(
        4.6,
        gt=0,
        description="...and once every other solution outside the winner's basin costs at least this much more "
        "(robust cost, 0.5 chi^2, divided by the fit's variance factor) [-]; ln 100: the runner-up is 100 "
        "times less likely; not tuned.",
    )
    init_basin_chi2: float = Field(
        9.21,
        gt=0,
        description="A solution within this squared Mahalanobis distance of the winner (in the winner's "
        "position covariance) is the same basin [-]; chi^2_2's 99 % point.",
    )
    init_prior_inflation: float = Field(
        10.0,
        ge=1,
        description="The first prior is the accepted fit (its state, its position covariance scaled by its "
        "variance factor) with its std times this [-]: the fit comes from the DFSs the graph then holds, so the "
        "prior only picks the basin and adds 1 % of their information. 3 (1/9 of it) biased paper.yaml's early "
        "epochs (runs 0-2: graph 1.91x the bound, smoother 0.129x, against 1.40x and 0.066x before the global "
        "start; docs/graph.md).",
    )
    init_fit_iterations: int = Field(
        12, ge=1, description="Levenberg-Marquardt iterations of the multi-start straight-track fit [-]; not tuned."
    )
    init_fit_huber_threshold: float = Field(
        2.0,
        gt=0,
        description="Huber threshold of that fit and of the search [sigmas]; 2, as the windowed solver's "
        "refinement, not tuned.",
    )

    @model_validator(mode="after")
    def _search_bounds(self) -> GraphSpec:
        if self.init_search_min_range_m >= self.init_search_max_range_m:
            raise ValueError("init_search_min_range_m must be below init_search_max_range_m")
        return self


class EstimationSpec(StrictModel):
    emitter_altitude_m: float | None = Field(
        None,
        ge=-MAX_ALTITUDE_M,
        le=MAX_ALTITUDE_M,
        description="Emitter height the trackers assume [m]; default: the emitter's true altitude.",
    )
    motion: Literal["cv", "stationary"] = Field("cv", description="Emitter motion model the trackers assume.")
    accel_sigma: float = Field(
        0.5,
        gt=0,
        le=MAX_ACCEL_SIGMA,
        description="sqrt of the CV model's white-acceleration spectral density q [m/s^1.5].",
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
