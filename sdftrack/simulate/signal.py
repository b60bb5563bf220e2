"""Signal-level source: complex baseband samples of the emitter per UAV per interval, then the DFS from them.

The channel, for each DFS interval of one UAV (``K`` intervals of ``N = fs * T``
samples, computed as one ``(K, N)`` block; no loop over samples):

* LOS / OLOS: the direct path with the exact phase of the moving UAV and the
  moving emitter, ``phase(t) = -2 pi (r(t) - r(t0)) / lambda``, ``r(t)`` the true
  range at every sample time, plus a diffuse part at the state's Rician K-factor:
  ``diffuse_paths`` horizontal plane waves with uniform azimuths of arrival around
  the UAV, each with the Doppler of the UAV's velocity along its direction. The
  OLOS attenuation is the power model's excess loss.
* NLOS: no direct path; a multi-elliptical scattering model (after Ziółkowski and
  Kelner) in "2D plus height": confocal ellipses in the horizontal plane with the
  emitter's and the UAV's ground points at the foci, semi-major axis
  ``a = (d + c tau) / 2`` and semi-minor ``b = sqrt(a^2 - d^2/4)`` (``d`` the
  horizontal distance), excess delays ``tau`` uniform up to
  ``max_excess_delay_factor`` delay spreads and ellipse powers from the
  exponential power-delay profile ``exp(-tau / delay_spread)``; scatterers at a
  uniform angle seen from the emitter, at height ``scatterer_height_m``; plus
  optional local scatterers on a ring around the emitter (von Mises angles). Each
  path's Doppler is the UAV's velocity along the UAV-scatterer direction plus the
  emitter's along the emitter-scatterer direction (two calls of
  :func:`sdftrack.doppler.doppler_shift_hz`), its phase random. The geometry is
  drawn afresh for every interval and held over it, so each scattered path keeps
  the Doppler of the interval centre.

The mean received signal power per interval is the scenario's
:class:`PowerModel` (path loss, excess loss per state, log-normal shadowing),
computed by the measurement-level :func:`received_power_dbm` itself without its
noise term. The transmitter's carrier offset, known at the interval centres, is
interpolated to every sample and integrated into the direct path's phase; the
scattered paths, which hold one frequency per interval, get its mean over the
interval. The receiver adds white Gaussian noise of ``k T0 B F`` with B the sample
rate (or the power model's noise floor, see ``SignalSpec.noise_power``).
Samples are in sqrt(mW): ``|x|^2`` is mW.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import SPEED_OF_LIGHT_MPS, doppler_shift_hz, wavelength_m
from sdftrack.measure.dfs import sample_times_s
from sdftrack.measure.receiver import ReceiverOutput, receive
from sdftrack.scenario.schema import MeasurementSpec
from sdftrack.scenario.signal_schema import SignalSpec
from sdftrack.simulate.measurement import SourceOutput, UavKinematics, received_power_dbm
from sdftrack.simulate.trajectory import SampledTrajectory
from sdftrack.types import Propagation

__all__ = ["ReceiverOutput", "SignalSource", "receive", "simulate_samples"]

BOLTZMANN_J_PER_K = 1.380649e-23
REFERENCE_TEMPERATURE_K = 290.0

#: Samples simulated at once (about 8 MB of complex128 per block).
BLOCK_SAMPLES = 1 << 19

#: Gaussian-gridding NUFFT (Greengard & Lee 2004): grid oversampling and kernel
#: half-width in grid points; with these the tone sums are accurate to ~1e-6.
_NUFFT_OVERSAMPLING = 2
_NUFFT_HALF_WIDTH = 6


def thermal_noise_dbm(bandwidth_hz: float, noise_figure_db: float) -> float:
    """Receiver noise power ``k T0 B F`` [dBm], T0 = 290 K."""
    return float(10 * np.log10(BOLTZMANN_J_PER_K * REFERENCE_TEMPERATURE_K * bandwidth_hz * 1e3) + noise_figure_db)


def noise_power_dbm(spec: MeasurementSpec) -> float:
    """Noise power in the sampled band that governs signal mode [dBm] (``signal.noise_power``)."""
    signal = spec.signal
    if signal.noise_power == "power_model":
        return spec.power.noise_floor_dbm
    return thermal_noise_dbm(signal.sample_rate_hz, signal.noise_figure_db)


def samples_per_interval(spec: MeasurementSpec) -> int:
    """Samples in one DFS interval, ``round(fs * T)`` [-]."""
    return max(2, round(spec.signal.sample_rate_hz * spec.interval_s))


def sum_of_tones(
    amplitude: NDArray[np.complex128], frequency_hz: NDArray[np.float64], n_samples: int, sample_rate_hz: float
) -> NDArray[np.complex128]:
    """``sum_m a_km exp(j 2 pi f_km t_n)`` on the centred sample times, shape (K, N).

    A type-1 non-uniform FFT by Gaussian gridding: each tone is spread over
    ``2 * 6`` points of a 2x oversampled frequency grid, one inverse FFT per
    interval, then the Gaussian is divided out. Costs one FFT of 2N per interval
    whatever the number of tones, against M complex exponentials per sample for
    the direct sum; relative error ~1e-6.

    Parameters
    ----------
    amplitude : ndarray (K, M) complex
        Complex amplitude of each tone at the interval centre [sqrt(mW)].
    frequency_hz : ndarray (K, M)
        Tone frequencies, ``|f| < fs / 2`` [Hz].
    n_samples : int
        Samples per interval N [-].
    sample_rate_hz : float
        Sample rate fs [Hz].
    """
    amplitude = np.asarray(amplitude, np.complex128)
    n_rows = amplitude.shape[0]
    grid_size = _NUFFT_OVERSAMPLING * n_samples
    spacing = 2 * np.pi / grid_size
    ratio = _NUFFT_OVERSAMPLING
    tau = np.pi * _NUFFT_HALF_WIDTH / (n_samples**2 * ratio * (ratio - 0.5))
    radians_per_sample = 2 * np.pi * np.asarray(frequency_hz, float) / sample_rate_hz
    # Output index k = n - floor(N/2); the centred time is k + shift, a half sample for even N,
    # so the shift's phase uses the unwrapped frequency.
    shift = n_samples // 2 - 0.5 * (n_samples - 1)
    shifted = amplitude * np.exp(1j * radians_per_sample * shift)
    omega = np.mod(radians_per_sample, 2 * np.pi)
    nearest = np.floor(omega / spacing).astype(np.int64)
    offsets = np.arange(-_NUFFT_HALF_WIDTH + 1, _NUFFT_HALF_WIDTH + 1)
    grid_index = nearest[..., None] + offsets
    kernel = np.exp(-((omega[..., None] - grid_index * spacing) ** 2) / (4 * tau))
    flat = (np.arange(n_rows)[:, None, None] * grid_size + np.mod(grid_index, grid_size)).ravel()
    length = n_rows * grid_size
    # The real and imaginary parts gridded apart, straight into one complex grid: the values of
    # ``bincount(re) + 1j * bincount(im)`` without its complex temporaries (half the time).
    grid = np.empty(length, np.complex128)
    grid.real = np.bincount(flat, (shifted.real[..., None] * kernel).ravel(), length)
    grid.imag = np.bincount(flat, (shifted.imag[..., None] * kernel).ravel(), length)
    transformed = np.fft.ifft(grid.reshape(n_rows, grid_size), axis=-1)
    k = np.arange(n_samples) - n_samples // 2
    deconvolution = np.sqrt(np.pi / tau) * np.exp(k**2 * tau)
    # Output k < 0 sits at the grid's end, k >= 0 at its start: the two slices multiplied straight
    # into the output (the values of ``transformed[:, k mod grid] * deconvolution``, without the gather).
    negative = n_samples // 2
    out = np.empty((n_rows, n_samples), np.complex128)
    np.multiply(transformed[:, grid_size - negative :], deconvolution[:negative], out=out[:, :negative])
    np.multiply(transformed[:, : n_samples - negative], deconvolution[negative:], out=out[:, negative:])
    return out


def direct_path_phase_rad(
    uav: SampledTrajectory, emitter: SampledTrajectory, sample_time_s: NDArray[np.float64], carrier_hz: float
) -> NDArray[np.float64]:
    """Phase of the direct path relative to each row's first sample, ``-2 pi (r(t) - r(t0)) / lambda`` [rad].

    Parameters
    ----------
    uav, emitter : SampledTrajectory
        True trajectories.
    sample_time_s : ndarray (K, N)
        Absolute sample times [s].
    carrier_hz : float
        Nominal carrier f0 [Hz].
    """
    # Positions only, per axis (what SampledTrajectory.state_at interpolates, without the velocities and the
    # (K, N, 3) stacks): on every sample of a run this was a fifth of the signal simulation.
    times = np.asarray(sample_time_s, float).ravel()
    squared = None
    for axis in range(3):
        along = np.interp(times, emitter.time_s, emitter.position_m[:, axis]) - np.interp(
            times, uav.time_s, uav.position_m[:, axis]
        )
        squared = along * along if squared is None else squared + along * along
    # sqrt(dx^2 + dy^2 + dz^2), summed in np.linalg.norm's order.
    range_m = np.sqrt(squared).reshape(np.shape(sample_time_s))
    return -2 * np.pi * (range_m - range_m[..., :1]) / wavelength_m(carrier_hz)


def interpolate_linearly(
    time_s: NDArray[np.float64], knot_time_s: NDArray[np.float64], knot_value: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Piecewise-linear interpolation that extends the end segments beyond the first and last knots.

    The carrier offset is known at the interval centres; the first and last half
    intervals would otherwise hold it constant and miss its drift.
    """
    if len(knot_time_s) < 2:
        return np.broadcast_to(np.asarray(knot_value, float).reshape(-1)[:1], time_s.shape).copy()
    first_slope = (knot_value[1] - knot_value[0]) / (knot_time_s[1] - knot_time_s[0])
    last_slope = (knot_value[-1] - knot_value[-2]) / (knot_time_s[-1] - knot_time_s[-2])
    value = np.interp(time_s, knot_time_s, knot_value)
    value = np.where(time_s < knot_time_s[0], knot_value[0] + first_slope * (time_s - knot_time_s[0]), value)
    return np.where(time_s > knot_time_s[-1], knot_value[-1] + last_slope * (time_s - knot_time_s[-1]), value)


