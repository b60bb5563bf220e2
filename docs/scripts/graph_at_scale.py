"""The factor graph alone on a long paper.yaml run: CPU time, memory held, the smoother's peak (docs/performance.md).

Usage::

    python docs/scripts/graph_at_scale.py record --duration-s 3600 --inputs /tmp/inputs3600.pkl
    python docs/scripts/graph_at_scale.py run --inputs /tmp/inputs3600.pkl [--epochs N] [--out states.npz]
    python docs/scripts/graph_at_scale.py heap --inputs /tmp/inputs3600.pkl --epochs 1800

``record`` simulates scenarios/paper.yaml stretched to ``--duration-s`` (run 0) and keeps the epochs the
graph stage sees (``stage_inputs``: DFSs, sensing verdicts, upstream estimates), so that only
:class:`GraphFusion` is timed. ``run`` times ``GraphFusion.step`` over them and ``finish()`` (CPU
seconds) and prints the process's RSS after each (the smoother's working memory is the difference);
``--out`` keeps the online and smoothed states and covariances to compare two builds bit for bit.
``heap`` prints the Python heap ``GraphFusion`` holds after the epochs (tracemalloc; run it at two
lengths for the growth per epoch). With ``PYTHONPATH`` set to another build's tree it measures that build.
"""

from __future__ import annotations

import argparse
import gc
import pickle
import resource
import time
import tracemalloc
from pathlib import Path

import numpy as np

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper.yaml"


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def record(duration_s: int, inputs: Path) -> None:
    import tempfile

    from sdftrack.estimate.pipeline import stage_inputs
    from sdftrack.evaluate.runner import tracking_context
    from sdftrack.scenario.load import load_scenario
    from sdftrack.simulate.run import simulate

    with tempfile.TemporaryDirectory() as folder:
        stretched = Path(folder) / "paper.yaml"
        stretched.write_text(PAPER.read_text().replace("duration_s: 400", f"duration_s: {duration_s}", 1))
        scenario = load_scenario(stretched)
    context = tracking_context(scenario)
    epochs = stage_inputs(simulate(scenario, 0).measurements, context, "graph")
    inputs.write_bytes(pickle.dumps((context, epochs)))
    print(f"recorded {len(epochs)} epochs to {inputs}")


def run(inputs: Path, epochs: int | None, out: Path | None) -> None:
    from sdftrack.estimate.graph import GraphFusion

    context, recorded = pickle.loads(inputs.read_bytes())
    recorded = recorded[:epochs]
    print(f"RSS after loading the inputs: {rss_mb():.0f} MB")
    fusion = GraphFusion(context)
    states, covariances = [], []
    start = time.process_time()
    for epoch in recorded:
        estimate = fusion.step(epoch).get("graph")
        states.append(estimate.state if estimate is not None else np.full(4, np.nan))
        covariances.append(estimate.covariance if estimate is not None else np.full((4, 4), np.nan))
    online_s = time.process_time() - start
    print(f"online: {online_s:.2f} s CPU for {len(recorded)} epochs; RSS {rss_mb():.0f} MB, peak {peak_mb():.0f} MB")
    start = time.process_time()
    track = fusion.finish()["smoother"]
    smooth_s = time.process_time() - start
    print(f"smoother: {smooth_s:.2f} s CPU; RSS {rss_mb():.0f} MB, peak {peak_mb():.0f} MB")
    if out is not None:
        np.savez(out, online_state=np.array(states), online_cov=np.array(covariances),
                 smooth_state=track.state, smooth_cov=track.covariance)  # fmt: skip


def heap(inputs: Path, epochs: int | None) -> None:
    from sdftrack.estimate.graph import GraphFusion

    context, recorded = pickle.loads(inputs.read_bytes())
    recorded = recorded[:epochs]
    gc.collect()
    tracemalloc.start()
    fusion = GraphFusion(context)
    for epoch in recorded:
        fusion.step(epoch)
    gc.collect()
    held = tracemalloc.get_traced_memory()[0]
    per_epoch = held / len(recorded)
    print(f"{len(recorded)} epochs: Python heap held by GraphFusion {held / 1e6:.2f} MB ({per_epoch:.0f} B/epoch)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("mode", choices=["record", "run", "heap"])
    parser.add_argument("--inputs", type=Path, required=True)
    parser.add_argument("--duration-s", type=int, default=3600)
    parser.add_argument("--epochs", type=int, default=None)
    parser.add_argument("--out", type=Path, default=None)
    options = parser.parse_args()
    if options.mode == "record":
        record(options.duration_s, options.inputs)
    elif options.mode == "run":
        run(options.inputs, options.epochs, options.out)
    else:
        heap(options.inputs, options.epochs)


if __name__ == "__main__":
    main()
