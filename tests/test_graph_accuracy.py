"""The factor graph against the targets of issue #8 (docs/graph.md, "Against the targets").

Runs 0-3 of scenarios/paper.yaml, scenarios/paper-los.yaml (every UAV LOS) and paper.yaml with an
unknown carrier offset. The pipeline (sensing, windowed, EKF, the mean fusions) runs once per run and
what the graph stage is given each epoch is recorded; the graph variants then run on those records,
as docs/scripts/graph_targets.py does (same outlier rows). Recorded without the graph, the sensing
normalises power with the windowed fixes' ranges only, not with the graph's own estimate as
``evaluate`` does, so these figures differ a little from evaluate's. The bound is evaluate's
(:func:`~sdftrack.evaluate.pcrlb.pcrlb_for_simulation`).
Ratios to the PCRLB are over the epochs the method has an estimate, as ``evaluate`` computes
``rmse_over_bound``; the smoother's over the online graph's epochs (over every epoch the bound of the
first, diffuse epochs would make any smoother pass). Each threshold is the issue's target; the value
measured on these runs is in the comment beside it. Targets not
met yet are strict ``xfail``: they fail the suite the day they pass, so the marker is then removed.
About 50-55 s CPU on the shared 2-core machine.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from sdftrack.estimate.graph import GraphFusion
from sdftrack.estimate.pipeline import SensedRecord
from sdftrack.evaluate.metrics import confusion_counts, errors_on_grid, inside_two_sigma_on_grid
from sdftrack.evaluate.pcrlb import pcrlb_for_simulation
from sdftrack.evaluate.runner import tracking_context
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import simulate
from sdftrack.types import Track

pytestmark = pytest.mark.accuracy

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
RUNS = (0, 1, 2, 3)
#: The carrier-offset target compares two graphs' RMSEs; on four runs the ratio scatters by several
#: per cent about the ten-run value (1.511 on runs 0-3, 1.465 on runs 0-9), so it takes ten.
OFFSET_RUNS = tuple(range(10))


def _load_targets_script():
    # The variants (outliers, Gaussian loss, unknown offset) are those docs/scripts/graph_targets.py
    # measures for docs/graph.md: one definition, so the tests and the documented numbers agree.
    spec = importlib.util.spec_from_file_location("graph_targets", ROOT / "docs" / "scripts" / "graph_targets.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


targets = _load_targets_script()


def _graph(context, inputs, smoother: bool = False) -> dict[str, Track]:
    online, smoothed = targets.run_graph(context, inputs, smoother=smoother)
    return {"graph": online, **({"smoother": smoothed} if smoother else {})}


@dataclasses.dataclass
class Runs:
    """Scores of several runs of one scenario: (runs, K) arrays per track name."""

    bound: np.ndarray
    errors: dict[str, np.ndarray]
    inside: dict[str, np.ndarray]
    offset_error_hz: np.ndarray | None
    confusion: dict[str, int]

    def stats(self, name: str, over: str | None = None) -> dict[str, float]:
        """RMSE and mean error [m] and their ratios to the bound over the epochs ``over`` (default ``name``) covers.

        As ``evaluate``: the bound is the RMS over runs at each epoch, taken over the covered (run, epoch) cells.
        """
        errors = self.errors[name]
        covered = np.isfinite(self.errors[over or name]) & np.isfinite(errors)
        bound = np.broadcast_to(np.sqrt(np.mean(self.bound**2, axis=0)), errors.shape)[covered]
        rmse, mean = float(np.sqrt(np.mean(errors[covered] ** 2))), float(np.mean(errors[covered]))
        return {
            "rmse": rmse,
            "mean": mean,
            "rmse_ratio": rmse / np.sqrt(np.mean(bound**2)),
            "mean_ratio": mean / bound.mean(),
        }

    def inside_share(self, name: str) -> float:
        return float(np.nanmean(self.inside[name]))

    def growth(self, clean: str, dirty: str) -> float:
        return self.stats(dirty)["rmse"] / self.stats(clean)["rmse"] - 1


def _score(scenario, variants: bool, runs=RUNS) -> Runs:
    """Every run: the default graph and smoother; with ``variants`` also outliers and the Gaussian loss."""
    context = tracking_context(scenario)
    bounds, errors, inside, offsets = [], {}, {}, []
    confusion = dict.fromkeys(("nlos_sensed_nlos", "nlos_sensed_los", "los_sensed_nlos", "los_sensed_los"), 0)
    for run in runs:
        simulation = simulate(scenario, run)
        truth = simulation.truth
        inputs = targets.record_graph_inputs(simulation, context)
        bounds.append(pcrlb_for_simulation(simulation, context))  # evaluate's bound
        tracks = _graph(context, inputs, smoother=variants)
        if variants:
            weighted = [e.upstream["weighted"] for e in inputs if "weighted" in e.upstream]
            tracks["weighted"] = Track.from_estimates("weighted", weighted)
            dirty = targets.with_outliers(inputs, run)
            tracks["graph+outliers"] = _graph(context, dirty)["graph"]
            gaussian = targets.with_graph(context, robust_loss="none")
            tracks["gaussian"] = _graph(gaussian, inputs)["graph"]
            tracks["gaussian+outliers"] = _graph(gaussian, dirty)["graph"]
        for name, track in tracks.items():
            errors.setdefault(name, []).append(errors_on_grid(track, truth))
            inside.setdefault(name, []).append(inside_two_sigma_on_grid(track, truth))
        online = tracks["graph"]
        index = np.searchsorted(truth.time_s, online.time_s - 1e-6)
        offset = np.full(len(truth.time_s), np.nan)
        offset[index] = online.carrier_offset_hz - truth.carrier_offset_hz[index]
        offsets.append(offset)
        # Each row's last judgement (later re-judgements applied), as metrics.json counts it.
        sensed = SensedRecord()
        for e in inputs:
            sensed.add(e.time_s, e.measurements, e.sensed_state, e.rejudged)
        counts = confusion_counts(simulation.true_propagation, sensed.states())
        confusion = {key: confusion[key] + counts[key] for key in confusion}
    as_array = {name: np.array(v) for name, v in errors.items()}
    inside_array = {name: np.array(v) for name, v in inside.items()}
    offset_error = np.array(offsets) if context.estimates_offset else None
    return Runs(np.array(bounds), as_array, inside_array, offset_error, confusion)


@pytest.fixture(scope="module")
def paper() -> Runs:
    return _score(load_scenario(SCENARIOS / "paper.yaml"), variants=True)


@pytest.fixture(scope="module")
def los() -> Runs:
    return _score(load_scenario(SCENARIOS / "paper-los.yaml"), variants=True)


@pytest.fixture(scope="module")
def offset() -> Runs:
    """paper.yaml with a 450 Hz transmitter offset drifting as a 0.01 Hz/sqrt(s) walk; the trackers know neither."""
    return _score(targets.offset_scenario(load_scenario(SCENARIOS / "paper.yaml")), variants=False, runs=OFFSET_RUNS)


@pytest.fixture(scope="module")
def paper_known_carrier() -> Runs:
    """paper.yaml on the runs of :func:`offset`, the default graph only."""
    return _score(load_scenario(SCENARIOS / "paper.yaml"), variants=False, runs=OFFSET_RUNS)


# --- accuracy against the weighted mean and the PCRLB ------------------------------------------------


def test_paper_online_is_four_times_better_than_the_weighted_mean(paper):
    ratio = paper.stats("weighted")["rmse"] / paper.stats("graph")["rmse"]
    assert ratio >= 4.0  # measured 14.5x on runs 0-3 (session 7)


def test_paper_online_rmse_within_one_and_a_half_pcrlb(paper):
    assert paper.stats("graph")["rmse_ratio"] <= 1.5  # measured 1.209 on runs 0-3 (session 10; 1.232 in session 7)


def test_paper_online_mean_error_within_the_mean_pcrlb(paper):
    # Was a strict xfail at 1.166 (runs 0-3) against the bound for exact UAV states; against the bound
    # with the navigation errors and the NLOS bias states (session 7, docs/graph.md) it is met.
    assert paper.stats("graph")["mean_ratio"] <= 1.0  # measured 0.966 on runs 0-3 (session 10; 0.974 in session 7)


def test_paper_smoother_within_seven_tenths_of_the_pcrlb(paper):
    assert paper.stats("smoother", over="graph")["rmse_ratio"] <= 0.7  # measured 0.542 on runs 0-3


def test_stop_and_go_motion_catches_the_start_and_the_stop():
    # paper.yaml run 0: the emitter starts at 40 s, stops at 240 s and starts again at 300 s (while no UAV is LOS).
    scenario = load_scenario(SCENARIOS / "paper.yaml")
    context = tracking_context(scenario)
    simulation = simulate(scenario, 0)
    inputs = targets.record_graph_inputs(simulation, context)
    early = (simulation.truth.time_s >= 40) & (simulation.truth.time_s < 60)
    rmse = {}
    for rate in (0.0, scenario.estimation.graph.manoeuvre_rate_per_s):
        fusion = GraphFusion(targets.with_graph(context, manoeuvre_rate_per_s=rate))
        online = [out["graph"] for out in map(fusion.step, inputs) if "graph" in out]
        errors = errors_on_grid(Track.from_estimates("graph", online), simulation.truth)
        rmse[rate] = np.sqrt(np.nanmean(errors[early] ** 2))
    tried = np.array(fusion.online.manoeuvre_times_s)
    assert np.any((tried > 40) & (tried <= 41.5)) and np.any((tried > 240) & (tried <= 241.5))  # both at +0.5 s
    assert np.any(np.isclose(tried, 300.5))  # in the group tried when U2 turns LOS after the blind 300-310 s
    assert rmse[rate] < 0.6 * rmse[0.0]  # measured 5.28 m against 10.57 m with CV only, 40-60 s


def test_los_only_online_within_one_point_two_pcrlb(los):
    assert los.stats("graph")["rmse_ratio"] <= 1.2  # measured 0.731 on runs 0-3 (session 7 bound)


# --- sensing, calibration, robustness, carrier offset --------------------------------------------------


def test_power_cue_detects_nlos(paper):
    c = paper.confusion
    recall = c["nlos_sensed_nlos"] / (c["nlos_sensed_nlos"] + c["nlos_sensed_los"])
    false_alarms = c["los_sensed_nlos"] / (c["los_sensed_nlos"] + c["los_sensed_los"])
    assert recall >= 0.95  # measured 97.7 % on runs 0-3 (session 7; 100.0 % in session 6)
    assert false_alarms <= 0.02  # measured 1.6 % on runs 0-3 (session 7; 0.1 % in session 6)


def test_online_two_sigma_ellipses_are_calibrated(paper, los):
    assert 0.85 <= paper.inside_share("graph") <= 0.99  # measured 96.1 % on runs 0-3
    assert 0.85 <= los.inside_share("graph") <= 0.99  # measured 97.0 % on runs 0-3


def test_los_only_smoother_ellipses_are_calibrated(los):
    assert 0.85 <= los.inside_share("smoother") <= 0.99  # measured 93.0 % on runs 0-3


def test_paper_smoother_ellipses_are_calibrated(paper):
    assert 0.85 <= paper.inside_share("smoother") <= 0.99  # measured 94.9 % on runs 0-3


def test_gross_outliers_barely_move_the_robust_graph(paper, los):
    assert paper.growth("graph", "graph+outliers") < 0.20  # measured +1.2 % on runs 0-3
    assert los.growth("graph", "graph+outliers") < 0.20  # measured -43 % on runs 0-3 (one clean run worse)
    # Beside it, the Gaussian-loss graph on the same rows: the outliers are no small matter.
    assert paper.growth("gaussian", "gaussian+outliers") > 1.0  # measured +362 % on runs 0-3
    assert los.growth("gaussian", "gaussian+outliers") > 1.0  # measured +508 % on runs 0-3


def test_unknown_carrier_offset_is_estimated_at_little_cost(paper_known_carrier, offset):
    # Was a strict xfail at 1.526 on runs 0-9 (the carrier's drift-rate state, session 6). Since the
    # per-UAV covariances are matched between UAVs (session 7, docs/windowed.md) it is 1.490, but
    # not through the offset: the unknown-offset graph is unchanged (6.81 m over runs 0-9), the
    # known-carrier one rose from 4.55 to 4.65 m (the wider windowed covariances reach the graph's
    # first prior through the weighted mean).
    unknown, known = offset.errors["graph"], paper_known_carrier.errors["graph"]
    # Over the epochs both have: the blind start with an unknown offset comes 10 s later (29.5 s).
    common = np.isfinite(unknown) & np.isfinite(known)
    ratio = np.sqrt(np.mean(unknown[common] ** 2) / np.mean(known[common] ** 2))
    # measured 1.490 on runs 0-9 (session 7), 1.494 at fdcc926; 1.502 since the LOS std's own prior weight
    # (session 8, error_model_los_prior_rows): the unknown-offset graph 6.77 -> 6.78 m, the known-carrier one
    # 4.53 -> 4.52 m, so the ratio rose without the unknown-offset graph getting worse.
    assert ratio <= 1.52
    offset_rmse = np.sqrt(np.nanmean(offset.offset_error_hz**2))
    assert offset_rmse < 1.0  # [Hz] of a 450 Hz offset; measured 0.68 Hz over runs 0-9 (also at commit 004e707)
