"""Tests of the I/O layer: measurement logs, truth and estimates CSVs, geodetic frames, atomic writes."""

from __future__ import annotations

import io
import pickle
from dataclasses import replace

import numpy as np
import pytest

from sdftrack.io import log as log_module
from sdftrack.io.atomic import atomic_open, atomic_write_text
from sdftrack.io.errors import InputError
from sdftrack.io.estimates import read_estimates, write_estimates
from sdftrack.io.geodetic import enu_from_geodetic, geodetic_from_enu, parse_origin
from sdftrack.io.log import MeasurementLog, read_measurements, read_truth, write_measurements, write_truth
from sdftrack.io.paths import check_distinct, check_output_file, check_output_folder, safe_name
from sdftrack.io.plausibility import MAX_UAV_SPEED_MPS
from sdftrack.types import MeasurementSet, Track

ORIGIN = (47.3769, 8.5417, 408.0)  # Zurich, metres above the ellipsoid

ENU_HEADER = "time_s,uav,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,doppler_hz,power_dbm,doppler_sigma_hz"


def make_flight(n_epochs: int = 20, uav_ids: tuple[str, ...] = ("U1", "U2", "U3"), seed: int = 0) -> MeasurementSet:
    """Several UAVs flying a few km around the origin, interleaved in time order."""
    rng = np.random.default_rng(seed)
    n = n_epochs * len(uav_ids)
    time_s = np.repeat(np.arange(n_epochs) * 0.5, len(uav_ids))
    power_dbm = rng.normal(-80.0, 5.0, n)
    power_dbm[::4] = np.nan
    doppler_sigma_hz = np.full(n, 1.5)
    doppler_sigma_hz[1::3] = np.nan
    position_m = rng.uniform(-3000.0, 3000.0, (n, 3))
    position_m[:, 2] = rng.uniform(50.0, 300.0, n)
    return MeasurementSet(
        time_s=time_s,
        uav=np.array(list(uav_ids) * n_epochs),
        position_m=position_m,
        velocity_mps=rng.normal(0.0, 15.0, (n, 3)),
        doppler_hz=rng.normal(0.0, 40.0, n),
        power_dbm=power_dbm,
        doppler_sigma_hz=doppler_sigma_hz,
    )


def assert_same_measurements(actual: MeasurementSet, expected: MeasurementSet, position_tolerance_m: float) -> None:
    assert list(actual.uav) == list(expected.uav)
    np.testing.assert_array_equal(actual.time_s, expected.time_s)
    np.testing.assert_allclose(actual.position_m, expected.position_m, rtol=0, atol=position_tolerance_m)
    np.testing.assert_array_equal(actual.velocity_mps, expected.velocity_mps)
    np.testing.assert_array_equal(actual.doppler_hz, expected.doppler_hz)
    np.testing.assert_array_equal(actual.power_dbm, expected.power_dbm)  # NaN == NaN here
    np.testing.assert_array_equal(actual.doppler_sigma_hz, expected.doppler_sigma_hz)
    np.testing.assert_array_equal(actual.propagation_cue, expected.propagation_cue)


def write_text(tmp_path, text: str, name: str = "log.csv") -> str:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


# --------------------------------------------------------------------------------------------
# Measurement logs: round trips and frames
# --------------------------------------------------------------------------------------------


def test_enu_round_trip_is_exact(tmp_path):
    flight = make_flight()
    path = tmp_path / "log.csv"
    write_measurements(path, flight)
    log = read_measurements(path)
    assert isinstance(log, MeasurementLog)
    assert log.origin is None
    assert log.path == str(path)
    assert path.read_text().splitlines()[0] == ENU_HEADER + ",propagation_cue"
    assert_same_measurements(log.measurements, flight, position_tolerance_m=0.0)


def test_geodetic_round_trip_below_one_millimetre(tmp_path):
    flight = make_flight()
    path = tmp_path / "log.csv"
    write_measurements(path, flight, origin=ORIGIN)
    header = path.read_text().splitlines()[0]
    assert header == ENU_HEADER.replace("x_m,y_m,z_m", "lat_deg,lon_deg,alt_m") + ",propagation_cue"
    log = read_measurements(path, origin=ORIGIN)
    assert log.origin == ORIGIN
    assert_same_measurements(log.measurements, flight, position_tolerance_m=1e-3)


