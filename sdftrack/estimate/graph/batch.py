"""The batch smoother: Levenberg-Marquardt over every factor of the whole record, with marginals at every epoch.

A record longer than ``smoother_block_s`` is solved in overlapping blocks of that length (:func:`smooth`).

Driven from Python, from the online estimates, with the DFSs evaluated and linearised as arrays
(:class:`BatchProblem`) and the stop-and-go motion steps as arrays too
(:class:`~sdftrack.estimate.graph.motion_factors.MixtureMotion`).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from itertools import chain

import gtsam
import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import planar_doppler_and_jacobian
from sdftrack.estimate.base import TrackingContext
from sdftrack.estimate.damped_steps import DampingSchedule, damped_descent
from sdftrack.estimate.graph.book import EpochRecord, FactorBook
from sdftrack.estimate.graph.errors import is_indeterminate
from sdftrack.estimate.graph.factors import (
    NON_CONVEX_LOSSES,
    DopplerRows,
    robust_loss_and_weight,
    scattered_doppler_and_jacobian,
)
from sdftrack.estimate.graph.keys import STATE_DIM, key_dimension, unit_noise
from sdftrack.estimate.graph.motion_factors import MixtureMotion, manoeuvre_components, turn_sigma_mps
from sdftrack.types import Track

_EYE = {1: np.eye(1), STATE_DIM: np.eye(STATE_DIM)}
_ZEROS = {1: np.zeros(1), STATE_DIM: np.zeros(STATE_DIM)}


class BatchProblem:
    """The batch smoother's problem: the factors of ``base`` plus every DFS of a record, the DFSs in numpy.

    It answers ``error(values)`` and ``linearize(values)`` as a :class:`gtsam.NonlinearFactorGraph` with one
    :func:`~sdftrack.estimate.graph.factors.doppler_factor` per row would, but evaluates the model once for all
    rows and builds the linear Doppler factors from arrays, with no Python callback per row: the batch
    smoother's time was those callbacks. The rows that observe the same variables share one
    :class:`gtsam.JacobianFactor`.

    Parameters
    ----------
    base : gtsam.NonlinearFactorGraph
        Motion, offset, bias and prior factors.
    rows : DopplerRows
        Every DFS row of the record.
    sigma_hz : ndarray (n,)
        Assumed DFS std per row [Hz].
    additive_keys : list of tuple of int
        Offset and bias keys of each row (at most two).
    loss : str
        Robust loss (``none`` or a key of :data:`~sdftrack.estimate.graph.factors.M_ESTIMATORS`).
    threshold : float
        Its threshold [sigmas].
    motion : MixtureMotion, optional
        Stop-and-go motion factors kept as arrays (then not in ``base``).
    velocity_share : ndarray (n,), optional
        Share of the emitter's velocity each row's DFS carries [-]
        (:func:`~sdftrack.estimate.graph.factors.scattered_doppler_and_jacobian`); default 1 for every row.
    """

    def __init__(
        self,
        base,
        rows: DopplerRows,
        sigma_hz,
        additive_keys,
        loss: str,
        threshold: float,
        motion=None,
        velocity_share=None,
    ) -> None:
        self.base, self.rows, self.loss, self.threshold = base, rows, loss, threshold
        self.motion = motion
        share = None if velocity_share is None else np.asarray(velocity_share, float)
        self.velocity_share = share if share is not None and np.any(share != 1.0) else None
        self.sigma_hz = np.asarray(sigma_hz, float)
        n = len(rows)
        counts = np.fromiter(map(len, additive_keys), np.int64, n)
        if n and counts.max() > 2:
            raise ValueError(f"a DFS row carries {counts.max()} additive keys (the batch takes at most two)")
        flat = np.fromiter(chain.from_iterable(additive_keys), np.int64, int(counts.sum()))
        # Each row's additive keys as two columns (0 where absent: no GTSAM symbol is 0).
        keys = np.zeros((n, 2), np.int64)
        starts = np.cumsum(counts) - counts
        for j in range(2):
            carries = counts > j
            keys[carries, j] = flat[starts[carries] + j]
        extra = np.unique(flat)
        self.extra_keys = extra.tolist()
        # Index of each row's offset / bias value; the extra last slot holds zero.
        self.slots = np.full((n, 2), len(self.extra_keys))
        slots = np.searchsorted(extra, keys)
        self.slots[counts > 0, 0] = slots[counts > 0, 0]
        self.slots[counts > 1, 1] = slots[counts > 1, 1]
        # Rows that observe the same variables form a group, the groups in the order of their first row; rows
        # reordered group by group (in row order within one), so that each group is a slice of the reordered arrays.
        state = np.asarray(rows.state_keys, np.int64)[rows.row_state]
        signature = np.stack([state, counts, keys[:, 0], keys[:, 1]], axis=1)
        if n:
            _, first, inverse = np.unique(signature, axis=0, return_index=True, return_inverse=True)
            rank = np.empty(len(first), np.int64)
            rank[np.argsort(first)] = np.arange(len(first))
            group_of_row = rank[inverse.reshape(-1)]
            first_rows = np.sort(first)
        else:
            group_of_row, first_rows = np.zeros(0, np.int64), np.zeros(0, np.int64)
        self.order = np.argsort(group_of_row, kind="stable").astype(np.int64)
        # Per group (arrays, not a Python object each: the record is long): its variables and its rows' bounds.
        self._group_keys = signature[first_rows]
        self._group_bounds = np.concatenate([[0], np.cumsum(np.bincount(group_of_row, minlength=len(first_rows)))])
        # The states in key order (as gtsam.utilities.extractVectors reads them) and each row's among them.
        self._state_keys, state_position = np.unique(np.asarray(rows.state_keys, np.int64), return_inverse=True)
        self._row_position = state_position.reshape(-1)[rows.row_state]

    @property
    def groups(self) -> list[tuple[tuple[int, ...], slice]]:
        """The row groups in the order of their first row: ``(state key, *additive keys)`` and the slice of
        :attr:`order` that holds their rows."""
        bounds = self._group_bounds.tolist()
        return [
            ((state, *extra[:count]), slice(a, b))
            for (state, count, *extra), a, b in zip(self._group_keys.tolist(), bounds[:-1], bounds[1:], strict=True)
        ]

    def _states(self, values: gtsam.Values) -> NDArray[np.float64]:
        """The state each row observes (n, 4), copied from ``values``."""
        states = gtsam.utilities.extractVectors(values, "x")
        if states.shape[0] != len(self._state_keys):  # other states in values: read the rows' own one by one
            return np.array([values.atVector(k) for k in self.rows.state_keys])[self.rows.row_state]
        return states[self._row_position]

    def _whitened(self, values: gtsam.Values) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Whitened residuals (n,) and the model's Jacobian (n, 4) at ``values``."""
        rows = self.rows
        extra = np.array([values.atDouble(k) for k in self.extra_keys] + [0.0])
        if self.velocity_share is None:
            predicted, jacobian = planar_doppler_and_jacobian(
                self._states(values), rows.uav_position_m, rows.uav_velocity_mps, rows.carrier_hz,
                rows.emitter_altitude_m,
            )  # fmt: skip
        else:
            predicted, jacobian = scattered_doppler_and_jacobian(
                self._states(values), rows.uav_position_m, rows.uav_velocity_mps, rows.carrier_hz,
                rows.emitter_altitude_m, self.velocity_share,
            )  # fmt: skip
        # Summed in the order of doppler_error: model minus measurement, then offset, then bias.
        error = predicted - rows.doppler_hz + extra[self.slots[:, 0]] + extra[self.slots[:, 1]]
        return error / self.sigma_hz, jacobian

    def error(self, values: gtsam.Values) -> float:
        """Total cost: the base graph's error plus ``sum rho(u)`` of the DFSs [-]."""
        whitened, _ = self._whitened(values)
        rho, _ = robust_loss_and_weight(np.abs(whitened), self.loss, self.threshold)
        motion = self.motion.error(values) if self.motion is not None else 0.0
        return self.base.error(values) + motion + float(np.sum(rho))

    def linearize(self, values: gtsam.Values) -> gtsam.GaussianFactorGraph:
        """The linearised system at ``values``: rows whitened by sigma and scaled by the root of the robust weight."""
        whitened, jacobian = self._whitened(values)
        _, weight = robust_loss_and_weight(np.abs(whitened), self.loss, self.threshold)
        root = np.sqrt(weight)[self.order]
        scale = (root / self.sigma_hz[self.order])[:, None]
        state_block = jacobian[self.order] * scale
        rhs = -root * whitened[self.order]
        linear = self.base.linearize(values)
        if self.motion is not None:
            self.motion.add_linear(linear, values)
        bounds = self._group_bounds.tolist()
        for (state, count, *extra), a, b in zip(self._group_keys.tolist(), bounds[:-1], bounds[1:], strict=True):
            blocks: list = [state, state_block[a:b]]
            for key in extra[:count]:
                blocks += [key, scale[a:b]]
            linear.add(gtsam.JacobianFactor(*blocks, rhs[a:b], unit_noise(b - a)))
        return linear


