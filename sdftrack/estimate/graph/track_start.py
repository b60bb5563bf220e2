"""A start that follows turns: the start buffer solved as a small batch smoother with the graph's own motion model.

The straight-track fit (:mod:`~sdftrack.estimate.graph.initialise`) is the most informative start while the
emitter keeps its course, but a fast turning emitter does not: its residuals about any straight line are
large, the variance factor widens the fit and the start is refused for minutes. Here every buffered epoch
has its own state ``[x, y, vx, vy]`` (and, with an unknown carrier, its own offset and drift rate), tied by
the graph's own motion model: the max-mixture of steady CV (``accel_sigma``), a stop-and-go velocity jump
and a turn whose std scales with the speed (:func:`~sdftrack.estimate.graph.motion_factors.manoeuvre_components`),
and the carrier's two-state random walk. The DFSs enter with Huber weights; the problem is block
tridiagonal, so each Gauss-Newton step is a banded Cholesky solve. The horizon grows from the newest
``init_track_segment_s`` back to all the rows given (the newest ``init_track_horizon_s`` of the buffer,
:func:`~sdftrack.estimate.graph.initialise.manoeuvring_start`), each stage warm-started from the last (a
turning track is far from the straight line it starts on). The start is then accepted on this fit's own
covariance at the newest epoch, as the straight one is (:func:`~sdftrack.estimate.graph.initialise.start_refusal`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import LinAlgError, cho_solve_banded, cholesky_banded

from sdftrack.doppler import planar_doppler_and_jacobian
from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.damped_steps import DampingSchedule, damped_descent
from sdftrack.estimate.graph.search import StartRows
from sdftrack.estimate.least_squares import huber_cost, huber_weights


@dataclass(frozen=True)
class TrackFit:
    """A manoeuvring-track fit of the start buffer.

    Attributes
    ----------
    times_s : ndarray (K,)
        Epoch times relative to the reference time [s].
    states : ndarray (K, 4)
        ``[x, y, vx, vy]`` per epoch [m, m, m/s, m/s].
    offsets_hz, drifts_hz_per_s : ndarray (K,)
        Carrier offset [Hz] and drift rate [Hz/s] per epoch (zeros when not estimated).
    cost : float
        Robust cost: Huber rho of the DFSs plus the motion mixture's and the carrier's terms [-].
    doppler_cost : float
        The DFSs' share of it (sum of Huber rho) [-].
    last_covariance : ndarray (m, m)
        Covariance of the newest epoch's variables (state first), before any variance factor [m^2, ...].
    reference_s : float
        The reference time [s].
    step_jump_sigma_mps : ndarray (K-1,)
        Per step between consecutive epochs, the velocity-jump std per axis of the motion component the fit
        chose (0: steady CV) [m/s]: the graph's first system uses the same (:func:`first_motion_factors`).
    """

    times_s: NDArray[np.float64]
    states: NDArray[np.float64]
    offsets_hz: NDArray[np.float64]
    drifts_hz_per_s: NDArray[np.float64]
    cost: float
    doppler_cost: float
    last_covariance: NDArray[np.float64]
    reference_s: float
    step_jump_sigma_mps: NDArray[np.float64]


def offset_layout(context: TrackingContext) -> int | None:
    """Carrier variables per epoch: 0 (carrier known), 1 (offset walk), 2 (offset and drift rate); None when the
    graph holds one offset for the whole run (no per-epoch link to smooth it with)."""
    if not context.estimates_offset:
        return 0
    if context.spec.graph.carrier_drift_sigma_hz_per_s > 0:
        return 2
    return 1 if context.spec.carrier_offset_walk_hz_per_sqrt_s > 0 else None


class _Problem:
    """The banded least-squares problem of one horizon: epochs, rows and the fixed model parts."""

    def __init__(self, rows: StartRows, context: TrackingContext, n_carrier: int) -> None:
        self.context = context
        self.spec = context.spec
        self.times, self.epoch = np.unique(rows.time_from_reference_s, return_inverse=True)
        self.rows = rows
        self.n_carrier = n_carrier
        self.m = 4 + n_carrier
        self.k = len(self.times)
        self.dt = np.maximum(np.diff(self.times), 1e-6)

        self.carrier_blocks = self._carrier_blocks()

    # The carrier's steps are linear and fixed: whitened rows ``A x_prev + B x_cur``.
    def _carrier_blocks(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(A, B)`` (S, m, m) of the carrier links, whitened (zero rows beyond the carrier's)."""
        graph = self.spec.graph
        walk = self.spec.carrier_offset_walk_hz_per_sqrt_s
        a = np.zeros((len(self.dt), self.m, self.m))
        b = np.zeros((len(self.dt), self.m, self.m))
        dt = self.dt
        if self.n_carrier == 2:
            drift_walk = graph.carrier_drift_walk_hz_per_s_per_sqrt_s
            offset_sigma = np.sqrt(walk**2 * dt + drift_walk**2 * dt**3 / 3.0)
            a[:, 4, 4], a[:, 4, 5], b[:, 4, 4] = -1.0 / offset_sigma, -dt / offset_sigma, 1.0 / offset_sigma
            drift_sigma = drift_walk * np.sqrt(dt)
            a[:, 5, 5], b[:, 5, 5] = -1.0 / drift_sigma, 1.0 / drift_sigma
        elif self.n_carrier == 1:
            sigma = walk * np.sqrt(dt)
            a[:, 4, 4], b[:, 4, 4] = -1.0 / sigma, 1.0 / sigma
        return a, b

    def first_prior(self) -> NDArray[np.float64]:
        """Diagonal information of the first epoch's priors: velocity (``ekf.initial_speed_sigma_mps``), offset
        (``carrier_offset_sigma_hz``) and drift rate (``carrier_drift_sigma_hz_per_s``), all centred on zero."""
        information = np.zeros(self.m)
        information[2:4] = self.spec.ekf.initial_speed_sigma_mps**-2.0
        if self.n_carrier:
            information[4] = self.spec.carrier_offset_sigma_hz**-2.0
        if self.n_carrier == 2:
            information[5] = self.spec.graph.carrier_drift_sigma_hz_per_s**-2.0
        return information


