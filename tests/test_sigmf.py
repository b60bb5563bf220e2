"""SigMF recordings and MAVLink flight logs: simulate --sigmf -> dfs round trip, the channeliser, bad input."""

from __future__ import annotations

import datetime as dt
import json
import shutil
import struct

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from sdftrack.cli import app
from sdftrack.io.errors import InputError
from sdftrack.io.flightlog import read_flight_log
from sdftrack.io.log import read_measurements
from sdftrack.io.sigmf import read_recording
from sdftrack.measure.channelise import Channeliser, noise_power_per_sample
from sdftrack.measure.recording import UavRecording, extract_dfs
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.simulate.sigmf_writer import DEFAULT_START_UTC, RecordingSpec, write_flight_tlog, write_sigmf_simulation
from sdftrack.types import PROPAGATION_UNKNOWN, Propagation

RATE_HZ = 16000.0
OFFSET_HZ = 3000.0
ORIGIN = (52.23, 21.01, 100.0)
runner = CliRunner()


@pytest.fixture(scope="module")
def signal_scenario(scenario_dict_factory):
    data = scenario_dict_factory()
    data["measurement"]["model"] = "signal"
    return data


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, signal_scenario):
    folder = tmp_path_factory.mktemp("sigmf")
    scenario = scenario_from_dict(signal_scenario)
    spec = RecordingSpec(sample_rate_hz=RATE_HZ, centre_offset_hz=OFFSET_HZ, origin=ORIGIN)
    simulation, written = write_sigmf_simulation(scenario, folder, 0, spec)
    return scenario, simulation, folder, written


def uavs_of(folder, ids=("U1", "U2", "U3")):
    return [UavRecording(u, folder / f"{u}.sigmf-meta", folder / f"{u}.tlog") for u in ids]


def test_recordings_carry_the_truth(recorded):
    scenario, simulation, folder, written = recorded
    assert sorted(p.name for p in written) == sorted(f"{u}.{e}" for u in ("U1", "U2", "U3") for e in
                                                     ("sigmf-meta", "sigmf-data", "tlog"))  # fmt: skip
    recording = read_recording(folder / "U1.sigmf-meta")
    assert recording.sample_rate_hz == RATE_HZ
    assert recording.centre_frequency_hz == scenario.carrier_hz - OFFSET_HZ
    assert recording.duration_s == pytest.approx(scenario.duration_s)
    # The schedule: U1 in LOS until 60 s, then NLOS.
    labels = [(a["core:label"], a["core:sample_count"] / RATE_HZ) for a in recording.annotations]
    assert labels == [("LOS", 60.0), ("NLOS", 40.0)]
    flight = read_flight_log(folder / "U1.tlog")
    assert flight.clock == "SYSTEM_TIME"
    rows = simulation.measurements.uav == "U1"
    np.testing.assert_allclose(flight.time_utc_s, DEFAULT_START_UTC.timestamp() + simulation.measurements.time_s[rows])
    # GLOBAL_POSITION_INT keeps 1 cm/s of velocity.
    np.testing.assert_allclose(flight.velocity_enu_mps, simulation.measurements.velocity_mps[rows], atol=0.006)


