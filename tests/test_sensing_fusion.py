"""Power-based LOS/NLOS sensing and the paper's two mean fusions."""

from __future__ import annotations

import numpy as np
import pytest

from sdftrack.estimate.base import EpochInput, TrackingContext, doppler_sigma_hz
from sdftrack.estimate.fusion import MeanFusion, mean_estimate
from sdftrack.measure.sensing import EmitterReference, PowerSensor, normalised_power_db, normalised_power_std_db
from sdftrack.motion import constant_velocity_model
from sdftrack.scenario.schema import EstimationSpec, NoiseSpec, SensingSpec
from sdftrack.types import PROPAGATION_UNKNOWN, Estimate, MeasurementSet, Propagation

LOS, NLOS = int(Propagation.LOS), int(Propagation.NLOS)
#: Range-normalised LOS level of the test emitter, P + 20 log10(r) [dB].
LEVEL_DB = 10.0


def power_at(range_m, excess_db=0.0, noise_db=0.0):
    """Free-space power at a range, minus an excess loss, plus shadowing [dBm]."""
    return LEVEL_DB - 20 * np.log10(np.asarray(range_m, float)) - excess_db + noise_db


# --- PowerSensor --------------------------------------------------------------------------


def test_normalised_power():
    np.testing.assert_allclose(normalised_power_db(np.array([-50.0, -70.0]), np.array([100.0, 1000.0])), [-10, -10])
    # Ranges below 1 m are clipped.
    assert normalised_power_db(np.array([-50.0]), np.array([0.01]))[0] == -50.0


def test_los_and_nlos_25_db_apart_are_classified_once_both_seen():
    rng = np.random.default_rng(0)
    sensor = PowerSensor(SensingSpec())
    uavs = np.array(["A", "B", "C"])
    ranges = np.array([1000.0, 5000.0, 1500.0])  # B is 14 dB weaker than A in raw power, but LOS too
    expected = np.array([LOS, LOS, NLOS])
    for epoch in range(60):
        power = power_at(ranges, excess_db=np.array([0.0, 0.0, 25.0]), noise_db=rng.normal(0, 2.0, 3))
        states = sensor.update(uavs, power, ranges)
        if epoch >= 3:  # five LOS values shared: the LOS level is known
            np.testing.assert_array_equal(states, expected, err_msg=f"epoch {epoch}")


def test_nlos_seen_alone_first_is_judged_los_until_a_los_uav_appears():
    """With no LOS cluster in view, every UAV is LOS (the founding paper's all-NLOS rule)."""
    rng = np.random.default_rng(1)
    sensor = PowerSensor(SensingSpec())
    for _ in range(40):
        states = sensor.update(np.array(["C"]), power_at([1500.0], 25.0, rng.normal(0, 2.0, 1)), np.array([1500.0]))
        assert states.tolist() == [LOS]
    # A LOS UAV joins: as soon as it has shared `reference_rank` values, C is judged NLOS.
    history = []
    for _ in range(15):
        power = power_at([1500.0, 800.0], [25.0, 0.0], rng.normal(0, 2.0, 2))
        history.append(sensor.update(np.array(["C", "A"]), power, np.array([1500.0, 800.0])).tolist())
    assert all(h == [NLOS, LOS] for h in history[5:])