def test_geodetic_and_enu_versions_of_one_flight_agree(tmp_path):
    flight = make_flight()
    # Build the geodetic log independently of write_measurements, straight from pymap3d's output.
    lat, lon, alt = (v.tolist() for v in geodetic_from_enu(flight.position_m, ORIGIN))
    time_s, uav, doppler_hz = flight.time_s.tolist(), flight.uav.tolist(), flight.doppler_hz.tolist()
    rows = ["time_s,uav,lat_deg,lon_deg,alt_m,vx_mps,vy_mps,vz_mps,doppler_hz"]
    for i in range(len(flight)):
        velocity = ",".join(repr(v) for v in flight.velocity_mps[i].tolist())
        rows.append(f"{time_s[i]!r},{uav[i]},{lat[i]!r},{lon[i]!r},{alt[i]!r},{velocity},{doppler_hz[i]!r}")
    geodetic_path = write_text(tmp_path, "\n".join(rows) + "\n", "geodetic.csv")
    enu_path = tmp_path / "enu.csv"
    write_measurements(enu_path, flight)

    from_geodetic = read_measurements(geodetic_path, origin=ORIGIN).measurements
    from_enu = read_measurements(enu_path).measurements
    np.testing.assert_allclose(from_geodetic.position_m, from_enu.position_m, rtol=0, atol=1e-3)
    assert np.isnan(from_geodetic.power_dbm).all()  # optional columns absent


