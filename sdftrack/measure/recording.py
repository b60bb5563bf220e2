"""DFS measurements from real recordings: one SigMF recording and one flight log per UAV in, a DFS log out.

For each UAV the recording is channelised (:mod:`sdftrack.measure.channelise`) to
the estimator's sample rate and cut into DFS intervals on a time grid common to
all UAVs (interval ``k`` spans ``[T0 + k T, T0 + (k + 1) T)`` UTC, ``T0`` the time
zero), so that the UAVs' measurements form shared epochs. Each interval goes
through the same receiver chain as the signal-mode simulation
(:func:`sdftrack.measure.receiver.receive`: energy detection, K-factor cue, line or
dispersed DFS estimator); its DFS, its own standard deviation and the channel power
are written. The UAV's position and velocity are the flight log's, interpolated to
the interval centre. An interval's first sample is the first one at or after the
interval start, so its centre is within one output sample (1 ms at 1 kS/s) of the
grid's; the grid's centre is reported.

Samples are read memory-mapped, a block of intervals at a time (about
``block_samples`` input samples), so memory does not grow with the recording.
"""

from __future__ import annotations

import datetime as dt
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from sdftrack.io.errors import InputError
from sdftrack.io.flightlog import FlightTrack, read_flight_log
from sdftrack.io.geodetic import Origin, enu_from_geodetic
from sdftrack.io.sigmf import SigmfRecording, read_recording, read_samples
from sdftrack.measure.channelise import Channeliser, decimation_factor, noise_power_per_sample
from sdftrack.measure.receiver import receive
from sdftrack.scenario.signal_schema import SignalSpec
from sdftrack.types import MeasurementSet

__all__ = ["DfsExtraction", "UavRecording", "extract_dfs", "plan_uav"]

#: Input samples channelised at once (32 MB of complex64).
BLOCK_SAMPLES = 1 << 22
#: Input samples per block used for the noise-density estimate.
NOISE_ESTIMATE_SAMPLES = 1 << 14


@dataclass(frozen=True)
class UavRecording:
    """One UAV's inputs: its id, its SigMF metadata file and its flight log."""

    uav: str
    recording: str | os.PathLike[str]
    flight_log: str | os.PathLike[str]


@dataclass(frozen=True)
class _Plan:
    uav: str
    recording: SigmfRecording
    flight: FlightTrack
    channeliser: Channeliser
    first_interval: int
    interval_count: int
    first_output: int  # output sample that starts the first interval


@dataclass(frozen=True)
class DfsExtraction:
    """The DFS log of all UAVs.

    Attributes
    ----------
    measurements : MeasurementSet
        Rows of every UAV, time order; positions ENU about ``origin`` [m].
    origin : tuple
        The ENU origin (lat [deg], lon [deg], alt [m]).
    time_zero_utc : datetime
        The UTC time of ``time_s = 0``.
    clocks : dict str -> str
        Which clock mapping each UAV's flight log used.
    """

    measurements: MeasurementSet
    origin: Origin
    time_zero_utc: dt.datetime
    clocks: dict[str, str]


def _posix(time: dt.datetime) -> float:
    return time.timestamp()


def plan_uav(
    uav: UavRecording,
    carrier_hz: float,
    interval_s: float,
    output_rate_hz: float,
) -> tuple[SigmfRecording, FlightTrack, Channeliser]:
    """Read and check one UAV's inputs (everything :func:`extract_dfs` checks before any work).

    Raises
    ------
    InputError
        For bad metadata, a short data file, a flight log with no positions, a carrier
        outside the recording's band, a sample rate that is no whole multiple of the
        estimator's, or a recording and flight log that do not overlap.
    """
    recording = read_recording(uav.recording)
    meta = os.fspath(recording.meta_path)
    flight = read_flight_log(uav.flight_log)
    shift_hz = carrier_hz - recording.centre_frequency_hz
    half_band = 0.5 * recording.sample_rate_hz
    if abs(shift_hz) + 0.5 * output_rate_hz > half_band:
        low, high = recording.centre_frequency_hz - half_band, recording.centre_frequency_hz + half_band
        raise InputError(
            f"carrier {carrier_hz:.9g} Hz (with the {output_rate_hz:g} Hz channel) is outside the recording's band "
            f"{low:.9g} to {high:.9g} Hz",
            path=meta,
            column="captures[0].core:frequency",
        )
    try:
        decimation_factor(recording.sample_rate_hz, output_rate_hz)
    except ValueError as error:
        raise InputError(str(error), path=meta, column="global.core:sample_rate") from None
    start, end = _posix(recording.start_utc), _posix(recording.start_utc) + recording.duration_s
    overlap = min(end, flight.end_utc_s) - max(start, flight.start_utc_s)
    if overlap < interval_s:
        raise InputError(
            f"recording ({recording.start_utc.isoformat()}, {recording.duration_s:.6g} s) and flight log "
            f"{os.fspath(flight.path)} ({dt.datetime.fromtimestamp(flight.start_utc_s, dt.UTC).isoformat()} to "
            f"{dt.datetime.fromtimestamp(flight.end_utc_s, dt.UTC).isoformat()}, clock: {flight.clock}) "
            f"overlap by less than one interval ({interval_s:g} s)",
            path=meta,
            column="captures[0].core:datetime",
        )
    return recording, flight, Channeliser(recording.sample_rate_hz, shift_hz, output_rate_hz)


