"""Starting the graph: a multi-start fit of a straight track to the buffered DFSs, the priors, the initial values.

The upstream estimates (fused means, per-UAV EKFs and windowed fixes) and a grid around them (or,
with none, a blind grid round the UAVs) are each the start of a robust fit of a constant-velocity
track; the best fit gives the online smoother's initial values, and the upstream fixes its prior.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import planar_doppler_and_jacobian
from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.graph.book import EpochRecord, FactorBook
from sdftrack.estimate.graph.keys import state_key
from sdftrack.estimate.least_squares import huber_weights, robust_levenberg_marquardt, weighted_normal
from sdftrack.types import Estimate


@dataclass(frozen=True)
class InitialFit:
    """Outcome of the multi-start fit of a constant-velocity track to the buffered DFSs.

    Attributes
    ----------
    state : ndarray (4,)
        ``[x, y, vx, vy]`` at the reference time [m, m, m/s, m/s].
    carrier_offset_hz : float
        Fitted constant carrier offset [Hz] (0 when not estimated).
    cost : float
        Robust (Huber) cost of the winner [-].
    position_std_m : float
        Worst-direction position std of the winner [m].
    candidate : str
        Name of the start the winner came from (an upstream estimate, ``grid`` or ``graph``).
    """

    state: NDArray[np.float64]
    carrier_offset_hz: float
    cost: float
    position_std_m: float
    candidate: str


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
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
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
    position_covariance = np.linalg.inv(normal)[:, 0:2, 0:2]
    position_std = np.sqrt(np.linalg.eigvalsh(position_covariance)[:, -1])
    return fit.params, fit.cost, position_std


def start_grid(points: NDArray[np.float64], count: int, spec) -> NDArray[np.float64]:
    """About ``count`` start positions on a square grid covering ``points`` [m] with a margin.

    The half-width is the points' largest offset from their median plus ``spec.init_grid_margin_m``, clipped
    to ``[spec.init_grid_min_half_width_m, spec.init_grid_max_half_width_m]`` (a
    :class:`~sdftrack.scenario.schema.GraphSpec`).
    """
    if count <= 0 or len(points) == 0:
        return np.zeros((0, 2))
    centre = np.median(points, axis=0)
    half_width = np.clip(
        np.max(np.abs(points - centre)) + spec.init_grid_margin_m,
        spec.init_grid_min_half_width_m,
        spec.init_grid_max_half_width_m,
    )
    side = max(int(np.sqrt(count)), 2)
    axis = np.linspace(-half_width, half_width, side)
    grid_x, grid_y = np.meshgrid(axis, axis)
    return centre + np.column_stack([grid_x.ravel(), grid_y.ravel()])


def upstream_candidates(upstream: dict[str, Estimate]) -> list[tuple[str, Estimate]]:
    """Upstream estimates with a finite position, the fused means first."""
    order = ["weighted", "arithmetic"]
    names = (
        order
        + sorted(n for n in upstream if n.startswith("ekf:"))
        + sorted(n for n in upstream if n.startswith("windowed:"))
    )
    out = []
    for name in names:
        estimate = upstream.get(name)
        if estimate is not None and np.all(np.isfinite(estimate.position_m)):
            out.append((name, estimate))
    return out


def multi_start_fit(
    context: TrackingContext,
    book: FactorBook,
    candidates: list[tuple[str, Estimate]],
    buffered: list[EpochRecord],
    now_s: float,
    region: NDArray[np.float64] | None = None,
) -> InitialFit | None:
    """Fit a straight track to the buffered DFSs from every candidate and a grid around them; keep the best.

    Parameters
    ----------
    context : TrackingContext
    book : FactorBook
        Gives each buffered record's DFS stds in force.
    candidates : list of (str, Estimate)
        Upstream starts (:func:`upstream_candidates`).
    buffered : list of EpochRecord
        The epochs to fit.
    now_s : float
        Reference time of the fitted state [s].
    region : ndarray (2, 2), optional
        Corner points of a blind search square [m]; default: the grid covers the candidates.
    """
    rows = [r for r in buffered if len(r.rows)]
    if not rows:
        return None
    time_rel = np.concatenate([np.full(len(r.rows), r.time_s - now_s) for r in rows])
    position = np.concatenate([r.rows.uav_position_m for r in rows])
    velocity = np.concatenate([r.rows.uav_velocity_mps for r in rows])
    doppler = np.concatenate([r.rows.doppler_hz for r in rows])
    sigma = np.concatenate([book.assignment(r).sigma_hz for r in rows])
    n_param = 5 if context.estimates_offset else 4
    starts, names = [], []
    for name, estimate in candidates:
        start = np.zeros(n_param)
        start[:2] = estimate.position_m
        velocity_guess = estimate.state[2:4]
        start[2:4] = velocity_guess if np.all(np.isfinite(velocity_guess)) else 0.0
        if n_param > 4 and np.isfinite(estimate.carrier_offset_hz):
            start[4] = estimate.carrier_offset_hz
        starts.append(start)
        names.append(name)
    # A grid over the region of the candidates: the upstream fixes may be km off, or mirrored.
    around = np.array([s[:2] for s in starts]) if region is None else region
    # A blind search covers a wider square: more starts keep the spacing near a few hundred metres.
    spec = context.spec.graph
    count = spec.init_grid_points * (spec.init_blind_grid_factor if region is not None else 1)
    for point in start_grid(around, count, spec):
        start = np.zeros(n_param)
        start[:2] = point
        starts.append(start)
        names.append("grid")
    params, cost, position_std = fit_constant_velocity_track(
        np.array(starts), time_rel, position, velocity, doppler, sigma, context,
        spec.init_fit_iterations, spec.init_fit_huber_threshold,
    )  # fmt: skip
    best = int(np.argmin(cost))
    offset = float(params[best, 4]) if n_param > 4 else 0.0
    return InitialFit(params[best, :4].copy(), offset, float(cost[best]), float(position_std[best]), names[best])


def initial_priors(
    context: TrackingContext,
    candidates: list[tuple[str, Estimate]],
    record: EpochRecord,
    fit: InitialFit,
    blind: bool = False,
) -> list[gtsam.NonlinearFactor]:
    """Prior on the current state: the fused upstream position, its std the reported one plus the spread
    of the per-UAV fixes around it (floored); after a blind search, the fit with a fraction of the search radius.
    Also the carrier offset's prior when it is estimated."""
    spec = context.spec.graph
    named = dict(candidates)
    fused = named.get("weighted") or named.get("arithmetic")
    if fused is None:
        fused = Estimate(record.time_s, fit.state, np.full((4, 4), np.nan))
    per_uav = np.array([e.position_m for n, e in candidates if ":" in n]).reshape(-1, 2)
    spread = np.mean(np.sum((per_uav - fused.position_m) ** 2, axis=1)) / 2 if len(per_uav) > 1 else 0.0
    reported = np.trace(fused.covariance[:2, :2]) / 2
    variance = spread + (reported if np.isfinite(reported) else 0.0)
    position_std = max(np.sqrt(variance), spec.init_position_std_floor_m)
    if blind:
        position_std = max(position_std, spec.init_blind_prior_fraction * spec.init_search_radius_m)
    speed_std = spec.stationary_tie_sigma if context.stationary else context.spec.ekf.initial_speed_sigma_mps
    mean = np.array([*fused.position_m, 0.0, 0.0])
    sigmas = np.array([position_std, position_std, speed_std, speed_std])
    priors: list[gtsam.NonlinearFactor] = [
        gtsam.PriorFactorVector(state_key(record.index), mean, gtsam.noiseModel.Diagonal.Sigmas(sigmas))
    ]
    if record.offset_key is not None:
        noise = gtsam.noiseModel.Isotropic.Sigma(1, context.spec.carrier_offset_sigma_hz)
        priors.append(gtsam.PriorFactorDouble(record.offset_key, 0.0, noise))
    return priors


def track_values(fit: InitialFit, records: list[EpochRecord], now_s: float) -> gtsam.Values:
    """Initial values along the fitted straight track (biases at zero)."""
    values = gtsam.Values()
    for record in records:
        for key, kind in record.new_keys.items():
            if kind == "state":
                dt = record.time_s - now_s
                values.insert(key, np.array([*(fit.state[:2] + dt * fit.state[2:4]), *fit.state[2:4]]))
            elif kind == "offset":
                values.insert(key, fit.carrier_offset_hz)
            else:
                values.insert(key, 0.0)
        if record.offset_key is not None and not values.exists(record.offset_key):
            values.insert(record.offset_key, fit.carrier_offset_hz)
    return values
