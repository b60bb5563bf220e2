"""The compiled epoch of the windowed solver bank: every UAV's DFS buffered, proposed, refined, chosen, considered.

One call per epoch (:func:`epoch_kernel`) does what :class:`sdftrack.estimate.windowed.WindowedSolver`
does for each UAV, in the same order and with the same floating-point operations, on the bank's state
arrays (one row per UAV slot), calling the per-window kernels of :mod:`sdftrack.estimate.windowed_kernel`.
A 5-UAV epoch was about 0.65 ms of Python around 0.1 ms of compiled work (issue 16); the per-row Python
(buffer shifts, window copies, ``Solution`` objects, the choice) is what this file replaces.
Loops are explicit (no array expressions, no ``np.full``): numba compiles them several times faster.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sdftrack.estimate.windowed_kernel import closed_form_kernel, consider_kernel, mirror_kernel, refine_kernel

__all__ = ["FLOAT_COLUMNS", "INT_COLUMNS", "INT_COUNT", "INT_SOLVES", "INT_UNSOLVABLE", "RING_COLUMNS", "epoch_kernel"]

# The bank's state, one row per UAV slot (see windowed.WindowedSolverBank): ``ring`` (S, window, 10) the
# DFS ring buffer (columns RING_*), ``ints`` (S, 8) the counters (INT_*), ``floats`` (S, 13) the previous
# fix, the drift reference and its running sums (FLOAT_*), ``fixes`` (S, speed_window, 3) the drift ring.
RING_TIME, RING_POSITION, RING_VELOCITY, RING_DOPPLER, RING_SIGMA, RING_NLOS, RING_COLUMNS = 0, 1, 4, 7, 8, 9, 10
INT_HEAD, INT_COUNT, INT_HAS_PREVIOUS, INT_SOLVES, INT_UNSOLVABLE, INT_FIXES, INT_FIX_HEAD, INT_HAS_REFERENCE = range(8)
INT_COLUMNS = 8
FLOAT_PREVIOUS, FLOAT_REFERENCE, FLOAT_SUMS, FLOAT_COLUMNS = 0, 2, 5, 13


@njit(cache=True, error_model="numpy")
def _gather(ring, ints, slot, time_s, position_m, velocity_mps, doppler_hz, sigma_hz, nlos):
    """The slot's full window, oldest DFS first, into the given (window,) and (window, 3) arrays."""
    size = ring.shape[1]
    head = ints[slot, INT_HEAD]
    for m in range(size):
        row = ring[slot, (head + m) % size]
        time_s[m] = row[RING_TIME]
        for a in range(3):
            position_m[m, a] = row[RING_POSITION + a]
            velocity_mps[m, a] = row[RING_VELOCITY + a]
        doppler_hz[m] = row[RING_DOPPLER]
        sigma_hz[m] = row[RING_SIGMA]
        nlos[m] = row[RING_NLOS]


@njit(cache=True, error_model="numpy")
def _add_fix(ints, floats, fixes, slot, time_s, x_m, y_m):
    """Append a fix to the slot's bounded drift window, keeping its regression's running sums."""
    if ints[slot, INT_HAS_REFERENCE] == 0:
        floats[slot, FLOAT_REFERENCE] = time_s
        floats[slot, FLOAT_REFERENCE + 1] = x_m
        floats[slot, FLOAT_REFERENCE + 2] = y_m
        ints[slot, INT_HAS_REFERENCE] = 1
    t = time_s - floats[slot, FLOAT_REFERENCE]
    x = x_m - floats[slot, FLOAT_REFERENCE + 1]
    y = y_m - floats[slot, FLOAT_REFERENCE + 2]
    capacity = fixes.shape[1]
    head = ints[slot, INT_FIX_HEAD]
    if ints[slot, INT_FIXES] == capacity:
        _update_sums(floats, slot, fixes[slot, head, 0], fixes[slot, head, 1], fixes[slot, head, 2], -1.0)
    else:
        ints[slot, INT_FIXES] += 1
    fixes[slot, head, 0], fixes[slot, head, 1], fixes[slot, head, 2] = t, x, y
    ints[slot, INT_FIX_HEAD] = (head + 1) % capacity
    _update_sums(floats, slot, t, x, y, 1.0)


