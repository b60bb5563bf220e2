"""The classic windowed SDF solver: the closed form of the SDF literature on the last DFSs, refined.

For a receiver flying a straight line along x at speed v past a stationary
emitter at cross-track distance rho (rho^2 = y^2 + z^2, z the known relative
height), the normalised DFS F = f_D / f_Dmax is the cosine of the angle to the
emitter, so ``B = F / sqrt(1 - F^2) = (x0 - x_uav) / rho``. Two instants give
the paper's Eq. (1); written with B the relation ``x_uav = x0 - rho * B`` is a
line, and every pair of instants in the window gives one closed-form solution
(x0, rho). The solver takes the median over all well-conditioned pairs (a
Theil-Sen fit of that line), places the two mirror candidates ``y = +-sqrt(rho^2
- z^2)`` in the world, refines each by weighted nonlinear least squares on the
UAV's reported positions and velocities (so turns inside the window work), and
resolves the mirror ambiguity by misfit, then by continuity.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import SPEED_OF_LIGHT_MPS, planar_doppler_and_jacobian
from sdftrack.estimate.base import EpochInput, TrackingContext
from sdftrack.estimate.least_squares import huber_weights
from sdftrack.types import Estimate, Track

#: Largest |F| used by the closed form: beyond it, B = F/sqrt(1-F^2) is noise-dominated.
MAX_NORMALISED_DOPPLER = 0.995
#: Headings within this of the window's latest heading count as one straight leg [rad].
STRAIGHT_TOLERANCE_RAD = np.radians(4.0)
#: A mirror candidate is ruled out when its robust cost exceeds the other's by this much.
AMBIGUITY_COST_MARGIN = 9.0
#: Huber threshold of the refinement's reweighting [sigmas].
HUBER_K = 2.0


@dataclass(frozen=True)
class Window:
    """The DFSs of one UAV that one solve uses (arrays of length n)."""

    time_s: NDArray[np.float64]
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]
    doppler_hz: NDArray[np.float64]
    sigma_hz: NDArray[np.float64]


@dataclass(frozen=True)
class Solution:
    """A refined stationary-emitter fix: (x, y) [m], its 2x2 covariance, the robust cost, and the offset [Hz]."""

    position_m: NDArray[np.float64]
    covariance: NDArray[np.float64]
    cost: float
    carrier_offset_hz: float
    carrier_offset_std_hz: float


@functools.lru_cache(maxsize=64)
def _pair_indices(n: int, min_separation: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Index pairs (i, j) of n samples with j - i >= min_separation."""
    return np.triu_indices(n, k=min_separation)