def test_hysteresis():
    # A fixed threshold (min_margin_db = margin_db), so the hysteresis alone is seen.
    spec = SensingSpec(margin_db=12.0, min_margin_db=12.0, hysteresis_db=3.0, smoothing=1)
    sensor = PowerSensor(spec)
    reference = np.array(["R"])

    def judge(offset_db):
        # The reference UAV keeps the LOS level at LEVEL_DB; X is `offset_db` below it.
        sensor.update(reference, np.array([LEVEL_DB]), np.array([1.0]))
        return int(sensor.update(np.array(["X"]), np.array([LEVEL_DB - offset_db]), np.array([1.0]))[0])

    for _ in range(10):
        assert judge(0.0) == LOS
    # Going down: NLOS only below level - margin - hysteresis/2 = level - 13.5 dB.
    assert judge(12.5) == LOS
    assert judge(13.0) == LOS
    assert judge(14.0) == NLOS
    # Coming back: LOS only above level - margin + hysteresis/2 = level - 10.5 dB.
    assert judge(12.5) == NLOS
    assert judge(11.0) == NLOS
    assert judge(10.0) == LOS
    assert judge(12.5) == LOS

    # Without hysteresis, the threshold is level - margin in both directions.
    plain = PowerSensor(SensingSpec(margin_db=12.0, min_margin_db=12.0, hysteresis_db=0.0, smoothing=1))
    for _ in range(10):
        plain.update(reference, np.array([LEVEL_DB]), np.array([1.0]))
    assert plain.update(np.array(["X"]), np.array([LEVEL_DB - 12.5]), np.array([1.0]))[0] == NLOS
    assert plain.update(np.array(["X"]), np.array([LEVEL_DB - 11.5]), np.array([1.0]))[0] == LOS


def test_a_single_fade_is_smoothed_out():
    sensor = PowerSensor(SensingSpec(smoothing=3))
    uavs = np.array(["R", "X"])
    for _ in range(10):
        assert sensor.update(uavs, np.array([LEVEL_DB, LEVEL_DB]), np.ones(2)).tolist() == [LOS, LOS]
    # One deep fade of X: the median of its last three values is still at the LOS level.
    assert sensor.update(uavs, np.array([LEVEL_DB, LEVEL_DB - 30]), np.ones(2)).tolist() == [LOS, LOS]
    assert sensor.update(uavs, np.array([LEVEL_DB, LEVEL_DB]), np.ones(2)).tolist() == [LOS, LOS]
    # Two in a row tip the median.
    sensor.update(uavs, np.array([LEVEL_DB, LEVEL_DB - 30]), np.ones(2))
    assert sensor.update(uavs, np.array([LEVEL_DB, LEVEL_DB - 30]), np.ones(2)).tolist() == [LOS, NLOS]


def test_unknown_power_gives_minus_one():
    sensor = PowerSensor(SensingSpec())
    # Nothing known yet: every row is unknown.
    states = sensor.update(np.array(["A", "B"]), np.array([np.nan, np.nan]), None)
    np.testing.assert_array_equal(states, [PROPAGATION_UNKNOWN, PROPAGATION_UNKNOWN])
    for _ in range(10):
        sensor.update(np.array(["A", "B"]), power_at([1000.0, 1000.0], [0.0, 25.0]), np.array([1000.0, 1000.0]))
    states = sensor.update(
        np.array(["A", "B", "C"]), np.array([power_at(1000.0), np.nan, np.nan]), np.array([1000.0, 1000.0, 1000.0])
    )
    np.testing.assert_array_equal(states, [LOS, PROPAGATION_UNKNOWN, PROPAGATION_UNKNOWN])


def test_without_a_range_estimate_the_raw_powers_judge_provisionally():
    """No emitter estimate: the powers are compared as they are (as if at one range), and no confident
    LOS level is learned from them."""
    sensor = PowerSensor(SensingSpec())
    for _ in range(10):
        states = sensor.update(np.array(["A", "B"]), np.array([-60.0, -85.0]), None)
    np.testing.assert_array_equal(states, [LOS, NLOS])
    assert sensor.los_level_db is None


def test_all_within_the_margin_is_all_los():
    rng = np.random.default_rng(3)
    sensor = PowerSensor(SensingSpec())
    ranges = np.full(3, 2000.0)
    for _ in range(30):
        states = sensor.update(np.array(["A", "B", "C"]), power_at(ranges, 0, rng.normal(0, 2, 3)), ranges)
        assert states.tolist() == [LOS] * 3


# --- sensing from the fused estimate ----------------------------------------------------------

