"""Compare settings of the factor graph (robust losses, NLOS bias) over Monte Carlo runs: docs/graph.md tables.

Run from the repository root::

    /tmp/venv/bin/python docs/scripts/graph_variants.py                  # 10 runs, about 8 min CPU
    /tmp/venv/bin/python docs/scripts/graph_variants.py --runs 3 --cache /tmp/graph-epochs

The pipeline's sensing and upstream estimates are recorded once per run (as in graph_targets.py, which
this script reuses) and every variant of the online graph runs on the same records. Ratios to the PCRLB
are over the epochs the graph has an estimate, as ``evaluate`` computes ``rmse_over_bound``; the outlier
growth uses the same extra 5 % gross outliers as graph_targets.py.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from graph_targets import ROOT, recorded, run_graph, with_graph, with_outliers

from sdftrack.evaluate.metrics import errors_on_grid, inside_two_sigma_on_grid
from sdftrack.evaluate.pcrlb import measurement_sigma_for_bound, pcrlb_position_m
from sdftrack.scenario.load import load_scenario

#: (label, GraphSpec changes) of the robust-loss table.
LOSSES = [
    ("none", {"robust_loss": "none"}),
    ("huber (1.345, default)", {}),
    ("huber (1.0)", {"robust_threshold": 1.0}),
    ("huber (2.0)", {"robust_threshold": 2.0}),
    ("cauchy (2.385)", {"robust_loss": "cauchy", "robust_threshold": 2.385}),
    ("cauchy (3.5)", {"robust_loss": "cauchy", "robust_threshold": 3.5}),
    ("geman_mcclure (1.0, the old default)", {"robust_loss": "geman_mcclure", "robust_threshold": 1.0}),
    ("geman_mcclure (2.0)", {"robust_loss": "geman_mcclure", "robust_threshold": 2.0}),
    ("dcs (1.0)", {"robust_loss": "dcs", "robust_threshold": 1.0}),
    ("tukey (4.685)", {"robust_loss": "tukey", "robust_threshold": 4.685}),
]
#: (label, GraphSpec changes) of the NLOS-bias table (paper.yaml).
NLOS = [
    ("default (bias per stretch, 10 Hz prior, 2 Hz/sqrt(s) walk in 5 s blocks, look-back 5 s)", {}),
    ("no bias variables", {"nlos_bias": False}),
    ("constant bias per stretch (walk 0)", {"nlos_bias_walk_hz_per_sqrt_s": 0.0}),
    ("no look-back", {"nlos_lookback_s": 0.0}),
    ("bias prior 4 Hz", {"nlos_bias_prior_hz": 4.0}),
    ("bias prior 15 Hz", {"nlos_bias_prior_hz": 15.0}),
]


def score(records, changes: dict, outliers: bool) -> dict[str, float]:
    """Online RMSE [m], its ratio and the mean error's ratio to the PCRLB, share inside 2 sigma, outlier growth."""
    errors, dirty_errors, inside, bounds = [], [], [], []
    for run, (simulation, context, inputs, bound) in records.items():
        variant = with_graph(context, **changes)
        track, _ = run_graph(variant, inputs, label=f"run {run}")
        errors.append(errors_on_grid(track, simulation.truth))
        inside.append(inside_two_sigma_on_grid(track, simulation.truth))
        bounds.append(bound)
        if outliers:
            dirty, _ = run_graph(variant, with_outliers(inputs, run), label=f"run {run} outliers")
            dirty_errors.append(errors_on_grid(dirty, simulation.truth))
    errors = np.array(errors)
    covered = np.isfinite(errors)
    bound = np.broadcast_to(np.sqrt(np.mean(np.array(bounds) ** 2, axis=0)), errors.shape)[covered]
    rmse = float(np.sqrt(np.mean(errors[covered] ** 2)))
    out = {
        "rmse": rmse,
        "rmse_ratio": rmse / float(np.sqrt(np.mean(bound**2))),
        "mean_ratio": float(np.mean(errors[covered])) / float(np.mean(bound)),
        "inside": float(np.nanmean(inside)),
    }
    if outliers:
        dirty = np.array(dirty_errors)
        out["growth"] = float(np.sqrt(np.nanmean(dirty**2))) / rmse - 1
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10, help="number of Monte Carlo runs (runs 0 .. runs-1)")
    parser.add_argument("--cache", type=Path, default=None, help="directory keeping the recorded epochs")
    args = parser.parse_args()
    if args.cache is not None:
        args.cache.mkdir(parents=True, exist_ok=True)
    records = {}
    for name in ("paper", "paper-los"):
        scenario = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
        records[name] = {}
        for run in range(args.runs):
            simulation, context, inputs = recorded(scenario, run, args.cache)
            sigma = measurement_sigma_for_bound(simulation)
            bound = pcrlb_position_m(simulation.truth, simulation.measurements, sigma, context)
            records[name][run] = (simulation, context, inputs, bound)
    print(f"runs 0-{args.runs - 1}\n")
    print("| loss (threshold) | paper RMSE [m] | RMSE / PCRLB | mean / PCRLB | inside | growth, 5 % outliers "
          "| paper-los RMSE [m] | RMSE / PCRLB | inside | growth, 5 % outliers |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label, changes in LOSSES:
        p, q = score(records["paper"], changes, True), score(records["paper-los"], changes, True)
        cells = [label, f"{p['rmse']:.2f}", f"{p['rmse_ratio']:.3f}", f"{p['mean_ratio']:.3f}"]
        cells += [f"{100 * p['inside']:.1f} %", f"{100 * p['growth']:+.1f} %", f"{q['rmse']:.3f}"]
        cells += [f"{q['rmse_ratio']:.3f}", f"{100 * q['inside']:.1f} %", f"{100 * q['growth']:+.1f} %"]
        print("| " + " | ".join(cells) + " |", flush=True)
    print("\n| variant (paper.yaml) | online RMSE [m] | RMSE / PCRLB | mean / PCRLB | inside |")
    print("|---|---|---|---|---|")
    for label, changes in NLOS:
        p = score(records["paper"], changes, False)
        cells = [label, f"{p['rmse']:.2f}", f"{p['rmse_ratio']:.3f}", f"{p['mean_ratio']:.3f}"]
        print("| " + " | ".join([*cells, f"{100 * p['inside']:.1f} %"]) + " |", flush=True)


if __name__ == "__main__":
    main()
