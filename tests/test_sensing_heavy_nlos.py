"""Sensing where NLOS dominates and lies only 4 dB below OLOS (docs/suite.md, session 7)."""

from __future__ import annotations

import numpy as np
import pytest

from sdftrack.measure.doppler_evidence import DopplerPrediction
from sdftrack.measure.sensing import PowerSensor
from sdftrack.scenario.schema import SensingSpec
from sdftrack.types import Propagation

NLOS = int(Propagation.NLOS)
UAVS = np.array([f"U{i}" for i in range(8)])
#: Range-normalised LOS level of the test emitter [dB].
LEVEL_DB = 10.0


def judge_heavy_nlos_ring(
    epochs: int = 600, seed: int = 21, *, with_dfs: bool = False, evidence=None, los_std_hz=0.5, bias_std_hz=8.0
) -> tuple[float, float, float]:
    """Eight UAVs with exact ranges and 2 dB shadowing: two LOS, one LOS/OLOS in 30 s turns, five NLOS 10 dB down.

    ``with_dfs``: each row also has a DFS residual against the prediction, LOS/OLOS N(0, ``los_std_hz``²), NLOS a
    bias drawn per 30 s stretch from N(0, ``bias_std_hz``²) plus that noise, for the sensor's ``evidence``
    (tests/test_sensing_doppler.py). Returns the share of OLOS rows judged NLOS, the share of NLOS rows judged
    LOS and the threshold's drop [dB] (rows after the first 100 epochs).
    """
    rng = np.random.default_rng(seed)
    sensor = PowerSensor(SensingSpec(), evidence)
    olos_as_nlos = olos = nlos_as_los = nlos = 0
    bias = rng.normal(0.0, bias_std_hz, 8) if with_dfs else None
    for epoch in range(epochs):
        if with_dfs and epoch % 30 == 0:
            bias = rng.normal(0.0, bias_std_hz, 8)
        ranges = np.linspace(1200.0, 3400.0, 8) * (1 + 0.2 * np.sin(0.05 * epoch + np.arange(8)))
        excess = np.array([0.0, 0.0, 6.0 if (epoch // 30) % 2 else 0.0, 10.0, 10.0, 10.0, 10.0, 10.0])
        power = LEVEL_DB - 20 * np.log10(ranges) - excess + rng.normal(0.0, 2.0, 8)
        doppler = None
        if with_dfs:
            residual = rng.normal(0.0, los_std_hz, 8) + np.where(excess == 10.0, bias, 0.0)
            doppler = DopplerPrediction(residual, np.full(8, los_std_hz**2))
        states = sensor.update(UAVS, power, ranges, np.zeros(8), doppler)
        if epoch >= 100:
            is_olos, is_nlos = excess == 6.0, excess == 10.0
            olos += int(is_olos.sum())
            olos_as_nlos += int(np.sum(states[is_olos] == NLOS))
            nlos += int(is_nlos.sum())
            nlos_as_los += int(np.sum(states[is_nlos] != NLOS))
    return olos_as_nlos / olos, nlos_as_los / nlos, sensor.threshold_drop_db


def test_a_dominant_nlos_cluster_is_found_and_its_rows_judged_nlos():
    """With exact ranges the 10 dB NLOS cluster is found and nearly all of its rows are judged NLOS."""
    _, nlos_missed, drop = judge_heavy_nlos_ring()
    assert 7.0 <= drop < 10.0
    assert nlos_missed <= 0.05


@pytest.mark.xfail(
    strict=True,
    reason="the threshold sits at the search's shallow end (7.0 dB): the emptiest point between 7 dB and the NLOS "
    "mode of a density whose NLOS cluster (63 % of rows) outweighs a rare OLOS one (6 % of rows, 6 dB down) is "
    "the shallow end; 13 % of the OLOS rows are judged NLOS here, 42 % on the heavy-NLOS variant of t02 "
    "(docs/suite.md, session 7)",
)
def test_a_rare_olos_cluster_4_db_above_a_dominant_nlos_one_is_judged_los():
    """OLOS rows (LOS for the metrics) judged NLOS at most 5 %, with NLOS recall at least 95 %."""
    olos_as_nlos, nlos_missed, _ = judge_heavy_nlos_ring()
    assert olos_as_nlos <= 0.05
    assert nlos_missed <= 0.05


@pytest.mark.xfail(
    strict=True,
    reason="before a confident LOS level exists every row is judged as if its range were exact, against a "
    "provisional level that the noisiest values set (the upper cluster of values normalised with ±6 dB range "
    "errors sits several dB high): 36 % of the LOS rows are judged NLOS here; abstaining there instead costs the "
    "graph its start on tune scenario t03 (docs/suite.md, session 7)",
)
def test_uncertain_ranges_before_any_confident_level_do_not_make_false_alarms():
    """Three UAVs whose ranges err by up to ±6 dB, each with a std saying so (half the range): few false alarms."""
    rng = np.random.default_rng(5)
    uavs = np.array(["A", "B", "C"])
    sensor = PowerSensor(SensingSpec())
    false_alarms = los = 0
    for epoch in range(300):
        ranges = np.array([1000.0, 2000.0, 3000.0]) * (1 + 0.3 * np.sin(0.05 * epoch + np.arange(3)))
        nlos = np.array([False, (epoch // 40) % 3 == 0, False])
        power = LEVEL_DB - 20 * np.log10(ranges) - 20.0 * nlos + rng.normal(0.0, 2.0, 3)
        given = ranges * 10 ** (6.0 * np.sin(0.04 * epoch + np.array([0.0, 2.1, 4.2])) / 20)
        states = sensor.update(uavs, power, given, 0.5 * given)
        if epoch >= 60:
            los += int((~nlos).sum())
            false_alarms += int(np.sum(states[~nlos] == NLOS))
    assert false_alarms <= 0.05 * los