UAVS = np.array(["A", "B", "C", "D"])
#: A and B LOS, C and D NLOS, 16 dB down.
EXCESS_DB = np.array([0.0, 0.0, 16.0, 16.0])
EXPECTED = np.array([LOS, LOS, NLOS, NLOS])


def uav_ranges(epoch):
    """Ranges of four UAVs circling at 1-3 km [m]."""
    return np.array([1000.0, 3000.0, 1500.0, 2500.0]) * (1 + 0.2 * np.sin(0.05 * epoch + np.arange(4)))


def test_correct_ranges_judge_every_row_and_biased_ranges_are_abstained_from():
    """Biased ranges with a std that says so are not judged; claimed exact, they are misjudged."""
    rng = np.random.default_rng(4)
    honest, trusting = PowerSensor(SensingSpec()), PowerSensor(SensingSpec())
    wrong_honest = wrong_trusting = judged = 0
    for epoch in range(200):
        true = uav_ranges(epoch)
        power = power_at(true, EXCESS_DB, rng.normal(0, 2.0, 4))
        if epoch < 60:  # correct ranges with a small std
            for sensor in (honest, trusting):
                states = sensor.update(UAVS, power, true, np.full(4, 10.0))
            if epoch >= 10:
                np.testing.assert_array_equal(states, EXPECTED, err_msg=f"epoch {epoch}")
            continue
        # The estimate is off so that the NLOS UAV C's range is over-estimated 3x (+9.5 dB): it is
        # lifted over the threshold.
        biased = true * np.array([1.0, 1.0, 3.0, 1.0])
        states = honest.update(UAVS, power, biased, np.array([10.0, 10.0, 2 * true[2], 10.0]))
        wrong_honest += int(np.sum(states != EXPECTED))
        judged += 1
        wrong_trusting += int(np.sum(trusting.update(UAVS, power, biased, np.full(4, 10.0)) != EXPECTED))
    # Abstaining keeps C's last judgement, which was right; trusting the range is not.
    assert wrong_honest <= 0.02 * 4 * judged
    assert wrong_trusting >= 0.2 * 4 * judged


def test_the_los_level_does_not_drift_up_with_over_estimated_ranges():
    rng = np.random.default_rng(5)
    sensor = PowerSensor(SensingSpec())
    for epoch in range(60):
        true = uav_ranges(epoch)
        sensor.update(UAVS, power_at(true, EXCESS_DB, rng.normal(0, 2.0, 4)), true, np.full(4, 20.0))
    level = sensor.los_level_db
    assert level == pytest.approx(LEVEL_DB, abs=1.5)
    # 2000 epochs (longer than the level ring) of ranges 2-3x too long, with the std of such an estimate.
    for epoch in range(60, 2060):
        true = uav_ranges(epoch)
        factor = rng.uniform(2.0, 3.0, 4)
        power = power_at(true, EXCESS_DB, rng.normal(0, 2.0, 4))
        sensor.update(UAVS, power, true * factor, true * (factor - 1))
    assert sensor.los_level_db == pytest.approx(level, abs=1e-9)
    # The same ranges claimed exact do drift it: the test can fail.
    for epoch in range(2060, 3060):
        true = uav_ranges(epoch)
        sensor.update(UAVS, power_at(true, EXCESS_DB, rng.normal(0, 2.0, 4)), true * 2.5, np.zeros(4))
    assert sensor.los_level_db > level + 6.0


def test_memory_stays_flat_on_long_logs():
    rng = np.random.default_rng(6)
    sensor = PowerSensor(SensingSpec(level_memory=200))
    reference = EmitterReference(0.0, np.zeros(4), np.diag([100.0, 100.0, 1.0, 1.0]), 1.5)
    held = []
    for epoch in range(3000):
        positions = np.column_stack([uav_ranges(epoch), np.zeros(4), np.full(4, 300.0)])
        true = np.linalg.norm(positions - [0, 0, 1.5], axis=1)
        power = power_at(true, EXCESS_DB, rng.normal(0, 2.0, 4))
        moved = EmitterReference(float(epoch), reference.state, reference.covariance, 1.5)
        sensor.observe(float(epoch), UAVS, power, positions, moved)
        if epoch in (500, 2999):
            held.append(sensor.retained_values)
    assert held[0] == held[1] <= 200 + 4 * (SensingSpec().rejudge_window_s + 2)