def _motion_choice(problem: _Problem, states: NDArray[np.float64]):
    """Per step the likeliest component of the graph's motion mixture at ``states``, all steps at once.

    The components are :func:`~sdftrack.estimate.graph.motion_factors.manoeuvre_components`' (steady CV, CV
    plus a stop-and-go jump, CV plus a turn whose std scales with the speed before the step), written for
    arrays of steps. Returns ``(A, B, cost, r)``: whitened blocks (S, 4, 4), each step's ``0.5 |r|^2`` plus
    the component's constant (S,), and the whitened residuals (S, 4).
    """
    graph = problem.spec.graph
    dt = problem.dt
    q = problem.spec.accel_sigma**2
    eye = np.eye(2)

    def block(a, b, c):
        return np.block([[a * eye, b * eye], [b * eye, c * eye]])

    steady = q * np.stack([block(t**3 / 3, t**2 / 2, t) for t in dt])
    options = [(steady, np.ones(len(dt)), np.zeros(len(dt)))]
    if graph.manoeuvre_rate_per_s > 0:
        jump_shape = np.stack([block(t**2 / 3, t / 2, 1.0) for t in dt])
        jump_p = -np.expm1(-graph.manoeuvre_rate_per_s * dt)
        speed = np.hypot(states[:-1, 2], states[:-1, 3])
        turn_sigma = np.hypot(graph.manoeuvre_velocity_sigma_mps, graph.manoeuvre_turn_speed_ratio * speed)
        turn_p = -np.expm1(-graph.manoeuvre_turn_rate_per_s * dt) if graph.manoeuvre_turn_rate_per_s > 0 else 0 * dt
        jump_sigma = np.full(len(dt), graph.manoeuvre_velocity_sigma_mps)
        options = [
            (steady, 1.0 - jump_p - turn_p, np.zeros(len(dt))),
            (steady + jump_sigma[:, None, None] ** 2 * jump_shape, jump_p, jump_sigma),
        ]
        if graph.manoeuvre_turn_rate_per_s > 0:
            options.append((steady + turn_sigma[:, None, None] ** 2 * jump_shape, turn_p, turn_sigma))
    transition = np.broadcast_to(np.eye(4), (len(dt), 4, 4)).copy()
    transition[:, 0, 2] = transition[:, 1, 3] = dt
    error = states[1:] - np.einsum("sij,sj->si", transition, states[:-1])
    best = None
    for covariance, probability, sigma in options:
        cholesky = np.linalg.cholesky(covariance)
        whitening = np.linalg.inv(cholesky)
        residual = np.einsum("sij,sj->si", whitening, error)
        constant = np.sum(np.log(np.diagonal(cholesky, axis1=1, axis2=2)), axis=1) - np.log(probability)
        total = 0.5 * np.sum(residual**2, axis=1) + constant
        if best is None:
            best = [-whitening @ transition, whitening, total, residual, sigma.copy()]
            continue
        better = total < best[2]
        best[0][better] = (-whitening @ transition)[better]
        best[1][better] = whitening[better]
        best[2] = np.where(better, total, best[2])
        best[3][better] = residual[better]
        best[4][better] = sigma[better]
    return best


