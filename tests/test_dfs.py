"""DFS estimators (sdftrack.measure.dfs): line estimator against the single-tone CRB, dispersed estimator."""

from __future__ import annotations

import numpy as np
import pytest

from sdftrack.measure.dfs import (
    circular_moving_average,
    estimate_dfs,
    estimate_dispersed,
    estimate_line,
    sample_times_s,
    single_tone_crb_hz,
    tone_phasor,
    window_efficiency,
    window_taps,
    window_transform,
)

FS_HZ = 1000.0
N = 1000


def noisy_tones(frequency_hz, snr_db, rng, n=N, fs=FS_HZ):
    """Unit-amplitude complex tones at random phases plus complex white noise of power 1/SNR."""
    frequency_hz = np.atleast_1d(np.asarray(frequency_hz, float))
    t = sample_times_s(n, fs)
    phase = rng.uniform(0, 2 * np.pi, (len(frequency_hz), 1))
    tones = np.exp(1j * (2 * np.pi * frequency_hz[:, None] * t + phase))
    noise_power = 10 ** (-snr_db / 10)
    noise = rng.standard_normal((len(frequency_hz), 2 * n)) * np.sqrt(noise_power / 2)
    return tones + noise[:, :n] + 1j * noise[:, n:]


def test_crb_formula_is_the_complex_tone_bound():
    snr = 10.0
    expected = np.sqrt(6 / ((2 * np.pi) ** 2 * (1 / FS_HZ) ** 2 * N * (N**2 - 1) * snr))
    assert single_tone_crb_hz(snr, N, FS_HZ) == pytest.approx(expected, rel=1e-12)
    # The real-component form quoted as 3 / (pi^2 Ts^2 N (N^2-1) SNR) is the same bound at twice the SNR.
    quoted = np.sqrt(3 / (np.pi**2 * (1 / FS_HZ) ** 2 * N * (N**2 - 1) * (2 * snr)))
    assert single_tone_crb_hz(snr, N, FS_HZ) == pytest.approx(quoted, rel=1e-12)


def test_tone_phasor_matches_exponential():
    frequency = np.array([-123.456, 0.0, 0.5, 321.0])
    for n in (7, 32, 1000, 1001):
        t = sample_times_s(n, FS_HZ)
        expected = np.exp(2j * np.pi * frequency[:, None] * t)
        np.testing.assert_allclose(tone_phasor(frequency, n, FS_HZ), expected, atol=1e-10)


@pytest.mark.parametrize("window", ["boxcar", "hann", "hamming", "blackman"])
def test_window_transform_matches_the_dtft(window):
    n = 200
    taps = window_taps(window, n)
    nu = np.linspace(-0.05, 0.05, 41)
    centred = np.arange(n) - 0.5 * (n - 1)
    expected = np.real(np.exp(2j * np.pi * nu[:, None] * centred) @ taps)
    np.testing.assert_allclose(window_transform(window, n, nu), expected, atol=1e-9 * n)


def test_window_efficiency():
    assert window_efficiency(window_taps("boxcar", N)) == pytest.approx(1.0)
    # Hann weights the interval's ends down, where the phase slope is best seen.
    assert 1.5 < window_efficiency(window_taps("hann", N)) < 3.0


# The parabola on log-magnitudes is biased by up to ~2 % of a padded bin: it needs more padding.
@pytest.mark.parametrize(("interpolation", "zero_padding"), [("newton", 2), ("quadratic", 8), ("jacobsen", 2)])
def test_pure_tone_recovered_to_a_hundredth_of_a_hertz(interpolation, zero_padding):
    rng = np.random.default_rng(1)
    frequency = np.array([-87.3, -12.05, 0.0, 0.37, 33.333, 101.9, 149.51])
    samples = noisy_tones(frequency, 40.0, rng)
    estimate = estimate_line(samples, FS_HZ, zero_padding=zero_padding, interpolation=interpolation)
    assert np.max(np.abs(estimate.frequency_hz - frequency)) < 0.01
    assert np.allclose(np.abs(estimate.amplitude), 1.0, atol=0.02)


def test_noise_free_tone_is_exact_and_one_interval_works():
    frequency = 42.123456
    samples = np.exp(2j * np.pi * frequency * sample_times_s(N, FS_HZ))
    estimate = estimate_line(samples, FS_HZ)
    assert estimate.frequency_hz.shape == (1,)
    assert estimate.frequency_hz[0] == pytest.approx(frequency, abs=1e-8)
    assert abs(estimate.amplitude[0] - 1.0) < 1e-8


def test_jacobsen_needs_the_boxcar():
    with pytest.raises(ValueError, match="boxcar"):
        estimate_line(np.ones(N), FS_HZ, window="hann", interpolation="jacobsen")


def test_reported_sigma_is_the_crb_at_the_estimated_snr():
    rng = np.random.default_rng(2)
    snr_db = 0.0
    samples = noisy_tones(rng.uniform(-100, 100, 200), snr_db, rng)
    estimate = estimate_line(samples, FS_HZ)
    crb = single_tone_crb_hz(10 ** (snr_db / 10), N, FS_HZ)
    assert np.median(estimate.sigma_hz) == pytest.approx(crb, rel=0.1)
    assert 10 * np.log10(np.median(estimate.snr)) == pytest.approx(snr_db, abs=0.5)


