"""Wall time of ``sdftrack evaluate`` for several worker counts (docs/performance.md).

Runs the command as a user would, in a fresh process, once per worker count, and
prints a markdown table: runs, workers, wall time, runs per minute and the speed-up
over the first worker count. The machine's load average is printed with each
measurement: other processes on the cores make the wall time longer.

Run::

    /tmp/venv/bin/python docs/scripts/evaluate_speedup.py --runs 200 --workers 2
    /tmp/venv/bin/python docs/scripts/evaluate_speedup.py --runs 40 --workers 1 2
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SDFTRACK = Path(sys.executable).with_name("sdftrack")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper.yaml")
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--methods", default="all")
    args = parser.parse_args()
    rows = []
    for workers in args.workers:
        output = Path(tempfile.mkdtemp(prefix="sdftrack-speedup-"))
        command = [
            str(SDFTRACK), "evaluate", str(args.scenario), "--runs", str(args.runs), "--workers", str(workers),
            "--methods", args.methods, "--quiet", "--no-figures", "-o", str(output),
        ]  # fmt: skip
        load_before = os.getloadavg()[0]
        start = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        wall_s = time.perf_counter() - start
        load_after = os.getloadavg()[0]
        shutil.rmtree(output)
        rows.append((workers, wall_s, load_before, load_after))
        print(f"{workers} worker(s): {wall_s:.1f} s (load average {load_before:.1f} -> {load_after:.1f})", flush=True)
    shown = ["sdftrack", "evaluate", args.scenario.name, "--runs", str(args.runs), "--methods", args.methods]
    print(f"\n`{' '.join(shown)}`")
    print(f"on {os.cpu_count()} cores\n")
    print("| workers | wall time [s] | runs per minute | speed-up | load average (1 min) before, after |")
    print("|---:|---:|---:|---:|---|")
    first = rows[0][1]
    for workers, wall_s, before, after in rows:
        rate = 60 * args.runs / wall_s
        print(f"| {workers} | {wall_s:.1f} | {rate:.1f} | {first / wall_s:.2f} | {before:.1f}, {after:.1f} |")


if __name__ == "__main__":
    main()
