"""CPU time of importing the windowed solver and of its first solves: cold (empty numba cache) or warm.

"first calls" are the single-UAV API's kernels (closed form, refine); "first bank epoch" is what
``sdftrack track`` compiles or loads: the bank's whole-epoch kernel (it also compiles the kernels it calls).

Run twice with a fresh cache directory:
``NUMBA_CACHE_DIR=/tmp/nb .venv/bin/python docs/scripts/windowed_compile_time.py``.
"""

import importlib
import time

import numpy as np


def main() -> None:
    start = time.process_time()
    windowed = importlib.import_module("sdftrack.estimate.windowed")
    imported = time.process_time()
    n = 20
    k = np.arange(n, dtype=float)
    position = np.stack([25.0 * k, np.zeros(n), np.full(n, 300.0)], 1)
    velocity = np.tile([25.0, 0.0, 0.0], (n, 1))
    doppler = np.linspace(50, -50, n)
    sigma = np.full(n, 2.0)
    windowed.closed_form_candidates(windowed.Window(k, position, velocity, doppler, sigma), 900e6, 1.5, 5)
    for offset_sigma_hz in (0.0, 50.0):
        windowed.refine(
            position[None], velocity[None], doppler[None], sigma[None], np.array([[250.0, 300.0]]),
            900e6, 1.5, offset_sigma_hz,
        )  # fmt: skip
    solved = time.process_time()
    from sdftrack.estimate.base import EpochInput, TrackingContext
    from sdftrack.scenario.schema import EstimationSpec
    from sdftrack.types import MeasurementSet

    bank = windowed.WindowedSolverBank(TrackingContext(900e6, 1.5, 1.0, EstimationSpec()))
    for i in range(n):
        rows = MeasurementSet(
            time_s=k[i : i + 1], uav=np.array(["A"]), position_m=position[i : i + 1], velocity_mps=velocity[i : i + 1],
            doppler_hz=doppler[i : i + 1], power_dbm=np.full(1, np.nan), doppler_sigma_hz=np.full(1, np.nan),
        )  # fmt: skip
        bank.step(EpochInput(k[i], rows, np.full(1, -1), sigma[:1], {}))
    banked = time.process_time()
    print(
        f"import {imported - start:.2f} s CPU, first calls {solved - imported:.2f} s CPU, "
        f"first bank epochs {banked - solved:.2f} s CPU"
    )


if __name__ == "__main__":
    main()
