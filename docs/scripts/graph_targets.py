"""Measure the factor-graph targets of docs/graph.md ("Against the targets") over Monte Carlo runs.

Run from the repository root::

    /tmp/venv/bin/python docs/scripts/graph_targets.py              # 10 runs (runs 0-9), about 5 min CPU
    /tmp/venv/bin/python docs/scripts/graph_targets.py --runs 3     # fewer runs
    /tmp/venv/bin/python docs/scripts/graph_targets.py --first 3 --runs 7   # runs 3-9

For every run of scenarios/paper.yaml, scenarios/paper-los.yaml and paper.yaml with an unknown
carrier offset, the pipeline (sensing, windowed, EKF, the mean fusions) runs once and what the graph
stage is given each epoch is recorded; the graph variants then run on those records: the default
graph and smoother, the same with 5 % gross outliers added to every DFS the graph sees (the same rows
for every loss; the upstream estimates stay clean), and the Gaussian-loss graph beside it. Ratios to
the PCRLB are over the epochs the method has an estimate, as ``evaluate`` computes
``rmse_over_bound``. ``--cache DIR`` keeps the recorded epochs between invocations (pickle files).
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
from pathlib import Path

import numpy as np

from sdftrack.estimate.graph import GraphFusion
from sdftrack.estimate.pipeline import stage_inputs
from sdftrack.evaluate.metrics import confusion_counts, errors_on_grid, inside_two_sigma_on_grid
from sdftrack.evaluate.pcrlb import (
    measurement_sigma_for_bound,
    pcrlb_for_simulation,
    pcrlb_position_m,
    true_manoeuvre_epochs,
)
from sdftrack.evaluate.runner import tracking_context
from sdftrack.scenario.load import load_scenario, scenario_from_dict
from sdftrack.simulate.run import simulate
from sdftrack.types import Track

ROOT = Path(__file__).resolve().parents[2]
#: Gross outliers added for the robustness target: share of all DFSs and their std [-, Hz].
OUTLIER_SHARE = 0.05
OUTLIER_SIGMA_HZ = 20.0


def record_graph_inputs(simulation, context) -> list:
    """The EpochInputs the pipeline hands the graph stage (sensing and upstream estimates included)."""
    return stage_inputs(simulation.measurements, context, "graph")


def offset_scenario(scenario):
    """paper.yaml with a 450 Hz transmitter offset drifting as a 0.01 Hz/sqrt(s) walk, trackers told it is unknown."""
    data = scenario.model_dump(mode="json")
    data["emitter"]["carrier_offset"] = {"offset_hz": 450.0, "random_walk_hz_per_sqrt_s": 0.01}
    data["estimation"]["carrier_offset_sigma_hz"] = 1000.0
    data["estimation"]["carrier_offset_walk_hz_per_sqrt_s"] = 0.02
    return scenario_from_dict(data)


def with_outliers(inputs: list, run: int) -> list:
    """The epochs with an extra N(0, 20^2) Hz error on 5 % of all DFSs (fixed rows per run)."""
    rng = np.random.default_rng([8, run])
    out = []
    for epoch in inputs:
        rows = epoch.measurements
        hit = rng.random(len(rows)) < OUTLIER_SHARE
        extra = np.where(hit, OUTLIER_SIGMA_HZ * rng.standard_normal(len(rows)), 0.0)
        measurements = dataclasses.replace(rows, doppler_hz=rows.doppler_hz + extra)
        out.append(dataclasses.replace(epoch, measurements=measurements))
    return out


RESTARTS: list[str] = []


def run_graph(context, inputs, smoother: bool = False, label: str = "") -> tuple[Track, Track | None]:
    """Online track of the graph over the recorded epochs, and the batch smoother's when asked.

    Runs whose online smoother restarted after an ill-posed update (seen with the Gaussian loss and gross
    outliers) are listed in :data:`RESTARTS`.
    """
    fusion = GraphFusion(context)
    online = [out["graph"] for out in map(fusion.step, inputs) if "graph" in out]
    if fusion.restarts:
        RESTARTS.append(f"{label} ({fusion.restarts})")
    track = Track.from_estimates("graph", online)
    return track, (fusion.finish().get("smoother") if smoother else None)


def with_graph(context, **graph):
    """The context with some GraphSpec fields changed."""
    spec = context.spec.model_copy(update={"graph": context.spec.graph.model_copy(update=graph)})
    return dataclasses.replace(context, spec=spec)


@dataclasses.dataclass
class RunRecord:
    """What one run of one scenario gives for the table."""

    bound: np.ndarray
    bound_exact_uav: np.ndarray
    bound_manoeuvre: np.ndarray
    errors: dict[str, np.ndarray]
    inside: dict[str, np.ndarray]
    confusion: dict[str, int]
    offset_error: np.ndarray | None = None


def recorded(scenario, run: int, cache: Path | None):
    context = tracking_context(scenario)
    simulation = simulate(scenario, run)
    path = cache / f"{scenario.name}-{scenario.estimation.carrier_offset_sigma_hz:g}-{run}.pkl" if cache else None
    if path is not None and path.exists():
        inputs = pickle.loads(path.read_bytes())
    else:
        inputs = record_graph_inputs(simulation, context)
        if path is not None:
            path.write_bytes(pickle.dumps(inputs))
    return simulation, context, inputs


def measure_run(scenario, run: int, cache: Path | None = None, outliers: bool = True) -> RunRecord:
    """Every variant of one run of one scenario."""
    simulation, context, inputs = recorded(scenario, run, cache)
    truth = simulation.truth
    bound = pcrlb_for_simulation(simulation, context)  # evaluate's bound
    # The bound for exact UAV states, NLOS biases white (a diagnostic: session 6's bound).
    exact_uav = measurement_sigma_for_bound(simulation, navigation=False)
    bound_exact_uav = pcrlb_position_m(truth, simulation.measurements, exact_uav, context)
    # Conditioned on the true manoeuvre steps of the graph's stop-and-go model (a diagnostic).
    manoeuvres = (true_manoeuvre_epochs(truth), context.spec.graph.manoeuvre_velocity_sigma_mps)
    bound_manoeuvre = pcrlb_for_simulation(simulation, context, manoeuvres=manoeuvres)
    errors, inside = {}, {}
    weighted = Track.from_estimates("weighted", [e.upstream["weighted"] for e in inputs if "weighted" in e.upstream])
    errors["weighted"] = errors_on_grid(weighted, truth)
    label = f"{scenario.name} run {run}"
    online, smoothed = run_graph(context, inputs, smoother=True, label=label)
    tracks = {"graph": online, "smoother": smoothed}
    if outliers:
        dirty = with_outliers(inputs, run)
        tracks["graph+outliers"], _ = run_graph(context, dirty, label=f"{label} robust+outliers")
        gaussian = with_graph(context, robust_loss="none")
        tracks["gaussian"], _ = run_graph(gaussian, inputs, label=f"{label} gaussian")
        tracks["gaussian+outliers"], _ = run_graph(gaussian, dirty, label=f"{label} gaussian+outliers")
    for name, track in tracks.items():
        errors[name] = errors_on_grid(track, truth)
        inside[name] = inside_two_sigma_on_grid(track, truth)
    sensed = np.concatenate([e.sensed_state for e in inputs])
    offset_error = None
    if context.estimates_offset:
        index = np.searchsorted(truth.time_s, online.time_s - 1e-6)
        offset_error = np.full(len(truth.time_s), np.nan)
        offset_error[index] = online.carrier_offset_hz - truth.carrier_offset_hz[index]
    confusion = confusion_counts(simulation.true_propagation, sensed)
    return RunRecord(bound, bound_exact_uav, bound_manoeuvre, errors, inside, confusion, offset_error)


def ratio_stats(records: list[RunRecord], name: str, over: str | None = None, bound: str = "bound") -> dict[str, float]:
    """RMSE, mean error and their ratios to the PCRLB over the epochs ``over`` (default: ``name``) covers.

    As ``evaluate``: the bound is the RMS over runs at each epoch, taken over the covered (run, epoch) cells.
    ``bound``: the :class:`RunRecord` field of the bound: ``bound`` (evaluate's), ``bound_exact_uav`` (the
    bound for exact UAV states, without the navigation errors) or ``bound_manoeuvre`` (conditioned on the
    true manoeuvres); the last two are diagnostics.
    """
    errors = np.array([r.errors[name] for r in records])
    covered = np.isfinite(np.array([r.errors[over or name] for r in records])) & np.isfinite(errors)
    runs_bound = np.array([getattr(r, bound) for r in records])
    bound = np.broadcast_to(np.sqrt(np.mean(runs_bound**2, axis=0)), errors.shape)
    rmse = float(np.sqrt(np.mean(errors[covered] ** 2)))
    mean = float(np.mean(errors[covered]))
    return {
        "rmse": rmse,
        "mean": mean,
        "rmse_over_bound": rmse / float(np.sqrt(np.mean(bound[covered] ** 2))),
        "mean_over_bound": mean / float(np.mean(bound[covered])),
        "coverage": float(covered.mean()),
    }


def inside_share(records: list[RunRecord], name: str) -> float:
    return float(np.nanmean(np.array([r.inside[name] for r in records])))


def growth(records: list[RunRecord], clean: str, dirty: str) -> float:
    return ratio_stats(records, dirty)["rmse"] / ratio_stats(records, clean)["rmse"] - 1


def nlos_sensing(records: list[RunRecord]) -> tuple[float, float]:
    """Recall of true NLOS rows and false-alarm rate on true LOS/OLOS rows [-]."""
    c = {k: sum(r.confusion[k] for r in records) for k in records[0].confusion}
    recall = c["nlos_sensed_nlos"] / (c["nlos_sensed_nlos"] + c["nlos_sensed_los"])
    false_alarm = c["los_sensed_nlos"] / (c["los_sensed_nlos"] + c["los_sensed_los"])
    return recall, false_alarm


def table(paper: list[RunRecord], los: list[RunRecord], offset: list[RunRecord]) -> list[tuple[str, str, str, str]]:
    """(scenario, measure, target, result) rows."""
    g, s = ratio_stats(paper, "graph"), ratio_stats(paper, "smoother", over="graph")
    w = ratio_stats(paper, "weighted")
    lg, ls = ratio_stats(los, "graph"), ratio_stats(los, "smoother", over="graph")
    recall, false_alarm = nlos_sensing(paper)
    gn, lgn = ratio_stats(paper, "graph", bound="bound_exact_uav"), ratio_stats(los, "graph", bound="bound_exact_uav")
    gm = ratio_stats(paper, "graph", bound="bound_manoeuvre")
    sm = ratio_stats(paper, "smoother", over="graph", bound="bound_manoeuvre")
    o = ratio_stats(offset, "graph")
    offset_rmse = float(np.sqrt(np.nanmean(np.array([r.offset_error for r in offset]) ** 2)))
    # Known against unknown carrier over the epochs both have (the blind start comes 10 s later).
    unknown, known = (np.array([r.errors["graph"] for r in runs]) for runs in (offset, paper))
    common = np.isfinite(unknown) & np.isfinite(known)
    offset_ratio = float(np.sqrt(np.mean(unknown[common] ** 2) / np.mean(known[common] ** 2)))
    rows = [
        ("paper", "online RMSE vs weighted mean", ">= 4x lower",
         f"{w['rmse'] / g['rmse']:.1f}x lower ({g['rmse']:.2f} vs {w['rmse']:.1f} m)"),
        ("paper", "online RMSE / PCRLB", "<= 1.5", f"{g['rmse_over_bound']:.3f}"),
        ("paper", "online mean error / mean PCRLB", "<= 1.0", f"{g['mean_over_bound']:.3f}"),
        ("paper", "online RMSE / PCRLB for exact UAV states (diagnostic)", "",
         f"{gn['rmse_over_bound']:.3f} (mean {gn['mean_over_bound']:.3f})"),
        ("paper", "online RMSE / PCRLB given the true manoeuvre steps (diagnostic)", "",
         f"{gm['rmse_over_bound']:.3f} (mean {gm['mean_over_bound']:.3f}; smoother {sm['rmse_over_bound']:.3f})"),
        ("paper", "smoother RMSE / PCRLB (graph's epochs)", "<= 0.7",
         f"{s['rmse_over_bound']:.3f} ({s['rmse']:.2f} m)"),
        ("paper", "NLOS sensing recall / false alarms", ">= 95 % / <= 2 %",
         f"{100 * recall:.1f} % / {100 * false_alarm:.2f} %"),
        ("paper", "inside 2-sigma (online / smoother)", "85-99 %",
         f"{100 * inside_share(paper, 'graph'):.1f} % / {100 * inside_share(paper, 'smoother'):.1f} %"),
        ("paper", "RMSE growth, 5 % outliers (robust / Gaussian)", "< 20 %",
         f"{100 * growth(paper, 'graph', 'graph+outliers'):+.1f} % / "
         f"{100 * growth(paper, 'gaussian', 'gaussian+outliers'):+.0f} %"),
        ("paper-los", "online RMSE / PCRLB", "<= 1.2",
         f"{lg['rmse_over_bound']:.3f} ({lg['rmse']:.2f} m, coverage {100 * lg['coverage']:.1f} %)"),
        ("paper-los", "online RMSE / PCRLB for exact UAV states (diagnostic)", "",
         f"{lgn['rmse_over_bound']:.3f}"),
        ("paper-los", "smoother RMSE / PCRLB (graph's epochs)", "", f"{ls['rmse_over_bound']:.3f}"),
        ("paper-los", "inside 2-sigma (online / smoother)", "85-99 %",
         f"{100 * inside_share(los, 'graph'):.1f} % / {100 * inside_share(los, 'smoother'):.1f} %"),
        ("paper-los", "RMSE growth, 5 % outliers (robust / Gaussian)", "< 20 %",
         f"{100 * growth(los, 'graph', 'graph+outliers'):+.1f} % / "
         f"{100 * growth(los, 'gaussian', 'gaussian+outliers'):+.0f} %"),
        ("paper + offset", "online RMSE vs known carrier (epochs both have)", "<= 1.5x",
         f"{offset_ratio:.3f}x; {o['rmse']:.2f} m over its own epochs (coverage {100 * o['coverage']:.1f} %), "
         f"offset RMSE {offset_rmse:.2f} Hz"),
    ]  # fmt: skip
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10, help="number of Monte Carlo runs")
    parser.add_argument("--first", type=int, default=0, help="first run index")
    parser.add_argument("--cache", type=Path, default=None, help="directory keeping the recorded epochs")
    args = parser.parse_args()
    if args.cache is not None:
        args.cache.mkdir(parents=True, exist_ok=True)
    runs = range(args.first, args.first + args.runs)
    paper = load_scenario(ROOT / "scenarios" / "paper.yaml")
    los = load_scenario(ROOT / "scenarios" / "paper-los.yaml")
    results = {
        "paper": [measure_run(paper, r, args.cache) for r in runs],
        "los": [measure_run(los, r, args.cache) for r in runs],
        "offset": [measure_run(offset_scenario(paper), r, args.cache, outliers=False) for r in runs],
    }
    print(f"runs {runs.start}-{runs.stop - 1}")
    print("| scenario | measure | target | result |\n|---|---|---|---|")
    for row in table(results["paper"], results["los"], results["offset"]):
        print("| " + " | ".join(row) + " |")
    if RESTARTS:
        print("online smoother restarted after an ill-posed update:", "; ".join(RESTARTS))


if __name__ == "__main__":
    main()
