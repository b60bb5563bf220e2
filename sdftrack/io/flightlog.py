"""UAV flight logs: position and velocity against UTC, read with pymavlink (.tlog) or pyulog (.ulg).

MAVLink telemetry logs (``.tlog``: each message prefixed by the ground station's
8-byte microsecond UTC timestamp):

- Position and velocity: ``GLOBAL_POSITION_INT`` (lat/lon in 1e-7 deg, ``alt`` in mm
  above mean sea level, ``vx, vy, vz`` in cm/s north-east-down), converted to
  degrees, metres and ENU m/s. The altitude is used as the log gives it (MSL; the
  geoid-ellipsoid separation is not applied).
- Clock: the autopilot's boot time ``time_boot_ms`` is mapped to UTC with the
  ``SYSTEM_TIME`` messages (``time_unix_usec`` against ``time_boot_ms``, the median
  offset over the log) when the log has any with a set UTC time; else each
  message's tlog timestamp (the ground station's clock when it arrived) is used.

PX4 ULog (``.ulg``):

- Position: ``vehicle_global_position`` (``lat``, ``lon`` [deg], ``alt`` [m MSL]);
  velocity: ``vehicle_local_position`` (``vx, vy, vz`` [m/s] north-east-down),
  interpolated to the global position's times.
- Clock: the log's boot-time ``timestamp`` [us] is mapped to UTC with the GPS time,
  ``time_utc_usec`` of ``sensor_gps`` (``vehicle_gps_position`` in older logs), the
  median offset over the fixes that have it.

Problems raise :class:`~sdftrack.io.errors.InputError` naming the file and the
message (in ``column``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sdftrack.io.errors import InputError

__all__ = ["FlightTrack", "read_flight_log"]


@dataclass(frozen=True)
class FlightTrack:
    """A UAV's reported position and velocity against UTC.

    Attributes
    ----------
    path : Path
        The log.
    time_utc_s : ndarray (M,)
        POSIX time [s] of each fix, strictly increasing.
    lat_deg, lon_deg, alt_m : ndarray (M,)
        Position [deg, deg, m].
    velocity_enu_mps : ndarray (M, 3)
        Velocity, east-north-up [m/s].
    clock : str
        Which clock mapping gave the times (``SYSTEM_TIME`` or ``tlog timestamps``).
    """

    path: Path
    time_utc_s: NDArray[np.float64]
    lat_deg: NDArray[np.float64]
    lon_deg: NDArray[np.float64]
    alt_m: NDArray[np.float64]
    velocity_enu_mps: NDArray[np.float64]
    clock: str

    @property
    def start_utc_s(self) -> float:
        return float(self.time_utc_s[0])

    @property
    def end_utc_s(self) -> float:
        return float(self.time_utc_s[-1])

    def at(self, time_utc_s: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Position and velocity linearly interpolated at POSIX times inside the log's span.

        Returns
        -------
        lat_deg, lon_deg, alt_m : ndarray (K,)
        velocity_enu_mps : ndarray (K, 3)
        """
        t = np.asarray(time_utc_s, float)
        velocity = np.column_stack([np.interp(t, self.time_utc_s, self.velocity_enu_mps[:, i]) for i in range(3)])
        return (
            np.interp(t, self.time_utc_s, self.lat_deg),
            np.interp(t, self.time_utc_s, self.lon_deg),
            np.interp(t, self.time_utc_s, self.alt_m),
            velocity,
        )


