"""The EKF bank alone on recorded epochs: CPU time, an instruction-count mode, and an exact comparison of builds.

Usage::

    python docs/scripts/ekf_bank_timing.py record SCENARIO.yaml INPUTS.pkl   # the bank's inputs, once
    python docs/scripts/ekf_bank_timing.py run INPUTS.pkl OUTPUTS.pkl [--repeats 3]
    python docs/scripts/ekf_bank_timing.py compare OLD_OUTPUTS.pkl NEW_OUTPUTS.pkl
    RUNBANK=1 valgrind --tool=cachegrind --cache-sim=no python docs/scripts/ekf_bank_timing.py bare INPUTS.pkl
    # ... minus the same with RUNBANK=0: the bank's own instructions (load-independent)

``record`` pickles the tracking context and what the pipeline hands the ``ekf`` stage at every epoch
(:func:`sdftrack.estimate.pipeline.stage_inputs` on run 0 of SCENARIO), so a build's bank can be
timed alone; an old build runs the same inputs with ``PYTHONPATH`` pointing at its tree (from a
directory without ``sdftrack/``). ``run`` prints the least CPU time (``time.process_time``) of
``--repeats`` passes and pickles every reported estimate, every NIS and the re-initialisations;
``compare`` says whether two builds' outputs are identical (docs/performance.md, "Session 6").
"""

from __future__ import annotations

import argparse
import os
import pickle
import time

import numpy as np


def record(scenario_path: str, inputs_path: str) -> None:
    from sdftrack.estimate.pipeline import stage_inputs
    from sdftrack.evaluate.runner import tracking_context
    from sdftrack.scenario.load import load_scenario
    from sdftrack.simulate.run import simulate

    scenario = load_scenario(scenario_path)
    context = tracking_context(scenario)
    inputs = stage_inputs(simulate(scenario, 0).measurements, context, "ekf")
    with open(inputs_path, "wb") as file:
        pickle.dump((context, inputs), file)


def _load(inputs_path: str):
    with open(inputs_path, "rb") as file:
        return pickle.load(file)


def run(inputs_path: str, outputs_path: str, repeats: int) -> None:
    from sdftrack.estimate.ekf import EkfBank

    context, inputs = _load(inputs_path)
    best = np.inf
    for _ in range(repeats):
        nis: list[tuple[str, float, float]] = []
        bank = EkfBank(context, nis_observer=lambda uav, t, value, nis=nis: nis.append((uav, t, value)))
        start = time.process_time()
        outputs = [bank.step(epoch) for epoch in inputs]
        best = min(best, time.process_time() - start)
    print(f"EkfBank over {len(inputs)} epochs: {best:.3f} s CPU (best of {repeats}), "
          f"{best / len(inputs) * 1e3:.3f} ms per epoch; load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    flat = [
        (name, e.time_s, e.state, e.covariance, e.carrier_offset_hz, e.carrier_offset_std_hz)
        for output in outputs
        for name, e in sorted(output.items())
    ]
    with open(outputs_path, "wb") as file:
        pickle.dump((flat, nis, bank.reinitialisation_count, bank.first_reinitialisation_s), file)


def compare(old_path: str, new_path: str) -> None:
    old, new = _load(old_path), _load(new_path)
    same_rows = len(old[0]) == len(new[0]) and all(
        a[:2] == b[:2] and all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a[2:], b[2:], strict=True))
        for a, b in zip(old[0], new[0], strict=True)
    )
    print(f"estimates identical: {same_rows}; NIS identical: {old[1] == new[1]}; "
          f"re-initialisations identical: {old[2:] == new[2:]}")  # fmt: skip


def bare(inputs_path: str) -> None:
    from sdftrack.estimate.ekf import EkfBank

    context, inputs = _load(inputs_path)
    bank = EkfBank(context)
    if os.environ.get("RUNBANK") == "1":
        for epoch in inputs:
            bank.step(epoch)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=["record", "run", "compare", "bare"])
    parser.add_argument("paths", nargs="+")
    parser.add_argument("--repeats", type=int, default=3)
    options = parser.parse_args()
    if options.mode == "run":
        run(*options.paths, options.repeats)
    else:
        {"record": record, "compare": compare, "bare": bare}[options.mode](*options.paths)


if __name__ == "__main__":
    main()
