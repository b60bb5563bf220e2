"""Compiled inner loops of the windowed SDF solver: the closed form of one window, the batched refinement.

The formulas are those documented in :mod:`sdftrack.estimate.windowed` (which owns the parameters and
calls these); they are written here as explicit loops compiled by numba, because a window holds only
about twenty DFSs and numpy's per-call overhead, not the arithmetic, set the solver's cost (issue 16:
the windowed bank was 80 % of ``track --method windowed``). The numbers equal the numpy formulation up
to floating-point summation order (checked by tests/test_windowed.py against a numpy reference).
IEEE division (``error_model="numpy"``: 1/0 is inf, as in numpy, not an exception).
``cache=True`` keeps the compiled code in ``__pycache__``, so only the first run after an install compiles.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sdftrack.doppler import SPEED_OF_LIGHT_MPS

__all__ = ["closed_form_kernel", "consider_kernel", "mirror_kernel", "refine_kernel"]


@njit(cache=True, error_model="numpy")
def closed_form_kernel(
    position_m, velocity_mps, doppler_hz, sigma_hz, carrier_hz, emitter_altitude_m, min_pair_separation,
    max_normalised_doppler, straight_tolerance_rad,
):  # fmt: skip
    """The two mirror candidates (2, 2) [m] of the closed form, and whether there are any.

    See :func:`sdftrack.estimate.windowed.closed_form_candidates` for the method; arrays are one
    window's (n, 3) and (n,).
    """
    n = doppler_hz.shape[0]
    candidates = np.zeros((2, 2))
    heading = np.empty(n)
    for k in range(n):
        heading[k] = math.atan2(velocity_mps[k, 0], velocity_mps[k, 1])
    latest = heading[n - 1]
    # Only the contiguous straight stretch that ends at the latest DFS.
    first = 0
    for k in range(n - 1, -1, -1):
        if not abs((heading[k] - latest + np.pi) % (2 * np.pi) - np.pi) < straight_tolerance_rad:
            first = k + 1
            break
    count = n - first
    if count <= min_pair_separation:
        return candidates, False
    d0, d1 = math.sin(latest), math.cos(latest)
    normal0, normal1 = d1, -d0  # to the right of the track
    speed = 0.0
    height = 0.0
    for k in range(first, n):
        speed += math.sqrt(velocity_mps[k, 0] ** 2 + velocity_mps[k, 1] ** 2)
        height += position_m[k, 2]
    speed /= count
    height /= count
    origin0, origin1 = position_m[n - 1, 0], position_m[n - 1, 1]
    max_doppler = carrier_hz * speed / SPEED_OF_LIGHT_MPS
    along = np.empty(count)
    cotangent = np.empty(count)
    cotangent_sigma = np.empty(count)
    usable = np.empty(count, dtype=np.bool_)
    for m in range(count):
        k = first + m
        along[m] = (position_m[k, 0] - origin0) * d0 + (position_m[k, 1] - origin1) * d1
        normalised = doppler_hz[k] / max_doppler
        usable[m] = abs(normalised) < max_normalised_doppler
        cotangent[m] = normalised / math.sqrt(max(1 - normalised**2, 1e-12))
        # Noise of B from the DFS noise: dB/dF = (1 - F^2)^(-3/2).
        cotangent_sigma[m] = sigma_hz[k] / max_doppler * max(1 - normalised**2, 1e-6) ** -1.5
    pairs = (count - min_pair_separation) * (count - min_pair_separation + 1) // 2
    rho = np.empty(pairs)
    x0 = np.empty(pairs)
    kept = 0
    for i in range(count):
        for j in range(i + min_pair_separation, count):
            if not (usable[i] and usable[j]):
                continue
            separation = abs(cotangent[i] - cotangent[j])
            if not separation > 3 * math.hypot(cotangent_sigma[i], cotangent_sigma[j]):
                continue
            # Eq. (1) in terms of B = 1/A: x0 = x_i + rho B_i for both instants of the pair.
            r = (along[j] - along[i]) / (cotangent[i] - cotangent[j])
            rho[kept] = r
            x0[kept] = along[i] + r * cotangent[i]
            kept += 1
    if kept < 3:
        return candidates, False
    rho_m = _median(rho[:kept])
    x0_m = _median(x0[:kept])
    if rho_m <= 0:
        return candidates, False
    relative_height = emitter_altitude_m - height
    cross_m = math.sqrt(max(rho_m**2 - relative_height**2, 0.0))
    for s, side in enumerate((1.0, -1.0)):
        candidates[s, 0] = origin0 + x0_m * d0 + side * cross_m * normal0
        candidates[s, 1] = origin1 + x0_m * d1 + side * cross_m * normal1
    return candidates, True


@njit(cache=True, error_model="numpy")
def _median(values):
    """Median of ``values`` (sorted in place): as ``np.median``, NaN ordered last as ``np.sort`` does."""
    count = values.shape[0]
    # Shell sort (Ciura's gaps): a window gives at most a few hundred pairs, and np.sort's quicksort
    # costs seconds of compile time.
    for gap in (701, 301, 132, 57, 23, 10, 4, 1):
        for i in range(gap, count):
            value = values[i]
            j = i
            while j >= gap and (values[j - gap] > value or (values[j - gap] != values[j - gap] and value == value)):
                values[j] = values[j - gap]
                j -= gap
            values[j] = value
    return 0.5 * (values[(count - 1) // 2] + values[count // 2])


@njit(cache=True, error_model="numpy")
def mirror_kernel(point_xy, position_m, velocity_mps, sample):
    """Reflection (2,) [m] of a point about the UAV's track line at one sample of the window."""
    origin0, origin1 = position_m[sample, 0], position_m[sample, 1]
    v0, v1 = velocity_mps[sample, 0], velocity_mps[sample, 1]
    norm = max(math.sqrt(v0 * v0 + v1 * v1), 1e-12)
    d0, d1 = v0 / norm, v1 / norm
    r0, r1 = point_xy[0] - origin0, point_xy[1] - origin1
    along = r0 * d0 + r1 * d1
    out = np.empty(2)
    out[0] = origin0 + 2 * along * d0 - r0
    out[1] = origin1 + 2 * along * d1 - r1
    return out