def _evaluate(problem: _Problem, x: NDArray[np.float64], huber_k: float):
    """Whitened DFS residuals and Jacobians (n, m) of the rows at the epochs' variables ``x`` (K, m)."""
    rows, context = problem.rows, problem.context
    at = x[problem.epoch]
    predicted, jacobian = planar_doppler_and_jacobian(
        at[:, :4], rows.uav_position_m, rows.uav_velocity_mps, context.carrier_hz, context.emitter_altitude_m
    )
    design = np.zeros((len(rows), problem.m))
    design[:, :4] = jacobian[:, :4]
    if problem.n_carrier:
        predicted = predicted + at[:, 4]
        design[:, 4] = 1.0
    residual = (predicted - rows.doppler_hz) / rows.sigma_hz
    return residual, design / rows.sigma_hz[:, None]


def _total_cost(problem: _Problem, x, huber_k, prior_information) -> tuple[float, float]:
    residual, _ = _evaluate(problem, x, huber_k)
    doppler = float(huber_cost(residual[None], huber_k)[0])
    motion = float(np.sum(_motion_choice(problem, x[:, :4])[2]))
    carrier = 0.0
    if problem.n_carrier:
        a, b = problem.carrier_blocks
        r = np.einsum("sij,sj->si", a, x[:-1]) + np.einsum("sij,sj->si", b, x[1:])
        carrier = 0.5 * float(np.sum(r**2))
    prior = 0.5 * float(np.sum(prior_information * x[0] ** 2))
    return doppler + motion + carrier + prior, doppler