def levenberg_marquardt(
    graph: gtsam.NonlinearFactorGraph | BatchProblem,
    values: gtsam.Values,
    *,
    max_iterations: int,
    relative_tolerance: float,
    initial_damping: float,
) -> tuple[gtsam.Values, int]:
    """Levenberg-Marquardt with ``lambda I`` damping, driven from Python.

    GTSAM's own ``LevenbergMarquardtOptimizer`` costs time super-linear in the number of Python
    custom factors in this wheel (2.2 s for one iteration over 2 400 of them, against 50 ms for
    the same linearise-solve-retract-evaluate steps called from here), so the loop is ours.

    Parameters
    ----------
    graph : gtsam.NonlinearFactorGraph or BatchProblem
        Anything with ``error(values)`` and ``linearize(values)``.
    values : gtsam.Values
        Initial values.
    max_iterations : int
        Most accepted steps [-] (the smoother's: ``GraphSpec.batch_max_iterations``).
    relative_tolerance : float
        Stop when an accepted step lowers the error by less than this fraction [-]
        (``GraphSpec.batch_relative_tolerance``).
    initial_damping : float
        Starting lambda [-] (``GraphSpec.batch_initial_damping``).

    Returns
    -------
    values : gtsam.Values
        The optimised values.
    iterations : int
        Accepted steps taken.
    """
    # The loop is damped_descent's; the steps are GTSAM's: sparse elimination and Values.retract.
    keys = [(key, key_dimension(key)) for key in values.keys()]  # noqa: SIM118 (Values is not iterable)

    def damped_step(at: gtsam.Values, linear: gtsam.GaussianFactorGraph, damping: float):
        # The linear factors shared, not copied (elimination reads them only): the damped system holds the
        # damping rows alone on top of the linear system.
        damped = gtsam.GaussianFactorGraph()
        damped.push_back(linear)
        root = np.sqrt(damping)
        for key, dim in keys:
            damped.add(gtsam.JacobianFactor(key, root * _EYE[dim], _ZEROS[dim], unit_noise(dim)))
        trial = at.retract(damped.optimize())
        return trial, graph.error(trial)

    descent = damped_descent(
        values,
        graph.error(values),
        graph.linearize,
        damped_step,
        schedule=DampingSchedule(initial=initial_damping, floor=1e-12, ceiling=1e10),
        max_iterations=max_iterations,
        converged=lambda old, new: old - new <= relative_tolerance * max(new, 1e-12),
    )
    return descent.x, descent.iterations