def test_first_row_is_the_default_origin(tmp_path):
    flight = make_flight()
    path = tmp_path / "log.csv"
    write_measurements(path, flight, origin=ORIGIN)

    default = read_measurements(path)
    first_lat, first_lon, first_alt = (v[0] for v in geodetic_from_enu(flight.position_m[:1], ORIGIN))
    # Under the first row at altitude 0: the UAVs keep their height above the emitter plane (not at z = 0).
    np.testing.assert_allclose(default.origin, (first_lat, first_lon, 0.0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(default.measurements.position_m[0], [0.0, 0.0, first_alt], atol=1e-6)

    explicit = read_measurements(path, origin=ORIGIN)
    assert explicit.origin == ORIGIN
    # Both frames describe the same points: converting one frame's positions into the other agrees.
    lat, lon, alt = geodetic_from_enu(default.measurements.position_m, default.origin)
    np.testing.assert_allclose(
        enu_from_geodetic(lat, lon, alt, ORIGIN), explicit.measurements.position_m, rtol=0, atol=1e-3
    )
    # The two frames differ (the first row is not at ORIGIN), so the default really is the first row.
    assert np.abs(default.measurements.position_m - explicit.measurements.position_m).max() > 1.0


def test_explicit_origin_is_not_used_for_an_enu_log(tmp_path):
    flight = make_flight(n_epochs=2)
    path = tmp_path / "log.csv"
    write_measurements(path, flight)
    log = read_measurements(path, origin=ORIGIN)
    assert log.origin is None
    np.testing.assert_array_equal(log.measurements.position_m, flight.position_m)


def test_comments_blank_lines_and_unknown_columns_are_ignored(tmp_path):
    text = (
        "# generated by a test\n"
        "\n"
        "snr_db,time_s,uav,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,doppler_hz,note\n"
        "# a comment between rows\n"
        "12.5,0.0,U1,1,2,3,4,5,6,7.5,hello\n"
        "   # an indented comment\n"
        "\n"
        "13.0,0.5,U1,1,2,3,4,5,6,8.5,\n"
    )
    log = read_measurements(write_text(tmp_path, text))
    measurements = log.measurements
    assert len(measurements) == 2
    np.testing.assert_array_equal(measurements.time_s, [0.0, 0.5])
    np.testing.assert_array_equal(measurements.position_m, [[1, 2, 3], [1, 2, 3]])
    np.testing.assert_array_equal(measurements.velocity_mps, [[4, 5, 6], [4, 5, 6]])
    np.testing.assert_array_equal(measurements.doppler_hz, [7.5, 8.5])


def test_optional_columns_missing_or_empty_read_as_nan(tmp_path):
    text = (
        "time_s,uav,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,doppler_hz,power_dbm\n"
        "0.0,U1,0,0,0,0,0,0,1.0,-70\n"
        "1.0,U1,0,0,0,0,0,0,1.0,\n"
        "2.0,U1,0,0,0,0,0,0,1.0,  \n"
    )
    measurements = read_measurements(write_text(tmp_path, text)).measurements
    np.testing.assert_array_equal(measurements.power_dbm, [-70.0, np.nan, np.nan])
    assert np.isnan(measurements.doppler_sigma_hz).all()
    assert (measurements.propagation_cue == -1).all()


def test_rows_out_of_order_across_uavs_are_accepted_in_file_order(tmp_path):
    text = (
        "time_s,uav,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,doppler_hz\n"
        "5.0,U2,0,0,0,0,0,0,1\n"
        "1.0,U1,0,0,0,0,0,0,2\n"
        "6.0,U2,0,0,0,0,0,0,3\n"
        "2.0,U1,0,0,0,0,0,0,4\n"
        "2.0,U3,0,0,0,0,0,0,5\n"
    )
    measurements = read_measurements(write_text(tmp_path, text)).measurements
    np.testing.assert_array_equal(measurements.time_s, [5.0, 1.0, 6.0, 2.0, 2.0])
    assert list(measurements.uav) == ["U2", "U1", "U2", "U1", "U3"]
    np.testing.assert_array_equal(measurements.doppler_hz, [1, 2, 3, 4, 5])


def test_quoted_fields_and_crlf_line_endings(tmp_path):
    text = (
        "time_s,uav,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,doppler_hz\r\n"
        '0.0,"U1, north",0,0,0,0,0,0,1\r\n'
        '"1.0", U2 ,0,0,0,0,0,0,2\r\n'
    )
    measurements = read_measurements(write_text(tmp_path, text)).measurements
    assert list(measurements.uav) == ["U1, north", "U2"]
    np.testing.assert_array_equal(measurements.time_s, [0.0, 1.0])


def test_uav_id_that_needs_quoting_round_trips(tmp_path):
    flight = make_flight(n_epochs=3, uav_ids=('U"1', "U,2"))
    path = tmp_path / "log.csv"
    write_measurements(path, flight)
    assert_same_measurements(read_measurements(path).measurements, flight, position_tolerance_m=0.0)


def test_write_measurements_refuses_non_finite_required_values_and_writes_nothing(tmp_path):
    flight = make_flight(n_epochs=2)
    doppler_hz = flight.doppler_hz.copy()
    doppler_hz[1] = np.nan
    bad = MeasurementSet(**{**flight.__dict__, "doppler_hz": doppler_hz})
    path = tmp_path / "log.csv"
    with pytest.raises(ValueError, match="doppler_hz"):
        write_measurements(path, bad)
    assert list(tmp_path.iterdir()) == []


def test_reading_many_rows_keeps_every_row_in_order(tmp_path):
    flight = make_flight(n_epochs=4000, uav_ids=("U1", "U2", "U3", "U4", "U5"))  # 20k rows
    path = tmp_path / "log.csv"
    write_measurements(path, flight)
    log = read_measurements(path)
    assert len(log.measurements) == 20_000
    np.testing.assert_allclose(log.measurements.doppler_hz, flight.doppler_hz, rtol=0, atol=1e-9)


# --------------------------------------------------------------------------------------------
# Measurement logs: bad input
# --------------------------------------------------------------------------------------------

GOOD_ROWS = [
    "0.0,U1,0,0,100,1,0,0,10.0,-70,1.0",
    "0.0,U2,50,0,100,0,1,0,11.0,-71,1.0",
    "1.0,U1,1,0,100,1,0,0,10.5,-70,1.0",
    "1.0,U2,50,1,100,0,1,0,11.5,-71,1.0",
]


def log_text(rows: list[str], header: str = ENU_HEADER, comment: bool = True) -> str:
    """Line 1 a comment (if asked), then the header, then the rows."""
    lines = (["# sdftrack test log"] if comment else []) + [header, *rows]
    return "\n".join(lines) + "\n"


def replace_field(row: str, position: int, value: str) -> str:
    fields = row.split(",")
    fields[position] = value
    return ",".join(fields)


# Each case: (file text, expected line, expected column, a fragment of the message).
# With the comment on line 1 and the header on line 2, GOOD_ROWS[i] is on line i + 3.
BAD_INPUTS = {
    "non-numeric value after a comment": (
        log_text([*GOOD_ROWS[:2], replace_field(GOOD_ROWS[2], 8, "abc"), GOOD_ROWS[3]]),
        5,
        "doppler_hz",
        "expected a finite number, got 'abc'",
    ),
    "infinite value": (
        log_text([*GOOD_ROWS[:3], replace_field(GOOD_ROWS[3], 2, "inf")]),
        6,
        "x_m",
        "got 'inf'",
    ),
    "nan value in a required column": (
        log_text([replace_field(GOOD_ROWS[0], 6, "nan"), *GOOD_ROWS[1:]]),
        3,
        "vy_mps",
        "got 'nan'",
    ),
    "empty required field": (
        log_text([GOOD_ROWS[0], replace_field(GOOD_ROWS[1], 0, ""), *GOOD_ROWS[2:]]),
        4,
        "time_s",
        "got an empty field",
    ),
    "non-numeric optional value": (
        log_text([GOOD_ROWS[0], replace_field(GOOD_ROWS[1], 9, "weak"), *GOOD_ROWS[2:]]),
        4,
        "power_dbm",
        "or an empty field, got 'weak'",
    ),
    "infinite optional value": (
        log_text([GOOD_ROWS[0], replace_field(GOOD_ROWS[1], 10, "inf"), *GOOD_ROWS[2:]]),
        4,
        "doppler_sigma_hz",
        "got 'inf'",
    ),
    "empty uav id": (
        log_text([*GOOD_ROWS[:2], replace_field(GOOD_ROWS[2], 1, " "), GOOD_ROWS[3]]),
        5,
        "uav",
        "empty field",
    ),
    "time going backwards within one uav": (
        log_text([*GOOD_ROWS[:3], "-0.5,U2,50,1,100,0,1,0,11.5,-71,1.0"]),
        6,
        "time_s",
        "time goes backwards for uav 'U2': -0.5 s after 0.0 s on line 4",
    ),
    "duplicate time within one uav": (
        log_text([*GOOD_ROWS, "1.0,U1,2,0,100,1,0,0,10.7,-70,1.0"]),
        7,
        "time_s",
        "duplicate time 1.0 s for uav 'U1' (same as line 5)",
    ),
    "too few fields": (
        log_text([GOOD_ROWS[0], GOOD_ROWS[1].rsplit(",", 1)[0], *GOOD_ROWS[2:]]),
        4,
        None,
        "expected 11 fields as in the header, got 10",
    ),
    "too many fields": (
        log_text([*GOOD_ROWS[:3], GOOD_ROWS[3] + ",9"]),
        6,
        None,
        "got 12",
    ),
    "wrong field count in a quoted file": (
        log_text([GOOD_ROWS[0], '1.0,"U1",0,0', *GOOD_ROWS[2:]]),
        4,
        None,
        "got 4",
    ),
    "quoted field spanning lines": (
        log_text([GOOD_ROWS[0], '0.0,"U2,50,0,100,0,1,0,11.0,-71,1.0', *GOOD_ROWS[2:]]),
        4,
        None,
        "cannot span lines",
    ),
    "missing required column": (
        log_text(
            [row.rsplit(",", 3)[0] + "," + row.rsplit(",", 2)[1] for row in GOOD_ROWS],
            header=ENU_HEADER.replace("doppler_hz,", ""),
        ),
        2,
        "doppler_hz",
        "missing required column doppler_hz",
    ),
    "partial position columns": (
        log_text([], header="time_s,uav,x_m,y_m,vx_mps,vy_mps,vz_mps,doppler_hz"),
        2,
        "z_m",
        "missing required column z_m",
    ),
    "both coordinate systems": (
        log_text([row + ",47,8,400" for row in GOOD_ROWS], header=ENU_HEADER + ",lat_deg,lon_deg,alt_m"),
        2,
        None,
        "both ENU",
    ),
    "neither coordinate system": (
        log_text(["0.0,U1,1,0,0,10.0"], header="time_s,uav,vx_mps,vy_mps,vz_mps,doppler_hz"),
        2,
        None,
        "no position columns",
    ),
    "duplicate column": (
        log_text(GOOD_ROWS, header=ENU_HEADER.replace("power_dbm", "doppler_hz")),
        2,
        "doppler_hz",
        "more than once",
    ),
    "latitude out of range": (
        log_text(
            ["0.0,U1,47.1,8.5,400,0,0,0,1", "0.0,U2,91.0,8.5,400,0,0,0,1"],
            header="time_s,uav,lat_deg,lon_deg,alt_m,vx_mps,vy_mps,vz_mps,doppler_hz",
        ),
        4,
        "lat_deg",
        "expected a latitude in [-90, 90] degrees, got '91.0'",
    ),
    "bad geodetic value": (
        log_text(
            ["0.0,U1,47.1,8.5,400,0,0,0,1", "0.0,U2,47.1,east,400,0,0,0,1"],
            header="time_s,uav,lat_deg,lon_deg,alt_m,vx_mps,vy_mps,vz_mps,doppler_hz",
        ),
        4,
        "lon_deg",
        "got 'east'",
    ),
    "header only": (log_text([]), None, None, "no data rows"),
    "empty file": ("", None, None, "empty file"),
    "comments only": ("# nothing here\n\n# still nothing\n", None, None, "empty file"),
    # Several problems: the one on the earliest line wins, whatever its kind.
    "earliest of several problems (bad value before a short row)": (
        log_text([GOOD_ROWS[0], replace_field(GOOD_ROWS[1], 3, "x"), GOOD_ROWS[2][:10], GOOD_ROWS[3]]),
        4,
        "y_m",
        "got 'x'",
    ),
    "earliest of several problems (time order before a bad value)": (
        log_text([*GOOD_ROWS[:2], "-1.0,U1,1,0,100,1,0,0,10.5,-70,1.0", replace_field(GOOD_ROWS[3], 4, "?")]),
        5,
        "time_s",
        "goes backwards",
    ),
    "earliest of several problems (leftmost column on one line)": (
        log_text([GOOD_ROWS[0], replace_field(replace_field(GOOD_ROWS[1], 8, "a"), 5, "b"), *GOOD_ROWS[2:]]),
        4,
        "vx_mps",
        "got 'b'",
    ),
}


@pytest.mark.parametrize("text, line, column, message", list(BAD_INPUTS.values()), ids=list(BAD_INPUTS))
def test_bad_input_raises_input_error_at_the_right_place(tmp_path, text, line, column, message):
    path = write_text(tmp_path, text)
    with pytest.raises(InputError) as caught:
        read_measurements(path)
    error = caught.value
    assert error.path == path
    assert error.line == line
    assert error.column == column
    assert message in error.message
    assert str(error).startswith(path)
    assert "\n" not in str(error)


@pytest.mark.parametrize("chunk_bytes", [1, 45, 97])
@pytest.mark.parametrize("text, line, column, message", list(BAD_INPUTS.values()), ids=list(BAD_INPUTS))
def test_bad_input_read_in_slices_is_reported_at_the_same_place(
    tmp_path, monkeypatch, chunk_bytes, text, line, column, message
):
    # A long log is read a slice of rows at a time: the problem reported must not depend on the slices.
    monkeypatch.setattr(log_module, "LOG_CHUNK_BYTES", chunk_bytes)
    path = write_text(tmp_path, text)
    with pytest.raises(InputError) as caught:
        read_measurements(path)
    assert (caught.value.line, caught.value.column) == (line, column)
    assert message in caught.value.message


@pytest.mark.parametrize("ending", ["\n", "\r\n", "\r"])
@pytest.mark.parametrize("chunk_bytes", [1, 60, 1000])
def test_a_log_read_in_slices_is_the_log_read_whole(tmp_path, monkeypatch, ending, chunk_bytes):
    flight = make_flight(n_epochs=30)
    path = tmp_path / "log.csv"
    write_measurements(path, flight)
    lines = path.read_text().splitlines()
    # Comments, blank lines and a quoted id between the rows; then the line endings replaced.
    lines[5:5] = ["# a comment", "", "   "]
    lines[9] = lines[9].replace(",U2,", ',"U2",')
    path.write_text(ending.join(lines) + ending, newline="")
    whole = read_measurements(path)
    monkeypatch.setattr(log_module, "LOG_CHUNK_BYTES", chunk_bytes)
    sliced = read_measurements(path)
    assert_same_measurements(sliced.measurements, whole.measurements, position_tolerance_m=0.0)
    assert_same_measurements(whole.measurements, flight, position_tolerance_m=0.0)
    assert sliced.warnings == whole.warnings


def test_missing_file_raises_input_error(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_measurements(tmp_path / "absent.csv")


def test_non_utf8_file_raises_input_error(tmp_path):
    path = tmp_path / "log.csv"
    path.write_bytes((ENU_HEADER + "\n0.0,U\xe9,0,0,0,0,0,0,1,,\n").encode("latin-1"))
    with pytest.raises(InputError, match="UTF-8") as caught:
        read_measurements(path)
    assert caught.value.line == 2


def test_input_error_message_format_and_pickling():
    error = InputError("expected a finite number, got 'abc'", path="log.csv", line=7, column="doppler_hz")
    assert str(error) == "log.csv, line 7, column doppler_hz: expected a finite number, got 'abc'"
    assert str(InputError("empty file: no header row", path="log.csv")) == "log.csv: empty file: no header row"
    assert str(InputError("bad", line=3)) == "line 3: bad"
    copy = pickle.loads(pickle.dumps(error))
    assert (copy.path, copy.line, copy.column, copy.message) == ("log.csv", 7, "doppler_hz", error.message)


def test_invalid_explicit_origin_raises_value_error(tmp_path):
    path = write_text(tmp_path, log_text(GOOD_ROWS))
    with pytest.raises(ValueError, match="latitude"):
        read_measurements(path, origin=(95.0, 0.0, 0.0))


# --------------------------------------------------------------------------------------------
# Truth files
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("origin", [None, ORIGIN])
def test_truth_round_trip(tmp_path, origin):
    rng = np.random.default_rng(3)
    time_s = np.arange(10) * 0.5
    position_m = rng.uniform(-2000, 2000, (10, 3))
    velocity_mps = rng.normal(0, 10, (10, 3))
    path = tmp_path / "truth.csv"
    write_truth(path, time_s, position_m, velocity_mps, origin=origin)
    header = path.read_text().splitlines()[0]
    expected_header = "time_s,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps" + (",lat_deg,lon_deg,alt_m" if origin else "")
    assert header == expected_header
    read_time_s, read_position_m, read_velocity_mps = read_truth(path)
    np.testing.assert_array_equal(read_time_s, time_s)
    np.testing.assert_array_equal(read_position_m, position_m)
    np.testing.assert_array_equal(read_velocity_mps, velocity_mps)
    if origin:
        lat, lon, alt = (
            np.array([float(row.split(",")[k]) for row in path.read_text().splitlines()[1:]]) for k in (7, 8, 9)
        )
        np.testing.assert_allclose(enu_from_geodetic(lat, lon, alt, origin), position_m, rtol=0, atol=1e-3)


def test_write_truth_checks_shapes(tmp_path):
    with pytest.raises(ValueError, match="shape"):
        write_truth(tmp_path / "truth.csv", np.arange(3.0), np.zeros((2, 3)), np.zeros((3, 3)))
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------------
# Geodetic helpers
# --------------------------------------------------------------------------------------------


def test_enu_geodetic_round_trip():
    enu_m = np.array([[0.0, 0.0, 0.0], [1000.0, -2500.0, 120.0], [-15000.0, 20000.0, 3000.0]])
    lat, lon, alt = geodetic_from_enu(enu_m, ORIGIN)
    np.testing.assert_allclose(lat[0], ORIGIN[0], atol=1e-12)
    np.testing.assert_allclose(alt[0], ORIGIN[2], atol=1e-6)
    np.testing.assert_allclose(enu_from_geodetic(lat, lon, alt, ORIGIN), enu_m, rtol=0, atol=1e-6)
    # Not a flat-earth shortcut: 20 km north drops ~31 m below the tangent plane.
    assert alt[2] - ORIGIN[2] - 3000.0 > 25.0


def test_parse_origin():
    assert parse_origin("47.3769, 8.5417, 408") == (47.3769, 8.5417, 408.0)
    assert parse_origin("-33.9,359.5,-10") == (-33.9, 359.5, -10.0)


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("47.3,8.5", "LAT,LON,ALT"),
        ("47.3,8.5,400,1", "4 comma-separated"),
        ("north,8.5,400", "LAT 'north'"),
        ("47.3,8.5,", "ALT ''"),
        ("91,8.5,400", "latitude"),
        ("-90.5,8.5,400", "latitude"),
        ("45,360,400", "longitude"),
        ("45,-180.5,400", "longitude"),
        ("45,8,inf", "finite"),
        ("nan,8,400", "finite"),
    ],
)
def test_parse_origin_rejects_bad_text(text, fragment):
    with pytest.raises(ValueError, match="origin") as caught:
        parse_origin(text)
    assert fragment in str(caught.value)


# --------------------------------------------------------------------------------------------
# Atomic writes
# --------------------------------------------------------------------------------------------


def test_atomic_write_that_raises_leaves_no_file(tmp_path):
    path = tmp_path / "out.csv"
    with pytest.raises(RuntimeError), atomic_open(path) as stream:
        stream.write("half of the output")
        raise RuntimeError("writer failed")
    assert list(tmp_path.iterdir()) == []  # neither the file nor a temporary


def test_atomic_write_that_raises_keeps_the_old_file(tmp_path):
    path = tmp_path / "out.csv"
    path.write_text("old\n")

    def failing_writer(stream):
        stream.write("new, but incomplete")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write_text(path, failing_writer)
    assert path.read_text() == "old\n"
    assert list(tmp_path.iterdir()) == [path]


def test_atomic_write_replaces_the_file(tmp_path):
    path = tmp_path / "out.txt"
    atomic_write_text(path, "first\n")
    atomic_write_text(path, lambda stream: stream.write("second\n"))
    assert path.read_text() == "second\n"
    assert list(tmp_path.iterdir()) == [path]
    assert path.stat().st_mode & 0o777 != 0o600  # not mkstemp's private mode


def test_failed_estimates_write_leaves_no_file(tmp_path):
    track = make_track("graph", [0.0, float("nan")])
    with pytest.raises(ValueError):
        write_estimates(tmp_path / "estimates.csv", [track])
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------------
# Estimates CSV
# --------------------------------------------------------------------------------------------

ESTIMATES_HEADER = "time_s,method,x_m,y_m,vx_mps,vy_mps,std_x_m,std_y_m"


def make_track(method: str, time_s: list[float], with_velocity: bool = True, with_covariance: bool = True) -> Track:
    k = len(time_s)
    state = np.column_stack([np.arange(k) * 10.0 + 1.0, np.arange(k) * -5.0 + 2.0, np.full(k, 3.0), np.full(k, -4.0)])
    if not with_velocity:
        state[:, 2:] = np.nan
    covariance = np.full((k, 4, 4), np.nan)
    if with_covariance:
        covariance[:, 0, 0], covariance[:, 1, 1] = 9.0, 16.0
    return Track(
        method=method,
        time_s=np.array(time_s, float),
        state=state,
        covariance=covariance,
        carrier_offset_hz=np.full(k, np.nan),
        carrier_offset_std_hz=np.full(k, np.nan),
    )


def test_estimates_csv_header_rows_and_empty_fields(tmp_path):
    tracks = {
        "ekf:U1": make_track("ekf:U1", [0.0, 1.0, 2.0]),
        "arithmetic": make_track("arithmetic", [1.0, 0.5], with_velocity=False, with_covariance=False),
    }
    path = tmp_path / "estimates.csv"
    write_estimates(path, tracks)
    lines = path.read_text().splitlines()
    assert lines[0] == ESTIMATES_HEADER
    assert lines[1:] == [
        "0.0,ekf:U1,1.0,2.0,3.0,-4.0,3.0,4.0",
        "0.5,arithmetic,11.0,-3.0,,,,",
        "1.0,ekf:U1,11.0,-3.0,3.0,-4.0,3.0,4.0",  # equal times: methods in the order given
        "1.0,arithmetic,1.0,2.0,,,,",
        "2.0,ekf:U1,21.0,-8.0,3.0,-4.0,3.0,4.0",
    ]


def test_estimates_method_order_follows_the_list_order(tmp_path):
    tracks = [make_track("graph", [0.0]), make_track("arithmetic", [0.0]), make_track("ekf:U2", [0.0])]
    stream = io.StringIO()
    write_estimates(None, tracks, stream=stream)
    assert [line.split(",")[1] for line in stream.getvalue().splitlines()[1:]] == ["graph", "arithmetic", "ekf:U2"]


def test_estimates_go_to_stdout_without_a_path(capsys):
    write_estimates(None, [make_track("graph", [0.0])])
    assert capsys.readouterr().out.splitlines()[0] == ESTIMATES_HEADER


def test_estimates_with_origin_have_lat_lon_of_the_enu_plane(tmp_path):
    path = tmp_path / "estimates.csv"
    write_estimates(path, [make_track("graph", [0.0, 1.0])], origin=ORIGIN)
    lines = path.read_text().splitlines()
    assert lines[0] == ESTIMATES_HEADER + ",lat_deg,lon_deg"
    fields = [line.split(",") for line in lines[1:]]
    xy = np.array([[float(f[2]), float(f[3])] for f in fields])
    lat, lon = (np.array([float(f[k]) for f in fields]) for k in (8, 9))
    expected_lat, expected_lon, _ = geodetic_from_enu(np.column_stack([xy, np.zeros(len(xy))]), ORIGIN)
    np.testing.assert_allclose(lat, expected_lat, rtol=0, atol=1e-12)
    np.testing.assert_allclose(lon, expected_lon, rtol=0, atol=1e-12)


def test_estimates_round_trip(tmp_path):
    tracks = [make_track("ekf:U1", [0.0, 1.0, 2.0]), make_track("arithmetic", [0.5, 1.0], with_velocity=False)]
    path = tmp_path / "estimates.csv"
    write_estimates(path, tracks, origin=ORIGIN)
    read = read_estimates(path)
    assert list(read) == ["ekf:U1", "arithmetic"]
    for track in tracks:
        copy = read[track.method]
        assert copy.method == track.method
        np.testing.assert_array_equal(copy.time_s, track.time_s)
        np.testing.assert_array_equal(copy.state, track.state)
        np.testing.assert_array_equal(copy.position_std_m, track.position_std_m)
        assert np.isnan(copy.covariance[:, 0, 1]).all()
        assert np.isnan(copy.covariance[:, 2, 2]).all()


def test_estimates_without_tracks_is_just_the_header(tmp_path):
    stream = io.StringIO()
    write_estimates(None, {}, stream=stream)
    assert stream.getvalue() == ESTIMATES_HEADER + "\n"


def test_read_estimates_reports_bad_values(tmp_path):
    path = write_text(tmp_path, ESTIMATES_HEADER + "\n0.0,graph,1,2,,,,\n# note\n1.0,graph,1,zz,,,,\n", "e.csv")
    with pytest.raises(InputError) as caught:
        read_estimates(path)
    assert (caught.value.line, caught.value.column) == (4, "y_m")


# --- output paths (sdftrack/io/paths.py) ---------------------------------------------------


@pytest.mark.parametrize(
    ("text", "name"),
    [("paper", "paper"), ("/tmp/x", "tmp-x"), ("../", "scenario"), ("..", "scenario"), ("a/../b", "a-..-b"),
     (".hidden", "hidden"), ("run [v2]", "run-v2"), ("caf\u00e9", "caf"), ("", "scenario")],
)  # fmt: skip
def test_safe_name(text, name):
    assert safe_name(text) == name
    assert "/" not in safe_name(text) and not safe_name(text).startswith(".")


def test_output_file_checks(tmp_path):
    log = tmp_path / "log.csv"
    log.write_text("x")
    link = tmp_path / "link.csv"
    link.symlink_to(log)
    assert check_output_file(tmp_path / "new.csv", inputs=[log]) == tmp_path / "new.csv"
    with pytest.raises(InputError, match="is the input file"):
        check_output_file(link, inputs=[log])
    with pytest.raises(InputError, match="is a folder"):
        check_output_file(tmp_path, inputs=[log])
    with pytest.raises(InputError, match="does not exist"):
        check_output_file(tmp_path / "no" / "x.csv")
    with pytest.raises(InputError, match="is a file, not a folder"):
        check_output_file(log / "x.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.csv", "log.csv"]  # the probes are gone


def test_output_folder_checks(tmp_path):
    assert check_output_folder(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists()  # made later, by the writer
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match=r"is inside .*file, which is a file"):
        check_output_folder(tmp_path / "file" / "b")


def test_two_outputs_may_not_be_one_file(tmp_path):
    check_distinct({"-o": tmp_path / "a.csv", "--truth": tmp_path / "b.csv", "--other": None})
    with pytest.raises(InputError, match="--truth and -o name the same file"):
        check_distinct({"-o": tmp_path / "a.csv", "--truth": tmp_path / "." / "a.csv"})


# --- plausibility (sdftrack/io/plausibility.py) ---------------------------------------------


def test_speed_at_the_limit_is_accepted_and_above_it_refused(tmp_path):
    flight = make_flight(n_epochs=5)
    path = tmp_path / "log.csv"
    velocity = np.zeros_like(flight.velocity_mps)
    velocity[:, 0] = MAX_UAV_SPEED_MPS
    write_measurements(path, replace(flight, velocity_mps=velocity))
    assert len(read_measurements(path).measurements) == len(flight)
    velocity[7] = [MAX_UAV_SPEED_MPS, 1.0, 0.0]
    write_measurements(path, replace(flight, velocity_mps=velocity))
    with pytest.raises(InputError) as caught:
        read_measurements(path)
    assert (caught.value.line, caught.value.column) == (9, "vx_mps")


def test_millisecond_times_give_one_warning_per_uav(tmp_path):
    flight = make_flight(n_epochs=5)
    path = tmp_path / "log.csv"
    write_measurements(path, flight)
    assert read_measurements(path).warnings == ()
    write_measurements(path, replace(flight, time_s=flight.time_s * 1000))
    warnings = read_measurements(path).warnings
    assert len(warnings) == 3
    assert warnings[0].startswith(f"{path}, line 5, column time_s: uav 'U1' has a median time step of 500 s")


@pytest.mark.parametrize("ending", ["\r", "\r\n", "\n"])
def test_every_line_ending_reads_the_same(tmp_path, ending):
    flight = make_flight(n_epochs=4)
    path = tmp_path / "log.csv"
    write_measurements(path, flight)
    path.write_bytes(path.read_bytes().replace(b"\n", ending.encode()))
    read = read_measurements(path).measurements
    np.testing.assert_array_equal(read.doppler_hz, flight.doppler_hz)
    np.testing.assert_array_equal(read.time_s, flight.time_s)


def test_doppler_sigma_must_be_positive(tmp_path):
    flight = make_flight(n_epochs=3)
    sigma = np.asarray(flight.doppler_sigma_hz, float).copy()
    sigma[4] = 0.0
    path = tmp_path / "log.csv"
    write_measurements(path, replace(flight, doppler_sigma_hz=sigma))
    with pytest.raises(InputError) as caught:
        read_measurements(path)
    assert (caught.value.line, caught.value.column) == (6, "doppler_sigma_hz")
    assert "expected a standard deviation > 0 [Hz], got '0.0'" in str(caught.value)
