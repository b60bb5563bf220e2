"""DFS estimation from the complex baseband samples of one interval.

Two spectral analyses, as in the SDF method (the estimator follows the
propagation state the receiver senses):

* a clean carrier line (LOS/OLOS): zero-padded periodogram, peak interpolation
  and, by default, Newton steps to the periodogram maximum (the maximum-likelihood
  estimate of one tone in white noise); its standard deviation is the single-tone
  Cramér-Rao bound at the SNR estimated from the samples;
* a dispersed Doppler spectrum (NLOS): a smoothed periodogram, its
  power-weighted centroid or its maximum; the standard deviation is the spectral
  spread over the square root of the number of independent frequency cells.

Every function takes a block of intervals, ``samples`` of shape ``(K, N)``
(``K`` intervals of ``N`` samples; a single interval ``(N,)`` also works), with
the sample times centred on the interval: ``t_n = (n - (N - 1)/2) / fs``.
Samples are in sqrt(mW), so ``|x|^2`` is power in mW.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

WindowName = Literal["boxcar", "hann", "hamming", "blackman"]

#: Newton iterations of the line estimator after the interpolated start; two
#: already reach the periodogram maximum to ~1e-9 of a bin from an interpolated start.
NEWTON_ITERATIONS = 3

#: Linear sweep over the interval [DFT bins] from which the line estimator dechirps.
DECHIRP_MIN_SWEEP_BINS = 0.5


def window_taps(name: WindowName, n_samples: int) -> NDArray[np.float64]:
    """Symmetric window of ``n_samples`` taps (peak 1)."""
    if name == "boxcar":
        return np.ones(n_samples)
    phase = 2 * np.pi * np.arange(n_samples) / max(n_samples - 1, 1)
    if name == "hann":
        return 0.5 - 0.5 * np.cos(phase)
    if name == "hamming":
        return 0.54 - 0.46 * np.cos(phase)
    if name == "blackman":
        return 0.42 - 0.5 * np.cos(phase) + 0.08 * np.cos(2 * phase)
    raise ValueError(f"unknown window {name!r}")


def equivalent_noise_bandwidth_bins(taps: NDArray[np.float64]) -> float:
    """Equivalent noise bandwidth of a window in DFT bins (1 for boxcar, 1.5 for Hann) [-]."""
    return float(len(taps) * np.sum(taps**2) / np.sum(taps) ** 2)


def sample_times_s(n_samples: int, sample_rate_hz: float) -> NDArray[np.float64]:
    """Sample times relative to the interval centre, ``(n - (N - 1)/2) / fs`` [s]."""
    return (np.arange(n_samples) - 0.5 * (n_samples - 1)) / sample_rate_hz


def single_tone_crb_hz(snr: ArrayLike, n_samples: int, sample_rate_hz: float) -> NDArray[np.float64]:
    """Cramér-Rao bound on the standard deviation of a complex tone's frequency [Hz].

    Rife & Boorstyn (1974) for ``x_n = A exp(j(2 pi f t_n + phi)) + w_n``, ``w_n``
    complex white Gaussian noise with ``E|w_n|^2 = sigma^2``::

        var(f) >= 6 / ((2 pi)^2 Ts^2 N (N^2 - 1) SNR) = 3 / (2 pi^2 Ts^2 N (N^2 - 1) SNR)

    with ``SNR = A^2 / sigma^2`` per sample (total complex noise power). Written
    with the noise power of one real component, ``A^2 / (sigma^2 / 2)``, it is the
    often quoted ``3 / (pi^2 Ts^2 N (N^2 - 1) SNR)``.

    Parameters
    ----------
    snr : array_like
        Signal-to-noise ratio per sample, linear [-].
    n_samples : int
        Samples in the interval N [-].
    sample_rate_hz : float
        1 / Ts [Hz].
    """
    snr = np.asarray(snr, float)
    n = float(n_samples)
    with np.errstate(divide="ignore"):
        variance = 3.0 * sample_rate_hz**2 / (2 * np.pi**2 * n * (n**2 - 1) * snr)
    return np.sqrt(variance)


def window_efficiency(taps: NDArray[np.float64]) -> float:
    """Variance of a windowed periodogram's peak frequency over the boxcar's (the CRB) [-].

    At high SNR the windowed periodogram maximum is a weighted least-squares fit of
    the phase slope: ``var ~ sum(w^2 t^2) / (sum(w t^2))^2``, against ``1 / sum(t^2)``
    for the boxcar.
    """
    t = np.arange(len(taps)) - 0.5 * (len(taps) - 1)
    return float(np.sum(taps**2 * t**2) * np.sum(t**2) / np.sum(taps * t**2) ** 2)


def _as_block(samples: ArrayLike) -> NDArray[np.complex128]:
    block = np.asarray(samples, np.complex128)
    return block[None, :] if block.ndim == 1 else block


def _wrap_hz(frequency_hz: NDArray[np.float64], sample_rate_hz: float) -> NDArray[np.float64]:
    return (frequency_hz + 0.5 * sample_rate_hz) % sample_rate_hz - 0.5 * sample_rate_hz


@dataclass(frozen=True)
class LineEstimate:
    """Line (single carrier) estimates of a block of intervals, arrays (K,).

    Attributes
    ----------
    frequency_hz : ndarray
        Frequency of the strongest line [Hz].
    sigma_hz : ndarray
        Its standard deviation: the CRB at ``snr``, times the window's variance factor [Hz].
    amplitude : ndarray of complex
        Complex amplitude of the line at the interval centre [sqrt(mW)].
    snr : ndarray
        Line power over the noise power per sample, the noise being the residual's
        (samples minus the fitted line) density beside the line times the sample rate [-].
    """

    frequency_hz: NDArray[np.float64]
    sigma_hz: NDArray[np.float64]
    amplitude: NDArray[np.complex128]
    snr: NDArray[np.float64]


#: Centred cosine-sum coefficients: ``w(n') = sum_m b_m cos(2 pi m n' / (N - 1))``, ``n' = n - (N - 1)/2``.
_COSINE_SUM = {"boxcar": (1.0,), "hann": (0.5, 0.5), "hamming": (0.54, 0.46), "blackman": (0.42, 0.5, 0.08)}


def window_transform(name: WindowName, n_samples: int, frequency_cycles: ArrayLike) -> NDArray[np.float64]:
    """DTFT of the centred window at ``frequency_cycles`` [cycles/sample]: real, ``sum(w)`` at 0.

    Sums of shifted Dirichlet kernels ``sin(pi N nu) / sin(pi nu)``, one pair per cosine term.
    """
    nu = np.asarray(frequency_cycles, float)

    def dirichlet(x):
        denominator = np.sin(np.pi * x)
        small = np.abs(denominator) < 1e-12
        ratio = np.sin(np.pi * n_samples * x) / np.where(small, 1.0, denominator)
        # At a multiple of 1/1 cycle the kernel's limit is +-N.
        return np.where(small, n_samples * np.cos(np.pi * (n_samples - 1) * np.round(x)), ratio)

    coefficients = _COSINE_SUM[name]
    total = coefficients[0] * dirichlet(nu)
    for m, b in enumerate(coefficients[1:], start=1):
        shift = m / (n_samples - 1)
        total = total + 0.5 * b * (dirichlet(nu - shift) + dirichlet(nu + shift))
    return total


def tone_phasor(frequency_hz: ArrayLike, n_samples: int, sample_rate_hz: float) -> NDArray[np.complex128]:
    """``exp(j 2 pi f t_n)`` on the centred sample times, shape ``frequency.shape + (N,)``.

    Built as an outer product of two short phasor tables (n = 32 a + b), which costs
    one complex multiply per sample instead of one complex exponential.
    """
    frequency = np.asarray(frequency_hz, float)[..., None]
    block = 32
    # The centring phase goes into the short coarse table, not into the full product.
    coarse_time_s = (block * np.arange(-(-n_samples // block)) - 0.5 * (n_samples - 1)) / sample_rate_hz
    coarse = np.exp(2j * np.pi * frequency * coarse_time_s)
    fine = np.exp(2j * np.pi * frequency * np.arange(block) / sample_rate_hz)
    table = (coarse[..., :, None] * fine[..., None, :]).reshape(frequency.shape[:-1] + (-1,))
    return table[..., :n_samples]


#: Terms of the Taylor series of the DTFT around the coarse peak used by the Newton
#: refinement; at |2 pi df t| <= pi/2 the truncation is below 1e-7 of the amplitude.
_TAYLOR_TERMS = 13


def _refine_newton(block, taps, t, sample_rate_hz, frequency, max_offset_hz):
    """Newton steps on the log-periodogram from ``frequency``, by a Taylor series of the DTFT.

    ``X(f0 + d) = sum_p (-j 2 pi d)^p / p! * sum_n w_n x_n t_n^p exp(-j 2 pi f0 t_n)``: the
    moments are one matrix product, after which each step costs O(terms) per interval.
    """
    demodulated = block * tone_phasor(-frequency, block.shape[-1], sample_rate_hz)
    if not np.all(taps == 1.0):
        demodulated *= taps
    powers = np.arange(_TAYLOR_TERMS)
    scale_s = np.abs(t).max()
    moments = demodulated @ ((t[:, None] / scale_s) ** powers)
    factorial = np.cumprod(np.concatenate([[1.0], np.arange(1, _TAYLOR_TERMS)]))
    # Coefficients of the polynomial in the dimensionless offset u = d * scale_s.
    coefficients = moments * (-2j * np.pi) ** powers / factorial / np.sum(taps)
    first_coefficients = coefficients[:, 1:] * powers[1:]
    second_coefficients = first_coefficients[:, 1:] * powers[1:-1]

    def polynomial(c, u):
        # Horner along the last axis, vectorised over intervals.
        value = c[:, -1]
        for j in range(c.shape[1] - 2, -1, -1):
            value = value * u + c[:, j]
        return value

    u = np.zeros(len(block))
    u_limit = max_offset_hz * scale_s
    for _ in range(NEWTON_ITERATIONS):
        value, first, second = (polynomial(c, u) for c in (coefficients, first_coefficients, second_coefficients))
        power = np.maximum(np.abs(value) ** 2, np.finfo(float).tiny)
        slope = 2 * np.real(first * np.conj(value)) / power
        curvature = (2 * np.real(second * np.conj(value)) + 2 * np.abs(first) ** 2) / power - slope**2
        # log|X|^2 is concave over the main lobe; anywhere else keep the interpolated start.
        step = np.where(curvature < 0, -slope / np.where(curvature < 0, curvature, -1.0), 0.0)
        u = np.clip(u + step, -u_limit, u_limit)
    return frequency + u / scale_s, polynomial(coefficients, u)


def estimate_line(
    samples: ArrayLike,
    sample_rate_hz: float,
    window: WindowName = "boxcar",
    zero_padding: int = 2,
    interpolation: Literal["newton", "quadratic", "jacobsen"] = "newton",
    noise_band_hz: float = 25.0,
    dechirp: bool = True,
) -> LineEstimate:
    """Frequency of the strongest line in each interval, with its CRB standard deviation.

    Parameters
    ----------
    samples : array_like, shape (K, N) or (N,)
        Complex baseband samples [sqrt(mW)].
    sample_rate_hz : float
        Sample rate fs [Hz].
    window : {"boxcar", "hann", "hamming", "blackman"}
        Data window; ``boxcar`` makes the Newton result the ML estimate.
    zero_padding : int
        FFT length over N [-].
    interpolation : {"newton", "quadratic", "jacobsen"}
        ``quadratic``: parabola through the log-magnitudes of the zero-padded peak bin
        and its neighbours; ``jacobsen``: Jacobsen's estimator on the unpadded DFT
        bins with Candan's bias correction (derived for the boxcar); ``newton``: the
        quadratic start refined by Newton steps to the periodogram maximum.
    noise_band_hz : float
        Half-width of the band around the line in which the noise density of the
        residual (samples minus the fitted line) is measured [Hz].
    dechirp : bool
        Also fit each half interval; where the two halves' frequencies differ, remove
        that linear sweep (``exp(-j pi rate t^2)``, which leaves the centre frequency
        alone) and fit again, keeping the fit with the stronger line. A UAV turning
        at 6 deg/s sweeps a 900 MHz line by ~8 Hz within 1 s, and the periodogram
        maximum of an undechirped sweep wanders over it.

    Returns
    -------
    LineEstimate
    """
    if interpolation == "jacobsen" and window != "boxcar":
        raise ValueError("the bias-corrected Jacobsen estimator is derived for the boxcar window")
    block = _as_block(samples)
    settings = (window, zero_padding, interpolation, noise_band_hz)
    first = _fit_line(block, sample_rate_hz, *settings)
    n = block.shape[-1]
    if not dechirp or n < 16:
        return first
    half = n // 2
    early = _interpolated_peak_hz(block[:, :half], sample_rate_hz, 2)
    late = _interpolated_peak_hz(block[:, n - half :], sample_rate_hz, 2)
    rate_hz_per_s = _wrap_hz(late - early, sample_rate_hz) * sample_rate_hz / (n - half)
    duration_s = n / sample_rate_hz
    # A sweep under half a bin over the interval barely moves the periodogram maximum.
    swept = np.flatnonzero(np.abs(rate_hz_per_s) * duration_s**2 > DECHIRP_MIN_SWEEP_BINS)
    if len(swept) == 0:
        return first
    t = sample_times_s(n, sample_rate_hz)
    dechirped = block[swept] * np.exp(-1j * np.pi * rate_hz_per_s[swept, None] * t**2)
    second = _fit_line(dechirped, sample_rate_hz, *settings)
    stronger = np.abs(second.amplitude) > np.abs(first.amplitude[swept])
    fields = {}
    for name in ("frequency_hz", "sigma_hz", "amplitude", "snr"):
        merged = getattr(first, name).copy()
        merged[swept[stronger]] = getattr(second, name)[stronger]
        fields[name] = merged
    return LineEstimate(**fields)


def _interpolated_peak_hz(block, sample_rate_hz, zero_padding):
    """Zero-padded boxcar periodogram peak, quadratic interpolation of the log-magnitudes [Hz]."""
    return _padded_peak(block, sample_rate_hz, zero_padding)[0]


def _padded_peak(windowed, sample_rate_hz, zero_padding):
    """Interpolated peak frequency [Hz] and the zero-padded spectrum of windowed rows."""
    n_intervals, n = windowed.shape
    n_fft = zero_padding * n
    spectrum = np.fft.fft(windowed, n=n_fft, axis=-1)
    power = spectrum.real**2 + spectrum.imag**2
    rows = np.arange(n_intervals)
    peak = np.argmax(power, axis=-1)
    tiny = np.finfo(float).tiny
    log_below, log_peak, log_above = (np.log(power[rows, (peak + d) % n_fft] + tiny) for d in (-1, 0, 1))
    curvature = log_below - 2 * log_peak + log_above
    offset = np.clip(0.5 * (log_below - log_above) / np.where(curvature == 0, -1, curvature), -0.5, 0.5)
    return _wrap_hz((peak + offset) * sample_rate_hz / n_fft, sample_rate_hz), spectrum


def _fit_line(block, sample_rate_hz, window, zero_padding, interpolation, noise_band_hz) -> LineEstimate:
    """One line fit over the whole of each row (see :func:`estimate_line`)."""
    n_intervals, n = block.shape
    taps = window_taps(window, n)
    t = sample_times_s(n, sample_rate_hz)
    n_fft = zero_padding * n
    windowed = block if window == "boxcar" else block * taps
    frequency, spectrum = _padded_peak(windowed, sample_rate_hz, zero_padding)
    rows = np.arange(n_intervals)
    if interpolation == "jacobsen":
        unpadded = spectrum[:, ::zero_padding]
        peak = np.argmax(np.abs(unpadded), axis=-1)
        x_below, x_peak, x_above = (unpadded[rows, (peak + d) % n] for d in (-1, 0, 1))
        denominator = 2 * x_peak - x_below - x_above
        offset = -np.real((x_above - x_below) / np.where(denominator == 0, 1, denominator))
        offset = np.clip(offset * np.tan(np.pi / n) / (np.pi / n), -0.5, 0.5)
        frequency = _wrap_hz((peak + offset) * sample_rate_hz / n, sample_rate_hz)
    if interpolation == "newton":
        frequency, value = _refine_newton(block, taps, t, sample_rate_hz, frequency, sample_rate_hz / n_fft)
        amplitude = value
    else:
        amplitude = np.sum(windowed * tone_phasor(-frequency, n, sample_rate_hz), axis=-1) / np.sum(taps)
    noise = _residual_noise_density(
        spectrum[:, ::zero_padding], window, frequency, amplitude, sample_rate_hz, noise_band_hz, taps
    )
    snr = np.abs(amplitude) ** 2 / np.maximum(noise * sample_rate_hz, np.finfo(float).tiny)
    sigma = single_tone_crb_hz(snr, n, sample_rate_hz) * np.sqrt(window_efficiency(taps))
    return LineEstimate(frequency, sigma, amplitude, snr)


def _residual_noise_density(unpadded, window, frequency, amplitude, sample_rate_hz, noise_band_hz, taps):
    """Noise density beside the line [mW/Hz]: the DFT bins minus the fitted tone's window transform."""
    n = unpadded.shape[-1]
    band_bins = max(4, round(noise_band_hz * n / sample_rate_hz))
    offsets = np.concatenate([np.arange(-band_bins, -1), np.arange(2, band_bins + 1)])
    nearest = np.round(frequency * n / sample_rate_hz).astype(np.int64)
    index = nearest[:, None] + offsets[None, :]
    # FFT bins refer to n = 0; the tone model to the centred times.
    centring = np.exp(1j * np.pi * index * (n - 1) / n)
    observed = np.take_along_axis(unpadded, index % n, axis=-1) * centring
    offset_cycles = (frequency[:, None] - index * sample_rate_hz / n) / sample_rate_hz
    residual = observed - amplitude[:, None] * window_transform(window, n, offset_cycles)
    psd = np.abs(residual) ** 2 / (sample_rate_hz * np.sum(taps**2))
    # The median of an exponential variable is ln 2 times its mean.
    return np.median(psd, axis=-1) / np.log(2)


