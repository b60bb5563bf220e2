"""Channelising a wideband recording: shift the emitter's channel to 0 Hz, low-pass, decimate (polyphase).

The channel of carrier ``f0`` in a capture tuned to ``fc`` sits at ``f0 - fc`` in
the recording's baseband. :class:`Channeliser` shifts it by
``exp(-j 2 pi (f0 - fc) n / fs)`` (``n`` the sample index in the file, so chunks
join without a phase step) and filters with a Kaiser-window FIR (scipy's
``firwin``), decimating by the integer ``M = fs / fs_out`` in polyphase form: one
matrix product per chunk, the shift folded into the filter phases. The filter is
centred (zero delay): output sample ``j`` is at the time of input sample ``j M``.
Chunks overlap by the filter's half-length, so processing in chunks gives the same
output as one pass.

The noise power of an output sample is estimated from the input: the median over
frequency of a Welch periodogram gives the noise density, which the filter's
energy ``sum(h^2)`` carries to the output. The segments do not overlap, so each
bin is a mean of independent exponentials whose median is known exactly; they
are Hann-windowed, so that a strong tone does not leak over the band.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import signal, stats

__all__ = ["Channeliser", "decimation_factor", "noise_power_per_sample"]


def decimation_factor(input_rate_hz: float, output_rate_hz: float) -> int:
    """The integer ``fs_in / fs_out``; ValueError if it is not one (within 1e-9)."""
    ratio = input_rate_hz / output_rate_hz
    factor = round(ratio)
    if factor < 1 or abs(ratio - factor) > 1e-9 * ratio:
        raise ValueError(
            f"the recording's sample rate {input_rate_hz:g} Hz is not a whole multiple of the estimator's "
            f"{output_rate_hz:g} Hz"
        )
    return int(factor)


class Channeliser:
    """Shift, low-pass and decimate one recording, chunk by chunk.

    Parameters
    ----------
    input_rate_hz : float
        The recording's sample rate fs [Hz].
    shift_hz : float
        Where the channel sits in the recording's baseband, ``f0 - fc`` [Hz].
    output_rate_hz : float
        Sample rate after decimation fs_out [Hz]; ``fs / fs_out`` must be an integer.
    half_length_outputs : int
        Filter half-length in output samples q (the filter has ``2 q M + 1`` taps) [-].
    kaiser_beta : float
        Kaiser window shape [-] (8.6: about 90 dB stop band).
    """

    def __init__(
        self,
        input_rate_hz: float,
        shift_hz: float,
        output_rate_hz: float,
        half_length_outputs: int = 6,
        kaiser_beta: float = 8.6,
    ) -> None:
        self.input_rate_hz = float(input_rate_hz)
        self.output_rate_hz = float(output_rate_hz)
        self.shift_hz = float(shift_hz)
        self.factor = decimation_factor(input_rate_hz, output_rate_hz)
        self.half_length = half_length_outputs * self.factor
        if self.factor == 1:
            self.taps = np.ones(1, np.float32)
            self.half_length = 0
        else:
            taps = signal.firwin(2 * self.half_length + 1, 1.0 / self.factor, window=("kaiser", kaiser_beta))
            self.taps = (taps / taps.sum()).astype(np.float32)  # unit gain at the channel centre
        self._q = self.half_length // self.factor
        # Filter phases for the matrix form of the decimation (see process): the taps reversed,
        # preceded by M - 1 zeros so that output j's window starts on a row, column r = phase r.
        # The shift's phase within a row, exp(-j 2 pi shift s / fs) at column s, is folded in,
        # so the full-rate samples are never multiplied by an oscillator.
        padded = np.concatenate([np.zeros(self.factor - 1), self.taps.astype(float)])[::-1]
        within_row = np.exp(-2j * np.pi * (self.shift_hz / self.input_rate_hz) * np.arange(self.factor))
        self._phases = (padded.reshape(-1, self.factor).T * within_row[:, None]).astype(np.complex64)

    @property
    def noise_gain(self) -> float:
        """Output noise power over input noise power per sample, ``sum(h^2)`` [-]."""
        return float(np.sum(self.taps.astype(float) ** 2))

    def input_span(self, first_output: int, stop_output: int) -> tuple[int, int]:
        """Input samples ``[start, stop)`` that outputs ``first_output:stop_output`` need."""
        return first_output * self.factor - self.half_length, stop_output * self.factor + self.half_length

    def process(self, samples: NDArray[np.complex64], first_output: int) -> NDArray[np.complex64]:
        """Outputs ``first_output, first_output + 1, ...`` from the input block :meth:`input_span` gave.

        Parameters
        ----------
        samples : ndarray complex64
            Input samples ``input_span(first_output, stop)``, zeros outside the recording.
        first_output : int
            Index of the first output sample.
        """
        start = first_output * self.factor - self.half_length
        count = (len(samples) - 2 * self.half_length) // self.factor
        if self.factor == 1:
            return (samples[:count] * self._row_phases(start, count)).astype(np.complex64, copy=False)
        # Polyphase FIR as one matrix product: rows of M input samples times the K filter phases
        # (BLAS does the multiply-adds), each row turned by the shift's phase at its first sample,
        # then output i sums the diagonal Z[i + r, r].
        rows = samples[: (count + 2 * self._q) * self.factor].reshape(-1, self.factor)
        phases = rows @ self._phases
        phases *= self._row_phases(start, len(rows))[:, None]
        out = np.zeros(count, np.complex64)
        for r in range(self._phases.shape[1]):
            out += phases[r : r + count, r]
        return out

    def _row_phases(self, start: int, rows: int) -> NDArray[np.complex64]:
        """``exp(-j 2 pi shift n / fs)`` at each row's first sample ``n = start + i M`` (float64: exact)."""
        n = start + self.factor * np.arange(rows, dtype=np.float64)
        cycles = (self.shift_hz / self.input_rate_hz) * n
        return np.exp(-2j * np.pi * (cycles - np.floor(cycles))).astype(np.complex64)


def noise_power_per_sample(samples: NDArray[np.complex64], segment: int = 1024) -> float:
    """Noise power per input sample from the median of a Welch periodogram [sample units^2].

    Robust to a few narrow-band signals (they occupy few bins). The median of a bin that
    averages ``K`` independent exponential periodogram values is ``median(Gamma(K)) / K``
    of its mean; dividing by it removes the median's bias.
    """
    segments = len(samples) // segment
    if segments < 1:
        raise ValueError("too few samples for a noise estimate")
    _, density = signal.welch(
        samples[: segments * segment], fs=1.0, window="hann", nperseg=segment, noverlap=0,
        return_onesided=False, detrend=False, scaling="density",
    )  # fmt: skip
    median_over_mean = stats.gamma.median(segments) / segments
    return float(np.median(density) / median_over_mean)
