"""The compact whole record: archived epoch records read back equal, and the smoother is unchanged by it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_graph import context_of, epoch_inputs, los_scenario_dict

import sdftrack.estimate.graph.archive as archive_module
from sdftrack.estimate.base import EpochInput, TrackingContext
from sdftrack.estimate.graph import (
    EpochRecord,
    EstimateColumns,
    FactorBook,
    GraphFusion,
    RecordArchive,
    RowAssignment,
    bias_key,
)
from sdftrack.measure.sensing import Rejudgement
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.scenario.schema import EstimationSpec, GraphSpec
from sdftrack.simulate.run import simulate
from sdftrack.types import Estimate, MeasurementSet, Propagation

CARRIER_HZ = 900e6
ALTITUDE_M = 1.5
N, LOS = Propagation.NLOS, Propagation.LOS


def _epoch(time_s, states, uavs=("U1", "U2", "U3"), rejudged=()):
    n = len(uavs)
    rng = np.random.default_rng(int(time_s * 10))
    rows = MeasurementSet(
        np.full(n, time_s), np.array(uavs), rng.normal(0, 1000, (n, 3)), rng.normal(0, 20, (n, 3)),
        rng.normal(0, 30, n), np.full(n, 0.3), np.full(n, np.nan),
    )  # fmt: skip
    sigma = np.where(np.array(states) == N, 5.0, 0.4)
    return EpochInput(time_s, rows, np.array(states), sigma, {}, rejudged)


def _book(**graph) -> FactorBook:
    spec = EstimationSpec(carrier_offset_sigma_hz=50.0, carrier_offset_walk_hz_per_sqrt_s=0.1, graph=GraphSpec(**graph))
    return FactorBook(TrackingContext(CARRIER_HZ, ALTITUDE_M, 1.0, spec))


def _same_factor(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return type(a) is type(b) and a.equals(b, 1e-15) and list(a.keys()) == list(b.keys())


def assert_same_record(read, original) -> None:
    """Every field of an archived record read back equals the record as made."""
    assert (read.index, read.state_key, read.time_s, read.offset_key, read.drift_key) == (
        original.index, original.state_key, original.time_s, original.offset_key, original.drift_key,
    )  # fmt: skip
    for name in ("uav_position_m", "uav_velocity_mps", "doppler_hz", "row_state"):
        np.testing.assert_array_equal(getattr(read.rows, name), getattr(original.rows, name))
    assert read.rows.state_keys == original.rows.state_keys
    assert read.rows.carrier_hz == original.rows.carrier_hz
    assert read.rows.emitter_altitude_m == original.rows.emitter_altitude_m
    np.testing.assert_array_equal(read.arrival.sigma_hz, original.arrival.sigma_hz)
    np.testing.assert_array_equal(read.arrival.biased, original.arrival.biased)
    assert read.arrival.additive_keys == original.arrival.additive_keys
    assert read.uav.tolist() == original.uav.tolist()
    assert _same_factor(read.motion, original.motion)
    assert _same_factor(read.offset_link, original.offset_link)
    assert len(read.bias_factors) == len(original.bias_factors)
    assert all(_same_factor(a, b) for a, b in zip(read.bias_factors, original.bias_factors, strict=True))
    assert read.new_keys == original.new_keys
    assert read.stamp_keys == original.stamp_keys
    assert read.bias_previous == original.bias_previous
    assert read.bias_links == original.bias_links
    np.testing.assert_array_equal(read.los_sigma_hz, original.los_sigma_hz)
    np.testing.assert_array_equal(read.scaled, original.scaled)


def _assert_first_at_or_after_is_searchsorted(archive):
    """The first archived record at or after a time is where ``searchsorted`` puts it among the times."""
    times = archive.times_s
    for time_s in [-1.0, *times.tolist(), *(times + 0.25).tolist(), float(times[-1]) + 5.0, np.nan]:
        assert archive.first_at_or_after(time_s) == int(np.searchsorted(times, time_s, side="left")), time_s


@pytest.mark.parametrize("drift_sigma", [0.1, 0.0], ids=["offset-and-drift", "offset-walk"])
def test_archived_records_read_back_as_made(drift_sigma):
    """Offset (with its drift rate, or a walk alone), NLOS stretches in random-walk blocks, the look-back and
    re-judged rows: all read back equal."""
    book = _book(
        nlos_bias_walk_hz_per_sqrt_s=1.0, nlos_bias_block_s=3.0, nlos_lookback_s=2.0,
        carrier_drift_sigma_hz_per_s=drift_sigma,
    )  # fmt: skip
    pattern = [(LOS, LOS, N)] * 3 + [(N, LOS, N)] * 5 + [(LOS, N, LOS)] * 4 + [(LOS, LOS, LOS)] * 3
    made = []
    for t, states in enumerate(pattern):
        rejudged = (Rejudgement(t - 1.5, "U3", LOS, N),) if t == 13 else ()
        made.append(book.add(_epoch(t + 0.5, states, rejudged=rejudged)))
    assert any(r.bias_factors for r in made) and any(r.bias_links for r in made)
    assert all((r.drift_key is not None) == (drift_sigma > 0) for r in made)
    assert any(r.bias_previous for r in made) and book.events
    before = [book.assignment(r) for r in made]
    book.archive_before(made[-2].time_s + 0.1)
    assert book.records[3] is made[3]  # archived, not yet packed into the columns
    _assert_first_at_or_after_is_searchsorted(book.records.archive)
    book.records.archive.pack()
    assert book.records[3] is not made[3]
    _assert_first_at_or_after_is_searchsorted(book.records.archive)
    assert len(book.records.archive) == len(made) - 1 and len(book.records.live) == 1
    assert len(book.records) == len(made)
    for position, original in enumerate(made):
        assert_same_record(book.records[position], original)
        assignment = book.assignment(book.records[position])
        assert assignment.additive_keys == before[position].additive_keys
        np.testing.assert_array_equal(assignment.sigma_hz, before[position].sigma_hz)
    assert [r.index for r in book.records] == list(range(len(made)))
    assert [r.index for r in reversed(book.records)] == list(range(len(made)))[::-1]
    assert [r.index for r in book.records.from_time(4.0)] == list(range(4, len(made)))
    assert book.records[-1] is made[-1]  # the newest stays the object
    assert book.records.archive.nbytes > 0


def test_a_book_with_an_archive_goes_on_as_without():
    """Records added after others were archived (look-back, re-judged rows into the archive) are the same."""
    plain, archived = _book(nlos_lookback_s=3.0), _book(nlos_lookback_s=3.0)
    pattern = [(LOS, LOS, LOS)] * 6 + [(N, LOS, LOS)] * 3 + [(LOS, LOS, N)] * 3
    for t, states in enumerate(pattern):
        # Re-judged rows 5 s back: into the archived records of the second book.
        rejudged = (Rejudgement(t - 4.5, "U2", LOS, N),) if t == 10 else ()
        a = plain.add(_epoch(t + 0.5, states, rejudged=rejudged))
        b = archived.add(_epoch(t + 0.5, states, rejudged=rejudged))
        archived.archive_before(t + 0.5 - 1.0)
        archived.records.archive.pack()
        assert_same_record(b, a)
        assert [r.index for r in archived.pop_revised()] == [r.index for r in plain.pop_revised()]
    assert len(archived.records.archive) > 5
    for a, b in zip(plain.records, archived.records, strict=True):
        assert_same_record(b, a)
        assert plain.assignment(a).additive_keys == archived.assignment(b).additive_keys
    # U2's re-judged row: a new bias (b4) after the two stretches' (b0, b2) and their look-back biases (b1, b3).
    assert archived.assignment(archived.records[5]).additive_keys[1] == (plain.records[5].offset_key, bias_key(4))


def test_the_archive_takes_epochs_in_order_only():
    book = _book()
    records = [book.add(_epoch(t + 0.5, (LOS, LOS, LOS))) for t in range(3)]
    archive = RecordArchive(book.context, EpochRecord, RowAssignment)
    with pytest.raises(ValueError, match="cannot append epoch 1"):
        archive.append(records[1])
    archive.append(records[0])
    with pytest.raises(IndexError):
        archive.record(1)
    book.archive_before(10.0)
    with pytest.raises(ValueError, match="archived records cannot be dropped"):
        book.forget_before(10.0)


def test_the_archive_refuses_a_record_with_fields_it_does_not_keep():
    @dataclasses.dataclass(frozen=True)
    class Grown(EpochRecord):
        new_field: int = 0

    with pytest.raises(TypeError, match="new_field"):
        RecordArchive(_book().context, Grown, RowAssignment)


def test_estimate_columns_read_back_the_estimates():
    columns = EstimateColumns()
    rng = np.random.default_rng(1)
    made = {i: Estimate(i + 0.5, rng.normal(size=4), rng.normal(size=(4, 4)), rng.normal(), rng.random()) for i in
            (2, 3, 7)}  # fmt: skip
    for index, estimate in made.items():
        columns[index] = estimate
    assert len(columns) == 3 and columns.get(5) is None
    for (index, read), (expected_index, expected) in zip(columns.items(), made.items(), strict=True):
        assert index == expected_index
        assert read.time_s == expected.time_s and read.carrier_offset_hz == expected.carrier_offset_hz
        np.testing.assert_array_equal(read.state, expected.state)
        np.testing.assert_array_equal(read.covariance, expected.covariance)
        assert read.carrier_offset_std_hz == expected.carrier_offset_std_hz
    np.testing.assert_array_equal(columns.get(7).state, made[7].state)
    with pytest.raises(ValueError, match="epoch order"):
        columns[7] = made[7]


def test_the_smoother_is_the_same_with_the_record_archived(monkeypatch):
    monkeypatch.setattr(archive_module, "_BLOCK", 7)  # packed into the columns in blocks of 7 records
    scenario = scenario_from_dict(los_scenario_dict(duration_s=90))
    simulation = simulate(scenario, 0)
    context = context_of(scenario)
    inputs = epoch_inputs(simulation)

    def run():
        fusion = GraphFusion(context)
        online = [out["graph"].state for out in map(fusion.step, inputs) if "graph" in out]
        return fusion, np.array(online), fusion.finish()["smoother"]

    archived, online, smoothed = run()
    assert len(archived.book.records.archive) > 30
    monkeypatch.setattr(FactorBook, "archive_before", lambda self, time_s: None)
    plain, plain_online, plain_smoothed = run()
    assert len(plain.book.records.archive) == 0
    np.testing.assert_array_equal(online, plain_online)
    np.testing.assert_array_equal(smoothed.state, plain_smoothed.state)
    np.testing.assert_array_equal(smoothed.covariance, plain_smoothed.covariance)
    assert archived.retained_records == plain.retained_records
