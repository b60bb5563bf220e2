"""The online estimates the batch smoother starts from, kept compact: columns of arrays by epoch index."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from sdftrack.estimate.graph.archive import _BLOCK, _Column


class EstimateColumns:
    """Estimates by epoch index, kept as columns (the online estimates the batch smoother starts from).

    Indices are added in increasing order; each reads back as the :class:`~sdftrack.types.Estimate` stored
    (the last few are held as they are until a block of them is packed into the columns).
    """

    def __init__(self) -> None:
        self._index = _Column(np.int64)
        self._time_s = _Column(np.float64)
        self._state = _Column(np.float64, (4,))
        self._covariance = _Column(np.float64, (4, 4))
        self._offset = _Column(np.float64, (2,))  # carrier offset and its std [Hz]
        self._pending: list[tuple[int, object]] = []

    def __len__(self) -> int:
        return self._index.size + len(self._pending)

    def _last_index(self) -> int | None:
        if self._pending:
            return self._pending[-1][0]
        return int(self._index[self._index.size - 1]) if self._index.size else None

    def __setitem__(self, index: int, estimate) -> None:
        last = self._last_index()
        if last is not None and index <= last:
            raise ValueError(f"estimates are added in epoch order: {index} after {last}")
        self._pending.append((index, estimate))
        if len(self._pending) >= _BLOCK:
            self._pack()

    def _pack(self) -> None:
        pending, self._pending = self._pending, []
        if not pending:
            return
        self._index.extend([index for index, _ in pending])
        self._time_s.extend([e.time_s for _, e in pending])
        self._state.extend(np.array([e.state for _, e in pending], float))
        self._covariance.extend(np.array([e.covariance for _, e in pending], float))
        self._offset.extend([(e.carrier_offset_hz, e.carrier_offset_std_hz) for _, e in pending])

    def _estimate(self, position: int):
        from sdftrack.types import Estimate

        offset, offset_std = self._offset[position]
        return Estimate(
            float(self._time_s[position]),
            self._state[position].copy(),
            self._covariance[position].copy(),
            float(offset),
            float(offset_std),
        )

    def get(self, index: int):
        """The estimate of epoch ``index``, or None."""
        self._pack()
        indices = self._index[:]
        position = int(np.searchsorted(indices, index))
        if position < len(indices) and indices[position] == index:
            return self._estimate(position)
        return None

    def items(self) -> Iterator:
        """``(epoch index, Estimate)`` in epoch order."""
        self._pack()
        for position in range(len(self)):
            yield int(self._index[position]), self._estimate(position)

    def drop_before(self, index: int) -> None:
        """Drop the estimates of the epochs before ``index``."""
        self._pack()
        count = int(np.searchsorted(self._index[:], index, side="left"))
        if count:
            for column in (self._index, self._time_s, self._state, self._covariance, self._offset):
                column.drop_front(count)

    def clear(self) -> None:
        self.__init__()
