"""CPU time of importing the windowed solver and of its first solves: cold (empty numba cache) or warm.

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
    print(f"import {imported - start:.2f} s CPU, first calls {solved - imported:.2f} s CPU")


if __name__ == "__main__":
    main()
