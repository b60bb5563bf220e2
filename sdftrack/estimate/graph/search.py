"""The global start: a coarse-to-fine search for the emitter over all UAVs' buffered DFSs jointly.

Every DFS of the start buffer is compared with the model at each point of a polar grid round the
UAVs' centre, from ``init_search_min_range_m`` out to ``init_search_max_range_m`` (100 km) in
geometric range steps, so the spacing follows the scale on which the Doppler changes (range and
bearing). At each point the emitter's velocity (a moving model) and the carrier offset (when not
known) enter the DFSs linearly for a fixed position, so they are solved in closed form (weighted
least squares with their priors, then one Huber re-weighting): the grid is searched over position
only, with the other unknowns projected out. The lowest distinct local minima of that robust cost
are refined on a finer grid round each; the best points are the starts of the full robust fit
(:func:`~sdftrack.estimate.graph.initialise.fit_constant_velocity_track`). No upstream estimate is
needed, and none weights the candidates: only the fit to the data does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import wavelength_m
from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.least_squares import huber_cost, huber_weights

#: Grid points evaluated together (bounds the (points, rows, parameters) arrays to a few MB).
_CHUNK = 256


@dataclass(frozen=True)
class StartRows:
    """The buffered DFS rows a start is fitted to, stacked over epochs.

    Attributes
    ----------
    time_from_reference_s : ndarray (n,)
        Row time minus the reference time [s].
    uav_position_m, uav_velocity_mps : ndarray (n, 3)
        Reported UAV position [m] and velocity [m/s] of each row.
    doppler_hz, sigma_hz : ndarray (n,)
        Measured DFS and its assumed std [Hz].
    """

    time_from_reference_s: NDArray[np.float64]
    uav_position_m: NDArray[np.float64]
    uav_velocity_mps: NDArray[np.float64]
    doppler_hz: NDArray[np.float64]
    sigma_hz: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.doppler_hz)


def _linear_columns(context: TrackingContext) -> tuple[bool, bool]:
    """Which unknowns enter linearly at a fixed position: (emitter velocity, carrier offset)."""
    return (not context.stationary), context.estimates_offset


def projected_cost(
    points_m: NDArray[np.float64], rows: StartRows, context: TrackingContext, huber_k: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Robust cost of the DFSs at fixed emitter positions, velocity and offset solved in closed form.

    At a fixed position ``p`` the DFS is ``(v_uav - v) . u / lambda + o`` with ``u`` the unit vector
    UAV -> emitter: linear in the emitter velocity ``v`` and the offset ``o``. They are solved by
    weighted least squares with their priors (``ekf.initial_speed_sigma_mps``,
    ``carrier_offset_sigma_hz``), once plain and once with the Huber weights of the first
    solution's residuals (the emitter is taken as still over the buffer: a coarse model, which the
    full fit then refines).

    Parameters
    ----------
    points_m : ndarray (P, 2)
        Candidate emitter positions [m].
    rows : StartRows
    context : TrackingContext
    huber_k : float
        Huber threshold [sigmas].

    Returns
    -------
    cost : ndarray (P,)
        Sum of Huber rho of the normalised residuals, plus the priors' quadratic terms [-].
    linear : ndarray (P, 3)
        The solved ``[vx, vy, offset]`` at each point [m/s, m/s, Hz] (zeros where not estimated).
    """
    moving, offset = _linear_columns(context)
    inverse_wavelength = 1.0 / wavelength_m(context.carrier_hz)
    spec = context.spec
    prior_sigma = []
    if moving:
        prior_sigma += [spec.ekf.initial_speed_sigma_mps] * 2
    if offset:
        prior_sigma.append(spec.carrier_offset_sigma_hz)
    prior_information = 1.0 / np.square(np.array(prior_sigma, float))
    inverse_sigma = 1.0 / rows.sigma_hz
    costs, solutions = [], []
    for start in range(0, len(points_m), _CHUNK):
        points = points_m[start : start + _CHUNK]
        delta = np.empty((len(points), len(rows), 3))
        delta[..., 0:2] = points[:, None, :] - rows.uav_position_m[None, :, 0:2]
        delta[..., 2] = context.emitter_altitude_m - rows.uav_position_m[None, :, 2]
        unit = delta / np.linalg.norm(delta, axis=-1, keepdims=True)
        from_uav = np.einsum("pnk,nk->pn", unit, rows.uav_velocity_mps) * inverse_wavelength
        residual = (rows.doppler_hz - from_uav) * inverse_sigma
        columns = []
        if moving:
            columns += [-unit[..., 0] * inverse_wavelength, -unit[..., 1] * inverse_wavelength]
        if offset:
            columns.append(np.ones_like(residual))
        solution = np.zeros((len(points), 3))
        if columns:
            design = np.stack(columns, axis=-1) * inverse_sigma[None, :, None]
            weight = np.ones_like(residual)
            for _ in range(2):
                normal = np.einsum("pni,pn,pnj->pij", design, weight, design) + np.diag(prior_information)
                rhs = np.einsum("pni,pn,pn->pi", design, weight, residual)
                theta = np.linalg.solve(normal, rhs[..., None])[..., 0]
                weight = huber_weights(residual - np.einsum("pni,pi->pn", design, theta), huber_k)
            residual = residual - np.einsum("pni,pi->pn", design, theta)
            prior_term = 0.5 * np.sum(theta**2 * prior_information, axis=1)
            solution[:, [i for i, used in enumerate((moving, moving, offset)) if used]] = theta
        else:
            prior_term = np.zeros(len(points))
        costs.append(huber_cost(residual, huber_k) + prior_term)
        solutions.append(solution)
    return np.concatenate(costs), np.concatenate(solutions)


