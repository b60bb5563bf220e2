"""Records passed between the stages: measurements, truth, estimates and tracks.

Everything is in a local ENU frame: x east, y north, z up [m].
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray


class Propagation(IntEnum):
    """Propagation state of the emitter-UAV path."""

    LOS = 0
    OLOS = 1
    NLOS = 2

    @property
    def label(self) -> str:
        return self.name


#: Sensed state when no cue (no received power) is available.
PROPAGATION_UNKNOWN = -1


@dataclass(frozen=True)
class Measurement:
    """One DFS measurement by one UAV: one row of a measurement log.

    Attributes
    ----------
    time_s : float
        Centre of the DFS integration interval [s].
    uav : str
        Receiver id.
    position_m, velocity_mps : tuple of 3 floats
        UAV position [m] and velocity [m/s] as the UAV reports them (ENU).
    doppler_hz : float
        Measured received frequency minus the nominal carrier [Hz].
    power_dbm : float
        Received power in the emitter's channel [dBm]; NaN when not measured.
    doppler_sigma_hz : float
        Standard deviation the receiver reports for this DFS [Hz]; NaN when none.
    propagation_cue : int
        Propagation state from the receiver's own signal analysis, -1 when none.
    """

    time_s: float
    uav: str
    position_m: tuple[float, float, float]
    velocity_mps: tuple[float, float, float]
    doppler_hz: float
    power_dbm: float = float("nan")
    doppler_sigma_hz: float = float("nan")
    propagation_cue: int = PROPAGATION_UNKNOWN


@dataclass(frozen=True)
class MeasurementSet:
    """A column-oriented batch of DFS measurements (any UAVs, any times).

    Attributes
    ----------
    time_s : ndarray (N,)
        Centre of each DFS integration interval [s].
    uav : ndarray (N,) of str
        Receiver id of each row.
    position_m, velocity_mps : ndarray (N, 3)
        Reported UAV position [m] and velocity [m/s].
    doppler_hz : ndarray (N,)
        Measured DFS [Hz].
    power_dbm : ndarray (N,)
        Received power [dBm], NaN where not measured.
    doppler_sigma_hz : ndarray (N,)
        Reported DFS standard deviation [Hz], NaN where not reported.
    propagation_cue : ndarray (N,) of int
        Propagation state reported by the receiver's own signal analysis
        (:class:`Propagation` values, ``-1`` when the receiver reports none).
    """

    time_s: NDArray[np.float64]
    uav: NDArray[np.str_]
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]
    doppler_hz: NDArray[np.float64]
    power_dbm: NDArray[np.float64]
    doppler_sigma_hz: NDArray[np.float64]
    propagation_cue: NDArray[np.int64] = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.propagation_cue is None:
            object.__setattr__(self, "propagation_cue", np.full(len(self.time_s), PROPAGATION_UNKNOWN, dtype=np.int64))

    def __len__(self) -> int:
        return len(self.time_s)

    @classmethod
    def from_records(cls, records: Sequence[Measurement]) -> MeasurementSet:
        """Build a batch from :class:`Measurement` records."""
        n = len(records)
        return cls(
            time_s=np.array([r.time_s for r in records], float),
            uav=np.array([r.uav for r in records], dtype=str) if n else np.array([], dtype=str),
            position_m=np.array([r.position_m for r in records], float).reshape(n, 3),
            velocity_mps=np.array([r.velocity_mps for r in records], float).reshape(n, 3),
            doppler_hz=np.array([r.doppler_hz for r in records], float),
            power_dbm=np.array([r.power_dbm for r in records], float),
            doppler_sigma_hz=np.array([r.doppler_sigma_hz for r in records], float),
            propagation_cue=np.array([r.propagation_cue for r in records], dtype=np.int64),
        )

    @classmethod
    def concatenate(cls, parts: Sequence[MeasurementSet]) -> MeasurementSet:
        names = (
            "time_s",
            "uav",
            "position_m",
            "velocity_mps",
            "doppler_hz",
            "power_dbm",
            "doppler_sigma_hz",
            "propagation_cue",
        )
        return cls(**{name: np.concatenate([getattr(p, name) for p in parts]) for name in names})

    def records(self) -> list[Measurement]:
        return [
            Measurement(
                float(self.time_s[i]),
                str(self.uav[i]),
                tuple(map(float, self.position_m[i])),
                tuple(map(float, self.velocity_mps[i])),
                float(self.doppler_hz[i]),
                float(self.power_dbm[i]),
                float(self.doppler_sigma_hz[i]),
                int(self.propagation_cue[i]),
            )
            for i in range(len(self))
        ]

    def take(self, index: NDArray) -> MeasurementSet:
        """Rows selected by a boolean mask or an index array."""
        return MeasurementSet(
            time_s=self.time_s[index],
            uav=self.uav[index],
            position_m=self.position_m[index],
            velocity_mps=self.velocity_mps[index],
            doppler_hz=self.doppler_hz[index],
            power_dbm=self.power_dbm[index],
            doppler_sigma_hz=self.doppler_sigma_hz[index],
            propagation_cue=self.propagation_cue[index],
        )

    def sorted_by_time(self) -> MeasurementSet:
        """Rows in time order; ties keep the UAV order (a stable sort)."""
        return self.take(np.lexsort((self.uav, self.time_s)))

    @property
    def uav_ids(self) -> list[str]:
        """UAV ids in order of first appearance."""
        _, first = np.unique(self.uav, return_index=True)
        return [str(self.uav[i]) for i in sorted(first)]

    def epochs(self, time_tolerance_s: float = 1e-6) -> Iterator[tuple[float, MeasurementSet]]:
        """Yield ``(time_s, rows)`` for each distinct measurement time, in order.

        Times closer than ``time_tolerance_s`` form one epoch (its time is the first).
        """
        ordered = self.sorted_by_time()
        if len(ordered) == 0:
            return
        breaks = np.flatnonzero(np.diff(ordered.time_s) > time_tolerance_s) + 1
        starts = np.concatenate([[0], breaks])
        stops = np.concatenate([breaks, [len(ordered)]])
        for start, stop in zip(starts, stops, strict=True):
            yield float(ordered.time_s[start]), ordered.take(slice(start, stop))


@dataclass(frozen=True)
class Truth:
    """The simulated truth on the measurement epochs.

    Attributes
    ----------
    time_s : ndarray (K,)
        Epoch times [s].
    emitter_position_m, emitter_velocity_mps : ndarray (K, 3)
        True emitter position [m] and velocity [m/s].
    uav_position_m, uav_velocity_mps : dict str -> ndarray (K, 3)
        True UAV positions [m] and velocities [m/s] (navigation errors not applied).
    propagation : dict str -> ndarray (K,) of int
        True propagation state per UAV per epoch (:class:`Propagation`).
    carrier_offset_hz : ndarray (K,)
        True transmitter carrier offset [Hz].
    """

    time_s: NDArray[np.float64]
    emitter_position_m: NDArray[np.float64]
    emitter_velocity_mps: NDArray[np.float64]
    uav_position_m: dict[str, NDArray[np.float64]]
    uav_velocity_mps: dict[str, NDArray[np.float64]]
    propagation: dict[str, NDArray[np.int64]]
    carrier_offset_hz: NDArray[np.float64]


@dataclass(frozen=True)
class Estimate:
    """One method's estimate of the emitter at one time.

    Attributes
    ----------
    time_s : float
        Time of the estimate [s].
    state : ndarray (4,)
        ``[x, y, vx, vy]`` [m, m, m/s, m/s]; velocities NaN when the method has none.
    covariance : ndarray (4, 4)
        Covariance of ``state``; NaN entries where the method gives none.
    carrier_offset_hz, carrier_offset_std_hz : float
        Estimated transmitter carrier offset and its standard deviation [Hz]
        (NaN when the method does not estimate it).
    """

    time_s: float
    state: NDArray[np.float64]
    covariance: NDArray[np.float64]
    carrier_offset_hz: float = float("nan")
    carrier_offset_std_hz: float = float("nan")

    @property
    def position_m(self) -> NDArray[np.float64]:
        return self.state[:2]


@dataclass(frozen=True)
class Track:
    """A method's estimates over time (only the times at which it had one).

    Attributes
    ----------
    method : str
        Method name, e.g. ``windowed:U1``, ``ekf:U1``, ``arithmetic``, ``graph``.
    time_s : ndarray (K,)
        Estimate times [s].
    state : ndarray (K, 4)
        ``[x, y, vx, vy]``; NaN velocities where the method has none.
    covariance : ndarray (K, 4, 4)
        State covariance; NaN where the method gives none.
    carrier_offset_hz, carrier_offset_std_hz : ndarray (K,)
        Carrier offset estimate and its standard deviation [Hz] (NaN if none).
    """

    method: str
    time_s: NDArray[np.float64]
    state: NDArray[np.float64]
    covariance: NDArray[np.float64]
    carrier_offset_hz: NDArray[np.float64]
    carrier_offset_std_hz: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.time_s)

    @classmethod
    def from_estimates(cls, method: str, estimates: Sequence[Estimate]) -> Track:
        n = len(estimates)
        return cls(
            method=method,
            time_s=np.array([e.time_s for e in estimates], float),
            state=np.array([e.state for e in estimates], float).reshape(n, 4),
            covariance=np.array([e.covariance for e in estimates], float).reshape(n, 4, 4),
            carrier_offset_hz=np.array([e.carrier_offset_hz for e in estimates], float),
            carrier_offset_std_hz=np.array([e.carrier_offset_std_hz for e in estimates], float),
        )

    @property
    def position_m(self) -> NDArray[np.float64]:
        return self.state[:, :2]

    @property
    def position_std_m(self) -> NDArray[np.float64]:
        """Standard deviations of x and y [m], shape (K, 2)."""
        return np.sqrt(np.stack([self.covariance[:, 0, 0], self.covariance[:, 1, 1]], axis=-1))


def nan_covariance() -> NDArray[np.float64]:
    return np.full((4, 4), np.nan)
