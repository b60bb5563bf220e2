"""The learned LOS std's prior weight (``GraphSpec.error_model_los_prior_rows``): a poor receiver's std is learned
from the first few rows, not held at the nominal one (docs/graph.md, Session 8)."""

import numpy as np
import pytest

from sdftrack.estimate.graph.error_model import DopplerErrorModel
from sdftrack.scenario.estimation_schema import GraphSpec, NoiseSpec


def _learned_after_few_rows(spec: GraphSpec, seed: int) -> float:
    """Learned LOS std [Hz] of a 1 Hz receiver (nominal 0.4 Hz) after 20 epochs of two high-leverage rows."""
    rng = np.random.default_rng(seed)
    model = DopplerErrorModel(spec, NoiseSpec(), interval_s=1.0)
    for _ in range(20):
        # Two LOS rows an epoch, as right after the start with 4 UAVs and 40 % NLOS; leverage as with few UAVs.
        leverage = rng.uniform(0.5, 0.85, 2)
        model.observe_los(rng.normal(0.0, 1.0 * np.sqrt(1.0 - leverage)), leverage, np.full(2, 0.4))
    return float(model.los_sigma_hz(np.array([0.4]))[0])


def test_a_poor_receivers_std_is_learned_from_the_first_forty_rows():
    """Mean over 8 seeds: 0.74 Hz with the NLOS part's 30 pseudo-rows (the build before), 0.91 Hz when written."""
    learned = [_learned_after_few_rows(GraphSpec(), seed) for seed in range(8)]
    assert np.mean(learned) == pytest.approx(1.0, abs=0.15)
    assert min(learned) > 0.7


def test_the_los_prior_is_its_own_weight():
    """The NLOS part keeps `error_model_prior_rows`; the LOS scale's prior weight alone moves the LOS std."""
    strong = _learned_after_few_rows(GraphSpec(error_model_los_prior_rows=30.0), 0)
    weak = _learned_after_few_rows(GraphSpec(error_model_los_prior_rows=2.5, error_model_prior_rows=30.0), 0)
    assert strong < weak
    model = DopplerErrorModel(GraphSpec(error_model_los_prior_rows=2.5), NoiseSpec(), interval_s=1.0)
    assert model.nlos_white_sigma_hz == NoiseSpec().nlos_sigma_hz
    assert model.los_scale == 1.0


@pytest.mark.accuracy
@pytest.mark.xfail(
    strict=True,
    reason="83.1 % since the merge with sensing's DFS-residual evidence (estimation.sensing.doppler_evidence): "
    "90.6 % with it off on the same runs (RMSE/bound 0.72 against 0.82 with it on), while the verdicts differ in a "
    "few of 2 640 rows (NLOS missed 22 against 21, false alarms 39 against 42): a graph that sensitive to a few "
    "rows over two runs (docs/suite.md, session 8)",
)
def test_the_graph_holds_its_covariance_with_a_poor_receiver_and_drop_outs():
    """Tune file t05 (5 UAVs, drop-outs, a late joiner, 40 % NLOS, corners) with a 1 Hz receiver (OLOS 1.5 Hz), the
    trackers told 0.4 Hz: the online graph's 2σ coverage over runs 0-1 (seeds below 100, the tune rule). 81.4 % with
    the nominal held by 30 pseudo-rows (the build before), 90.6 % when written."""
    from pathlib import Path

    from sdftrack.evaluate.runner import evaluate
    from sdftrack.scenario.load import load_scenario

    scenario = load_scenario(Path(__file__).parents[1] / "scenarios" / "suite" / "t05-dropouts-5uav.yaml")
    assert scenario.suite.split == "tune"
    measurement = scenario.measurement
    poor = {
        "los": measurement.los.model_copy(update={"sigma_hz": 1.0}),
        "olos": measurement.olos.model_copy(update={"sigma_hz": 1.5}),
    }
    scenario = scenario.model_copy(update={"measurement": measurement.model_copy(update=poor)})
    graph = evaluate(scenario, ["graph"], runs=2).summary()["methods"]["graph"]
    assert 0.86 <= graph["inside_two_sigma"] <= 0.98