def test_rows_judged_before_a_good_estimate_are_judged_again():
    """Rows abstained from (no estimate) are judged once a good one arrives, and handed out as re-judged."""
    rng = np.random.default_rng(7)
    sensor = PowerSensor(SensingSpec())
    altitude = 1.5
    positions_of = {}
    for epoch in range(40):  # calibrate with a good estimate
        positions = np.column_stack([uav_ranges(epoch), np.zeros(4), np.full(4, 300.0)])
        true = np.linalg.norm(positions - [0, 0, altitude], axis=1)
        good = EmitterReference(float(epoch), np.zeros(4), np.diag([25.0, 25.0, 0.01, 0.01]), altitude)
        sensor.observe(float(epoch), UAVS, power_at(true, EXCESS_DB, rng.normal(0, 2, 4)), positions, good)
    sensor.pop_rejudged()
    # D turns LOS while the estimate is lost (unknown covariance): its rows are not judged (it stays NLOS).
    excess = np.array([0.0, 0.0, 16.0, 0.0])
    lost = EmitterReference(40.0, np.array([3000.0, 0, 0, 0]), np.full((4, 4), np.nan), altitude)
    for epoch in range(40, 45):
        positions = np.column_stack([uav_ranges(epoch), np.zeros(4), np.full(4, 300.0)])
        positions_of[epoch] = positions
        true = np.linalg.norm(positions - [0, 0, altitude], axis=1)
        states = sensor.observe(float(epoch), UAVS, power_at(true, excess, rng.normal(0, 2, 4)), positions, lost)
        assert states[3] == NLOS
    assert sensor.pop_rejudged() == []
    good = EmitterReference(45.0, np.zeros(4), np.diag([25.0, 25.0, 0.01, 0.01]), altitude)
    positions = np.column_stack([uav_ranges(45), np.zeros(4), np.full(4, 300.0)])
    true = np.linalg.norm(positions - [0, 0, altitude], axis=1)
    states = sensor.observe(45.0, UAVS, power_at(true, excess, rng.normal(0, 2, 4)), positions, good)
    rejudged = sensor.pop_rejudged()
    assert states[3] == LOS
    # D's rows from 41 s on (the median of three has turned by then) are LOS now.
    assert {(r.uav, r.state) for r in rejudged} == {("D", LOS)}
    assert min(r.time_s for r in rejudged) <= 42.0 and all(r.previous == NLOS for r in rejudged)


def test_reference_range_std_matches_the_range_jacobian():
    """sqrt(J P Jᵀ) with J by central differences of the slant range, P carried by the CV model."""
    rng = np.random.default_rng(8)
    state = np.array([120.0, -40.0, 6.0, -3.0])
    root = rng.normal(0, 1, (4, 4))
    covariance = root @ root.T * 50.0
    reference = EmitterReference(10.0, state, covariance, 2.0, accel_sigma=0.5)
    uav = np.array([[1500.0, 700.0, 300.0], [-800.0, 200.0, 250.0]])
    ranges, stds = reference.ranges(uav, 13.0)
    transition, process = constant_velocity_model(3.0, 0.5)
    carried = transition @ covariance @ transition.T + process
    emitter = state[:2] + 3.0 * state[2:]
    for i, position in enumerate(uav):

        def slant(xy, position=position):
            return np.linalg.norm(position - np.array([*xy, 2.0]))

        jacobian = np.array([(slant(emitter + h) - slant(emitter - h)) / 2e-3 for h in np.eye(2) * 1e-3])
        assert ranges[i] == pytest.approx(slant(emitter))
        assert stds[i] == pytest.approx(np.sqrt(jacobian @ carried[:2, :2] @ jacobian), rel=1e-6)
    np.testing.assert_allclose(normalised_power_std_db(ranges, stds), 20 / np.log(10) * stds / ranges)


