"""Heavy-NLOS and fast-emitter-few-UAVs variants of tune scenarios, and what the graph and sensing do on them.

Usage::

    python docs/scripts/nlos_fast_variants.py [--runs 2]
        [--variants heavy,heavy-constant,fast-t03,fast-t04,corners-spell]
        [--suite scenarios/suite] [--methods graph,smoother] [--json OUT.json] [--sensing '{"smoothing": 5}'] [--seed S]

Each variant is built from a tune-half file (docs/suite.md, "The rule": tune half, seeds below
100; a check-half file is refused):

- ``heavy`` (from t02-stopgo-5uav-spell): 8 UAVs (t02's five and three of them turned 180° about
  the origin), about 60 % of the rows NLOS from per-UAV schedules drawn once (mean LOS stretch 20 s,
  NLOS 24 s, a LOS stretch OLOS with probability 0.3, seed 7) with every UAV NLOS from 150 to
  210 s, the NLOS loss 10 dB (OLOS stays 6 dB); t02's stop-and-go emitter and random-walk bias.
  ``heavy-constant``: the same with one constant bias per stretch.
- ``fast-t03`` (from t03-corners-uturn-3uav): its three UAVs and drifting, unknown carrier, the
  emitter at 25 m/s looping its route. ``fast-t04`` (from t04-fast-8uav-multipath): its 25 m/s
  ring road with three of its eight UAVs (U1, U4, U7) and t03's drifting, unknown carrier.
- ``corners-spell`` (from t03-corners-uturn-3uav, session 9): five UAVs (t03's three and two of them
  turned 180°), per-UAV schedules drawn once (mean LOS stretch 70 s, NLOS 30 s, a LOS stretch OLOS
  with probability 0.25, as t03's Markov chain; seed 11) with every UAV NLOS from 150 to 190 s, the
  emitter at 12 m/s (its U-turn comes about 2 s after the spell), the carrier offset constant and unknown.

``--sensing`` overrides fields of ``estimation.sensing`` (JSON). It prints, per variant: NLOS
share, recall, false alarms, the graph's and smoother's RMSE over the PCRLB, the graph's share of
epochs and of them inside 2σ.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sdftrack.evaluate.runner import evaluate
from sdftrack.scenario.load import load_scenario
from sdftrack.scenario.schema import Scenario, ScheduleEntry

#: The all-NLOS minute of the heavy variants [s].
SPELL_S = (150.0, 210.0)


def _tune(path: Path) -> Scenario:
    scenario = load_scenario(path)
    if scenario.suite is None or scenario.suite.split != "tune":
        raise SystemExit(f"{path}: variants are built from tune-half files only (docs/suite.md, 'The rule')")
    if scenario.seed >= 100:
        raise SystemExit(f"{path}: seed {scenario.seed} is 100 or above; variants use seeds below 100")
    return scenario


def _update(model, **fields):
    return model.model_copy(update=fields)


def _valid(scenario: Scenario) -> Scenario:
    """The variant validated as a scenario file would be."""
    return Scenario.model_validate(scenario.model_dump())


def _schedule(
    rng: np.random.Generator,
    duration_s: float,
    spell_s: tuple[float, float],
    means_s: tuple[float, float] = (20.0, 24.0),
    olos_share: float = 0.3,
    nlos_first: float = 0.6,
) -> list[ScheduleEntry]:
    """A schedule of alternating stretches (mean LOS/OLOS and NLOS lengths ``means_s``, default 20 and 24 s;
    a LOS one OLOS with probability ``olos_share``, as the tune half's Markov scenarios), NLOS over ``spell_s``."""
    seconds = int(duration_s)
    state = np.zeros(seconds, dtype=int)  # 0 LOS, 1 OLOS, 2 NLOS
    t, nlos = 0, bool(rng.random() < nlos_first)
    while t < seconds:
        length = max(3, int(rng.exponential(means_s[1] if nlos else means_s[0])))
        state[t : t + length] = 2 if nlos else int(rng.random() < olos_share)
        t, nlos = t + length, not nlos
    state[int(spell_s[0]) : int(spell_s[1])] = 2
    entries, start = [], 0
    for k in range(1, seconds + 1):
        if k == seconds or state[k] != state[start]:
            entries.append(ScheduleEntry(state=("LOS", "OLOS", "NLOS")[state[start]], until_s=float(k)))
            start = k
    return entries


def _turned_copies(base: Scenario, count: int) -> list:
    """The first ``count`` UAVs of ``base`` turned 180° about the origin, as new UAVs numbered after the fleet."""
    return [
        _update(
            uav,
            id=f"U{len(base.uavs) + i + 1}",
            start_m=(-uav.start_m[0], -uav.start_m[1]),
            waypoints_m=[(-x, -y) for x, y in uav.waypoints_m],
        )
        for i, uav in enumerate(base.uavs[:count])
    ]


def heavy(suite: Path, bias_kind: str | None = None) -> Scenario:
    base = _tune(suite / "t02-stopgo-5uav-spell.yaml")
    turned = _turned_copies(base, 3)
    rng = np.random.default_rng(7)
    uavs = [_update(u, schedule=_schedule(rng, base.duration_s, SPELL_S)) for u in [*base.uavs, *turned]]
    measurement = base.measurement
    power = _update(measurement.power, nlos_excess_loss_db=10.0)
    nlos = measurement.nlos if bias_kind is None else _update(measurement.nlos, bias_kind=bias_kind)
    name = f"{base.name}-heavy" + ("" if bias_kind is None else f"-{bias_kind}")
    return _valid(_update(base, name=name, uavs=uavs, measurement=_update(measurement, power=power, nlos=nlos)))


def fast_t03(suite: Path) -> Scenario:
    base = _tune(suite / "t03-corners-uturn-3uav.yaml")
    route = _update(base.emitter.route, speed_mps=25.0, loop=True)
    return _valid(_update(base, name=f"{base.name}-fast", emitter=_update(base.emitter, route=route)))


def fast_t04(suite: Path) -> Scenario:
    base = _tune(suite / "t04-fast-8uav-multipath.yaml")
    drifting = _tune(suite / "t03-corners-uturn-3uav.yaml")
    uavs = [u for u in base.uavs if u.id in {"U1", "U4", "U7"}]
    emitter = _update(base.emitter, carrier_offset=drifting.emitter.carrier_offset)
    estimation = _update(base.estimation, carrier_offset_sigma_hz=drifting.estimation.carrier_offset_sigma_hz)
    return _valid(_update(base, name=f"{base.name}-3uav-drift", uavs=uavs, emitter=emitter, estimation=estimation))


def corners_spell(suite: Path) -> Scenario:
    base = _tune(suite / "t03-corners-uturn-3uav.yaml")
    turned = _turned_copies(base, 2)
    rng = np.random.default_rng(11)
    schedules = [_schedule(rng, base.duration_s, (150.0, 190.0), (70.0, 30.0), 0.25, 0.0) for _ in range(5)]
    uavs = [_update(u, schedule=schedule) for u, schedule in zip([*base.uavs, *turned], schedules, strict=True)]
    propagation = base.propagation.model_copy(update={"model": "schedule"})
    route = _update(base.emitter.route, speed_mps=12.0)
    offset = _update(base.emitter.carrier_offset, drift_hz_per_s=0.0, random_walk_hz_per_sqrt_s=0.0)
    emitter = _update(base.emitter, route=route, carrier_offset=offset)
    name = f"{base.name}-5uav-spell"
    return _valid(_update(base, name=name, uavs=uavs, propagation=propagation, emitter=emitter))


def _share(value: float | None) -> str:
    return "-" if value is None else f"{value:.3g}"


VARIANTS = {
    "heavy": heavy,
    "heavy-constant": lambda suite: heavy(suite, "constant"),
    "fast-t03": fast_t03,
    "fast-t04": fast_t04,
    "corners-spell": corners_spell,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--suite", default="scenarios/suite")
    parser.add_argument("--methods", default="graph,smoother")
    parser.add_argument("--json", default=None, help="write each variant's summary here")
    parser.add_argument("--sensing", default="{}", help="fields of estimation.sensing to override (JSON)")
    parser.add_argument("--seed", type=int, default=None, help="every variant's seed (below 100: the tune rule)")
    args = parser.parse_args()
    if args.seed is not None and args.seed >= 100:
        raise SystemExit(f"--seed {args.seed}: tune on seeds below 100 (docs/suite.md, 'The rule')")
    out = {}
    for name in args.variants.split(","):
        scenario = VARIANTS[name](Path(args.suite))
        if args.seed is not None:
            scenario = _update(scenario, seed=args.seed)
        overrides = json.loads(args.sensing)
        if overrides:
            sensing = _update(scenario.estimation.sensing, **overrides)
            scenario = _valid(_update(scenario, estimation=_update(scenario.estimation, sensing=sensing)))
        summary = evaluate(scenario, args.methods.split(","), runs=args.runs).summary()
        out[name] = summary
        sensed, methods = summary["nlos_sensing"], summary["methods"]
        graph, smoother = methods.get("graph", {}), methods.get("smoother", {})
        nlos = sensed["nlos_sensed_nlos"] + sensed["nlos_sensed_los"]
        share = nlos / (nlos + sensed["los_sensed_nlos"] + sensed["los_sensed_los"])
        print(
            f"{name:15s} NLOS share {share:.2f} recall {_share(sensed['recall'])} "
            f"false alarms {_share(sensed['false_alarm_rate'])} | graph/bound {_share(graph.get('rmse_over_bound'))} "
            f"epochs {_share(graph.get('coverage'))} in 2σ {_share(graph.get('inside_two_sigma'))} "
            f"| smoother/bound {_share(smoother.get('rmse_over_bound'))}",
            flush=True,
        )
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
