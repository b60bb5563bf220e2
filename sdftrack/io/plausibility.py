"""Plausibility of a measurement log: values that are valid numbers but cannot be what the format means.

A UAV faster than :data:`MAX_UAV_SPEED_MPS` is refused (its velocity is in other units, or the
column is wrong: the trackers would spend minutes on it and estimate nothing). Time steps of a
UAV whose median is at least :data:`MILLISECOND_STEP_S` give a warning: they look like
milliseconds where seconds are expected, but a sparse log can be genuine. The limits are in
docs/log-format.md.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sdftrack.io.columns import VELOCITY_COLUMNS
from sdftrack.io.csv_table import CsvTable

#: Fastest UAV speed a log may report [m/s]: Mach 3, ten times a fast fixed-wing UAV (~100 m/s).
MAX_UAV_SPEED_MPS = 1000.0
#: Median time step of one UAV from which its times look like milliseconds [s]: a DFS integration
#: interval is 0.01-10 s, and 1 s in milliseconds reads as 1000 s.
MILLISECOND_STEP_S = 100.0


def check_speeds(table: CsvTable, velocity_mps: NDArray[np.float64]) -> None:
    """Record the first row whose UAV speed exceeds :data:`MAX_UAV_SPEED_MPS` (NaN rows are already errors)."""
    if not len(table):
        return
    speed = np.linalg.norm(velocity_mps, axis=1)
    too_fast = np.flatnonzero(speed > MAX_UAV_SPEED_MPS)
    if not len(too_fast):
        return
    row = int(too_fast[0])
    column = VELOCITY_COLUMNS[int(np.argmax(np.abs(velocity_mps[row])))]
    message = (
        f"UAV speed {speed[row]:.6g} m/s is above the limit of {MAX_UAV_SPEED_MPS:g} m/s (velocities must be in m/s)"
    )
    table.errors.offer(row, table.position(column), table.error(message, row, column))


def time_step_warnings(table: CsvTable, time_s: NDArray[np.float64], uav: NDArray[np.str_]) -> list[str]:
    """One warning per UAV whose median time step is at least :data:`MILLISECOND_STEP_S`, naming a line."""
    warnings = []
    for uav_id in dict.fromkeys(uav.tolist()):
        rows = np.flatnonzero(uav == uav_id)
        if len(rows) < 2:
            continue
        steps = np.diff(time_s[rows])
        median = float(np.median(steps))
        if median >= MILLISECOND_STEP_S:
            line = table.line_numbers[int(rows[1])]
            warnings.append(
                f"{table.path}, line {line}, column time_s: uav {uav_id!r} has a median time step of {median:g} s; "
                "time_s looks like milliseconds (expected seconds)"
            )
    return warnings
