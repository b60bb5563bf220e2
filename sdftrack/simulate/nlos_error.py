"""Kinds of NLOS DFS error of the measurement-level source: stretch biases and multipath spread.

The Gauss-Markov bias (the default, fitted to nothing in particular) lives with the source in
:mod:`sdftrack.simulate.measurement`; this module adds a bias that is constant over each NLOS
stretch, a random-walk bias, and the Doppler spread of multipath arriving from around the
direct bearing (:class:`~sdftrack.scenario.schema.MultipathSpread`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import wavelength_m
from sdftrack.scenario.schema import MultipathSpread
from sdftrack.types import Propagation


def nlos_stretch_starts(propagation: NDArray[np.int64]) -> NDArray[np.bool_]:
    """True at the first epoch of every NLOS stretch (a run of consecutive NLOS epochs)."""
    nlos = np.asarray(propagation) == Propagation.NLOS
    previous = np.concatenate([[False], nlos[:-1]])
    return nlos & ~previous


def constant_stretch_bias_hz(
    propagation: NDArray[np.int64], sigma_hz: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """One bias per NLOS stretch, drawn from N(0, ``sigma_hz``^2), held over it; zero outside NLOS [Hz]."""
    nlos = np.asarray(propagation) == Propagation.NLOS
    stretch = np.cumsum(nlos_stretch_starts(propagation))
    values = sigma_hz * rng.standard_normal(int(stretch[-1]) if len(stretch) else 0)
    return np.where(nlos, values[np.maximum(stretch - 1, 0)] if len(values) else 0.0, 0.0)


def random_walk_stretch_bias_hz(
    propagation: NDArray[np.int64],
    interval_s: float,
    sigma_hz: float,
    walk_hz_per_sqrt_s: float,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """A random walk per NLOS stretch: starts from N(0, ``sigma_hz``^2), steps N(0, q^2 dt); zero outside [Hz].

    Parameters
    ----------
    propagation : ndarray (K,) of int
        True propagation state per epoch.
    interval_s : float
        Time between epochs [s].
    sigma_hz : float
        Std of the bias at the start of a stretch [Hz].
    walk_hz_per_sqrt_s : float
        Std of the bias change over 1 s [Hz/sqrt(s)].
    rng : numpy.random.Generator
    """
    nlos = np.asarray(propagation) == Propagation.NLOS
    starts = nlos_stretch_starts(propagation)
    draws = rng.standard_normal(len(nlos))
    steps = np.where(starts, sigma_hz, walk_hz_per_sqrt_s * np.sqrt(interval_s)) * draws
    bias = np.zeros(len(nlos))
    current = 0.0
    for k in range(len(nlos)):
        if not nlos[k]:
            continue
        current = steps[k] if starts[k] else current + steps[k]
        bias[k] = current
    return bias


def multipath_doppler_error_hz(
    spec: MultipathSpread,
    position_m: NDArray[np.float64],
    velocity_mps: NDArray[np.float64],
    emitter_position_m: NDArray[np.float64],
    carrier_hz: float,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """Power-weighted mean Doppler of the spread paths minus the direct path's, per epoch [Hz].

    Only the UAV's side changes: path k arrives along the direct unit vector turned about the
    vertical by an azimuth offset, so its Doppler differs from the direct one by
    ``v_uav . (u_k - u) / lambda``; the emitter's term (departure along the direct ray) cancels.

    Parameters
    ----------
    spec : MultipathSpread
    position_m, velocity_mps : ndarray (K, 3)
        True UAV position [m] and velocity [m/s].
    emitter_position_m : ndarray (K, 3)
        True emitter position [m].
    carrier_hz : float
        Nominal carrier f0 [Hz].
    rng : numpy.random.Generator

    Returns
    -------
    ndarray (K,)
        Error to add to the direct-path DFS [Hz].
    """
    count = len(position_m)
    line = np.asarray(emitter_position_m, float) - np.asarray(position_m, float)
    unit = line / np.linalg.norm(line, axis=-1, keepdims=True)
    offsets = np.deg2rad(spec.azimuth_spread_deg) * rng.standard_normal((count, spec.paths))
    weights = rng.exponential(1.0, (count, spec.paths))
    # Turning a vector about z by delta: (x cos - y sin, x sin + y cos, z); dotted with v:
    vx, vy = velocity_mps[:, 0, None], velocity_mps[:, 1, None]
    ux, uy = unit[:, 0, None], unit[:, 1, None]
    cos, sin = np.cos(offsets), np.sin(offsets)
    path_dot = vx * (ux * cos - uy * sin) + vy * (ux * sin + uy * cos) + (velocity_mps[:, 2] * unit[:, 2])[:, None]
    direct_dot = np.sum(velocity_mps * unit, axis=-1)
    mean_dot = np.sum(weights * path_dot, axis=1) / np.sum(weights, axis=1)
    return (mean_dot - direct_dot) / wavelength_m(carrier_hz)
