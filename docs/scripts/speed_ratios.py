"""Every speed ratio of issue 16 in one run on one machine (docs/performance.md, "Ratios in one run").

Usage::

    python docs/scripts/speed_ratios.py [--log-s 3600] [--sdftrack .venv/bin/sdftrack]

1. Simulates ``scenarios/paper.yaml`` stretched to ``--log-s`` seconds (five UAVs, one DFS a
   second each) and runs ``sdftrack track LOG --method M --quiet -o OUT`` for ``all``, ``graph``
   and ``windowed``: real-time factor = log seconds / command seconds, by wall time and by the
   command's CPU time (user + system, the child's ``rusage``). Each command includes its start-up
   (interpreter, imports, reading the log).
2. The EKF against Stone Soup per update (``tests/benchmarks/test_ekf_benchmark.py``'s
   same-estimates test, CPU time in one process) and the windowed bank per epoch
   (``test_windowed_benchmark.py::test_windowed_bank_one_epoch``, pytest-benchmark median).
3. ``sdftrack evaluate`` of paper.yaml with ``measurement.model: signal``, ``--runs 1``.

Prints a Markdown table and the load average before and after (other work on the machine slows
the wall times; the CPU times much less).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper.yaml"


def timed(args: list[str]) -> tuple[float, float]:
    """Wall and CPU (user + system) seconds of one command."""
    start = time.monotonic()
    process = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(process.pid, 0)
    wall_s = time.monotonic() - start
    if status != 0:
        raise SystemExit(f"{' '.join(args)} failed: {process.stderr.read().decode()}")
    return wall_s, usage.ru_utime + usage.ru_stime


def scenario_copy(folder: Path, name: str, **changes) -> Path:
    data = yaml.safe_load(PAPER.read_text())
    for key, value in changes.items():
        if key == "measurement_model":
            data.setdefault("measurement", {})["model"] = value
        else:
            data[key] = value
    path = folder / name
    path.write_text(yaml.safe_dump(data))
    return path


def pytest_output(*args: str) -> str:
    command = [sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", *args]
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=True).stdout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--log-s", type=int, default=3600)
    parser.add_argument("--sdftrack", default=str(Path(sys.executable).with_name("sdftrack")))
    options = parser.parse_args()
    sdftrack = options.sdftrack
    rows = []
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        log = folder / "log.csv"
        scenario = scenario_copy(folder, "long.yaml", duration_s=options.log_s)
        subprocess.run([sdftrack, "simulate", str(scenario), "-o", str(log)], check=True, capture_output=True)
        for method, target in (("all", 500), ("graph", 1000), ("windowed", 2000)):
            args = [sdftrack, "track", str(log), "--carrier-hz", "900e6", "--emitter-altitude-m", "1.5"]
            wall_s, cpu_s = timed([*args, "--method", method, "--quiet", "-o", str(folder / f"{method}.csv")])
            rows.append(
                (f"`track --method {method}`, {options.log_s} s log", f"{options.log_s / wall_s:.0f}x",
                 f"{options.log_s / cpu_s:.0f}x", f">= {target}x", f"{wall_s:.1f} s wall, {cpu_s:.1f} s CPU")
            )  # fmt: skip

        text = pytest_output(
            "tests/benchmarks/test_ekf_benchmark.py::test_same_estimates_as_stonesoup_and_the_speed_ratio"
        )
        match = re.search(r"per update: sdftrack (\d+) us, Stone Soup (\d+) us, speed-up ([\d.]+)x", text)
        if match:
            ours, theirs, ratio = match.groups()
            rows.append(("EKF per update vs Stone Soup", "", f"{ratio}x", ">= 10x", f"{ours} us vs {theirs} us (CPU)"))

        bench_json = folder / "windowed.json"
        pytest_output(
            "tests/benchmarks/test_windowed_benchmark.py::test_windowed_bank_one_epoch",
            "--benchmark-enable", f"--benchmark-json={bench_json}",
        )  # fmt: skip
        stats = json.loads(bench_json.read_text())["benchmarks"][0]
        median_s, cpu_median_s = stats["stats"]["median"], stats["extra_info"].get("median_cpu_s", float("nan"))
        rows.append(
            ("windowed bank, one epoch of 5 UAVs", f"{1.0 / median_s:.0f}x", f"{1.0 / cpu_median_s:.0f}x", "",
             f"{median_s * 1e3:.2f} ms wall, {cpu_median_s * 1e3:.2f} ms CPU (median)")
        )  # fmt: skip

        signal = scenario_copy(folder, "signal.yaml", measurement_model="signal")
        wall_s, cpu_s = timed(
            [sdftrack, "evaluate", str(signal), "--runs", "1", "--workers", "1", "--quiet", "--no-figures",
             "-o", str(folder / "signal")]
        )  # fmt: skip
        rows.append(
            (
                "signal-mode `evaluate` of paper.yaml, one run",
                "",
                "",
                "< 5 s",
                f"{wall_s:.1f} s wall, {cpu_s:.1f} s CPU",
            )
        )

    load_after = os.getloadavg()
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} CPUs, load average "
          f"{load_before[0]:.1f} before, {load_after[0]:.1f} after")  # fmt: skip
    print("| what | x real time (wall) | x real time (CPU) | target | measured |")
    print("|---|---:|---:|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
