"""The streaming Tracker: same tracks as the batch run, late data, UAVs joining and leaving, queries."""

from __future__ import annotations

import numpy as np
import pytest

from sdftrack.estimate.graph.initialise import upstream_candidates
from sdftrack.estimate.pipeline import run_methods
from sdftrack.estimate.tracker import Tracker, predict_constant_velocity
from sdftrack.evaluate.runner import tracking_context
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.simulate.run import simulate
from sdftrack.types import Estimate, Measurement, MeasurementSet, Propagation, Track

METHODS = ("windowed", "arithmetic", "weighted")


def make_tracker(scenario, **kwargs) -> Tracker:
    context = tracking_context(scenario)
    return Tracker(
        context.carrier_hz,
        methods=METHODS,
        emitter_altitude_m=context.emitter_altitude_m,
        settings=context.spec,
        interval_s=context.interval_s,
        **kwargs,
    )


def shuffled_within(records: list[Measurement], spread_s: float, seed: int) -> list[Measurement]:
    """Arrival order: each record delayed by up to ``spread_s`` (less than the reorder window)."""
    rng = np.random.default_rng(seed)
    arrival = np.array([r.time_s for r in records]) + rng.uniform(0, spread_s, len(records))
    return [records[i] for i in np.argsort(arrival, kind="stable")]


def assert_same_tracks(streamed: dict, batch: dict, atol: float = 1e-9) -> None:
    assert sorted(streamed) == sorted(batch)
    for name, track in batch.items():
        other = streamed[name]
        np.testing.assert_array_equal(other.time_s, track.time_s, err_msg=name)
        np.testing.assert_allclose(other.state, track.state, atol=atol, err_msg=name)
        np.testing.assert_allclose(other.covariance, track.covariance, atol=atol, err_msg=name)


@pytest.fixture(scope="module")
def simulation(scenario_dict_factory):
    scenario = scenario_from_dict(scenario_dict_factory())
    return scenario, simulate(scenario, 0)


@pytest.fixture(scope="module")
def batch(simulation):
    scenario, sim = simulation
    return run_methods(sim.measurements, tracking_context(scenario), METHODS)


def test_streaming_in_shuffled_order_matches_the_batch_run(simulation, batch):
    scenario, sim = simulation
    records = sim.measurements.records()
    arrival = shuffled_within(records, spread_s=1.9, seed=3)
    assert [r.time_s for r in arrival] != [r.time_s for r in records]  # really out of order
    tracker = make_tracker(scenario)
    for record in arrival:
        tracker.add(record)
    tracks = tracker.finish()
    assert tracker.late_measurements == 0
    assert {"arithmetic", "weighted", "windowed:U1", "windowed:U2", "windowed:U3"} <= set(tracks)
    assert_same_tracks(tracks, batch.tracks)
    # finish() is idempotent and closes the tracker.
    assert tracker.finish() is tracks
    with pytest.raises(RuntimeError):
        tracker.add(records[0])


def test_batches_and_iterables_are_accepted(simulation, batch):
    scenario, sim = simulation
    tracker = make_tracker(scenario)
    rows = sim.measurements
    half = len(rows) // 2
    tracker.add(rows.take(np.arange(half)))  # a MeasurementSet
    tracker.add(iter(rows.take(np.arange(half, len(rows))).records()))  # any iterable
    assert_same_tracks(tracker.finish(), batch.tracks)


def test_measurements_arriving_too_late_are_counted_and_dropped(simulation, batch):
    scenario, sim = simulation
    rows = sim.measurements.take(sim.measurements.time_s < 60)
    records = rows.records()
    # Hold back three U2 measurements until the tracker has moved 5 s past them.
    held = [r for r in records if r.uav == "U2" and r.time_s in (10.5, 11.5, 50.5)]
    tracker = make_tracker(scenario)
    for record in records:
        if record in held:
            continue
        tracker.add(record)
        for late in [h for h in held if record.time_s == h.time_s + 5 and record.uav == "U3"]:
            tracker.add(late)
    assert tracker.late_measurements == 3
    tracks = tracker.finish()
    # The same as the batch run without those measurements.
    keep = ~np.isin(np.arange(len(records)), [records.index(h) for h in held])
    expected = run_methods(rows.take(keep), tracking_context(scenario), METHODS)
    assert_same_tracks(tracks, expected.tracks)
    # After the end, everything is late.
    late_tracker = make_tracker(scenario)
    late_tracker.add(records[:60])
    late_tracker.flush()
    late_tracker.add(records[:4])
    assert late_tracker.late_measurements == 4