def _local_minima(cost: NDArray[np.float64], count: int) -> list[tuple[int, int]]:
    """The ``count`` lowest local minima of a (ranges, bearings) grid (bearings wrap round), lowest first."""
    padded = np.pad(cost, ((1, 1), (0, 0)), constant_values=np.inf)
    is_minimum = np.ones(cost.shape, bool)
    for dr in (-1, 0, 1):
        for db in (-1, 0, 1):
            if dr == 0 and db == 0:
                continue
            neighbour = np.roll(padded, db, axis=1)[1 + dr : 1 + dr + cost.shape[0]]
            is_minimum &= cost <= neighbour
    cells = np.argwhere(is_minimum)
    order = np.argsort(cost[is_minimum], kind="stable")[:count]
    return [(int(cells[i, 0]), int(cells[i, 1])) for i in order]


def search_starts(rows: StartRows, context: TrackingContext) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Starts for the full fit from a coarse-to-fine search of the projected cost (:func:`projected_cost`).

    The coarse grid is polar round the mean UAV position: ``init_search_bearings`` bearings and
    ranges from ``init_search_min_range_m`` to ``init_search_max_range_m`` in steps of the ratio
    ``init_search_range_ratio``. Round each of its ``init_search_candidates`` lowest local minima a
    finer polar grid (``init_search_refine_points`` per axis over the neighbouring cells) is
    evaluated and its best point kept.

    Returns
    -------
    starts : ndarray (K, 5)
        ``[x, y, vx, vy, offset]`` per start, best first [m, m, m/s, m/s, Hz].
    cost : ndarray (K,)
        Their projected cost [-].
    """
    spec = context.spec.graph
    huber_k = spec.init_fit_huber_threshold
    centre = rows.uav_position_m[:, 0:2].mean(axis=0)
    count = int(np.ceil(np.log(spec.init_search_max_range_m / spec.init_search_min_range_m) /
                        np.log(spec.init_search_range_ratio))) + 1  # fmt: skip
    log_ranges = np.linspace(np.log(spec.init_search_min_range_m), np.log(spec.init_search_max_range_m), count)
    bearings = np.linspace(0.0, 2 * np.pi, spec.init_search_bearings, endpoint=False)
    log_step = log_ranges[1] - log_ranges[0] if count > 1 else 0.0
    bearing_step = bearings[1] - bearings[0]

    def polar(log_range, bearing):
        radius = np.exp(log_range)
        return centre + np.column_stack([radius * np.cos(bearing), radius * np.sin(bearing)])

    grid_r, grid_b = np.meshgrid(log_ranges, bearings, indexing="ij")
    cost, _ = projected_cost(polar(grid_r.ravel(), grid_b.ravel()), rows, context, huber_k)
    cost = cost.reshape(grid_r.shape)
    offsets = np.linspace(-1.0, 1.0, spec.init_search_refine_points)
    fine_r, fine_b = np.meshgrid(offsets * log_step, offsets * bearing_step, indexing="ij")
    starts, costs = [], []
    for cell_r, cell_b in _local_minima(cost, spec.init_search_candidates):
        points = polar(log_ranges[cell_r] + fine_r.ravel(), bearings[cell_b] + fine_b.ravel())
        fine_cost, linear = projected_cost(points, rows, context, huber_k)
        best = int(np.argmin(fine_cost))
        starts.append([*points[best], *linear[best]])
        costs.append(fine_cost[best])
    order = np.argsort(costs, kind="stable")
    return np.array(starts, float).reshape(-1, 5)[order], np.array(costs, float)[order]
