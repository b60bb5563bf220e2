"""Flight logs: MAVLink tlog clocks and units, PX4 ULog (a minimal ULog written here from its format spec)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from sdftrack.io.errors import InputError
from sdftrack.io.flightlog import read_flight_log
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


def test_unknown_flight_log_format(tmp_path):
    path = tmp_path / "flight.bin"
    path.write_bytes(b"\x00" * 10)
    with pytest.raises(InputError, match=r"expected a MAVLink \.tlog or a PX4 \.ulg"):
        read_flight_log(path)
