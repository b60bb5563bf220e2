"""CPU seconds of ``sdftrack track`` by stage, unprofiled (docs/performance.md, "Session 9").

Usage (run from the checkout to time; ``PYTHONPATH`` set to it when that is not the installed one)::

    python docs/scripts/track_stage_cpu.py LOG.csv METHOD [--repeat 1]

Runs the ``track`` command in this process on LOG.csv with paper.yaml's carrier and emitter height
and wraps, with ``time.process_time``, the entry point of every stage: reading the log, sensing
(``Pipeline._sense``), each estimator stage's ``step`` (by stage name), the pipeline's own work
(its step minus those), the tracker's own work (feeding, the reorder buffer, epoch grouping),
writing the estimate rows, and the batch smoother's ``finish``. No profiler: each wrapper costs
two clock reads per call, so the figures are those of a plain run (to about 1 %); the imports
are timed apart. ``--repeat`` runs the command again in the same process (imports and numba's
cache load then paid once) and prints each run's table.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import defaultdict
from pathlib import Path

spent: dict[str, float] = defaultdict(float)


def timed(label: str, function):
    def wrapper(*args, **kwargs):
        start = time.process_time()
        try:
            return function(*args, **kwargs)
        finally:
            spent[label] += time.process_time() - start

    return wrapper


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("log")
    parser.add_argument("method")
    parser.add_argument("--repeat", type=int, default=1)
    options = parser.parse_args()
    start = time.process_time()
    import sdftrack.cli as cli
    import sdftrack.io.log as log_module
    from sdftrack.estimate import pipeline, tracker
    from sdftrack.io import estimates

    imported = time.process_time()
    print(f"imports of the command: {imported - start:.2f} s CPU")
    original_init = pipeline.Pipeline.__init__

    def init(self, *args, **kwargs):
        stage_start = time.process_time()
        original_init(self, *args, **kwargs)
        spent["building the stages"] += time.process_time() - stage_start
        for stage, estimator in self._stages:
            estimator.step = timed(f"stage {stage.name}", estimator.step)
            if hasattr(estimator, "finish"):
                estimator.finish = timed(f"finish of stage {stage.name}", estimator.finish)

    pipeline.Pipeline.__init__ = init
    pipeline.Pipeline.step = timed("pipeline step", pipeline.Pipeline.step)
    pipeline.Pipeline._sense = timed("sensing", pipeline.Pipeline._sense)
    tracker.Tracker.add = timed("tracker add", tracker.Tracker.add)
    estimates.EstimateStream.add_epoch = timed("writing rows", estimates.EstimateStream.add_epoch)
    estimates.EstimateStream.add_tracks = timed("writing whole tracks", estimates.EstimateStream.add_tracks)
    log_module.read_measurements = timed("read and check the log", log_module.read_measurements)
    for run in range(options.repeat):
        spent.clear()
        with tempfile.TemporaryDirectory() as folder:
            args = ["track", options.log, "--carrier-hz", "900e6", "--emitter-altitude-m", "1.5"]
            args += ["--method", options.method, "--quiet", "-o", str(Path(folder) / "estimates.csv")]
            run_start = time.process_time()
            cli.app(args, standalone_mode=False)
            total = time.process_time() - run_start
        stages = {k: v for k, v in spent.items() if k.startswith("stage ")}
        rows = [
            ("read and check the log", spent["read and check the log"]),
            ("building the stages (their imports in it)", spent["building the stages"]),
            ("sensing", spent["sensing"]),
            *sorted(stages.items()),
            ("pipeline's own work", spent["pipeline step"] - spent["sensing"] - sum(stages.values())),
            ("writing rows", spent["writing rows"]),
            ("tracker's own work", spent["tracker add"] - spent["pipeline step"] - spent["writing rows"]),
            *sorted((k, v) for k, v in spent.items() if k.startswith("finish of")),
            ("writing whole tracks", spent["writing whole tracks"]),
        ]
        rest = total - sum(v for _, v in rows)
        print(f"run {run}: `track --method {options.method}` {total:.2f} s CPU (imports above not in it)")
        print("| stage | CPU [s] | share |")
        print("|---|---:|---:|")
        for label, value in [*rows, ("the rest (CLI, checks, tracker.finish's own)", rest)]:
            print(f"| {label} | {value:.2f} | {value / total:.0%} |")


if __name__ == "__main__":
    main()
