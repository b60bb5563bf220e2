"""Posterior Cramér-Rao lower bound (PCRLB) of the emitter position along the true trajectory.

Tichavský, Muravchik & Nehorai (1998) recursion of the Bayesian information matrix for linear
dynamics ``x_{k+1} = F_k x_k + w_k``, ``w_k ~ N(0, Q_k)``::

    J_{k+1} = (Q_k + F_k J_k^-1 F_k^T)^-1 + sum_uav H_k^T R^-1 H_k

with ``H`` the Jacobian of the project's Doppler model (:func:`sdftrack.doppler.planar_doppler_jacobian`)
at the TRUE emitter state and the TRUE UAV positions and velocities, and ``R = sigma^2`` of each
DFS's true propagation state plus the DFS error that the UAVs' navigation errors cause (the trackers
see only the reported UAV states; :func:`navigation_sigma_hz`). The expectation over the state in
the Fisher term is replaced by its value on the true trajectory (the usual "PCRLB along the
truth"). The bound on the position RMSE at epoch k is ``sqrt(trace of the 2x2 position block of J_k^-1)``.

Choices (see docs/graph.md):

- state: ``[x, y, vx, vy]`` with the trackers' constant-velocity model, :mod:`sdftrack.motion` (``accel_sigma``),
  ``[x, y]`` with no process noise for a stationary emitter; the carrier offset is a further
  random-walk state when the trackers estimate it (prior ``carrier_offset_sigma_hz``);
- initial information ``J_0``: a diffuse prior of ``bound.initial_position_sigma_m`` (1 km) position
  std and the trackers' velocity prior (``ekf.initial_speed_sigma_mps``), plus the first epoch's DFSs;
- NLOS: by default ``sigma^2 = noise^2 + bias^2`` of the error model, the bias taken as white
  (optimistic where the bias is correlated over a stretch); optionally (``nlos_bias``) the bias
  of every UAV is a Gauss-Markov state, drawn afresh at the start of each true NLOS stretch as the
  error model simulates it, with the white noise alone in the rows; gross outliers are left out,
  since the robust estimators are meant to reject them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import doppler_gradients, planar_doppler_jacobian
from sdftrack.estimate.base import TrackingContext
from sdftrack.motion import constant_velocity_model, velocity_jump_covariance
from sdftrack.types import MeasurementSet, Propagation, Truth

#: Rows are matched to truth epochs closer than this [s]. Not a model constant: rows and truth
#: share their epoch times, this only absorbs the rounding of times written to a log.
TIME_MATCH_TOLERANCE_S = 1e-3


@dataclass(frozen=True)
class NlosBiasProcess:
    """How each UAV's NLOS bias evolves within a stretch, as the simulator draws it (``measurement.nlos``).

    Every true NLOS stretch starts from a fresh ``N(0, sigma_hz^2)``; within it the bias is
    ``gauss_markov`` (first order, ``correlation_s``), ``constant``, or a ``random_walk`` of
    ``walk_hz_per_sqrt_s``.
    """

    sigma_hz: float
    kind: str = "gauss_markov"
    correlation_s: float = 30.0
    walk_hz_per_sqrt_s: float = 0.0

    def step(self, dt_s: float) -> tuple[float, float]:
        """Transition ``phi`` and process variance ``q`` [Hz^2] of one step of ``dt_s``."""
        if self.kind == "constant":
            return 1.0, 0.0
        if self.kind == "random_walk":
            return 1.0, self.walk_hz_per_sqrt_s**2 * dt_s
        phi = float(np.exp(-dt_s / self.correlation_s))
        return phi, self.sigma_hz**2 * (1 - phi**2)


def true_manoeuvre_epochs(truth: Truth, threshold_mps: float = 0.1) -> NDArray[np.bool_]:
    """Epochs whose step from the previous one holds an abrupt change of the true velocity (> ``threshold_mps``)."""
    velocity = np.asarray(truth.emitter_velocity_mps, float)[:, :2]
    change = np.zeros(len(velocity), bool)
    change[1:] = np.linalg.norm(np.diff(velocity, axis=0), axis=1) > threshold_mps
    return change


def fisher_information(
    state: NDArray[np.float64],
    uav_position_m: NDArray[np.float64],
    uav_velocity_mps: NDArray[np.float64],
    sigma_hz: NDArray[np.float64],
    carrier_hz: float,
    emitter_altitude_m: float,
) -> NDArray[np.float64]:
    """Fisher information of independent DFSs about the planar state: ``sum_i g_i g_i^T / sigma_i^2``.

    Parameters
    ----------
    state : ndarray (4,) or (5,)
        ``[x, y, vx, vy]`` (+ carrier offset) [m, m, m/s, m/s, Hz].
    uav_position_m, uav_velocity_mps : ndarray (n, 3)
        UAV positions [m] and velocities [m/s].
    sigma_hz : ndarray (n,)
        DFS standard deviations [Hz].
    carrier_hz : float
        Nominal carrier [Hz].
    emitter_altitude_m : float
        Emitter height [m].

    Returns
    -------
    ndarray (4, 4) or (5, 5)
        Information in the units of ``state`` (e.g. [1/m^2] on the position block).
    """
    gradient = planar_doppler_jacobian(state, uav_position_m, uav_velocity_mps, carrier_hz, emitter_altitude_m)
    weighted = gradient / np.asarray(sigma_hz, float)[:, None]
    return weighted.T @ weighted


def measurement_sigma_for_bound(simulation, white_nlos: bool = False, navigation: bool = True) -> NDArray[np.float64]:
    """DFS std per measurement row for the bound [Hz], from the scenario's error model and the true states.

    Error-model measurements: LOS and OLOS rows take their Gaussian sigma; NLOS rows
    ``sqrt(sigma^2 + bias_sigma^2)`` (white noise plus the stretch bias, outliers excluded), or only
    the white ``sigma`` when ``white_nlos`` (for :func:`pcrlb_position_m` with ``nlos_bias``, which
    models the bias as a state); a std the log reports wins. Signal-level measurements:
    :func:`signal_sigma_hz`.
    The UAV navigation errors are added in variance (:func:`navigation_sigma_hz`): the trackers
    only know the reported UAV states, so the DFS they can explain carries those errors too.

    Parameters
    ----------
    simulation : sdftrack.simulate.run.Simulation
    white_nlos : bool
        Leave the bias out of the NLOS std.
    navigation : bool
        Add the navigation errors' DFS std (default); ``False`` gives the bound for exact UAV states.

    Returns
    -------
    ndarray (N,)
        Aligned with ``simulation.measurements`` [Hz].
    """
    spec = simulation.scenario.measurement
    state = np.asarray(simulation.true_propagation)
    if spec.model == "signal":
        sigma = signal_sigma_hz(simulation)
    else:
        nlos = spec.nlos.sigma_hz if white_nlos else np.hypot(spec.nlos.sigma_hz, spec.nlos.bias_sigma_hz)
        sigma = np.select(
            [state == Propagation.LOS, state == Propagation.OLOS], [spec.los.sigma_hz, spec.olos.sigma_hz], nlos
        )
        reported = np.asarray(simulation.measurements.doppler_sigma_hz, float)
        sigma = np.where(np.isfinite(reported) & (reported > 0), reported, sigma)
    if not navigation:
        return sigma
    return np.hypot(sigma, navigation_sigma_hz(simulation))


def signal_sigma_hz(simulation) -> NDArray[np.float64]:
    """DFS std per row of signal-level measurements [Hz]: the receiver's own, or its channel's if larger.

    The receiver reports the std of its tone-frequency estimate (about the tone's Cramér-Rao bound,
    mHz at a strong signal). The channel adds what it cannot see: in NLOS the strongest scattered
    path's Doppler, not the direct one's, is measured (scatterers drawn afresh every interval, so
    white between rows), and fading in LOS. Those have no closed form, so the std of the realised
    errors against the true DFS is taken per true propagation state over the run, robustly (1.4826
    times the median absolute deviation: gross errors are left out as the error model's outliers are,
    since the robust estimators are meant to reject them). Each row takes the larger of the two.

    Parameters
    ----------
    simulation : sdftrack.simulate.run.Simulation

    Returns
    -------
    ndarray (N,)
        Aligned with ``simulation.measurements`` [Hz] (without the navigation errors).
    """
    rows = simulation.measurements
    state = np.asarray(simulation.true_propagation)
    error = np.asarray(rows.doppler_hz, float) - np.asarray(simulation.true_doppler_hz, float)
    channel = np.zeros(len(error))
    for value in np.unique(state):
        mine = (state == value) & np.isfinite(error)
        if mine.any():
            spread = error[mine] - np.median(error[mine])
            channel[state == value] = 1.4826 * np.median(np.abs(spread))
    reported = np.asarray(rows.doppler_sigma_hz, float)
    return np.fmax(np.where(np.isfinite(reported), reported, 0.0), channel)


def navigation_sigma_hz(simulation) -> NDArray[np.float64]:
    """Std of the DFS error that the UAV navigation errors cause, per measurement row [Hz].

    The simulator reports each UAV's position and velocity with independent white errors per axis
    and epoch (``measurement.navigation``); a tracker predicts the DFS from the reported state, so
    to first order each row carries ``g_p . dp + g_v . dv`` more error, ``g`` the Doppler model's
    gradient w.r.t. the UAV's position and velocity (:func:`sdftrack.doppler.doppler_gradients`;
    the same magnitude as w.r.t. the emitter's). Independent between rows, it is white DFS noise
    of variance ``s_p^2 |g_p|^2 + s_v^2 |g_v|^2``: marginalising the UAV states (nuisance
    parameters with those priors) out of the Bayesian information gives exactly this ``R``.

    Parameters
    ----------
    simulation : sdftrack.simulate.run.Simulation

    Returns
    -------
    ndarray (N,)
        Aligned with ``simulation.measurements`` [Hz]; zero where the scenario has no navigation error,
        and for rows not matched to a truth epoch (which the bound leaves out anyway).
    """
    navigation = simulation.scenario.measurement.navigation
    truth, rows = simulation.truth, simulation.measurements
    out = np.zeros(len(rows.time_s))
    if navigation.position_sigma_m == 0 and navigation.velocity_sigma_mps == 0:
        return out
    epoch, matched = _rows_to_epochs(truth.time_s, rows.time_s, np.ones(len(rows.time_s)))
    uav_position, uav_velocity = _true_uav_states(truth, np.asarray(rows.uav), epoch)
    d_position, d_velocity = doppler_gradients(
        truth.emitter_position_m[epoch], truth.emitter_velocity_mps[epoch], uav_position, uav_velocity,
        simulation.scenario.carrier_hz,
    )  # fmt: skip
    variance = navigation.position_sigma_m**2 * np.sum(d_position**2, axis=-1)
    variance += navigation.velocity_sigma_mps**2 * np.sum(d_velocity**2, axis=-1)
    out[matched] = np.sqrt(variance[matched])
    return out


def pcrlb_position_m(
    truth: Truth,
    measurements: MeasurementSet,
    measurement_sigma_hz: NDArray[np.float64],
    context: TrackingContext,
    *,
    initial_position_std_m: float | None = None,
    initial_speed_std_mps: float | None = None,
    accel_sigma: float | None = None,
    nlos_bias: tuple[float, float] | NlosBiasProcess | None = None,
    carrier_walk_hz_per_sqrt_s: float | None = None,
    carrier_drift_sigma_hz_per_s: float = 0.0,
    manoeuvres: tuple[NDArray[np.bool_], float] | None = None,
) -> NDArray[np.float64]:
    """PCRLB of the emitter position at every truth epoch [m].

    Parameters
    ----------
    truth : Truth
        True emitter and UAV states on the epochs (the bound uses the TRUE UAV positions).
    measurements : MeasurementSet
        Which UAV measured at which time: each row adds one DFS to its epoch (the UAV's reported
        position is not used).
    measurement_sigma_hz : ndarray (N,)
        DFS std per row [Hz] (e.g. :func:`measurement_sigma_for_bound`); rows with a non-finite
        or non-positive std add no information.
    context : TrackingContext
        Motion model (``cv``/``stationary``), ``accel_sigma``, carrier-offset settings, carrier.
    initial_position_std_m : float, optional
        Position std of the diffuse prior [m]; default ``context.spec.bound.initial_position_sigma_m``.
    initial_speed_std_mps : float, optional
        Velocity std of the prior [m/s]; default ``context.spec.ekf.initial_speed_sigma_mps``.
    accel_sigma : float, optional
        Override of the CV process noise [m/s^1.5]; 0 gives a deterministic CV model.
    nlos_bias : NlosBiasProcess or (float, float), optional
        Model each UAV's NLOS bias as a state, drawn afresh at the start of every true NLOS
        stretch and evolving as the error model simulates it (a ``(bias_sigma_hz, correlation_s)``
        pair is a Gauss-Markov bias); give then the white NLOS std in ``measurement_sigma_hz``.
        Default: no bias state (the bias variance belongs in the NLOS sigma).
    carrier_walk_hz_per_sqrt_s : float, optional
        Random-walk intensity of the carrier offset state [Hz/sqrt(s)]; default the trackers'
        ``carrier_offset_walk_hz_per_sqrt_s``.
    carrier_drift_sigma_hz_per_s : float
        With an estimated offset and > 0: the offset drifts at a constant unknown rate, a further
        state of this prior std [Hz/s]. Default 0: no drift.
    manoeuvres : (ndarray (K,) of bool, float), optional
        ``(epochs, jump_sigma_mps)``: the bound conditioned on the true manoeuvre sequence of a
        stop-and-go model (Bessell et al. 2003): the steps into the flagged epochs (e.g.
        :func:`true_manoeuvre_epochs`) add :func:`sdftrack.motion.velocity_jump_covariance` to ``Q``. Default: CV only.

    Returns
    -------
    ndarray (K,)
        ``sqrt(trace(J_k^-1[:2, :2]))`` [m], one per ``truth.time_s``.
    """
    if isinstance(nlos_bias, tuple):
        nlos_bias = NlosBiasProcess(nlos_bias[0], "gauss_markov", nlos_bias[1])
    spec = context.spec
    stationary = context.stationary
    with_offset = context.estimates_offset
    accel = spec.accel_sigma if accel_sigma is None else accel_sigma
    speed_std = spec.ekf.initial_speed_sigma_mps if initial_speed_std_mps is None else initial_speed_std_mps
    position_std = spec.bound.initial_position_sigma_m if initial_position_std_m is None else initial_position_std_m
    # Columns of the Doppler Jacobian kept in the bound's state, then one bias state per UAV.
    columns = [0, 1] if stationary else [0, 1, 2, 3]
    if with_offset:
        columns.append(4)
    # A drift-rate state after the offset: the DFS does not see it directly (its design column stays zero).
    with_drift = with_offset and carrier_drift_sigma_hz_per_s > 0
    n_core = len(columns) + with_drift
    uav_ids = list(truth.uav_position_m) if nlos_bias is not None else []
    bias_index = {u: n_core + i for i, u in enumerate(uav_ids)}
    n = n_core + len(uav_ids)

    epoch_of_row, usable = _rows_to_epochs(truth.time_s, measurements.time_s, measurement_sigma_hz)
    sigma = np.asarray(measurement_sigma_hz, float)
    uav = np.asarray(measurements.uav)

    prior = np.zeros(n)
    prior[:2] = position_std**-2
    if not stationary:
        prior[2:4] = speed_std**-2
    if with_offset:
        prior[len(columns) - 1] = spec.carrier_offset_sigma_hz**-2
    if with_drift:
        prior[n_core - 1] = carrier_drift_sigma_hz_per_s**-2
    if nlos_bias is not None:
        prior[n_core:] = nlos_bias.sigma_hz**-2
    information = np.diag(prior)
    bound = np.empty(len(truth.time_s))
    order = np.argsort(epoch_of_row[usable], kind="stable")
    rows_by_epoch = np.split(
        np.flatnonzero(usable)[order], np.cumsum(np.bincount(epoch_of_row[usable], minlength=len(truth.time_s)))[:-1]
    )
    walk = spec.carrier_offset_walk_hz_per_sqrt_s if carrier_walk_hz_per_sqrt_s is None else carrier_walk_hz_per_sqrt_s
    offset_index = len(columns) - 1 if with_offset else None
    motion = _Motion(n, stationary, accel, offset_index, walk, with_drift, nlos_bias, n_core)
    fisher = _fisher_by_epoch(truth, uav, sigma, np.flatnonzero(usable), epoch_of_row, context, columns, bias_index, n)
    for k, rows in enumerate(rows_by_epoch):
        if k > 0:
            jump = manoeuvres[1] if manoeuvres is not None and manoeuvres[0][k] and not stationary else 0.0
            information = motion.predict(information, truth.time_s[k] - truth.time_s[k - 1], jump)
        for u in uav_ids:
            # A new true NLOS stretch: its bias is drawn afresh, independent of everything known.
            state = truth.propagation[u]
            if state[k] == Propagation.NLOS and (k == 0 or state[k - 1] != Propagation.NLOS):
                information = _redraw(information, bias_index[u], nlos_bias.sigma_hz)
        if len(rows):
            information = information + fisher[k]
        bound[k] = np.sqrt(np.trace(np.linalg.inv(information)[:2, :2]))
    return bound


def _fisher_by_epoch(
    truth: Truth,
    uav: NDArray[np.str_],
    sigma_hz: NDArray[np.float64],
    rows: NDArray[np.int64],
    epoch_of_row: NDArray[np.int64],
    context: TrackingContext,
    columns: list[int],
    bias_index: dict[str, int],
    n: int,
) -> NDArray[np.float64]:
    """Fisher information of every epoch's DFSs, ``sum H^T H / sigma^2`` (K, n, n), in one pass over the rows."""
    epochs = epoch_of_row[rows]
    names = [str(u) for u in uav[rows]]
    uav_position, uav_velocity = _true_uav_states(truth, uav[rows], epochs)
    state = np.column_stack(
        [truth.emitter_position_m[epochs, :2], truth.emitter_velocity_mps[epochs, :2], truth.carrier_offset_hz[epochs]]
    )
    altitude = truth.emitter_position_m[epochs, 2]
    # The planar model takes one emitter altitude: the truth's altitude is constant over a run
    # in practice, but is honoured per row by evaluating each distinct value.
    gradient = np.empty((len(rows), 5))
    for value in np.unique(altitude):
        same = altitude == value
        gradient[same] = planar_doppler_jacobian(
            state[same], uav_position[same], uav_velocity[same], context.carrier_hz, float(value)
        )
    design = np.zeros((len(rows), n))
    design[:, : len(columns)] = gradient[:, columns]
    for name, index in bias_index.items():
        nlos = np.array([u == name for u in names]) & (truth.propagation[name][epochs] == Propagation.NLOS)
        design[nlos, index] = 1.0
    weighted = design / sigma_hz[rows, None]
    fisher = np.zeros((len(truth.time_s), n, n))
    np.add.at(fisher, epochs, weighted[:, :, None] * weighted[:, None, :])
    return fisher


