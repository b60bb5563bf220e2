"""The graph's global start: the coarse-to-fine search, the acceptance, and the stationary model's one state."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sdftrack.doppler import planar_doppler_hz
from sdftrack.estimate.base import EpochInput, TrackingContext
from sdftrack.estimate.graph import GraphFusion, state_key
from sdftrack.estimate.graph.initialise import expected_huber_cost, fit_constant_velocity_track
from sdftrack.estimate.graph.search import StartRows, projected_cost, search_starts
from sdftrack.evaluate.metrics import errors_on_grid
from sdftrack.evaluate.pcrlb import measurement_sigma_for_bound, pcrlb_position_m
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.scenario.schema import EstimationSpec
from sdftrack.simulate.run import simulate
from sdftrack.types import Track

CARRIER_HZ = 1.0e9


def far_rows(emitter_m, offset_hz, seconds=60, sigma_hz=0.3, seed=0):
    """Synthetic DFSs of four UAVs at 100 m/s on different headings 6 km apart, at 1 km altitude."""
    rng = np.random.default_rng(seed)
    starts = np.array([[0.0, 0.0], [6000.0, 0.0], [0.0, 6000.0], [6000.0, 6000.0]])
    headings = np.radians([0.0, 90.0, 180.0, 270.0])
    time = np.repeat(np.arange(seconds, dtype=float), 4)
    uav = np.tile(np.arange(4), seconds)
    velocity = np.column_stack([100 * np.cos(headings[uav]), 100 * np.sin(headings[uav]), np.zeros(len(uav))])
    position = np.column_stack([starts[uav] + velocity[:, :2] * time[:, None], np.full(len(uav), 1000.0)])
    state = np.array([*emitter_m, 0.0, 0.0])
    doppler = planar_doppler_hz(state, position, velocity, CARRIER_HZ, 0.0) + offset_hz
    doppler = doppler + rng.normal(0.0, sigma_hz, len(doppler))
    return StartRows(time - time[-1], position, velocity, doppler, np.full(len(doppler), sigma_hz))


def far_context(**estimation) -> TrackingContext:
    spec = EstimationSpec(motion="stationary", carrier_offset_sigma_hz=1000.0, **estimation)
    return TrackingContext(CARRIER_HZ, 0.0, 1.0, spec)


@pytest.mark.parametrize("emitter_m", [(42000.0, 22000.0), (-30000.0, 85000.0), (2500.0, -4000.0)])
def test_the_search_finds_a_far_emitter_and_the_offset_from_synthetic_dfss(emitter_m):
    rows = far_rows(emitter_m, offset_hz=300.0)
    starts, cost = search_starts(rows, far_context())
    assert np.all(np.diff(cost) >= 0)  # best first
    best = starts[0]
    # Within a few per cent of the range: the full fit then converges from there.
    assert np.hypot(*(best[:2] - emitter_m)) < 0.05 * np.hypot(*np.subtract(emitter_m, (3000.0, 3000.0)))
    assert best[4] == pytest.approx(300.0, abs=5.0)
    # The projected cost at the truth is no worse than at the best grid point, and the offset it solves is right.
    at_truth, linear = projected_cost(np.array([emitter_m]), rows, far_context(), 2.0)
    assert at_truth[0] <= cost[0] + 1e-9
    assert linear[0, 2] == pytest.approx(300.0, abs=0.5)


def test_the_projected_cost_solves_velocity_and_offset_in_closed_form():
    """At the true position a moving emitter's velocity and the offset come out of the linear solve."""
    rng = np.random.default_rng(3)
    n = 200
    position = np.column_stack([rng.uniform(-3000, 3000, (n, 2)), np.full(n, 300.0)])
    velocity = np.column_stack([rng.uniform(-30, 30, (n, 2)), np.zeros(n)])
    state = np.array([400.0, -250.0, 6.0, -3.0])
    doppler = planar_doppler_hz(state, position, velocity, 900e6, 1.5) + 42.0
    rows = StartRows(np.zeros(n), position, velocity, doppler, np.full(n, 0.3))
    context = TrackingContext(900e6, 1.5, 1.0, EstimationSpec(carrier_offset_sigma_hz=100.0))
    cost, linear = projected_cost(state[None, :2], rows, context, 2.0)
    np.testing.assert_allclose(linear[0], [6.0, -3.0, 42.0], atol=1e-3)  # priors pull by < 1e-3
    # No residual left: the cost is the priors' quadratic terms (speed 8 m/s, offset 100 Hz).
    assert cost[0] == pytest.approx(0.5 * (45.0 / 8.0**2 + 42.0**2 / 100.0**2), rel=1e-3)


