"""The scenario's ``estimation`` section: what the trackers assume, every tuning constant with its unit and source.

Split from :mod:`sdftrack.scenario.schema` (which re-exports every name) so that each file holds
one concern: the world that is simulated there, the estimators' settings here. ``docs/scenario.md``
is generated from both.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from sdftrack.scenario.graph_schema import GraphSpec
from sdftrack.scenario.limits import MAX_ACCEL_SIGMA, MAX_ALTITUDE_M, StrictModel


class SensingSpec(StrictModel):
    """The power cue: P + 20 log10(predicted range) sits in one upper cluster for LOS."""

    margin_db: float = Field(
        12.0,
        gt=0,
        description="The largest drop below the LOS level at which the NLOS threshold is put; also the spread the "
        "level ring must exceed before a LOS level is taken [dB].",
    )
    min_margin_db: float = Field(
        7.0,
        gt=0,
        description="The smallest drop below the LOS level at which the NLOS threshold is put [dB]: the threshold "
        "is the emptiest point of the ring's density between this and `margin_db`. Above the OLOS excess loss "
        "of the tune half's scenarios (6 dB, the simulator's default), which counts as LOS; not swept, measured "
        "on the tune half (docs/suite.md).",
    )
    nlos_search_db: float = Field(
        30.0,
        gt=0,
        description="The deepest drop below the LOS level searched for the NLOS cluster's mode, the far end of "
        "the threshold's valley [dB]: beyond the largest NLOS excess loss of the regimes of issue #14 (10-25 dB).",
    )
    valley_bandwidth_db: float = Field(
        1.0,
        gt=0,
        description="Width of the Gaussian kernel of the ring's density in the threshold search [dB]: below the "
        "smoothed shadowing spread, so the LOS/OLOS and NLOS clusters stay apart.",
    )

    @model_validator(mode="after")
    def _margins_ordered(self) -> SensingSpec:
        if self.min_margin_db > self.margin_db:
            raise ValueError(f"min_margin_db ({self.min_margin_db:g}) must not exceed margin_db ({self.margin_db:g})")
        return self

    hysteresis_db: float = Field(3.0, ge=0, description="Hysteresis around the threshold [dB].")
    smoothing: int = Field(3, ge=1, description="Median over this many past epochs of the normalised power [-].")
    reference_rank: int = Field(
        5,
        ge=1,
        description="The k-th largest normalised power in the level ring sets the LOS level; once the ring holds "
        "this many normalised with the fused estimate's range, the k-th largest of those [-].",
    )
    max_normalised_std_db: float = Field(
        1.0,
        gt=0,
        description="A row whose range-normalised power has a larger std than this, from the range's std "
        "(20/ln 10 · σ_r/r), does not feed the LOS level and is judged only when `uncertain_z` stds clear of "
        "the threshold (else its UAV keeps its previous judgement) [dB]. Below the smoothed LOS spread (about "
        "1.3 dB for 2 dB shadowing) and the hysteresis half-width; set from those, not swept, and measured on "
        "the tune half of scenarios/suite (docs/suite.md).",
    )
    uncertain_z: float = Field(
        2.0,
        gt=0,
        description="A row whose normalised power is less certain than `max_normalised_std_db` is still judged "
        "when it is this many of its stds clear of the threshold [-] (a two-sided 95 % margin).",
    )
    rejudge_window_s: float = Field(
        30.0,
        ge=0,
        description="Rows of the last this long are judged again when the emitter estimate has improved [s]; "
        "the graph's `lag_s`, so every row whose factors the online graph can still re-weight is covered.",
    )
    rejudge_gain_db: float = Field(
        0.5,
        ge=0,
        description="A row is judged again when the std of its normalised power, with the current estimate, is "
        "below the one it was judged with by more than this [dB]; a third of the hysteresis, so a re-judgement "
        "is made only when it can change the verdict.",
    )
    doppler_evidence: bool = Field(
        True,
        description="Judge a confident normalised power that lies inside the hysteresis band (within "
        "`hysteresis_db`/2 of the NLOS threshold, where power alone keeps the UAV's previous state) by the DFS "
        "residuals of its smoothing window against the online graph's prediction, with the learned stretch prior "
        "(sdftrack/measure/doppler_evidence.py); outside the band, and without a graph prediction, power alone. "
        "On the tune-side heavy-NLOS variant a band of 3 dB instead lost NLOS rows of small bias "
        "(docs/suite.md, Session 8).",
    )
    level_memory: int = Field(
        1000,
        ge=10,
        description="Smoothed confident normalised powers kept for the LOS level (a ring: memory stays flat on "
        "long logs) [-]; 1000 is 200 s of five UAVs at one DFS per second, longer than the suite's all-NLOS "
        "spells (30-60 s).",
    )


class NoiseSpec(StrictModel):
    """DFS standard deviations the trackers assume per sensed propagation state."""

    los_sigma_hz: float = Field(
        0.4,
        gt=0,
        description="Assumed DFS std when sensed LOS/OLOS [Hz]; where a receiver reports doppler_sigma_hz (its "
        "frequency estimator's own noise) the two add in variance, this part standing for what the estimator "
        "cannot see (navigation velocity error, the Doppler's change over the interval, multipath).",
    )
    nlos_sigma_hz: float = Field(
        5.0,
        gt=0,
        description="Assumed DFS std when sensed NLOS [Hz]; added in variance to a reported doppler_sigma_hz, "
        "as the LOS one.",
    )


class BoundSpec(StrictModel):
    """Prior of the PCRLB (:mod:`sdftrack.evaluate.pcrlb`); its velocity prior is ``ekf.initial_speed_sigma_mps``."""

    initial_position_sigma_m: float = Field(
        1000.0,
        gt=0,
        description="Position std per axis of the bound's diffuse initial prior J_0: wider than the search area "
        "about the emitter, so the first epochs' DFSs, not the prior, set the bound (docs/graph.md) [m].",
    )


class PeerMatchingSpec(StrictModel):
    """The matching between UAVs of a per-UAV method's estimates (``sdftrack/estimate/windowed_peers.py``)."""

    peer_window: int = Field(
        30,
        ge=1,
        description="Epochs over which each pair of UAVs' estimates is matched: the covariance an estimate "
        "leaves out is learned from the other UAVs' estimates, E[e e^T] - P_i - P_j = X_i + X_j "
        "(docs/windowed.md, docs/ekf.md, session 7); the EKF's consistency_window, not tuned [-].",
    )
    peer_min_epochs: int = Field(
        5, ge=1, description="Epochs a pair needs before it adds: the EKF's consistency_min_epochs, not tuned [-]."
    )
    peer_gate_probability: float = Field(
        0.95,
        gt=0,
        lt=1,
        description="A pair adds only if its mean NEES exceeds this quantile of chi-square(2), a window counting "
        "as one draw: the usual 95 % test, not tuned [-].",
    )


