"""A signal-mode simulation written as a real SDR and autopilot would give it: SigMF recordings and MAVLink tlogs.

For each UAV:

- ``<uav>.sigmf-meta`` / ``<uav>.sigmf-data``: complex float32 samples at
  ``sample_rate_hz``, tuned ``centre_offset_hz`` below the carrier (the emitter's
  channel sits at ``+centre_offset_hz``). The channel is the in-memory signal
  simulation's own samples (same seeds: the DFS of the in-memory run are computed
  from these very samples), interpolated from the estimator's rate by a
  polyphase FIR; outside the channel the band is filled with white noise of the
  same density, so the recording's noise is white over its whole band. Annotations
  (``core:label`` LOS/OLOS/NLOS) carry the true propagation state of each stretch.
- ``<uav>.tlog``: ``GLOBAL_POSITION_INT`` at every DFS interval centre (the position
  and velocity the UAV reports, navigation errors included) and ``SYSTEM_TIME`` once
  a second, written with pymavlink. (pyulog only writes back a log it has read,
  ``ULog.write_ulog``; it cannot build one: no ``.ulg`` is written.)

Scenario time 0 is ``start_utc``.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from sdftrack.io.atomic import atomic_open, atomic_write_text
from sdftrack.io.geodetic import Origin, geodetic_from_enu
from sdftrack.scenario.schema import Scenario
from sdftrack.simulate.run import Simulation, simulate
from sdftrack.simulate.signal import SignalSource, samples_per_interval
from sdftrack.types import Propagation

__all__ = ["DEFAULT_START_UTC", "RecordingSpec", "write_flight_tlog", "write_sigmf_simulation"]

#: UTC of scenario time 0 unless told otherwise.
DEFAULT_START_UTC = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
#: Output samples interpolated and written at once.
_WRITE_CHUNK = 1 << 20
#: Interpolation filter half-length in estimator-rate samples.
_HALF_LENGTH = 6


@dataclass(frozen=True)
class RecordingSpec:
    """How the recordings are written.

    Attributes
    ----------
    sample_rate_hz : float
        Recording sample rate [Hz]; a whole multiple of the scenario's signal sample rate.
    centre_offset_hz : float
        Carrier minus the recording's centre frequency ``core:frequency`` [Hz].
    start_utc : datetime
        UTC of scenario time 0.
    origin : tuple
        WGS84 place of the scenario's ENU origin (lat [deg], lon [deg], alt [m]).
    """

    sample_rate_hz: float = 250e3
    centre_offset_hz: float = 25e3
    start_utc: dt.datetime = DEFAULT_START_UTC
    origin: Origin = (52.23, 21.01, 100.0)


def _iso(time: dt.datetime) -> str:
    return time.astimezone(dt.UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _write_recording(
    meta_path: Path,
    stream: NDArray[np.complex128],
    stream_rate_hz: float,
    noise_dbm: float,
    states: NDArray[np.int64],
    interval_samples: int,
    first_sample_utc: dt.datetime,
    carrier_hz: float,
    spec: RecordingSpec,
    rng: np.random.Generator,
) -> None:
    factor = round(spec.sample_rate_hz / stream_rate_hz)
    if factor < 1 or abs(factor * stream_rate_hz - spec.sample_rate_hz) > 1e-6 * spec.sample_rate_hz:
        raise ValueError(
            f"recording sample rate {spec.sample_rate_hz:g} Hz must be a whole multiple of the scenario's signal "
            f"sample rate {stream_rate_hz:g} Hz"
        )
    if abs(spec.centre_offset_hz) + stream_rate_hz / 2 > spec.sample_rate_hz / 2:
        raise ValueError(f"centre offset {spec.centre_offset_hz:g} Hz puts the channel outside the recording's band")
    q = _HALF_LENGTH
    taps = signal.firwin(2 * q * factor + 1, 1.0 / factor, window=("kaiser", 8.6)) if factor > 1 else np.ones(1)
    taps = taps / taps.sum() * factor  # interpolation: unit gain for the channel
    noise_variance = 10 ** (noise_dbm / 10) * factor  # white noise of the channel's density over the whole band
    chunk_inputs = max(1, _WRITE_CHUNK // factor)
    data_path = meta_path.with_name(meta_path.name[: -len(".sigmf-meta")] + ".sigmf-data")
    with atomic_open(data_path, "wb") as data:
        for a in range(0, len(stream), chunk_inputs):
            b = min(a + chunk_inputs, len(stream))
            padded = np.zeros(b - a + 2 * q, np.complex128)
            lo, hi = max(a - q, 0), min(b + q, len(stream))
            padded[lo - (a - q) : hi - (a - q)] = stream[lo:hi]
            if factor > 1:
                up = signal.upfirdn(taps, padded, up=factor)[2 * q * factor : 2 * q * factor + (b - a) * factor]
                white = rng.standard_normal((2, len(up)))
                noise = (white[0] + 1j * white[1]) * np.sqrt(noise_variance / 2)
                spectrum = np.fft.fft(noise)
                frequency = np.fft.fftfreq(len(up), 1.0 / spec.sample_rate_hz)
                spectrum[np.abs(frequency) < stream_rate_hz / 2] = 0.0  # the channel's band has its own noise
                up = up + np.fft.ifft(spectrum)
            else:
                up = padded[q : q + b - a]
            n = np.arange(a * factor, b * factor)
            up = up * np.exp(2j * np.pi * (spec.centre_offset_hz / spec.sample_rate_hz) * n)
            data.write(up.astype("<c8").tobytes())
    annotations = []
    breaks = np.flatnonzero(np.diff(states) != 0) + 1
    for start, stop in zip(np.concatenate([[0], breaks]), np.concatenate([breaks, [len(states)]]), strict=True):
        annotations.append(
            {
                "core:sample_start": int(start * interval_samples * factor),
                "core:sample_count": int((stop - start) * interval_samples * factor),
                "core:label": Propagation(int(states[start])).name,
                "core:comment": "true propagation state (simulation)",
            }
        )
    metadata = {
        "global": {
            "core:datatype": "cf32_le",
            "core:sample_rate": float(spec.sample_rate_hz),
            "core:version": "1.2.0",
            "core:description": "sdftrack signal-mode simulation; samples in sqrt(mW)",
            "core:recorder": "sdftrack simulate --sigmf",
        },
        "captures": [
            {
                "core:sample_start": 0,
                "core:frequency": float(carrier_hz - spec.centre_offset_hz),
                "core:datetime": _iso(first_sample_utc),
            }
        ],
        "annotations": annotations,
    }
    from sigmf import schema as sigmf_schema
    from sigmf import validate as sigmf_validate

    sigmf_validate.validate(metadata, sigmf_schema.get_schema())
    atomic_write_text(meta_path, json.dumps(metadata, indent=2) + "\n")


def write_flight_tlog(
    path: str | os.PathLike[str],
    time_utc_s: NDArray[np.float64],
    lat_deg: NDArray[np.float64],
    lon_deg: NDArray[np.float64],
    alt_m: NDArray[np.float64],
    velocity_enu_mps: NDArray[np.float64],
    boot_utc_s: float,
) -> None:
    """A MAVLink tlog of ``GLOBAL_POSITION_INT`` and ``LOCAL_POSITION_NED`` at the given times, ``SYSTEM_TIME``
    every second.

    ``LOCAL_POSITION_NED`` carries the velocity as float m/s (``GLOBAL_POSITION_INT``'s is whole cm/s), as an
    autopilot streams it; its position is north-east-down about the first fix.

    Parameters
    ----------
    time_utc_s : ndarray (K,)
        POSIX times of the fixes [s].
    lat_deg, lon_deg, alt_m : ndarray (K,)
        Position [deg, deg, m].
    velocity_enu_mps : ndarray (K, 3)
        Velocity ENU [m/s] (written NED, in cm/s and as float m/s).
    boot_utc_s : float
        POSIX time of the autopilot's boot (``time_boot_ms = 0``) [s].
    """
    import pymap3d
    from pymavlink.dialects.v20 import common as mavlink

    lat_deg, lon_deg, alt_m = (np.asarray(v, float) for v in (lat_deg, lon_deg, alt_m))
    if len(lat_deg):
        local_ned = np.column_stack(pymap3d.geodetic2ned(lat_deg, lon_deg, alt_m, lat_deg[0], lon_deg[0], alt_m[0]))
    with atomic_open(path, "wb") as stream:
        link = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        next_system_time = -np.inf
        for k, t in enumerate(np.asarray(time_utc_s, float)):
            boot_ms = round((t - boot_utc_s) * 1e3)
            messages = []
            if t >= next_system_time:
                messages.append(link.system_time_encode(round(t * 1e6), boot_ms))
                next_system_time = t + 1.0
            east, north, up = velocity_enu_mps[k]
            messages.append(
                link.global_position_int_encode(
                    boot_ms, round(lat_deg[k] * 1e7), round(lon_deg[k] * 1e7), round(alt_m[k] * 1e3),
                    round(alt_m[k] * 1e3), round(north * 100), round(east * 100), round(-up * 100), 65535,
                )
            )  # fmt: skip
            messages.append(link.local_position_ned_encode(boot_ms, *local_ned[k], north, east, -up))
            for message in messages:
                stream.write(struct.pack(">Q", round(t * 1e6)))
                stream.write(message.pack(link))


def write_sigmf_simulation(
    scenario: Scenario, folder: str | os.PathLike[str], run: int = 0, spec: RecordingSpec | None = None
) -> tuple[Simulation, list[Path]]:
    """Simulate run ``run`` of a signal-mode scenario; write each UAV's SigMF recording and tlog into ``folder``.

    Returns
    -------
    simulation : Simulation
        The in-memory run (its DFS come from the very samples written).
    written : list of Path
        The files, ``<uav>.sigmf-meta``, ``<uav>.sigmf-data``, ``<uav>.tlog`` per UAV.

    Raises
    ------
    ValueError
        If the scenario is not in signal mode, or the rates do not fit (see :class:`RecordingSpec`).
    """
    spec = spec or RecordingSpec()
    if scenario.measurement.model != "signal":
        raise ValueError("--sigmf needs a signal-mode scenario (measurement.model: signal)")
    folder = Path(folder)
    # The in-memory run's own source, keeping the samples its DFS came from.
    source = SignalSource(scenario.measurement, scenario.carrier_hz, keep_samples=True)
    simulation = simulate(scenario, run, source=source)
    stream_rate = scenario.measurement.signal.sample_rate_hz
    interval_samples = samples_per_interval(scenario.measurement)
    interval_s = scenario.measurement.interval_s
    zero_s = spec.start_utc.timestamp()
    rng = np.random.default_rng(np.random.SeedSequence([scenario.seed, run, 0x51F]))
    written = []
    measurements = simulation.measurements
    for uav, (stream, noise_dbm, kinematics) in zip(simulation.truth.uav_position_m, source.kept, strict=True):
        first_sample_s = kinematics.time_s[0] - interval_s / 2 + 0.5 / stream_rate
        meta = folder / f"{uav}.sigmf-meta"
        _write_recording(
            meta, stream, stream_rate, noise_dbm, kinematics.propagation, interval_samples,
            spec.start_utc + dt.timedelta(seconds=float(first_sample_s)), scenario.carrier_hz, spec, rng,
        )  # fmt: skip
        rows = measurements.uav == uav
        lat, lon, alt = geodetic_from_enu(measurements.position_m[rows], spec.origin)
        tlog = folder / f"{uav}.tlog"
        write_flight_tlog(
            tlog, zero_s + measurements.time_s[rows], lat, lon, alt, measurements.velocity_mps[rows],
            boot_utc_s=zero_s + measurements.time_s[rows][0] - 10.0,
        )  # fmt: skip
        written += [meta, meta.with_name(f"{uav}.sigmf-data"), tlog]
    return simulation, written
