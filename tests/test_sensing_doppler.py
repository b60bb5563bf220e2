"""Propagation judged from power and the DFS residuals together (docs/suite.md, Session 8)."""

from __future__ import annotations

import numpy as np
from scipy.stats import norm
from test_sensing_heavy_nlos import judge_heavy_nlos_ring

from sdftrack.doppler import planar_doppler_hz
from sdftrack.measure.doppler_evidence import DopplerEvidence, DopplerPrediction, predict_doppler
from sdftrack.measure.sensing import PowerSensor
from sdftrack.scenario.schema import SensingSpec
from sdftrack.types import Estimate, Propagation

NLOS = int(Propagation.NLOS)
UAVS = np.array([f"U{i}" for i in range(8)])
LEVEL_DB = 10.0
#: The DFS residual std of a LOS row against the prediction, and the NLOS biases' spread [Hz].
LOS_STD_HZ, BIAS_STD_HZ = 0.5, 8.0


def _judge_heavy_nlos_with_dfs(evidence: DopplerEvidence | None, seed: int = 21) -> tuple[float, float]:
    """The shares of OLOS rows judged NLOS and of NLOS rows judged LOS in test_sensing_heavy_nlos.py's ring, each
    row with its DFS residual (LOS/OLOS N(0, 0.5²), NLOS a bias per 30 s stretch from N(0, 8²) plus that noise)."""
    olos_as_nlos, nlos_missed, _ = judge_heavy_nlos_ring(
        seed=seed, with_dfs=True, evidence=evidence, los_std_hz=LOS_STD_HZ, bias_std_hz=BIAS_STD_HZ
    )
    return olos_as_nlos, nlos_missed


def _evidence() -> DopplerEvidence:
    return DopplerEvidence(bias_prior_hz=10.0, prior_rows=30.0, memory_rows=2000.0)


def test_dfs_residuals_judge_olos_rows_that_power_alone_calls_nlos():
    """Where power alone judges 13 % of the OLOS rows NLOS (the strict xfail of test_sensing_heavy_nlos.py),
    power and the DFS residuals together judge at most 5 % NLOS, keeping NLOS recall at least 95 %."""
    power_only, _ = _judge_heavy_nlos_with_dfs(None)
    assert power_only > 0.08  # the limit this test is about (10.8 % here)
    olos_as_nlos, nlos_missed = _judge_heavy_nlos_with_dfs(_evidence())
    assert olos_as_nlos <= 0.05
    assert nlos_missed <= 0.05


def test_without_a_prediction_the_verdicts_are_power_alone():
    """Rows without a DFS prediction (no graph estimate yet) are judged exactly as by power alone."""
    rng = np.random.default_rng(3)
    alone, combined = PowerSensor(SensingSpec()), PowerSensor(SensingSpec(), _evidence())
    for epoch in range(200):
        ranges = np.full(8, 2000.0)
        excess = np.where(np.arange(8) >= 4, 10.0, 0.0) + (6.0 if epoch % 40 > 20 else 0.0) * (np.arange(8) == 2)
        power = LEVEL_DB - 20 * np.log10(ranges) - excess + rng.normal(0.0, 2.0, 8)
        nothing = DopplerPrediction(np.full(8, np.nan), np.full(8, np.nan))
        given = None if epoch % 2 else nothing
        np.testing.assert_array_equal(
            alone.update(UAVS, power, ranges, np.zeros(8)), combined.update(UAVS, power, ranges, np.zeros(8), given)
        )


def test_log_likelihood_ratio_is_that_of_the_two_gaussians():
    """l = log N(r; 0, k s² + σ_b²) - log N(r; 0, k s²) at the learned k and σ_b², against scipy."""
    evidence = _evidence()
    rng = np.random.default_rng(5)
    s2 = np.full(400, 0.25)
    learn = DopplerPrediction(rng.normal(0.0, 1.0, 400), s2)  # LOS rows twice as wide as predicted
    evidence.learn(learn, np.ones(400, bool), np.zeros(400, bool))
    assert 3.0 < evidence.los_scale < 5.0
    residual = np.array([-12.0, -1.0, 0.0, 0.4, 3.0, 20.0])
    prediction = DopplerPrediction(residual, np.full(6, 0.25))
    los = evidence.los_scale * 0.25
    expected = norm.logpdf(residual, 0, np.sqrt(los + evidence.bias_variance_hz2)) - norm.logpdf(
        residual, 0, np.sqrt(los)
    )
    np.testing.assert_allclose(evidence.log_likelihood_ratio(prediction), expected, rtol=1e-12, atol=1e-12)


def test_prediction_matches_the_doppler_model_and_central_differences():
    """The residual is z - h(x(t)) - offset with x carried by CV; the variance HPH^T + var(offset) + σ0², H by
    central differences of the project's Doppler model."""
    state = np.array([100.0, -200.0, 5.0, -3.0])
    covariance = np.diag([400.0, 900.0, 1.0, 2.0])
    estimate = Estimate(10.0, state, covariance, carrier_offset_hz=12.0, carrier_offset_std_hz=0.5)
    position = np.array([[1500.0, 800.0, 300.0], [-900.0, 2000.0, 300.0]])
    velocity = np.array([[30.0, 0.0, 0.0], [0.0, -30.0, 0.0]])
    carrier, altitude, dt = 433e6, 2.0, 1.0
    carried = state + dt * np.array([state[2], state[3], 0.0, 0.0])
    truth = planar_doppler_hz(carried, position, velocity, carrier, altitude) + 12.0
    z = truth + np.array([0.7, -1.1])
    prediction = predict_doppler(estimate, 11.0, position, velocity, z, np.full(2, 0.3), carrier, altitude, 0.0)
    np.testing.assert_allclose(prediction.residual_hz, [0.7, -1.1], atol=1e-9)
    jacobian = np.zeros((2, 4))
    for i in range(4):
        step = np.zeros(4)
        step[i] = 1e-3
        jacobian[:, i] = (
            planar_doppler_hz(carried + step, position, velocity, carrier, altitude)
            - planar_doppler_hz(carried - step, position, velocity, carrier, altitude)
        ) / 2e-3
    transition = np.eye(4)
    transition[0, 2] = transition[1, 3] = dt
    carried_cov = transition @ covariance @ transition.T
    expected = np.einsum("ni,ij,nj->n", jacobian, carried_cov, jacobian) + 0.25 + 0.09
    np.testing.assert_allclose(prediction.variance_hz2, expected, rtol=1e-6)
