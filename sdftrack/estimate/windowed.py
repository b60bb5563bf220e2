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

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.windowed_bank import WindowedSolverBank as WindowedSolverBank  # the bank: all UAVs
from sdftrack.estimate.windowed_hold import held_fix
from sdftrack.estimate.windowed_no_fix import no_fix_reason
from sdftrack.scenario.estimation_schema import WindowedSpec
from sdftrack.types import Estimate

#: The schema's defaults: the settings of the functions below when a caller gives none.
_DEFAULT_SPEC = WindowedSpec()


@dataclass(frozen=True)
class Window:
    """The DFSs of one UAV that one solve uses (arrays of length n)."""

    time_s: NDArray[np.float64]
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]
    doppler_hz: NDArray[np.float64]
    sigma_hz: NDArray[np.float64]
    nlos: NDArray[np.float64] | None = None  # 1 where sensing called the DFS NLOS, else 0 [-]


@dataclass(frozen=True)
class Solution:
    """A refined stationary-emitter fix: (x, y) [m], its 2x2 covariance, the robust cost, and the offset [Hz]."""

    position_m: NDArray[np.float64]
    covariance: NDArray[np.float64]
    cost: float
    carrier_offset_hz: float
    carrier_offset_std_hz: float


def closed_form_candidates(
    window: Window,
    carrier_hz: float,
    emitter_altitude_m: float,
    min_pair_separation: int,
    max_normalised_doppler: float = _DEFAULT_SPEC.max_normalised_doppler,
    straight_tolerance_deg: float = _DEFAULT_SPEC.straight_tolerance_deg,
) -> list[NDArray[np.float64]]:
    """The two mirror solutions of the closed form on the window's latest straight leg.

    The straight leg is the contiguous run of DFSs, ending at the latest, whose heading is within
    ``straight_tolerance_deg`` of the latest. On it, with ``F = f_D / f_Dmax`` (``f_Dmax`` from the
    leg's mean speed), ``B = F / sqrt(1 - F^2)`` and ``x`` the along-track position, every pair of
    DFSs at least ``min_pair_separation`` apart with ``|F| < max_normalised_doppler`` and
    ``|B_i - B_j|`` above three times its noise (``dB/dF = (1 - F^2)^(-3/2)``) gives
    ``rho = (x_j - x_i) / (B_i - B_j)`` and ``x0 = x_i + rho B_i``; the medians of both place the
    two mirror candidates. Returns an empty list when the window has no well-conditioned pair (no
    curvature in the Doppler curve, too short a straight leg, fewer than three pairs, rho <= 0).
    """
    from sdftrack.estimate.windowed_kernel import closed_form_kernel  # numba: imported when first used

    candidates, found = closed_form_kernel(
        window.position_m,
        window.velocity_mps,
        window.doppler_hz,
        window.sigma_hz,
        carrier_hz,
        emitter_altitude_m,
        min_pair_separation,
        float(max_normalised_doppler),
        math.radians(straight_tolerance_deg),
    )
    return [candidates[0], candidates[1]] if found else []


