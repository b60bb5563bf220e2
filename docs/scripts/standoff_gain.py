"""Closed-loop error against the guidance's stand-off gain (docs/city.md, "Stand-off gain").

Usage::

    python docs/scripts/standoff_gain.py --gains 0,0.5,1,2 --seed 6 [--duration-s 300] [--runs 2]

Runs city.yaml (cut to ``--duration-s``) with ``guidance.enabled`` and each ``standoff_sigma_gain``,
windowed methods only, and prints the time-averaged error of the arithmetic and weighted means [m]
and their share of epochs with the truth inside 2σ. The open loop of the same seeds:
``docs/scripts/city_open_vs_closed.py --runs 2 --duration-s 300 --seed S``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sdftrack.evaluate.runner import evaluate
from sdftrack.scenario.load import load_scenario

CITY = Path(__file__).resolve().parents[2] / "scenarios" / "city.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gains", default="0,0.5,1,2")
    parser.add_argument("--seed", type=int, default=6)
    parser.add_argument("--duration-s", type=float, default=300.0)
    parser.add_argument("--runs", type=int, default=2)
    args = parser.parse_args()
    scenario = load_scenario(CITY).model_copy(update={"duration_s": args.duration_s, "seed": args.seed})
    print(f"city.yaml, {args.duration_s:g} s, seed {args.seed}, {args.runs} runs")
    print(f"{'gain':>6s}{'arithmetic':>12s}{'weighted':>10s}{'in 2σ (a/w)':>14s}")
    for gain in (float(g) for g in args.gains.split(",")):
        guidance = scenario.guidance.model_copy(update={"enabled": True, "standoff_sigma_gain": gain})
        steered = scenario.model_copy(update={"guidance": guidance})
        methods = evaluate(steered, ["windowed", "arithmetic", "weighted"], runs=args.runs).summary()["methods"]
        a, w = methods["arithmetic"], methods["weighted"]
        cover = f"{a['inside_two_sigma']:.2f}/{w['inside_two_sigma']:.2f}"
        print(f"{gain:6g}{a['mean_error_m']:12.1f}{w['mean_error_m']:10.1f}{cover:>14s}")


if __name__ == "__main__":
    main()
