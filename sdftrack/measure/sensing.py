"""Spectrum sensing shared by the UAVs: which paths are LOS/OLOS and which NLOS, from received power.

The cue needs no known transmit power. In free space the received power falls
as 20 log10(range), so the range-normalised power ``q = P + 20 log10(r)``
(r predicted from the current position estimate) sits in one upper cluster for
every UAV in LOS/OLOS, whatever its distance; an NLOS path loses tens of dB
more. The LOS level is the median of the upper cluster (the values within the
margin of the k-th largest) of all the normalised powers the UAVs have
shared so far; a UAV whose (median-smoothed) ``q`` falls more than
``margin_db`` below it is judged NLOS, with ``hysteresis_db`` around the
threshold. Until the history has spread over more than the margin, no LOS
cluster has been seen and every UAV is judged LOS/OLOS: the LOS-weighted mean
is then the arithmetic mean, which is the founding paper's rule for the
all-NLOS case.
"""

from __future__ import annotations

import statistics
from collections import defaultdict, deque

import numpy as np
from numpy.typing import NDArray

from sdftrack.scenario.schema import SensingSpec
from sdftrack.types import PROPAGATION_UNKNOWN, Propagation

#: Range assumed before any position estimate exists [m]; only shifts q by a constant.
DEFAULT_RANGE_M = 2000.0


def normalised_power_db(power_dbm: NDArray[np.float64], range_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Range-normalised received power ``P + 20 log10(r)`` [dB(mW m^2)]."""
    return power_dbm + 20 * np.log10(np.maximum(range_m, 1.0))


class PowerSensor:
    """Causal LOS/NLOS judgement per UAV from the received powers all UAVs share."""

    def __init__(self, spec: SensingSpec) -> None:
        self._spec = spec
        self._recent: dict[str, deque[float]] = defaultdict(lambda: deque(maxlen=spec.smoothing))
        # Every smoothed level shared so far; a growing buffer, not a list, because each epoch reads it all.
        self._history = np.empty(1024)
        self._history_count = 0
        self._state: dict[str, int] = {}

    def update(
        self, uav: NDArray[np.str_], power_dbm: NDArray[np.float64], range_m: NDArray[np.float64] | None
    ) -> NDArray[np.int64]:
        """Judge one epoch's rows; ``range_m`` predicted per row (None: no estimate yet).

        Returns the sensed :class:`~sdftrack.types.Propagation` per row
        (``OLOS`` is reported as ``LOS``: power cannot tell them apart), or
        ``-1`` where the row has no power.
        """
        spec = self._spec
        ranges = np.full(len(uav), DEFAULT_RANGE_M) if range_m is None else np.asarray(range_m, float)
        level = normalised_power_db(np.asarray(power_dbm, float), ranges)
        smoothed = np.full(len(uav), np.nan)
        for i, (name, value) in enumerate(zip(uav, level, strict=True)):
            if np.isfinite(value):
                self._recent[str(name)].append(float(value))
                smoothed[i] = statistics.median(self._recent[str(name)])
        self._append_history(smoothed[np.isfinite(smoothed)])
        states = np.full(len(uav), PROPAGATION_UNKNOWN, dtype=np.int64)
        if not self._history_count:
            return states
        history = self._history[: self._history_count]
        # The k-th largest value: the LOS cluster is found as soon as k LOS powers were shared,
        # however many NLOS ones came before, and a single lucky fade-free value does not set it.
        rank = min(spec.reference_rank, len(history))
        top = float(np.partition(history, len(history) - rank)[len(history) - rank])
        # The LOS level is the median of the upper cluster, robust to the tail of lucky values.
        los_level = float(np.median(history[history >= top - spec.margin_db]))
        calibrated = los_level - float(history.min()) > spec.margin_db
        for i, name in enumerate(map(str, uav)):
            if not np.isfinite(smoothed[i]):
                continue
            if not calibrated:
                states[i] = Propagation.LOS
                continue
            previous = self._state.get(name, Propagation.LOS)
            shift = spec.hysteresis_db / 2 if previous == Propagation.LOS else -spec.hysteresis_db / 2
            states[i] = Propagation.NLOS if smoothed[i] < los_level - spec.margin_db - shift else Propagation.LOS
            self._state[name] = int(states[i])
        return states

    def _append_history(self, values: NDArray[np.float64]) -> None:
        end = self._history_count + len(values)
        if end > len(self._history):
            grown = np.empty(max(2 * len(self._history), end))
            grown[: self._history_count] = self._history[: self._history_count]
            self._history = grown
        self._history[self._history_count : end] = values
        self._history_count = end
