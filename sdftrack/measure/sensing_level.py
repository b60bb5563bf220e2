"""The LOS level of the range-normalised powers and the NLOS threshold below it (:mod:`sdftrack.measure.sensing`).

A fixed-size ring of the last ``level_memory`` smoothed confident values: memory stays flat however long the log.
The LOS level is the median of its upper cluster; the threshold is the emptiest point of its density between the
LOS/OLOS and the NLOS cluster.

Each value remembers whether it was normalised with the fused estimate's range or with a stand-in's (a start fit,
the windowed fixes' mean). A stand-in whose model does not hold can be kilometres off with a std of a few hundred
metres: its values, confident by that std, sit many dB high, and the k-th largest (``reference_rank``) would hold
the LOS level there for as long as they stay in the ring (``level_memory``), every LOS row after judged NLOS (the
t05-poor-3uav variant, docs/graph.md "Session 12"). So once ``reference_rank`` fused values are in, the level is
the upper cluster of those alone; the threshold's valley is still searched over every value below it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sdftrack.scenario.schema import SensingSpec

#: Grid step of the threshold search [dB]: a tenth of the kernel width, finer than matters.
VALLEY_STEP_DB = 0.25
#: Densities within this of the least count as equally empty [values]: a hundredth of one value's kernel peak.
VALLEY_TIE = 0.01


def _array_median(values: NDArray[np.float64]) -> float:
    """:func:`numpy.median` of a 1-d array without NaN, without its overhead (the same number)."""
    half = len(values) // 2
    if len(values) % 2:
        return float(np.partition(values, half)[half])
    middle = np.partition(values, [half - 1, half])
    return float((middle[half - 1] + middle[half]) / 2)


class LevelRing:
    """The last ``level_memory`` smoothed levels (a fixed-size ring) and the LOS level and threshold they show."""

    def __init__(self, spec: SensingSpec) -> None:
        self._spec = spec
        self._values = np.full(spec.level_memory, np.nan)
        self._fused = np.zeros(spec.level_memory, dtype=bool)  # normalised with the fused estimate's range
        self._next = 0
        self._count = 0
        deepest = max(spec.nlos_search_db, spec.margin_db)
        self._drops = np.arange(spec.min_margin_db, deepest + 1e-9, VALLEY_STEP_DB)
        self._work = np.empty(len(self._drops) * spec.level_memory)  # the density's terms, reused

    def __len__(self) -> int:
        return len(self._values)

    def add(self, values: NDArray[np.float64], fused: bool = True) -> None:
        """Write ``values`` over the oldest ones, in order (of more than the ring holds, the last ones stay);
        ``fused``: whether they were normalised with the fused estimate's range (else a stand-in's)."""
        size, count = len(self._values), len(values)
        if not count:
            return
        if count > size:
            values, self._next, count = values[count - size :], (self._next + count - size) % size, size
        slots = (self._next + np.arange(count)) % size
        self._values[slots] = values
        self._fused[slots] = fused
        self._next = (self._next + count) % size
        self._count = min(self._count + count, size)

    def level_and_drop(self) -> tuple[float, float] | None:
        """The LOS level [dB] and the threshold's drop below it [dB]; None while the ring holds no lower cluster."""
        spec = self._spec
        if not self._count:
            return None
        history = self._values[: self._count] if self._count < len(self._values) else self._values
        fused = history[self._fused[: len(history)]]
        # The fused estimate's values alone, once there are enough of them (module docstring).
        upper = fused if len(fused) >= spec.reference_rank else history
        # The k-th largest value: the LOS cluster is found as soon as k LOS powers were shared,
        # however many NLOS ones came before, and a single lucky fade-free value does not set it.
        rank = min(spec.reference_rank, len(upper))
        top = float(np.partition(upper, len(upper) - rank)[len(upper) - rank])
        # The median of the upper cluster (within the least margin of it, so that an NLOS cluster only
        # that margin down does not drag it), robust to the tail of lucky values.
        level = _array_median(upper[upper >= top - spec.min_margin_db])
        # Only a ring that spans more than the least margin can hold a cluster below the LOS one; otherwise
        # (all LOS, or all NLOS in a long spell) the level found last stands.
        if level - float(history.min()) <= spec.min_margin_db:
            return None
        return level, self._valley(history, level)

    def _valley(self, history: NDArray[np.float64], level: float) -> float:
        """The drop below the LOS level at the emptiest point between the LOS/OLOS and the NLOS cluster [dB].

        The ring's density (a Gaussian kernel of ``valley_bandwidth_db``) is searched for the NLOS
        cluster's mode between ``min_margin_db`` and ``nlos_search_db`` below the level: its
        densest point there, if that is a peak (denser than the search's shallow end, so not
        merely the LOS/OLOS cluster's tail). The threshold is then the emptiest point between
        ``min_margin_db`` and that mode, capped at ``margin_db``: it lies between the two
        clusters whatever the NLOS margin, where an emptiest point searched over a fixed band
        can land beyond a shallow NLOS cluster (a 10 dB margin against a band of 7-12 dB).
        Without such a peak, the emptiest point between ``min_margin_db`` and ``margin_db``.
        Of a flat empty stretch, its middle.
        """
        spec, drops = self._spec, self._drops
        if len(drops) < 2:
            return spec.margin_db
        # exp(-z^2 / 2) of z = (level - drop - value) / bandwidth, in place in one reused buffer.
        z = self._work[: len(drops) * len(history)].reshape(len(drops), len(history))
        np.subtract.outer(level - drops, history, out=z)
        z /= spec.valley_bandwidth_db
        np.square(z, out=z)
        z *= -0.5
        density = np.exp(z, out=z).sum(axis=1)
        mode = int(np.argmax(density))
        if mode > 0 and density[mode] > density[0] + VALLEY_TIE:
            end = min(mode, int(np.searchsorted(drops, spec.margin_db + 1e-9)) - 1)
        else:
            end = int(np.searchsorted(drops, spec.margin_db + 1e-9)) - 1
        if end < 1:
            return float(drops[max(end, 0)])
        band = density[: end + 1]
        emptiest = np.flatnonzero(band <= band.min() + VALLEY_TIE)
        return float(drops[emptiest[len(emptiest) // 2]])
