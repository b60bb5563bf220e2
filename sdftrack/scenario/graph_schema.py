"""The scenario's ``estimation.graph`` section: the factor graph's settings, each with its unit and source.

Split from :mod:`sdftrack.scenario.estimation_schema` (which imports it for ``EstimationSpec``, and
:mod:`sdftrack.scenario.schema` re-exports it) to keep one concern per file.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from sdftrack.scenario.limits import StrictModel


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
    manoeuvre_turn_rate_per_s: float = Field(
        0.005,
        ge=0,
        description="Rate of turns (corners, U-turns) in the graph's motion model: a third max-mixture component, "
        "CV plus a velocity change whose std scales with the speed (`manoeuvre_turn_speed_ratio`); 0: none, the "
        "two components of the stop-and-go model only [1/s]. The stop-and-go rate, not tuned; the component's "
        "prior enters the max-mixture cost only as its log (docs/graph.md, 2026-12-21).",
    )
    manoeuvre_turn_speed_ratio: float = Field(
        1.0,
        gt=0,
        description="Std per axis of a turn's velocity change over the speed before it, added in variance to "
        "`manoeuvre_velocity_sigma_mps` [-]. 1: a turn to a uniformly random heading changes the velocity by "
        "|dv|^2 = 2 v^2 on average, v^2 per axis (a 90-degree corner: exactly that; a U-turn: twice); derived, "
        "not tuned.",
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
        "the next epoch alarms too, or when two bias-free rows or more of the epoch are above it (a gross outlier is "
        "one row's; docs/graph.md, Session 9) [-]. Chosen on paper.yaml runs 0-9 against 100 (online RMSE/PCRLB "
        "1.456, outlier growth +16.2 % against +19.4 %; docs/graph.md, how the online rule was arrived at).",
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
    nlos_bias_onset_s: float = Field(
        10.0,
        ge=0,
        description="A stretch's bias is unsettled for this long after sensing opens it: its block links in that span "
        "carry the bias's own std (the learned one, else `nlos_bias_prior_hz`) instead of the walk [s]. Sensing "
        "judges late, and in signal mode a scattered path "
        "takes over over seconds (t08 run 1: -3 to +35 Hz in 8 s); a slow walk there makes the bias's change look "
        "like the emitter's. 10 s = `nlos_lookback_s` + `nlos_bias_block_s` (the first two links); 5 s was worse on "
        "the tune half (docs/graph.md, Session 9). 0: the walk from the start.",
    )
    nlos_velocity_share: float = Field(
        1.0,
        ge=0,
        le=1,
        description="Share of the emitter's own velocity an NLOS DFS carries: `(f0/c) (v_uav - s v_emitter) . u` "
        "[-]; the starting value of the learned share (`error_model: adaptive`), else the share used. 1: as the "
        "direct path, a bias that does not follow the emitter's motion (the model before session 13; the "
        "measurement-mode simulator's biases). 0: scatterers all round the emitter, whose Doppler spread has a zero "
        "mean (Clarke's model; the signal-mode simulator's scatterers at uniform angles about the emitter; "
        "docs/graph.md, Session 13).",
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
        description="The UAV's LOS-sensed DFSs of this long before a new NLOS stretch also get a bias, their own, "
        "linked to the stretch's by the bias std (sensing reacts late, but they may have been LOS; docs/graph.md, "
        "session 10) [s].",
    )
    nlos_stretch_gap_intervals: float = Field(
        5.0,
        gt=0,
        description="A UAV silent for more than this many DFS intervals starts a new NLOS stretch (a new bias) "
        "when heard again [-]; since the first graph, not tuned.",
    )
    # The error model learned from the residuals (sdftrack/estimate/graph/error_model.py).
    error_model: Literal["adaptive", "fixed"] = Field(
        "adaptive",
        description="`adaptive`: learn the LOS std (a scale on each row's nominal std), the outlier share, the "
        "NLOS rows' white std and their bias's random-walk intensity online from the residuals, starting from "
        "`noise` and `nlos_bias_walk_hz_per_sqrt_s`; `fixed`: use those values as they are (the build before).",
    )
    error_model_prior_rows: float = Field(
        30.0,
        gt=0,
        description="Weight of the starting values, in DFS rows (per variogram lag for the NLOS part) [-]; "
        "about one minute of one UAV, not tuned. The LOS std's own weight is `error_model_los_prior_rows`.",
    )
    error_model_los_prior_rows: float = Field(
        2.5,
        gt=0,
        description="Weight of the nominal LOS std (`noise.los_sigma_hz`, scale 1) in the learned LOS scale, in DFS "
        "rows [-]. Derived from how far the nominal may be off: a variance learned from n rows has a log-std of "
        "about sqrt(2 / n), and the LOS stds #14 asks for span 0.2-1 Hz about the nominal 0.4 Hz, a factor 2.5 "
        "in std (ln 6.25 = 1.83 in log-variance); as a 2-sigma range that is n = 2 / (1.83 / 2)^2 = 2.4. "
        "At 30 (the NLOS part's `error_model_prior_rows`) the nominal held a 1 Hz receiver's learned std near "
        "0.4 Hz for the first 100 s with few LOS rows (docs/graph.md, Session 8); 2 and 5 measured alike there.",
    )
    error_model_memory_rows: float = Field(
        2000.0,
        gt=1,
        description="Forgetting of the learned error model: a row's weight falls by e after this many later "
        "rows [-]; several minutes of a few UAVs, not tuned.",
    )
    error_model_buffer_memories: float = Field(
        3.0,
        gt=0,
        description="The LOS rows' EM re-weighs the last this many `error_model_memory_rows` of rows at every "
        "epoch (older ones weigh below e^-3 and are dropped) [-]; not tuned.",
    )
    error_model_em_iterations: int = Field(
        5,
        ge=1,
        description="Most EM steps over the buffered LOS rows per epoch, warm-started from the last epoch's "
        "parameters [-]; not tuned (usually one or two steps meet `error_model_em_tolerance`).",
    )
    error_model_em_tolerance: float = Field(
        1e-4,
        gt=0,
        description="The LOS rows' EM stops once the variance scale changes by less than this share of itself "
        "in a step [-]; not tuned.",
    )
    error_model_rescale_ratio: float = Field(
        1.1,
        gt=1,
        description="When the learned LOS std differs from the one the LOS rows of the online window carry by "
        "more than this ratio, the window's LOS factors are re-added with the learned std [-]; 10 %, not tuned "
        "(each re-add relinearises the window).",
    )
    error_model_outlier_sigma_hz: float = Field(
        10.0,
        gt=0,
        description="Std of the outlier component of the LOS rows' mixture [Hz]: a missed NLOS bias or a gross "
        "error; as `nlos_bias_prior_hz`, not tuned.",
    )
    error_model_inlier_share_prior: float = Field(
        0.95,
        gt=0,
        lt=1,
        description="Starting inlier share of LOS-sensed rows [-]; not tuned (5 % misjudged or gross rows).",
    )
    error_model_los_scale_min: float = Field(
        0.2,
        gt=0,
        description="Least learned LOS std over nominal std [-]: a guard against a collapsed estimate; the suite "
        "spans LOS stds 0.2-1 Hz about the nominal 0.4 Hz.",
    )
    error_model_los_scale_max: float = Field(
        5.0,
        gt=0,
        description="Largest learned LOS std over nominal std [-]: a guard, not tuned.",
    )
    error_model_settle_s: float = Field(
        15.0,
        gt=0,
        description="The online error model learns from the residuals of the epoch this old, at its smoothed "
        "estimate [s]; must be below `lag_s` less `marginalise_every_s` (the epoch is still in the window): half "
        "the default lag, not tuned.",
    )
    error_model_variogram_lag_s: float = Field(
        20.0,
        gt=0,
        description="Longest lag of the NLOS residuals' variogram [s]: long enough to see a walk grow above the "
        "white noise, short against a stretch (the suite's mean NLOS stretches are 15-30 s); not tuned.",
    )
    error_model_velocity_share_sigma: float = Field(
        0.5,
        gt=0,
        description="Prior std of the learned NLOS velocity share about `nlos_velocity_share` [-]: the share lies in "
        "0-1, and 0.5 leaves both ends within 2 sigma; not tuned.",
    )
    error_model_velocity_share_huber: float = Field(
        2.0,
        gt=0,
        description="An NLOS row whose innovation in the velocity share's filter exceeds this many stds weighs less "
        "(Huber) [sigmas]: rows across a turn the estimate has not followed yet; 2, not tuned.",
    )
    error_model_velocity_share_step: float = Field(
        0.05,
        gt=0,
        description="When the learned NLOS velocity share differs from the one the NLOS rows of the online window "
        "carry by more than this, their factors are re-added with it [-]; not tuned (each re-add relinearises the "
        "window).",
    )
    error_model_min_walk_hz_per_sqrt_s: float = Field(
        0.02,
        gt=0,
        description="Least learned NLOS bias walk [Hz/sqrt(s)]: a bias constant over a stretch keeps a weak link "
        "between its blocks (0.1 Hz over 25 s), well-posed; not tuned.",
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
    # The carrier's drift (when the offset is estimated).
    carrier_drift_sigma_hz_per_s: float = Field(
        0.1,
        ge=0,
        description="Prior std of the carrier offset's drift rate [Hz/s]: with an unknown carrier the offset is "
        "then a per-epoch variable that moves by the rate, itself a slow random walk (the two-state oscillator "
        "model), on top of `carrier_offset_walk_hz_per_sqrt_s`; 0: the offset is a random walk only, as before. "
        "0.1 Hz/s (1.1e-10/s at 900 MHz) is twice t03-corners-uturn-3uav's drift, the one drifting tune "
        "scenario (0.02 and 0.05 gave the same there and on t02, t07: docs/graph.md, 2026-12-21).",
    )
    carrier_drift_walk_hz_per_s_per_sqrt_s: float = Field(
        0.001,
        gt=0,
        description="Random-walk intensity of that drift rate [Hz/s/sqrt(s)]: the rate wanders by 0.03 Hz/s in "
        "15 minutes. The rate's step and the offset's are two independent rows: the exact "
        "discretisation's correlation, (q_d^2 dt^2 / 2) over the root of the two variances, is 0.025 at 1 s with "
        "the defaults, and is left out. Not tuned (t03's true drift rate is constant).",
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
    smoother_block_s: float = Field(
        3600.0,
        gt=0,
        description="A record longer than this is smoothed in blocks of this length [s], so that the solve's "
        "working memory (about 9 KB per epoch: the linearised system, its elimination, the marginals) is one "
        "block's, not the whole log's (issue 16: a day-long log within 500 MB); an hour, longer than every "
        "scenario of the suite and paper.yaml (300-600 s), which are solved whole.",
    )
    smoother_block_overlap_s: float = Field(
        600.0,
        ge=0,
        description="Consecutive smoother blocks overlap by this much, and each keeps its epochs outside half of it "
        "at either end [s]: a kept epoch has at least 300 s of data on both sides (and a later block the online "
        "estimate at its start as a prior); on a 2-hour paper.yaml log the kept epochs are within 0.24 of the "
        "whole-record solve's std of it (docs/graph.md, 'The batch smoother in blocks'); not tuned.",
    )
    smoother_blocks_during_run: bool = Field(
        True,
        description="Solve each smoother block as soon as the online pass is past it (by the look-back, the "
        "re-judging window and the lag) and keep only its smoothed rows, so that a day-long log's record is not "
        "held to the end (issue 16: memory flat with the log's length); a block then uses the error model as "
        "learned by then, not by the end of the run (docs/graph.md, 'The batch smoother in blocks'). False: every "
        "block at the end, from the whole record. A record within one block is solved whole at the end either way.",
    )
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

    # The manoeuvring start (docs/graph.md, "Session 8: a start that follows turns").
    init_track_starts: int = Field(
        3,
        ge=0,
        description="When the straight-track start is refused for its spread, the start buffer is also solved as a "
        "small batch smoother (a state per epoch under the graph's own motion mixture and carrier walk) from "
        "this many of the straight fit's distinct solutions, cheapest first [-]; 0: the straight track only. "
        "3 holds the winner and its mirror image; a cost bound, not tuned.",
    )
    init_track_max_relative_std: float = Field(
        0.03,
        gt=0,
        description="The manoeuvring start is accepted once its newest epoch's worst-direction position std (its "
        "variance factor applied) is below this fraction of the mean slant range [-] (the straight track's "
        "`init_max_relative_std` is 0.01: its std is over-confident early, before a turn shows in its "
        "residuals, whereas the manoeuvring fit's is that of the graph's own model). Curvature of the Doppler "
        "over 3 % of the range is about 1e-3 of it, still linear. From fast-t03 run 0 (a tune variant, "
        "docs/scripts/nlos_fast_variants.py), where the fit's std stays at 1.4-2 % of the range from 50 s on.",
    )
    init_track_max_variance_factor: float = Field(
        1.5,
        ge=1,
        description="The manoeuvring start is tried only when the straight track does not explain its data (its "
        "variance factor, mean Huber rho per DFS over the expectation for unit-variance residuals, above this), and "
        "accepted only while it explains its own (its factor at most this) [-]. With a few hundred rows the factor "
        "of a fit whose model holds is 1 within about 0.1. Tried only once the straight fit has had the whole "
        "`init_buffer_s`: tried whenever it was refused, the manoeuvring start started t03 and t06 earlier and "
        "worse (graph 1.65 -> 2.05 and 2.58 -> 3.70 its bound, runs 0-1); "
        "fast-t04 runs 0-1 (tune variants, true propagation) accepted a wrong basin at factors 1.9-2.6, "
        "fast-t03 run 0 the right one at 1.0.",
    )
    init_track_horizon_s: float = Field(
        60.0,
        gt=0,
        description="The manoeuvring start fits the newest this long of the start buffer, and the graph's first "
        "system then holds those epochs only [s]: over the whole 120 s of fast-t03 run 0 (true propagation) the "
        "fit was 145 m off with a std of 24 m (a local minimum over four corners); two `init_track_segment_s`.",
    )
    init_track_segment_s: float = Field(
        30.0,
        gt=0,
        description="That smoother's horizon grows back from the newest epoch in steps this long, each stage "
        "warm-started from the last (a turning track is far from the straight line it starts on) [s]; "
        "`lag_s`'s default, the span the online graph solves at once; not tuned.",
    )
    init_track_iterations: int = Field(
        15,
        ge=1,
        description="Levenberg-Marquardt iterations of each stage of that smoother [-]; a cost bound, not tuned.",
    )
    init_track_tolerance: float = Field(
        1e-6,
        gt=0,
        description="A stage stops when an iteration lowers its robust cost by less than this fraction [-]; not tuned.",
    )

    @model_validator(mode="after")
    def _search_bounds(self) -> GraphSpec:
        if self.init_search_min_range_m >= self.init_search_max_range_m:
            raise ValueError("init_search_min_range_m must be below init_search_max_range_m")
        if self.smoother_block_overlap_s >= self.smoother_block_s:
            raise ValueError("smoother_block_overlap_s must be below smoother_block_s")
        return self