def smooth(
    context: TrackingContext,
    book: FactorBook,
    priors: list[gtsam.NonlinearFactor],
    values: gtsam.Values,
    visit: Callable[[EpochRecord], None] | None = None,
    block_prior: Callable[[list[EpochRecord]], list[gtsam.NonlinearFactor]] | None = None,
) -> Track:
    """Levenberg-Marquardt over every factor of ``book``'s records and ``priors``, from ``values``.

    Non-convex losses are solved under Huber first. Returns the ``smoother`` track with the marginal
    covariance at every epoch. ``visit`` is called with each record, in order, in the one pass that
    reads them (before the solve: it may fill ``values``).

    A record longer than ``smoother_block_s`` is solved in blocks of that length overlapping by
    ``smoother_block_overlap_s``, each block's epochs kept outside half the overlap at either end (the
    first block's start and the last block's end kept whole): the solve's working memory (the
    linearised system, its elimination and the marginals' Bayes tree, about 9 KB per epoch) is then
    that of one block, whatever the log's length. A later block's first epoch takes ``block_prior(block)``
    (what the data before the block say; without it a block that sees the emitter from far can leave
    its position undetermined). The same blocks as :class:`BlockSmoother` fed the records one by one.
    """
    smoother = BlockSmoother(context, book, values, block_prior)
    for record in book.records:
        smoother.add(record, priors, visit)
    return smoother.finish(priors)