def test_dfs_from_the_recordings_is_the_in_memory_dfs(recorded):
    scenario, simulation, folder, _ = recorded
    extraction = extract_dfs(
        uavs_of(folder),
        scenario.carrier_hz,
        scenario.measurement.signal,
        origin=ORIGIN,
        time_zero_utc=DEFAULT_START_UTC,
    )
    got, expected = extraction.measurements.sorted_by_time(), simulation.measurements.sorted_by_time()
    assert len(got) == len(expected) == 300
    np.testing.assert_array_equal(got.time_s, expected.time_s)
    np.testing.assert_array_equal(got.uav, expected.uav)
    # Same samples in the channel, the band filled with noise of the same density: the estimates agree to
    # far below their own standard deviation, and the receiver's noise estimate gives the same sigma and cue.
    np.testing.assert_allclose(got.doppler_hz, expected.doppler_hz, atol=0.01)
    np.testing.assert_allclose(got.doppler_sigma_hz, expected.doppler_sigma_hz, rtol=0.05)
    # The filters' transition bands change the in-channel noise slightly: weak (NLOS) intervals move most.
    np.testing.assert_allclose(got.power_dbm, expected.power_dbm, atol=0.05)
    np.testing.assert_array_equal(got.propagation_cue, expected.propagation_cue)
    np.testing.assert_allclose(got.position_m, expected.position_m, atol=0.02)
    np.testing.assert_allclose(got.velocity_mps, expected.velocity_mps, atol=0.006)


def test_chunks_give_the_one_pass_result(recorded):
    scenario, _, folder, _ = recorded
    args = (uavs_of(folder, ("U2",)), scenario.carrier_hz, scenario.measurement.signal)
    small = extract_dfs(*args, block_samples=50_000).measurements
    large = extract_dfs(*args, block_samples=1 << 24).measurements
    np.testing.assert_allclose(small.doppler_hz, large.doppler_hz, atol=1e-6)


def test_channeliser_keeps_a_tone_and_removes_the_rest():
    fs, shift, fs_out = 64000.0, 5000.0, 1000.0
    n = np.arange(200_000)
    tone_hz, far_hz = 37.0, 9000.0  # the channel's tone, and one outside the channel
    x = (np.exp(2j * np.pi * (shift + tone_hz) * n / fs) + np.exp(2j * np.pi * far_hz * n / fs)).astype(np.complex64)
    channeliser = Channeliser(fs, shift, fs_out)
    lo, hi = channeliser.input_span(0, 190)
    padded = np.zeros(hi - lo, np.complex64)
    padded[-lo:] = x[:hi]
    y = channeliser.process(padded, 0)
    expected = np.exp(2j * np.pi * tone_hz * np.arange(190) / fs_out)
    # Away from the start (the filter's zero padding) the output is the tone at 0 Hz + 37 Hz, unit gain.
    np.testing.assert_allclose(y[20:], expected[20:], atol=2e-4)


def test_noise_estimate_is_unbiased():
    rng = np.random.default_rng(3)
    variance = 2.5
    noise = (rng.standard_normal(1 << 16) + 1j * rng.standard_normal(1 << 16)) * np.sqrt(variance / 2)
    noise += 30 * np.exp(2j * np.pi * 0.1 * np.arange(1 << 16))  # a strong tone changes the median little
    assert noise_power_per_sample(noise.astype(np.complex64)) == pytest.approx(variance, rel=0.03)


# --- the CLI ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory, signal_scenario):
    path = tmp_path_factory.mktemp("scenario") / "signal.yaml"
    path.write_text(yaml.safe_dump(signal_scenario, sort_keys=False))
    return path


def dfs_args(folder, out, *extra, ids=("U1", "U2", "U3")):
    uavs = [f"--uav={u},{folder / f'{u}.sigmf-meta'},{folder / f'{u}.tlog'}" for u in ids]
    return ["dfs", *uavs, "--carrier-hz", "900e6", "-o", str(out), "--quiet", *map(str, extra)]