class WindowedSpec(PeerMatchingSpec):
    window: int = Field(20, ge=4, description="Number of most recent DFSs per solve [-].")
    min_pair_separation: int = Field(5, ge=1, description="Smallest index gap of a closed-form pair [-].")
    max_position_std_m: float = Field(
        1000.0, gt=0, description="A solve whose position std exceeds this is reported as no estimate [m]."
    )
    max_range_m: float = Field(20000.0, gt=0, description="Solutions farther than this from the UAV are rejected [m].")
    speed_window: int = Field(
        60,
        ge=3,
        description="Most recent fixes whose straight-line drift gives the emitter speed a fix's covariance allows "
        "for (its stationary fit leaves the motion out; docs/windowed.md): three windows of 20 DFSs [-].",
    )
    speed_min_fixes: int = Field(
        20,
        ge=3,
        description="Fixes needed before that drift replaces the prior ekf.initial_speed_sigma_mps: one window [-].",
    )
    max_normalised_doppler: float = Field(
        0.995,
        gt=0,
        lt=1,
        description="Largest |F| = |f_D / f_Dmax| a closed-form pair may use: beyond it B = F / sqrt(1 - F^2) is "
        "noise-dominated (dB/dF = (1 - F^2)^-1.5, 1000 at 0.995). From the foundation build, not tuned [-].",
    )
    straight_tolerance_deg: float = Field(
        4.0,
        gt=0,
        le=90,
        description="Headings within this of the window's latest heading count as one straight leg for the closed "
        "form (the refinement uses the true headings, so turns inside the window are fitted). From the "
        "foundation build, not tuned [deg].",
    )
    huber_threshold: float = Field(
        2.0,
        gt=0,
        description="Huber threshold of the refinement's reweighting and of its consider covariance. From the "
        "foundation build, not tuned [sigmas].",
    )
    ambiguity_cost_margin: float = Field(
        9.0,
        ge=0,
        description="A mirror candidate is ruled out when its robust cost exceeds the other's by this much, else "
        "the side of the previous fix is kept: 9 is a 3-sigma difference of the chi-square-like cost. From "
        "the foundation build, not tuned [-].",
    )
    refine_iterations: int = Field(
        8,
        ge=1,
        description="Most Gauss-Newton steps of a refinement: over runs 1-12 of paper.yaml ten gave the same "
        "errors (weighted mean 31.4 against 31.3 m) for 9 % more CPU (commit a71c47e) [-].",
    )


class EkfSpec(PeerMatchingSpec):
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
    consistency_window: int = Field(
        30,
        ge=2,
        description="LOS epochs over which the reported covariance is matched against the windowed fixes: the "
        "positive part of mean(e e^T - P_filter - P_windowed) is added to its position block (docs/ekf.md) [-].",
    )
    consistency_min_epochs: int = Field(
        5,
        ge=1,
        description="Epochs that matching window needs before it adds to the covariance [-].",
    )
    ukf_alpha: float = Field(
        1.0, gt=0, le=1, description="Spread alpha of the UKF's Merwe scaled sigma points (beta 2, kappa 0) [-]."
    )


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