@njit(cache=True, error_model="numpy")
def _linearise(params, position_m, velocity_mps, doppler_hz, inverse_sigma, inverse_wavelength, altitude_m,
               with_offset, residual, jacobian):  # fmt: skip
    """Normalised residuals (B, n) and their Jacobian (B, n, p) by (x, y[, offset]) at ``params``, in place."""
    batch, n = doppler_hz.shape
    for b in range(batch):
        for k in range(n):
            dx = params[b, 0] - position_m[b, k, 0]
            dy = params[b, 1] - position_m[b, k, 1]
            dz = altitude_m - position_m[b, k, 2]
            inverse_range = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
            ux, uy, uz = dx * inverse_range, dy * inverse_range, dz * inverse_range
            # A stationary emitter: the relative velocity is the receiver's, reversed.
            rvx, rvy, rvz = -velocity_mps[b, k, 0], -velocity_mps[b, k, 1], -velocity_mps[b, k, 2]
            radial = ux * rvx + uy * rvy + uz * rvz
            predicted = -radial * inverse_wavelength
            if with_offset:
                predicted = predicted + params[b, 2]
            scale = -inverse_wavelength * inverse_range
            residual[b, k] = (doppler_hz[b, k] - predicted) * inverse_sigma[b, k]
            jacobian[b, k, 0] = scale * (rvx - ux * radial) * inverse_sigma[b, k]
            jacobian[b, k, 1] = scale * (rvy - uy * radial) * inverse_sigma[b, k]
            if with_offset:
                jacobian[b, k, 2] = inverse_sigma[b, k]


@njit(cache=True, error_model="numpy")
def _huber_weight(r, k):
    magnitude = abs(r)
    return 1.0 if magnitude <= k else k / max(magnitude, 1e-12)


@njit(cache=True, error_model="numpy")
def _symmetric_inverse(matrix, out):
    """Inverse of a symmetric 2x2 or 3x3 matrix by cofactors; returns its determinant."""
    if matrix.shape[0] == 2:
        a, b, d = matrix[0, 0], matrix[0, 1], matrix[1, 1]
        determinant = a * d - b * b
        inverse_determinant = 1.0 / determinant
        out[0, 0] = d * inverse_determinant
        out[1, 1] = a * inverse_determinant
        out[0, 1] = out[1, 0] = -b * inverse_determinant
        return determinant
    a, b, c = matrix[0, 0], matrix[0, 1], matrix[0, 2]
    d, e, f = matrix[1, 1], matrix[1, 2], matrix[2, 2]
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
    determinant = a * c00 + b * c01 + c * c02
    inverse_determinant = 1.0 / determinant
    out[0, 0] = c00 * inverse_determinant
    out[0, 1] = out[1, 0] = c01 * inverse_determinant
    out[0, 2] = out[2, 0] = c02 * inverse_determinant
    out[1, 1] = (a * f - c * c) * inverse_determinant
    out[1, 2] = out[2, 1] = (b * c - a * e) * inverse_determinant
    out[2, 2] = (a * d - b * b) * inverse_determinant
    return determinant


