"""The receiver chain on complex baseband intervals: energy detection, K-factor cue, DFS estimation.

Shared by the signal-mode simulation (:mod:`sdftrack.simulate.signal`) and the
DFS extraction from real recordings (:mod:`sdftrack.measure.recording`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sdftrack.measure.cues import channel_power_dbm, classify_propagation, rician_k_factor, spectral_k_factor
from sdftrack.measure.dfs import estimate_dfs, estimate_line
from sdftrack.scenario.signal_schema import SignalSpec
from sdftrack.types import Propagation

__all__ = ["ReceiverOutput", "receive"]


@dataclass(frozen=True)
class ReceiverOutput:
    """What the receiver derives from the samples of a block of intervals, arrays (K,).

    Attributes
    ----------
    doppler_hz, doppler_sigma_hz : ndarray
        DFS and its standard deviation [Hz].
    power_dbm : ndarray
        Energy-detected channel power, noise included [dBm].
    k_factor : ndarray
        K-factor the cue read: the smaller of the envelope-moment and the spectral
        estimates, noise removed [-].
    detected : ndarray of bool
        Channel power at least ``detection_threshold_db`` above the noise.
    propagation_cue : ndarray of int
        Sensed :class:`Propagation` state.
    used_line : ndarray of bool
        Whether the line estimator gave the DFS (else the dispersed one).
    """

    doppler_hz: NDArray[np.float64]
    doppler_sigma_hz: NDArray[np.float64]
    power_dbm: NDArray[np.float64]
    k_factor: NDArray[np.float64]
    detected: NDArray[np.bool_]
    propagation_cue: NDArray[np.int64]
    used_line: NDArray[np.bool_]


def receive(samples: NDArray[np.complex128], spec: SignalSpec, noise_power_dbm: float) -> ReceiverOutput:
    """The receiver chain on a block of intervals: energy detection, K-factor cue, DFS estimation.

    Parameters
    ----------
    samples : ndarray (K, N) complex
        Received samples [sqrt(mW)].
    spec : SignalSpec
        Estimator settings and cue thresholds.
    noise_power_dbm : float
        The receiver's own (calibrated) noise power per sample [dBm].
    """
    noise_mw = 10 ** (noise_power_dbm / 10)
    power_dbm = channel_power_dbm(samples)
    detected = power_dbm >= noise_power_dbm + spec.detection_threshold_db
    line = estimate_line(
        samples,
        spec.sample_rate_hz,
        spec.line_window,
        spec.zero_padding,
        spec.line_interpolation,
        spec.line_noise_band_hz,
        spec.line_dechirp,
    )
    k_factor = rician_k_factor(samples, noise_mw)
    if spec.cue_k_factor == "min":
        carrier_share = spec.carrier_power_fraction if spec.waveform == "bpsk" else 1.0
        spectral = spectral_k_factor(np.abs(line.amplitude) ** 2, 10 ** (power_dbm / 10), noise_mw, carrier_share)
        k_factor = np.minimum(k_factor, spectral)
    cue = classify_propagation(k_factor, detected, spec.cue_los_k_factor_db, spec.cue_nlos_k_factor_db)
    if spec.dfs_method == "cue":
        use_line = cue != Propagation.NLOS
    elif spec.dfs_method == "power":
        use_line = detected & (power_dbm >= spec.line_power_threshold_dbm)
    else:
        use_line = np.full(len(samples), spec.dfs_method == "line")
    dfs = estimate_dfs(
        samples,
        spec.sample_rate_hz,
        use_line,
        line_window=spec.line_window,
        zero_padding=spec.zero_padding,
        interpolation=spec.line_interpolation,
        noise_band_hz=spec.line_noise_band_hz,
        dispersed_window=spec.dispersed_window,
        dispersed_estimator=spec.dispersed_estimator,
        smoothing_hz=spec.smoothing_hz,
        threshold_db=spec.dispersed_threshold_db,
        line=line,
    )
    return ReceiverOutput(dfs.doppler_hz, dfs.sigma_hz, power_dbm, k_factor, detected, cue, dfs.used_line)