class BlockSmoother:
    """The batch smoother's blocks, each solved as soon as the first record past its end is added.

    :func:`smooth` adds every record at the end of the run; ``smoother_blocks_during_run`` adds each one once
    nothing can revise it any more, so that a block is solved while the run goes on and only its smoothed rows
    are kept (no later block reads a record before :attr:`start_s`). The records are read from
    ``book`` when a block is solved (they are not held here).

    Parameters
    ----------
    context : TrackingContext
    book : FactorBook
        The records (from the current block's first on) and their assignments in force.
    values : gtsam.Values
        Start values; ``visit`` (:meth:`add`) fills those of each record.
    block_prior : callable, optional
        A later block's prior from its records (see :func:`smooth`).
    """

    def __init__(
        self,
        context: TrackingContext,
        book: FactorBook,
        values: gtsam.Values,
        block_prior: Callable[[list[EpochRecord]], list[gtsam.NonlinearFactor]] | None = None,
    ) -> None:
        self.context, self.book, self.values, self.block_prior = context, book, values, block_prior
        spec = context.spec.graph
        self._block_s, self._half_overlap_s = spec.smoother_block_s, 0.5 * spec.smoother_block_overlap_s
        self._stride_s = spec.smoother_block_s - spec.smoother_block_overlap_s
        self.parts: list[Track] = []  # the solved blocks' kept epochs
        self._first_time_s: float | None = None  # of the first record added
        self._start_s = -np.inf  # the current block's start [s]
        self._last: EpochRecord | None = None  # the last record added
        self._blocked = False  # a record has reached past the first block's end (else: one whole solve)

    @property
    def start_s(self) -> float:
        """The current block's start [s]: no later block reads a record before it (-inf before the first record)."""
        return self._start_s

    @property
    def last_index(self) -> int | None:
        """Epoch index of the last record added (None: none yet)."""
        return self._last.index if self._last is not None else None

    def add(
        self,
        record: EpochRecord,
        priors: list[gtsam.NonlinearFactor],
        visit: Callable[[EpochRecord], None] | None = None,
    ) -> None:
        """Add the next record (``visit`` first); solve the blocks it ends, with ``priors``."""
        if visit is not None:
            visit(record)
        if self._first_time_s is None:
            self._first_time_s = self._start_s = record.time_s
        while record.time_s >= self._start_s + self._block_s:
            self._blocked = True
            if self._last is not None and self._last.time_s >= self._start_s:  # the block holds a record
                self._solve_and_move_on(priors, record)
            self._start_s += self._stride_s
        self._last = record

    def finish(self, priors: list[gtsam.NonlinearFactor]) -> Track:
        """Solve what is left (the last block, or a record within one block whole) and return the track.

        It changes nothing here: called again, it answers the same.
        """
        if not self._blocked:
            problem, values, epochs = _solve_records(
                self.context, self.book, priors, self.values, self.book.records, None, first_block=True
            )
            return _track_from(problem, values, epochs)
        keep_from_s = self._start_s + self._half_overlap_s if self.parts else -np.inf
        last, _ = self._solve_block(self._block(), priors, keep_from_s, np.inf)
        return _concatenate([*self.parts, last])

    def _block(self) -> list[EpochRecord]:
        """The current block's records: from its start to the last record added."""
        last, block = self._last.index, []
        for record in self.book.records.from_time(self._start_s):
            if record.index > last:
                break
            block.append(record)
        return block

    def _solve_block(
        self, block: list[EpochRecord], priors: list[gtsam.NonlinearFactor], keep_from_s: float, keep_to_s: float
    ) -> tuple[Track, gtsam.Values]:
        """The block's track at its epochs in ``[keep_from_s, keep_to_s)``, and its solution."""
        first_block = not self.parts
        if not first_block and self.block_prior is not None:
            priors = [*priors, *self.block_prior(block)]
        problem, solved, epochs = _solve_records(
            self.context, self.book, priors, _values_of(self.values, block_keys(block, self.book)), block, None,
            first_block=first_block,
        )  # fmt: skip
        track = _track_from(problem, solved, epochs)
        kept = (track.time_s >= keep_from_s) & (track.time_s < keep_to_s)
        return _select(track, kept), solved

    def _solve_and_move_on(self, priors: list[gtsam.NonlinearFactor], after: EpochRecord) -> None:
        """Solve the current block (``after``: the record past its end) and keep its part."""
        block = self._block()
        keep_from_s = self._start_s + self._half_overlap_s if self.parts else -np.inf
        keep_to_s = self._start_s + self._block_s - self._half_overlap_s
        part, solved = self._solve_block(block, priors, keep_from_s, keep_to_s)
        self.parts.append(part)
        # The next block starts from this one's solution over their overlap.
        for key in solved.keys():  # noqa: SIM118 (Values is not iterable)
            _copy_value(solved, self.values, key)
        # The values of the epochs no later block reads (their state, offset and drift) are not kept either: not
        # the variables a later epoch has too (a stationary emitter's one state, the run's one offset).
        next_start_s = self._start_s + self._stride_s
        first = next((r for r in block if r.time_s >= next_start_s), after)
        shared = {first.state_key, first.offset_key, first.drift_key, after.state_key, after.offset_key}
        for record in block:
            if record.time_s >= next_start_s:
                break
            for key, kind in record.new_keys.items():
                if kind != "bias" and key not in shared and self.values.exists(key):
                    self.values.erase(key)


