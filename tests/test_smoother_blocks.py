"""The batch smoother in blocks: a record longer than ``smoother_block_s`` is solved one overlapping block at a
time, each system no larger than one block's, with estimates that agree with the whole-record solve."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError
from test_graph import context_of, epoch_inputs, los_scenario_dict

import sdftrack.estimate.graph.batch as batch_module
from sdftrack.estimate.graph import GraphFusion
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.scenario.schema import GraphSpec
from sdftrack.simulate.run import simulate

DURATION_S = 200
N_UAV = 4


def _smoothed(block_s: float, overlap_s: float, monkeypatch=None, sizes=None):
    graph = {"smoother_block_s": block_s, "smoother_block_overlap_s": overlap_s}
    scenario = scenario_from_dict(los_scenario_dict(n_uav=N_UAV, duration_s=DURATION_S, estimation={"graph": graph}))
    simulation = simulate(scenario, 0)
    if monkeypatch is not None:
        original = batch_module.BatchProblem.__init__

        def counted(self, base, rows, *args, **kwargs):
            sizes.append(len(rows))
            original(self, base, rows, *args, **kwargs)

        monkeypatch.setattr(batch_module.BatchProblem, "__init__", counted)
    fusion = GraphFusion(context_of(scenario))
    for epoch in epoch_inputs(simulation):
        fusion.step(epoch)
    return simulation, fusion.finish()["smoother"]


def test_a_long_record_is_smoothed_block_by_block_as_the_whole_record_is(monkeypatch):
    sizes: list[int] = []
    simulation, blocked = _smoothed(60.0, 20.0, monkeypatch, sizes)
    # Each system holds at most one block's rows (61 epochs of 4 UAVs): 5 blocks.
    assert len(sizes) >= 5 and max(sizes) <= 61 * N_UAV
    monkeypatch.undo()
    _, whole = _smoothed(1e9, 20.0)
    np.testing.assert_array_equal(blocked.time_s, whole.time_s)  # every epoch once, in order
    assert not np.array_equal(blocked.state, whole.state)  # other systems, so not equal to the bit
    # A block sees less data than the whole record: never a smaller position variance, and the two estimates
    # apart by what that data is worth (within 3 stds of the block's own).
    blocked_var = np.einsum("kii->ki", blocked.covariance[:, :2, :2])
    whole_var = np.einsum("kii->ki", whole.covariance[:, :2, :2])
    assert np.all(blocked_var > 0.95 * whole_var)
    assert np.all(np.abs(blocked.state[:, :2] - whole.state[:, :2]) < 3.0 * np.sqrt(blocked_var))
    # Both consistent with the truth: mean position NEES near its 2 degrees of freedom.
    truth = simulation.truth.emitter_position_m[np.searchsorted(simulation.truth.time_s, blocked.time_s), :2]
    for track in (blocked, whole):
        error = track.state[:, :2] - truth
        nees = np.einsum("ki,kij,kj->k", error, np.linalg.inv(track.covariance[:, :2, :2]), error)
        assert 0.5 < nees.mean() < 4.0


def test_a_record_within_one_block_is_the_whole_record_solve():
    _, within = _smoothed(DURATION_S + 1.0, 20.0)
    _, whole = _smoothed(1e9, 20.0)
    np.testing.assert_array_equal(within.state, whole.state)
    np.testing.assert_array_equal(within.covariance, whole.covariance)


def test_the_overlap_must_be_shorter_than_the_block():
    with pytest.raises(ValidationError, match="smoother_block_overlap_s must be below smoother_block_s"):
        GraphSpec(smoother_block_s=100.0, smoother_block_overlap_s=100.0)