@njit(cache=True, error_model="numpy")
def _update_sums(floats, slot, t, x, y, sign):
    s = FLOAT_SUMS
    floats[slot, s] += sign * t
    floats[slot, s + 1] += sign * x
    floats[slot, s + 2] += sign * y
    floats[slot, s + 3] += sign * (t * t)
    floats[slot, s + 4] += sign * (t * x)
    floats[slot, s + 5] += sign * (t * y)
    floats[slot, s + 6] += sign * (x * x)
    floats[slot, s + 7] += sign * (y * y)


@njit(cache=True, error_model="numpy")
def _speed_sigma(ints, floats, slot, prior_mps, min_fixes):
    """:meth:`sdftrack.estimate.windowed.WindowedSolver.speed_sigma_mps` from the slot's running sums."""
    count = ints[slot, INT_FIXES]
    if prior_mps == 0.0 or count < min_fixes:
        return prior_mps
    s = FLOAT_SUMS
    st, sx, sy, stt = floats[slot, s], floats[slot, s + 1], floats[slot, s + 2], floats[slot, s + 3]
    stx, sty, sxx, syy = floats[slot, s + 4], floats[slot, s + 5], floats[slot, s + 6], floats[slot, s + 7]
    spread = stt - st * st / count
    if not spread > 0:
        return prior_mps
    cross_x, cross_y = stx - st * sx / count, sty - st * sy / count
    vx, vy = cross_x / spread, cross_y / spread
    residual_x = sxx - sx * sx / count - vx * cross_x
    residual_y = syy - sy * sy / count - vy * cross_y
    # Python's max(r, 0.0) and min(a, b), NaN included.
    residual = (0.0 if residual_x < 0.0 else residual_x) + (0.0 if residual_y < 0.0 else residual_y)
    variance = residual / max(count - 2, 1) / spread
    drift = math.sqrt((vx * vx + vy * vy + variance) / 2)
    return drift if drift < prior_mps else prior_mps


