"""Speed of one EKF predict+update: sdftrack's filterpy-based filter against a plain Stone Soup EKF.

Both filters run the same model (nearly-constant velocity, q = accel_sigma^2 of
scenarios/paper.yaml; the Doppler of :mod:`sdftrack.doppler` with its analytic
Jacobian) on the same DFSs of paper.yaml's U1. Stone Soup is a dev-only
dependency: it is imported here and nowhere in the package.

Run: ``/tmp/venv/bin/pytest tests/benchmarks/test_ekf_benchmark.py --benchmark-enable``; by
default (``--benchmark-disable`` in the pytest options) each benchmark runs once, untimed.
The speed ratio is printed (CPU time, ``time.process_time``, measured in one process), never asserted.
The whole bank over a paper.yaml run is timed on epochs recorded once from the pipeline (so
only :class:`EkfBank` is timed); its least CPU time is recorded in ``extra_info`` and printed,
not asserted (target: <= 0.35 s per run).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from stonesoup.base import Property
from stonesoup.models.measurement.nonlinear import NonLinearGaussianMeasurement
from stonesoup.models.transition.linear import CombinedLinearGaussianTransitionModel, ConstantVelocity
from stonesoup.predictor.kalman import ExtendedKalmanPredictor
from stonesoup.types.array import CovarianceMatrix, StateVector
from stonesoup.types.detection import Detection
from stonesoup.types.hypothesis import SingleHypothesis
from stonesoup.types.state import GaussianState
from stonesoup.updater.kalman import ExtendedKalmanUpdater

from sdftrack.doppler import planar_doppler_hz, planar_doppler_jacobian
from sdftrack.estimate.base import EpochInput
from sdftrack.estimate.ekf import DopplerEkf, EkfBank, FilterConfig
from sdftrack.estimate.pipeline import stage_inputs
from sdftrack.evaluate.runner import tracking_context
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import simulate
from sdftrack.types import Estimate, Propagation

pytestmark = pytest.mark.benchmark

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper.yaml"
#: DFSs of U1 used (paper.yaml's first 120 s) [-].
STREAM_LENGTH = 120
#: Stone Soup orders the CV state [x, vx, y, vy]; sdftrack [x, y, vx, vy].
SDFTRACK_ORDER = [0, 2, 1, 3]
EPOCH = datetime(2026, 1, 1)


class DopplerMeasurement(NonLinearGaussianMeasurement):
    """The DFS of :func:`sdftrack.doppler.planar_doppler_hz` as a Stone Soup measurement model."""

    uav_position_m: np.ndarray = Property(doc="UAV position [m]")
    uav_velocity_mps: np.ndarray = Property(doc="UAV velocity [m/s]")
    carrier_hz: float = Property(doc="Nominal carrier [Hz]")
    emitter_altitude_m: float = Property(default=0.0, doc="Emitter plane height [m]")

    @property
    def ndim_meas(self) -> int:
        return 1

    def _planar(self, state) -> np.ndarray:
        return np.asarray(state.state_vector, float)[SDFTRACK_ORDER, 0]

    def function(self, state, noise=False, **kwargs) -> StateVector:
        value = planar_doppler_hz(
            self._planar(state), self.uav_position_m, self.uav_velocity_mps, self.carrier_hz, self.emitter_altitude_m
        )
        if noise is True:
            noise = self.rvs()
        return StateVector([[float(value)]]) + noise

    def jacobian(self, state, **kwargs) -> np.ndarray:
        jacobian = planar_doppler_jacobian(
            self._planar(state), self.uav_position_m, self.uav_velocity_mps, self.carrier_hz, self.emitter_altitude_m
        )
        return jacobian[SDFTRACK_ORDER][None, :]

    def rvs(self, num_samples=1, **kwargs):
        return StateVector(np.sqrt(self.noise_covar[0, 0]) * np.random.standard_normal((1, num_samples)))

    def pdf(self, state1, state2, **kwargs):
        innovation = float(state1.state_vector[0, 0] - self.function(state2)[0, 0])
        variance = float(self.noise_covar[0, 0])
        return np.exp(-0.5 * innovation**2 / variance) / np.sqrt(2 * np.pi * variance)


@dataclass(frozen=True)
class Stream:
    """U1's DFSs of paper.yaml run 0 and a start near the truth."""

    time_s: np.ndarray
    position_m: np.ndarray
    velocity_mps: np.ndarray
    doppler_hz: np.ndarray
    sigma_hz: np.ndarray
    start_state: np.ndarray
    start_covariance: np.ndarray
    accel_sigma: float
    carrier_hz: float
    altitude_m: float


@pytest.fixture(scope="module")
def paper_run():
    scenario = load_scenario(PAPER)
    scenario = scenario.model_copy(update={"duration_s": float(STREAM_LENGTH)})
    return scenario, simulate(scenario, 0)