@dataclass(frozen=True)
class DopplerSpectrum:
    """Periodograms of a block of intervals, frequencies ascending.

    Attributes
    ----------
    frequency_hz : ndarray (M,)
        Bin frequencies, ``-fs/2`` to ``fs/2`` [Hz].
    psd : ndarray (K, M)
        Power spectral density, ``E[psd] = sigma^2 / fs`` for white noise [mW/Hz].
    bin_hz : float
        Bin spacing fs / M [Hz].
    independent_bin_hz : float
        Width of one independent frequency cell, ENBW of the window over the interval [Hz].
    """

    frequency_hz: NDArray[np.float64]
    psd: NDArray[np.float64]
    bin_hz: float
    independent_bin_hz: float


def doppler_spectrum(
    samples: ArrayLike, sample_rate_hz: float, window: WindowName = "hann", zero_padding: int = 1
) -> DopplerSpectrum:
    """Windowed, zero-padded periodogram of each interval (see :class:`DopplerSpectrum`)."""
    block = _as_block(samples)
    n = block.shape[-1]
    taps = window_taps(window, n)
    n_fft = zero_padding * n
    spectrum = np.fft.fftshift(np.fft.fft(block * taps, n=n_fft, axis=-1), axes=-1)
    psd = np.abs(spectrum) ** 2 / (sample_rate_hz * np.sum(taps**2))
    frequency = np.fft.fftshift(np.fft.fftfreq(n_fft, 1 / sample_rate_hz))
    return DopplerSpectrum(
        frequency, psd, sample_rate_hz / n_fft, equivalent_noise_bandwidth_bins(taps) * sample_rate_hz / n
    )


