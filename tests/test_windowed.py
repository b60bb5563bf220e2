"""The classic windowed SDF solver: closed form, refinement, mirror ambiguity, degenerate windows, noise."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sdftrack.doppler import SPEED_OF_LIGHT_MPS, doppler_shift_hz
from sdftrack.estimate.base import EpochInput, TrackingContext
from sdftrack.estimate.windowed import Window, WindowedSolver, WindowedSolverBank, closed_form_candidates, refine
from sdftrack.estimate.windowed_bank import fit_covariance
from sdftrack.estimate.windowed_peers import PeerCovarianceMatching
from sdftrack.scenario.schema import UAV, EstimationSpec
from sdftrack.simulate.trajectory import uav_trajectory
from sdftrack.types import MeasurementSet, Propagation

CARRIER_HZ = 900.0e6
EMITTER_ALTITUDE_M = 1.5
SPEED_MPS = 25.0
MAX_DOPPLER_HZ = CARRIER_HZ * SPEED_MPS / SPEED_OF_LIGHT_MPS


def context(**windowed) -> TrackingContext:
    spec = EstimationSpec(windowed=windowed) if windowed else EstimationSpec()
    return TrackingContext(CARRIER_HZ, EMITTER_ALTITUDE_M, 1.0, spec)


def straight_flight(heading_deg: float, n: int = 20, start=(100.0, -200.0), altitude_m: float = 300.0):
    """Exact straight flight at constant speed, one sample a second; returns t, p, v and the unit direction."""
    heading = np.radians(heading_deg)
    direction = np.array([np.sin(heading), np.cos(heading), 0.0])
    time_s = np.arange(n) + 0.5
    position = np.array([*start, altitude_m]) + SPEED_MPS * time_s[:, None] * direction
    velocity = np.tile(SPEED_MPS * direction, (n, 1))
    return time_s, position, velocity, direction


def flight(legs, duration_s: int, start=(0.0, 0.0)):
    """A flight with turns (the simulator's trajectories), sampled at the epoch centres."""
    uav = UAV(
        id="A",
        start_m=start,
        altitude_m=300,
        speed_mps=SPEED_MPS,
        legs=[{"heading_deg": h, "duration_s": d} for h, d in legs],
    )
    time_s = np.arange(duration_s) + 0.5
    position, velocity = uav_trajectory(uav, duration_s).state_at(time_s)
    return time_s, position, velocity


def true_doppler(emitter_xy, position, velocity) -> np.ndarray:
    emitter = np.array([*emitter_xy, EMITTER_ALTITUDE_M])
    return doppler_shift_hz(emitter, np.zeros(3), position, velocity, CARRIER_HZ)


def feed(solver: WindowedSolver, time_s, position, velocity, doppler_hz, sigma_hz, offset_sigma_hz=0.0):
    """One epoch of one UAV, as the bank does it: add, refine every proposed start, conclude."""
    starts = solver.add(time_s, position, velocity, doppler_hz, sigma_hz)
    solutions = []
    if starts:
        window = solver.window()
        n = len(starts)
        solutions = refine(
            np.repeat(window.position_m[None], n, 0),
            np.repeat(window.velocity_mps[None], n, 0),
            np.repeat(window.doppler_hz[None], n, 0),
            np.repeat(window.sigma_hz[None], n, 0),
            np.array(starts),
            CARRIER_HZ,
            EMITTER_ALTITUDE_M,
            offset_sigma_hz,
        )
    return solver.conclude(time_s, solutions)


def run_solver(time_s, position, velocity, doppler_hz, sigma_hz, solver=None):
    solver = solver or WindowedSolver(context())
    history = [feed(solver, time_s[k], position[k], velocity[k], doppler_hz[k], sigma_hz) for k in range(len(time_s))]
    return solver, history


def mirror_about_track(point, origin, direction):
    relative = np.asarray(point, float) - origin
    return origin + 2 * (relative @ direction) * direction - relative


# --- the closed form ----------------------------------------------------------------------


@pytest.mark.parametrize("heading_deg", [0.0, 37.0, 200.0, 290.0])
@pytest.mark.parametrize("along_m", [-1500.0, 0.0, 250.0, 1500.0])  # behind, abeam, ahead of the window's middle
@pytest.mark.parametrize("cross_m", [-1200.0, -400.0, 400.0, 1200.0])  # left (-) and right (+) of the track
def test_closed_form_recovers_a_stationary_emitter_on_either_side(heading_deg, along_m, cross_m):
    time_s, position, velocity, direction = straight_flight(heading_deg)
    right = np.array([direction[1], -direction[0]])
    emitter_xy = position[10, :2] + along_m * direction[:2] + cross_m * right
    doppler = true_doppler(emitter_xy, position, velocity)
    window = Window(time_s, position, velocity, doppler, np.full(len(time_s), 0.05))
    candidates = closed_form_candidates(window, CARRIER_HZ, EMITTER_ALTITUDE_M, min_pair_separation=5)
    assert len(candidates) == 2
    errors = [float(np.linalg.norm(c - emitter_xy)) for c in candidates]
    assert min(errors) < 1e-6
    # The other candidate is the mirror image about the track.
    other = candidates[int(np.argmax(errors))]
    mirror = mirror_about_track(emitter_xy, position[-1, :2], direction[:2])
    np.testing.assert_allclose(other, mirror, atol=1e-6)
    # Candidates are returned right of the track first.
    assert (candidates[0] - position[-1, :2]) @ right > 0 > (candidates[1] - position[-1, :2]) @ right


def test_closed_form_uses_only_the_straight_stretch_at_the_end():
    # A turn, then 12 straight epochs: the earlier samples are ignored and the fix is still exact.
    time_s, position, velocity = flight([(0, 10), (60, 40)], 40)
    window_rows = slice(8, 28)  # the turn (6 deg/s) ends at t = 20 s
    emitter_xy = np.array([1800.0, 900.0])
    doppler = true_doppler(emitter_xy, position, velocity)
    window = Window(
        time_s[window_rows],
        position[window_rows],
        velocity[window_rows],
        doppler[window_rows],
        np.full(20, 0.05),
    )
    candidates = closed_form_candidates(window, CARRIER_HZ, EMITTER_ALTITUDE_M, 5)
    assert len(candidates) == 2
    assert min(np.linalg.norm(c - emitter_xy) for c in candidates) < 1e-3


def test_closed_form_ignores_normalised_doppler_beyond_one():
    """|F| > 1 (noise near the track axis) must neither crash nor warn; such samples are left out."""
    time_s, position, velocity, direction = straight_flight(30.0, n=30)
    right = np.array([direction[1], -direction[0]])
    emitter_xy = position[15, :2] + 600 * direction[:2] + 500 * right
    doppler = true_doppler(emitter_xy, position, velocity)
    doppler[[2, 9, 17]] = [1.3 * MAX_DOPPLER_HZ, -1.05 * MAX_DOPPLER_HZ, 1.0001 * MAX_DOPPLER_HZ]
    window = Window(time_s, position, velocity, doppler, np.full(30, 0.05))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        candidates = closed_form_candidates(window, CARRIER_HZ, EMITTER_ALTITUDE_M, 5)
    assert len(candidates) == 2
    # The median over pairs shrugs off the pairs that still contain a corrupted sample's neighbours.
    assert min(np.linalg.norm(c - emitter_xy) for c in candidates) < 1.0


def test_noise_pushing_f_beyond_one_does_not_crash_the_solver():
    rng = np.random.default_rng(0)
    time_s, position, velocity, direction = straight_flight(30.0, n=40)
    right = np.array([direction[1], -direction[0]])
    emitter_xy = position[-1, :2] + 3000 * direction[:2] + 60 * right  # almost dead ahead
    doppler = true_doppler(emitter_xy, position, velocity) + 3.0 * rng.standard_normal(40)
    assert np.max(np.abs(doppler)) > MAX_DOPPLER_HZ
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        solver, _ = run_solver(time_s, position, velocity, doppler, 3.0)
    if solver.last is not None:
        assert np.all(np.isfinite(solver.last.position_m))


# --- refinement ---------------------------------------------------------------------------


@pytest.mark.parametrize("emitter_xy", [(1500.0, 2500.0), (1500.0, -500.0), (-1000.0, 1000.0)])
def test_refine_recovers_the_emitter_with_a_turn_inside_the_window(emitter_xy):
    _, position, velocity = flight([(0, 10), (60, 30)], 40)
    rows = slice(10, 30)  # the 60-degree turn runs from 10 s to 20 s, inside the window
    position, velocity = position[rows], velocity[rows]
    doppler = true_doppler(emitter_xy, position, velocity)
    starts = np.array(emitter_xy) + np.array([[300.0, 0.0], [-200.0, 250.0], [500.0, 500.0]])
    solutions = refine(
        np.repeat(position[None], 3, 0),
        np.repeat(velocity[None], 3, 0),
        np.repeat(doppler[None], 3, 0),
        np.full((3, 20), 0.3),
        starts,
        CARRIER_HZ,
        EMITTER_ALTITUDE_M,
        0.0,
    )
    for solution in solutions:
        assert solution is not None
        np.testing.assert_allclose(solution.position_m, emitter_xy, atol=1e-3)
        assert solution.cost < 1e-6
        assert solution.covariance.shape == (2, 2)
        assert np.all(np.linalg.eigvalsh(solution.covariance) > 0)
        assert np.isnan(solution.carrier_offset_hz)


def test_refine_fits_a_carrier_offset_when_asked():
    _, position, velocity = flight([(0, 10), (60, 30)], 40)
    emitter_xy = (1500.0, 2500.0)
    doppler = true_doppler(emitter_xy, position, velocity) + 7.5
    (solution,) = refine(
        position[None], velocity[None], doppler[None], np.full((1, 40), 0.3),
        np.array([[1700.0, 2300.0]]), CARRIER_HZ, EMITTER_ALTITUDE_M, 20.0, iterations=20,
    )  # fmt: skip
    np.testing.assert_allclose(solution.position_m, emitter_xy, atol=0.5)
    assert solution.carrier_offset_hz == pytest.approx(7.5, abs=0.01)
    assert 0 < solution.carrier_offset_std_hz < 20.0


def test_refine_covariance_is_consistent_with_the_noise():
    """NEES over many noisy windows (one batched call): about 2 on average, 95 % inside the 95 % ellipse."""
    _, position, velocity = flight([(0, 10), (60, 30)], 40)
    position, velocity = position[10:30], velocity[10:30]
    rng = np.random.default_rng(1)
    batch, sigma = 200, 0.3
    nees_all = []
    for emitter_xy in ((1500.0, 2500.0), (1500.0, -500.0), (-1000.0, 1000.0)):
        doppler = true_doppler(emitter_xy, position, velocity) + sigma * rng.standard_normal((batch, 20))
        solutions = refine(
            np.repeat(position[None], batch, 0),
            np.repeat(velocity[None], batch, 0),
            doppler,
            np.full((batch, 20), sigma),
            np.tile(emitter_xy, (batch, 1)),
            CARRIER_HZ,
            EMITTER_ALTITUDE_M,
            0.0,
        )
        for solution in solutions:
            error = solution.position_m - emitter_xy
            nees_all.append(float(error @ np.linalg.solve(solution.covariance, error)))
    nees = np.array(nees_all)
    assert 1.0 < nees.mean() < 3.0  # chi-square(2): mean 2 (covariance never optimistic by much)
    assert np.mean(nees < 5.991) > 0.9


# --- the solver: ambiguity, degenerate windows --------------------------------------------

# A flight north for 30 s, then (after a 15 s turn) east; the last straight leg runs along y ~ 990 m.
TURN_LEGS = [(0, 30), (90, 70)]


@pytest.mark.parametrize(
    "emitter_xy",
    [
        (1500.0, 2500.0),  # left of the final leg, abeam
        (3000.0, 2200.0),  # left, ahead
        (-500.0, 2200.0),  # left, behind
        (1500.0, -500.0),  # right, abeam
        (3000.0, -300.0),  # right, ahead
        (-500.0, -300.0),  # right, behind
    ],
)
def test_ambiguity_on_a_straight_window_is_resolved_by_the_turn_before(emitter_xy):
    time_s, position, velocity = flight(TURN_LEGS, 100)
    doppler = true_doppler(emitter_xy, position, velocity)
    solver, history = run_solver(time_s, position, velocity, doppler, 0.05)
    # The last window (t = 80..100 s) is straight: its two mirror candidates fit equally well ...
    window = solver.window()
    heading = np.degrees(np.arctan2(window.velocity_mps[:, 0], window.velocity_mps[:, 1]))
    np.testing.assert_allclose(heading, 90.0, atol=1e-9)
    candidates = closed_form_candidates(window, CARRIER_HZ, EMITTER_ALTITUDE_M, 5)
    assert len(candidates) == 2
    mirror = candidates[int(np.argmax([np.linalg.norm(c - emitter_xy) for c in candidates]))]
    assert np.linalg.norm(mirror - emitter_xy) > 500
    # ... and the solver keeps to the true side, known since the turn.
    assert solver.last is not None
    np.testing.assert_allclose(solver.last.position_m, emitter_xy, atol=1e-3)
    assert solver.last.time_s == time_s[-1]
    assert np.all(np.isnan(solver.last.state[2:]))
    for estimate in history[50:]:
        np.testing.assert_allclose(estimate.position_m, emitter_xy, atol=1e-3)


def test_no_estimate_before_the_window_is_full():
    time_s, position, velocity = flight(TURN_LEGS, 30)
    doppler = true_doppler((1500.0, 2500.0), position, velocity)
    solver, history = run_solver(time_s[:19], position[:19], velocity[:19], doppler[:19], 0.05)
    assert all(estimate is None for estimate in history)
    assert solver.last is None
    assert feed(solver, time_s[19], position[19], velocity[19], doppler[19], 0.05) is not None


def test_emitter_dead_ahead_on_the_track_gives_no_estimate():
    time_s, position, velocity, direction = straight_flight(30.0, n=40)
    emitter_xy = position[-1, :2] + 10_000 * direction[:2]  # F is about 0.9996: no curvature
    doppler = true_doppler(emitter_xy, position, velocity)
    window = Window(time_s[-20:], position[-20:], velocity[-20:], doppler[-20:], np.full(20, 0.4))
    assert closed_form_candidates(window, CARRIER_HZ, EMITTER_ALTITUDE_M, 5) == []
    solver, history = run_solver(time_s, position, velocity, doppler, 0.4)
    assert solver.last is None
    assert all(estimate is None for estimate in history)


def test_window_without_a_long_enough_straight_part_and_no_previous_fix_gives_no_estimate():
    # 180-degree turns at 6 deg/s take 30 s but each leg lasts 20 s: the UAV never stops turning.
    time_s, position, velocity = flight([(0, 5), (180, 20), (0, 20), (180, 20)], 60)
    doppler = true_doppler((1000.0, 1000.0), position, velocity)
    window = Window(time_s[20:40], position[20:40], velocity[20:40], doppler[20:40], np.full(20, 0.4))
    assert closed_form_candidates(window, CARRIER_HZ, EMITTER_ALTITUDE_M, 5) == []
    solver, _ = run_solver(time_s, position, velocity, doppler, 0.4)
    assert solver.last is None


def test_a_turn_after_a_fix_is_bridged_from_the_previous_fix():
    # North for 40 s (a fix), then a long turn: the window's straight part is too short, so the
    # solver refines from the previous fix and its mirrors, and stays on the emitter.
    time_s, position, velocity = flight([(0, 40), (180, 40)], 70)
    emitter_xy = (1200.0, 600.0)
    doppler = true_doppler(emitter_xy, position, velocity)
    _, history = run_solver(time_s, position, velocity, doppler, 0.05)
    at_turn = [h for h, t in zip(history, time_s, strict=True) if 45 < t < 65]
    assert all(h is not None for h in at_turn)
    for estimate in at_turn:
        np.testing.assert_allclose(estimate.position_m, emitter_xy, atol=1e-2)


def test_an_implausible_fix_is_not_reported():
    time_s, position, velocity = flight(TURN_LEGS, 60)
    emitter_xy = np.array([1500.0, 2500.0])
    doppler = true_doppler(emitter_xy, position, velocity)
    # No fix is ever precise enough.
    solver, history = run_solver(
        time_s, position, velocity, doppler, 0.05, WindowedSolver(context(max_position_std_m=1e-6))
    )
    assert solver.last is None
    # The true fix is always farther than 1200 m from the UAV: with a 1200 m limit it is never reported,
    # and whatever is reported was within the limit when it was made.
    assert np.min(np.linalg.norm(position[:, :2] - emitter_xy, axis=1)) > 1200
    solver, history = run_solver(time_s, position, velocity, doppler, 0.05, WindowedSolver(context(max_range_m=1200)))
    for k, estimate in enumerate(history):
        if estimate is not None and (k == 0 or history[k - 1] is None or history[k - 1].state is not estimate.state):
            assert np.linalg.norm(estimate.position_m - position[k, :2]) < 1200
            assert np.linalg.norm(estimate.position_m - emitter_xy) > 1.0


def test_a_held_fix_carries_the_emitter_velocity_prior_over_its_age():
    """A fix held through a gap: same position, covariance F P F^T of the CV model (an independent formula)."""
    # 30 s: the first ten fixes, whose velocity prior is still ekf.initial_speed_sigma_mps (none learned yet).
    time_s, position, velocity = flight(TURN_LEGS, 30)
    emitter_xy = np.array([1500.0, 2500.0])
    solver, _ = run_solver(time_s, position, velocity, true_doppler(emitter_xy, position, velocity), 0.05)
    made = solver.estimate_at(time_s[-1])
    assert made is not None and made.time_s == time_s[-1]
    age_s = 7.0
    held = solver.estimate_at(time_s[-1] + age_s)
    np.testing.assert_array_equal(held.state[:2], made.state[:2])
    p = made.covariance
    position_block = p[:2, :2] + age_s * (p[:2, 2:] + p[2:, :2]) + age_s**2 * p[2:, 2:]
    np.testing.assert_allclose(held.covariance[:2, :2], position_block, rtol=1e-12)
    np.testing.assert_allclose(held.covariance[:2, 2:], p[:2, 2:] + age_s * p[2:, 2:], rtol=1e-12)
    np.testing.assert_array_equal(held.covariance[2:, 2:], p[2:, 2:])
    assert np.trace(held.covariance[:2, :2]) > np.trace(p[:2, :2]) + age_s**2 * p[2, 2]  # it grew
    # Under the stationary model the velocity prior is zero: the held fix keeps its covariance.
    still = WindowedSolver(TrackingContext(CARRIER_HZ, EMITTER_ALTITUDE_M, 1.0, EstimationSpec(motion="stationary")))
    still, _ = run_solver(time_s, position, velocity, true_doppler(emitter_xy, position, velocity), 0.05, still)
    np.testing.assert_array_equal(
        still.estimate_at(time_s[-1] + age_s).covariance, still.estimate_at(time_s[-1]).covariance
    )


# --- noisy data ---------------------------------------------------------------------------


@pytest.mark.accuracy
def test_solver_error_is_within_a_few_sigma_of_its_covariance():
    """Loose NEES check of the whole solver over 30 noisy flights with a turn (LOS noise)."""
    time_s, position, velocity = flight(TURN_LEGS, 70)
    sigma = 0.3
    nees = []
    for emitter_xy in ((1500.0, 2500.0), (1500.0, -500.0)):
        clean = true_doppler(emitter_xy, position, velocity)
        for seed in range(15):
            rng = np.random.default_rng(seed)
            solver, _ = run_solver(time_s, position, velocity, clean + sigma * rng.standard_normal(len(clean)), sigma)
            assert solver.last is not None
            error = solver.last.position_m - emitter_xy
            nees.append(float(error @ np.linalg.solve(solver.last.covariance[:2, :2], error)))
    nees = np.array(nees)
    assert nees.mean() < 4.0
    assert np.mean(nees < 5.991) > 0.8
    assert nees.max() < 25.0


# --- the bank -----------------------------------------------------------------------------


def epoch_input(time_s, uavs, positions, velocities, dopplers, sigma=0.05) -> EpochInput:
    n = len(uavs)
    rows = MeasurementSet(
        time_s=np.full(n, time_s),
        uav=np.array(uavs),
        position_m=np.array(positions),
        velocity_mps=np.array(velocities),
        doppler_hz=np.array(dopplers),
        power_dbm=np.full(n, np.nan),
        doppler_sigma_hz=np.full(n, np.nan),
    )
    return EpochInput(time_s, rows, np.full(n, -1), np.full(n, sigma), {})


def test_bank_matches_single_solvers_and_holds_a_silent_uavs_fix():
    emitter_xy = (1500.0, 2500.0)
    t, p1, v1 = flight(TURN_LEGS, 60)
    _, p2, v2 = flight([(45, 20), (-45, 40)], 60, start=(500.0, 0.0))
    f1, f2 = true_doppler(emitter_xy, p1, v1), true_doppler(emitter_xy, p2, v2)
    bank = WindowedSolverBank(context())
    single1, single2 = WindowedSolver(context()), WindowedSolver(context())
    for k in range(50):
        out = bank.step(epoch_input(t[k], ["A", "B"], [p1[k], p2[k]], [v1[k], v2[k]], [f1[k], f2[k]]))
        e1 = feed(single1, t[k], p1[k], v1[k], f1[k], 0.05)
        e2 = feed(single2, t[k], p2[k], v2[k], f2[k], 0.05)
        for name, expected in (("windowed:A", e1), ("windowed:B", e2)):
            if expected is None:
                assert name not in out
            else:
                np.testing.assert_allclose(out[name].position_m, expected.position_m, atol=1e-9)
                assert out[name].time_s == t[k]
    assert set(out) == {"windowed:A", "windowed:B"}
    # B falls silent: its fix is carried for one window length (20 s), then dropped.
    last_b = out["windowed:B"].position_m
    for k in range(50, 60):
        out = bank.step(epoch_input(t[k], ["A"], [p1[k]], [v1[k]], [f1[k]]))
        assert out["windowed:B"].time_s == t[k]
        np.testing.assert_allclose(out["windowed:B"].position_m, last_b)
    later = t[49] + 20.5
    out = bank.step(epoch_input(later, ["A"], [p1[59] + v1[59] * 11], [v1[59]], [f1[59]]))
    assert "windowed:B" not in out


def reference_bank_step(solvers: dict, epoch: EpochInput, context_: TrackingContext) -> dict:
    """One epoch of the bank written with the single-UAV API (the bank before its epoch was compiled).

    Every row is added, all proposed starts are refined in one batch (in lockstep, as the bank does),
    each UAV chooses, and the chosen fits' consider covariances come from one call.
    """
    from sdftrack.estimate.windowed import consider_covariances

    rows = epoch.measurements
    proposals = []
    for i in range(len(rows)):
        solver = solvers.setdefault(str(rows.uav[i]), WindowedSolver(context_))
        starts = solver.add(
            epoch.time_s,
            rows.position_m[i],
            rows.velocity_mps[i],
            float(rows.doppler_hz[i]),
            float(epoch.sigma_hz[i]),
            nlos=int(epoch.sensed_state[i]) == Propagation.NLOS,
        )
        proposals.append((solver, starts))
    batch = [(solver.window(), start) for solver, starts in proposals for start in starts]
    solutions = iter(
        refine(
            np.array([w.position_m for w, _ in batch]),
            np.array([w.velocity_mps for w, _ in batch]),
            np.array([w.doppler_hz for w, _ in batch]),
            np.array([w.sigma_hz for w, _ in batch]),
            np.array([start for _, start in batch]),
            CARRIER_HZ,
            EMITTER_ALTITUDE_M,
            context_.spec.carrier_offset_sigma_hz,
            iterations=context_.spec.windowed.refine_iterations,
            max_position_std_m=context_.spec.windowed.max_position_std_m,
            huber_threshold=context_.spec.windowed.huber_threshold,
        )
        if batch
        else []
    )
    chosen = []
    for solver, starts in proposals:
        best = solver.choose(epoch.time_s, [next(solutions) for _ in starts])
        if best is not None:
            chosen.append((solver, best, solver.speed_sigma_mps()))
    if chosen:
        considered = consider_covariances(
            [solver.window() for solver, _, _ in chosen],
            [best for _, best, _ in chosen],
            CARRIER_HZ,
            EMITTER_ALTITUDE_M,
            context_.spec.carrier_offset_sigma_hz,
            [speed for _, _, speed in chosen],
            context_.spec.ekf.nlos_bias_sigma_hz,
            context_.spec.windowed.huber_threshold,
        )
        for (solver, best, speed), (unmodelled, with_velocity) in zip(chosen, considered, strict=True):
            solver.publish(epoch.time_s, best, unmodelled, with_velocity, speed)
    out = {}
    for uav, solver in solvers.items():
        if solver.last is not None and epoch.time_s - solver.last_heard_s <= context_.spec.windowed.window:
            out[f"windowed:{uav}"] = solver.estimate_at(epoch.time_s)
    return out


#: Solver settings other than the schema's defaults: both paths must read them from the spec.
OTHER_SOLVER_SETTINGS = {
    "max_normalised_doppler": 0.98,
    "straight_tolerance_deg": 8.0,
    "huber_threshold": 1.5,
    "ambiguity_cost_margin": 4.0,
    "refine_iterations": 5,
}


@pytest.mark.parametrize(
    ("offset_sigma_hz", "motion", "settings"),
    [(0.0, "cv", {}), (20.0, "cv", {}), (0.0, "stationary", {}), (20.0, "cv", OTHER_SOLVER_SETTINGS)],
)
def test_compiled_bank_equals_the_single_solvers_batched_to_the_bit(offset_sigma_hz, motion, settings):
    """The bank's compiled epoch against the same steps through the single-UAV API, on noisy turning flights.

    Three UAVs with turns (closed-form and bridged starts), NLOS-sensed rows, UAVs missing from
    epochs and falling silent, and an epoch that repeats a row: every estimate equal to the bit,
    also under solver settings other than the defaults.
    """
    spec = EstimationSpec(carrier_offset_sigma_hz=offset_sigma_hz, motion=motion, windowed=settings)
    context_ = TrackingContext(CARRIER_HZ, EMITTER_ALTITUDE_M, 1.0, spec)
    emitter_xy = (1500.0, 2500.0)
    flights = [
        flight(TURN_LEGS, 150),
        flight([(45, 30), (-45, 60), (120, 60)], 150, start=(500.0, 0.0)),
        flight([(200, 50), (100, 100)], 150, start=(3000.0, 4000.0)),
    ]
    rng = np.random.default_rng(7)
    dopplers = [true_doppler(emitter_xy, p, v) + 5.0 + 0.3 * rng.standard_normal(len(t)) for t, p, v in flights]
    bank, solvers = WindowedSolverBank(context_), {}
    peers = PeerCovarianceMatching(
        spec.windowed.peer_window, spec.windowed.peer_min_epochs, spec.windowed.peer_gate_probability
    )
    for k in range(150):
        present = [u for u in range(3) if rng.random() > 0.1 and not (u == 2 and 60 <= k < 90)]
        if k == 70:
            present = present + present[:1]  # a repeated row
        uavs = ["ABC"[u] for u in present]
        epoch = epoch_input(
            flights[0][0][k],
            uavs,
            [flights[u][1][k] for u in present],
            [flights[u][2][k] for u in present],
            [dopplers[u][k] for u in present],
        )
        state = np.where(rng.random(len(uavs)) < 0.2, Propagation.NLOS, Propagation.LOS)
        sigma = np.where(state == Propagation.NLOS, 1.0, 0.3)
        epoch = EpochInput(epoch.time_s, epoch.measurements, state, sigma, {})
        out = bank.step(epoch)
        expected = reference_bank_step(solvers, epoch, context_)
        assert list(out) == list(expected)
        # The reported covariance adds the excess learned between the UAVs (the bank's fixes themselves do not).
        excess = np.zeros((len(expected), 2, 2))
        if len(expected) > 1:
            excess = peers.excess(
                list(expected),
                np.array([e.state[:2] for e in expected.values()]),
                np.array([e.covariance[:2, :2] for e in expected.values()]),
            )
        for (name, estimate), extra in zip(expected.items(), excess, strict=True):
            got = out[name]
            assert got.time_s == epoch.time_s
            np.testing.assert_array_equal(got.state, estimate.state)
            np.testing.assert_array_equal(fit_covariance(got), estimate.covariance)
            reported = estimate.covariance.copy()
            reported[:2, :2] += extra
            np.testing.assert_array_equal(got.covariance, reported)
            np.testing.assert_array_equal(
                [got.carrier_offset_hz, got.carrier_offset_std_hz],
                [estimate.carrier_offset_hz, estimate.carrier_offset_std_hz],
            )
    assert len(out) == 3
    for uav in "ABCD":
        expected_reason = solvers[uav].no_fix_reason() if uav in solvers else "no DFS from this UAV"
        assert bank.no_estimate_reason(f"windowed:{uav}") == expected_reason


# --- The compiled solver against the numpy formulation it replaced (issue 16) ---------------------------


def reference_closed_form(window: Window, min_pair_separation: int = 5) -> list[np.ndarray]:
    """The closed form written with numpy arrays (the formulation before it was compiled)."""
    velocity_xy = window.velocity_mps[:, :2]
    heading = np.arctan2(velocity_xy[:, 0], velocity_xy[:, 1])
    straight = np.abs((heading - heading[-1] + np.pi) % (2 * np.pi) - np.pi) < np.radians(4.0)
    first = len(straight) - np.argmin(straight[::-1]) if not straight.all() else 0
    index = np.arange(first, len(straight))
    if len(index) <= min_pair_separation:
        return []
    direction = np.array([np.sin(heading[-1]), np.cos(heading[-1])])
    normal = np.array([direction[1], -direction[0]])
    speed = float(np.sqrt(np.sum(velocity_xy[index] ** 2, axis=1)).mean())
    origin = window.position_m[index[-1], :2]
    along_m = (window.position_m[index, :2] - origin) @ direction
    max_doppler = CARRIER_HZ * speed / SPEED_OF_LIGHT_MPS
    normalised = window.doppler_hz[index] / max_doppler
    usable = np.abs(normalised) < 0.995
    cotangent = normalised / np.sqrt(np.clip(1 - normalised**2, 1e-12, None))
    cotangent_sigma = window.sigma_hz[index] / max_doppler * np.clip(1 - normalised**2, 1e-6, None) ** -1.5
    i, j = np.triu_indices(len(index), k=min_pair_separation)
    keep = usable[i] & usable[j]
    keep &= np.abs(cotangent[i] - cotangent[j]) > 3 * np.hypot(cotangent_sigma[i], cotangent_sigma[j])
    if keep.sum() < 3:
        return []
    i, j = i[keep], j[keep]
    rho = (along_m[j] - along_m[i]) / (cotangent[i] - cotangent[j])
    x0 = along_m[i] + rho * cotangent[i]
    rho_m, x0_m = np.median(rho), np.median(x0)
    relative_height = EMITTER_ALTITUDE_M - float(window.position_m[index, 2].mean())
    if rho_m <= 0:
        return []
    cross_m = np.sqrt(max(rho_m**2 - relative_height**2, 0.0))
    return [origin + x0_m * direction + side * cross_m * normal for side in (1.0, -1.0)]


def reference_refine(position, velocity, doppler, sigma, starts, offset_prior_sigma_hz, max_std_m, iterations=8):
    """The batched Gauss-Newton written with numpy arrays: (params, covariance, cost, solvable)."""
    from sdftrack.doppler import planar_doppler_and_jacobian
    from sdftrack.estimate.least_squares import huber_weights

    k = 2.0
    with_offset = offset_prior_sigma_hz > 0
    n_param = 3 if with_offset else 2
    batch, n = doppler.shape
    state = np.zeros((batch, 1, 5 if with_offset else 4))
    state[:, 0, :2] = starts
    parameters = [0, 1, 4] if with_offset else [0, 1]
    prior = 1.0 / offset_prior_sigma_hz**2 if with_offset else 0.0

    def linearise():
        predicted, jacobian = planar_doppler_and_jacobian(state, position, velocity, CARRIER_HZ, EMITTER_ALTITUDE_M)
        return (doppler - predicted) / sigma, jacobian[..., parameters] / sigma[..., None]

    residual, jacobian = linearise()
    for iteration in range(iterations):
        weights = huber_weights(residual, k)
        weighted_t = (jacobian * weights[..., None]).transpose(0, 2, 1)
        normal = weighted_t @ jacobian
        gradient = (weighted_t @ residual[..., None])[..., 0]
        if with_offset:
            normal[:, 2, 2] += prior
            gradient[:, 2] -= prior * state[:, 0, 4]
        inverse = np.linalg.inv(normal + 1e-9 * np.eye(n_param))
        step = (inverse @ gradient[..., None])[..., 0]
        range_m = np.linalg.norm(state[:, 0, :2] - position[:, -1, :2], axis=1) + 1.0
        step_m = np.linalg.norm(step[:, :2], axis=1)
        scale = np.minimum(1.0, 0.5 * range_m / np.maximum(step_m, 1e-12))
        state[:, 0, parameters] += scale[:, None] * step
        residual, jacobian = linearise()
        converged = (step_m < 0.05) | (np.sum(step * gradient, 1) < 1e-3)
        if iteration >= 2:
            converged |= (inverse[:, 0, 0] + inverse[:, 1, 1] > max_std_m**2) | (scale < 0.25)
        if converged.all():
            break
    weights = huber_weights(residual, k)
    magnitude = np.abs(residual)
    cost = 2 * np.sum(np.where(magnitude <= k, 0.5 * residual**2, k * magnitude - 0.5 * k**2), 1)
    inflation = np.maximum(1.0, np.sum(weights * residual**2, 1) / max(n - n_param, 1))
    covariance = np.linalg.inv(normal) * inflation[:, None, None]
    return state[0:, 0, parameters], covariance, cost, np.linalg.det(normal) > 0


def random_windows(rng, batch: int, n: int = 20, sigma_hz: float = 2.0):
    """Windows of straight or turning flights past random emitters, with noisy DFSs and start points."""
    position = np.empty((batch, n, 3))
    velocity = np.empty((batch, n, 3))
    doppler = np.empty((batch, n))
    starts = np.empty((batch, 2))
    for b in range(batch):
        turn_deg = rng.choice([0.0, rng.uniform(-90, 90)])
        heading = np.radians(rng.uniform(0, 360) + np.linspace(0, turn_deg, n))
        velocity[b] = SPEED_MPS * np.stack([np.sin(heading), np.cos(heading), np.zeros(n)], 1)
        position[b] = np.cumsum(velocity[b], 0) + [*rng.uniform(-500, 500, 2), 300.0]
        position[b, :, 2] += rng.normal(0, 1, n)
        emitter = position[b, -1, :2] + rng.uniform(-800, 800, 2)
        doppler[b] = true_doppler(emitter, position[b], velocity[b]) + rng.normal(0, sigma_hz, n)
        starts[b] = emitter + rng.normal(0, 100, 2)
    return position, velocity, doppler, np.full((batch, n), sigma_hz), starts


@pytest.mark.parametrize("offset_prior_sigma_hz", [0.0, 50.0])
@pytest.mark.parametrize("seed", range(5))
def test_compiled_refine_equals_the_numpy_formulation_on_random_windows(seed, offset_prior_sigma_hz):
    rng = np.random.default_rng(seed)
    position, velocity, doppler, sigma, starts = random_windows(rng, batch=7)
    if offset_prior_sigma_hz:
        doppler += 20.0
    solutions = refine(
        position, velocity, doppler, sigma, starts, CARRIER_HZ, EMITTER_ALTITUDE_M, offset_prior_sigma_hz,
        max_position_std_m=1000.0,
    )  # fmt: skip
    params, covariance, cost, solvable = reference_refine(
        position, velocity, doppler, sigma, starts, offset_prior_sigma_hz, 1000.0
    )
    assert solvable.all()
    for b, solution in enumerate(solutions):
        assert solution is not None
        # Equal up to the order of the sums (numpy's BLAS against the compiled loops).
        np.testing.assert_allclose(solution.position_m, params[b, :2], rtol=1e-9, atol=1e-8)
        np.testing.assert_allclose(solution.covariance, covariance[b, :2, :2], rtol=1e-7, atol=1e-9)
        assert solution.cost == pytest.approx(cost[b], rel=1e-9, abs=1e-9)
        if offset_prior_sigma_hz:
            assert solution.carrier_offset_hz == pytest.approx(params[b, 2], rel=1e-9, abs=1e-9)
            assert solution.carrier_offset_std_hz == pytest.approx(np.sqrt(covariance[b, 2, 2]), rel=1e-7)


@pytest.mark.parametrize("seed", range(20))
def test_compiled_closed_form_equals_the_numpy_formulation_on_random_windows(seed):
    position, velocity, doppler, sigma, _ = random_windows(np.random.default_rng(seed), batch=1)
    window = Window(np.arange(20.0), position[0], velocity[0], doppler[0], sigma[0])
    expected = reference_closed_form(window)
    got = closed_form_candidates(window, CARRIER_HZ, EMITTER_ALTITUDE_M, 5)
    assert len(got) == len(expected)
    for candidate, reference in zip(got, expected, strict=True):
        np.testing.assert_allclose(candidate, reference, rtol=1e-12, atol=1e-9)


def test_an_unsolvable_window_gives_no_solution_never_a_nan_covariance():
    rng = np.random.default_rng(3)
    position, velocity, doppler, sigma, starts = random_windows(rng, batch=3)
    doppler[0, 4] = np.nan  # a corrupt DFS
    velocity[1] = 0.0  # a hovering UAV: the DFS does not depend on the emitter's position
    solutions = refine(position, velocity, doppler, sigma, starts, CARRIER_HZ, EMITTER_ALTITUDE_M, 0.0)
    assert solutions[0] is None
    assert solutions[1] is None
    assert solutions[2] is not None
    assert np.isfinite(solutions[2].covariance).all()


def test_refine_rejects_zero_iterations():
    position, velocity, doppler, sigma, starts = random_windows(np.random.default_rng(0), batch=1)
    with pytest.raises(ValueError, match="at least one"):
        refine(position, velocity, doppler, sigma, starts, CARRIER_HZ, EMITTER_ALTITUDE_M, 0.0, iterations=0)


# --- honest uncertainty with a moving emitter (issue 14 F) ----------------------------------


def moving_emitter_coverage(speed_sigma_mps: float, runs: int = 30) -> tuple[float, float]:
    """2-sigma coverage and median NEES of the bank's fixes of an emitter in straight, constant-velocity motion.

    One UAV flies north 30 s, turns, then east (a straight leg after the turn, so the mirror side is
    known); the emitter's velocity per run is drawn from N(0, 3^2) m/s per axis (seeds 0..runs-1), the
    DFS noise is 0.3 Hz. The solver is told ``ekf.initial_speed_sigma_mps = speed_sigma_mps``.
    Scored on every epoch from 60 s on (the window entirely on the last leg).
    """
    time_s, position, velocity = flight(TURN_LEGS, 90)
    sigma_hz = 0.3
    spec = EstimationSpec(ekf={"initial_speed_sigma_mps": speed_sigma_mps})
    inside, nees = [], []
    for seed in range(runs):
        rng = np.random.default_rng(seed)
        emitter_velocity = np.array([*(3.0 * rng.standard_normal(2)), 0.0])
        start = np.array([1500.0, 2500.0, EMITTER_ALTITUDE_M]) + rng.uniform(-300, 300, 3) * [1, 1, 0]
        emitter = start + time_s[:, None] * emitter_velocity
        doppler = doppler_shift_hz(emitter, emitter_velocity, position, velocity, CARRIER_HZ)
        doppler = doppler + sigma_hz * rng.standard_normal(len(time_s))
        bank = WindowedSolverBank(TrackingContext(CARRIER_HZ, EMITTER_ALTITUDE_M, 1.0, spec))
        for k, t in enumerate(time_s):
            out = bank.step(epoch_input(t, ["A"], [position[k]], [velocity[k]], [doppler[k]], sigma=sigma_hz))
            if t < 60 or "windowed:A" not in out:
                continue
            estimate = out["windowed:A"]
            error = estimate.position_m - emitter[k, :2]
            value = float(error @ np.linalg.solve(estimate.covariance[:2, :2], error))
            nees.append(value)
            inside.append(value <= 5.991)
    return float(np.mean(inside)), float(np.median(nees))


@pytest.mark.accuracy
def test_windowed_covariance_covers_a_moving_emitter():
    """With the emitter's velocity prior considered, 80-98 % of the fixes hold the truth in their 2-sigma ellipse."""
    coverage, median_nees = moving_emitter_coverage(3.0)
    assert 0.80 <= coverage <= 0.98, coverage
    assert 0.7 < median_nees < 2.5, median_nees  # chi-square(2): median 1.39
    # The stationary fit's own covariance (a velocity prior of 1 mm/s) is far too small for this emitter.
    stationary_coverage, _ = moving_emitter_coverage(1e-3)
    assert stationary_coverage < 0.5, stationary_coverage


def test_windowed_estimate_carries_its_dependence_on_the_emitter_velocity():
    """The fix's covariance holds the velocity prior and its cross terms: conditioning on v shrinks it.

    Once ``speed_min_fixes`` fixes are in, the fixes of this stationary emitter do not drift, and
    the velocity allowed for falls far below the prior.
    """
    time_s, position, velocity = flight(TURN_LEGS, 70)
    emitter_xy = (1500.0, 2500.0)
    doppler = true_doppler(emitter_xy, position, velocity)
    spec = EstimationSpec(ekf={"initial_speed_sigma_mps": 4.0})
    bank = WindowedSolverBank(TrackingContext(CARRIER_HZ, EMITTER_ALTITUDE_M, 1.0, spec))
    fixes = []
    for k, t in enumerate(time_s):
        out = bank.step(epoch_input(t, ["A"], [position[k]], [velocity[k]], [doppler[k]], sigma=0.3))
        if "windowed:A" in out:
            fixes.append(out["windowed:A"])
    assert len(fixes) > spec.windowed.speed_min_fixes
    first = fixes[0].covariance
    np.testing.assert_allclose(first[2:, 2:], 16.0 * np.eye(2))
    assert np.all(np.isnan(fixes[0].state[2:]))  # the velocity is not estimated
    conditioned = first[:2, :2] - first[:2, 2:] @ np.linalg.solve(first[2:, 2:], first[2:, :2])
    assert np.all(np.linalg.eigvalsh(conditioned) > 0)
    assert np.trace(conditioned) < 0.5 * np.trace(first[:2, :2])
    assert np.all(np.diag(fixes[-1].covariance[2:, 2:]) < 0.01**2)


def moving_emitter_runs(speed_sigma_mps: float, runs: int, duration_s: int = 90):
    """Per seed: the flight, the emitter's true track, and the epochs with the bank's windowed fixes upstream."""
    time_s, position, velocity = flight(TURN_LEGS, duration_s)
    sigma_hz = 0.3
    spec = EstimationSpec(ekf={"initial_speed_sigma_mps": speed_sigma_mps})
    context_ = TrackingContext(CARRIER_HZ, EMITTER_ALTITUDE_M, 1.0, spec)
    for seed in range(runs):
        rng = np.random.default_rng(seed)
        emitter_velocity = np.array([*(3.0 * rng.standard_normal(2)), 0.0])
        start = np.array([1500.0, 2500.0, EMITTER_ALTITUDE_M]) + rng.uniform(-300, 300, 3) * [1, 1, 0]
        emitter = start + time_s[:, None] * emitter_velocity
        doppler = doppler_shift_hz(emitter, emitter_velocity, position, velocity, CARRIER_HZ)
        doppler = doppler + sigma_hz * rng.standard_normal(len(time_s))
        bank = WindowedSolverBank(context_)
        epochs = []
        for k, t in enumerate(time_s):
            epoch = epoch_input(t, ["A"], [position[k]], [velocity[k]], [doppler[k]], sigma=sigma_hz)
            epochs.append(EpochInput(t, epoch.measurements, epoch.sensed_state, epoch.sigma_hz, bank.step(epoch)))
        yield context_, time_s, emitter, epochs


@pytest.mark.accuracy
def test_ekf_started_from_the_windowed_fixes_keeps_an_honest_covariance_on_a_moving_emitter():
    """The per-UAV EKF behind the windowed solver, on the moving emitter above (20 seeds, 150 s, from 60 s on).

    Measured: 51 % of the epochs inside the 2-sigma ellipse, median NEES 5.8 (chi-square(2): 1.39),
    RMSE 987 m; the build before the mixture covariance and the covariance matching (commit 3d4ff09)
    gave 21 %, median NEES 63, the same RMSE (docs/ekf.md). Still overconfident: the target is 80 %.
    """
    from sdftrack.estimate.ekf import EkfBank

    inside, nees = [], []
    for context_, _time_s, emitter, epochs in moving_emitter_runs(3.0, 20, 150):
        bank = EkfBank(context_)
        for k, epoch in enumerate(epochs):
            out = bank.step(epoch)
            if epoch.time_s < 60 or "ekf:A" not in out:
                continue
            estimate = out["ekf:A"]
            error = estimate.position_m - emitter[k, :2]
            value = float(error @ np.linalg.solve(estimate.covariance[:2, :2], error))
            nees.append(value)
            inside.append(value <= 5.991)
    assert 0.45 <= np.mean(inside) <= 0.98, np.mean(inside)
    assert np.median(nees) < 8.0, np.median(nees)