def test_cli_round_trip_simulate_dfs_track(tmp_path, scenario_file):
    folder = tmp_path / "rec"
    folder.mkdir()
    memory = tmp_path / "memory.csv"
    result = runner.invoke(
        app, ["simulate", str(scenario_file), "-o", str(memory), "--sigmf", str(folder),
              "--sigmf-rate-hz", str(RATE_HZ), "--sigmf-offset-hz", str(OFFSET_HZ)],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    out = tmp_path / "dfs.csv"
    result = runner.invoke(
        app, dfs_args(folder, out, "--receiver", scenario_file, "--time-zero", "2026-01-01T00:00:00Z")
    )
    assert result.exit_code == 0, result.output
    assert "flight-log clocks: U1: SYSTEM_TIME" in result.stderr
    log = read_measurements(out)
    assert log.origin is not None  # geodetic without --origin
    expected = read_measurements(memory).measurements.sorted_by_time()
    np.testing.assert_allclose(log.measurements.sorted_by_time().doppler_hz, expected.doppler_hz, atol=0.01)
    # The receiver's K-factor cue goes through the log's propagation_cue column, both ways the same.
    cue = log.measurements.sorted_by_time().propagation_cue
    np.testing.assert_array_equal(cue, expected.propagation_cue)
    assert set(cue.tolist()) >= {int(Propagation.LOS), int(Propagation.NLOS)}
    estimates = tmp_path / "estimates.csv"
    result = runner.invoke(
        app, ["track", str(out), "--carrier-hz", "900e6", "--emitter-altitude-m", "1.5", "--method", "weighted",
              "-o", str(estimates), "--geojson", str(tmp_path / "map.geojson")],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    last = estimates.read_text().strip().splitlines()[-1].split(",")
    # The small scenario's emitter stands at (1400, 1700) m about the scenario origin; the log's origin is
    # U1's first fix, so compare in WGS84.
    from sdftrack.io.geodetic import enu_from_geodetic

    lat, lon = float(last[-2]), float(last[-1])
    east, north, _ = enu_from_geodetic(lat, lon, ORIGIN[2] + 1.5, ORIGIN)[0]
    assert np.hypot(east - 1400, north - 1700) < 100


# --- bad input: exit 2, the file and the field named, nothing written ---------------------------


@pytest.fixture
def copy_of(recorded, tmp_path):
    _, _, folder, _ = recorded
    target = tmp_path / "rec"
    shutil.copytree(folder, target)
    return target


def edit_meta(folder, uav, change):
    path = folder / f"{uav}.sigmf-meta"
    metadata = json.loads(path.read_text())
    change(metadata)
    path.write_text(json.dumps(metadata))
    return path


def run_bad(folder, tmp_path, *extra):
    out = tmp_path / "dfs.csv"
    result = runner.invoke(app, dfs_args(folder, out, *extra))
    assert result.exit_code == 2, result.output
    assert not out.exists()
    assert "Traceback" not in result.output
    return result.stderr


@pytest.mark.parametrize(
    ("change", "field", "message"),
    [
        (lambda m: m["global"].update({"core:datatype": "rf32_le"}), "global.core:datatype", "unsupported datatype"),
        (lambda m: m["global"].update({"core:datatype": "bogus"}), "global.core:datatype", "fails SigMF validation"),
        (lambda m: m["global"].pop("core:sample_rate"), "global.core:sample_rate", "missing"),
        (lambda m: m["captures"][0].pop("core:datetime"), "captures[0].core:datetime", "missing"),
        (lambda m: m["captures"][0].update({"core:datetime": "yesterday"}), "captures[0].core:datetime", "ISO 8601"),
        (lambda m: m["global"].pop("core:version"), "global.core:version", "fails SigMF validation"),
    ],
)
def test_bad_metadata(copy_of, tmp_path, change, field, message):
    path = edit_meta(copy_of, "U2", change)
    stderr = run_bad(copy_of, tmp_path)
    assert f"{path}, column {field}: " in stderr
    assert message in stderr


def test_data_file_shorter_than_the_metadata(copy_of, tmp_path):
    data = copy_of / "U3.sigmf-data"
    with data.open("r+b") as handle:
        handle.truncate(data.stat().st_size // 2)
    stderr = run_bad(copy_of, tmp_path)
    assert (
        f"{copy_of / 'U3.sigmf-meta'}, column annotations[2]: refers to sample 1599999, "
        "but U3.sigmf-data holds only 800000" in stderr
    )
    with data.open("r+b") as handle:
        handle.truncate(data.stat().st_size - 3)
    assert "not a whole number of cf32_le samples" in run_bad(copy_of, tmp_path)


def test_flight_log_without_positions(copy_of, tmp_path):
    write_flight_tlog(copy_of / "U1.tlog", np.array([]), np.array([]), np.array([]), np.array([]), np.zeros((0, 3)), 0)
    stderr = run_bad(copy_of, tmp_path)
    assert f"{copy_of / 'U1.tlog'}, column GLOBAL_POSITION_INT: no position messages" in stderr


def test_dataflash_flight_log_without_positions(copy_of, tmp_path):
    # A DataFlash log that holds only its FMT message (header 0xA3 0x95, type 0x80, the FMT of FMT).
    log = copy_of / "U1.bin"
    log.write_bytes(b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", 0x80, 89, b"FMT", b"BBnNZ",
                                                  b"Type,Length,Name,Format,Columns"))  # fmt: skip
    out = tmp_path / "dfs.csv"
    args = dfs_args(copy_of, out)
    args[1] = f"--uav=U1,{copy_of / 'U1.sigmf-meta'},{log}"
    result = runner.invoke(app, args)
    assert result.exit_code == 2 and not out.exists() and "Traceback" not in result.output
    assert f"{log}, column GPS: no position messages: the log has no GPS message with a 3D fix" in result.stderr


def test_propagation_cue_column(tmp_path):
    header = "time_s,uav,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,doppler_hz,propagation_cue"
    path = tmp_path / "log.csv"
    path.write_text(
        f"{header}\n0.5,U1,0,0,100,1,0,0,3.0,LOS\n0.5,U2,0,0,100,1,0,0,3.0,\n1.5,U1,0,0,100,1,0,0,3.0,NLOS\n"
    )
    cue = read_measurements(path).measurements.propagation_cue
    np.testing.assert_array_equal(cue, [int(Propagation.LOS), PROPAGATION_UNKNOWN, int(Propagation.NLOS)])
    path.write_text(f"{header}\n0.5,U1,0,0,100,1,0,0,3.0,LOS\n1.5,U1,0,0,100,1,0,0,3.0,los\n")
    with pytest.raises(InputError, match="expected LOS, OLOS, NLOS or an empty field, got 'los'") as error:
        read_measurements(path)
    assert error.value.column == "propagation_cue" and error.value.line == 3


def test_recording_and_flight_log_not_overlapping(copy_of, tmp_path):
    later = (DEFAULT_START_UTC + dt.timedelta(hours=2)).strftime("%Y-%m-%dT%H:%M:%SZ")
    edit_meta(copy_of, "U1", lambda m: m["captures"][0].update({"core:datetime": later}))
    stderr = run_bad(copy_of, tmp_path)
    assert f"{copy_of / 'U1.sigmf-meta'}, column captures[0].core:datetime:" in stderr
    assert "overlap by less than one interval" in stderr and "U1.tlog" in stderr


def test_carrier_outside_the_band(copy_of, tmp_path):
    out = tmp_path / "dfs.csv"
    args = dfs_args(copy_of, out)
    args[args.index("900e6")] = "900.01e6"
    result = runner.invoke(app, args)
    assert result.exit_code == 2 and not out.exists()
    assert "column captures[0].core:frequency: carrier 900010000 Hz" in result.stderr
    assert "outside the recording's band" in result.stderr


def test_bad_uav_option(copy_of, tmp_path):
    result = runner.invoke(app, ["dfs", "--uav", "U1,only-two", "--carrier-hz", "900e6", "-o", str(tmp_path / "x")])
    assert result.exit_code == 2 and "--uav: expected ID,REC.sigmf-meta,FLIGHT.tlog" in result.stderr


def test_missing_flight_log_is_reported():
    with pytest.raises(InputError, match="no such file"):
        read_flight_log("/nonexistent/flight.tlog")