@pytest.fixture(scope="module")
def stream(paper_run) -> Stream:
    scenario, simulation = paper_run
    rows = simulation.measurements.take(simulation.measurements.uav == "U1")
    state = simulation.true_propagation[simulation.measurements.uav == "U1"]
    noise = scenario.estimation.noise
    sigma = np.where(state == Propagation.NLOS, noise.nlos_sigma_hz, noise.los_sigma_hz)
    truth = simulation.truth
    start = np.array([*truth.emitter_position_m[0, :2] + [60.0, -40.0], 0.0, 0.0])
    return Stream(
        rows.time_s, rows.position_m, rows.velocity_mps, rows.doppler_hz, sigma, start,
        np.diag([100.0**2, 100.0**2, 2.0**2, 2.0**2]), scenario.estimation.accel_sigma,
        scenario.carrier_hz, scenario.emitter.altitude_m,
    )  # fmt: skip


def sdftrack_filter(stream: Stream, paper_run, **ekf) -> DopplerEkf:
    """sdftrack's filter with the model of the Stone Soup one: CV, known carrier, no NLOS bias state."""
    scenario, _ = paper_run
    settings = {"nlos_bias_sigma_hz": 0.0, "gate_probability": 1 - 1e-12, **ekf}
    estimation = scenario.estimation.model_copy(update={"ekf": scenario.estimation.ekf.model_copy(update=settings)})
    config = FilterConfig.from_context(tracking_context(scenario.model_copy(update={"estimation": estimation})))
    state, covariance = stream.start_state, stream.start_covariance
    if config.layout.dim > 4:  # the default layout: the NLOS bias state after the kinematics
        state = np.append(state, 0.0)
        covariance = np.pad(covariance, (0, 1)) + np.diag([0, 0, 0, 0, 16.0])
    return DopplerEkf(config, state, covariance, stream.time_s[0] - 1.0)


class StoneSoupEkf:
    """A straightforward Stone Soup EKF of the same model (what a user would write with it)."""

    def __init__(self, stream: Stream) -> None:
        q = stream.accel_sigma**2
        self.stream = stream
        self.predictor = ExtendedKalmanPredictor(
            CombinedLinearGaussianTransitionModel([ConstantVelocity(q), ConstantVelocity(q)])
        )
        self.updater = ExtendedKalmanUpdater(measurement_model=None)
        order = np.argsort(SDFTRACK_ORDER)  # sdftrack -> Stone Soup order
        self.state = GaussianState(
            StateVector(stream.start_state[order]),
            CovarianceMatrix(stream.start_covariance[np.ix_(order, order)]),
            timestamp=EPOCH + timedelta(seconds=float(stream.time_s[0] - 1.0)),
        )

    def step(self, k: int, time_s: float) -> None:
        stream = self.stream
        timestamp = EPOCH + timedelta(seconds=float(time_s))
        model = DopplerMeasurement(
            ndim_state=4,
            mapping=(0, 1, 2, 3),
            noise_covar=CovarianceMatrix([[stream.sigma_hz[k] ** 2]]),
            uav_position_m=stream.position_m[k],
            uav_velocity_mps=stream.velocity_mps[k],
            carrier_hz=stream.carrier_hz,
            emitter_altitude_m=stream.altitude_m,
        )
        prediction = self.predictor.predict(self.state, timestamp=timestamp)
        detection = Detection(StateVector([[stream.doppler_hz[k]]]), timestamp=timestamp, measurement_model=model)
        self.state = self.updater.update(SingleHypothesis(prediction, detection))

    @property
    def sdftrack_state(self) -> np.ndarray:
        return np.asarray(self.state.state_vector, float)[SDFTRACK_ORDER, 0]


def _cycling(stream: Stream, step):
    """A call per benchmark round: the next DFS of the stream, time running on past its end."""
    counter = iter(range(10**9))

    def one_step():
        n = next(counter)
        k = n % len(stream.time_s)
        step(k, float(stream.time_s[0] + n))

    return one_step


def test_sdftrack_ekf_one_predict_update(benchmark, stream, paper_run):
    ekf = sdftrack_filter(stream, paper_run)

    def step(k, time_s):
        ekf.assimilate(time_s, stream.doppler_hz[k], stream.sigma_hz[k], stream.position_m[k], stream.velocity_mps[k])

    benchmark.pedantic(_cycling(stream, step), rounds=300, warmup_rounds=10, iterations=1)
    assert np.all(np.isfinite(ekf.state))


def test_sdftrack_ekf_default_layout_one_predict_update(benchmark, stream, paper_run):
    """The filter as the bank runs it on paper.yaml: NLOS bias state and chi-square gate on."""
    defaults = load_scenario(PAPER).estimation.ekf
    ekf = sdftrack_filter(
        stream, paper_run, nlos_bias_sigma_hz=defaults.nlos_bias_sigma_hz, gate_probability=defaults.gate_probability
    )

    def step(k, time_s):
        nlos = stream.sigma_hz[k] > stream.sigma_hz.min()
        ekf.assimilate(
            time_s, stream.doppler_hz[k], stream.sigma_hz[k], stream.position_m[k], stream.velocity_mps[k], nlos
        )

    benchmark.pedantic(_cycling(stream, step), rounds=300, warmup_rounds=10, iterations=1)
    assert ekf.state.shape == (5,)