def test_a_measurement_for_an_epoch_already_processed_is_late_even_when_on_time_for_its_uav(simulation):
    scenario, sim = simulation
    records = [r for r in sim.measurements.records() if r.time_s < 30]
    tracker = make_tracker(scenario, reorder_window_s=0.0)
    u1 = [r for r in records if r.uav == "U1"]
    u2 = [r for r in records if r.uav == "U2"]
    for record in u1:
        tracker.add(record)
    # With no reorder window an epoch is processed as soon as its first row arrives: U2's rows are all late.
    tracker.add(u2)
    assert tracker.late_measurements == len(u2)


def test_a_uav_joining_late_and_one_with_a_gap(simulation):
    scenario, sim = simulation
    rows = sim.measurements
    joins_late = (rows.uav == "U3") & (rows.time_s < 30)
    gap = (rows.uav == "U1") & (rows.time_s > 55) & (rows.time_s < 70)
    subset = rows.take(~joins_late & ~gap)
    tracker = make_tracker(scenario)
    for record in shuffled_within(subset.records(), 1.5, seed=5):
        tracker.add(record)
    tracks = tracker.finish()
    assert tracker.late_measurements == 0
    assert_same_tracks(tracks, run_methods(subset, tracking_context(scenario), METHODS).tracks)

    # U3 has fixes only once its window (20 DFSs) is full after joining.
    assert tracks["windowed:U3"].time_s.min() >= 30 + 19
    # U1's fix is carried through its 14 s gap (shorter than one window) and it goes on after.
    u1 = tracks["windowed:U1"]
    assert u1.time_s.min() < 55
    np.testing.assert_array_equal(u1.time_s, np.arange(u1.time_s.min(), 100.0))
    in_gap = (u1.time_s > 55) & (u1.time_s < 70)
    np.testing.assert_array_equal(u1.state[in_gap], np.repeat(u1.state[in_gap][:1], in_gap.sum(), axis=0))
    # The fusions go on every epoch from their first estimate, through the gap.
    for name in ("arithmetic", "weighted"):
        times = tracks[name].time_s
        assert times.max() == rows.time_s.max()
        np.testing.assert_allclose(np.diff(times), 1.0)


def test_a_uav_that_drops_out_is_forgotten_after_one_window(simulation):
    scenario, sim = simulation
    rows = sim.measurements
    subset = rows.take(~((rows.uav == "U1") & (rows.time_s > 60)))
    tracker = make_tracker(scenario)
    tracker.add(subset)
    tracks = tracker.finish()
    # Heard last at 59.5 s; its fix is carried while 20 s (the window at 1 s) have not passed.
    assert tracks["windowed:U1"].time_s.max() == 79.5
    assert tracks["arithmetic"].time_s.max() == 99.5


def test_estimate_queries(simulation):
    scenario, sim = simulation
    tracker = make_tracker(scenario)
    assert tracker.estimate("arithmetic") is None
    rows = sim.measurements
    tracker.add(rows.take(rows.time_s < 60))
    tracker.flush()
    latest = tracker.estimate("arithmetic")
    assert latest is not None and latest.time_s == 59.5
    assert "arithmetic" in tracker.method_names and "windowed:U1" in tracker.method_names
    assert tracker.estimate("no-such-method") is None
    # Between epochs: the estimate of the epoch before, moved to the asked time (no velocity: same place).
    history = {e.time_s: e for e in tracker.history("arithmetic")}
    between = tracker.estimate("arithmetic", 40.2)
    assert between.time_s == 40.2
    np.testing.assert_allclose(between.position_m, history[39.5].position_m)
    np.testing.assert_allclose(tracker.estimate("arithmetic", 39.5).position_m, history[39.5].position_m)
    # Before the first estimate: none.
    first = min(history)
    assert tracker.estimate("arithmetic", first - 0.5) is None


def test_estimate_at_a_time_processes_the_measurements_up_to_it(simulation):
    scenario, sim = simulation
    tracker = make_tracker(scenario)
    rows = sim.measurements
    tracker.add(rows.take(rows.time_s < 40))  # epochs up to 37.5 processed, 38.5 and 39.5 pending
    assert tracker.estimate("arithmetic").time_s == 37.5
    assert tracker.estimate("arithmetic", 39.7).time_s == 39.7
    assert tracker.estimate("arithmetic").time_s == 39.5