def circular_moving_average(values: NDArray[np.float64], width: int) -> NDArray[np.float64]:
    """Moving average of ``width`` bins along the last axis, wrapping around (a periodogram is periodic)."""
    if width <= 1:
        return values
    before = width // 2
    after = width - 1 - before
    padded = np.concatenate([values[..., values.shape[-1] - before :], values, values[..., :after]], axis=-1)
    cumulative = np.cumsum(padded, axis=-1)
    cumulative = np.concatenate([np.zeros(values.shape[:-1] + (1,)), cumulative], axis=-1)
    return (cumulative[..., width:] - cumulative[..., :-width]) / width


def noise_density(spectrum: DopplerSpectrum) -> NDArray[np.float64]:
    """Noise floor of each periodogram: the median bin over ln 2, valid while the signal fills under half the band.

    Returns
    -------
    ndarray (K,)
        [mW/Hz].
    """
    return np.median(spectrum.psd, axis=-1) / np.log(2)


@dataclass(frozen=True)
class DispersedEstimate:
    """Estimates from the dispersed Doppler spectrum of a block of intervals, arrays (K,).

    Attributes
    ----------
    centroid_hz : ndarray
        Power-weighted mean frequency of the smoothed spectrum, noise floor removed [Hz].
    peak_hz : ndarray
        Frequency of the maximum of the smoothed spectrum (quadratic interpolation) [Hz].
    spread_hz : ndarray
        RMS Doppler spread around the centroid [Hz].
    sigma_hz : ndarray
        ``spread / sqrt(effective_cells)``: the standard deviation of the centroid of a
        periodogram whose bins fluctuate independently [Hz].
    effective_cells : ndarray
        Independent frequency cells the spectrum occupies, ``(sum S)^2 / sum S^2`` in
        cells of ``independent_bin_hz`` (at least 1) [-].
    """

    centroid_hz: NDArray[np.float64]
    peak_hz: NDArray[np.float64]
    spread_hz: NDArray[np.float64]
    sigma_hz: NDArray[np.float64]
    effective_cells: NDArray[np.float64]