def test_stonesoup_ekf_one_predict_update(benchmark, stream):
    ekf = StoneSoupEkf(stream)
    benchmark.pedantic(_cycling(stream, ekf.step), rounds=100, warmup_rounds=5, iterations=1)
    assert np.all(np.isfinite(ekf.sdftrack_state))


def test_ekf_bank_one_epoch_of_five_uavs(benchmark, paper_run):
    """The whole bank (5 UAVs, their surviving hypotheses, one batched model call) on one epoch."""
    scenario, simulation = paper_run
    bank = EkfBank(tracking_context(scenario))
    epochs = list(simulation.measurements.epochs())
    truth = simulation.truth
    covariance = np.full((4, 4), np.nan)
    covariance[:2, :2] = np.eye(2) * 50.0**2
    inputs = []
    for k, (time_s, rows) in enumerate(epochs):
        start = Estimate(time_s, np.array([*truth.emitter_position_m[k, :2], np.nan, np.nan]), covariance)
        upstream = {f"windowed:{uav}": start for uav in rows.uav} if k == 0 else {}
        n = len(rows)
        inputs.append(EpochInput(time_s, rows, np.zeros(n, int), np.full(n, 0.4), upstream))
    for epoch in inputs[:-1]:
        bank.step(epoch)
    estimates = benchmark.pedantic(
        lambda fresh: fresh.step(inputs[-1]), setup=lambda: ((copy.deepcopy(bank),), {}), rounds=30, iterations=1
    )
    assert sorted(estimates) == [f"ekf:U{i}" for i in range(1, 6)]


@pytest.fixture(scope="module")
def paper_epochs():
    """A whole paper.yaml run (400 epochs, 5 UAVs) as the bank sees it: DFSs, sensing, windowed estimates."""
    scenario = load_scenario(PAPER)
    context = tracking_context(scenario)
    simulation = simulate(scenario, 0)
    return context, stage_inputs(simulation.measurements, context, "ekf")


def test_ekf_bank_over_a_paper_run(benchmark, paper_epochs):
    """The bank's CPU time over a whole paper run, recorded (``extra_info``, printed), not asserted."""
    context, inputs = paper_epochs
    cpu_s: list[float] = []

    def run() -> EkfBank:
        bank = EkfBank(context)
        start = time.process_time()
        for epoch in inputs:
            bank.step(epoch)
        cpu_s.append(time.process_time() - start)
        return bank

    bank = benchmark.pedantic(run, rounds=3, iterations=1)
    benchmark.extra_info.update(epochs=len(inputs), min_cpu_s=min(cpu_s))
    print(f"EkfBank over a paper run ({len(inputs)} epochs): {min(cpu_s):.3f} s CPU, best of {len(cpu_s)}")
    assert sorted(bank.reinitialisation_count) == [f"U{i}" for i in range(1, 6)]


def _pass_cpu_s(make, step, stream: Stream, repeats: int = 3) -> tuple[float, object]:
    """Least CPU time of a full pass over the stream, each pass from a fresh filter (one filter at a time,
    so one library's garbage collections do not land in the other's timing)."""
    best, last = np.inf, None
    for _ in range(repeats):
        last = make()
        start = time.process_time()
        for k, time_s in enumerate(stream.time_s):
            step(last, k, time_s)
        best = min(best, time.process_time() - start)
    return best, last


def _sdftrack_step(ekf, k, time_s, stream):
    ekf.assimilate(time_s, stream.doppler_hz[k], stream.sigma_hz[k], stream.position_m[k], stream.velocity_mps[k])


def test_same_estimates_as_stonesoup_and_the_speed_ratio(stream, paper_run):
    ours_cpu_s, ours = _pass_cpu_s(
        lambda: sdftrack_filter(stream, paper_run), lambda f, k, t: _sdftrack_step(f, k, t, stream), stream
    )
    theirs_cpu_s, theirs = _pass_cpu_s(lambda: StoneSoupEkf(stream), lambda f, k, t: f.step(k, t), stream)
    # The same model on the same DFSs: the same estimate (the gate is open in this comparison).
    np.testing.assert_allclose(ours.state, theirs.sdftrack_state, rtol=1e-6, atol=1e-6)
    speedup = theirs_cpu_s / ours_cpu_s
    n = len(stream.time_s)
    print(f"per update: sdftrack {ours_cpu_s / n * 1e6:.0f} us, Stone Soup {theirs_cpu_s / n * 1e6:.0f} us, "
          f"speed-up {speedup:.1f}x")  # fmt: skip