def test_reference_ranges_at_many_times_are_those_of_each_time_alone():
    """One call for rows at several times gives each row what a call at its own time gives, and the
    carried covariance is F P Fᵀ + Q of the CV model (an unknown velocity block: P + Q of the position)."""
    rng = np.random.default_rng(10)
    root = rng.normal(0, 1, (4, 4))
    known = EmitterReference(10.0, np.array([120.0, -40.0, 6.0, -3.0]), root @ root.T * 50.0, 2.0, 0.5)
    unknown_velocity = np.full((4, 4), np.nan)
    unknown_velocity[:2, :2] = np.diag([400.0, 900.0])
    spread = EmitterReference(10.0, np.array([100.0, 0.0, np.nan, np.nan]), unknown_velocity, 2.0, 0.5)
    times = np.array([-18.0, -5.0, -5.0, 3.0, 10.0, 12.5, 12.5, 12.5])
    uav = rng.normal(0, 1000, (len(times), 3)) + [0, 0, 300]
    for reference in (known, spread):
        ranges, stds = reference.ranges(uav, 10.0 + times)
        for i, when in enumerate(10.0 + times):
            alone = reference.ranges(uav[i : i + 1], when)
            assert ranges[i] == alone[0][0]
            assert stds[i] == pytest.approx(alone[1][0], rel=1e-15)
            transition, _ = constant_velocity_model(float(when) - 10.0, 0.5)
            _, grown = constant_velocity_model(abs(float(when) - 10.0), 0.5)
            if np.isfinite(reference.covariance).all():
                expected = (transition @ reference.covariance @ transition.T + grown)[:2, :2]
            else:
                expected = reference.covariance[:2, :2] + grown[:2, :2]
            np.testing.assert_allclose(reference.position_covariance_at(float(when)), expected, rtol=1e-12)
    lost = EmitterReference(0.0, np.zeros(4), np.full((4, 4), np.nan), 2.0)
    assert np.isinf(lost.ranges(uav, times)[1]).all()


def test_the_row_history_keeps_each_uavs_rows_in_order_through_compaction_and_growth():
    """Rows appended past the arrays' end are moved to the front, or the arrays grown, in order."""
    from sdftrack.measure.sensing_history import RowHistory

    history = RowHistory(capacity=4)
    kept: dict[str, list[float]] = {"A": [], "B": []}
    for step in range(40):
        for name, keep_s in (("A", 2.5), ("B", 100.0)):  # B keeps every row: its arrays must grow
            u = history.row_of(name)
            history.append(u, float(step), -60.0, None, float(step), 0.1)
            history.trim(u, float(step), keep=1, window_s=keep_s)
            kept[name] = [t for t in [*kept[name], float(step)] if step - t <= keep_s]
    for name, times in kept.items():
        u = history.index[name]
        live = history.time_s[u, history.start[u] : history.stop[u]].tolist()
        assert live == times
        assert history.live()[u].sum() == len(times)
    assert history.retained == sum(len(times) for times in kept.values())
    assert history.latest_time() == 39.0


def test_the_threshold_is_put_in_the_valley_between_olos_and_nlos():
    """LOS at 0, OLOS 6 dB down, NLOS 11 dB down: the threshold lands between, not at a fixed 12 dB."""
    rng = np.random.default_rng(9)
    sensor = PowerSensor(SensingSpec(smoothing=1, hysteresis_db=0.0))
    excess = np.array([0.0, 6.0, 11.0, 11.0])
    wrong = 0
    for epoch in range(400):
        true = uav_ranges(epoch)
        states = sensor.update(UAVS, power_at(true, excess, rng.normal(0, 0.7, 4)), true, np.zeros(4))
        if epoch >= 100:
            wrong += int(np.sum(states != EXPECTED))
    assert 7.0 <= sensor.threshold_drop_db <= 10.0
    assert wrong <= 0.02 * 4 * 300


