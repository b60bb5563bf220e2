"""UAV flight logs: position and velocity against UTC, read with pymavlink (.tlog, .bin) or pyulog (.ulg).

MAVLink telemetry logs (``.tlog``: each message prefixed by the ground station's
8-byte microsecond UTC timestamp):

- Position and velocity: ``GLOBAL_POSITION_INT`` (lat/lon in 1e-7 deg, ``alt`` in mm
  above mean sea level, ``vx, vy, vz`` in cm/s north-east-down), converted to
  degrees, metres and ENU m/s. The altitude is used as the log gives it (MSL; the
  geoid-ellipsoid separation is not applied). When the log also has
  ``LOCAL_POSITION_NED``, its velocity (``vx, vy, vz`` float m/s north-east-down, the
  same estimate without the whole-cm/s rounding) is used instead, interpolated to the
  ``GLOBAL_POSITION_INT`` boot times: at 900 MHz a 0.5 cm/s rounding is 0.015 Hz of
  Doppler, and the round trip of docs/real-data.md showed the trackers sensitive to it.
- Clock: the autopilot's boot time ``time_boot_ms`` is mapped to UTC with the
  ``SYSTEM_TIME`` messages (``time_unix_usec`` against ``time_boot_ms``, the median
  offset over the log) when the log has any with a set UTC time; else each
  message's tlog timestamp (the ground station's clock when it arrived) is used.

ArduPilot DataFlash logs (``.bin``, read by pymavlink's ``DFReader``):

- Position and velocity: the ``GPS`` message of the first receiver (instance ``I``
  0, fix ``Status`` 3 or better): ``Lat, Lng`` [deg], ``Alt`` [m MSL], the ground
  speed ``Spd`` [m/s] along the course ``GCrs`` [deg from north] and ``VZ`` [m/s,
  down]: north ``Spd cos GCrs``, east ``Spd sin GCrs``. (The EKF's ``POS`` and
  ``XKF1`` are smoother but come later in a log's life and differ between EKF
  versions; the GPS fixes are what the receiver measured.)
- Clock: the autopilot's boot time ``TimeUS`` is mapped to UTC with the GPS time
  of the same messages, week ``GWk`` and milliseconds of the week ``GMS`` (GPS time
  from 1980-01-06, minus the leap seconds GPS - UTC of that date), the median
  offset over the fixes.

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

__all__ = ["FlightTrack", "read_flight_log", "utc_from_gps_time"]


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
    if path.suffix.lower() == ".bin":
        return _read_dataflash(path)
    raise InputError(f"unsupported flight log {path.suffix!r}: expected a MAVLink .tlog, an ArduPilot DataFlash "
                     ".bin or a PX4 .ulg",
                     path=os.fspath(path))  # fmt: skip


def _read_tlog(path: Path) -> FlightTrack:
    from pymavlink import mavutil

    try:
        connection = mavutil.mavlink_connection(os.fspath(path), dialect="common", robust_parsing=True)
    except OSError as exc:
        raise InputError(f"cannot read the file: {exc.strerror or exc}", path=os.fspath(path)) from None
    positions, system_time, local = [], [], []
    try:
        while True:
            message = connection.recv_match(type=["GLOBAL_POSITION_INT", "SYSTEM_TIME", "LOCAL_POSITION_NED"])
            if message is None:
                break
            if message.get_type() == "LOCAL_POSITION_NED":
                local.append((message.time_boot_ms, message.vx, message.vy, message.vz))
            elif message.get_type() == "GLOBAL_POSITION_INT":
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
    # NED cm/s -> ENU m/s
    velocity_enu = np.column_stack([table[:, 6], table[:, 5], -table[:, 7]]) * 1e-2
    if len(local) >= 2:
        boot_ms, first_local = np.unique(np.array(local, float)[:, 0], return_index=True)
        ned = np.array(local, float)[first_local, 1:]
        if len(boot_ms) >= 2:
            north, east, down = (np.interp(table[:, 1], boot_ms, ned[:, i]) for i in range(3))
            velocity_enu = np.column_stack([east, north, -down])
    return FlightTrack(
        path=path,
        time_utc_s=time_s,
        lat_deg=table[:, 2] * 1e-7,
        lon_deg=table[:, 3] * 1e-7,
        alt_m=table[:, 4] * 1e-3,
        velocity_enu_mps=velocity_enu,
        clock=clock,
    )


#: POSIX time of the GPS epoch, 1980-01-06T00:00:00Z [s].
GPS_EPOCH_POSIX_S = 315964800.0
#: GPS - UTC [s] from each date on (POSIX time of the date [s], leap seconds [s]), IERS Bulletin C.
GPS_LEAP_SECONDS = (
    (362793600.0, 1), (394329600.0, 2), (425865600.0, 3), (489024000.0, 4), (567993600.0, 5),
    (631152000.0, 6), (662688000.0, 7), (709948800.0, 8), (741484800.0, 9), (773020800.0, 10),
    (820454400.0, 11), (867715200.0, 12), (915148800.0, 13), (1136073600.0, 14), (1230768000.0, 15),
    (1341100800.0, 16), (1435708800.0, 17), (1483228800.0, 18),
)  # fmt: skip
#: GPS fix status from which a DataFlash GPS message has a position and a time (3: 3D fix).
DATAFLASH_MIN_FIX_STATUS = 3


def utc_from_gps_time(week: NDArray, milliseconds: NDArray) -> NDArray[np.float64]:
    """POSIX time [s] of GPS week and milliseconds of the week (leap seconds removed)."""
    gps_s = GPS_EPOCH_POSIX_S + np.asarray(week, float) * 604800.0 + np.asarray(milliseconds, float) * 1e-3
    dates = np.array([d for d, _ in GPS_LEAP_SECONDS])
    leaps = np.array([0, *(n for _, n in GPS_LEAP_SECONDS)], float)
    # The table is of UTC dates; GPS time runs ahead by at most 18 s, so compare GPS - leap with the date.
    first_guess = leaps[np.searchsorted(dates, gps_s, side="right")]
    return gps_s - leaps[np.searchsorted(dates, gps_s - first_guess, side="right")]


def _read_dataflash(path: Path) -> FlightTrack:
    from pymavlink import mavutil

    shown = os.fspath(path)
    try:
        connection = mavutil.mavlink_connection(shown)
    except (OSError, ValueError) as exc:  # ValueError: mmap of an empty file
        raise InputError(f"cannot read the file as a DataFlash log: {exc}", path=shown) from None
    fixes = []
    try:
        while True:
            message = connection.recv_match(type="GPS")
            if message is None:
                break
            fields = message.get_fieldnames()
            if not {"TimeUS", "GWk", "GMS", "Lat", "Lng", "Alt", "Spd", "GCrs", "VZ", "Status"} <= set(fields):
                continue
            if ("I" in fields and message.I != 0) or message.Status < DATAFLASH_MIN_FIX_STATUS:
                continue
            fixes.append(
                (message.TimeUS, message.GWk, message.GMS, message.Lat, message.Lng, message.Alt,
                 message.Spd, message.GCrs, message.VZ)
            )  # fmt: skip
    finally:
        connection.close()
    if not fixes:
        raise InputError("no position messages: the log has no GPS message with a 3D fix (TimeUS, GWk, GMS, Lat, "
                         "Lng, Alt, Spd, GCrs, VZ)", path=shown, column="GPS")  # fmt: skip
    table = np.array(fixes, float)
    boot_s = table[:, 0] * 1e-6
    offset_s = float(np.median(utc_from_gps_time(table[:, 1], table[:, 2]) - boot_s))
    time_s, first = np.unique(boot_s + offset_s, return_index=True)
    table = table[first]
    if len(time_s) < 2:
        raise InputError("only one position fix: cannot interpolate", path=shown, column="GPS")
    course = np.radians(table[:, 7])
    return FlightTrack(
        path=path,
        time_utc_s=time_s,
        lat_deg=table[:, 3],
        lon_deg=table[:, 4],
        alt_m=table[:, 5],
        velocity_enu_mps=np.column_stack([table[:, 6] * np.sin(course), table[:, 6] * np.cos(course), -table[:, 8]]),
        clock="GPS time (GPS.GWk, GPS.GMS)",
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
