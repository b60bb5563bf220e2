"""Peak memory of ``sdftrack track`` against the length of the log (docs/performance.md, "Memory").

Usage::

    python docs/scripts/track_memory.py METHOD LOG.csv [LOG.csv ...] [--stop-after-s S] [--sdftrack PATH]

Runs ``sdftrack track LOG --method METHOD --quiet -o OUT`` on each log (paper.yaml's carrier and
emitter height) and samples the process's resident memory (``VmRSS``) and the time of the last
estimate row on disk every half second. Prints one line per log: rows, the peak RSS (the kernel's
own ``ru_maxrss`` of the child), the log time reached, and the RSS growth per second of log between
the first and the last quarter of what was tracked. With ``--stop-after-s`` a run is stopped after
that many wall seconds (a killed run leaves a valid prefix of its CSV), so the growth of a long log
can be measured without tracking all of it.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def last_row_time_s(path: Path) -> float | None:
    """Time of the last complete estimate row (the file is whole lines up to its end)."""
    try:
        with open(path, "rb") as stream:
            stream.seek(0, os.SEEK_END)
            size = stream.tell()
            stream.seek(max(0, size - 4096))
            lines = stream.read().split(b"\n")
    except OSError:
        return None
    for line in reversed(lines[:-1]):
        field = line.split(b",", 1)[0]
        try:
            return float(field)
        except ValueError:
            continue
    return None


def measure(command: str, log: str, method: str, stop_after_s: float | None) -> dict:
    with tempfile.TemporaryDirectory() as folder:
        output = Path(folder) / "estimates.csv"
        args = [command, "track", log, "--carrier-hz", "900e6", "--emitter-altitude-m", "1.5"]
        args += ["--method", method, "--quiet", "-o", str(output)]
        start = time.monotonic()
        process = subprocess.Popen(args, stderr=subprocess.DEVNULL)
        samples: list[tuple[float, float]] = []  # (log time of the last row [s], RSS [MB])
        stopped = False
        while process.poll() is None:
            time.sleep(0.5)
            rss, reached = rss_mb(process.pid), last_row_time_s(output)
            if rss is not None and reached is not None:
                samples.append((reached, rss))
            if stop_after_s is not None and time.monotonic() - start > stop_after_s:
                process.send_signal(signal.SIGKILL)
                stopped = True
                break
        _, _, usage = os.wait4(process.pid, 0)
        wall_s = time.monotonic() - start
        reached = last_row_time_s(output)
    growth = None
    if len(samples) >= 8:
        quarter = len(samples) // 4
        (t0, m0), (t1, m1) = min(samples[:quarter]), max(samples[-quarter:])
        if t1 > t0:
            growth = (m1 - m0) * 1024.0 / (t1 - t0)
    with open(log, "rb") as stream:
        rows = sum(1 for _ in stream) - 1
    return {
        "log": log, "rows": rows, "peak_mb": usage.ru_maxrss / 1024.0, "reached_s": reached, "wall_s": wall_s,
        "cpu_s": usage.ru_utime + usage.ru_stime, "stopped": stopped, "growth_kb_per_s": growth,
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("method")
    parser.add_argument("logs", nargs="+")
    parser.add_argument("--stop-after-s", type=float, default=None)
    parser.add_argument("--sdftrack", default="sdftrack")
    options = parser.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.1f}")
    print(
        "| log | rows | method | peak RSS [MB] | log time reached [s] | wall [s] | CPU [s] "
        "| RSS growth [KB per s of log] |"
    )
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for log in options.logs:
        r = measure(options.sdftrack, log, options.method, options.stop_after_s)
        growth = "" if r["growth_kb_per_s"] is None else f"{r['growth_kb_per_s']:.2f}"
        reached = "" if r["reached_s"] is None else f"{r['reached_s']:.0f}" + (" (stopped)" if r["stopped"] else "")
        print(
            f"| {Path(log).name} | {r['rows']} | {options.method} | {r['peak_mb']:.0f} | {reached} | "
            f"{r['wall_s']:.1f} | {r['cpu_s']:.1f} | {growth} |"
        )
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