def _row_medians(values: NDArray[np.float64]) -> list[float]:
    """Median of each row (as ``np.median(values, axis=1)``, without its per-call overhead)."""
    count = values.shape[1]
    middle = np.partition(values, [(count - 1) // 2, count // 2], axis=1)
    return (0.5 * (middle[:, (count - 1) // 2] + middle[:, count // 2])).tolist()


def closed_form_candidates(
    window: Window, carrier_hz: float, emitter_altitude_m: float, min_pair_separation: int
) -> list[NDArray[np.float64]]:
    """The two mirror solutions of the closed form on the window's latest straight leg.

    Returns an empty list when the window has no well-conditioned pair (no
    curvature in the Doppler curve, or too short a straight leg).
    """
    velocity_xy = window.velocity_mps[:, :2]
    heading = np.arctan2(velocity_xy[:, 0], velocity_xy[:, 1])
    straight = np.abs((heading - heading[-1] + np.pi) % (2 * np.pi) - np.pi) < STRAIGHT_TOLERANCE_RAD
    # Only the contiguous straight stretch that ends at the latest DFS.
    first = len(straight) - np.argmin(straight[::-1]) if not straight.all() else 0
    index = np.arange(first, len(straight))
    if len(index) <= min_pair_separation:
        return []
    direction = np.array([np.sin(heading[-1]), np.cos(heading[-1])])
    normal = np.array([direction[1], -direction[0]])  # to the right of the track
    speed = float(np.sqrt(np.sum(velocity_xy[index] ** 2, axis=1)).mean())
    origin = window.position_m[index[-1], :2]
    along_m = (window.position_m[index, :2] - origin) @ direction
    max_doppler = carrier_hz * speed / SPEED_OF_LIGHT_MPS
    normalised = window.doppler_hz[index] / max_doppler
    usable = np.abs(normalised) < MAX_NORMALISED_DOPPLER
    cotangent = normalised / np.sqrt(np.clip(1 - normalised**2, 1e-12, None))
    # Noise of B from the DFS noise: dB/dF = (1 - F^2)^(-3/2).
    cotangent_sigma = window.sigma_hz[index] / max_doppler * np.clip(1 - normalised**2, 1e-6, None) ** -1.5
    i, j = _pair_indices(len(index), min_pair_separation)
    keep = usable[i] & usable[j]
    separation = np.abs(cotangent[i] - cotangent[j])
    keep &= separation > 3 * np.hypot(cotangent_sigma[i], cotangent_sigma[j])
    if keep.sum() < 3:
        return []
    i, j = i[keep], j[keep]
    # Eq. (1) in terms of B = 1/A: x0 = x_i + rho B_i for both instants of the pair.
    rho = (along_m[j] - along_m[i]) / (cotangent[i] - cotangent[j])
    x0 = along_m[i] + rho * cotangent[i]
    rho_m, x0_m = _row_medians(np.stack([rho, x0]))
    relative_height = emitter_altitude_m - float(window.position_m[index, 2].mean())
    if rho_m <= 0:
        return []
    cross_m = np.sqrt(max(rho_m**2 - relative_height**2, 0.0))
    return [origin + x0_m * direction + side * cross_m * normal for side in (1.0, -1.0)]


def refine(
    position_m: NDArray[np.float64],
    velocity_mps: NDArray[np.float64],
    doppler_hz: NDArray[np.float64],
    sigma_hz: NDArray[np.float64],
    starts_xy: NDArray[np.float64],
    carrier_hz: float,
    emitter_altitude_m: float,
    offset_prior_sigma_hz: float,
    iterations: int = 8,
    max_position_std_m: float = np.inf,
) -> list[Solution | None]:
    """Robust (Huber-reweighted) Gauss-Newton fits of a stationary emitter, a batch at once.

    Parameters
    ----------
    position_m, velocity_mps : ndarray (B, n, 3)
        Reported UAV positions [m] and velocities [m/s] of each window.
    doppler_hz, sigma_hz : ndarray (B, n)
        Measured DFSs and their assumed standard deviations [Hz].
    starts_xy : ndarray (B, 2)
        Start point of each fit [m].
    offset_prior_sigma_hz : float
        Prior std of a carrier offset fitted as a nuisance parameter [Hz]; 0: none.
    iterations : int
        Most Gauss-Newton steps [-]. Eight: over runs 1-12 of paper.yaml ten gave the same
        errors (weighted mean 31.4 against 31.3 m) for 9 % more CPU. The batch stops earlier once every fit has
        converged (a step below 5 cm or below 0.03 of its own standard deviation) or
        is hopeless (from the third step on, a position std above ``max_position_std_m``).
    max_position_std_m : float
        The std beyond which a fit will be rejected anyway [m].
    """
    with_offset = offset_prior_sigma_hz > 0
    n_param = 3 if with_offset else 2
    batch, n = doppler_hz.shape
    # The planar state [x, y, vx, vy(, offset)] of a stationary emitter: velocity stays zero.
    state = np.zeros((batch, 1, 5 if with_offset else 4))
    state[:, 0, :2] = starts_xy
    parameters = [0, 1, 4] if with_offset else [0, 1]
    prior_information = 1.0 / offset_prior_sigma_hz**2 if with_offset else 0.0
    inverse_sigma = 1.0 / sigma_hz
    last_position_xy = position_m[:, -1, :2]
    damping = 1e-9 * np.eye(n_param)

    def linearise():
        predicted, jacobian = planar_doppler_and_jacobian(
            state, position_m, velocity_mps, carrier_hz, emitter_altitude_m
        )
        return (doppler_hz - predicted) * inverse_sigma, jacobian[..., parameters] * inverse_sigma[..., None]

    residual, jacobian = linearise()
    # Not least_squares.robust_levenberg_marquardt: undamped steps capped at half the range, a prior, and a
    # per-window early stop, whose numbers the windowed results are; an accept/reject rule would change them.
    for iteration in range(iterations):
        weights = huber_weights(residual, HUBER_K)
        weighted_t = (jacobian * weights[..., None]).transpose(0, 2, 1)
        normal = weighted_t @ jacobian
        gradient = (weighted_t @ residual[..., None])[..., 0]
        if with_offset:
            normal[:, 2, 2] += prior_information
            gradient[:, 2] -= prior_information * state[:, 0, 4]
        inverse = _inverse(normal + damping)
        step = (inverse @ gradient[..., None])[..., 0]
        # Limit a step to half the range so a fit cannot jump across the UAV's track.
        range_m = np.sqrt(np.sum((state[:, 0, :2] - last_position_xy) ** 2, axis=1)) + 1.0
        step_m = np.sqrt(step[:, 0] ** 2 + step[:, 1] ** 2)
        scale = np.minimum(1.0, 0.5 * range_m / np.maximum(step_m, 1e-12))
        state[:, 0, parameters] += scale[:, None] * step
        residual, jacobian = linearise()
        # A step of 0.03 sigma changes the cost by 1e-3: far below what the mirror choice (9) resolves.
        converged = (step_m < 0.05) | (np.einsum("bi,bi->b", step, gradient) < 1e-3)
        if iteration >= 2:
            # Hopeless: std beyond the acceptance limit, or a step cut below a quarter because the fit
            # keeps trying to cross the UAV's track (it ends with a misfit the mirror choice rejects).
            converged |= (inverse[:, 0, 0] + inverse[:, 1, 1] > max_position_std_m**2) | (scale < 0.25)
        if converged.all():
            break
    # The covariance is that of the last step's normal equations (the step is then below 5 cm).
    weights = huber_weights(residual, HUBER_K)
    magnitude = np.abs(residual)
    cost = 2 * np.sum(np.where(magnitude <= HUBER_K, 0.5 * residual**2, HUBER_K * magnitude - 0.5 * HUBER_K**2), 1)
    # The emitter moves during the window: inflate by the misfit so the covariance is not optimistic.
    inflation = np.maximum(1.0, np.sum(weights * residual**2, 1) / max(n - n_param, 1))
    determinant = np.linalg.det(normal)
    solvable = np.isfinite(determinant) & (determinant > 0)
    covariance = np.full_like(normal, np.nan)
    if solvable.any():
        covariance[solvable] = _inverse(normal[solvable]) * inflation[solvable, None, None]
    positions = state[:, 0, :2].tolist()
    offsets = state[:, 0, 4].tolist() if with_offset else [np.nan] * batch
    offset_stds = np.sqrt(covariance[:, 2, 2]).tolist() if with_offset else [np.nan] * batch
    costs = cost.tolist()
    solutions: list[Solution | None] = [
        Solution(np.array(positions[c]), covariance[c, :2, :2], costs[c], offsets[c], offset_stds[c])
        if solvable[c]
        else None
        for c in range(batch)
    ]
    return solutions


def _inverse(matrices: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverses of a batch of symmetric matrices (B, n, n); 2x2 in closed form (the common, no-offset case)."""
    if matrices.shape[-1] != 2:
        return np.linalg.inv(matrices)
    a, b, d = matrices[:, 0, 0], matrices[:, 0, 1], matrices[:, 1, 1]
    inverse = np.empty_like(matrices)
    # Callers pass damped or positive-definite matrices: the determinant is > 0.
    inverse_determinant = 1.0 / (a * d - b * b)
    inverse[:, 0, 0] = d * inverse_determinant
    inverse[:, 1, 1] = a * inverse_determinant
    inverse[:, 0, 1] = inverse[:, 1, 0] = -b * inverse_determinant
    return inverse


class WindowedSolver:
    """Classic SDF for one UAV: a solve on its last ``window`` DFSs at every epoch.

    The bank batches the refinements of all UAVs of an epoch: :meth:`add` buffers
    a DFS and proposes start points, :meth:`conclude` picks among the refined fits.
    """

    def __init__(self, context: TrackingContext) -> None:
        self._context = context
        self._spec = context.spec.windowed
        size = self._spec.window
        # Fixed-size buffers, oldest DFS first: one solve per epoch reads them without rebuilding arrays.
        self._time_s = np.zeros(size)
        self._position_m = np.zeros((size, 3))
        self._velocity_mps = np.zeros((size, 3))
        self._doppler_hz = np.zeros(size)
        self._sigma_hz = np.zeros(size)
        self._count = 0
        self._window: Window | None = None
        self._previous: NDArray[np.float64] | None = None
        self.last: Estimate | None = None
        self.last_heard_s = -np.inf
        self._solves = 0  # windows with a start point [-]

    def add(self, time_s: float, position_m, velocity_mps, doppler_hz: float, sigma_hz: float) -> list[NDArray]:
        """Buffer one DFS; return the start points of this epoch's solve (empty: no solve)."""
        self.last_heard_s = time_s
        for buffer in (self._time_s, self._position_m, self._velocity_mps, self._doppler_hz, self._sigma_hz):
            buffer[:-1] = buffer[1:]
        self._time_s[-1], self._doppler_hz[-1], self._sigma_hz[-1] = time_s, doppler_hz, sigma_hz
        self._position_m[-1] = position_m
        self._velocity_mps[-1] = velocity_mps
        self._count += 1
        self._window = None
        if self._count < self._spec.window:
            return []
        window = self.window()
        starts = closed_form_candidates(
            window, self._context.carrier_hz, self._context.emitter_altitude_m, self._spec.min_pair_separation
        )
        if not starts and self._previous is not None:
            # A turn inside the window leaves no straight pair: start from the last fix and its
            # mirrors about the tracks at both ends of the window.
            starts = [self._previous, _mirror(self._previous, window, 0), _mirror(self._previous, window, -1)]
        self._solves += bool(starts)
        return starts

    def conclude(self, time_s: float, solutions: list[Solution | None]) -> Estimate | None:
        """Choose among the refined fits; return the UAV's current estimate (the last fix if none is valid)."""
        window = self.window()
        valid = sorted((s for s in solutions if s is not None and self._plausible(s, window)), key=lambda s: s.cost)
        if valid:
            best = valid[0]
            ambiguous = len(valid) > 1 and valid[1].cost - best.cost < AMBIGUITY_COST_MARGIN
            if ambiguous and self._previous is not None:
                # The window cannot tell the mirrors apart: keep to the side of the previous fix.
                best = min(valid, key=lambda s: float(np.linalg.norm(s.position_m - self._previous)))
            self._previous = best.position_m
            covariance = np.full((4, 4), np.nan)
            covariance[:2, :2] = best.covariance
            state = np.array([*best.position_m, np.nan, np.nan])
            self.last = Estimate(time_s, state, covariance, best.carrier_offset_hz, best.carrier_offset_std_hz)
        elif self.last is not None:
            # Hold the last fix: the UAV's current position estimate until the next valid solve.
            last = self.last
            self.last = Estimate(
                time_s, last.state, last.covariance, last.carrier_offset_hz, last.carrier_offset_std_hz
            )
        return self.last

    def no_fix_reason(self) -> str | None:
        """Why this UAV has no fix yet (None once it has one)."""
        spec = self._spec
        if self.last is not None:
            return None
        if self._count < spec.window:
            return f"fewer DFSs ({self._count}) than one window holds ({spec.window})"
        if self._solves == 0:
            return (
                f"no window of {spec.window} DFSs had a well-conditioned pair for the closed form "
                "(a straight leg and enough curvature in the Doppler curve)"
            )
        return (
            f"none of the {self._solves} windowed fits was plausible (position std below "
            f"{spec.max_position_std_m:g} m, range below {spec.max_range_m:g} m)"
        )

    def window(self) -> Window:
        """The buffered DFSs, oldest first (once the buffer is full)."""
        if self._window is None:
            start = max(self._spec.window - self._count, 0)
            self._window = Window(
                self._time_s[start:].copy(),
                self._position_m[start:].copy(),
                self._velocity_mps[start:].copy(),
                self._doppler_hz[start:].copy(),
                self._sigma_hz[start:].copy(),
            )
        return self._window

    def _plausible(self, solution: Solution, window: Window) -> bool:
        x_m, y_m = solution.position_m - window.position_m[-1, :2]
        range_m = math.hypot(x_m, y_m)
        std_m = math.sqrt(max(solution.covariance[0, 0] + solution.covariance[1, 1], 0.0))
        return math.isfinite(std_m) and std_m < self._spec.max_position_std_m and range_m < self._spec.max_range_m


def _mirror(point_xy: NDArray[np.float64], window: Window, sample: int) -> NDArray[np.float64]:
    """Reflection of a point about the UAV's track line at one sample of the window."""
    origin = window.position_m[sample, :2]
    velocity = window.velocity_mps[sample, :2]
    direction = velocity / max(float(np.linalg.norm(velocity)), 1e-12)
    relative = point_xy - origin
    return origin + 2 * (relative @ direction) * direction - relative


class WindowedSolverBank:
    """The windowed SDF solver for every UAV: estimates ``windowed:<uav>``.

    The refinements of all UAVs of one epoch run as one numpy batch.
    """

    def __init__(self, context: TrackingContext) -> None:
        self._context = context
        self._solvers: dict[str, WindowedSolver] = {}

    def step(self, epoch: EpochInput) -> dict[str, Estimate]:
        rows = epoch.measurements
        proposals: list[tuple[str, WindowedSolver, list[NDArray]]] = []
        for i in range(len(rows)):
            uav = str(rows.uav[i])
            solver = self._solvers.setdefault(uav, WindowedSolver(self._context))
            starts = solver.add(
                epoch.time_s,
                rows.position_m[i],
                rows.velocity_mps[i],
                float(rows.doppler_hz[i]),
                float(epoch.sigma_hz[i]),
            )
            proposals.append((uav, solver, starts))
        batch = [(solver.window(), start) for _, solver, starts in proposals for start in starts]
        solutions = iter(self._refine(batch) if batch else [])
        for _, solver, starts in proposals:
            solver.conclude(epoch.time_s, [next(solutions) for _ in starts])
        # Every UAV heard within the last window keeps its current fix, so an epoch that
        # misses a UAV (unsynchronised receivers, a short gap) still carries its estimate.
        horizon_s = self._context.spec.windowed.window * self._context.interval_s
        out: dict[str, Estimate] = {}
        for uav, solver in self._solvers.items():
            last = solver.last
            if last is not None and epoch.time_s - solver.last_heard_s <= horizon_s:
                out[f"windowed:{uav}"] = last if last.time_s == epoch.time_s else replace(last, time_s=epoch.time_s)
        return out

    def no_estimate_reason(self, track: str) -> str | None:
        """Why ``windowed:<uav>`` has no estimate (see :meth:`WindowedSolver.no_fix_reason`)."""
        solver = self._solvers.get(track.split(":", 1)[-1])
        return "no DFS from this UAV" if solver is None else solver.no_fix_reason()

    def _refine(self, batch: list[tuple[Window, NDArray]]) -> list[Solution | None]:
        context = self._context
        return refine(
            np.array([w.position_m for w, _ in batch]),
            np.array([w.velocity_mps for w, _ in batch]),
            np.array([w.doppler_hz for w, _ in batch]),
            np.array([w.sigma_hz for w, _ in batch]),
            np.array([start for _, start in batch]),
            context.carrier_hz,
            context.emitter_altitude_m,
            context.spec.carrier_offset_sigma_hz,
            max_position_std_m=context.spec.windowed.max_position_std_m,
        )

    def finish(self) -> dict[str, Track]:
        return {}