def test_expected_huber_cost_matches_a_monte_carlo():
    sample = np.random.default_rng(1).normal(size=2_000_000)
    k = 2.0
    rho = np.where(np.abs(sample) <= k, 0.5 * sample**2, k * (np.abs(sample) - 0.5 * k))
    assert expected_huber_cost(k) == pytest.approx(rho.mean(), rel=2e-3)
    assert expected_huber_cost(50.0) == pytest.approx(0.5, rel=1e-9)  # the Gaussian's 0.5 E[r^2]


def far_field_dict(duration_s=240, seed=5, offset_hz=300.0):
    """A stationary emitter 47 km from four UAVs at 100 m/s flying boxes, 1 GHz, unknown offset, LOS only."""
    uavs = []
    for i, (start, first) in enumerate(zip([(0, 0), (6000, 0), (0, 6000), (6000, 6000)], [0, 90, 180, 270],
                                           strict=True)):  # fmt: skip
        legs = [{"heading_deg": first + 90 * (j % 4), "duration_s": 30} for j in range(duration_s // 30)]
        uavs.append({"id": f"U{i + 1}", "start_m": list(start), "altitude_m": 1000, "speed_mps": 100, "legs": legs,
                     "schedule": [{"state": "LOS", "until_s": duration_s}]})  # fmt: skip
    return {
        "name": "far",
        "seed": seed,
        "carrier_hz": CARRIER_HZ,
        "duration_s": duration_s,
        "emitter": {"position_m": [42000, 22000], "carrier_offset": {"offset_hz": offset_hz}},
        "uavs": uavs,
        "measurement": {"los": {"sigma_hz": 0.3}},
        "estimation": {"motion": "stationary", "carrier_offset_sigma_hz": 1000},
    }


def graph_inputs(simulation):
    sigma = measurement_sigma_for_bound(simulation)
    inputs = []
    for time_s, rows in simulation.measurements.epochs():
        mask = np.isclose(simulation.measurements.time_s, time_s)
        inputs.append(EpochInput(time_s, rows, simulation.true_propagation[mask], sigma[mask], {}))
    return inputs


def test_the_far_field_starts_in_its_first_minute_and_ends_near_the_bound():
    scenario = scenario_from_dict(far_field_dict())
    simulation = simulate(scenario, 0)
    context = TrackingContext(CARRIER_HZ, scenario.emitter.altitude_m, 1.0, scenario.estimation)
    fusion = GraphFusion(context)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # a restart after an indeterminate system would raise
        online = [out["graph"] for out in map(fusion.step, graph_inputs(simulation)) if "graph" in out]
    track = Track.from_estimates("graph", online)
    assert track.time_s[0] < 60.0  # estimates from its first minute, with no upstream estimate at all
    assert fusion.restarts == 0
    # One state variable for the run: every epoch's DFSs observe x0, and no motion factor exists.
    assert {record.state_key for record in fusion.book.records} == {state_key(0)}
    assert all(record.motion is None for record in fusion.book.records)
    bound = pcrlb_position_m(simulation.truth, simulation.measurements, measurement_sigma_for_bound(simulation),
                             context)  # fmt: skip
    errors = errors_on_grid(track, simulation.truth)
    # A single run's final error is one draw of a 2-D error whose RMS is the bound: within 3 times it.
    assert errors[-1] < 3.0 * bound[-1]
    # Honest covariances: the reported std is within a factor 3 of the bound at the end (not 1 mm, not km).
    final_std = np.sqrt(np.trace(track.covariance[-1][:2, :2]))
    assert bound[-1] / 3 < final_std < 3 * bound[-1]
    smoothed = fusion.finish()["smoother"]
    assert np.all(np.isfinite(smoothed.covariance[:, :2, :2]))


def test_an_ambiguous_start_is_refused_and_says_why():
    """One UAV on a straight line cannot tell the emitter from its mirror image: no start, and the reason."""
    data = far_field_dict(duration_s=60)
    straight = {"legs": [{"heading_deg": 0, "duration_s": 60}], "schedule": [{"state": "LOS", "until_s": 60}]}
    data["uavs"] = [{"id": "U1", "start_m": [0, 0], "altitude_m": 1000, "speed_mps": 100, **straight}]
    data["emitter"] = {"position_m": [3000, 4000]}
    data["estimation"] = {"motion": "stationary"}
    scenario = scenario_from_dict(data)
    simulation = simulate(scenario, 0)
    context = TrackingContext(CARRIER_HZ, scenario.emitter.altitude_m, 1.0, scenario.estimation)
    fusion = GraphFusion(context)
    outputs = [fusion.step(epoch) for epoch in graph_inputs(simulation)]
    assert not any(outputs) and fusion.finish() == {}
    assert "ambiguous" in fusion.no_estimate_reason("graph")


def test_a_start_the_rows_leave_unresolved_has_an_unbounded_spread():
    """One row whose position gradient has equal x and y parts, at a std so small that the regularisation
    vanishes beside it: the normal matrix is exactly singular; the fit says so instead of raising LinAlgError."""
    context = TrackingContext(900e6, 1.5, 1.0, EstimationSpec(motion="stationary"))
    uav_position = np.array([[0.0, 0.0, 300.0]])
    uav_velocity = np.array([[20.0, 20.0, 0.0]])
    state = np.array([1000.0, 1000.0, 0.0, 0.0])
    doppler = planar_doppler_hz(state, uav_position, uav_velocity, 900e6, 1.5)
    starts = state[None, :]
    params, cost, position_std, covariance = fit_constant_velocity_track(
        starts, np.zeros(1), uav_position, uav_velocity, np.atleast_1d(doppler), np.array([1e-9]), context, 3, 2.0
    )
    assert np.all(np.isinf(position_std))
    assert not np.isfinite(covariance).all()
    assert np.all(np.isfinite(params)) and np.all(np.isfinite(cost))


def fast_turning_three_uav_scenario(duration_s=300.0):
    """t03-corners-uturn-3uav (tune half) with its emitter at 25 m/s looping its corner route (fast-t03 of
    docs/scripts/nlos_fast_variants.py): three UAVs, a drifting unknown carrier, right-angle corners every
    28-36 s."""
    from pathlib import Path

    from sdftrack.scenario.load import load_scenario
    from sdftrack.scenario.schema import Scenario

    base = load_scenario(Path(__file__).parents[1] / "scenarios" / "suite" / "t03-corners-uturn-3uav.yaml")
    route = base.emitter.route.model_copy(update={"speed_mps": 25.0, "loop": True})
    scenario = base.model_copy(
        update={"emitter": base.emitter.model_copy(update={"route": route}), "duration_s": duration_s}
    )
    return Scenario.model_validate(scenario.model_dump())


def test_a_fast_turning_emitter_seen_by_three_uavs_starts_with_truth_inside_its_stated_3_sigma():
    """The straight-track start never accepts a 25 m/s emitter turning every half minute (its variance factor
    widens it past 1 % of the range); once the straight fit has had its whole buffer, the manoeuvring start
    follows the turns and is accepted on its own covariance, with the truth inside it, and the graph's first
    system keeps the turns it followed."""
    scenario = fast_turning_three_uav_scenario()
    simulation = simulate(scenario, 0)
    context = TrackingContext(scenario.carrier_hz, scenario.emitter.altitude_m, 1.0, scenario.estimation)
    fusion = GraphFusion(context)
    first = None
    for epoch in graph_inputs(simulation):
        out = fusion.step(epoch)
        if "graph" in out:
            first = out["graph"]
            break
    assert first is not None, fusion.no_estimate_reason("graph")
    assert first.time_s < 200.0
    fit = fusion.init_fit
    assert fit.track is not None  # the manoeuvring start, not the straight track
    index = int(np.argmin(np.abs(simulation.truth.time_s - first.time_s)))
    truth = simulation.truth.emitter_position_m[index, :2]
    error = fit.state[:2] - truth
    assert error @ np.linalg.solve(fit.position_covariance, error) < 9.0  # inside the fit's stated 3 sigma
    # The online graph's first estimate (solved with the fit's manoeuvres) is inside its own 3 sigma too.
    error = first.position_m - truth
    assert error @ np.linalg.solve(first.covariance[:2, :2], error) < 9.0


def test_the_manoeuvring_start_is_not_tried_for_a_stationary_emitter():
    """A stationary emitter's model is the straight fit's point: the far field starts from it as before."""
    from sdftrack.estimate.graph.initialise import manoeuvring_start

    context = far_context()
    assert manoeuvring_start(context, None, [], 0.0, None) is None


@pytest.mark.accuracy
def test_the_smoother_starts_the_epochs_before_a_late_start_where_the_waiting_fits_put_them():
    """The same emitter: the graph starts after minutes, and the smoother solves the whole record. Its values for
    the epochs before the start's fitted span come from each waiting attempt's fit at that epoch; extrapolated along
    the start's track instead (minutes of a 25 m/s emitter turning every half minute), they began km off and
    Levenberg-Marquardt stayed there (fast-t03 with sensing, runs 0-1: 5.5 times its bound; docs/graph.md,
    "Session 11")."""
    scenario = fast_turning_three_uav_scenario()
    simulation = simulate(scenario, 0)
    context = TrackingContext(scenario.carrier_hz, scenario.emitter.altitude_m, 1.0, scenario.estimation)
    fusion = GraphFusion(context)
    online = [out["graph"] for out in map(fusion.step, graph_inputs(simulation)) if "graph" in out]
    assert online, fusion.no_estimate_reason("graph")
    smoothed = fusion.finish()["smoother"]
    truth = simulation.truth
    before = smoothed.time_s < online[0].time_s - fusion.spec.init_buffer_s
    assert before.sum() >= 30  # the record holds a stretch before anything the start fitted
    at = np.searchsorted(truth.time_s, smoothed.time_s[before] - 1e-6)
    error = np.linalg.norm(smoothed.position_m[before] - truth.emitter_position_m[at, :2], axis=1)
    assert np.sqrt(np.mean(error**2)) < 100.0


@pytest.mark.accuracy
def test_while_the_graph_waits_its_start_fit_is_sensings_reference():
    """The same emitter with sensing from received power: until the graph starts, the powers are range-normalised
    with the last start fit of all the UAVs' DFSs, not the mean of the stationary windowed fixes (km off a 25 m/s
    emitter); with those, 52 % of the LOS rows of the first 100 s were judged NLOS."""
    from sdftrack.estimate.pipeline import GRAPH_START, Pipeline
    from sdftrack.types import Propagation

    scenario = fast_turning_three_uav_scenario(duration_s=100.0)
    simulation = simulate(scenario, 0)
    context = TrackingContext(scenario.carrier_hz, scenario.emitter.altitude_m, 1.0, scenario.estimation)
    pipeline = Pipeline(context, ["graph"])
    sensed, sources = [], set()
    for time_s, rows in simulation.measurements.epochs():
        estimates, states = pipeline.step(time_s, rows)
        sensed.append(states)
        if "graph" not in estimates and pipeline.reference is not None:
            sources.add(pipeline.reference.source)
    assert GRAPH_START in sources
    sensed = np.concatenate(sensed)
    los = simulation.true_propagation != Propagation.NLOS
    assert np.mean(sensed[los] == Propagation.NLOS) < 0.03
