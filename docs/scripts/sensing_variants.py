"""NLOS sensing's recall and false alarms, and the graph, on a scenario and variants of it (docs/suite.md).

Usage::

    python docs/scripts/sensing_variants.py SCENARIO.yaml [--runs 2] [--nlos-loss-db 10,12,16]
        [--sensing '{"hysteresis_db": 1.0}']

For each NLOS excess loss (``measurement.power.nlos_excess_loss_db``; ``keep``: the scenario's own)
it runs the graph and what it needs over runs 0..N-1 and prints the NLOS recall, the false-alarm
rate (OLOS counted as LOS), the graph's RMSE over the PCRLB and its share of epochs inside 2σ.
``--sensing`` overrides fields of ``estimation.sensing`` (JSON). Tune on the tune half and on seeds
below 100 only (docs/suite.md, "The rule").
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sdftrack.evaluate.runner import evaluate
from sdftrack.scenario.load import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario")
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--nlos-loss-db", default="keep")
    parser.add_argument("--sensing", default="{}")
    args = parser.parse_args()
    base = load_scenario(Path(args.scenario))
    if base.suite is not None and base.suite.split == "check":
        raise SystemExit("a check-half scenario is only measured by the suite, never swept (docs/suite.md)")
    overrides = json.loads(args.sensing)
    for loss in args.nlos_loss_db.split(","):
        scenario = base
        if loss != "keep":
            power = scenario.measurement.power.model_copy(update={"nlos_excess_loss_db": float(loss)})
            measurement = scenario.measurement.model_copy(update={"power": power})
            scenario = scenario.model_copy(update={"measurement": measurement})
        if overrides:
            sensing = scenario.estimation.sensing.model_copy(update=overrides)
            scenario = scenario.model_copy(
                update={"estimation": scenario.estimation.model_copy(update={"sensing": sensing})}
            )
        summary = evaluate(scenario, ["graph"], runs=args.runs).summary()
        sensed, graph = summary["nlos_sensing"], summary["methods"].get("graph", {})
        ratio, inside = graph.get("rmse_over_bound", float("nan")), graph.get("inside_two_sigma", float("nan"))
        print(
            f"{base.name} NLOS loss {loss} dB {overrides or ''}: recall {sensed['recall']:.3f}, "
            f"false alarms {sensed['false_alarm_rate']:.3f}, graph/bound {ratio:.2f}, in 2σ {inside:.2f}"
        )


if __name__ == "__main__":
    main()