def block_keys(block: list[EpochRecord], book: FactorBook) -> set[int]:
    """Every variable a block's factors and rows touch (the first record's links to the one before it excluded).

    Not the records' new keys as such: a bias opened in the block for rows before it (a look-back) has none.
    """
    keys: set[int] = set()
    for position, record in enumerate(block):
        keys.add(record.state_key)
        if record.offset_key is not None:
            keys.add(record.offset_key)
        keys.update(key for row_keys in book.assignment(record).additive_keys for key in row_keys)
        factors = [*book.current_model(record)[1]]
        if position:
            factors += [record.motion, record.offset_link]
        for factor in factors:
            if factor is not None:
                keys.update(factor.keys())
    return keys


def _values_of(values: gtsam.Values, keys: set[int]) -> gtsam.Values:
    """The entries of ``values`` at ``keys``; a bias not there yet starts at zero, as it will when it is made.

    (A later record's look-back opens a bias for rows of this block: the record that makes it is not read yet.)
    """
    subset = gtsam.Values()
    for key in sorted(keys):
        if key_dimension(key) == STATE_DIM:
            subset.insert(key, values.atVector(key))
        else:
            subset.insert(key, values.atDouble(key) if values.exists(key) else 0.0)
    return subset


def _copy_value(source: gtsam.Values, target: gtsam.Values, key: int) -> None:
    if not target.exists(key):  # made by a record not read yet, which inserts it (at zero)
        return
    if key_dimension(key) == STATE_DIM:
        target.update(key, source.atVector(key))
    else:
        target.update(key, source.atDouble(key))