def test_dechirp_recovers_the_centre_frequency_of_a_sweep():
    # A UAV turning at 6 deg/s at 900 MHz sweeps the line by ~8 Hz/s.
    rate_hz_per_s, centre_hz = 8.0, 31.7
    t = sample_times_s(N, FS_HZ)
    samples = np.exp(2j * np.pi * (centre_hz * t + 0.5 * rate_hz_per_s * t**2))[None, :]
    dechirped = estimate_line(samples, FS_HZ)
    plain = estimate_line(samples, FS_HZ, dechirp=False)
    assert abs(dechirped.frequency_hz[0] - centre_hz) < 0.005
    assert abs(plain.frequency_hz[0] - centre_hz) > 5 * abs(dechirped.frequency_hz[0] - centre_hz)
    assert abs(dechirped.amplitude[0]) > 0.99


def test_circular_moving_average_preserves_the_total():
    values = np.random.default_rng(3).random((2, 64))
    for width in (1, 4, 5):
        smoothed = circular_moving_average(values, width)
        np.testing.assert_allclose(smoothed.sum(axis=-1), values.sum(axis=-1))
    np.testing.assert_allclose(circular_moving_average(values, 3)[:, 0], values[:, [-1, 0, 1]].mean(axis=-1))


def gaussian_process(centre_hz, spread_hz, n_rows, rng, snr_db=30.0):
    """Complex Gaussian process with a Gaussian Doppler spectrum (mean centre, std spread), plus white noise."""
    frequency = np.fft.fftfreq(N, 1 / FS_HZ)
    shape = np.exp(-0.5 * ((frequency - centre_hz) / spread_hz) ** 2)
    coefficients = (rng.standard_normal((n_rows, N)) + 1j * rng.standard_normal((n_rows, N))) * np.sqrt(shape)
    process = np.fft.ifft(coefficients, axis=-1)
    process /= np.sqrt(np.mean(np.abs(process) ** 2, axis=-1, keepdims=True))
    noise = rng.standard_normal((n_rows, 2 * N)) * np.sqrt(10 ** (-snr_db / 10) / 2)
    return process + noise[:, :N] + 1j * noise[:, N:]


def test_dispersed_centroid_and_spread_of_a_known_spectrum():
    rng = np.random.default_rng(4)
    centre, spread = -23.0, 8.0
    estimate = estimate_dispersed(gaussian_process(centre, spread, 200, rng), FS_HZ)
    assert np.mean(estimate.centroid_hz) == pytest.approx(centre, abs=0.3)
    # The 5 Hz smoothing and the 20 dB cut (2.1 sigma of a Gaussian) change the spread a little.
    assert np.mean(estimate.spread_hz) == pytest.approx(spread, rel=0.15)
    # Spread over sqrt(cells): the centroid's scatter across realisations.
    scatter = np.std(estimate.centroid_hz)
    assert np.median(estimate.sigma_hz) == pytest.approx(scatter, rel=0.35)


def test_estimate_dfs_uses_the_line_or_the_dispersed_estimator():
    rng = np.random.default_rng(5)
    line_rows = noisy_tones([17.25, -40.0], 20.0, rng)
    dispersed_rows = gaussian_process(5.0, 10.0, 2, rng)
    samples = np.vstack([line_rows, dispersed_rows])
    use_line = np.array([True, True, False, False])
    result = estimate_dfs(samples, FS_HZ, use_line)
    assert result.used_line.tolist() == use_line.tolist()
    assert result.doppler_hz[:2] == pytest.approx([17.25, -40.0], abs=0.01)
    dispersed = estimate_dispersed(dispersed_rows, FS_HZ)
    np.testing.assert_allclose(result.doppler_hz[2:], dispersed.centroid_hz)
    np.testing.assert_allclose(result.sigma_hz[2:], dispersed.sigma_hz)
    peak = estimate_dfs(samples, FS_HZ, use_line, dispersed_estimator="peak")
    np.testing.assert_allclose(peak.doppler_hz[2:], dispersed.peak_hz)


#: Per-sample SNRs above the threshold of the N = 1000 ML estimator (it breaks near -15 dB).
CRB_SNRS_DB = (-10.0, -5.0, 0.0, 10.0, 20.0, 30.0)


@pytest.mark.accuracy
def test_line_estimator_std_tracks_the_crb():
    rng = np.random.default_rng(2026)
    trials = 300
    for snr_db in CRB_SNRS_DB:
        frequency = rng.uniform(-150, 150, trials)
        estimate = estimate_line(noisy_tones(frequency, snr_db, rng), FS_HZ)
        crb = single_tone_crb_hz(10 ** (snr_db / 10), N, FS_HZ)
        ratio = np.sqrt(np.mean((estimate.frequency_hz - frequency) ** 2)) / crb
        assert 1 / 1.5 < ratio < 1.5, (snr_db, ratio)
        # The self-reported sigma is the CRB at the estimated SNR.
        assert np.median(estimate.sigma_hz) == pytest.approx(crb, rel=0.1), snr_db