def test_a_shallow_nlos_cluster_gets_its_threshold_above_it():
    """LOS, OLOS 6 dB and NLOS 10 dB down: the threshold lands between OLOS and NLOS, not beyond the NLOS cluster.

    With a 10 dB NLOS margin the cluster sits inside the 7-12 dB band; the emptiest point of that band alone is
    its far tail, which would judge most NLOS rows LOS. The threshold is searched up to the NLOS cluster's mode.
    """
    rng = np.random.default_rng(12)
    sensor = PowerSensor(SensingSpec(smoothing=1, hysteresis_db=0.0))
    excess = np.array([0.0, 6.0, 10.0, 10.0])
    nlos_as_los = 0
    for epoch in range(400):
        true = uav_ranges(epoch)
        states = sensor.update(UAVS, power_at(true, excess, rng.normal(0, 0.5, 4)), true, np.zeros(4))
        if epoch >= 100:
            nlos_as_los += int(np.sum(states[2:] != NLOS))
    assert 7.0 <= sensor.threshold_drop_db < 9.5
    assert nlos_as_los <= 0.02 * 2 * 300


def test_each_row_is_judged_again_with_the_median_centred_on_it():
    """A step into NLOS: the trailing median of three judges its first row LOS; one epoch later it is NLOS."""
    sensor = PowerSensor(SensingSpec(smoothing=3, hysteresis_db=0.0))
    uav = np.array(["A", "B"])
    ranges = np.array([1000.0, 2000.0])
    for _ in range(60):  # B NLOS 20 dB down throughout, A LOS: the level and threshold are found
        sensor.update(uav, power_at(ranges, np.array([0.0, 20.0])), ranges, np.zeros(2))
    sensor.pop_rejudged()
    first = sensor.update(uav, power_at(ranges, np.array([20.0, 20.0])), ranges, np.zeros(2))
    assert first[0] == LOS  # median of LOS, LOS, NLOS
    assert sensor.pop_rejudged() == []
    second = sensor.update(uav, power_at(ranges, np.array([20.0, 20.0])), ranges, np.zeros(2))
    assert second[0] == NLOS
    rejudged = sensor.pop_rejudged()
    assert [(r.uav, r.previous, r.state) for r in rejudged] == [("A", LOS, NLOS)]


# --- mean fusions -------------------------------------------------------------------------


CONTEXT = TrackingContext(900e6, 1.5, 1.0, EstimationSpec())


def estimate(x, y, std=10.0, time_s=5.0) -> Estimate:
    covariance = np.full((4, 4), np.nan)
    covariance[:2, :2] = np.diag([std**2, (2 * std) ** 2])
    return Estimate(time_s, np.array([x, y, np.nan, np.nan]), covariance)


def epoch(uavs, sensed, upstream, time_s=5.0) -> EpochInput:
    n = len(uavs)
    rows = MeasurementSet(
        time_s=np.full(n, time_s),
        uav=np.array(uavs, dtype=str),
        position_m=np.zeros((n, 3)),
        velocity_mps=np.zeros((n, 3)),
        doppler_hz=np.zeros(n),
        power_dbm=np.full(n, np.nan),
        doppler_sigma_hz=np.full(n, np.nan),
    )
    return EpochInput(time_s, rows, np.array(sensed, dtype=np.int64), np.full(n, 0.4), upstream)


UPSTREAM = {
    "windowed:U1": estimate(100.0, 200.0, std=10.0),
    "windowed:U2": estimate(400.0, -100.0, std=20.0),
    "windowed:U3": estimate(1000.0, 1000.0, std=30.0),
    "ekf:U1": estimate(-5000.0, -5000.0),  # another source: never mixed in
}


