"""Spectrum-sensing cues from the samples of one interval: channel power, Rician K-factor, Doppler spread.

Every function takes a block of intervals, ``samples`` of shape ``(K, N)`` (or
one interval ``(N,)``), in sqrt(mW) so that ``|x|^2`` is power in mW.

The propagation cue (:func:`classify_propagation`) reads a Rician K-factor,
by default the smaller of two estimates of it: the temporal one from the
envelope moments (a direct path keeps the envelope steady, a sum of scattered
paths makes it fade like a Rayleigh variable) and the spectral one (power of the
strongest line over the rest of the signal power). Either alone is fooled when
scattered paths share nearly one Doppler and the envelope hardly fades within
the interval; they are rarely fooled together. The thresholds are fields of
:class:`SignalSpec`; the rule and the measured confusion matrix are in
``docs/signal.md``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sdftrack.measure.dfs import WindowName, estimate_dispersed
from sdftrack.types import Propagation

#: Floor of K-factors in dB (a pure Rayleigh envelope estimates K = 0) [dB].
K_FACTOR_FLOOR_DB = -30.0


def _as_block(samples: ArrayLike) -> NDArray[np.complex128]:
    block = np.asarray(samples, np.complex128)
    return block[None, :] if block.ndim == 1 else block


def channel_power_dbm(samples: ArrayLike) -> NDArray[np.float64]:
    """Energy detector: mean ``|x|^2`` over each interval, noise included [dBm], shape (K,)."""
    block = _as_block(samples)
    power_mw = np.mean(block.real**2 + block.imag**2, axis=-1)
    with np.errstate(divide="ignore"):
        return 10 * np.log10(power_mw)


def rician_k_factor(samples: ArrayLike, noise_power_mw: float = 0.0) -> NDArray[np.float64]:
    """Moment-based Rician K-factor of each interval's envelope [-], shape (K,).

    Greenstein, Michelson & Erceg (1999): with ``Ga = E|x|^2`` and
    ``Gv^2 = Var(|x|^2)``, the steady power is ``A^2 = sqrt(Ga^2 - Gv^2)`` and the
    fading power ``Ga - A^2``; ``K = A^2 / (Ga - A^2)``. Known receiver noise is
    removed from the fading power first (white noise adds to the diffuse part).

    Parameters
    ----------
    samples : array_like, shape (K, N) or (N,)
        Complex baseband samples [sqrt(mW)].
    noise_power_mw : float
        Receiver noise power per sample [mW]; 0 leaves the noise in the diffuse part.
    """
    block = _as_block(samples)
    envelope_sq = block.real**2 + block.imag**2
    mean_power = envelope_sq.mean(axis=-1)
    variance = envelope_sq.var(axis=-1)
    steady = np.sqrt(np.maximum(mean_power**2 - variance, 0.0))
    fading = np.maximum(mean_power - steady - noise_power_mw, 1e-12 * mean_power)
    # Noise alone (or nothing) is not a direct path.
    steady = np.where(mean_power > noise_power_mw, steady, 0.0)
    return steady / fading


def spectral_k_factor(
    line_power_mw: ArrayLike,
    channel_power_mw: ArrayLike,
    noise_power_mw: float = 0.0,
    carrier_power_fraction: float = 1.0,
) -> NDArray[np.float64]:
    """Spectral Rician K-factor: the direct path's power over the rest of the signal power [-].

    The direct path's power is the strongest line's over the share of the waveform's
    power that sits in its carrier line (1 for an unmodulated carrier).

    Parameters
    ----------
    line_power_mw : array_like (K,)
        Power of the fitted line, ``|A|^2`` of :func:`sdftrack.measure.dfs.estimate_line` [mW].
    channel_power_mw : array_like (K,)
        Mean ``|x|^2`` of the interval, noise included [mW].
    noise_power_mw : float
        Receiver noise power per sample [mW], removed from the rest.
    carrier_power_fraction : float
        Share of the transmitted power in the residual carrier line [-].
    """
    line = np.asarray(line_power_mw, float) / carrier_power_fraction
    channel = np.asarray(channel_power_mw, float)
    rest = np.maximum(channel - line - noise_power_mw, 1e-12 * np.maximum(channel, np.finfo(float).tiny))
    return line / rest


def k_factor_db(k_factor: ArrayLike) -> NDArray[np.float64]:
    """K-factor in dB, floored at :data:`K_FACTOR_FLOOR_DB` [dB]."""
    return 10 * np.log10(np.maximum(np.asarray(k_factor, float), 10 ** (K_FACTOR_FLOOR_DB / 10)))


def doppler_spread_hz(
    samples: ArrayLike,
    sample_rate_hz: float,
    window: WindowName = "hann",
    smoothing_hz: float = 5.0,
    threshold_db: float = 20.0,
) -> NDArray[np.float64]:
    """RMS Doppler spread of each interval's smoothed spectrum, noise floor removed [Hz], shape (K,).

    See :func:`sdftrack.measure.dfs.estimate_dispersed` for the parameters.
    """
    return estimate_dispersed(samples, sample_rate_hz, window, smoothing_hz, threshold_db).spread_hz


def classify_propagation(
    k_factor: ArrayLike,
    detected: ArrayLike | None = None,
    los_k_factor_db: float = 6.0,
    nlos_k_factor_db: float = 0.0,
) -> NDArray[np.int64]:
    """Propagation cue from the estimated K-factor, shape (K,) of :class:`Propagation` values.

    Rule: ``K >= los_k_factor_db`` is LOS, ``K < nlos_k_factor_db`` is NLOS, OLOS
    in between; an interval whose emitter was not detected (energy below the
    detection threshold) is NLOS, the state of a weak, scattered signal.

    Parameters
    ----------
    k_factor : array_like (K,)
        Estimated Rician K-factor, linear [-].
    detected : array_like of bool (K,), optional
        Energy detection per interval (default: all detected).
    los_k_factor_db, nlos_k_factor_db : float
        Thresholds [dB].
    """
    k_db = k_factor_db(k_factor)
    cue = np.where(
        k_db >= los_k_factor_db, Propagation.LOS, np.where(k_db >= nlos_k_factor_db, Propagation.OLOS, Propagation.NLOS)
    ).astype(np.int64)
    if detected is not None:
        cue = np.where(np.asarray(detected, bool), cue, int(Propagation.NLOS))
    return cue