@njit(cache=True, error_model="numpy")
def refine_kernel(position_m, velocity_mps, doppler_hz, sigma_hz, starts_xy, carrier_hz, emitter_altitude_m,
                  offset_prior_sigma_hz, iterations, max_position_std_m, huber_k):  # fmt: skip
    """The batched Huber-reweighted Gauss-Newton of :func:`sdftrack.estimate.windowed.refine`.

    All fits step in lockstep and the batch stops once every fit has converged (so each fit's
    numbers are those of the numpy batch it replaces).

    Returns
    -------
    params : ndarray (B, p)
        x, y [m] (and the carrier offset [Hz] when fitted).
    covariance : ndarray (B, p, p)
        Inverse of the last step's normal matrix, inflated by the misfit (unusable where not ``solvable``).
    cost : ndarray (B,)
        Robust cost, twice the Huber rho summed [-].
    solvable : ndarray (B,) of bool
        The last normal matrix had a finite, positive determinant.
    """
    with_offset = offset_prior_sigma_hz > 0
    p = 3 if with_offset else 2
    batch, n = doppler_hz.shape
    inverse_wavelength = carrier_hz / SPEED_OF_LIGHT_MPS
    prior_information = 1.0 / offset_prior_sigma_hz**2 if with_offset else 0.0
    # Explicit loops rather than array expressions throughout: numba compiles those much faster.
    inverse_sigma = np.empty((batch, n))
    params = np.zeros((batch, p))
    for b in range(batch):
        params[b, 0], params[b, 1] = starts_xy[b, 0], starts_xy[b, 1]
        for k in range(n):
            inverse_sigma[b, k] = 1.0 / sigma_hz[b, k]
    residual = np.empty((batch, n))
    jacobian = np.empty((batch, n, p))
    normal = np.zeros((batch, p, p))
    inverse = np.empty((p, p))
    damped = np.empty((p, p))
    gradient = np.empty(p)
    step = np.empty(p)
    _linearise(params, position_m, velocity_mps, doppler_hz, inverse_sigma, inverse_wavelength,
               emitter_altitude_m, with_offset, residual, jacobian)  # fmt: skip
    for iteration in range(iterations):
        all_converged = True
        for b in range(batch):
            for i in range(p):
                gradient[i] = 0.0
                for j in range(p):
                    normal[b, i, j] = 0.0
            for k in range(n):
                w = _huber_weight(residual[b, k], huber_k)
                for i in range(p):
                    wj = w * jacobian[b, k, i]
                    gradient[i] += wj * residual[b, k]
                    for j in range(p):
                        normal[b, i, j] += wj * jacobian[b, k, j]
            if with_offset:
                normal[b, 2, 2] += prior_information
                gradient[2] -= prior_information * params[b, 2]
            for i in range(p):
                for j in range(p):
                    damped[i, j] = normal[b, i, j]
                damped[i, i] += 1e-9
            _symmetric_inverse(damped, inverse)
            for i in range(p):
                step[i] = 0.0
                for j in range(p):
                    step[i] += inverse[i, j] * gradient[j]
            # Limit a step to half the range so a fit cannot jump across the UAV's track.
            range_m = math.sqrt(
                (params[b, 0] - position_m[b, n - 1, 0]) ** 2 + (params[b, 1] - position_m[b, n - 1, 1]) ** 2
            )
            range_m += 1.0
            step_m = math.sqrt(step[0] ** 2 + step[1] ** 2)
            scale = min(1.0, 0.5 * range_m / max(step_m, 1e-12))
            descent = 0.0
            for i in range(p):
                params[b, i] += scale * step[i]
                descent += step[i] * gradient[i]
            # A step of 0.03 sigma changes the cost by 1e-3: far below what the mirror choice (9) resolves.
            converged = step_m < 0.05 or descent < 1e-3
            if iteration >= 2:
                # Hopeless: std beyond the acceptance limit, or a step cut below a quarter because the fit
                # keeps trying to cross the UAV's track (it ends with a misfit the mirror choice rejects).
                converged = converged or inverse[0, 0] + inverse[1, 1] > max_position_std_m**2 or scale < 0.25
            all_converged = all_converged and converged
        _linearise(params, position_m, velocity_mps, doppler_hz, inverse_sigma, inverse_wavelength,
                   emitter_altitude_m, with_offset, residual, jacobian)  # fmt: skip
        if all_converged:
            break
    # The covariance is that of the last step's normal equations (the step is then below 5 cm).
    covariance = np.empty((batch, p, p))
    cost = np.empty(batch)
    solvable = np.empty(batch, dtype=np.bool_)
    for b in range(batch):
        total = 0.0
        misfit = 0.0
        for k in range(n):
            r = residual[b, k]
            magnitude = abs(r)
            total += 0.5 * r * r if magnitude <= huber_k else huber_k * magnitude - 0.5 * huber_k**2
            misfit += _huber_weight(r, huber_k) * r * r
        cost[b] = 2 * total
        # The emitter moves during the window: inflate by the misfit so the covariance is not optimistic.
        inflation = max(1.0, misfit / max(n - p, 1))
        determinant = _symmetric_inverse(normal[b], covariance[b])
        solvable[b] = math.isfinite(determinant) and determinant > 0
        for i in range(p):
            for j in range(p):
                covariance[b, i, j] *= inflation
    return params, covariance, cost, solvable


