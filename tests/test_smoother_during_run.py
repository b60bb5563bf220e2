"""The smoother's blocks solved during the run (``smoother_blocks_during_run``): the same blocks as at the end of the
run, and the records no later block reads dropped as the run goes."""

from __future__ import annotations

import numpy as np
from test_graph import context_of, epoch_inputs, los_scenario_dict

from sdftrack.estimate.graph import GraphFusion
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.simulate.run import simulate

DURATION_S = 240
BLOCK_S, OVERLAP_S = 60.0, 20.0


def _scenario(during_run: bool, error_model: str = "fixed", block_s: float = BLOCK_S):
    graph = {
        "smoother_block_s": block_s,
        "smoother_block_overlap_s": OVERLAP_S,
        "smoother_blocks_during_run": during_run,
        "error_model": error_model,
    }
    scenario_dict = los_scenario_dict(n_uav=4, duration_s=DURATION_S, estimation={"graph": graph})
    # Two NLOS spells (biases, look-backs) across the blocks' ends.
    scenario_dict["uavs"][0]["schedule"] = [
        {"state": "LOS", "until_s": 50},
        {"state": "NLOS", "until_s": 75},
        {"state": "LOS", "until_s": DURATION_S},
    ]
    scenario_dict["uavs"][2]["schedule"] = [
        {"state": "LOS", "until_s": 150},
        {"state": "NLOS", "until_s": 185},
        {"state": "LOS", "until_s": DURATION_S},
    ]
    return scenario_from_dict(scenario_dict)


def _run(during_run: bool, error_model: str = "fixed", block_s: float = BLOCK_S):
    scenario = _scenario(during_run, error_model, block_s)
    fusion = GraphFusion(context_of(scenario))
    retained = []
    for epoch in epoch_inputs(simulate(scenario, 0)):
        fusion.step(epoch)
        retained.append(fusion.retained_records)
    return fusion, fusion.finish()["smoother"], retained


def test_blocks_solved_during_the_run_are_those_solved_at_its_end():
    # With the fixed error model a block's factors are the same whenever it is solved: so are its estimates.
    _, during, _ = _run(True)
    _, at_end, _ = _run(False)
    np.testing.assert_array_equal(during.time_s, at_end.time_s)
    np.testing.assert_array_equal(during.state, at_end.state)
    np.testing.assert_array_equal(during.covariance, at_end.covariance)
    np.testing.assert_array_equal(during.carrier_offset_hz, at_end.carrier_offset_hz)


def test_a_record_within_one_block_is_solved_whole_at_the_end_either_way():
    _, during, _ = _run(True, "adaptive", block_s=DURATION_S + 1.0)
    _, at_end, _ = _run(False, "adaptive", block_s=DURATION_S + 1.0)
    np.testing.assert_array_equal(during.state, at_end.state)
    np.testing.assert_array_equal(during.covariance, at_end.covariance)


def test_the_learned_error_model_moves_blocks_solved_during_the_run_by_a_fraction_of_their_std():
    # A block solved during the run uses the error model as learned by then, not by the run's end.
    _, during, _ = _run(True, "adaptive")
    _, at_end, _ = _run(False, "adaptive")
    np.testing.assert_array_equal(during.time_s, at_end.time_s)
    std = np.sqrt(np.einsum("kii->ki", at_end.covariance[:, :2, :2]))
    moved = np.abs(during.state[:, :2] - at_end.state[:, :2]) / std
    assert moved.max() < 0.5
    assert not np.array_equal(during.state, at_end.state)  # the error model moved between the blocks' solves


def test_records_no_later_block_reads_are_dropped_during_the_run():
    fusion, _, retained = _run(True)
    _, _, kept_whole = _run(False)
    # At the end: every epoch and online estimate held with the blocks at the end, at most about a block's with
    # the blocks during the run (records and online estimates from the current block's start).
    assert kept_whole[-1] > 1.8 * DURATION_S
    assert max(retained) <= 2 * (BLOCK_S + 40)
    assert retained[-1] < kept_whole[-1] / 2
    # After finish(), the book holds the epoch records from one before the last block's start on.
    assert len(fusion.book.records) <= BLOCK_S + 1
    assert fusion.book.records[0].time_s > DURATION_S - BLOCK_S - 1