def test_predict_constant_velocity():
    covariance = np.diag([100.0, 400.0, 1.0, 4.0])
    estimate = Estimate(10.0, np.array([100.0, 200.0, 3.0, -4.0]), covariance, 5.0, 0.5)
    moved = predict_constant_velocity(estimate, 12.5, accel_sigma=0.5)
    assert moved.time_s == 12.5
    np.testing.assert_allclose(moved.state, [107.5, 190.0, 3.0, -4.0])
    dt, q = 2.5, 0.25
    expected_xx = 100.0 + dt**2 * 1.0 + q * dt**3 / 3
    expected_xvx = dt * 1.0 + q * dt**2 / 2
    assert moved.covariance[0, 0] == pytest.approx(expected_xx)
    assert moved.covariance[0, 2] == pytest.approx(expected_xvx)
    assert moved.covariance[2, 2] == pytest.approx(1.0 + q * dt)
    assert moved.covariance[1, 1] == pytest.approx(400.0 + dt**2 * 4.0 + q * dt**3 / 3)
    assert (moved.carrier_offset_hz, moved.carrier_offset_std_hz) == (5.0, 0.5)
    assert predict_constant_velocity(estimate, 10.0, 0.5) is estimate
    # Without a velocity the position stays and only the time moves.
    still = Estimate(10.0, np.array([1.0, 2.0, np.nan, np.nan]), np.full((4, 4), np.nan))
    moved = predict_constant_velocity(still, 11.0, 0.5)
    assert moved.time_s == 11.0
    np.testing.assert_array_equal(moved.state[:2], [1.0, 2.0])


def test_tracker_rejects_bad_arguments():
    with pytest.raises(ValueError, match="carrier_hz"):
        Tracker(0.0, methods="windowed")
    with pytest.raises(ValueError, match="unknown method 'bogus'"):
        Tracker(900e6, methods=["windowed", "bogus"])


def test_records_round_trip(simulation):
    _, sim = simulation
    rows = sim.measurements.take(np.arange(9))
    again = MeasurementSet.from_records(rows.records())
    for name in ("time_s", "position_m", "velocity_mps", "doppler_hz", "power_dbm"):
        np.testing.assert_array_equal(getattr(again, name), getattr(rows, name))
    np.testing.assert_array_equal(again.uav, rows.uav)


def test_streaming_keeps_the_receivers_propagation_cues(simulation):
    """A receiver's own LOS/NLOS cue (``propagation_cue``) must reach the sensing stage in streaming too."""
    scenario, sim = simulation
    rows = sim.measurements.take(sim.measurements.time_s < 50)
    # U1 reports NLOS by its own signal analysis from 30 s on: the weighted mean then leaves it out.
    cue = np.where((rows.uav == "U1") & (rows.time_s > 30), Propagation.NLOS, Propagation.LOS).astype(np.int64)
    cued = MeasurementSet(
        time_s=rows.time_s,
        uav=rows.uav,
        position_m=rows.position_m,
        velocity_mps=rows.velocity_mps,
        doppler_hz=rows.doppler_hz,
        power_dbm=rows.power_dbm,
        doppler_sigma_hz=rows.doppler_sigma_hz,
        propagation_cue=cue,
    )
    expected = run_methods(cued, tracking_context(scenario), ["weighted"])
    assert not np.allclose(
        expected.tracks["weighted"].state[:, :2],
        run_methods(rows, tracking_context(scenario), ["weighted"]).tracks["weighted"].state[:, :2],
    )  # the cue matters
    tracker = make_tracker(scenario)
    tracker.add(cued)
    assert_same_tracks({"weighted": tracker.finish()["weighted"]}, {"weighted": expected.tracks["weighted"]})


def test_the_batch_smoother_runs_only_when_asked_for(simulation, monkeypatch):
    import sdftrack.estimate.graph as graph_module

    calls = []
    original = graph_module.GraphFusion.finish
    monkeypatch.setattr(graph_module.GraphFusion, "finish", lambda self: calls.append(1) or original(self))
    scenario, sim = simulation
    context = tracking_context(scenario)
    online = run_methods(sim.measurements, context, ["graph"])
    assert calls == [] and "smoother" not in online.tracks
    both = run_methods(sim.measurements, context, ["graph", "smoother"])
    assert calls == [1] and "smoother" in both.tracks
    np.testing.assert_array_equal(online.tracks["graph"].state, both.tracks["graph"].state)