def _select(track: Track, kept: NDArray[np.bool_]) -> Track:
    return Track(
        track.method, track.time_s[kept], track.state[kept], track.covariance[kept],
        track.carrier_offset_hz[kept], track.carrier_offset_std_hz[kept],
    )  # fmt: skip


def _concatenate(parts: list[Track]) -> Track:
    return Track(
        parts[0].method,
        *(np.concatenate([getattr(part, field) for part in parts]) for field in (
            "time_s", "state", "covariance", "carrier_offset_hz", "carrier_offset_std_hz"
        )),
    )  # fmt: skip


def _solve_records(
    context: TrackingContext,
    book: FactorBook,
    priors: list[gtsam.NonlinearFactor],
    values: gtsam.Values,
    records,
    visit: Callable[[EpochRecord], None] | None,
    *,
    first_block: bool,
) -> tuple[BatchProblem, gtsam.Values, list[tuple[float, int, int | None]]]:
    """Levenberg-Marquardt over the factors of ``records``: the problem, the solved values and the epochs.

    Outside the first block the first record's motion and offset links (to the record before it, not in the
    block) are left out, and so are the priors whose variables the block does not hold.
    """
    spec = context.spec.graph
    base = gtsam.NonlinearFactorGraph()
    stop_and_go = spec.manoeuvre_rate_per_s > 0 and not context.stationary
    steps: tuple[list, list, list] = ([], [], [])
    row_sigma: list = []
    row_share: list = []
    # One pass over the records (the archived ones are built as they are read, and not kept).
    parts: list[DopplerRows] = []
    additive: list[tuple[int, ...]] = []
    epochs: list[tuple[float, int, int | None]] = []
    previous = None
    for record in records:
        if visit is not None:
            visit(record)
        parts.append(record.rows)
        additive.extend(book.assignment(record).additive_keys)
        epochs.append((record.time_s, record.state_key, record.offset_key))
        motion, offset_link = record.motion, record.offset_link
        if previous is None and not first_block:
            motion = offset_link = None
        if stop_and_go and previous is not None:
            # Max-mixture motion: the batch relinearises every factor at every iteration, so the
            # choice of component is always made at the current estimate.
            steps[0].append(previous.state_key)
            steps[1].append(record.state_key)
            steps[2].append(round(max(record.time_s - previous.time_s, 1e-6), 9))
            motion = None
        # The error model as learned by the end of the run (the fixed one: as recorded).
        sigma_hz, bias_factors = book.current_model(record)
        row_sigma.append(sigma_hz)
        row_share.append(book.velocity_share(record))
        for factor in (motion, offset_link, *bias_factors):
            if factor is not None:
                base.add(factor)
        previous = record
    mixture = _mixture(context, steps, None) if stop_and_go else None
    for factor in priors:
        if all(values.exists(key) for key in factor.keys()):  # noqa: SIM118 (a factor is not iterable)
            base.add(factor)
    schedule = [(spec.robust_loss, spec.robust_threshold)]
    if spec.robust_loss in NON_CONVEX_LOSSES:
        schedule.insert(0, ("huber", spec.warm_start_huber_threshold))
    # One model evaluation over every row of the record per pass, and no Python callback per DFS.
    rows = DopplerRows.concatenate(parts)
    del parts
    sigma = np.concatenate(row_sigma)
    share = np.concatenate(row_share) if row_share else None
    for loss, threshold in schedule:
        problem = BatchProblem(base, rows, sigma, additive, loss, threshold, mixture, share)
        values = _solve(problem, values, spec)
    if stop_and_go and spec.manoeuvre_turn_rate_per_s > 0:
        # The turn component, whose std scales with the speed, joins once the stop-and-go solution is in, and only
        # if some step prefers it there: started from the online estimates, a component that wide takes kinks of
        # the online track as turns and keeps them (max-mixture has no way back from a cut chain).
        turning = _mixture(context, steps, values)
        if np.any(turning.chosen(values)[0] == 2):
            loss, threshold = schedule[-1]
            problem = BatchProblem(base, rows, sigma, additive, loss, threshold, turning, share)
            values = _solve(problem, values, spec)
    return problem, values, epochs