def _normal_equations(problem: _Problem, x, huber_k, prior_information):
    """Block-tridiagonal Gauss-Newton system at ``x``: diagonal blocks (K, m, m), the blocks above them
    (K-1, m, m) and the gradient (K, m)."""
    m = problem.m
    residual, design = _evaluate(problem, x, huber_k)
    weight = huber_weights(residual, huber_k)
    diagonal = np.zeros((problem.k, m, m))
    np.add.at(diagonal, problem.epoch, np.einsum("ni,n,nj->nij", design, weight, design))
    gradient = np.zeros((problem.k, m))
    np.add.at(gradient, problem.epoch, design * (weight * residual)[:, None])
    upper = np.zeros((problem.k - 1, m, m))
    a, b, _, r, _ = _motion_choice(problem, x[:, :4])
    terms = [(a, b, r, slice(0, 4))]
    if problem.n_carrier:
        ca, cb = problem.carrier_blocks
        cr = np.einsum("sij,sj->si", ca, x[:-1]) + np.einsum("sij,sj->si", cb, x[1:])
        terms.append((ca, cb, cr, slice(0, m)))
    for a, b, r, part in terms:
        at = np.transpose(a, (0, 2, 1))
        bt = np.transpose(b, (0, 2, 1))
        diagonal[:-1, part, part] += at @ a
        diagonal[1:, part, part] += bt @ b
        upper[:, part, part] += at @ b
        gradient[:-1, part] += np.einsum("sji,sj->si", a, r)
        gradient[1:, part] += np.einsum("sji,sj->si", b, r)
    diagonal[0] += np.diag(prior_information)
    gradient[0] += prior_information * x[0]
    return diagonal, upper, gradient


def _banded(diagonal, upper, damping: float) -> NDArray[np.float64]:
    """Upper banded storage (for :func:`scipy.linalg.cholesky_banded`) of the block-tridiagonal matrix, its
    diagonal scaled by ``1 + damping`` (Levenberg-Marquardt)."""
    k, m, _ = diagonal.shape
    n = k * m
    bandwidth = 2 * m - 1
    out = np.zeros((bandwidth + 1, n))
    rows, cols = np.triu_indices(m)
    base = np.arange(k)[:, None] * m
    values = diagonal[:, rows, cols].copy()
    values[:, rows == cols] *= 1.0 + damping
    values[:, rows == cols] += 1e-12
    out[(bandwidth + rows - cols)[None, :].repeat(k, 0), (base + cols[None, :])] = values
    rows, cols = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    rows, cols = rows.ravel(), cols.ravel() + m
    base = np.arange(k - 1)[:, None] * m
    out[(bandwidth + rows - cols)[None, :].repeat(k - 1, 0), (base + cols[None, :])] = upper.reshape(k - 1, -1)
    return out


def _solve_horizon(problem: _Problem, x, context: TrackingContext, iterations: int):
    """Levenberg-Marquardt on one horizon from ``x`` (K, m); the solution and its final Cholesky factor (or None)."""
    spec = context.spec.graph
    huber_k = spec.init_fit_huber_threshold
    prior_information = problem.first_prior()
    tolerance = spec.init_track_tolerance

    def damped_step(at, system, damping: float):
        diagonal, upper, gradient = system
        try:
            factor = cholesky_banded(_banded(diagonal, upper, damping))
        except LinAlgError:
            return None
        candidate = at - cho_solve_banded((factor, False), gradient.ravel()).reshape(at.shape)
        return candidate, _total_cost(problem, candidate, huber_k, prior_information)[0]

    x = damped_descent(
        x,
        _total_cost(problem, x, huber_k, prior_information)[0],
        lambda at: _normal_equations(problem, at, huber_k, prior_information),
        damped_step,
        # Stalled at a damping of 1e8 itself (the ceiling is the float just below it).
        schedule=DampingSchedule(initial=1e-3, floor=1e-9, ceiling=math.nextafter(1e8, 0.0)),
        max_iterations=iterations,
        converged=lambda old, new: not old - new > tolerance * max(old, 1.0),
    ).x
    diagonal, upper, _ = _normal_equations(problem, x, huber_k, prior_information)
    try:
        return x, cholesky_banded(_banded(diagonal, upper, 0.0))
    except LinAlgError:
        return None


def warm_values(previous: TrackFit, times_s: NDArray[np.float64], reference_s: float) -> NDArray[np.float64]:
    """Initial values (K, m) at ``times_s`` (relative to ``reference_s``) from the last attempt's fit: its
    epoch where it has one, else the straight extrapolation of its nearest end."""
    absolute = previous.times_s + previous.reference_s
    wanted = times_s + reference_s
    index = np.clip(np.searchsorted(absolute, wanted - 1e-6), 0, len(absolute) - 1)
    gap = wanted - absolute[index]
    x = np.column_stack([previous.states[index], previous.offsets_hz[index], previous.drifts_hz_per_s[index]])
    x[:, 0:2] += gap[:, None] * x[:, 2:4]
    x[:, 4] += gap * x[:, 5]
    return x


