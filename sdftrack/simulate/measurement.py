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
from sdftrack.simulate.nlos_error import (
    constant_stretch_bias_hz,
    multipath_doppler_error_hz,
    random_walk_stretch_bias_hz,
)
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


def nlos_bias_hz(
    propagation: NDArray[np.int64], interval_s: float, sigma_hz: float, correlation_s: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """Gauss-Markov bias, drawn afresh at the start of every NLOS stretch, zero outside NLOS."""
    bias = np.zeros(len(propagation))
    phi = np.exp(-interval_s / correlation_s)
    innovation = sigma_hz * np.sqrt(1 - phi**2)
    current = 0.0
    for k, state in enumerate(propagation):
        if state != Propagation.NLOS:
            continue
        starts_stretch = k == 0 or propagation[k - 1] != Propagation.NLOS
        current = (
            sigma_hz * rng.standard_normal() if starts_stretch else phi * current + innovation * rng.standard_normal()
        )
        bias[k] = current
    return bias


def stretch_bias_hz(spec: MeasurementSpec, propagation: NDArray[np.int64], rng: np.random.Generator):
    """The NLOS bias of ``spec.nlos.bias_kind`` per epoch, zero outside NLOS [Hz]."""
    nlos = spec.nlos
    if nlos.bias_kind == "constant":
        return constant_stretch_bias_hz(propagation, nlos.bias_sigma_hz, rng)
    if nlos.bias_kind == "random_walk":
        return random_walk_stretch_bias_hz(
            propagation, spec.interval_s, nlos.bias_sigma_hz, nlos.bias_walk_hz_per_sqrt_s, rng
        )
    return nlos_bias_hz(propagation, spec.interval_s, nlos.bias_sigma_hz, nlos.bias_correlation_s, rng)


class ErrorModelSource:
    """True DFS plus the scenario's error model per propagation state."""

    def __init__(self, spec: MeasurementSpec, carrier_hz: float) -> None:
        self._spec = spec
        self._carrier_hz = carrier_hz

    def measure(self, kinematics: UavKinematics, rng: np.random.Generator) -> SourceOutput:
        spec, state = self._spec, kinematics.propagation
        bias_rng, noise_rng, outlier_rng, power_rng = rng.spawn(4)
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
        error = sigma * noise_rng.standard_normal(len(state))
        error += stretch_bias_hz(spec, state, bias_rng)
        if spec.nlos.multipath is not None:
            # A fifth child stream, so the four above are drawn as without multipath.
            (multipath_rng,) = rng.spawn(1)
            spread = multipath_doppler_error_hz(
                spec.nlos.multipath, kinematics.position_m, kinematics.velocity_mps,
                kinematics.emitter_position_m, self._carrier_hz, multipath_rng,
            )  # fmt: skip
            error += np.where(state == Propagation.NLOS, spread, 0.0)
        is_outlier = (state == Propagation.NLOS) & (outlier_rng.random(len(state)) < spec.nlos.outlier_probability)
        error += np.where(is_outlier, spec.nlos.outlier_sigma_hz * outlier_rng.standard_normal(len(state)), 0.0)
        range_m = np.linalg.norm(kinematics.emitter_position_m - kinematics.position_m, axis=-1)
        power = received_power_dbm(spec.power, range_m, state, self._carrier_hz, power_rng)
        n = len(state)
        return SourceOutput(
            doppler_hz=true_doppler + error,
            power_dbm=power,
            doppler_sigma_hz=np.full(n, np.nan),
            propagation_cue=np.full(n, PROPAGATION_UNKNOWN, dtype=np.int64),
        )
