"""Streaming ``track``: rows on disk while tracking runs, a killed run leaves a valid prefix, the same rows as
the whole-record write, and no progress output on a non-terminal or with --quiet."""

from __future__ import annotations

import csv
import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from sdftrack.cli import app
from sdftrack.estimate.tracker import Tracker
from sdftrack.evaluate.runner import tracking_context
from sdftrack.io.estimates import ESTIMATE_COLUMNS, EstimateStream, write_estimates
from sdftrack.io.log import read_measurements, write_measurements
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.simulate.run import simulate
from sdftrack.types import Track

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.yaml"
HEADER = ",".join(ESTIMATE_COLUMNS)


@pytest.fixture(scope="module")
def small_log(tmp_path_factory, scenario_dict_factory):
    """The small three-UAV scenario (100 s) as a log file."""
    scenario = scenario_from_dict(scenario_dict_factory())
    path = tmp_path_factory.mktemp("small") / "log.csv"
    write_measurements(path, simulate(scenario, 0).measurements)
    return path, scenario


@pytest.fixture(scope="module")
def long_log(tmp_path_factory):
    """paper.yaml's five UAVs for 1000 s: long enough to stop a run part way."""
    data = yaml.safe_load(PAPER.read_text())
    data["duration_s"] = 1000
    scenario = scenario_from_dict(data)
    path = tmp_path_factory.mktemp("long") / "log.csv"
    write_measurements(path, simulate(scenario, 0).measurements)
    return path, scenario


def track_args(log: Path, scenario, *extra: str) -> list[str]:
    altitude = scenario.emitter.altitude_m
    return ["track", str(log), "--carrier-hz", str(scenario.carrier_hz), "--emitter-altitude-m", str(altitude), *extra]


def whole_record_lines(log: Path, scenario, methods) -> list[str]:
    """What ``track`` wrote before streaming: every track through ``write_estimates`` at the end."""
    context = tracking_context(scenario)
    tracker = Tracker(
        context.carrier_hz, methods=methods, emitter_altitude_m=context.emitter_altitude_m, settings=context.spec
    )
    tracker.add(read_measurements(log).measurements)
    text = io.StringIO()
    write_estimates(None, tracker.finish(), stream=text)
    return text.getvalue().splitlines()


def smoother_last(lines: list[str]) -> list[str]:
    """The rows in streaming order: the online rows as they were, then the smoother's (made at the end)."""
    rows = lines[1:]
    smoother = [line for line in rows if line.split(",")[1] == "smoother"]
    return [lines[0], *(line for line in rows if line.split(",")[1] != "smoother"), *smoother]


def test_the_streamed_csv_has_the_rows_of_the_whole_record_write(small_log, tmp_path):
    log, scenario = small_log
    output = tmp_path / "estimates.csv"
    result = CliRunner().invoke(app, track_args(log, scenario, "--method", "all", "-o", str(output)))
    assert result.exit_code == 0, result.output
    expected = whole_record_lines(log, scenario, "all")
    streamed = output.read_text().splitlines()
    assert {"smoother", "graph", "windowed:U1", "ekf:U2"} <= {line.split(",")[1] for line in streamed[1:]}
    # Same rows in the same order, except that the smoother's rows come last instead of interleaved by time.
    assert streamed == smoother_last(expected)
    assert streamed != expected


def test_stdout_streams_the_same_rows(small_log):
    log, scenario = small_log
    result = CliRunner().invoke(app, track_args(log, scenario, "--method", "windowed,weighted,graph"))
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == whole_record_lines(log, scenario, ("windowed", "weighted", "graph"))


def test_rows_are_on_disk_while_tracking_runs(small_log, tmp_path):
    log, scenario = small_log
    context = tracking_context(scenario)
    output = tmp_path / "estimates.csv"
    seen: list[tuple[float, int, str]] = []
    with EstimateStream(output, flush_every_s=0.0) as writer:

        def on_epoch(time_s, estimates):
            writer.add_epoch(time_s, estimates)
            seen.append((time_s, len(estimates), output.read_text()))

        tracker = Tracker(
            context.carrier_hz, methods=("windowed", "arithmetic"), emitter_altitude_m=context.emitter_altitude_m,
            settings=context.spec, on_epoch=on_epoch, keep_history=False,
        )  # fmt: skip
        for _, rows in read_measurements(log).measurements.epochs():
            tracker.add(rows)
        writer.add_tracks(tracker.finish())
    final = output.read_text().splitlines()
    assert len(seen) == tracker.epochs_processed > 50
    written = 1  # the header
    for time_s, count, text in seen:
        written += count
        assert text.endswith("\n")
        lines = text.splitlines()
        assert lines == final[:written]  # every row made so far, nothing more
        if count:
            assert float(lines[-1].split(",")[0]) == time_s
    assert written == len(final)