def carrier_offset_phase_rad(offset_hz: NDArray[np.float64], sample_rate_hz: float) -> NDArray[np.float64]:
    """Phase of the carrier offset relative to each row's first sample, trapezoidal integral [rad].

    Parameters
    ----------
    offset_hz : ndarray (K, N)
        Carrier offset at each sample [Hz].
    """
    midpoint = 0.5 * (offset_hz[:, 1:] + offset_hz[:, :-1])
    cumulative = np.concatenate([np.zeros((len(offset_hz), 1)), np.cumsum(midpoint, axis=-1)], axis=-1)
    return 2 * np.pi * cumulative / sample_rate_hz


def diffuse_tones(
    uav_velocity_mps: NDArray[np.float64], carrier_hz: float, n_paths: int, rng: np.random.Generator
) -> tuple[NDArray[np.complex128], NDArray[np.float64]]:
    """Plane waves of the LOS/OLOS diffuse part, unit total power per interval.

    Parameters
    ----------
    uav_velocity_mps : ndarray (K, 3)
        UAV velocity at the interval centres [m/s].
    carrier_hz : float
        Nominal carrier [Hz].
    n_paths : int
        Plane waves per interval [-].

    Returns
    -------
    amplitude : ndarray (K, M) complex
        Random phases, ``|a|^2 = 1 / M`` [-].
    frequency_hz : ndarray (K, M)
        Doppler of each wave: the UAV's velocity along its horizontal direction of arrival [Hz].
    """
    n_rows = len(uav_velocity_mps)
    azimuth = rng.uniform(0, 2 * np.pi, (n_rows, n_paths))
    direction = np.stack([np.sin(azimuth), np.cos(azimuth), np.zeros_like(azimuth)], axis=-1)
    velocity = uav_velocity_mps[:, None, :]
    # A point one metre away along the direction of arrival: doppler.py's shift for that wave.
    frequency = doppler_shift_hz(direction, np.zeros(3), np.zeros(3), velocity, carrier_hz)
    amplitude = np.exp(2j * np.pi * rng.random((n_rows, n_paths))) / np.sqrt(n_paths)
    return amplitude, frequency