@njit(cache=True, error_model="numpy")
def epoch_kernel(slots, time_s, position_m, velocity_mps, doppler_hz, sigma_hz, nlos, ring, ints, floats, fixes,
                 carrier_hz, emitter_altitude_m, min_pair_separation, max_normalised_doppler, straight_tolerance_rad,
                 offset_prior_sigma_hz, iterations, max_position_std_m, max_range_m, huber_k, ambiguity_margin,
                 speed_prior_mps, speed_min_fixes):  # fmt: skip
    """One epoch of :class:`sdftrack.estimate.windowed.WindowedSolverBank`: buffer, propose, refine, choose, consider.

    ``slots`` (k,) is each row's UAV slot, the rows' arrays are (k,) and (k, 3); the bank's state arrays
    are updated in place. The steps and their order are those of ``WindowedSolver.add`` for every row, one
    :func:`refine_kernel` batch of all proposed starts (in lockstep), ``WindowedSolver.choose`` for every
    row, then one :func:`consider_kernel` batch of the chosen fits (on the final windows).

    Returns
    -------
    chosen : ndarray (k,) of bool
        The row's solve gave a plausible fit (the new fix; else the last fix is held).
    fix_xy, fix_covariance, fix_offset, fix_offset_std : ndarray (k, 2), (k, 2, 2), (k,), (k,)
        The chosen fit's position [m], its covariance [m^2], carrier offset and its std [Hz] (NaN unfitted).
    speed_sigma : ndarray (k,)
        The velocity prior std of the new fix [m/s] (:func:`_speed_sigma` after adding it).
    sensitivity : ndarray (chosen, p, 3)
        The chosen fits' consider sensitivities (:func:`consider_kernel`), in row order.
    """
    rows = slots.shape[0]
    size = ring.shape[1]
    with_offset = offset_prior_sigma_hz > 0
    p = 3 if with_offset else 2
    window_t = np.empty(size)
    window_p = np.empty((size, 3))
    window_v = np.empty((size, 3))
    window_d = np.empty(size)
    window_s = np.empty(size)
    window_n = np.empty(size)
    previous = np.empty(2)
    # Buffer every row, and propose its start points on the window it completes.
    starts = np.empty((3 * rows, 2))
    start_count = np.zeros(rows, dtype=np.int64)
    total = 0
    for r in range(rows):
        slot = slots[r]
        head = ints[slot, INT_HEAD]
        entry = ring[slot, head]
        entry[RING_TIME] = time_s
        for a in range(3):
            entry[RING_POSITION + a] = position_m[r, a]
            entry[RING_VELOCITY + a] = velocity_mps[r, a]
        entry[RING_DOPPLER] = doppler_hz[r]
        entry[RING_SIGMA] = sigma_hz[r]
        entry[RING_NLOS] = nlos[r]
        ints[slot, INT_HEAD] = (head + 1) % size
        ints[slot, INT_COUNT] += 1
        if ints[slot, INT_COUNT] < size:
            continue
        _gather(ring, ints, slot, window_t, window_p, window_v, window_d, window_s, window_n)
        candidates, found = closed_form_kernel(window_p, window_v, window_d, window_s, carrier_hz,
                                               emitter_altitude_m, min_pair_separation, max_normalised_doppler,
                                               straight_tolerance_rad)  # fmt: skip
        if found:
            for s in range(2):
                starts[total + s, 0], starts[total + s, 1] = candidates[s, 0], candidates[s, 1]
            start_count[r] = 2
        elif ints[slot, INT_HAS_PREVIOUS] != 0:
            # A turn inside the window: the last fix and its mirrors about the tracks at both window ends.
            previous[0], previous[1] = floats[slot, FLOAT_PREVIOUS], floats[slot, FLOAT_PREVIOUS + 1]
            # np.int64(0), not the literal 0: mirror_kernel would be compiled a second time for a literal.
            first_mirror = mirror_kernel(previous, window_p, window_v, np.int64(0))
            last_mirror = mirror_kernel(previous, window_p, window_v, size - 1)
            starts[total, 0], starts[total, 1] = previous[0], previous[1]
            starts[total + 1, 0], starts[total + 1, 1] = first_mirror[0], first_mirror[1]
            starts[total + 2, 0], starts[total + 2, 1] = last_mirror[0], last_mirror[1]
            start_count[r] = 3
        total += start_count[r]
        if start_count[r] > 0:
            ints[slot, INT_SOLVES] += 1
    # Refine every start of the epoch in one batch, each on its UAV's final window.
    batch_p = np.empty((total, size, 3))
    batch_v = np.empty((total, size, 3))
    batch_d = np.empty((total, size))
    batch_s = np.empty((total, size))
    b = 0
    for r in range(rows):
        if start_count[r] == 0:
            continue
        _gather(ring, ints, slots[r], window_t, window_p, window_v, window_d, window_s, window_n)
        for _ in range(start_count[r]):
            for m in range(size):
                for a in range(3):
                    batch_p[b, m, a] = window_p[m, a]
                    batch_v[b, m, a] = window_v[m, a]
                batch_d[b, m] = window_d[m]
                batch_s[b, m] = window_s[m]
            b += 1
    params = np.empty((total, p))
    covariance = np.empty((total, p, p))
    cost = np.empty(total)
    solvable = np.zeros(total, dtype=np.bool_)
    if total > 0:
        params, covariance, cost, solvable = refine_kernel(batch_p, batch_v, batch_d, batch_s, starts[:total],
                                                           carrier_hz, emitter_altitude_m, offset_prior_sigma_hz,
                                                           iterations, max_position_std_m, huber_k)  # fmt: skip
    for b in range(total):
        # Never a NaN covariance to users: a fit that is not finite throughout is no fit.
        finite = math.isfinite(cost[b])
        for i in range(p):
            finite = finite and math.isfinite(params[b, i])
            for j in range(p):
                finite = finite and math.isfinite(covariance[b, i, j])
        ok = solvable[b] and finite and covariance[b, 0, 0] >= 0 and covariance[b, 1, 1] >= 0
        solvable[b] = ok and (not with_offset or covariance[b, 2, 2] >= 0)
    # Choose per row among its fits (sorted by cost, stable; the mirror nearer the previous fix on a tie).
    chosen = np.zeros(rows, dtype=np.bool_)
    fix_xy = np.empty((rows, 2))
    fix_covariance = np.empty((rows, 2, 2))
    fix_offset = np.empty(rows)
    fix_offset_std = np.empty(rows)
    speed_sigma = np.empty(rows)
    for r in range(rows):
        fix_offset[r] = fix_offset_std[r] = speed_sigma[r] = np.nan
        for i in range(2):
            fix_xy[r, i] = np.nan
            for j in range(2):
                fix_covariance[r, i, j] = np.nan
    order = np.empty(3, dtype=np.int64)
    first = 0
    for r in range(rows):
        slot = slots[r]
        count = start_count[r]
        latest = (ints[slot, INT_HEAD] - 1) % size
        uav_x, uav_y = ring[slot, latest, RING_POSITION], ring[slot, latest, RING_POSITION + 1]
        valid = 0
        for b in range(first, first + count):
            if not solvable[b]:
                ints[slot, INT_UNSOLVABLE] += 1
                continue
            range_m = math.hypot(params[b, 0] - uav_x, params[b, 1] - uav_y)
            variance = covariance[b, 0, 0] + covariance[b, 1, 1]
            std_m = math.sqrt(0.0 if variance < 0.0 else variance)  # Python's max(variance, 0.0), NaN kept
            if not (math.isfinite(std_m) and std_m < max_position_std_m and range_m < max_range_m):
                continue
            position = valid
            while position > 0 and cost[order[position - 1]] > cost[b]:
                order[position] = order[position - 1]
                position -= 1
            order[position] = b
            valid += 1
        first += count
        if valid == 0:
            continue
        best = order[0]
        if valid > 1 and cost[order[1]] - cost[best] < ambiguity_margin and ints[slot, INT_HAS_PREVIOUS] != 0:
            # The window cannot tell the mirrors apart: keep to the side of the previous fix.
            previous_x, previous_y = floats[slot, FLOAT_PREVIOUS], floats[slot, FLOAT_PREVIOUS + 1]
            nearest = math.inf
            for m in range(valid):
                distance = math.hypot(params[order[m], 0] - previous_x, params[order[m], 1] - previous_y)
                if m == 0 or distance < nearest:
                    best, nearest = order[m], distance
        chosen[r] = True
        fix_xy[r, 0], fix_xy[r, 1] = params[best, 0], params[best, 1]
        for i in range(2):
            for j in range(2):
                fix_covariance[r, i, j] = covariance[best, i, j]
        if with_offset:
            fix_offset[r] = params[best, 2]
            fix_offset_std[r] = math.sqrt(covariance[best, 2, 2])  # solvable: finite and >= 0
        floats[slot, FLOAT_PREVIOUS], floats[slot, FLOAT_PREVIOUS + 1] = fix_xy[r, 0], fix_xy[r, 1]
        ints[slot, INT_HAS_PREVIOUS] = 1
        _add_fix(ints, floats, fixes, slot, time_s, fix_xy[r, 0], fix_xy[r, 1])
        speed_sigma[r] = _speed_sigma(ints, floats, slot, speed_prior_mps, speed_min_fixes)
    # What the stationary fits leave out, for every new fix in one batch on the final windows.
    fixed = 0
    for r in range(rows):
        fixed += chosen[r]
    fit = np.empty((fixed, p))
    consider_p = np.empty((fixed, size, 3))
    consider_v = np.empty((fixed, size, 3))
    consider_d = np.empty((fixed, size))
    consider_s = np.empty((fixed, size))
    consider_t = np.empty((fixed, size))
    consider_n = np.empty((fixed, size))
    c = 0
    for r in range(rows):
        if not chosen[r]:
            continue
        _gather(ring, ints, slots[r], window_t, window_p, window_v, window_d, window_s, window_n)
        fit[c, 0], fit[c, 1] = fix_xy[r, 0], fix_xy[r, 1]
        if with_offset:
            fit[c, 2] = fix_offset[r]
        for m in range(size):
            for a in range(3):
                consider_p[c, m, a] = window_p[m, a]
                consider_v[c, m, a] = window_v[m, a]
            consider_d[c, m] = window_d[m]
            consider_s[c, m] = window_s[m]
            consider_t[c, m] = window_t[m] - window_t[size - 1]
            consider_n[c, m] = window_n[m]
        c += 1
    sensitivity = consider_kernel(fit, consider_p, consider_v, consider_d, consider_s, consider_t, consider_n,
                                  carrier_hz, emitter_altitude_m, offset_prior_sigma_hz, huber_k)  # fmt: skip
    return chosen, fix_xy, fix_covariance, fix_offset, fix_offset_std, speed_sigma, sensitivity