def estimate_dispersed(
    samples: ArrayLike | DopplerSpectrum,
    sample_rate_hz: float,
    window: WindowName = "hann",
    smoothing_hz: float = 5.0,
    threshold_db: float = 20.0,
    zero_padding: int = 1,
) -> DispersedEstimate:
    """Centroid, smoothed maximum and spread of a dispersed Doppler spectrum.

    Parameters
    ----------
    samples : array_like (K, N) or (N,), or DopplerSpectrum
        Complex baseband samples [sqrt(mW)], or their periodograms.
    sample_rate_hz : float
        Sample rate fs [Hz].
    window : {"boxcar", "hann", "hamming", "blackman"}
        Data window of the periodogram.
    smoothing_hz : float
        Width of the moving average over frequency [Hz].
    threshold_db : float
        Bins of the smoothed, noise-free spectrum more than this below its maximum
        are left out of the centroid and spread [dB].
    zero_padding : int
        FFT length over N [-].
    """
    spectrum = (
        samples
        if isinstance(samples, DopplerSpectrum)
        else doppler_spectrum(samples, sample_rate_hz, window, zero_padding)
    )
    frequency, bin_hz = spectrum.frequency_hz, spectrum.bin_hz
    width_bins = max(1, round(smoothing_hz / bin_hz))
    smoothed = circular_moving_average(spectrum.psd, width_bins)
    excess = np.maximum(smoothed - noise_density(spectrum)[:, None], 0.0)
    strongest = excess.max(axis=-1, keepdims=True)
    weight = np.where(excess >= strongest * 10 ** (-threshold_db / 10), excess, 0.0)
    total = np.maximum(weight.sum(axis=-1), np.finfo(float).tiny)
    centroid = (weight * frequency).sum(axis=-1) / total
    spread = np.sqrt(np.maximum((weight * (frequency - centroid[:, None]) ** 2).sum(axis=-1) / total, 0.0))
    cells = total**2 / np.maximum((weight**2).sum(axis=-1), np.finfo(float).tiny)
    cells = np.maximum(cells * bin_hz / spectrum.independent_bin_hz, 1.0)
    rows = np.arange(len(smoothed))
    peak = np.argmax(smoothed, axis=-1)
    m = len(frequency)
    below, centre, above = (smoothed[rows, (peak + d) % m] for d in (-1, 0, 1))
    curvature = below - 2 * centre + above
    offset = np.clip(0.5 * (below - above) / np.where(curvature == 0, -1, curvature), -0.5, 0.5)
    peak_hz = frequency[peak] + offset * bin_hz
    return DispersedEstimate(centroid, peak_hz, spread, spread / np.sqrt(cells), cells)


