"""Starting the graph: a multi-start fit of a straight track to the start buffer, its acceptance, priors, values.

The starts are the global search's (:mod:`~sdftrack.estimate.graph.search`), the last attempt's
solutions and any upstream estimates; each is the start of a robust fit of a straight track (plus
a constant offset) to every DFS of the start buffer. The lowest cost wins; it is accepted relative
to the geometry's own resolution (:func:`start_refusal`), and gives the online smoother's initial
values and its first prior.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import planar_doppler_and_jacobian
from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.graph.book import EpochRecord, FactorBook
from sdftrack.estimate.graph.motion_factors import motion_factor
from sdftrack.estimate.graph.search import StartRows, search_starts
from sdftrack.estimate.graph.track_start import TrackFit, fit_manoeuvring_track, offset_layout
from sdftrack.estimate.least_squares import huber_weights, robust_levenberg_marquardt, weighted_normal
from sdftrack.types import Estimate


@dataclass(frozen=True)
class InitialFit:
    """Outcome of the multi-start fit of a straight track to the start buffer, and what its acceptance reads.

    Attributes
    ----------
    state : ndarray (4,)
        ``[x, y, vx, vy]`` at the reference time [m, m, m/s, m/s].
    carrier_offset_hz : float
        Fitted constant carrier offset [Hz] (0 when not estimated).
    cost : float
        Robust (Huber) cost of the winner [-].
    position_std_m : float
        Worst-direction position std of the winner, its variance factor applied [m].
    candidate : str
        Name of the start the winner came from (an upstream estimate, ``search`` or ``previous``).
    position_covariance : ndarray (2, 2)
        The winner's position covariance, its variance factor applied [m^2].
    variance_factor : float
        The winner's mean Huber rho per row over its expectation for unit-variance residuals, at least 1 [-]:
        how much the data scatter more than their stated stds about the straight track.
    range_m : float
        Mean slant range from the winner to the buffered rows' UAV positions [m].
    ambiguity_cost : float
        Least robust cost above the winner's of a solution outside the winner's basin (``init_basin_chi2``),
        divided by the variance factor; inf when every solution fell in the winner's basin [-].
    solutions : ndarray (C, 4 or 5)
        Every start's fitted parameters (the next attempt refits them to the grown buffer).
    epochs : int
        Epochs in the start buffer [-].
    track : TrackFit or None
        The manoeuvring fit's states per epoch when the start is :func:`manoeuvring_start`'s (None: the
        straight track's); the initial values follow it.
    """

    state: NDArray[np.float64]
    carrier_offset_hz: float
    cost: float
    position_std_m: float
    candidate: str
    position_covariance: NDArray[np.float64]
    variance_factor: float
    range_m: float
    ambiguity_cost: float
    solutions: NDArray[np.float64]
    epochs: int
    track: TrackFit | None = None


def expected_huber_cost(k: float) -> float:
    """``E[rho(r)]`` of the Huber loss at threshold ``k`` [sigmas] for ``r ~ N(0, 1)`` [-]."""
    density = math.exp(-0.5 * k * k) / math.sqrt(2 * math.pi)
    inside = math.erf(k / math.sqrt(2))  # P(|r| <= k)
    return 0.5 * (inside - 2 * k * density) + 2 * k * density - 0.5 * k * k * (1 - inside)


def fit_constant_velocity_track(
    starts: NDArray[np.float64],
    time_from_reference_s: NDArray[np.float64],
    uav_position_m: NDArray[np.float64],
    uav_velocity_mps: NDArray[np.float64],
    doppler_hz: NDArray[np.float64],
    sigma_hz: NDArray[np.float64],
    context: TrackingContext,
    iterations: int,
    huber_k: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Robust Levenberg-Marquardt fit of a straight constant-velocity track from several starts at once.

    The track is ``p(t) = p + v t`` (``v = 0`` for a stationary emitter) around the reference time,
    plus a constant carrier offset when the context estimates one; it is fitted to DFS rows of
    several epochs with Huber weights, vectorised over the starts, by
    :func:`~sdftrack.estimate.least_squares.robust_levenberg_marquardt`.

    Parameters
    ----------
    starts : ndarray (C, 4) or (C, 5)
        Start parameters ``[x, y, vx, vy(, offset)]`` at the reference time.
    time_from_reference_s : ndarray (n,)
        Time of each row minus the reference time [s].
    uav_position_m, uav_velocity_mps : ndarray (n, 3)
        UAV position [m] and velocity [m/s] of each row.
    doppler_hz, sigma_hz : ndarray (n,)
        Measured DFS and its assumed std [Hz].
    context : TrackingContext
    iterations : int
        LM iterations [-].
    huber_k : float
        Huber threshold [sigmas].

    Returns
    -------
    params : ndarray (C, 4 or 5)
        Fitted parameters per start.
    cost : ndarray (C,)
        Robust cost per start (sum of Huber rho of the normalised residuals) [-].
    position_std_m : ndarray (C,)
        Position std of each fit along its worst direction [m].
    covariance : ndarray (C, m, m)
        Inverse of each fit's final (Huber-weighted) normal matrix over the free parameters, in the order
        ``x, y, (vx, vy,) (offset)`` [m^2, ...].
    """
    params = np.array(starts, float)
    n_start, n_param = params.shape
    free = np.ones(n_param, bool)
    if context.stationary:
        params[:, 2:4] = 0.0
        free[2:4] = False
    t = time_from_reference_s[None, :, None]

    def residuals(p):
        """Normalised residuals (C, n) and the model's Jacobian (C, n, 4) along the tracks ``p``."""
        states = np.concatenate(
            [p[:, None, 0:2] + t * p[:, None, 2:4], np.broadcast_to(p[:, None, 2:4], (n_start, t.shape[1], 2))], axis=-1
        )
        predicted, jacobian = planar_doppler_and_jacobian(
            states, uav_position_m, uav_velocity_mps, context.carrier_hz, context.emitter_altitude_m
        )
        if n_param > 4:
            predicted = predicted + p[:, 4:5]
        return (doppler_hz - predicted) / sigma_hz, jacobian

    def design_of(jacobian, r):
        # Chain rule to the track parameters: d/dv = d/dp * t + d/dv.
        columns = [jacobian[..., 0:2], jacobian[..., 0:2] * t + jacobian[..., 2:4]]
        if n_param > 4:
            columns.append(np.ones(r.shape + (1,)))
        return np.concatenate(columns, axis=-1)[..., free] / sigma_hz[None, :, None]

    fit = robust_levenberg_marquardt(residuals, design_of, params, free, iterations, huber_k)
    # Spread of the fit: the worst-direction position std from the final normal matrix.
    design = design_of(fit.model, fit.residual)
    weight = huber_weights(fit.residual, huber_k)
    normal = weighted_normal(design, weight) + 1e-12 * np.eye(free.sum())
    covariance = _inverse_or_infinite(normal)
    position_std = np.full(n_start, np.inf)
    finite = np.all(np.isfinite(covariance), axis=(1, 2))
    position_std[finite] = np.sqrt(np.linalg.eigvalsh(covariance[finite, 0:2, 0:2])[:, -1])
    return fit.params, fit.cost, position_std, covariance


def _inverse_or_infinite(normal: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of each normal matrix (C, m, m); an infinite one where a matrix is singular.

    A buffer that leaves a direction unresolved (rows of one UAV only, with stds of mHz next to which
    the regularisation vanishes) gives an exactly singular matrix: that start's spread is unbounded.
    """
    try:
        return np.linalg.inv(normal)
    except np.linalg.LinAlgError:
        out = np.full(normal.shape, np.inf)
        for index, matrix in enumerate(normal):
            try:
                out[index] = np.linalg.inv(matrix)
            except np.linalg.LinAlgError:
                continue  # singular: left infinite
        return out


def upstream_candidates(upstream: dict[str, Estimate]) -> list[tuple[str, Estimate]]:
    """Upstream estimates with a finite position, the fused means first.

    Only the stages the graph depends on (the windowed fixes and their means): the EKFs run only when
    asked for, and the graph's answer must not depend on what else was asked for.
    """
    names = ["weighted", "arithmetic", *sorted(n for n in upstream if n.startswith("windowed:"))]
    out = []
    for name in names:
        estimate = upstream.get(name)
        if estimate is not None and np.all(np.isfinite(estimate.position_m)):
            out.append((name, estimate))
    return out


def start_rows(book: FactorBook, buffered: list[EpochRecord], now_s: float) -> StartRows | None:
    """The buffered records' DFS rows with the stds in force, times relative to ``now_s`` (None if none)."""
    rows = [r for r in buffered if len(r.rows)]
    if not rows:
        return None
    return StartRows(
        np.concatenate([np.full(len(r.rows), r.time_s - now_s) for r in rows]),
        np.concatenate([r.rows.uav_position_m for r in rows]),
        np.concatenate([r.rows.uav_velocity_mps for r in rows]),
        np.concatenate([r.rows.doppler_hz for r in rows]),
        np.concatenate([book.assignment(r).sigma_hz for r in rows]),
    )


def multi_start_fit(
    context: TrackingContext,
    book: FactorBook,
    candidates: list[tuple[str, Estimate]],
    buffered: list[EpochRecord],
    now_s: float,
    previous: NDArray[np.float64] | None = None,
    search: bool = True,
) -> InitialFit | None:
    """Fit a straight track to the buffered DFSs from the global search's starts and any others; keep the best.

    Parameters
    ----------
    context : TrackingContext
    book : FactorBook
        Gives each buffered record's DFS stds in force.
    candidates : list of (str, Estimate)
        Upstream estimates, used only as further starts (:func:`upstream_candidates`).
    buffered : list of EpochRecord
        The epochs to fit (the start buffer).
    now_s : float
        Reference time of the fitted state [s].
    previous : ndarray (C, 4 or 5), optional
        The solutions of the last attempt (:attr:`InitialFit.solutions`), fitted again.
    search : bool
        Run the coarse-to-fine global search (:func:`~sdftrack.estimate.graph.search.search_starts`).
    """
    rows = start_rows(book, buffered, now_s)
    if rows is None:
        return None
    spec = context.spec.graph
    n_param = 5 if context.estimates_offset else 4
    starts, names = [], []
    if search:
        for start in search_starts(rows, context)[0]:
            starts.append(start[:n_param])
            names.append("search")
    if previous is not None:
        for start in previous:
            starts.append(np.asarray(start, float)[:n_param])
            names.append("previous")
    for name, estimate in candidates:
        start = np.zeros(n_param)
        start[:2] = estimate.position_m
        velocity_guess = estimate.state[2:4]
        start[2:4] = velocity_guess if np.all(np.isfinite(velocity_guess)) else 0.0
        if n_param > 4 and np.isfinite(estimate.carrier_offset_hz):
            start[4] = estimate.carrier_offset_hz
        starts.append(start)
        names.append(name)
    if not starts:
        return None
    params, cost, _, covariance = fit_constant_velocity_track(
        np.array(starts), rows.time_from_reference_s, rows.uav_position_m, rows.uav_velocity_mps,
        rows.doppler_hz, rows.sigma_hz, context, spec.init_fit_iterations, spec.init_fit_huber_threshold,
    )  # fmt: skip
    resolved = np.all(np.isfinite(covariance), axis=(1, 2))
    if not resolved.any():
        return None  # no start resolves the position: the buffer cannot give a start yet
    best = int(np.argmin(np.where(resolved, cost, np.inf)))
    factor = max(1.0, float(cost[best]) / (len(rows) * expected_huber_cost(spec.init_fit_huber_threshold)))
    position_covariance = covariance[best, 0:2, 0:2] * factor
    position_std = float(np.sqrt(np.linalg.eigvalsh(position_covariance)[-1]))
    # Other basins: solutions outside the winner's (scaled) position ellipse.
    offset = params[:, 0:2] - params[best, 0:2]
    distance = np.einsum("ci,ij,cj->c", offset, np.linalg.inv(position_covariance), offset)
    elsewhere = distance > spec.init_basin_chi2
    ambiguity = float(np.min(cost[elsewhere]) - cost[best]) / factor if elsewhere.any() else math.inf
    delta = np.empty((len(rows), 3))
    delta[:, 0:2] = params[best, 0:2] - rows.uav_position_m[:, 0:2]
    delta[:, 2] = context.emitter_altitude_m - rows.uav_position_m[:, 2]
    return InitialFit(
        state=params[best, :4].copy(),
        carrier_offset_hz=float(params[best, 4]) if n_param > 4 else 0.0,
        cost=float(cost[best]),
        position_std_m=position_std,
        candidate=names[best],
        position_covariance=position_covariance,
        variance_factor=factor,
        range_m=float(np.mean(np.linalg.norm(delta, axis=1))),
        ambiguity_cost=ambiguity,
        solutions=_distinct_solutions(params, cost, np.linalg.inv(position_covariance), spec),
        epochs=len({float(t) for t in rows.time_from_reference_s}),
    )


def _distinct_solutions(
    params: NDArray[np.float64], cost: NDArray[np.float64], information: NDArray[np.float64], spec
) -> NDArray[np.float64]:
    """The solutions kept for the next attempt: the cheapest of each basin, at most ``init_search_candidates``.

    Every start of an attempt (search minima, the last solutions, the upstream estimates) is refit at the
    next; without this, the kept set grows by the upstream estimates at every epoch the start waits (an
    eight-UAV run that waits a minute refits hundreds of copies of a few basins). Two solutions are one
    basin when their positions are within ``init_basin_chi2`` in the winner's position ``information``.
    """
    kept: list[int] = []
    for index in np.argsort(cost, kind="stable"):
        offsets = params[kept, 0:2] - params[index, 0:2]
        if kept and np.min(np.einsum("ci,ij,cj->c", offsets, information, offsets)) <= spec.init_basin_chi2:
            continue
        kept.append(int(index))
        if len(kept) == spec.init_search_candidates:
            break
    return params[kept].copy()


def manoeuvring_start(
    context: TrackingContext,
    book: FactorBook,
    buffered: list[EpochRecord],
    now_s: float,
    straight: InitialFit,
    previous: TrackFit | None = None,
    search: bool = True,
) -> InitialFit | None:
    """The start buffer solved as a manoeuvring track; the cheapest fit, as an :class:`InitialFit`.

    :func:`~sdftrack.estimate.graph.track_start.fit_manoeuvring_track` from the last attempt's fit
    ``previous`` (warm) and, when ``search`` or there is none, from ``init_track_starts`` of
    ``straight.solutions`` (cheapest first). Its covariance is the newest epoch's marginal of that fit (its
    variance factor applied), so the acceptance (:func:`start_refusal`, at ``init_track_max_relative_std``)
    reads the fit's own spread; its ambiguity compares the other fits outside its basin. None for a
    stationary emitter (the straight fit is its model), a run-long offset (no walk to smooth), or no
    resolved fit.
    """
    spec = context.spec.graph
    n_carrier = offset_layout(context)
    if context.stationary or n_carrier is None or spec.init_track_starts == 0:
        return None
    buffered = [r for r in buffered if now_s - r.time_s < spec.init_track_horizon_s]
    rows = start_rows(book, buffered, now_s)
    if rows is None:
        return None
    fits = []
    if previous is not None:
        fits.append(fit_manoeuvring_track(rows, context, straight.solutions[0], n_carrier, now_s, warm=previous))
    if search or previous is None:
        for start in straight.solutions[: spec.init_track_starts]:
            fits.append(fit_manoeuvring_track(rows, context, np.asarray(start, float), n_carrier, now_s))
    fits = [f for f in fits if f is not None and np.all(np.isfinite(f.last_covariance))]
    if not fits:
        return None
    best = min(fits, key=lambda f: f.cost)
    factor = max(1.0, best.doppler_cost / (len(rows) * expected_huber_cost(spec.init_fit_huber_threshold)))
    position_covariance = best.last_covariance[0:2, 0:2] * factor
    information = np.linalg.inv(position_covariance)
    ambiguity = math.inf
    for other in fits:
        offset = other.states[-1, 0:2] - best.states[-1, 0:2]
        if offset @ information @ offset > spec.init_basin_chi2:
            ambiguity = min(ambiguity, (other.cost - best.cost) / factor)
    index = np.searchsorted(best.times_s, rows.time_from_reference_s - 1e-9)
    delta = np.empty((len(rows), 3))
    delta[:, 0:2] = best.states[index, 0:2] - rows.uav_position_m[:, 0:2]
    delta[:, 2] = context.emitter_altitude_m - rows.uav_position_m[:, 2]
    return InitialFit(
        state=best.states[-1].copy(),
        carrier_offset_hz=float(best.offsets_hz[-1]),
        cost=best.cost,
        position_std_m=float(np.sqrt(np.linalg.eigvalsh(position_covariance)[-1])),
        candidate="manoeuvring track",
        position_covariance=position_covariance,
        variance_factor=factor,
        range_m=float(np.mean(np.linalg.norm(delta, axis=1))),
        ambiguity_cost=ambiguity,
        solutions=straight.solutions,
        epochs=len(best.times_s),
        track=best,
    )


def start_refusal(fit: InitialFit | None, spec) -> str | None:
    """Why the fit is not yet a start (None: accept it), relative to the geometry's own resolution.

    Accepted when the fit is well inside its linear regime (worst-direction std, its variance factor
    applied, below ``init_max_relative_std`` of the range) and unambiguous (every solution outside its
    basin costs at least ``init_ambiguity_cost`` more). ``spec`` is a
    :class:`~sdftrack.scenario.estimation_schema.GraphSpec`.
    """
    if fit is None:
        return "no usable DFS in the start buffer"
    name, limit = (
        ("init_max_relative_std", spec.init_max_relative_std)
        if fit.track is None
        else ("init_track_max_relative_std", spec.init_track_max_relative_std)
    )
    if not np.isfinite(fit.position_std_m) or fit.position_std_m > limit * fit.range_m:
        return (
            f"the start fit's position std ({fit.position_std_m:.3g} m over {fit.epochs} epochs) stayed above "
            f"{name} ({limit:g}) of its range ({fit.range_m:.3g} m)"
        )
    if fit.track is not None and fit.variance_factor > spec.init_track_max_variance_factor:
        return (
            f"the manoeuvring fit does not explain its data: variance factor {fit.variance_factor:.3g} above "
            f"init_track_max_variance_factor ({spec.init_track_max_variance_factor:g})"
        )
    if fit.ambiguity_cost < spec.init_ambiguity_cost:
        return (
            f"the start fit stayed ambiguous: another basin cost only {fit.ambiguity_cost:.3g} more "
            f"(init_ambiguity_cost {spec.init_ambiguity_cost:g})"
        )
    return None


def initial_priors(context: TrackingContext, record: EpochRecord, fit: InitialFit) -> list[gtsam.NonlinearFactor]:
    """Prior on the current state from the accepted fit, and the carrier offset's (and drift rate's) prior when
    it is estimated.

    Position: the fit's position and covariance (variance factor applied), its std times
    ``init_prior_inflation`` (the prior comes from the DFSs the graph then holds). Velocity: the fit's,
    std ``ekf.initial_speed_sigma_mps``; a stationary emitter: zero, std ``stationary_velocity_sigma_mps``.
    """
    spec = context.spec.graph
    covariance = np.zeros((4, 4))
    covariance[0:2, 0:2] = fit.position_covariance * spec.init_prior_inflation**2
    if context.stationary:
        mean = np.array([*fit.state[:2], 0.0, 0.0])
        speed_std = spec.stationary_velocity_sigma_mps
    else:
        mean = fit.state.copy()
        speed_std = context.spec.ekf.initial_speed_sigma_mps
    covariance[2, 2] = covariance[3, 3] = speed_std**2
    priors: list[gtsam.NonlinearFactor] = [
        gtsam.PriorFactorVector(record.state_key, mean, gtsam.noiseModel.Gaussian.Covariance(covariance))
    ]
    if record.offset_key is not None:
        noise = gtsam.noiseModel.Isotropic.Sigma(1, context.spec.carrier_offset_sigma_hz)
        priors.append(gtsam.PriorFactorDouble(record.offset_key, 0.0, noise))
    if record.drift_key is not None:
        noise = gtsam.noiseModel.Isotropic.Sigma(1, spec.carrier_drift_sigma_hz_per_s)
        priors.append(gtsam.PriorFactorDouble(record.drift_key, 0.0, noise))
    return priors


def track_values(fit: InitialFit, records: list[EpochRecord], now_s: float) -> gtsam.Values:
    """Initial values along the fitted track (biases at zero)."""
    values = gtsam.Values()
    for record in records:
        insert_track_values(values, fit, record, now_s)
    return values


def _track_at(fit: InitialFit, dt: float) -> tuple[NDArray[np.float64], float, float]:
    """The fitted state, offset and drift rate at ``dt`` from the reference time: the manoeuvring fit's epoch
    when it has one there, else the straight extrapolation from the nearest end of the fitted track."""
    track = fit.track
    if track is None:
        return np.array([*(fit.state[:2] + dt * fit.state[2:4]), *fit.state[2:4]]), fit.carrier_offset_hz, 0.0
    index = int(np.clip(np.searchsorted(track.times_s, dt - 1e-6), 0, len(track.times_s) - 1))
    state = track.states[index]
    gap = dt - track.times_s[index]
    if abs(gap) > 1e-6:  # outside the buffer (older records, kept for the smoother): extrapolated
        state = np.array([*(state[:2] + gap * state[2:4]), *state[2:4]])
    return (
        state.copy(),
        float(track.offsets_hz[index] + gap * track.drifts_hz_per_s[index]),
        float(track.drifts_hz_per_s[index]),
    )


def insert_track_values(values: gtsam.Values, fit: InitialFit, record: EpochRecord, now_s: float) -> None:
    """Insert one record's initial values along the fitted track into ``values`` (biases at zero)."""
    state, offset, drift = _track_at(fit, record.time_s - now_s)
    for key, kind in record.new_keys.items():
        if kind == "state":
            values.insert(key, state)
        elif kind == "offset":
            values.insert(key, offset)
        elif kind == "drift":
            values.insert(key, drift)
        else:
            values.insert(key, 0.0)
    if not values.exists(record.state_key):  # a stationary emitter's one state, created before the buffer
        values.insert(record.state_key, np.array([*fit.state[:2], 0.0, 0.0]))
    if record.offset_key is not None and not values.exists(record.offset_key):
        values.insert(record.offset_key, fit.carrier_offset_hz)


def first_motion_factors(context: TrackingContext, fit: InitialFit, records: list[EpochRecord], now_s: float):
    """The first system's motion factors where a manoeuvring start chose a manoeuvre: record index -> factor.

    The buffered records carry plain CV steps; a turn the start followed would be fought by them in the first
    system (fast-t03 run 0: the start 36 m off, the first estimate 1 km off). Steps the fit took as a jump or
    a turn get that component's factor instead (CV plus the velocity jump); empty for a straight start.
    """
    track = fit.track
    if track is None:
        return {}
    out = {}
    times = track.times_s
    for previous, record in itertools.pairwise(records):
        index = int(np.searchsorted(times, record.time_s - now_s - 1e-6))
        if index == 0 or index >= len(times) or abs(times[index] - (record.time_s - now_s)) > 1e-6:
            continue
        if abs(times[index - 1] - (previous.time_s - now_s)) > 1e-6:
            continue  # the previous record had no rows: its step is not the fit's
        jump = float(track.step_jump_sigma_mps[index - 1])
        if jump > 0:
            dt_s = max(record.time_s - previous.time_s, 1e-6)
            accel = context.spec.accel_sigma
            out[record.index] = motion_factor(previous.state_key, record.state_key, dt_s, accel, jump)
    return out