def fit_manoeuvring_track(
    rows: StartRows,
    context: TrackingContext,
    start: NDArray[np.float64],
    n_carrier: int,
    reference_s: float,
    warm: TrackFit | None = None,
) -> TrackFit | None:
    """Fit the manoeuvring track to the buffered rows (times relative to ``reference_s``).

    From a straight-track solution ``start`` (4 or 5 params) the horizon grows backwards from the newest
    ``init_track_segment_s`` in steps of that length, the epochs a stage adds starting on the earliest
    state's straight extrapolation. From the last attempt's fit ``warm`` (the buffer grew by an epoch) the
    whole buffer is solved at once. None when the final system is singular.
    """
    spec = context.spec.graph
    times = np.unique(rows.time_from_reference_s)
    m = 4 + n_carrier
    if warm is not None:
        problem = _Problem(rows, context, n_carrier)
        result = _solve_horizon(problem, warm_values(warm, times, reference_s)[:, :m], context,
                                spec.init_track_iterations)  # fmt: skip
        if result is None:
            return None
        return _track_fit(problem, *result, reference_s)
    # Initial values: the straight track (offset from the start; drift zero).
    x_all = np.zeros((len(times), m))
    x_all[:, 0:2] = start[None, 0:2] + times[:, None] * start[None, 2:4]
    x_all[:, 2:4] = start[2:4]
    if n_carrier and len(start) > 4:
        x_all[:, 4] = start[4]
    horizon = spec.init_track_segment_s
    earliest = times[0]
    solved = None
    while True:
        lower = max(earliest, times[-1] - horizon)
        keep = rows.time_from_reference_s >= lower - 1e-9
        sub = StartRows(*(np.asarray(getattr(rows, f))[keep] for f in StartRows.__dataclass_fields__))
        problem = _Problem(sub, context, n_carrier)
        first = int(np.searchsorted(times, problem.times[0] - 1e-9))
        x = x_all[first:].copy()
        if solved is not None:
            added = len(x) - len(solved)
            x[added:] = solved
            # New epochs: back along the earliest solved state's velocity.
            x[:added, 0:2] = solved[0, 0:2] + (problem.times[:added, None] - problem.times[added]) * solved[0, 2:4]
            x[:added, 2:] = solved[0, 2:]
        result = _solve_horizon(problem, x, context, spec.init_track_iterations)
        if result is None:
            return None
        solved, factor = result
        if lower <= earliest:
            break
        horizon += spec.init_track_segment_s
    return _track_fit(problem, solved, factor, reference_s)


def _track_fit(problem: _Problem, solved, factor, reference_s: float) -> TrackFit:
    """The :class:`TrackFit` of a solved horizon: the newest epoch's covariance from the Cholesky factor."""
    m = problem.m
    n = m * problem.k
    unit = np.zeros((n, m))
    unit[n - m :, :] = np.eye(m)
    last_covariance = cho_solve_banded((factor, False), unit)[n - m :, :]
    huber_k = problem.context.spec.graph.init_fit_huber_threshold
    cost, doppler = _total_cost(problem, solved, huber_k, problem.first_prior())
    offsets = solved[:, 4] if problem.n_carrier else np.zeros(problem.k)
    drifts = solved[:, 5] if problem.n_carrier == 2 else np.zeros(problem.k)
    jump = _motion_choice(problem, solved[:, :4])[4]
    return TrackFit(
        problem.times, solved[:, :4].copy(), offsets, drifts, cost, doppler, last_covariance, reference_s, jump
    )