def nlos_tones(
    emitter_position_m: NDArray[np.float64],
    emitter_velocity_mps: NDArray[np.float64],
    uav_position_m: NDArray[np.float64],
    uav_velocity_mps: NDArray[np.float64],
    carrier_hz: float,
    spec: SignalSpec,
    rng: np.random.Generator,
) -> tuple[NDArray[np.complex128], NDArray[np.float64]]:
    """Scattered paths of the NLOS multi-elliptical model, unit total power per interval.

    Parameters
    ----------
    emitter_position_m, emitter_velocity_mps, uav_position_m, uav_velocity_mps : ndarray (K, 3)
        True states at the interval centres [m], [m/s].
    carrier_hz : float
        Nominal carrier [Hz].
    spec : SignalSpec
        Ellipse, scatterer and power-delay-profile parameters.

    Returns
    -------
    amplitude : ndarray (K, M) complex
        Random phases, powers from the power-delay profile, ``sum |a|^2 = 1`` [-].
    frequency_hz : ndarray (K, M)
        Doppler of each path [Hz].
    """
    n_rows = len(uav_position_m)
    horizontal = (uav_position_m - emitter_position_m)[:, :2]
    distance_m = np.linalg.norm(horizontal, axis=-1)
    # Axis from the emitter towards the UAV (any axis when the UAV is overhead).
    towards_uav = np.where(distance_m[:, None] > 1e-9, horizontal / np.maximum(distance_m, 1e-9)[:, None], [1.0, 0.0])
    across = np.stack([-towards_uav[:, 1], towards_uav[:, 0]], axis=-1)

    n_ellipses, per_ellipse = spec.nlos_ellipses, spec.scatterers_per_ellipse
    excess_delay_s = rng.uniform(0, spec.max_excess_delay_factor * spec.delay_spread_s, (n_rows, n_ellipses))
    excess_delay_s = np.maximum(excess_delay_s, 1e-12)
    semi_major = 0.5 * (distance_m[:, None] + SPEED_OF_LIGHT_MPS * excess_delay_s)
    focal = 0.5 * distance_m[:, None]
    semi_minor_sq = semi_major**2 - focal**2
    angle = rng.uniform(0, 2 * np.pi, (n_rows, n_ellipses, per_ellipse))
    # Focal polar form: distance from the emitter focus at angle phi from the focal axis.
    radius = semi_minor_sq[..., None] / (semi_major[..., None] - focal[..., None] * np.cos(angle))
    ellipse_power = np.exp(-excess_delay_s / spec.delay_spread_s)
    ellipse_power = np.repeat(ellipse_power / ellipse_power.sum(axis=-1, keepdims=True) / per_ellipse, per_ellipse, -1)
    radius = radius.reshape(n_rows, -1)
    angle = angle.reshape(n_rows, -1)
    local_share = spec.local_scatterer_power_fraction if spec.local_scatterers > 0 else 0.0
    power = (1 - local_share) * ellipse_power
    if spec.local_scatterers > 0:
        local_angle = rng.vonmises(0.0, spec.local_scatterer_concentration, (n_rows, spec.local_scatterers))
        angle = np.concatenate([angle, local_angle], axis=-1)
        radius = np.concatenate([radius, np.full(local_angle.shape, spec.local_scatterer_radius_m)], axis=-1)
        power = np.concatenate([power, np.full(local_angle.shape, local_share / spec.local_scatterers)], axis=-1)
    offset_xy = radius[..., None] * (
        np.cos(angle)[..., None] * towards_uav[:, None, :] + np.sin(angle)[..., None] * across[:, None, :]
    )
    scatterer = np.concatenate(
        [emitter_position_m[:, None, :2] + offset_xy, np.full(angle.shape + (1,), spec.scatterer_height_m)], axis=-1
    )
    still = np.zeros(3)
    uav_leg_hz = doppler_shift_hz(scatterer, still, uav_position_m[:, None], uav_velocity_mps[:, None], carrier_hz)
    emitter_leg_hz = doppler_shift_hz(
        emitter_position_m[:, None], emitter_velocity_mps[:, None], scatterer, still, carrier_hz
    )
    amplitude = np.sqrt(power) * np.exp(2j * np.pi * rng.random(power.shape))
    return amplitude, uav_leg_hz + emitter_leg_hz