def extract_dfs(
    uavs: Sequence[UavRecording],
    carrier_hz: float,
    receiver: SignalSpec | None = None,
    interval_s: float = 1.0,
    origin: Origin | None = None,
    time_zero_utc: dt.datetime | None = None,
    progress: Callable[[int, int], None] | None = None,
    block_samples: int = BLOCK_SAMPLES,
) -> DfsExtraction:
    """The DFS log of several UAVs' recordings (see the module docstring).

    Parameters
    ----------
    uavs : sequence of UavRecording
        One recording and flight log per UAV.
    carrier_hz : float
        Nominal carrier f0 [Hz]; DFS is measured from it.
    receiver : SignalSpec, optional
        Receiver settings (estimator sample rate, windows, cue thresholds); default SignalSpec().
    interval_s : float
        DFS interval T [s]; ``T * receiver.sample_rate_hz`` must be an integer.
    origin : tuple, optional
        ENU origin (lat [deg], lon [deg], alt [m]); default the first UAV's first fix.
    time_zero_utc : datetime, optional
        UTC of ``time_s = 0`` and of the interval grid; default the earliest recording start, down to a
        whole second.
    progress : callable (done, total), optional
        Called after each block of intervals.
    block_samples : int
        Input samples channelised at once.

    Raises
    ------
    InputError
        Bad input (checked for every UAV before any samples are processed).
    ValueError
        For an interval that holds no whole number of estimator samples, or duplicate UAV ids.
    """
    receiver = receiver or SignalSpec()
    output_rate = receiver.sample_rate_hz
    per_interval = interval_s * output_rate
    if abs(per_interval - round(per_interval)) > 1e-9 * per_interval or round(per_interval) < 2:
        raise ValueError(f"interval {interval_s:g} s holds no whole number (>= 2) of {output_rate:g} Hz samples")
    per_interval = round(per_interval)
    ids = [u.uav for u in uavs]
    if len(set(ids)) != len(ids) or not ids:
        raise ValueError(f"UAV ids must be given and distinct, got {ids}")
    checked = [plan_uav(u, carrier_hz, interval_s, output_rate) for u in uavs]
    if time_zero_utc is None:
        # The earliest recording start, down to a whole UTC second: intervals on whole seconds.
        earliest = min(r.start_utc for r, _, _ in checked)
        time_zero_utc = earliest.replace(microsecond=0)
    zero = time_zero_utc
    zero_s = _posix(zero)

    plans = []
    for uav, (recording, flight, channeliser) in zip(uavs, checked, strict=True):
        # Intervals whose samples are all in the recording and whose centre is inside the flight log's span.
        # Interval k starts at output sample ceil((T0 + k T - start) fs_out): the first sample at or after it.
        recording_start = _posix(recording.start_utc)
        first = max(
            math.floor(((recording_start - zero_s) * output_rate - 1 + 1e-6) / per_interval) + 1,
            math.ceil((flight.start_utc_s - zero_s) / interval_s - 0.5 - 1e-9),
        )
        last = math.floor((flight.end_utc_s - zero_s) / interval_s - 0.5 + 1e-9) + 1  # exclusive
        first_output = math.ceil((zero_s + first * interval_s - recording_start) * output_rate - 1e-6)
        available = recording.sample_count // channeliser.factor - first_output
        count = max(0, min(last - first, available // per_interval))
        plans.append(_Plan(uav.uav, recording, flight, channeliser, first, count, first_output))
    if origin is None:
        flight = plans[0].flight
        origin = (float(flight.lat_deg[0]), float(flight.lon_deg[0]), float(flight.alt_m[0]))

    total = sum(p.interval_count for p in plans)
    done = 0
    parts = []
    for plan in plans:
        factor = plan.channeliser.factor
        block = max(1, block_samples // (per_interval * factor))
        for k0 in range(0, plan.interval_count, block):
            k1 = min(k0 + block, plan.interval_count)
            j0 = plan.first_output + k0 * per_interval
            j1 = plan.first_output + k1 * per_interval
            lo, hi = plan.channeliser.input_span(j0, j1)
            samples = read_samples(plan.recording, lo, hi)
            outputs = plan.channeliser.process(samples, j0)
            inside = samples[max(0, -lo) : max(0, -lo) + NOISE_ESTIMATE_SAMPLES]
            noise_dbm = 10 * np.log10(noise_power_per_sample(inside) * plan.channeliser.noise_gain)
            received = receive(outputs.reshape(k1 - k0, per_interval).astype(np.complex128), receiver, noise_dbm)
            centre_s = (plan.first_interval + np.arange(k0, k1) + 0.5) * interval_s
            lat, lon, alt, velocity = plan.flight.at(zero_s + centre_s)
            parts.append(
                MeasurementSet(
                    time_s=centre_s,
                    uav=np.full(k1 - k0, plan.uav),
                    position_m=enu_from_geodetic(lat, lon, alt, origin),
                    velocity_mps=velocity,
                    doppler_hz=received.doppler_hz,
                    power_dbm=received.power_dbm,
                    doppler_sigma_hz=received.doppler_sigma_hz,
                    propagation_cue=received.propagation_cue.astype(np.int64),
                )
            )
            done += k1 - k0
            if progress is not None:
                progress(done, total)
    measurements = MeasurementSet.concatenate(parts).sorted_by_time() if parts else MeasurementSet.from_records([])
    return DfsExtraction(measurements, tuple(origin), zero, {p.uav: p.flight.clock for p in plans})
