"""Measurement-level source: the true DFS plus a modelled error, and the received power.

A measurement source turns the true kinematics and propagation states of one
run into the DFS and power each UAV reports. The signal-level source
(:mod:`sdftrack.simulate.signal`) answers the same call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import doppler_shift_hz, wavelength_m
from sdftrack.scenario.schema import MeasurementSpec, PowerModel
from sdftrack.simulate.nlos_error import ConstantStretchBias, MultipathSpreadError, RandomWalkStretchBias
from sdftrack.simulate.trajectory import SampledTrajectory
from sdftrack.types import PROPAGATION_UNKNOWN, Propagation


@dataclass(frozen=True)
class UavKinematics:
    """One UAV's truth on the epochs, and its full trajectory (for the signal level).

    Attributes
    ----------
    time_s : ndarray (K,)
        Epoch times: centres of the DFS intervals [s].
    position_m, velocity_mps : ndarray (K, 3)
        True UAV position [m] and velocity [m/s] at the epochs.
    emitter_position_m, emitter_velocity_mps : ndarray (K, 3)
        True emitter position [m] and velocity [m/s] at the epochs.
    carrier_offset_hz : ndarray (K,)
        True transmitter carrier offset [Hz].
    propagation : ndarray (K,) of int
        True propagation state.
    trajectory, emitter_trajectory : SampledTrajectory
        Continuous-time truth, for sources that integrate over an interval.
    """

    time_s: NDArray[np.float64]
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]
    emitter_position_m: NDArray[np.float64]
    emitter_velocity_mps: NDArray[np.float64]
    carrier_offset_hz: NDArray[np.float64]
    propagation: NDArray[np.int64]
    trajectory: SampledTrajectory
    emitter_trajectory: SampledTrajectory


@dataclass(frozen=True)
class SourceOutput:
    """What a source reports for one UAV on its epochs (all arrays (K,))."""

    doppler_hz: NDArray[np.float64]
    power_dbm: NDArray[np.float64]
    doppler_sigma_hz: NDArray[np.float64]
    propagation_cue: NDArray[np.int64]


def received_power_dbm(
    power: PowerModel,
    range_m: NDArray[np.float64],
    propagation: NDArray[np.int64],
    carrier_hz: float,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """Received power in the emitter's channel, noise included [dBm].

    EIRP + gain - reference loss at 1 m - 10 n log10(range) - excess loss of the
    propagation state + log-normal shadowing, added to the noise floor in linear
    power (what an energy detector measures).
    """
    reference_loss_db = 20 * np.log10(4 * np.pi / wavelength_m(carrier_hz))
    excess_db = np.select(
        [propagation == Propagation.OLOS, propagation == Propagation.NLOS],
        [power.olos_excess_loss_db, power.nlos_excess_loss_db],
        0.0,
    )
    signal_dbm = (
        power.transmit_power_dbm
        + power.receive_gain_db
        - reference_loss_db
        - 10 * power.path_loss_exponent * np.log10(range_m)
        - excess_db
        + power.shadowing_sigma_db * rng.standard_normal(len(range_m))
    )
    return 10 * np.log10(10 ** (signal_dbm / 10) + 10 ** (power.noise_floor_dbm / 10))


class NlosBias:
    """Gauss-Markov bias of one UAV, drawn afresh at the start of every NLOS stretch, zero outside NLOS.

    Stateful, so a run can be drawn whole or one epoch at a time with the same draws.

    Parameters
    ----------
    interval_s : float
        Epoch spacing [s].
    sigma_hz : float
        Stationary std of the bias [Hz].
    correlation_s : float
        Correlation time of the bias [s].
    rng : numpy.random.Generator
        The bias stream (one normal draw per NLOS epoch).
    """

    def __init__(self, interval_s: float, sigma_hz: float, correlation_s: float, rng: np.random.Generator) -> None:
        self._sigma_hz = sigma_hz
        self._phi = np.exp(-interval_s / correlation_s)
        self._innovation_hz = sigma_hz * np.sqrt(1 - self._phi**2)
        self._rng = rng
        self._current_hz = 0.0
        self._previous_state: int | None = None

    def next(self, propagation: NDArray[np.int64]) -> NDArray[np.float64]:
        """The bias on the next ``len(propagation)`` epochs, whose true states these are [Hz]."""
        bias = np.zeros(len(propagation))
        for k, state in enumerate(propagation):
            starts_stretch = self._previous_state != Propagation.NLOS
            self._previous_state = int(state)
            if state != Propagation.NLOS:
                continue
            if starts_stretch:
                self._current_hz = self._sigma_hz * self._rng.standard_normal()
            else:
                self._current_hz = self._phi * self._current_hz + self._innovation_hz * self._rng.standard_normal()
            bias[k] = self._current_hz
        return bias


def nlos_bias_hz(
    propagation: NDArray[np.int64], interval_s: float, sigma_hz: float, correlation_s: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """Gauss-Markov bias of a whole run, drawn afresh at the start of every NLOS stretch, zero outside NLOS."""
    return NlosBias(interval_s, sigma_hz, correlation_s, rng).next(propagation)


def stretch_bias(spec: MeasurementSpec, rng: np.random.Generator):
    """The stateful NLOS bias of ``spec.nlos.bias_kind`` (its ``next(states)`` gives the bias [Hz])."""
    nlos = spec.nlos
    if nlos.bias_kind == "constant":
        return ConstantStretchBias(nlos.bias_sigma_hz, rng)
    if nlos.bias_kind == "random_walk":
        return RandomWalkStretchBias(spec.interval_s, nlos.bias_sigma_hz, nlos.bias_walk_hz_per_sqrt_s, rng)
    return NlosBias(spec.interval_s, nlos.bias_sigma_hz, nlos.bias_correlation_s, rng)


class ErrorModelRun:
    """The measurement-level error model of one UAV over one run, measured in order.

    The run can be measured whole (:class:`ErrorModelSource`) or an epoch at a time (the
    closed loop, whose UAV paths are only known epoch by epoch): the draws are the same.
    The white-noise and outlier draws do not depend on the states and are drawn up front;
    the Gauss-Markov NLOS bias is drawn as the states come in; the shadowing is drawn per
    epoch from its own stream.

    Parameters
    ----------
    spec : MeasurementSpec
        Error model and power model.
    carrier_hz : float
        Nominal carrier f0 [Hz].
    n_epochs : int
        Epochs of the run [-].
    rng : numpy.random.Generator
        This UAV's source stream.
    """

    def __init__(self, spec: MeasurementSpec, carrier_hz: float, n_epochs: int, rng: np.random.Generator) -> None:
        self._spec, self._carrier_hz = spec, carrier_hz
        bias_rng, noise_rng, outlier_rng, self._power_rng = rng.spawn(4)
        self._bias = stretch_bias(spec, bias_rng)
        # A fifth child stream, so the four above are drawn as without multipath.
        self._multipath = None if spec.nlos.multipath is None else MultipathSpreadError(
            spec.nlos.multipath, carrier_hz, rng.spawn(1)[0]
        )  # fmt: skip
        self._noise = noise_rng.standard_normal(n_epochs)
        self._outlier_draw = outlier_rng.random(n_epochs)
        self._outlier_noise = outlier_rng.standard_normal(n_epochs)
        self._next_epoch = 0

    def measure(self, kinematics: UavKinematics) -> SourceOutput:
        """DFS and power of the next ``len(kinematics.time_s)`` epochs of the run."""
        spec, state = self._spec, kinematics.propagation
        n = len(state)
        epochs = slice(self._next_epoch, self._next_epoch + n)
        if epochs.stop > len(self._noise):
            raise ValueError(f"the run has {len(self._noise)} epochs; epoch {epochs.stop - 1} asked for")
        self._next_epoch = epochs.stop
        true_doppler = doppler_shift_hz(
            kinematics.emitter_position_m,
            kinematics.emitter_velocity_mps,
            kinematics.position_m,
            kinematics.velocity_mps,
            self._carrier_hz,
            kinematics.carrier_offset_hz,
        )
        sigma = np.select(
            [state == Propagation.LOS, state == Propagation.OLOS],
            [spec.los.sigma_hz, spec.olos.sigma_hz],
            spec.nlos.sigma_hz,
        )
        error = sigma * self._noise[epochs]
        error += self._bias.next(state)
        if self._multipath is not None:
            spread = self._multipath.next(kinematics.position_m, kinematics.velocity_mps, kinematics.emitter_position_m)
            error += np.where(state == Propagation.NLOS, spread, 0.0)
        is_outlier = (state == Propagation.NLOS) & (self._outlier_draw[epochs] < spec.nlos.outlier_probability)
        error += np.where(is_outlier, spec.nlos.outlier_sigma_hz * self._outlier_noise[epochs], 0.0)
        range_m = np.linalg.norm(kinematics.emitter_position_m - kinematics.position_m, axis=-1)
        power = received_power_dbm(spec.power, range_m, state, self._carrier_hz, self._power_rng)
        return SourceOutput(
            doppler_hz=true_doppler + error,
            power_dbm=power,
            doppler_sigma_hz=np.full(n, np.nan),
            propagation_cue=np.full(n, PROPAGATION_UNKNOWN, dtype=np.int64),
        )


class ErrorModelSource:
    """True DFS plus the scenario's error model per propagation state."""

    def __init__(self, spec: MeasurementSpec, carrier_hz: float) -> None:
        self._spec = spec
        self._carrier_hz = carrier_hz

    def run(self, n_epochs: int, rng: np.random.Generator) -> ErrorModelRun:
        """One UAV's run of ``n_epochs``, to measure in order (whole or epoch by epoch)."""
        return ErrorModelRun(self._spec, self._carrier_hz, n_epochs, rng)

    def measure(self, kinematics: UavKinematics, rng: np.random.Generator) -> SourceOutput:
        """The whole run of one UAV at once."""
        return self.run(len(kinematics.propagation), rng).measure(kinematics)
