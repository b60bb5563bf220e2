"""Can this machine run two processes at full speed? Run it before measuring speed-ups.

A pure-Python busy loop runs in one process, then in two at once. On two idle cores
both take the same wall time (ratio about 1.0); on a machine whose cores other jobs
(or the hypervisor) take, the two-process round takes longer (ratio up to 2.0), and
no parallel program can show its speed-up there.

Run: ``/tmp/venv/bin/python docs/scripts/cpu_check.py``
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor

LOOP = 30_000_000


def burn(count: int) -> float:
    """Spin ``count`` iterations; return the CPU time it took [s]."""
    start = time.process_time()
    total = 0
    for i in range(count):
        total += i * i
    return time.process_time() - start


def main() -> None:
    start = time.perf_counter()
    burn(LOOP)
    one_s = time.perf_counter() - start
    with ProcessPoolExecutor(2) as pool:
        pool.submit(burn, 1).result()  # start the workers outside the timing
        start = time.perf_counter()
        list(pool.map(burn, [LOOP, LOOP]))
        two_s = time.perf_counter() - start
    print(f"one process: {one_s:.2f} s; two at once: {two_s:.2f} s; ratio {two_s / one_s:.2f} (1.0 = two free cores)")


if __name__ == "__main__":
    main()