def test_mean_estimate():
    fused = mean_estimate(7.0, [UPSTREAM["windowed:U1"], UPSTREAM["windowed:U2"]])
    assert fused.time_s == 7.0
    np.testing.assert_allclose(fused.position_m, [250.0, 50.0])
    assert np.all(np.isnan(fused.state[2:]))
    # sum(P_i) / M: a bound on the mean's covariance whatever the UAVs' correlation (issue 14 F).
    np.testing.assert_allclose(fused.covariance[:2, :2], np.diag([100 + 400, 400 + 1600]) / 2)
    assert np.all(np.isnan(fused.covariance[2:, :])) and np.all(np.isnan(fused.covariance[:, 2:]))


def test_arithmetic_mean_of_all():
    fusion = MeanFusion(CONTEXT, "windowed", "arithmetic", los_only=False)
    out = fusion.step(epoch(["U1", "U2", "U3"], [LOS, NLOS, NLOS], UPSTREAM))
    assert list(out) == ["arithmetic"]
    np.testing.assert_allclose(out["arithmetic"].position_m, [500.0, 1100.0 / 3])
    np.testing.assert_allclose(np.diag(out["arithmetic"].covariance)[:2], [(100 + 400 + 900) / 3, 5600 / 3])
    assert fusion.finish() == {}


def test_weighted_mean_excludes_nlos():
    fusion = MeanFusion(CONTEXT, "windowed", "weighted", los_only=True)
    out = fusion.step(epoch(["U1", "U2", "U3"], [LOS, NLOS, LOS], UPSTREAM))
    np.testing.assert_allclose(out["weighted"].position_m, [550.0, 600.0])
    # Unknown (-1) counts as LOS/OLOS.
    out = fusion.step(epoch(["U1", "U2", "U3"], [PROPAGATION_UNKNOWN, NLOS, NLOS], UPSTREAM))
    np.testing.assert_allclose(out["weighted"].position_m, [100.0, 200.0])


def test_weighted_mean_with_all_nlos_is_the_arithmetic_mean_of_all():
    fusion = MeanFusion(CONTEXT, "windowed", "weighted", los_only=True)
    out = fusion.step(epoch(["U1", "U2", "U3"], [NLOS, NLOS, NLOS], UPSTREAM))
    np.testing.assert_allclose(out["weighted"].position_m, [500.0, 1100.0 / 3])


def test_weighted_mean_remembers_the_state_of_a_uav_not_heard():
    fusion = MeanFusion(CONTEXT, "windowed", "weighted", los_only=True)
    fusion.step(epoch(["U1", "U2", "U3"], [LOS, NLOS, LOS], UPSTREAM))
    # Only U1 reports now; U2 (still carrying a fix) was last sensed NLOS and stays out.
    out = fusion.step(epoch(["U1"], [LOS], UPSTREAM, time_s=6.0))
    np.testing.assert_allclose(out["weighted"].position_m, [550.0, 600.0])
    assert out["weighted"].time_s == 6.0


def test_fusion_only_over_the_uavs_with_an_estimate():
    fusion = MeanFusion(CONTEXT, "windowed", "arithmetic", los_only=False)
    upstream = {"windowed:U2": UPSTREAM["windowed:U2"]}
    out = fusion.step(epoch(["U1", "U2"], [LOS, LOS], upstream))
    np.testing.assert_allclose(out["arithmetic"].position_m, [400.0, -100.0])
    assert fusion.step(epoch(["U1"], [LOS], {"ekf:U1": UPSTREAM["ekf:U1"]})) == {}


@pytest.mark.parametrize(("los_only", "name"), [(False, "arithmetic_ekf"), (True, "weighted_ekf")])
def test_fusion_of_another_source(los_only, name):
    upstream = {
        "ekf:U1": estimate(0.0, 0.0),
        "ekf:U2": estimate(10.0, 20.0),
        "windowed:U1": estimate(1e4, 1e4),
    }
    out = MeanFusion(CONTEXT, "ekf", name, los_only).step(epoch(["U1", "U2"], [LOS, LOS], upstream))
    np.testing.assert_allclose(out[name].position_m, [5.0, 10.0])


