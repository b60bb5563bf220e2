"""Honest per-UAV covariances (issue 14 F, session 7): covariance matching between UAVs, and its effect.

The unit tests check :class:`PeerCovarianceMatching` against the covariances it must recover on
Gaussian errors drawn with known covariances; the accuracy test runs the windowed solver and the
EKF of a tune-half scenario (t04's 25 m/s emitter and eight UAVs, seed 4, shortened) and checks
the 2-sigma coverage of their reported covariances, which before this matching was 0-65 %.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sdftrack.estimate.windowed_peers import PeerCovarianceMatching

SUITE = Path(__file__).resolve().parents[1] / "scenarios" / "suite"


def draw_epochs(true_covariances, reported_covariances, epochs: int, seed: int):
    """Per epoch: every UAV's estimate (the common truth plus an error of its true covariance) and its reported one."""
    rng = np.random.default_rng(seed)
    truth = np.array([500.0, -200.0])
    roots = [np.linalg.cholesky(c) for c in true_covariances]
    for _ in range(epochs):
        positions = np.array([truth + root @ rng.standard_normal(2) for root in roots])
        yield positions, np.array(reported_covariances)


def test_matching_recovers_the_covariance_one_uav_leaves_out_and_adds_nothing_to_honest_ones():
    """Four UAVs, one reporting a sixteenth of its true covariance: the excess is the rest, the others get ~0.

    A pair adds only when its mean NEES exceeds chi-square(2)'s 95 % quantile (its window counted
    as one draw, since real errors are slow biases): one reporting a quarter of its covariance is
    not found here: its pairs' mean NEES is within what one draw allows.
    """
    true = [
        np.array([[400.0, 150.0], [150.0, 900.0]]),
        np.array([[2500.0, 0.0], [0.0, 100.0]]),
        np.array([[300.0, -100.0], [-100.0, 300.0]]),
        np.array([[1600.0, 400.0], [400.0, 1600.0]]),
    ]
    reported = [c.copy() for c in true]
    reported[3] = true[3] / 16
    matching = PeerCovarianceMatching(window=4000, min_epochs=5, gate_probability=0.95)
    names = ["U1", "U2", "U3", "U4"]
    for positions, covariances in draw_epochs(true, reported, 4000, seed=1):
        excess = matching.excess(names, positions, covariances)
    np.testing.assert_allclose(excess[3], true[3] - reported[3], atol=0.1 * np.trace(true[3]))
    for honest in range(3):
        assert np.trace(excess[honest]) < 0.1 * np.trace(true[honest]), (honest, excess[honest])
    assert np.all(np.linalg.eigvalsh(excess) >= -1e-9)  # positive semi-definite
    # A quarter is within one draw's chance: nothing is added (the gate's price).
    reported[3] = true[3] / 4
    matching = PeerCovarianceMatching(window=4000, min_epochs=5, gate_probability=0.95)
    for positions, covariances in draw_epochs(true, reported, 4000, seed=1):
        excess = matching.excess(names, positions, covariances)
    assert not excess.any()


def test_matching_of_two_uavs_splits_their_excess_and_waits_for_min_epochs():
    """Two UAVs cannot tell whose error it is: each gets half; nothing before a pair has min_epochs."""
    true = [np.diag([900.0, 900.0]), np.diag([900.0, 900.0])]
    reported = [np.diag([100.0, 100.0]), np.diag([100.0, 100.0])]
    matching = PeerCovarianceMatching(window=3000, min_epochs=5, gate_probability=0.95)
    for k, (positions, covariances) in enumerate(draw_epochs(true, reported, 3000, seed=2)):
        excess = matching.excess(["A", "B"], positions, covariances)
        if k < 4:
            assert not excess.any()
    np.testing.assert_allclose(excess[0], excess[1])
    np.testing.assert_allclose(excess[0], np.diag([800.0, 800.0]), atol=100.0)
    # A UAV alone, or one whose pairs are not yet ready, gets no excess.
    assert not matching.excess(["A"], positions[:1], covariances[:1]).any()
    late = matching.excess(["A", "B", "C"], np.vstack([positions, [0.0, 0.0]]), np.vstack([covariances, reported[:1]]))
    assert not late[2].any()


def per_uav_coverage(methods: list[str], duration_s: float) -> dict[str, float]:
    """2-sigma coverage per track of t04 (tune half), run 0, shortened to ``duration_s`` and four UAVs."""
    from sdftrack.estimate.pipeline import run_methods
    from sdftrack.evaluate.metrics import inside_two_sigma_on_grid
    from sdftrack.evaluate.scoring import tracking_context
    from sdftrack.scenario.load import load_scenario
    from sdftrack.simulate.run import simulate

    scenario = load_scenario(SUITE / "t04-fast-8uav-multipath.yaml")
    scenario = scenario.model_copy(update={"duration_s": duration_s, "uavs": scenario.uavs[::2]})
    simulation = simulate(scenario, 0)
    result = run_methods(simulation.measurements, tracking_context(scenario), methods)
    out = {}
    for name, track in result.tracks.items():
        inside = inside_two_sigma_on_grid(track, simulation.truth)
        out[name] = float(np.nanmean(inside))
    return out


@pytest.mark.accuracy
def test_per_uav_covariances_hold_the_truth_on_a_fast_emitter_seen_by_four_uavs():
    """t04 (25 m/s emitter, UAVs 3-4.5 km out), four UAVs, 200 s: median per-UAV 2-sigma coverage >= 50 %.

    Without the matching between UAVs (commit 004e707) the same run gives windowed 7-65 % (median
    10 %) and EKF 0-19 % (median 0.3 %) per UAV: the stationary fits absorb the 25 m/s motion, the
    EKFs sit km off and fit every DFS. With it: windowed 63-88 % (median 76 %), EKF 41-74 % (median 63 %).
    """
    coverage = per_uav_coverage(["windowed", "ekf"], 200.0)
    windowed = [v for k, v in coverage.items() if k.startswith("windowed:")]
    ekf = [v for k, v in coverage.items() if k.startswith("ekf:")]
    assert len(windowed) == 4 and len(ekf) == 4, coverage
    assert np.median(windowed) >= 0.5, coverage
    assert np.median(ekf) >= 0.5, coverage
    assert max(windowed + ekf) <= 0.99, coverage  # not so wide that it holds everything
