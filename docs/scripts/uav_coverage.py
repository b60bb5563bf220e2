"""2-sigma coverage of the per-UAV methods and the mean fusions of one scenario, without the graph.

Usage: ``python docs/scripts/uav_coverage.py SCENARIO.yaml RUNS [METHODS]``, e.g.
``python docs/scripts/uav_coverage.py scenarios/suite/t03-corners-uturn-3uav.yaml 0,1,2``.

Per track: the share of (run, epoch) with the truth inside the reported 2-sigma ellipse (the
``inside_two_sigma`` of ``sdftrack evaluate``'s metrics.json, same function), the median NEES
(dof 2; chi-square median 1.39), the RMSE and median error [m], the median reported std [m], and
the share of epochs outside 2-sigma where the estimate's mirror about the UAV's track is
much nearer the truth (a wrong mirror side). Runs only the methods asked for (default: windowed,
ekf and the four mean fusions), so it takes seconds where evaluate with the graph takes minutes.
"""

import sys

import numpy as np

from sdftrack.estimate.pipeline import run_methods
from sdftrack.evaluate.metrics import inside_two_sigma_on_grid
from sdftrack.evaluate.scoring import tracking_context
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import simulate

DEFAULT_METHODS = ["windowed", "ekf", "arithmetic", "weighted", "arithmetic_ekf", "weighted_ekf"]


def main(path: str, runs: list[int], methods: list[str]) -> None:
    scenario = load_scenario(path)
    context = tracking_context(scenario)
    totals: dict[str, dict[str, list[np.ndarray]]] = {}
    for run in runs:
        simulation = simulate(scenario, run)
        result = run_methods(simulation.measurements, context, methods)
        truth = simulation.truth
        for name, track in sorted(result.tracks.items()):
            inside = inside_two_sigma_on_grid(track, truth)
            index = np.clip(np.searchsorted(truth.time_s, track.time_s - 1e-6), 0, len(truth.time_s) - 1)
            error = track.position_m - truth.emitter_position_m[index, :2]
            covariance = track.covariance[:, :2, :2]
            known = np.all(np.isfinite(covariance), axis=(1, 2))
            nees = np.einsum("ki,kij,kj->k", error[known], np.linalg.inv(covariance[known]), error[known])
            entry = totals.setdefault(name, {"inside": [], "nees": [], "error": [], "std": [], "mirror": []})
            entry["inside"].append(inside[np.isfinite(inside)])
            entry["nees"].append(nees)
            entry["error"].append(np.linalg.norm(error, axis=1))
            entry["std"].append(np.sqrt(np.trace(covariance, axis1=1, axis2=2) / 2))
            if ":" in name:
                rows = simulation.measurements
                mine = rows.uav == name.split(":", 1)[1]
                at = np.clip(np.searchsorted(rows.time_s[mine], track.time_s - 1e-6), 0, mine.sum() - 1)
                uav_xy, uav_v = rows.position_m[mine][at, :2], rows.velocity_mps[mine][at, :2]
                heading = uav_v / np.linalg.norm(uav_v, axis=1)[:, None]
                offset = track.position_m - uav_xy
                mirror = uav_xy + 2 * np.sum(offset * heading, axis=1)[:, None] * heading - offset
                true_xy = truth.emitter_position_m[index, :2]
                nearer = np.linalg.norm(mirror - true_xy, axis=1) < 0.5 * np.linalg.norm(error, axis=1)
                entry["mirror"].append(nearer & (inside[index] == 0))
    print(f"{'track':16s} {'in2s':>6s} {'medNEES':>8s} {'rmse':>8s} {'medErr':>8s} {'medStd':>8s} {'mirrorMiss':>10s}")
    for name, entry in totals.items():
        inside, nees = np.concatenate(entry["inside"]), np.concatenate(entry["nees"])
        error, std = np.concatenate(entry["error"]), np.concatenate(entry["std"])
        mirror = np.concatenate(entry["mirror"]).mean() * 100 if entry["mirror"] else np.nan
        print(
            f"{name:16s} {inside.mean() * 100:6.1f} {np.median(nees):8.2f} {np.sqrt(np.mean(error**2)):8.1f} "
            f"{np.median(error):8.1f} {np.nanmedian(std):8.1f} {mirror:10.1f}"
        )


if __name__ == "__main__":
    main(
        sys.argv[1],
        [int(r) for r in sys.argv[2].split(",")],
        sys.argv[3].split(",") if len(sys.argv) > 3 else DEFAULT_METHODS,
    )
