"""Flight logs: MAVLink tlog clocks and units, PX4 ULog and ArduPilot DataFlash (minimal files written here from
their format specifications)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from sdftrack.io.errors import InputError
from sdftrack.io.flightlog import read_flight_log, utc_from_gps_time
from sdftrack.simulate.sigmf_writer import write_flight_tlog

UTC0 = 1_767_225_600.0  # 2026-01-01T00:00:00Z


def write_ulog(path, boot_s, lat, lon, alt, velocity_ned, utc_offset_s=None):
    """A ULog file (version 1) with vehicle_global_position, vehicle_local_position and sensor_gps."""
    formats = {
        "vehicle_global_position": ("uint64_t timestamp;double lat;double lon;float alt;", "<Qddf"),
        "vehicle_local_position": ("uint64_t timestamp;float vx;float vy;float vz;", "<Qfff"),
        "sensor_gps": ("uint64_t timestamp;uint64_t time_utc_usec;", "<QQ"),
    }

    def message(kind: str, payload: bytes) -> bytes:
        return struct.pack("<HB", len(payload), ord(kind)) + payload

    out = bytearray(b"\x55\x4c\x6f\x67\x01\x12\x35" + bytes([1]) + struct.pack("<Q", 0))
    out += message("B", bytes(16) + struct.pack("<QQQ", 0, 0, 0))
    for name, (fields, _) in formats.items():
        out += message("F", f"{name}:{fields}".encode())
    for msg_id, name in enumerate(formats):
        out += message("A", struct.pack("<BH", 0, msg_id) + name.encode())
    for k, t in enumerate(boot_s):
        stamp = round(t * 1e6)
        out += message("D", struct.pack("<H", 0) + struct.pack("<Qddf", stamp, lat[k], lon[k], alt[k]))
        out += message("D", struct.pack("<H", 1) + struct.pack("<Qfff", stamp + 1000, *velocity_ned[k]))
        if utc_offset_s is not None:
            out += message("D", struct.pack("<H", 2) + struct.pack("<QQ", stamp, round((t + utc_offset_s) * 1e6)))
    path.write_bytes(bytes(out))


def test_ulog_positions_velocities_and_gps_time(tmp_path):
    boot_s = 100.0 + np.arange(20) * 0.2
    lat, lon, alt = 52.23 + 1e-5 * np.arange(20), np.full(20, 21.01), np.full(20, 400.0)
    velocity_ned = np.tile([3.0, 4.0, -0.5], (20, 1))
    path = tmp_path / "flight.ulg"
    write_ulog(path, boot_s, lat, lon, alt, velocity_ned, utc_offset_s=UTC0)
    flight = read_flight_log(path)
    assert flight.clock.startswith("GPS time")
    np.testing.assert_allclose(flight.time_utc_s, UTC0 + boot_s, atol=1e-6)
    np.testing.assert_allclose(flight.lat_deg, lat)
    np.testing.assert_allclose(flight.alt_m, alt)
    # NED (north 3, east 4, down -0.5) is ENU (4, 3, 0.5).
    np.testing.assert_allclose(flight.velocity_enu_mps, np.tile([4.0, 3.0, 0.5], (20, 1)), atol=1e-6)


def test_ulog_without_gps_time(tmp_path):
    path = tmp_path / "flight.ulg"
    write_ulog(path, [1.0, 2.0], [52.0, 52.0], [21.0, 21.0], [1.0, 1.0], np.zeros((2, 3)))
    with pytest.raises(InputError, match="no GPS time") as error:
        read_flight_log(path)
    assert error.value.column == "sensor_gps.time_utc_usec"


def test_tlog_units_and_the_system_time_clock(tmp_path):
    times = UTC0 + np.arange(5.0)
    velocity = np.array([[1.0, 2.0, 0.5]] * 5)
    path = tmp_path / "f.tlog"
    write_flight_tlog(path, times, np.full(5, 52.2), np.full(5, 21.0), np.full(5, 321.0), velocity, UTC0 - 60)
    flight = read_flight_log(path)
    assert flight.clock == "SYSTEM_TIME"
    np.testing.assert_allclose(flight.time_utc_s, times, atol=1e-3)
    np.testing.assert_allclose(flight.velocity_enu_mps, velocity)
    np.testing.assert_allclose(flight.alt_m, 321.0)
    lat, lon, alt, _ = flight.at(np.array([UTC0 + 1.5]))
    np.testing.assert_allclose([lat[0], lon[0], alt[0]], [52.2, 21.0, 321.0])


def test_tlog_velocity_below_one_cm_per_s_from_local_position_ned(tmp_path):
    # GLOBAL_POSITION_INT rounds velocity to whole cm/s; LOCAL_POSITION_NED's float m/s keeps the rest.
    times = UTC0 + np.arange(4.0)
    velocity = np.array([[1.234567, -2.345678, 0.0123456]] * 4)
    path = tmp_path / "f.tlog"
    write_flight_tlog(path, times, np.full(4, 52.2), np.full(4, 21.0), np.full(4, 321.0), velocity, UTC0 - 60)
    np.testing.assert_allclose(read_flight_log(path).velocity_enu_mps, velocity, rtol=1e-6)


def test_unknown_flight_log_format(tmp_path):
    path = tmp_path / "flight.log"
    path.write_bytes(b"\x00" * 10)
    with pytest.raises(InputError, match=r"expected a MAVLink \.tlog, an ArduPilot DataFlash \.bin or a PX4 \.ulg"):
        read_flight_log(path)


#: ArduPilot's GPS message (libraries/AP_GPS/LogStructure.h): DataFlash format characters and columns.
DATAFLASH_GPS = ("QBBIHBcLLeffffB", "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U")
DATAFLASH_STRUCT = {"Q": "Q", "B": "B", "I": "I", "H": "H", "c": "h", "L": "i", "e": "i", "f": "f"}


def write_dataflash(path, boot_s, gps_week, gps_ms, lat, lon, alt, speed, course_deg, down, instance=0, status=3):
    """A DataFlash log: the FMT of FMT, the FMT of GPS, then GPS messages (header 0xA3 0x95, type, payload).

    Scaled fields as DataFlash stores them: ``L`` int32 1e-7 deg, ``e`` int32 cm, ``c`` int16 x100.
    """
    fmt_columns = "Type,Length,Name,Format,Columns"
    gps_type, gps_struct = 130, "<" + "".join(DATAFLASH_STRUCT[c] for c in DATAFLASH_GPS[0])

    def fmt(message_type, length, name, formats, columns):
        return b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", message_type, length, name.encode(), formats.encode(),
                                              columns.encode())  # fmt: skip

    out = fmt(0x80, 89, "FMT", "BBnNZ", fmt_columns) + fmt(
        gps_type, 3 + struct.calcsize(gps_struct), "GPS", *DATAFLASH_GPS
    )
    for k, t in enumerate(boot_s):
        values = (
            round(t * 1e6),
            instance,
            status,
            int(gps_ms[k]),
            int(gps_week[k]),
            12,
            80,
            round(lat[k] * 1e7),
            round(lon[k] * 1e7),
            round(alt[k] * 100),
            speed[k],
            course_deg[k],
            down[k],
            0.0,
            1,
        )
        out += b"\xa3\x95" + bytes([gps_type]) + struct.pack(gps_struct, *values)
    path.write_bytes(out)


def test_gps_time_to_utc():
    # 2026-01-01T00:00:00Z is GPS week 2399, 4 days and 18 s into it (GPS - UTC = 18 s since 2017):
    # 2026-01-01 - 1980-01-06 = 16 797 days = 2399 weeks + 4 days.
    np.testing.assert_allclose(utc_from_gps_time(2399, (4 * 86400 + 18) * 1000.0), UTC0)
    # 2016-12-31T23:59:59Z, before the last leap second, was 17 s behind GPS time.
    before = 1_483_228_799.0
    week, seconds = divmod(before + 17 - 315_964_800.0, 604_800.0)
    np.testing.assert_allclose(utc_from_gps_time(week, seconds * 1000), before)


def test_dataflash_gps_positions_velocities_and_clock(tmp_path):
    boot_s = 30.0 + np.arange(25) * 0.2
    utc = UTC0 + 5.0 + np.arange(25) * 0.2
    week, seconds = np.divmod(utc + 18 - 315_964_800.0, 604_800.0)
    lat, lon, alt = 52.23 + 1e-5 * np.arange(25), np.full(25, 21.01), np.full(25, 412.5)
    # 5 m/s on course 36.87 deg (north 4, east 3), climbing 0.5 m/s (down -0.5).
    course = np.full(25, np.degrees(np.arctan2(3.0, 4.0)))
    path = tmp_path / "flight.bin"
    write_dataflash(path, boot_s, week, seconds * 1000, lat, lon, alt, np.full(25, 5.0), course, np.full(25, -0.5))
    flight = read_flight_log(path)
    assert flight.clock == "GPS time (GPS.GWk, GPS.GMS)"
    np.testing.assert_allclose(flight.time_utc_s, utc, atol=1e-3)
    np.testing.assert_allclose(flight.lat_deg, lat, atol=1e-7)
    np.testing.assert_allclose(flight.lon_deg, lon, atol=1e-7)
    np.testing.assert_allclose(flight.alt_m, alt, atol=0.01)
    np.testing.assert_allclose(flight.velocity_enu_mps, np.tile([3.0, 4.0, 0.5], (25, 1)), atol=1e-5)


@pytest.mark.parametrize("instance, status", [(1, 3), (0, 1)])
def test_dataflash_without_a_usable_gps_fix(tmp_path, instance, status):
    # Only a second receiver's fixes, or fixes without a 3D fix: no position for the first receiver.
    path = tmp_path / "flight.bin"
    write_dataflash(path, [1.0, 2.0], [2399, 2399], [1000, 2000], [52.0, 52.0], [21.0, 21.0], [1.0, 1.0],
                    [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], instance=instance, status=status)  # fmt: skip
    with pytest.raises(InputError, match="no position messages: the log has no GPS message with a 3D fix") as error:
        read_flight_log(path)
    assert error.value.column == "GPS" and error.value.path == str(path)


def test_dataflash_that_is_not_one(tmp_path):
    path = tmp_path / "flight.bin"
    path.write_bytes(b"\x00" * 100)
    with pytest.raises(InputError, match="no position messages") as error:
        read_flight_log(path)
    assert error.value.path == str(path)