@dataclass(frozen=True)
class DfsEstimate:
    """The DFS reported per interval, arrays (K,).

    Attributes
    ----------
    doppler_hz : ndarray
        Estimated DFS (received frequency minus the nominal carrier) [Hz].
    sigma_hz : ndarray
        The estimator's own standard deviation [Hz].
    used_line : ndarray of bool
        True where the line estimator was used, False where the dispersed one.
    """

    doppler_hz: NDArray[np.float64]
    sigma_hz: NDArray[np.float64]
    used_line: NDArray[np.bool_]


def estimate_dfs(
    samples: ArrayLike,
    sample_rate_hz: float,
    use_line: ArrayLike,
    *,
    line_window: WindowName = "boxcar",
    zero_padding: int = 2,
    interpolation: Literal["newton", "quadratic", "jacobsen"] = "newton",
    noise_band_hz: float = 25.0,
    dispersed_window: WindowName = "hann",
    dispersed_estimator: Literal["centroid", "peak"] = "centroid",
    smoothing_hz: float = 5.0,
    threshold_db: float = 20.0,
    line: LineEstimate | None = None,
) -> DfsEstimate:
    """DFS of each interval by the line estimator where ``use_line``, else by the dispersed one.

    Parameters
    ----------
    samples : array_like, shape (K, N)
        Complex baseband samples [sqrt(mW)].
    sample_rate_hz : float
        Sample rate [Hz].
    use_line : array_like of bool, shape (K,)
        Which intervals hold a clean line (sensed LOS/OLOS).
    line_window, zero_padding, interpolation, noise_band_hz
        See :func:`estimate_line`.
    dispersed_window, smoothing_hz, threshold_db
        See :func:`estimate_dispersed`.
    dispersed_estimator : {"centroid", "peak"}
        Which dispersed-spectrum estimate is reported.
    line : LineEstimate, optional
        Line estimates of all K intervals already at hand (then not recomputed).
    """
    block = _as_block(samples)
    use_line = np.broadcast_to(np.asarray(use_line, bool), block.shape[:1])
    doppler = np.empty(len(block))
    sigma = np.empty(len(block))
    if use_line.any():
        if line is None:
            fitted = estimate_line(
                block[use_line], sample_rate_hz, line_window, zero_padding, interpolation, noise_band_hz
            )
            doppler[use_line], sigma[use_line] = fitted.frequency_hz, fitted.sigma_hz
        else:
            doppler[use_line], sigma[use_line] = line.frequency_hz[use_line], line.sigma_hz[use_line]
    dispersed_rows = ~use_line
    if dispersed_rows.any():
        dispersed = estimate_dispersed(
            block[dispersed_rows], sample_rate_hz, dispersed_window, smoothing_hz, threshold_db
        )
        doppler[dispersed_rows] = dispersed.centroid_hz if dispersed_estimator == "centroid" else dispersed.peak_hz
        sigma[dispersed_rows] = dispersed.sigma_hz
    return DfsEstimate(doppler, sigma, use_line.copy())