def refine(
    position_m: NDArray[np.float64],
    velocity_mps: NDArray[np.float64],
    doppler_hz: NDArray[np.float64],
    sigma_hz: NDArray[np.float64],
    starts_xy: NDArray[np.float64],
    carrier_hz: float,
    emitter_altitude_m: float,
    offset_prior_sigma_hz: float,
    iterations: int = _DEFAULT_SPEC.refine_iterations,
    max_position_std_m: float = np.inf,
    huber_threshold: float = _DEFAULT_SPEC.huber_threshold,
) -> list[Solution | None]:
    """Robust (Huber-reweighted) Gauss-Newton fits of a stationary emitter, a batch at once.

    Each step solves ``(J^T W J + 1e-9 I) dp = J^T W r`` (``W`` the Huber weights at threshold
    ``huber_threshold``, a Gaussian prior on the offset when fitted), cut to half the range to the UAV's
    latest position. The fits step in lockstep (compiled: :func:`windowed_kernel.refine_kernel`).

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
        Most Gauss-Newton steps [-], at least 1 (``windowed.refine_iterations``). The batch stops earlier
        once every fit has converged (a step below 5 cm or below 0.03 of its own standard deviation) or
        is hopeless (from the third step on, a position std above ``max_position_std_m``).
    max_position_std_m : float
        The std beyond which a fit will be rejected anyway [m].
    huber_threshold : float
        Huber threshold of the reweighting [sigmas] (``windowed.huber_threshold``).

    Returns
    -------
    list of Solution or None
        One per window; None where the window cannot be solved: its normal matrix is singular
        (determinant not positive) or its fit, covariance or cost is not finite (e.g. a NaN DFS).
    """
    if iterations < 1:
        raise ValueError(f"refine needs at least one Gauss-Newton step, got iterations={iterations}")
    from sdftrack.estimate.windowed_kernel import refine_kernel

    with_offset = offset_prior_sigma_hz > 0
    params, covariance, cost, solvable = refine_kernel(
        np.ascontiguousarray(position_m, dtype=float),
        np.ascontiguousarray(velocity_mps, dtype=float),
        np.ascontiguousarray(doppler_hz, dtype=float),
        np.ascontiguousarray(sigma_hz, dtype=float),
        np.ascontiguousarray(starts_xy, dtype=float),
        float(carrier_hz),
        float(emitter_altitude_m),
        float(offset_prior_sigma_hz),
        int(iterations),
        float(max_position_std_m),
        float(huber_threshold),
    )
    # Never a NaN covariance to users: a fit that is not finite throughout is no fit.
    solvable &= np.isfinite(params).all(1) & np.isfinite(covariance).all((1, 2)) & np.isfinite(cost)
    solvable &= (covariance[:, 0, 0] >= 0) & (covariance[:, 1, 1] >= 0)
    if with_offset:
        solvable &= covariance[:, 2, 2] >= 0
    positions = params[:, :2]
    offsets = params[:, 2].tolist() if with_offset else None
    offset_stds = np.sqrt(np.maximum(covariance[:, 2, 2], 0.0)).tolist() if with_offset else None
    costs = cost.tolist()
    return [
        Solution(
            positions[c].copy(),
            covariance[c, :2, :2].copy(),
            costs[c],
            offsets[c] if offsets is not None else math.nan,
            offset_stds[c] if offset_stds is not None else math.nan,
        )
        if solvable[c]
        else None
        for c in range(len(costs))
    ]


