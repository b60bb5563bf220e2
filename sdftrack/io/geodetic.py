"""WGS84 geodetic <-> local ENU conversion about an explicit origin (via pymap3d)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

Origin = tuple[float, float, float]

_ORIGIN_FORMAT = "'LAT,LON,ALT' (degrees, degrees, metres above the WGS84 ellipsoid), e.g. '47.3769,8.5417,408'"


def check_origin(origin: Sequence[float]) -> Origin:
    """Validate an ENU origin and return it as a tuple of floats.

    Parameters
    ----------
    origin : sequence of 3 floats
        Latitude [deg], longitude [deg], altitude above the WGS84 ellipsoid [m].

    Returns
    -------
    tuple of 3 floats

    Raises
    ------
    ValueError
        If it does not have 3 finite values, latitude is outside [-90, 90] or
        longitude outside [-180, 360).
    """
    try:
        values = tuple(float(v) for v in origin)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"origin must be 3 numbers (lat [deg], lon [deg], alt [m]), got {origin!r}") from exc
    if len(values) != 3:
        raise ValueError(f"origin must be 3 numbers (lat [deg], lon [deg], alt [m]), got {len(values)}: {origin!r}")
    lat, lon, alt = values
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"origin values must be finite, got {values!r}")
    if not -90.0 <= lat <= 90.0:
        raise ValueError(f"origin latitude must be in [-90, 90] degrees, got {lat!r}")
    if not -180.0 <= lon < 360.0:
        raise ValueError(f"origin longitude must be in [-180, 360) degrees, got {lon!r}")
    return (lat, lon, alt)


def parse_origin(text: str) -> Origin:
    """Parse an ENU origin written as ``"LAT,LON,ALT"``.

    Parameters
    ----------
    text : str
        Latitude [deg], longitude [deg] and altitude above the WGS84 ellipsoid [m],
        separated by commas (spaces around the values are allowed).

    Returns
    -------
    tuple of 3 floats
        ``(lat_deg, lon_deg, alt_m)``.

    Raises
    ------
    ValueError
        With a message naming the expected format and the offending part.
    """
    parts = [part.strip() for part in text.split(",")]
    if len(parts) != 3:
        raise ValueError(f"origin must be {_ORIGIN_FORMAT}; got {text!r} ({len(parts)} comma-separated values)")
    values = []
    for name, part in zip(("LAT", "LON", "ALT"), parts, strict=True):
        try:
            values.append(float(part))
        except ValueError:
            raise ValueError(f"origin must be {_ORIGIN_FORMAT}; {name} {part!r} in {text!r} is not a number") from None
    return check_origin(values)


def enu_from_geodetic(lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike, origin: Sequence[float]) -> NDArray:
    """Convert WGS84 geodetic coordinates to local ENU about ``origin``.

    Parameters
    ----------
    lat_deg, lon_deg : array_like (N,)
        Latitude and longitude [deg].
    alt_m : array_like (N,)
        Altitude above the WGS84 ellipsoid [m].
    origin : sequence of 3 floats
        ENU origin: latitude [deg], longitude [deg], altitude [m].

    Returns
    -------
    ndarray (N, 3)
        East, north, up [m].
    """
    lat0, lon0, alt0 = check_origin(origin)
    lat = np.atleast_1d(np.asarray(lat_deg, float))
    lon = np.atleast_1d(np.asarray(lon_deg, float))
    alt = np.atleast_1d(np.asarray(alt_m, float))
    import pymap3d  # only for geodetic files: an ENU log needs none

    east, north, up = pymap3d.geodetic2enu(lat, lon, alt, lat0, lon0, alt0)
    return np.column_stack([east, north, up]).astype(float, copy=False)


def geodetic_from_enu(enu_m: ArrayLike, origin: Sequence[float]) -> tuple[NDArray, NDArray, NDArray]:
    """Convert local ENU about ``origin`` to WGS84 geodetic coordinates.

    Parameters
    ----------
    enu_m : array_like (N, 3)
        East, north, up [m].
    origin : sequence of 3 floats
        ENU origin: latitude [deg], longitude [deg], altitude [m].

    Returns
    -------
    lat_deg, lon_deg : ndarray (N,)
        Latitude and longitude [deg].
    alt_m : ndarray (N,)
        Altitude above the WGS84 ellipsoid [m].
    """
    lat0, lon0, alt0 = check_origin(origin)
    enu = np.asarray(enu_m, float).reshape(-1, 3)
    import pymap3d

    lat, lon, alt = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], lat0, lon0, alt0)
    return (
        np.atleast_1d(np.asarray(lat, float)),
        np.atleast_1d(np.asarray(lon, float)),
        np.atleast_1d(np.asarray(alt, float)),
    )