def _true_uav_states(
    truth: Truth, uav: NDArray[np.str_], epoch: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The TRUE position [m] and velocity [m/s] (n, 3) of each row's UAV at its truth epoch."""
    uav = np.asarray(uav).astype(str)
    position, velocity = np.empty((len(uav), 3)), np.empty((len(uav), 3))
    for name in np.unique(uav):
        mine = uav == name
        position[mine] = truth.uav_position_m[name][epoch[mine]]
        velocity[mine] = truth.uav_velocity_mps[name][epoch[mine]]
    return position, velocity


def pcrlb_for_simulation(
    simulation, context: TrackingContext, nlos_bias_states: bool | None = None, **options
) -> NDArray[np.float64]:
    """:func:`pcrlb_position_m` of a :class:`~sdftrack.simulate.run.Simulation`: the bound ``evaluate`` reports.

    Parameters
    ----------
    simulation : sdftrack.simulate.run.Simulation
    context : TrackingContext
    nlos_bias_states : bool, optional
        Model the NLOS biases as states that evolve as the scenario's ``measurement.nlos`` draws
        them (:class:`NlosBiasProcess`; white NLOS std in the rows) instead of adding their variance
        to the NLOS std: the bound of the model the simulator draws from, larger where a bias holds
        over a stretch. Default: for error-model measurements, whose biases hold over a stretch; not
        for signal-level ones, whose scattering is drawn afresh every interval.
        The carrier offset (when the trackers estimate it) walks as simulated
        (``emitter.carrier_offset.random_walk_hz_per_sqrt_s``) and, if the simulated one drifts, has a
        drift-rate state with the trackers' prior (``graph.carrier_drift_sigma_hz_per_s``).
    **options
        Passed to :func:`pcrlb_position_m`.
    """
    if nlos_bias_states is None:
        nlos_bias_states = simulation.scenario.measurement.model == "error"
    # The carrier offset evolves as simulated: the true walk, and an unknown rate (the trackers' prior) if it drifts.
    carrier = simulation.scenario.emitter.carrier_offset
    options.setdefault("carrier_walk_hz_per_sqrt_s", carrier.random_walk_hz_per_sqrt_s)
    if carrier.drift_hz_per_s != 0:
        options.setdefault("carrier_drift_sigma_hz_per_s", context.spec.graph.carrier_drift_sigma_hz_per_s)
    sigma = measurement_sigma_for_bound(simulation, white_nlos=nlos_bias_states)
    if nlos_bias_states:
        nlos = simulation.scenario.measurement.nlos
        options["nlos_bias"] = NlosBiasProcess(
            nlos.bias_sigma_hz, nlos.bias_kind, nlos.bias_correlation_s, nlos.bias_walk_hz_per_sqrt_s
        )
    return pcrlb_position_m(simulation.truth, simulation.measurements, sigma, context, **options)


class _Motion:
    """Prediction of the information matrix: ``(Q + F J^-1 F^T)^-1``, or ``F^-T J F^-1`` when ``Q = 0``."""

    def __init__(self, n, stationary, accel, offset_index, walk, with_drift, nlos_bias, n_core) -> None:
        self.n, self.stationary, self.accel = n, stationary, accel
        self.offset_index, self.walk, self.with_drift = offset_index, walk, with_drift
        self.nlos_bias, self.n_core = nlos_bias, n_core

    def predict(
        self, information: NDArray[np.float64], dt_s: float, jump_sigma_mps: float = 0.0
    ) -> NDArray[np.float64]:
        n, n_core = self.n, self.n_core
        transition = np.eye(n)
        process = np.zeros((n, n))
        if not self.stationary:
            f, q = constant_velocity_model(dt_s, self.accel)
            transition[:4, :4], process[:4, :4] = f, q + velocity_jump_covariance(dt_s, jump_sigma_mps)
        if self.offset_index is not None:
            process[self.offset_index, self.offset_index] = self.walk**2 * dt_s
            if self.with_drift:
                transition[self.offset_index, self.offset_index + 1] = dt_s
        if self.nlos_bias is not None:
            phi, q = self.nlos_bias.step(dt_s)
            for i in range(n_core, n):
                transition[i, i] = phi
                process[i, i] = q
        if not np.any(process):
            inverse_transition = np.linalg.inv(transition)
            return inverse_transition.T @ information @ inverse_transition
        predicted_covariance = process + transition @ np.linalg.inv(information) @ transition.T
        return np.linalg.inv(predicted_covariance)


def _redraw(information: NDArray[np.float64], index: int, sigma: float) -> NDArray[np.float64]:
    """Information after state ``index`` is replaced by a fresh, independent draw of std ``sigma``.

    The old value is marginalised out (Schur complement), the new one enters with ``1/sigma^2``.
    """
    others = np.delete(np.arange(len(information)), index)
    kept = information[np.ix_(others, others)]
    cross = information[others, index]
    marginal = kept - np.outer(cross, cross) / information[index, index]
    out = np.zeros_like(information)
    out[np.ix_(others, others)] = marginal
    out[index, index] = sigma**-2
    return out


def _rows_to_epochs(epoch_time_s, row_time_s, sigma_hz) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Truth epoch index of every row, and which rows take part (matched in time, finite positive std)."""
    epoch_time_s = np.asarray(epoch_time_s, float)
    row_time_s = np.asarray(row_time_s, float)
    right = np.clip(np.searchsorted(epoch_time_s, row_time_s), 0, len(epoch_time_s) - 1)
    left = np.clip(right - 1, 0, len(epoch_time_s) - 1)
    nearest = np.where(np.abs(epoch_time_s[left] - row_time_s) < np.abs(epoch_time_s[right] - row_time_s), left, right)
    sigma = np.asarray(sigma_hz, float)
    usable = (np.abs(epoch_time_s[nearest] - row_time_s) < TIME_MATCH_TOLERANCE_S) & np.isfinite(sigma) & (sigma > 0)
    return nearest.astype(np.int64), usable
