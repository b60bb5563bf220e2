"""How much of the emitter's velocity the NLOS DFSs carry: the truth's share, and the one the graph learns.

Usage::

    python docs/scripts/nlos_velocity_share.py SCENARIO.yaml [--runs 4] [--seed S]

``SCENARIO`` is a tune-half file or another file outside the check half; the seed used must be below 100
(docs/suite.md, "The rule": ``--seed`` for a file whose own seed is higher).

Per run it prints:

- **the truth's share**: the NLOS rows' DFS error against the true direct-path DFS, ``r``, regressed within each
  true NLOS stretch (both centred on their stretch mean) on ``m = (u . v_emitter) / lambda`` at the truth. ``r =
  b + (1 - s) m + w``, so the slope is ``1 - s``; with it the std of ``r`` within the stretches before and after;
- **the learned share**: the online graph's error model at the end of the run (``nlos_velocity_share``,
  :class:`~sdftrack.estimate.graph.velocity_share.VelocityShareFilter`), and the graph's RMSE.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import coverage_variants

from sdftrack.doppler import SPEED_OF_LIGHT_MPS, doppler_shift_hz
from sdftrack.estimate.pipeline import Pipeline
from sdftrack.evaluate.scoring import tracking_context
from sdftrack.methods import GRAPH
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import simulate
from sdftrack.types import Propagation


def truth_share(simulation, carrier_hz: float) -> tuple[float, float, float]:
    """``(1 - s, std of r within stretches, std after the share's part)`` from the truth's NLOS rows."""
    rows, truth = simulation.measurements, simulation.truth
    propagation = np.asarray(simulation.true_propagation)
    wavelength = SPEED_OF_LIGHT_MPS / carrier_hz
    index = np.clip(np.searchsorted(truth.time_s, rows.time_s - 1e-9), 0, len(truth.time_s) - 1)
    per_uav: dict[str, list[tuple[float, float, float]]] = {}
    for i in np.flatnonzero(propagation == Propagation.NLOS):
        uav, k = str(rows.uav[i]), index[i]
        emitter, velocity = truth.emitter_position_m[k], truth.emitter_velocity_mps[k]
        direct = doppler_shift_hz(
            emitter, velocity, truth.uav_position_m[uav][k], truth.uav_velocity_mps[uav][k], carrier_hz,
            truth.carrier_offset_hz[k],
        )  # fmt: skip
        line = emitter - truth.uav_position_m[uav][k]
        motion = float(line[:2] @ velocity[:2]) / np.linalg.norm(line) / wavelength
        per_uav.setdefault(uav, []).append((rows.time_s[i], rows.doppler_hz[i] - direct, motion))
    residuals, motions = [], []
    for values in per_uav.values():
        table = np.array(values)
        breaks = np.flatnonzero(np.diff(table[:, 0]) > 2.0) + 1
        for stretch in np.split(table, breaks):
            if len(stretch) >= 3:
                residuals.append(stretch[:, 1] - stretch[:, 1].mean())
                motions.append(stretch[:, 2] - stretch[:, 2].mean())
    if not residuals:
        return float("nan"), float("nan"), float("nan")
    r, m = np.concatenate(residuals), np.concatenate(motions)
    lost = float(r @ m / (m @ m))
    return lost, float(r.std()), float((r - lost * m).std())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario")
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--seed", type=int, default=None)
    args = parser.parse_args()
    scenario = load_scenario(Path(args.scenario))
    if scenario.suite is not None and scenario.suite.split == "check":
        raise SystemExit(f"{args.scenario}: the check half is only measured (docs/suite.md, 'The rule')")
    scenario = coverage_variants.with_tune_seed(scenario, args.seed, args.scenario)
    context = tracking_context(scenario)
    for run in range(args.runs):
        simulation = simulate(scenario, run)
        lost, before, after = truth_share(simulation, scenario.carrier_hz)
        pipeline = Pipeline(context, [GRAPH])
        graph = next(estimator for stage, estimator in pipeline._stages if stage.name == GRAPH)
        errors = []
        truth = simulation.truth
        for time_s, epoch in simulation.measurements.epochs():
            estimates, _ = pipeline.step(time_s, epoch)
            estimate = estimates.get(GRAPH)
            if estimate is not None:
                k = int(np.argmin(np.abs(truth.time_s - time_s)))
                errors.append(np.linalg.norm(estimate.position_m - truth.emitter_position_m[k, :2]))
        learned = graph.book.error_model.nlos_velocity_share
        rmse = float(np.sqrt(np.mean(np.square(errors)))) if errors else float("nan")
        print(
            f"run {run}: truth's share {1.0 - lost:+.3f} (NLOS DFS error within stretches {before:.2f} Hz, "
            f"{after:.2f} Hz without the share's part) | learned share {learned:.3f} | graph RMSE {rmse:.1f} m"
        )


if __name__ == "__main__":
    main()
