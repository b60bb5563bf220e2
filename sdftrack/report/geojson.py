"""A tracking as an RFC 7946 GeoJSON FeatureCollection (WGS84 longitude, latitude, altitude).

Features, each with ``properties.kind``:

- ``track``: a method's estimates as a LineString (``properties.method``);
- ``estimate``: its last estimate as a Point (``time_s``, ``std_x_m``, ``std_y_m``);
- ``ellipse``: the 2σ ellipse of that estimate as a Polygon (only for a method with a covariance);
- ``uav_path``: each UAV's reported positions as a LineString (``uav``);
- ``truth``: the emitter's true trajectory as a LineString, when known.

Estimates are 2-D: they are placed on the emitter plane (``emitter_altitude_m`` above the
ENU origin). Polygon rings are counter-clockwise, as RFC 7946 asks.
"""

from __future__ import annotations

import json

import numpy as np

from sdftrack.report.maps import (
    ELLIPSE_SIGMA,
    MapLayers,
    ellipse_points_m,
    finite_track,
    last_estimates,
    method_order,
)

__all__ = ["feature_collection", "geojson_text"]


def _coordinates(points) -> list[list[float]]:
    return [[float(v) for v in point] for point in np.asarray(points, float)]


def _feature(geometry_type: str, coordinates, properties: dict) -> dict:
    return {
        "type": "Feature",
        "geometry": {"type": geometry_type, "coordinates": coordinates},
        "properties": properties,
    }


def _line(points) -> tuple[str, list]:
    # A LineString needs two positions; one position is a Point.
    coordinates = _coordinates(points)
    return ("LineString", coordinates) if len(coordinates) >= 2 else ("Point", coordinates[0])


def feature_collection(layers: MapLayers) -> dict:
    """The FeatureCollection of a tracking (as a JSON-ready dict); ``layers`` must have an origin."""
    features = []
    last = last_estimates(layers.tracks)
    for name in method_order(list(layers.tracks)):
        time_s, xy_m = finite_track(layers.tracks[name])
        if not len(time_s):
            continue
        kind, coordinates = _line(layers.lon_lat_alt(layers.plane_points(xy_m)))
        features.append(
            _feature(
                kind,
                coordinates,
                {"kind": "track", "method": name, "start_s": float(time_s[0]), "end_s": float(time_s[-1])},
            )
        )
        last_time_s, last_xy_m, covariance_m2 = last[name]
        std_m = np.sqrt(np.diag(covariance_m2)) if np.all(np.isfinite(np.diag(covariance_m2))) else [None, None]
        point = _coordinates(layers.lon_lat_alt(layers.plane_points(last_xy_m)))[0]
        features.append(
            _feature(
                "Point",
                point,
                {
                    "kind": "estimate",
                    "method": name,
                    "time_s": last_time_s,
                    "std_x_m": None if std_m[0] is None else float(std_m[0]),
                    "std_y_m": None if std_m[1] is None else float(std_m[1]),
                },
            )
        )
        ring_m = ellipse_points_m(last_xy_m, covariance_m2)
        if ring_m is not None:
            ring = _coordinates(layers.lon_lat_alt(layers.plane_points(ring_m)))
            ring[-1] = ring[0]  # identical first and last positions (RFC 7946 3.1.6)
            features.append(
                _feature(
                    "Polygon",
                    [ring],
                    {"kind": "ellipse", "method": name, "time_s": last_time_s, "sigma": ELLIPSE_SIGMA},
                )
            )
    for uav, rows in layers.uav_rows().items():
        kind, coordinates = _line(layers.lon_lat_alt(layers.measurements.position_m[rows]))
        features.append(_feature(kind, coordinates, {"kind": "uav_path", "uav": uav}))
    if layers.truth_position_m is not None and len(layers.truth_position_m):
        kind, coordinates = _line(layers.lon_lat_alt(layers.truth_position_m))
        features.append(_feature(kind, coordinates, {"kind": "truth"}))
    return {"type": "FeatureCollection", "features": features}


def geojson_text(layers: MapLayers) -> str:
    """The FeatureCollection as JSON text (no NaN: unknown values are null)."""
    return json.dumps(feature_collection(layers), allow_nan=False) + "\n"