def bpsk_residual_carrier(
    n_rows: int, n_samples: int, spec: SignalSpec, rng: np.random.Generator
) -> NDArray[np.complex128]:
    """Unit-envelope BPSK ``cos(beta) + j sin(beta) d(t)`` with random symbols and symbol timing, (K, N)."""
    carrier = np.sqrt(spec.carrier_power_fraction)
    quadrature = np.sqrt(1 - spec.carrier_power_fraction)
    samples_per_symbol = spec.sample_rate_hz / spec.symbol_rate_hz
    timing = rng.random((n_rows, 1))
    symbol_index = np.floor(np.arange(n_samples) / samples_per_symbol + timing).astype(np.int64)
    symbols = rng.choice([-1.0, 1.0], (n_rows, int(symbol_index.max()) + 1))
    return carrier + 1j * quadrature * np.take_along_axis(symbols, symbol_index, axis=-1)


@dataclass(frozen=True)
class ChannelSamples:
    """Simulated samples of one UAV's intervals.

    Attributes
    ----------
    samples : ndarray (K, N) complex
        Received complex baseband, noise included [sqrt(mW)].
    signal_power_dbm : ndarray (K,)
        Mean signal power the channel was scaled to (power model, shadowing included) [dBm].
    noise_power_dbm : float
        Noise power per sample [dBm].
    sample_rate_hz : float
        Sample rate [Hz].
    """

    samples: NDArray[np.complex128]
    signal_power_dbm: NDArray[np.float64]
    noise_power_dbm: float
    sample_rate_hz: float