@njit(cache=True, error_model="numpy")
def consider_kernel(params, position_m, velocity_mps, doppler_hz, sigma_hz, time_rel_s, nlos, carrier_hz,
                    emitter_altitude_m, offset_prior_sigma_hz, huber_k):  # fmt: skip
    """Sensitivity (B, p, 3) of stationary fits to what they leave out (for a Schmidt consider covariance).

    The stationary model leaves out the emitter's horizontal velocity ``v`` (prior ``N(0, speed_sigma^2)``
    per axis; the position is the one at the window's latest time, ``time_rel_s = t - t_latest``) and a
    DFS bias ``b`` common to the window's sensed-NLOS rows (``nlos`` 1, else 0; prior
    ``N(0, nlos_bias_sigma^2)``). Linearised at the fit ``params`` (B, p: x, y [m], and the offset [Hz]
    when p = 3), a fit absorbs them as ``dp = S c`` with ``S = A^-1 J_p^T W J_c``, ``A = J_p^T W J_p``
    (plus the offset prior), ``W`` the Huber weights; the covariance this adds is ``S diag(sigma_c^2) S^T``.
    This returns ``S`` (columns v_x, v_y, b). The rows of ``J_c``: ``d pred / d v = -u_h / lambda +
    (d pred / d p_h) t_rel`` and ``d pred / d b = nlos``.
    """
    batch, n = doppler_hz.shape
    p = params.shape[1]
    with_offset = p == 3
    inverse_wavelength = carrier_hz / SPEED_OF_LIGHT_MPS
    sensitivity = np.zeros((batch, p, 3))
    normal = np.empty((p, p))
    inverse = np.empty((p, p))
    cross = np.empty((p, 3))
    jp = np.empty(p)
    jc = np.empty(3)
    for b in range(batch):
        for i in range(p):
            for j in range(p):
                normal[i, j] = 0.0
            for j in range(3):
                cross[i, j] = 0.0
        for k in range(n):
            dx = params[b, 0] - position_m[b, k, 0]
            dy = params[b, 1] - position_m[b, k, 1]
            dz = emitter_altitude_m - position_m[b, k, 2]
            inverse_range = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
            ux, uy, uz = dx * inverse_range, dy * inverse_range, dz * inverse_range
            vx, vy, vz = velocity_mps[b, k, 0], velocity_mps[b, k, 1], velocity_mps[b, k, 2]
            radial = ux * vx + uy * vy + uz * vz
            predicted = radial * inverse_wavelength
            if with_offset:
                predicted = predicted + params[b, 2]
            inverse_sigma = 1.0 / sigma_hz[b, k]
            scale = inverse_wavelength * inverse_range * inverse_sigma
            jp[0] = scale * (vx - ux * radial)
            jp[1] = scale * (vy - uy * radial)
            if with_offset:
                jp[2] = inverse_sigma
            jc[0] = -ux * inverse_wavelength * inverse_sigma + jp[0] * time_rel_s[b, k]
            jc[1] = -uy * inverse_wavelength * inverse_sigma + jp[1] * time_rel_s[b, k]
            jc[2] = nlos[b, k] * inverse_sigma
            w = _huber_weight((doppler_hz[b, k] - predicted) * inverse_sigma, huber_k)
            for i in range(p):
                for j in range(p):
                    normal[i, j] += w * jp[i] * jp[j]
                for j in range(3):
                    cross[i, j] += w * jp[i] * jc[j]
        if with_offset:
            normal[2, 2] += 1.0 / offset_prior_sigma_hz**2
        for i in range(p):
            normal[i, i] += 1e-9
        _symmetric_inverse(normal, inverse)
        for i in range(p):
            for j in range(3):
                total = 0.0
                for m in range(p):
                    total += inverse[i, m] * cross[m, j]
                sensitivity[b, i, j] = total
    return sensitivity
