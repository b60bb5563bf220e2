"""The one Doppler model of sdftrack, used by the simulator, the filters and the graph.

Convention (everywhere in the project)::

    f_D = (f0 / c) * (v_uav - v_emitter) . u + carrier_offset

with ``u`` the unit vector from the UAV (receiver) to the emitter and
``c = 299 792 458 m/s``. A UAV flying towards the emitter sees a positive shift.

All functions broadcast over leading dimensions: positions and velocities are
``(..., 3)`` arrays in a local ENU frame [m], [m/s].
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

SPEED_OF_LIGHT_MPS = 299_792_458.0

#: Index of each component in the planar emitter state used by the trackers.
STATE_X, STATE_Y, STATE_VX, STATE_VY, STATE_OFFSET = 0, 1, 2, 3, 4


def wavelength_m(carrier_hz: float) -> float:
    """Carrier wavelength ``c / f0`` [m]."""
    return SPEED_OF_LIGHT_MPS / carrier_hz


def doppler_shift_hz(
    emitter_position_m: ArrayLike,
    emitter_velocity_mps: ArrayLike,
    receiver_position_m: ArrayLike,
    receiver_velocity_mps: ArrayLike,
    carrier_hz: float,
    carrier_offset_hz: ArrayLike = 0.0,
) -> NDArray[np.float64]:
    """Doppler frequency shift seen by a moving receiver [Hz].

    Parameters
    ----------
    emitter_position_m, emitter_velocity_mps : array_like, shape (..., 3)
        Emitter position [m] and velocity [m/s], ENU.
    receiver_position_m, receiver_velocity_mps : array_like, shape (..., 3)
        Receiver (UAV) position [m] and velocity [m/s], ENU.
    carrier_hz : float
        Nominal carrier frequency f0 [Hz].
    carrier_offset_hz : array_like
        Transmitter carrier offset from the nominal carrier [Hz], added as is.

    Returns
    -------
    ndarray, shape (...)
        ``(f0/c) (v_uav - v_emitter) . u + offset`` [Hz].
    """
    line_of_sight = np.asarray(emitter_position_m, float) - np.asarray(receiver_position_m, float)
    range_m = np.linalg.norm(line_of_sight, axis=-1)
    unit = line_of_sight / range_m[..., None]
    relative_velocity = np.asarray(receiver_velocity_mps, float) - np.asarray(emitter_velocity_mps, float)
    return np.sum(relative_velocity * unit, axis=-1) / wavelength_m(carrier_hz) + carrier_offset_hz


def doppler_gradients(
    emitter_position_m: ArrayLike,
    emitter_velocity_mps: ArrayLike,
    receiver_position_m: ArrayLike,
    receiver_velocity_mps: ArrayLike,
    carrier_hz: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Analytic gradient of :func:`doppler_shift_hz` w.r.t. emitter position and velocity.

    With ``v_rel = v_emitter - v_uav``, range ``r`` and wavelength ``lambda``:
    ``df/dp = -(v_rel - u (u . v_rel)) / (r lambda)`` and ``df/dv = -u / lambda``.
    The derivative w.r.t. the carrier offset is 1.

    Returns
    -------
    d_position, d_velocity : ndarray, shape (..., 3)
        [Hz/m] and [Hz/(m/s)].
    """
    line_of_sight = np.asarray(emitter_position_m, float) - np.asarray(receiver_position_m, float)
    range_m = np.linalg.norm(line_of_sight, axis=-1)[..., None]
    unit = line_of_sight / range_m
    relative_velocity = np.asarray(emitter_velocity_mps, float) - np.asarray(receiver_velocity_mps, float)
    lam = wavelength_m(carrier_hz)
    radial = np.sum(unit * relative_velocity, axis=-1, keepdims=True)
    d_position = -(relative_velocity - unit * radial) / (range_m * lam)
    d_velocity = -unit / lam
    return d_position, d_velocity