def test_mean_estimate_is_numpys_mean_and_the_covariance_sum_over_m():
    """The fused position is numpy's mean of the positions and the covariance sum(P_i)/M, to the bit."""
    rng = np.random.default_rng(12)
    for count in (1, 2, 5, 11):
        estimates = []
        for _ in range(count):
            root = rng.normal(0, 30, (4, 4))
            estimates.append(Estimate(4.0, rng.normal(0, 1e3, 4), root @ root.T))
        fused = mean_estimate(4.0, estimates)
        np.testing.assert_array_equal(fused.position_m, np.mean([e.position_m for e in estimates], axis=0))
        np.testing.assert_array_equal(
            fused.covariance[:2, :2], sum(e.covariance[:2, :2] for e in estimates) / len(estimates)
        )
        assert np.isnan(fused.state[2:]).all() and np.isnan(fused.covariance[2:]).all()


def test_the_assumed_dfs_std_adds_a_reported_std_in_variance_and_falls_back_to_the_state_s():
    """Reported stds add to the sensed state's in variance (an independent hypot); unreported rows get the state's."""
    noise = NoiseSpec()
    nlos = np.array([False, True, False, True, False])
    reported = np.array([0.3, np.nan, np.inf, 2.0, np.nan])
    model = np.array([noise.nlos_sigma_hz if n else noise.los_sigma_hz for n in nlos])
    expected = [np.sqrt(0.3**2 + model[0] ** 2), model[1], model[2], np.sqrt(4.0 + model[3] ** 2), model[4]]
    np.testing.assert_allclose(doppler_sigma_hz(reported, nlos, noise), expected, rtol=1e-15)
    np.testing.assert_array_equal(doppler_sigma_hz(np.full(5, np.nan), nlos, noise), model)
    assert doppler_sigma_hz(np.zeros(0), np.zeros(0, bool), noise).shape == (0,)


def test_a_stand_in_reference_far_off_does_not_hold_the_los_level_once_the_fused_estimate_comes():
    """A start fit km off with a small std feeds values many dB high into the level ring; once the fused estimate
    has normalised `reference_rank` values, the LOS level is theirs (the t05-poor-3uav variant, docs/graph.md)."""
    rng = np.random.default_rng(8)
    sensor = PowerSensor(SensingSpec())
    altitude = 1.5
    # 8 km off with a 500 m std: about 0.5 dB of normalised-power std, so its values count as confident.
    far = np.diag([500.0**2, 500.0**2, np.nan, np.nan])
    for epoch in range(40):
        positions = np.column_stack([uav_ranges(epoch), np.zeros(4), np.full(4, 300.0)])
        true = np.linalg.norm(positions - [0, 0, altitude], axis=1)
        stand_in = EmitterReference(float(epoch), np.array([-8000.0, 0, np.nan, np.nan]), far, altitude, fused=False)
        sensor.observe(float(epoch), UAVS, power_at(true, EXCESS_DB, rng.normal(0, 2, 4)), positions, stand_in)
    assert sensor.los_level_db > LEVEL_DB + 6.0  # the stand-in's level: A's and B's ranges over-estimated
    judged = []
    for epoch in range(40, 60):
        positions = np.column_stack([uav_ranges(epoch), np.zeros(4), np.full(4, 300.0)])
        true = np.linalg.norm(positions - [0, 0, altitude], axis=1)
        good = EmitterReference(float(epoch), np.zeros(4), np.diag([25.0, 25.0, 0.01, 0.01]), altitude)
        judged.append(
            sensor.observe(float(epoch), UAVS, power_at(true, EXCESS_DB, rng.normal(0, 2, 4)), positions, good)
        )
    assert abs(sensor.los_level_db - LEVEL_DB) < 3.0
    np.testing.assert_array_equal(np.array(judged[2:]), np.tile(EXPECTED, (18, 1)))
