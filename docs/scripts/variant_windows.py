"""The online graph's error against the bound in 20 s windows, on a tune-half file or variant, with overrides.

Usage::

    python docs/scripts/variant_windows.py VARIANT_OR_TUNE_FILE RUNS [--seed S] [--true-cue]
        [--graph JSON] [--nlos JSON] [--quiet]

``VARIANT_OR_TUNE_FILE`` is a variant of ``docs/scripts/nlos_fast_variants.py`` (``heavy``, ``heavy-constant``,
``corners-spell``, ...) or of ``docs/scripts/coverage_variants.py`` (``t05-poor-3uav``, ...) or a tune-half
scenario file (a check-half file is refused, docs/suite.md "The rule").
``--seed`` replaces the scenario's seed (below 100, the tune side's); ``--true-cue`` gives the receivers
the true propagation state as their cue (sensing then has nothing to
find); ``--graph`` overrides fields of ``estimation.graph`` and ``--nlos`` of ``measurement.nlos`` (JSON).
Prints per run and 20 s window the RMS of the graph's and the smoother's errors, the bound's RMS and the
graph's share inside 2σ, then the totals over the runs (graph and smoother RMSE over the bound's RMS on the
same epochs, the graph's 2σ coverage and its share of epochs), as ``sdftrack evaluate`` computes them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import coverage_variants
import nlos_fast_variants as variants

from sdftrack.estimate.pipeline import run_methods
from sdftrack.evaluate.scoring import score_run, tracking_context
from sdftrack.simulate.run import simulate

WINDOW_S = 20


def _scenario(name: str, graph: dict, nlos: dict, seed: int | None):
    if name.endswith(".yaml"):
        scenario = variants._tune(Path(name))
    elif name in coverage_variants.VARIANTS:
        scenario = coverage_variants.variant(name)
    else:
        scenario = variants.VARIANTS[name](Path("scenarios/suite"))
    estimation, measurement = scenario.estimation, scenario.measurement
    if graph:
        estimation = variants._update(estimation, graph=variants._update(estimation.graph, **graph))
    if nlos:
        measurement = variants._update(measurement, nlos=variants._update(measurement.nlos, **nlos))
    if seed is not None:
        if not 0 <= seed < 100:
            raise SystemExit(f"--seed {seed}: variants use seeds below 100 (docs/suite.md, 'The rule')")
        scenario = variants._update(scenario, seed=seed)
    return variants._valid(variants._update(scenario, estimation=estimation, measurement=measurement))


def _rms(values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(values**2))) if len(values) else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario")
    parser.add_argument("runs", type=int)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--true-cue", action="store_true")
    parser.add_argument("--graph", default="{}")
    parser.add_argument("--nlos", default="{}")
    parser.add_argument("--quiet", action="store_true", help="the totals only")
    args = parser.parse_args()
    scenario = _scenario(args.scenario, json.loads(args.graph), json.loads(args.nlos), args.seed)
    context = tracking_context(scenario)
    graph, smoother, bound, inside = [], [], [], []
    for run in range(args.runs):
        simulation = simulate(scenario, run)
        rows = simulation.measurements
        if args.true_cue:
            rows = dataclasses.replace(rows, propagation_cue=np.asarray(simulation.true_propagation, dtype=np.int64))
        result = score_run(run, simulation, run_methods(rows, context, ["graph", "smoother"]), context)
        time_s = simulation.truth.time_s
        empty = np.full(len(time_s), np.nan)
        errors = result.errors_m.get("graph", empty)
        smoothed = result.errors_m.get("smoother", empty)
        held = result.inside_two_sigma.get("graph", empty)
        graph.append(errors), smoother.append(smoothed), bound.append(result.bound_m), inside.append(held)
        if args.quiet:
            continue
        print(f"run {run}")
        for start in range(0, int(time_s[-1]) + 1, WINDOW_S):
            window = (time_s >= start) & (time_s < start + WINDOW_S)
            share = float(np.nanmean(held[window])) if np.isfinite(held[window]).any() else float("nan")
            print(
                f"  {start:5d} s  graph {_rms(errors[window]):7.1f} m  smoother {_rms(smoothed[window]):7.1f} m"
                f"  bound {_rms(result.bound_m[window]):6.1f} m  in 2σ {share:.2f}"
            )
    graph, smoother, bound, inside = map(np.array, (graph, smoother, bound, inside))
    covered = np.isfinite(graph)
    print(
        f"total: graph/bound {_rms(graph) / _rms(bound[covered]):.2f}  smoother/bound "
        f"{_rms(smoother) / _rms(bound[np.isfinite(smoother)]):.2f}  graph in 2σ {np.nanmean(inside):.3f}"
        f"  graph epochs {covered.mean():.3f}"
    )


if __name__ == "__main__":
    main()