def consider_covariances(
    windows: list[Window],
    solutions: list[Solution],
    carrier_hz: float,
    emitter_altitude_m: float,
    offset_prior_sigma_hz: float,
    speed_sigmas_mps: list[float],
    nlos_bias_sigma_hz: float,
    huber_threshold: float = _DEFAULT_SPEC.huber_threshold,
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """What each stationary fit leaves out, as covariance (p, p) of (x, y [m][, offset [Hz]]) to add to its own.

    The emitter's velocity over the window (prior std ``speed_sigmas_mps`` per axis [m/s], one per
    fit; the fix is the position at the window's latest DFS) and a bias common to the window's
    sensed-NLOS DFSs (prior std ``nlos_bias_sigma_hz`` [Hz]) are absorbed by the fit as a shift
    ``S c``: a Schmidt consider covariance ``S diag(sigma_c^2) S^T``, ``S`` from one compiled call
    for the whole batch (:func:`windowed_kernel.consider_kernel`). Also returns each fit's cross
    covariance (p, 2) with the emitter velocity [m^2/s] (and [Hz m/s]). The windows must be of
    equal length (full windows).
    """
    from sdftrack.estimate.windowed_kernel import consider_kernel

    with_offset = offset_prior_sigma_hz > 0
    params = [
        [*s.position_m, s.carrier_offset_hz] if with_offset else [s.position_m[0], s.position_m[1]] for s in solutions
    ]
    sensitivity = consider_kernel(
        np.array(params, dtype=float),
        np.array([w.position_m for w in windows]),
        np.array([w.velocity_mps for w in windows]),
        np.array([w.doppler_hz for w in windows]),
        np.array([w.sigma_hz for w in windows]),
        np.array([w.time_s - w.time_s[-1] for w in windows]),
        np.array([w.nlos if w.nlos is not None else np.zeros(len(w.doppler_hz)) for w in windows], dtype=float),
        float(carrier_hz),
        float(emitter_altitude_m),
        float(offset_prior_sigma_hz),
        float(huber_threshold),
    )
    out = []
    for fit_sensitivity, speed_sigma_mps in zip(sensitivity, speed_sigmas_mps, strict=True):
        variances = np.array([speed_sigma_mps**2, speed_sigma_mps**2, nlos_bias_sigma_hz**2])
        scaled = fit_sensitivity * variances
        out.append((scaled @ fit_sensitivity.T, scaled[:, :2]))
    return out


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
        self._nlos = np.zeros(size)
        self._count = 0
        # The unmodelled parts of a stationary fit, priors declared once in the schema: the emitter's
        # velocity (ekf.initial_speed_sigma_mps, none under the stationary model) and the NLOS bias.
        self._speed_sigma_mps = 0.0 if context.stationary else context.spec.ekf.initial_speed_sigma_mps
        self._nlos_bias_sigma_hz = context.spec.ekf.nlos_bias_sigma_hz
        # The recent fixes (time [s], x [m], y [m]), bounded: their drift measures the emitter's speed.
        self._fixes: deque[tuple[float, float, float]] = deque(maxlen=self._spec.speed_window)
        self._fix_reference: tuple[float, float, float] | None = None
        self._fix_sums = [0.0] * 8  # sums of t, x, y, tt, tx, ty, xx, yy over the window
        self._window: Window | None = None
        self._previous: NDArray[np.float64] | None = None
        self.last: Estimate | None = None
        self._made: Estimate | None = None  # the last new fix, at its solve's time
        self.last_heard_s = -np.inf
        self._solves = 0  # windows with a start point [-]
        self._unsolvable = 0  # fits that refine could not solve (singular or not finite) [-]

    def add(
        self, time_s: float, position_m, velocity_mps, doppler_hz: float, sigma_hz: float, nlos: bool = False
    ) -> list[NDArray]:
        """Buffer one DFS (``nlos``: sensing called it NLOS); return the start points of this epoch's solve."""
        self.last_heard_s = time_s
        for buffer in (
            self._time_s,
            self._position_m,
            self._velocity_mps,
            self._doppler_hz,
            self._sigma_hz,
            self._nlos,
        ):
            buffer[:-1] = buffer[1:]
        self._time_s[-1], self._doppler_hz[-1], self._sigma_hz[-1] = time_s, doppler_hz, sigma_hz
        self._nlos[-1] = float(nlos)
        self._position_m[-1] = position_m
        self._velocity_mps[-1] = velocity_mps
        self._count += 1
        self._window = None
        if self._count < self._spec.window:
            return []
        window = self.window()
        spec = self._spec
        starts = closed_form_candidates(
            window,
            self._context.carrier_hz,
            self._context.emitter_altitude_m,
            spec.min_pair_separation,
            spec.max_normalised_doppler,
            spec.straight_tolerance_deg,
        )
        if not starts and self._previous is not None:
            # A turn inside the window leaves no straight pair: start from the last fix and its
            # mirrors about the tracks at both ends of the window.
            from sdftrack.estimate.windowed_kernel import mirror_kernel

            previous = self._previous
            starts = [
                previous,
                mirror_kernel(previous, window.position_m, window.velocity_mps, 0),
                mirror_kernel(previous, window.position_m, window.velocity_mps, len(window.doppler_hz) - 1),
            ]
        self._solves += bool(starts)
        return starts

    def conclude(self, time_s: float, solutions: list[Solution | None]) -> Estimate | None:
        """Choose among the refined fits; return the UAV's current estimate (the last fix if none is valid)."""
        best = self.choose(time_s, solutions)
        if best is not None:
            context = self._context
            speed_sigma_mps = self.speed_sigma_mps()
            ((unmodelled, with_velocity),) = consider_covariances(
                [self.window()],
                [best],
                context.carrier_hz,
                context.emitter_altitude_m,
                context.spec.carrier_offset_sigma_hz,
                [speed_sigma_mps],
                self._nlos_bias_sigma_hz,
                self._spec.huber_threshold,
            )
            self.publish(time_s, best, unmodelled, with_velocity, speed_sigma_mps)
        return self.last

    def choose(self, time_s: float, solutions: list[Solution | None]) -> Solution | None:
        """Pick the fit among the refined ones (None if none is valid: then the last fix is held)."""
        window = self.window()
        self._unsolvable += sum(s is None for s in solutions)
        valid = sorted((s for s in solutions if s is not None and self._plausible(s, window)), key=lambda s: s.cost)
        if valid:
            best = valid[0]
            ambiguous = len(valid) > 1 and valid[1].cost - best.cost < self._spec.ambiguity_cost_margin
            if ambiguous and self._previous is not None:
                # The window cannot tell the mirrors apart: keep to the side of the previous fix.
                previous_x, previous_y = self._previous
                best = min(valid, key=lambda s: math.hypot(s.position_m[0] - previous_x, s.position_m[1] - previous_y))
            self._previous = best.position_m
            self._add_fix(time_s, float(best.position_m[0]), float(best.position_m[1]))
            return best
        if self._made is not None:
            # Hold the last fix: the UAV's current position estimate until the next valid solve.
            self.last = held_fix(self._made, time_s)
        return None

    def publish(self, time_s: float, best: Solution, unmodelled, with_velocity, speed_sigma_mps: float) -> Estimate:
        """The new fix: the chosen fit, its covariance plus what the stationary fit leaves out."""
        # The velocity is not estimated (NaN) but its prior is part of the fix's error: the
        # covariance carries it, so a user (the EKF's start) can condition on a velocity.
        covariance = np.full((4, 4), np.nan)
        covariance[:2, :2] = best.covariance + unmodelled[:2, :2]
        covariance[:2, 2:] = with_velocity[:2]
        covariance[2:, :2] = with_velocity[:2].T
        covariance[2:, 2:] = speed_sigma_mps**2 * np.eye(2)
        state = np.array([*best.position_m, np.nan, np.nan])
        offset_std = best.carrier_offset_std_hz
        if len(unmodelled) > 2:
            offset_std = math.sqrt(offset_std**2 + unmodelled[2, 2])
        self.last = self._made = Estimate(time_s, state, covariance, best.carrier_offset_hz, offset_std)
        return self.last

    def estimate_at(self, time_s: float) -> Estimate | None:
        """The UAV's current fix reported at ``time_s`` [s] (a held fix carried by the motion; None before one)."""
        return None if self._made is None else held_fix(self._made, time_s)

    def speed_sigma_mps(self) -> float:
        """Std per axis [m/s] of the emitter velocity the fix's covariance allows for, learned from the fixes.

        Until ``speed_min_fixes`` fixes are in, the prior ``ekf.initial_speed_sigma_mps`` (0 under the
        stationary model). Then the drift of the last ``speed_window`` fixes: a straight line fitted
        to them by least squares gives a velocity ``v`` with per-axis variances ``var``, and the std is
        ``sqrt((|v|^2 + var_x + var_y) / 2)`` (the speed shared over two axes), at most the prior. A
        stationary emitter's fixes do not drift, so its covariance is not widened for a motion it does
        not have. The drift cannot raise the prior: the stationary fits of a moving emitter drift with
        it plus with how their bias changes with the geometry, and jump at mirror flips, so the drift
        errs high (on tests/test_windowed.py's moving emitter, uncapped, it gave median NEES 0.03).
        """
        count = len(self._fixes)
        if self._speed_sigma_mps == 0.0 or count < self._spec.speed_min_fixes:
            return self._speed_sigma_mps
        # Least squares from the running sums (in Python floats: per fix, numpy's overhead dominates).
        st, sx, sy, stt, stx, sty, sxx, syy = self._fix_sums
        spread = stt - st * st / count
        if not spread > 0:
            return self._speed_sigma_mps
        cross_x, cross_y = stx - st * sx / count, sty - st * sy / count
        vx, vy = cross_x / spread, cross_y / spread
        residual = max(sxx - sx * sx / count - vx * cross_x, 0.0) + max(syy - sy * sy / count - vy * cross_y, 0.0)
        variance = residual / max(count - 2, 1) / spread
        return min(self._speed_sigma_mps, math.sqrt((vx * vx + vy * vy + variance) / 2))

    def _add_fix(self, time_s: float, x_m: float, y_m: float) -> None:
        """Append a fix to the bounded drift window, keeping the regression's running sums."""
        if self._fix_reference is None:
            self._fix_reference = (time_s, x_m, y_m)
        t0, x0, y0 = self._fix_reference
        fix = (time_s - t0, x_m - x0, y_m - y0)  # small numbers: the sums stay exact enough
        if len(self._fixes) == self._fixes.maxlen:
            self._update_sums(self._fixes[0], -1.0)
        self._fixes.append(fix)
        self._update_sums(fix, 1.0)

    def _update_sums(self, fix: tuple[float, float, float], sign: float) -> None:
        t, x, y = fix
        sums = self._fix_sums
        for i, value in enumerate((t, x, y, t * t, t * x, t * y, x * x, y * y)):
            sums[i] += sign * value

    def no_fix_reason(self) -> str | None:
        """Why this UAV has no fix yet (None once it has one)."""
        return no_fix_reason(self._spec, self.last is not None, self._count, self._solves, self._unsolvable)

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
                self._nlos[start:].copy(),
            )
        return self._window

    def _plausible(self, solution: Solution, window: Window) -> bool:
        x_m, y_m = solution.position_m.tolist()
        uav_x_m, uav_y_m = window.position_m[-1, :2].tolist()
        range_m = math.hypot(x_m - uav_x_m, y_m - uav_y_m)
        covariance = solution.covariance
        std_m = math.sqrt(max(float(covariance[0, 0] + covariance[1, 1]), 0.0))
        return math.isfinite(std_m) and std_m < self._spec.max_position_std_m and range_m < self._spec.max_range_m
