"""Peak memory and CPU time of reading one measurement log (docs/performance.md, "Memory against log length").

Usage: ``python docs/scripts/read_memory.py LOG.csv``. Prints the rows read, the CPU and wall time of
``read_measurements``, the ``tracemalloc`` peak and final size of the Python heap, and the process's
max RSS (tracemalloc's own bookkeeping included, so above a plain read's).
"""

import resource
import sys
import time
import tracemalloc

from sdftrack.io.log import read_measurements

tracemalloc.start()
cpu, wall = time.process_time(), time.monotonic()
log = read_measurements(sys.argv[1])
current, peak = tracemalloc.get_traced_memory()
print(
    f"read {len(log.measurements)} rows: cpu {time.process_time() - cpu:.2f} s, wall {time.monotonic() - wall:.2f} s; "
    f"tracemalloc peak {peak / 1e6:.1f} MB, now {current / 1e6:.1f} MB; "
    f"max RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3:.0f} MB"
)