def read_flight_log(path: str | os.PathLike[str]) -> FlightTrack:
    """Read a flight log (by its suffix; see the module docstring).

    Raises
    ------
    InputError
        Unreadable file, unknown suffix, no position messages, or no usable clock.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("cannot read the file: no such file", path=os.fspath(path))
    if path.suffix.lower() == ".tlog":
        return _read_tlog(path)
    if path.suffix.lower() == ".ulg":
        return _read_ulog(path)
    raise InputError(f"unsupported flight log {path.suffix!r}: expected a MAVLink .tlog or a PX4 .ulg",
                     path=os.fspath(path))  # fmt: skip


def _read_tlog(path: Path) -> FlightTrack:
    from pymavlink import mavutil

    try:
        connection = mavutil.mavlink_connection(os.fspath(path), dialect="common", robust_parsing=True)
    except OSError as exc:
        raise InputError(f"cannot read the file: {exc.strerror or exc}", path=os.fspath(path)) from None
    positions, system_time = [], []
    try:
        while True:
            message = connection.recv_match(type=["GLOBAL_POSITION_INT", "SYSTEM_TIME"])
            if message is None:
                break
            if message.get_type() == "GLOBAL_POSITION_INT":
                positions.append(
                    (message._timestamp, message.time_boot_ms, message.lat, message.lon, message.alt,
                     message.vx, message.vy, message.vz)
                )  # fmt: skip
            elif message.time_unix_usec > 0:
                system_time.append(message.time_unix_usec * 1e-6 - message.time_boot_ms * 1e-3)
    finally:
        connection.close()
    if not positions:
        raise InputError("no position messages: the log has no GLOBAL_POSITION_INT", path=os.fspath(path),
                         column="GLOBAL_POSITION_INT")  # fmt: skip
    table = np.array(positions, float)
    if system_time:
        time_s, clock = table[:, 1] * 1e-3 + float(np.median(system_time)), "SYSTEM_TIME"
    else:
        time_s, clock = table[:, 0], "tlog timestamps"
    # Keep one fix per time, in time order (telemetry links repeat messages).
    time_s, first = np.unique(time_s, return_index=True)
    table = table[first]
    if len(time_s) < 2:
        raise InputError("only one position fix: cannot interpolate", path=os.fspath(path),
                         column="GLOBAL_POSITION_INT")  # fmt: skip
    return FlightTrack(
        path=path,
        time_utc_s=time_s,
        lat_deg=table[:, 2] * 1e-7,
        lon_deg=table[:, 3] * 1e-7,
        alt_m=table[:, 4] * 1e-3,
        # NED cm/s -> ENU m/s
        velocity_enu_mps=np.column_stack([table[:, 6], table[:, 5], -table[:, 7]]) * 1e-2,
        clock=clock,
    )


def _read_ulog(path: Path) -> FlightTrack:
    from pyulog import ULog

    names = ["vehicle_global_position", "vehicle_local_position", "sensor_gps", "vehicle_gps_position"]
    try:
        log = ULog(os.fspath(path), names)
    except (OSError, ValueError, IndexError, TypeError) as exc:  # pyulog's errors on a file that is not ULog
        raise InputError(f"not readable as ULog: {exc}", path=os.fspath(path)) from None
    topics = {}
    for dataset in log.data_list:
        if dataset.multi_id == 0:
            topics[dataset.name] = dataset.data
    shown = os.fspath(path)
    position = topics.get("vehicle_global_position")
    if position is None or not len(position["timestamp"]):
        raise InputError("no position messages: the log has no vehicle_global_position", path=shown,
                         column="vehicle_global_position")  # fmt: skip
    local = topics.get("vehicle_local_position")
    if local is None or not len(local["timestamp"]):
        raise InputError("no velocity messages: the log has no vehicle_local_position", path=shown,
                         column="vehicle_local_position")  # fmt: skip
    gps_name = "sensor_gps" if "sensor_gps" in topics else "vehicle_gps_position"
    gps = topics.get(gps_name)
    if gps is None or "time_utc_usec" not in gps or not np.any(gps["time_utc_usec"] > 0):
        raise InputError("no GPS time: the log has no sensor_gps.time_utc_usec", path=shown,
                         column="sensor_gps.time_utc_usec")  # fmt: skip
    with_time = gps["time_utc_usec"] > 0
    offset_s = float(np.median(gps["time_utc_usec"][with_time].astype(float) - gps["timestamp"][with_time])) * 1e-6
    boot_s = position["timestamp"].astype(float) * 1e-6
    time_s, first = np.unique(boot_s + offset_s, return_index=True)
    if len(time_s) < 2:
        raise InputError("only one position fix: cannot interpolate", path=shown, column="vehicle_global_position")
    local_s = local["timestamp"].astype(float) * 1e-6
    north, east, down = (np.interp(boot_s[first], local_s, local[k].astype(float)) for k in ("vx", "vy", "vz"))
    return FlightTrack(
        path=path,
        time_utc_s=time_s,
        lat_deg=position["lat"][first].astype(float),
        lon_deg=position["lon"][first].astype(float),
        alt_m=position["alt"][first].astype(float),
        velocity_enu_mps=np.column_stack([east, north, -down]),
        clock=f"GPS time ({gps_name}.time_utc_usec)",
    )
