"""The graph's start and track epoch by epoch: sensing's reference, the waiting start fits, the learned error model.

Usage::

    python docs/scripts/graph_probe.py SCENARIO RUN [--seed S] [--every 5] [--true-cue] [--known-carrier]
        [--graph JSON]

``SCENARIO`` is a tune-half file, another scenario file that is not in the check half (``scenarios/city.yaml``) or
a variant of ``docs/scripts/nlos_fast_variants.py`` / ``docs/scripts/coverage_variants.py``; the seed used must be
below 100 (docs/suite.md, "The rule": pass ``--seed`` for a file whose own seed is higher). ``--true-cue`` gives
the receivers the true propagation as their cue; ``--known-carrier`` (tune files) removes the carrier offset
and tells the trackers so (as ``docs/scripts/batch_to_time.py``); ``--graph`` overrides fields of
``estimation.graph`` (JSON).

Every ``--every`` seconds, and at the graph's first estimate, it prints, while the graph waits to start: the
reference sensing normalises the powers with (``Pipeline.reference``: its source and its distance from the truth),
the rows of that epoch sensing judges wrongly (NLOS against LOS/OLOS), and the last start attempt's fit (error,
worst-direction std, variance factor, ambiguity) with the reason it was refused; once started: the graph's error,
std (per axis, the root of half the trace), NEES and carrier-offset error, and the learned error model (LOS scale,
inlier share, NLOS white std, bias std and walk, velocity share).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import batch_to_time
import coverage_variants
import nlos_fast_variants

from sdftrack.estimate.pipeline import Pipeline
from sdftrack.evaluate.scoring import tracking_context
from sdftrack.methods import GRAPH
from sdftrack.scenario.load import load_scenario
from sdftrack.scenario.schema import Scenario
from sdftrack.simulate.run import simulate
from sdftrack.types import Propagation


def _scenario(name: str, seed: int | None, known_carrier: bool):
    if name in coverage_variants.VARIANTS:
        scenario = coverage_variants.variant(name)
    elif name in nlos_fast_variants.VARIANTS:
        scenario = nlos_fast_variants.VARIANTS[name](Path("scenarios/suite"))
    else:
        scenario = load_scenario(Path(name))
        if scenario.suite is not None and scenario.suite.split == "check":
            raise SystemExit(f"{name}: the check half is only measured (docs/suite.md, 'The rule')")
    if known_carrier:
        if scenario.suite is None or scenario.suite.split != "tune":
            raise SystemExit("--known-carrier: tune-half files only")
        options = argparse.Namespace(
            ideal=False, straight=False, constant_offset=False, known_carrier=True, all_los=False,
            offset_walk=None, graph="{}",
        )  # fmt: skip
        scenario = batch_to_time._variant(Path(name), options)
    return coverage_variants.with_tune_seed(scenario, seed, name)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario")
    parser.add_argument("run", type=int)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--every", type=float, default=5.0)
    parser.add_argument("--true-cue", action="store_true")
    parser.add_argument("--known-carrier", action="store_true")
    parser.add_argument("--graph", default="{}", help="fields of estimation.graph to override (JSON)")
    args = parser.parse_args()
    scenario = _scenario(args.scenario, args.seed, args.known_carrier)
    overrides = json.loads(args.graph)
    if overrides:
        estimation = scenario.estimation
        graph_spec = estimation.graph.model_copy(update=overrides)
        scenario = Scenario.model_validate(
            scenario.model_copy(update={"estimation": estimation.model_copy(update={"graph": graph_spec})}).model_dump()
        )
    context = tracking_context(scenario)
    simulation = simulate(scenario, args.run)
    rows, truth = simulation.measurements, simulation.truth
    if args.true_cue:
        rows = dataclasses.replace(rows, propagation_cue=np.asarray(simulation.true_propagation, dtype=np.int64))
    pipeline = Pipeline(context, [GRAPH])
    graph = next(estimator for stage, estimator in pipeline._stages if stage.name == GRAPH)
    true_states = np.asarray(simulation.true_propagation)
    start, next_print, started = 0, -np.inf, False
    for time_s, epoch_rows in rows.epochs():
        estimates, sensed = pipeline.step(time_s, epoch_rows)
        true = true_states[start : start + len(epoch_rows)]
        start += len(epoch_rows)
        first = GRAPH in estimates and not started
        started = started or GRAPH in estimates
        if time_s < next_print and not first:  # the first estimate is always printed
            continue
        next_print = time_s + args.every
        at = int(np.argmin(np.abs(truth.time_s - time_s)))
        position = truth.emitter_position_m[at, :2]
        estimate = estimates.get(GRAPH)
        if estimate is None:
            # (builds before session 11 keep it private)
            reference = getattr(pipeline, "reference", getattr(pipeline, "_reference", None))
            where = (
                "-"
                if reference is None
                else f"{reference.source} {np.linalg.norm(reference.position_at(time_s) - position):7.1f} m"
            )
            wrong = int(np.sum((sensed == Propagation.NLOS) != (true == Propagation.NLOS)))
            waiting = graph.start_estimate() if hasattr(graph, "start_estimate") else None
            fit = graph._waiting[1] if getattr(graph, "_waiting", None) is not None else None
            fitted = "no fit" if fit is None else (
                f"fit {np.linalg.norm(fit.state[:2] - position):7.1f} m std {fit.position_std_m:7.1f} m "
                f"factor {fit.variance_factor:5.2f} ambiguity {fit.ambiguity_cost:8.3g}"
                f"{'' if waiting is not None else ' (not a reference)'}"
            )  # fmt: skip
            judged = f"wrong {wrong}/{len(epoch_rows)}"
            print(f"{time_s:7.1f} waiting  reference {where}  {judged}  {fitted}  | {graph._not_started[:80]}")
            continue
        error = estimate.position_m - position
        covariance = estimate.covariance[:2, :2]
        offset = estimate.carrier_offset_hz - truth.carrier_offset_hz[at]
        model = graph.book.error_model
        std = np.sqrt(np.trace(covariance) / 2)
        nees = error @ np.linalg.solve(covariance, error)
        print(
            f"{time_s:7.1f} tracking error {np.linalg.norm(error):7.1f} m std {std:6.1f} m NEES {nees:6.1f} "
            f"offset error {offset:+6.2f} Hz | LOS scale {model.los_scale:.2f} inlier share {model.inlier_share:.3f} "
            f"NLOS white {model.nlos_white_sigma_hz:.2f} Hz bias {model.nlos_bias_sigma_hz:.2f} Hz "
            f"walk {model.nlos_walk_hz_per_sqrt_s:.3f} Hz/sqrt(s) velocity share {model.nlos_velocity_share:.2f}"
        )


if __name__ == "__main__":
    main()