def _solve(problem: BatchProblem, values: gtsam.Values, spec) -> gtsam.Values:
    """Levenberg-Marquardt on ``problem`` from ``values`` with the smoother's settings (``spec``: the GraphSpec)."""
    solved, _ = levenberg_marquardt(
        problem,
        values,
        max_iterations=spec.batch_max_iterations,
        relative_tolerance=spec.batch_relative_tolerance,
        initial_damping=spec.batch_initial_damping,
    )
    return solved


def _mixture(context: TrackingContext, steps, values: gtsam.Values | None) -> MixtureMotion:
    """The max-mixture motion of the steps ``(previous keys, current keys, dt)``: steady and jump, and with
    ``values`` the turn too, its std from the speed before each step at ``values``."""
    spec = context.spec.graph
    components = []
    for previous, dt_s in zip(steps[0], steps[2], strict=True):
        turn_rate, turn = 0.0, 0.0
        if values is not None:
            speed = float(np.hypot(*values.atVector(previous)[2:4]))
            turn_rate = spec.manoeuvre_turn_rate_per_s
            turn = turn_sigma_mps(spec.manoeuvre_velocity_sigma_mps, spec.manoeuvre_turn_speed_ratio, speed)
        components.append(
            manoeuvre_components(
                dt_s, context.spec.accel_sigma, spec.manoeuvre_rate_per_s, spec.manoeuvre_velocity_sigma_mps,
                turn_rate, turn,
            )
        )  # fmt: skip
    return MixtureMotion(steps[0], steps[1], components)


def _track_from(problem: BatchProblem, values: gtsam.Values, epochs: list[tuple[float, int, int | None]]) -> Track:
    """The smoother's track at every epoch ``(time [s], state key, offset key or None)``."""
    try:
        marginals = gtsam.Marginals(problem.linearize(values), values)
    except RuntimeError as error:
        if not is_indeterminate(error):
            raise
        marginals = None
        warnings.warn(
            "smoother: no marginal covariances, the smoothed system is indeterminate (GTSAM "
            "IndeterminateLinearSystemException); its covariances and offset stds are NaN",
            RuntimeWarning,
            stacklevel=2,
        )
    # Straight into the track's arrays (an Estimate and its arrays per epoch would be held until the end).
    n = len(epochs)
    state = np.empty((n, STATE_DIM))
    covariance = np.full((n, STATE_DIM, STATE_DIM), np.nan)
    offset, offset_std = np.full(n, np.nan), np.full(n, np.nan)
    for epoch, (_, key, offset_key) in enumerate(epochs):
        state[epoch] = values.atVector(key)
        if marginals is not None:
            covariance[epoch] = marginals.marginalCovariance(key)
        if offset_key is not None:
            offset[epoch] = values.atDouble(offset_key)
            if marginals is not None:
                offset_std[epoch] = float(np.sqrt(marginals.marginalCovariance(offset_key)[0, 0]))
    time_s = np.array([time_s for time_s, _, _ in epochs], float)
    return Track("smoother", time_s, state, covariance, offset, offset_std)
