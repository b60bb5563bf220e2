"""CPU of the online graph's calls into GTSAM's fixed-lag smoother, against the whole of ``GraphFusion.step``.

Usage::

    python docs/scripts/graph_at_scale.py record --duration-s 3600 --inputs /tmp/inputs3600.pkl
    python docs/scripts/graph_gtsam_share.py /tmp/inputs3600.pkl

Wraps every method of the ``gtsam.IncrementalFixedLagSmoother`` the online graph makes (``update``,
``marginalCovariance``, ``calculateEstimate*``, ...) with ``time.process_time`` and runs
``GraphFusion.step`` over the recorded epochs: what GTSAM itself costs per epoch, the floor any
speed-up of the Python around it leaves (docs/performance.md, session 8).
"""

from __future__ import annotations

import pickle
import sys
import time
from collections import defaultdict
from pathlib import Path

import gtsam

import sdftrack.estimate.graph.online as online

TOTALS: dict[str, float] = defaultdict(float)
COUNTS: dict[str, int] = defaultdict(int)


class TimedSmoother:
    """The fixed-lag smoother with each method call timed."""

    def __init__(self, *args) -> None:
        self._smoother = gtsam.IncrementalFixedLagSmoother(*args)

    def __getattr__(self, name: str):
        attribute = getattr(self._smoother, name)
        if not callable(attribute):
            return attribute

        def timed(*args, **kwargs):
            start = time.process_time()
            try:
                return attribute(*args, **kwargs)
            finally:
                TOTALS[name] += time.process_time() - start
                COUNTS[name] += 1

        return timed


class GtsamWithTimedSmoother:
    IncrementalFixedLagSmoother = TimedSmoother

    def __getattr__(self, name: str):
        return getattr(gtsam, name)


def main() -> None:
    online.gtsam = GtsamWithTimedSmoother()
    from sdftrack.estimate.graph import GraphFusion

    context, recorded = pickle.loads(Path(sys.argv[1]).read_bytes())
    fusion = GraphFusion(context)
    start = time.process_time()
    for epoch in recorded:
        fusion.step(epoch)
    whole_s = time.process_time() - start
    inside_s = sum(TOTALS.values())
    n = len(recorded)
    print(f"GraphFusion.step over {n} epochs: {whole_s:.2f} s CPU ({1e3 * whole_s / n:.3f} ms/epoch); "
          f"in GTSAM's smoother {inside_s:.2f} s ({1e3 * inside_s / n:.3f} ms/epoch)")  # fmt: skip
    for name, seconds in sorted(TOTALS.items(), key=lambda item: -item[1]):
        print(f"  {name}: {seconds:.2f} s, {COUNTS[name]} calls")


if __name__ == "__main__":
    main()