def wait_for_rows(path: Path, process: subprocess.Popen, rows: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and process.poll() is None:
        if path.exists() and path.read_text().count("\n") > rows:
            return
        time.sleep(0.02)
    raise AssertionError(f"fewer than {rows} rows in {path} before the run ended or {timeout_s} s passed")


def test_a_killed_run_leaves_a_valid_prefix_of_the_complete_run(long_log, tmp_path):
    log, scenario = long_log
    args = track_args(log, scenario, "--method", "windowed,ekf,weighted")
    killed = tmp_path / "killed.csv"
    process = subprocess.Popen(
        [sys.executable, "-m", "sdftrack.cli", *args, "-o", str(killed)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        wait_for_rows(killed, process, rows=10, timeout_s=120)
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == -signal.SIGKILL  # stopped part way, not finished
    text = killed.read_text()
    assert text.endswith("\n")  # whole lines only
    prefix = list(csv.reader(io.StringIO(text)))
    assert all(len(row) == len(ESTIMATE_COLUMNS) for row in prefix)
    complete = tmp_path / "complete.csv"
    assert CliRunner().invoke(app, [*args, "-o", str(complete)]).exit_code == 0
    complete_lines = complete.read_text().splitlines()
    killed_lines = text.splitlines()
    assert killed_lines[0] == HEADER
    assert 10 < len(killed_lines) < len(complete_lines)
    assert killed_lines == complete_lines[: len(killed_lines)]


def test_bad_input_writes_nothing(small_log, tmp_path):
    log, scenario = small_log
    bad = tmp_path / "bad.csv"
    lines = log.read_text().splitlines()
    lines[-1] = "soon" + lines[-1][lines[-1].index(",") :]  # a time that is no number, on the last line
    bad.write_text("\n".join(lines) + "\n")
    output = tmp_path / "estimates.csv"
    result = CliRunner().invoke(app, track_args(bad, scenario, "-o", str(output)))
    assert result.exit_code == 2
    assert not output.exists()  # the whole log is checked before the first row is written


@pytest.mark.parametrize("quiet", [False, True])
def test_no_progress_output_when_stderr_is_not_a_terminal(small_log, tmp_path, quiet):
    log, scenario = small_log
    extra = ("--quiet",) if quiet else ()
    result = CliRunner().invoke(app, track_args(log, scenario, "--method", "windowed", *extra))
    assert result.exit_code == 0
    assert result.stderr == ""


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pseudo-terminal")
@pytest.mark.parametrize("quiet", [False, True])
def test_the_progress_bar_on_a_terminal_and_quiet(long_log, tmp_path, quiet):
    log, scenario = long_log
    extra = ["--quiet"] if quiet else []
    master, slave = os.openpty()
    env = {**os.environ, "TERM": "xterm", "COLUMNS": "120"}
    process = subprocess.Popen(
        [sys.executable, "-m", "sdftrack.cli", *track_args(log, scenario, "--method", "windowed,ekf"), *extra,
         "-o", str(tmp_path / "out.csv")],
        stdout=subprocess.DEVNULL, stderr=slave, env=env,
    )  # fmt: skip
    os.close(slave)
    shown = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # the terminal closed: the process ended
            break
        if not chunk:
            break
        shown += chunk
    os.close(master)
    assert process.wait(timeout=300) == 0
    text = shown.decode(errors="replace")
    if quiet:
        assert text == ""
    else:
        assert "rows" in text and "epochs" in text


def test_the_first_estimate_rows_are_written_at_once(small_log, tmp_path):
    log, scenario = small_log
    context = tracking_context(scenario)
    output = tmp_path / "estimates.csv"
    first_rows: list[str] = []
    with EstimateStream(output, flush_every_s=3600.0) as writer:  # later rows wait for the end

        def on_epoch(time_s, estimates):
            writer.add_epoch(time_s, estimates)
            if estimates and not first_rows:
                first_rows.extend(output.read_text().splitlines()[1:])

        tracker = Tracker(
            context.carrier_hz, methods=("windowed",), emitter_altitude_m=context.emitter_altitude_m,
            settings=context.spec, on_epoch=on_epoch, keep_history=False,
        )  # fmt: skip
        for _, rows in read_measurements(log).measurements.epochs():
            tracker.add(rows)
        tracker.finish()
        assert writer.rows_written == len(first_rows) > 0  # nothing after the first epoch's rows yet
    assert output.read_text().splitlines()[1 : len(first_rows) + 1] == first_rows


@pytest.mark.parametrize("origin", [None, (48.1, 11.5, 520.0)], ids=["enu", "geodetic"])
def test_whole_tracks_written_in_parts_are_the_same_bytes(tmp_path, origin):
    """add_tracks formats a long track a part at a time: the file is the one written at once."""
    rng = np.random.default_rng(5)
    k = 1000
    covariance = np.tile(np.diag([4.0, 9.0, 1.0, 1.0]), (k, 1, 1))
    tracks = {
        "smoother": Track("smoother", np.arange(k) + 0.5, rng.normal(0, 500, (k, 4)), covariance, np.full(k, np.nan),
                          np.full(k, np.nan)),
        "other": Track("other", np.arange(0, k, 3) + 0.5, rng.normal(0, 500, (len(range(0, k, 3)), 4)),
                       covariance[: len(range(0, k, 3))], np.full(len(range(0, k, 3)), np.nan),
                       np.full(len(range(0, k, 3)), np.nan)),
    }  # fmt: skip
    texts = []
    for part_rows in (7, 1 << 20):
        path = tmp_path / f"parts{part_rows}.csv"
        with EstimateStream(path, origin=origin, track_rows_per_write=part_rows) as writer:
            writer.add_tracks(tracks)
            assert writer.rows_written == k + len(range(0, k, 3))
        texts.append(path.read_bytes())
    assert texts[0] == texts[1]
    assert texts[0].count(b"\n") == 1 + k + len(range(0, k, 3))
    with pytest.raises(ValueError, match="track_rows_per_write"):
        EstimateStream(tmp_path / "bad.csv", track_rows_per_write=0)
