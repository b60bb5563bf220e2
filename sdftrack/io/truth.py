"""Truth files: the emitter's true trajectory as CSV (written by ``simulate --truth``)."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sdftrack.io.columns import ENU_COLUMNS, GEODETIC_COLUMNS, TRUTH_COLUMNS, VELOCITY_COLUMNS
from sdftrack.io.csv_table import check_written_values, format_floats, read_csv_table, write_csv_file
from sdftrack.io.geodetic import geodetic_from_enu


def write_truth(
    path: str | os.PathLike[str],
    time_s: ArrayLike,
    position_m: ArrayLike,
    velocity_mps: ArrayLike,
    origin: Sequence[float] | None = None,
) -> None:
    """Write the true emitter trajectory as CSV, atomically.

    Columns ``time_s,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps`` (ENU), followed by
    ``lat_deg,lon_deg,alt_m`` (WGS84 of the ENU position about ``origin``) when ``origin`` is given.

    Parameters
    ----------
    path : str or path-like
        Destination file.
    time_s : array_like (K,)
        Times [s].
    position_m, velocity_mps : array_like (K, 3)
        ENU position [m] and velocity [m/s].
    origin : sequence of 3 floats, optional
        ENU origin: lat [deg], lon [deg], alt [m].

    Raises
    ------
    ValueError
        If the shapes disagree or a value is not finite.
    """
    time_s = np.asarray(time_s, float).ravel()
    k = len(time_s)
    position_m, velocity_mps = np.asarray(position_m, float), np.asarray(velocity_mps, float)
    for name, values in (("position_m", position_m), ("velocity_mps", velocity_mps)):
        if values.shape != (k, 3):
            raise ValueError(f"{name} must have shape ({k}, 3) to match time_s, got {values.shape}")
        check_written_values(name, values, allow_nan=False)
    check_written_values("time_s", time_s, allow_nan=False)
    header = list(TRUTH_COLUMNS)
    columns = [format_floats(time_s)]
    columns += [format_floats(position_m[:, i]) for i in range(3)]
    columns += [format_floats(velocity_mps[:, i]) for i in range(3)]
    if origin is not None:
        header += GEODETIC_COLUMNS
        columns += [format_floats(v) for v in geodetic_from_enu(position_m, origin)]
    write_csv_file(path, header, columns)


def read_truth(path: str | os.PathLike[str]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Read a truth CSV written by :func:`write_truth` (geodetic columns, if any, are ignored).

    Parameters
    ----------
    path : str or path-like
        The CSV file.

    Returns
    -------
    time_s : ndarray (K,)
        Times [s].
    position_m, velocity_mps : ndarray (K, 3)
        ENU position [m] and velocity [m/s].

    Raises
    ------
    InputError
        For a missing column, a value that is not a finite number or a malformed row.
    """
    table = read_csv_table(path)
    table.require(TRUTH_COLUMNS)
    time_s = table.float_column("time_s")
    position_m = np.column_stack([table.float_column(name) for name in ENU_COLUMNS]).reshape(-1, 3)
    velocity_mps = np.column_stack([table.float_column(name) for name in VELOCITY_COLUMNS]).reshape(-1, 3)
    table.errors.raise_if_any()
    return time_s, position_m, velocity_mps