def simulate_samples(
    kinematics: UavKinematics,
    spec: MeasurementSpec,
    carrier_hz: float,
    rng: np.random.Generator,
    rows: slice | None = None,
) -> ChannelSamples:
    """Complex baseband samples of one UAV's DFS intervals.

    Parameters
    ----------
    kinematics : UavKinematics
        The UAV's truth on the epochs (interval centres) and the continuous trajectories.
    spec : MeasurementSpec
        Interval, power model and the ``signal`` section.
    carrier_hz : float
        Nominal carrier f0 [Hz].
    rng : numpy.random.Generator
    rows : slice, optional
        Only these intervals (default all).
    """
    signal = spec.signal
    rows = rows or slice(None)
    n = samples_per_interval(spec)
    fs = signal.sample_rate_hz
    time_s = kinematics.time_s[rows]
    state = kinematics.propagation[rows]
    uav_position, uav_velocity = kinematics.position_m[rows], kinematics.velocity_mps[rows]
    emitter_position, emitter_velocity = kinematics.emitter_position_m[rows], kinematics.emitter_velocity_mps[rows]
    power_rng, phase_rng, geometry_rng, waveform_rng, noise_rng = rng.spawn(5)
    n_rows = len(time_s)

    range_m = np.linalg.norm(emitter_position - uav_position, axis=-1)
    noiseless = spec.power.model_copy(update={"noise_floor_dbm": -np.inf})
    signal_power_dbm = received_power_dbm(noiseless, range_m, state, carrier_hz, power_rng)
    signal_amplitude = np.sqrt(10 ** (signal_power_dbm / 10))[:, None]

    sample_time = time_s[:, None] + sample_times_s(n, fs)[None, :]
    offsets = kinematics.carrier_offset_hz
    if np.all(offsets == offsets[0]):
        # A constant offset is a linear phase: no per-sample interpolation and integration.
        offset_phase = 2 * np.pi * offsets[0] * np.broadcast_to(sample_time[:1] - sample_time[:1, :1], (n_rows, n))
        mean_offset_hz = np.full(n_rows, offsets[0])
    else:
        offset_phase = carrier_offset_phase_rad(interpolate_linearly(sample_time, kinematics.time_s, offsets), fs)
        # Scattered paths hold one frequency over the interval: they get the interval's mean offset.
        mean_offset_hz = offset_phase[:, -1] / (2 * np.pi * (n - 1) / fs)

    samples = np.empty((n_rows, n), np.complex128)
    direct = state != Propagation.NLOS
    if direct.any():
        k_factor = 10 ** (
            np.where(state[direct] == Propagation.OLOS, signal.olos_k_factor_db, signal.los_k_factor_db) / 10
        )
        phase = direct_path_phase_rad(
            kinematics.trajectory, kinematics.emitter_trajectory, sample_time[direct], carrier_hz
        )
        phase += offset_phase[direct] + phase_rng.uniform(0, 2 * np.pi, (len(phase), 1))
        amplitude, frequency = diffuse_tones(uav_velocity[direct], carrier_hz, signal.diffuse_paths, geometry_rng)
        diffuse = sum_of_tones(amplitude, frequency + mean_offset_hz[direct, None], n, fs)
        diffuse *= 1 / np.sqrt(k_factor + 1)[:, None]
        diffuse += np.sqrt(k_factor / (k_factor + 1))[:, None] * np.exp(1j * phase)
        samples[direct] = diffuse
    scattered = ~direct
    if scattered.any():
        amplitude, frequency = nlos_tones(
            emitter_position[scattered],
            emitter_velocity[scattered],
            uav_position[scattered],
            uav_velocity[scattered],
            carrier_hz,
            signal,
            geometry_rng,
        )
        samples[scattered] = sum_of_tones(amplitude, frequency + mean_offset_hz[scattered, None], n, fs)
    samples *= signal_amplitude
    if signal.waveform == "bpsk":
        samples *= bpsk_residual_carrier(n_rows, n, signal, waveform_rng)
    noise_dbm = noise_power_dbm(spec)
    noise_scale = np.sqrt(0.5 * 10 ** (noise_dbm / 10))
    noise = noise_rng.standard_normal((n_rows, 2 * n))
    # In-phase and quadrature added apart: the sums of ``noise_scale * (a + 1j b)``, no complex temporaries.
    samples.real += noise_scale * noise[:, :n]
    samples.imag += noise_scale * noise[:, n:]
    return ChannelSamples(samples, signal_power_dbm, noise_dbm, fs)