def test_stage_inputs_are_what_the_stage_is_given(simulation):
    from sdftrack.estimate.fusion import MeanFusion
    from sdftrack.estimate.pipeline import UnknownMethodError, stage_inputs

    scenario, sim = simulation
    context = tracking_context(scenario)
    inputs = stage_inputs(sim.measurements, context, "weighted")
    assert len(inputs) == len(np.unique(sim.measurements.time_s))
    assert all(any(name.startswith("windowed:") for name in e.upstream) for e in inputs[-5:])
    fusion = MeanFusion(context, "windowed", "weighted", True)
    replayed = [fusion.step(epoch).get("weighted") for epoch in inputs]
    batch = run_methods(sim.measurements, context, ["weighted"]).tracks["weighted"]
    states = np.array([e.state for e in replayed if e is not None])
    np.testing.assert_array_equal(states, batch.state)
    with pytest.raises(UnknownMethodError, match="unknown stage 'smoother'"):
        stage_inputs(sim.measurements, context, "smoother")


def _retained_by_epoch(scenario, sim, methods, keep_history: bool) -> tuple[list[int], Tracker]:
    """``retained_records`` after every epoch fed, with the online estimates going to ``on_epoch``."""
    streamed: dict[str, list[Estimate]] = {}

    def on_epoch(time_s, estimates):
        for name, estimate in estimates.items():
            streamed.setdefault(name, []).append(estimate)

    context = tracking_context(scenario)
    tracker = Tracker(
        context.carrier_hz, methods=methods, emitter_altitude_m=context.emitter_altitude_m, settings=context.spec,
        interval_s=context.interval_s, on_epoch=on_epoch, keep_history=keep_history,
    )  # fmt: skip
    retained = []
    for _, rows in sim.measurements.epochs():
        tracker.add(rows)
        retained.append(tracker.retained_records)
    tracker.streamed = streamed
    return retained, tracker


def test_without_history_the_retained_records_do_not_grow_with_the_epochs(simulation):
    scenario, sim = simulation
    methods = ("windowed", "ekf", "weighted", "graph")
    retained, tracker = _retained_by_epoch(scenario, sim, methods, keep_history=False)
    lag_epochs = int(scenario.estimation.graph.lag_s / scenario.measurement.interval_s)
    early, late = retained[lag_epochs + 5 : lag_epochs + 30], retained[-25:]
    assert len(retained) >= lag_epochs + 60
    # Bounded: the graph's last lag_s of epoch records plus the latest estimate of each track (a track
    # that appears later adds one), however many epochs have gone by.
    assert max(late) <= max(early) + 2
    assert max(retained) < 2 * lag_epochs
    kept, kept_tracker = _retained_by_epoch(scenario, sim, methods, keep_history=True)
    assert kept[-1] > kept[lag_epochs + 30] + 100  # the whole history grows with every epoch
    # The same online estimates either way, handed to on_epoch as they are made.
    assert tracker.finish() == {}  # the online tracks went to on_epoch; no whole-record method asked for
    streamed = {name: Track.from_estimates(name, items) for name, items in tracker.streamed.items()}
    assert_same_tracks(streamed, kept_tracker.finish(), atol=0.0)
    assert len(tracker.history("graph")) == 1
    assert tracker.no_estimate() == kept_tracker.no_estimate()


def test_the_smoother_keeps_the_whole_record(simulation):
    scenario, sim = simulation
    retained, tracker = _retained_by_epoch(scenario, sim, ("weighted", "smoother"), keep_history=False)
    assert retained[-1] > retained[len(retained) // 2] + 30
    tracks = tracker.finish()
    assert list(tracks) == ["smoother"]
    assert len(tracks["smoother"]) > 50


def test_the_graph_starts_only_from_the_stages_it_depends_on():
    """``--method graph`` and ``--method all`` must give the same graph: the EKFs, which run only when asked
    for, are no start candidates (city.yaml run 1 started one epoch apart with and without them)."""
    upstream = {
        name: Estimate(10.0, np.array([1.0, 2.0, 0.0, 0.0]), np.eye(4))
        for name in ("weighted", "arithmetic", "windowed:U1", "windowed:U2", "ekf:U1", "weighted_ekf")
    }
    names = [name for name, _ in upstream_candidates(upstream)]
    assert names == ["weighted", "arithmetic", "windowed:U1", "windowed:U2"]
    upstream["windowed:U2"] = Estimate(10.0, np.full(4, np.nan), np.eye(4))
    assert [name for name, _ in upstream_candidates(upstream)] == ["weighted", "arithmetic", "windowed:U1"]
