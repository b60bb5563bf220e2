"""Column names of the measurement log and the truth file (meanings in docs/log-format.md)."""

from __future__ import annotations

ENU_COLUMNS = ("x_m", "y_m", "z_m")
GEODETIC_COLUMNS = ("lat_deg", "lon_deg", "alt_m")
VELOCITY_COLUMNS = ("vx_mps", "vy_mps", "vz_mps")
OPTIONAL_COLUMNS = ("power_dbm", "doppler_sigma_hz", "propagation_cue")
MEASUREMENT_COLUMNS_ENU = ("time_s", "uav", *ENU_COLUMNS, *VELOCITY_COLUMNS, "doppler_hz", *OPTIONAL_COLUMNS)
MEASUREMENT_COLUMNS_GEODETIC = ("time_s", "uav", *GEODETIC_COLUMNS, *VELOCITY_COLUMNS, "doppler_hz", *OPTIONAL_COLUMNS)
TRUTH_COLUMNS = ("time_s", *ENU_COLUMNS, *VELOCITY_COLUMNS)
