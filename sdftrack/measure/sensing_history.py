"""The rows power sensing keeps for smoothing and re-judging: every UAV's in one set of column arrays.

Each field is a ``(UAVs, capacity)`` array, a row of it per UAV (in the order the UAVs were
first heard) and that UAV's rows oldest first along it. So the rows of every UAV that could be
judged again are picked with a few array operations, whatever the number of UAVs, and their
ranges come from one call (:meth:`~sdftrack.measure.sensing.EmitterReference.ranges`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sdftrack.types import PROPAGATION_UNKNOWN

#: Rows of room per UAV to start with [-] (doubled when one UAV's rows fill it).
INITIAL_CAPACITY = 64
_FIELDS = (
    "time_s",
    "power_dbm",
    "position_m",
    "located",
    "level_db",
    "level_std_db",
    "state",
    "counted",
    "doppler_llr",
)


class RowHistory:
    """Every UAV's recent rows: raw power, where the UAV was (if known), level, its std, verdict, DFS evidence.

    UAV ``u``'s live rows are the columns ``start[u]`` to ``stop[u] - 1`` of its row of each
    field; ``counted`` marks a row whose smoothed level is in the level ring. Dropping the
    oldest rows moves ``start[u]``; a UAV's rows are moved to the front when they reach the end.
    """

    def __init__(self, capacity: int = INITIAL_CAPACITY) -> None:
        self.index: dict[str, int] = {}  # UAV id -> its row, in the order first heard
        self.start: list[int] = []
        self.stop: list[int] = []
        self.time_s = np.zeros((0, capacity))
        self.power_dbm = np.zeros((0, capacity))
        self.position_m = np.zeros((0, capacity, 3))
        self.located = np.zeros((0, capacity), dtype=bool)
        self.level_db = np.zeros((0, capacity))
        self.level_std_db = np.zeros((0, capacity))
        self.state = np.full((0, capacity), PROPAGATION_UNKNOWN, dtype=np.int64)
        self.counted = np.zeros((0, capacity), dtype=bool)
        self.doppler_llr = np.zeros((0, capacity))  # NLOS-over-LOS log-likelihood ratio of its DFS (NaN: none)

    @property
    def capacity(self) -> int:
        return self.time_s.shape[1]

    @property
    def names(self) -> list[str]:
        """The UAV ids, in the order of their rows."""
        return list(self.index)

    @property
    def retained(self) -> int:
        """Rows held now, over all UAVs [-]."""
        return sum(self.stop) - sum(self.start)

    def row_of(self, name: str) -> int:
        """The row of UAV ``name``, made on its first call."""
        u = self.index.get(name)
        if u is None:
            u = self.index[name] = len(self.start)
            self.start.append(0)
            self.stop.append(0)
            for field in _FIELDS:
                column = getattr(self, field)
                setattr(self, field, np.concatenate([column, np.zeros((1, *column.shape[1:]), column.dtype)]))
        return u

    def latest_time(self) -> float | None:
        """The time of the newest row of any UAV [s] (None: no rows)."""
        times = [self.time_s[u, stop - 1] for u, stop in enumerate(self.stop) if stop > self.start[u]]
        return float(max(times)) if times else None

    def append(
        self,
        u: int,
        time_s: float,
        power_dbm: float,
        position_m,
        level_db: float,
        level_std_db: float,
        doppler_llr: float = float("nan"),
    ) -> int:
        """Add a row (not judged, not counted) after UAV ``u``'s newest; returns its column.

        ``doppler_llr`` is its DFS's NLOS-over-LOS log-likelihood ratio (NaN: no fused prediction).
        """
        if self.stop[u] == self.capacity:
            self._make_room(u)
        k = self.stop[u]
        self.time_s[u, k], self.power_dbm[u, k] = time_s, power_dbm
        self.level_db[u, k], self.level_std_db[u, k] = level_db, level_std_db
        self.located[u, k] = position_m is not None
        if position_m is not None:
            self.position_m[u, k] = position_m
        self.state[u, k], self.counted[u, k] = PROPAGATION_UNKNOWN, False
        self.doppler_llr[u, k] = doppler_llr
        self.stop[u] = k + 1
        return k

    def trim(self, u: int, time_s: float, keep: int, window_s: float) -> None:
        """Drop UAV ``u``'s oldest rows more than ``window_s`` before ``time_s``, keeping at least ``keep``."""
        start, stop = self.start[u], self.stop[u]
        while stop - start > keep and time_s - self.time_s[u, start] > window_s:
            start += 1
        self.start[u] = start

    def live(self) -> NDArray[np.bool_]:
        """Which cells of the ``(UAVs, capacity)`` fields hold a live row."""
        column = np.arange(self.capacity)
        return (column >= np.array(self.start)[:, None]) & (column < np.array(self.stop)[:, None])

    def _make_room(self, u: int) -> None:
        """Move UAV ``u``'s rows to the front, and double every UAV's room when they fill it."""
        start, stop = self.start[u], self.stop[u]
        if start == 0:
            for field in _FIELDS:
                column = getattr(self, field)
                setattr(self, field, np.concatenate([column, np.zeros_like(column)], axis=1))
            return
        for field in _FIELDS:
            column = getattr(self, field)
            column[u, : stop - start] = column[u, start:stop].copy()
        self.start[u], self.stop[u] = 0, stop - start