def planar_doppler_and_jacobian(
    state: ArrayLike,
    receiver_position_m: ArrayLike,
    receiver_velocity_mps: ArrayLike,
    carrier_hz: float,
    emitter_altitude_m: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`planar_doppler_hz` and :func:`planar_doppler_jacobian` in one pass.

    The same formulas, written out per component: the filters and solvers call the
    model on small arrays in tight loops, where numpy's per-call overhead, not the
    arithmetic, sets the cost (one call here instead of two, no temporaries of the
    3D embedding).

    Returns
    -------
    doppler_hz : ndarray, shape (...)
        ``h(state, uav)`` [Hz].
    jacobian : ndarray, shape (..., n_state)
        d/dx, d/dy [Hz/m], d/dvx, d/dvy [Hz/(m/s)], and 1 for the offset when the
        state carries one.
    """
    state = np.asarray(state, float)
    receiver_position_m = np.asarray(receiver_position_m, float)
    receiver_velocity_mps = np.asarray(receiver_velocity_mps, float)
    inverse_wavelength = carrier_hz / SPEED_OF_LIGHT_MPS
    dx = state[..., 0] - receiver_position_m[..., 0]
    dy = state[..., 1] - receiver_position_m[..., 1]
    dz = emitter_altitude_m - receiver_position_m[..., 2]
    inverse_range = 1.0 / np.sqrt(dx * dx + dy * dy + dz * dz)
    ux, uy, uz = dx * inverse_range, dy * inverse_range, dz * inverse_range
    # Emitter minus receiver velocity (the emitter moves on its plane).
    rvx = state[..., 2] - receiver_velocity_mps[..., 0]
    rvy = state[..., 3] - receiver_velocity_mps[..., 1]
    rvz = -receiver_velocity_mps[..., 2]
    radial = ux * rvx + uy * rvy + uz * rvz
    doppler_hz = -radial * inverse_wavelength
    n_state = state.shape[-1]
    if n_state > 4:
        doppler_hz = doppler_hz + state[..., STATE_OFFSET]
    scale = -inverse_wavelength * inverse_range
    jacobian = np.empty(np.broadcast_shapes(doppler_hz.shape) + (n_state,))
    jacobian[..., 0] = scale * (rvx - ux * radial)
    jacobian[..., 1] = scale * (rvy - uy * radial)
    jacobian[..., 2] = -ux * inverse_wavelength
    jacobian[..., 3] = -uy * inverse_wavelength
    if n_state > 4:
        jacobian[..., 4] = 1.0
    return doppler_hz, jacobian


def _planar_to_3d(state: NDArray[np.float64], altitude_m: float):
    position = np.concatenate([state[..., 0:2], np.full(state.shape[:-1] + (1,), altitude_m)], axis=-1)
    velocity = np.concatenate([state[..., 2:4], np.zeros(state.shape[:-1] + (1,))], axis=-1)
    return position, velocity


def planar_doppler_hz(
    state: ArrayLike,
    receiver_position_m: ArrayLike,
    receiver_velocity_mps: ArrayLike,
    carrier_hz: float,
    emitter_altitude_m: float = 0.0,
) -> NDArray[np.float64]:
    """Doppler shift for the trackers' planar emitter state ``h(state, uav)`` [Hz].

    Parameters
    ----------
    state : array_like, shape (..., 4) or (..., 5)
        ``[x, y, vx, vy]`` of the emitter on the plane ``z = emitter_altitude_m``
        [m, m, m/s, m/s], optionally followed by the carrier offset [Hz].
    receiver_position_m, receiver_velocity_mps : array_like, shape (..., 3)
        UAV position [m] and velocity [m/s].
    carrier_hz : float
        Nominal carrier f0 [Hz].
    emitter_altitude_m : float
        Known emitter height on the ENU up axis [m].
    """
    state = np.asarray(state, float)
    position, velocity = _planar_to_3d(state, emitter_altitude_m)
    offset = state[..., STATE_OFFSET] if state.shape[-1] > 4 else 0.0
    return doppler_shift_hz(position, velocity, receiver_position_m, receiver_velocity_mps, carrier_hz, offset)


def planar_doppler_jacobian(
    state: ArrayLike,
    receiver_position_m: ArrayLike,
    receiver_velocity_mps: ArrayLike,
    carrier_hz: float,
    emitter_altitude_m: float = 0.0,
) -> NDArray[np.float64]:
    """Jacobian of :func:`planar_doppler_hz` w.r.t. the state, shape (..., n_state).

    Columns: d/dx, d/dy [Hz/m], d/dvx, d/dvy [Hz/(m/s)], and d/d(offset) = 1 when
    the state carries the carrier offset.
    """
    state = np.asarray(state, float)
    position, velocity = _planar_to_3d(state, emitter_altitude_m)
    d_position, d_velocity = doppler_gradients(
        position, velocity, receiver_position_m, receiver_velocity_mps, carrier_hz
    )
    columns = [d_position[..., 0:2], d_velocity[..., 0:2]]
    if state.shape[-1] > 4:
        columns.append(np.ones(d_position.shape[:-1] + (1,)))
    return np.concatenate(columns, axis=-1)
