"""Kinds of NLOS DFS error of the measurement-level source: stretch biases and multipath spread.

The Gauss-Markov bias (the default, fitted to nothing in particular) lives with the source in
:mod:`sdftrack.simulate.measurement`; this module adds a bias that is constant over each NLOS
stretch, a random-walk bias, and the Doppler spread of multipath arriving from around the
direct bearing (:class:`~sdftrack.scenario.schema.MultipathSpread`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import wavelength_m
from sdftrack.scenario.schema import MultipathSpread
from sdftrack.types import Propagation


class _StretchBias(ABC):
    """A bias drawn per NLOS stretch, stateful so a run can be drawn whole or an epoch at a time alike."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._current_hz = 0.0
        self._previous_state: int | None = None

    @abstractmethod
    def _start_hz(self) -> float:
        """The bias at the start of a new NLOS stretch [Hz]."""

    @abstractmethod
    def _step_hz(self, current_hz: float) -> float:
        """The bias one epoch later inside a stretch [Hz]."""

    def next(self, propagation: NDArray[np.int64]) -> NDArray[np.float64]:
        """The bias on the next ``len(propagation)`` epochs, whose true states these are [Hz]."""
        bias = np.zeros(len(propagation))
        for k, state in enumerate(propagation):
            starts_stretch = self._previous_state != Propagation.NLOS
            self._previous_state = int(state)
            if state != Propagation.NLOS:
                continue
            self._current_hz = self._start_hz() if starts_stretch else self._step_hz(self._current_hz)
            bias[k] = self._current_hz
        return bias


class ConstantStretchBias(_StretchBias):
    """One bias per NLOS stretch from N(0, ``sigma_hz``^2), held over the stretch; zero outside NLOS.

    Parameters
    ----------
    sigma_hz : float
        Std of a stretch's bias [Hz].
    rng : numpy.random.Generator
        One normal draw per NLOS stretch.
    """

    def __init__(self, sigma_hz: float, rng: np.random.Generator) -> None:
        super().__init__(rng)
        self._sigma_hz = sigma_hz

    def _start_hz(self) -> float:
        return self._sigma_hz * self._rng.standard_normal()

    def _step_hz(self, current_hz: float) -> float:
        return current_hz


class RandomWalkStretchBias(_StretchBias):
    """A random walk per NLOS stretch: starts from N(0, ``sigma_hz``^2), steps N(0, q^2 dt); zero outside.

    Parameters
    ----------
    interval_s : float
        Time between epochs [s].
    sigma_hz : float
        Std of the bias at the start of a stretch [Hz].
    walk_hz_per_sqrt_s : float
        Std of the bias change over 1 s [Hz/sqrt(s)].
    rng : numpy.random.Generator
        One normal draw per NLOS epoch.
    """

    def __init__(self, interval_s: float, sigma_hz: float, walk_hz_per_sqrt_s: float, rng: np.random.Generator):
        super().__init__(rng)
        self._sigma_hz = sigma_hz
        self._step_sigma_hz = walk_hz_per_sqrt_s * np.sqrt(interval_s)

    def _start_hz(self) -> float:
        return self._sigma_hz * self._rng.standard_normal()

    def _step_hz(self, current_hz: float) -> float:
        return current_hz + self._step_sigma_hz * self._rng.standard_normal()


def constant_stretch_bias_hz(
    propagation: NDArray[np.int64], sigma_hz: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """:class:`ConstantStretchBias` over a whole run [Hz]."""
    return ConstantStretchBias(sigma_hz, rng).next(propagation)


def random_walk_stretch_bias_hz(
    propagation: NDArray[np.int64],
    interval_s: float,
    sigma_hz: float,
    walk_hz_per_sqrt_s: float,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """:class:`RandomWalkStretchBias` over a whole run [Hz]."""
    return RandomWalkStretchBias(interval_s, sigma_hz, walk_hz_per_sqrt_s, rng).next(propagation)


class MultipathSpreadError:
    """Power-weighted mean Doppler of the spread paths minus the direct path's, epoch after epoch.

    Only the UAV's side changes: path k arrives along the direct unit vector turned about the
    vertical by an azimuth offset, so its Doppler differs from the direct one by
    ``v_uav . (u_k - u) / lambda``; the emitter's term (departure along the direct ray) cancels.
    Angles and powers come from two streams, so a run drawn whole or an epoch at a time agree.

    Parameters
    ----------
    spec : MultipathSpread
    carrier_hz : float
        Nominal carrier f0 [Hz].
    rng : numpy.random.Generator
    """

    def __init__(self, spec: MultipathSpread, carrier_hz: float, rng: np.random.Generator) -> None:
        self._spec = spec
        self._wavelength_m = wavelength_m(carrier_hz)
        self._angle_rng, self._power_rng = rng.spawn(2)

    def next(
        self,
        position_m: NDArray[np.float64],
        velocity_mps: NDArray[np.float64],
        emitter_position_m: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """Error to add to the direct-path DFS on the next ``len(position_m)`` epochs [Hz].

        Parameters
        ----------
        position_m, velocity_mps : ndarray (K, 3)
            True UAV position [m] and velocity [m/s].
        emitter_position_m : ndarray (K, 3)
            True emitter position [m].
        """
        count, paths = len(position_m), self._spec.paths
        line = np.asarray(emitter_position_m, float) - np.asarray(position_m, float)
        unit = line / np.linalg.norm(line, axis=-1, keepdims=True)
        offsets = np.deg2rad(self._spec.azimuth_spread_deg) * self._angle_rng.standard_normal((count, paths))
        weights = self._power_rng.exponential(1.0, (count, paths))
        # Turning a vector about z by delta: (x cos - y sin, x sin + y cos, z); dotted with v:
        vx, vy = velocity_mps[:, 0, None], velocity_mps[:, 1, None]
        ux, uy = unit[:, 0, None], unit[:, 1, None]
        cos, sin = np.cos(offsets), np.sin(offsets)
        vertical = (velocity_mps[:, 2] * unit[:, 2])[:, None]
        path_dot = vx * (ux * cos - uy * sin) + vy * (ux * sin + uy * cos) + vertical
        direct_dot = np.sum(velocity_mps * unit, axis=-1)
        mean_dot = np.sum(weights * path_dot, axis=1) / np.sum(weights, axis=1)
        return (mean_dot - direct_dot) / self._wavelength_m


def multipath_doppler_error_hz(
    spec: MultipathSpread,
    position_m: NDArray[np.float64],
    velocity_mps: NDArray[np.float64],
    emitter_position_m: NDArray[np.float64],
    carrier_hz: float,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """:class:`MultipathSpreadError` over a whole run [Hz]."""
    return MultipathSpreadError(spec, carrier_hz, rng).next(position_m, velocity_mps, emitter_position_m)
