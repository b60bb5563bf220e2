"""The online graph's 2σ coverage and RMSE/bound on tune scenarios and harder variants of them (docs/graph.md).

Usage::

    python docs/scripts/coverage_variants.py [--runs 2] [--variants t04,t05-poor,...] [--seed S]

Each variant is a tune-half file (scenarios/suite/t*.yaml) changed as its entry in ``VARIANTS`` says;
the ones named ``*-poor*`` are the regime of a poor receiver (LOS std 1 Hz, OLOS 1.5 Hz) with receivers
dropping out and joining late, 2-4 UAVs and a 15 m/s emitter. Seeds stay below 100 (the tune rule,
docs/suite.md): a check-half file is refused, and so is ``--seed`` (every variant's seed replaced) of 100 or
above. Prints per variant the graph's RMSE / bound, its share of
epochs inside the 2σ ellipse, and the learned LOS std over the nominal one.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sdftrack.evaluate.runner import evaluate
from sdftrack.scenario.load import load_scenario
from sdftrack.scenario.schema import Scenario

SUITE = Path(__file__).resolve().parents[2] / "scenarios" / "suite"


def _poor_receiver(scenario: Scenario) -> Scenario:
    """LOS std 1 Hz, OLOS 1.5 Hz (t04's receiver)."""
    measurement = scenario.measurement
    update = {
        "los": measurement.los.model_copy(update={"sigma_hz": 1.0}),
        "olos": measurement.olos.model_copy(update={"sigma_hz": 1.5}),
    }
    return scenario.model_copy(update={"measurement": measurement.model_copy(update=update)})


#: A long straight first leg (133 s at 15 m/s: the straight-track start fit has a window without a corner),
#: then two corners.
LONG_LEGS_M = [(-1000.0, -400.0), (1000.0, -400.0), (1000.0, 400.0), (-400.0, 400.0)]


def _speed(scenario: Scenario, speed_mps: float) -> Scenario:
    route = scenario.emitter.route.model_copy(update={"speed_mps": speed_mps, "waypoints_m": LONG_LEGS_M})
    return scenario.model_copy(update={"emitter": scenario.emitter.model_copy(update={"route": route})})


def _uavs(scenario: Scenario, keep: list[str], outages: list[dict]) -> Scenario:
    """Keep the UAVs ``keep`` with the given outages (``{uav, from_s, until_s}``)."""
    uavs = [u for u in scenario.uavs if u.id in keep]
    spec_type = type(scenario.measurement.outages[0]) if scenario.measurement.outages else None
    made = [spec_type(**o) if spec_type else o for o in outages]
    measurement = scenario.measurement.model_copy(update={"outages": made})
    return scenario.model_copy(update={"uavs": uavs, "measurement": measurement})


def _t05(keep, outages, speed_mps=15.0, seed=None):
    def build(base: Scenario) -> Scenario:
        scenario = _speed(_uavs(_poor_receiver(base), keep, outages), speed_mps)
        return scenario.model_copy(update={"seed": seed}) if seed is not None else scenario

    return "t05-dropouts-5uav", build


#: name -> (tune file stem, builder).
VARIANTS = {
    "t04": ("t04-fast-8uav-multipath", lambda s: s),
    "t05": ("t05-dropouts-5uav", lambda s: s),
    "t05-poor": ("t05-dropouts-5uav", _poor_receiver),
    "t05-poor-4uav": _t05(
        ["U1", "U2", "U3", "U4"],
        [{"uav": "U4", "until_s": 120}, {"uav": "U2", "from_s": 100, "until_s": 190}],
    ),
    "t05-poor-3uav": _t05(
        ["U1", "U3", "U4"],
        [{"uav": "U4", "until_s": 90}, {"uav": "U3", "from_s": 150, "until_s": 220}],
        seed=51,
    ),
    "t05-poor-3uav-late": _t05(
        ["U1", "U2", "U5"],
        [{"uav": "U5", "until_s": 150}, {"uav": "U1", "from_s": 60, "until_s": 100}],
        seed=52,
    ),
}


def variant(name: str, seed: int | None = None) -> Scenario:
    """The scenario of variant ``name`` (a tune file changed), with ``seed`` if given; refuses anything but the tune
    half and its seeds."""
    stem, build = VARIANTS[name]
    base = load_scenario(SUITE / f"{stem}.yaml")
    if base.suite is None or base.suite.split != "tune":
        raise SystemExit(f"{stem}: only tune-half files are varied (docs/suite.md, the rule)")
    return with_tune_seed(build(base).model_copy(update={"name": f"{base.name}[{name}]"}), seed, name)


def with_tune_seed(scenario: Scenario, seed: int | None, name: str) -> Scenario:
    """``scenario`` with ``seed`` if given; refuses a seed of 100 or above (the check seeds, docs/suite.md)."""
    if seed is not None:
        scenario = scenario.model_copy(update={"seed": seed})
    if scenario.seed >= 100:
        raise SystemExit(f"{name}: seed {scenario.seed} is 100 or above; tune on seeds below 100 (pass --seed)")
    return scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--seed", type=int, default=None, help="every variant's seed (below 100)")
    args = parser.parse_args()
    print(f"{'variant':<22s}{'graph/bound':>12s}{'RMSE [m]':>10s}{'in 2σ':>8s}{'smoother/bound':>16s}")
    for name in args.variants.split(","):
        summary = evaluate(variant(name, args.seed), ["graph", "smoother"], runs=args.runs).summary()
        nan = float("nan")
        graph = {k: nan if v is None else v for k, v in summary["methods"].get("graph", {}).items()}
        smoother = {k: nan if v is None else v for k, v in summary["methods"].get("smoother", {}).items()}
        print(
            f"{name:<22s}{graph.get('rmse_over_bound', float('nan')):12.2f}{graph.get('rmse_m', float('nan')):10.1f}"
            f"{100 * graph.get('inside_two_sigma', float('nan')):7.1f}%"
            f"{smoother.get('rmse_over_bound', float('nan')):16.2f}  epochs {100 * graph.get('coverage', nan):.0f}%"
        )


if __name__ == "__main__":
    main()