class SignalSource:
    """DFS, power and propagation cue estimated from simulated samples (measurement model ``signal``).

    Same contract as :class:`sdftrack.simulate.measurement.ErrorModelSource`.

    Parameters
    ----------
    keep_samples : bool
        Also keep each measured UAV's samples, in :attr:`kept` as
        ``(samples (K*N,), noise power per sample [dBm], kinematics)`` in the order
        measured (for writing them as recordings).
    """

    def __init__(self, spec: MeasurementSpec, carrier_hz: float, keep_samples: bool = False) -> None:
        self._spec = spec
        self._carrier_hz = carrier_hz
        self._keep_samples = keep_samples
        self.kept: list[tuple[NDArray[np.complex128], float, UavKinematics]] = []

    def measure(self, kinematics: UavKinematics, rng: np.random.Generator) -> SourceOutput:
        spec = self._spec
        n_intervals = len(kinematics.time_s)
        block = max(1, BLOCK_SAMPLES // samples_per_interval(spec))
        parts, samples = [], []
        for start, block_rng in zip(range(0, n_intervals, block), rng.spawn(-(-n_intervals // block)), strict=True):
            channel = simulate_samples(kinematics, spec, self._carrier_hz, block_rng, slice(start, start + block))
            parts.append(receive(channel.samples, spec.signal, channel.noise_power_dbm))
            if self._keep_samples:
                samples.append(channel.samples.ravel())
                noise_dbm = channel.noise_power_dbm
        if samples:
            self.kept.append((np.concatenate(samples), noise_dbm, kinematics))
        if not parts:
            empty = np.empty(0)
            return SourceOutput(empty, empty, empty, np.empty(0, np.int64))
        return SourceOutput(
            doppler_hz=np.concatenate([p.doppler_hz for p in parts]),
            power_dbm=np.concatenate([p.power_dbm for p in parts]),
            doppler_sigma_hz=np.concatenate([p.doppler_sigma_hz for p in parts]),
            propagation_cue=np.concatenate([p.propagation_cue for p in parts]).astype(np.int64),
        )
