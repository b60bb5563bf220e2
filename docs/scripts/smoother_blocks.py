"""The batch smoother in blocks against the whole-record solve: memory of ``finish()`` and the estimates' difference.

Usage::

    python docs/scripts/graph_at_scale.py record --duration-s 7200 --inputs /tmp/inputs7200.pkl
    python docs/scripts/smoother_blocks.py /tmp/inputs7200.pkl [--hours 1] [--against whole|end]

Runs the online graph over the recorded graph inputs (``graph_at_scale.py record``: paper.yaml stretched,
run 0), then ``finish()`` in a child process per mode: ``block`` (the build's ``smoother_block_s`` and
overlap, solved during the run), ``end`` (the same blocks, all solved at the end:
``smoother_blocks_during_run`` off) and ``whole`` (``smoother_block_s`` raised past the record). Prints each
mode's CPU seconds and RSS before ``finish()`` and the peak during it (the high-water mark reset before it),
then per ``--hours`` of the record the difference of ``block``'s smoothed positions over the std of the
``--against`` mode's (default ``whole``).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import itertools
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def status_mb(field: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def child(inputs: Path, mode: str, out: Path) -> None:
    from sdftrack.estimate.graph import GraphFusion

    context, recorded = pickle.loads(inputs.read_bytes())
    update = {"whole": {"smoother_block_s": 1e12}, "end": {"smoother_blocks_during_run": False}}.get(mode)
    if update is not None:
        graph = context.spec.graph.model_copy(update=update)
        context = dataclasses.replace(context, spec=context.spec.model_copy(update={"graph": graph}))
    fusion = GraphFusion(context)
    for epoch in recorded:
        fusion.step(epoch)
    del recorded
    gc.collect()
    before_mb = status_mb("VmRSS")
    Path("/proc/self/clear_refs").write_text("5")  # resets VmHWM to the current RSS: the peak is finish()'s
    start = time.process_time()
    track = fusion.finish()["smoother"]
    cpu_s = time.process_time() - start
    peak_mb = status_mb("VmHWM")
    print(f"{mode}: finish() {cpu_s:.1f} s CPU; RSS before {before_mb:.0f} MB, peak during it {peak_mb:.0f} MB "
          f"(+{peak_mb - before_mb:.0f} MB)")  # fmt: skip
    np.savez(out, time_s=track.time_s, state=track.state, covariance=track.covariance)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("inputs", type=Path)
    parser.add_argument("--hours", type=float, default=1.0, help="Length of each row of the difference table [h].")
    parser.add_argument("--against", choices=["whole", "end"], default="whole", help="The reference mode.")
    parser.add_argument("--child", choices=["block", "end", "whole"], help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.inputs, args.child, args.out)
        return
    with tempfile.TemporaryDirectory() as folder:
        tracks = {}
        for mode in ("block", args.against):
            out = Path(folder) / f"{mode}.npz"
            subprocess.run([sys.executable, __file__, str(args.inputs), "--child", mode, "--out", str(out)], check=True)
            tracks[mode] = np.load(out)
        block, whole = tracks["block"], tracks[args.against]
        if not np.array_equal(block["time_s"], whole["time_s"]):
            raise SystemExit("the two tracks have different epochs")
        difference = np.abs(block["state"][:, :2] - whole["state"][:, :2])
        whole_std = np.sqrt(np.einsum("kii->ki", whole["covariance"][:, :2, :2]))
        block_std = np.sqrt(np.einsum("kii->ki", block["covariance"][:, :2, :2]))
        time_s = block["time_s"]
        name = args.against
        print(f"| hours | |block - {name}| / {name} std: median | max | block std / {name} std: median ", end="")
        print(f"| {name} std [m] |")
        print("|---|---:|---:|---:|---:|")
        edges = np.arange(time_s[0], time_s[-1] + args.hours * 3600, args.hours * 3600)
        for low, high in itertools.pairwise(edges):
            inside = (time_s >= low) & (time_s < high)
            ratio = difference[inside] / whole_std[inside]
            print(
                f"| {low / 3600:.1f}-{high / 3600:.1f} | {np.median(ratio):.3g} | {ratio.max():.3g} | "
                f"{np.median(block_std[inside] / whole_std[inside]):.3f} | {np.median(whole_std[inside]):.3g} |"
            )


if __name__ == "__main__":
    main()
