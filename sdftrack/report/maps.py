"""What a map of one tracking shows, and the geometry shared by the GeoJSON, KML and web-map writers.

A :class:`MapLayers` holds the tracks of every method, the measurement rows
(UAV positions) with the LOS/NLOS judgement the pipeline made for each, and the
emitter's true trajectory where it is known, all in local ENU [m]. With an
``origin`` the writers place them in WGS84 (exactly, with pymap3d); without
one only the web map can be drawn, in local metres.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sdftrack.io.geodetic import Origin, check_origin, geodetic_from_enu
from sdftrack.types import PROPAGATION_UNKNOWN, MeasurementSet, Propagation, Track

__all__ = [
    "ELLIPSE_SIGMA",
    "JUDGEMENT_NAMES",
    "MapLayers",
    "MapOutputs",
    "ellipse_points_m",
    "write_maps",
]

#: The ellipses drawn are the 2σ contours of each estimate's position covariance.
ELLIPSE_SIGMA = 2.0
#: Vertices of a drawn ellipse (the ring closes with a repeat of the first).
ELLIPSE_VERTICES = 48

#: Name of each sensed propagation state on a map (power cannot tell OLOS from LOS).
JUDGEMENT_NAMES = {
    int(Propagation.LOS): "LOS",
    int(Propagation.OLOS): "OLOS",
    int(Propagation.NLOS): "NLOS",
    PROPAGATION_UNKNOWN: "unknown",
}


@dataclass(frozen=True)
class MapLayers:
    """Everything drawn on a map of one tracking, in local ENU [m].

    Attributes
    ----------
    tracks : dict str -> Track
        Each method's track (``graph``, ``windowed:U1``, ...).
    measurements : MeasurementSet
        The measurement rows; their positions are the UAV paths.
    judgement : ndarray (N,) of int
        The LOS/NLOS judgement for each row of ``measurements``
        (:class:`~sdftrack.types.Propagation` values, -1 when none was made).
    truth_time_s : ndarray (K,) or None
        Times of the emitter's true trajectory [s]; None when unknown.
    truth_position_m : ndarray (K, 3) or None
        The emitter's true ENU position [m].
    origin : tuple (lat [deg], lon [deg], alt [m]) or None
        The ENU origin; None for a map in local metres only.
    emitter_altitude_m : float
        Height of the plane the 2-D estimates lie on [m] (ENU up).
    """

    tracks: Mapping[str, Track]
    measurements: MeasurementSet
    judgement: NDArray[np.int64]
    truth_time_s: NDArray[np.float64] | None = None
    truth_position_m: NDArray[np.float64] | None = None
    origin: Origin | None = None
    emitter_altitude_m: float = 0.0

    def __post_init__(self) -> None:
        if len(self.judgement) != len(self.measurements):
            raise ValueError(f"judgement has {len(self.judgement)} rows, measurements {len(self.measurements)}")
        if self.origin is not None:
            object.__setattr__(self, "origin", check_origin(self.origin))

    def uav_rows(self) -> dict[str, NDArray[np.intp]]:
        """Row indices of each UAV in time order, UAVs in order of first appearance."""
        rows = {}
        for uav in self.measurements.uav_ids:
            index = np.flatnonzero(self.measurements.uav == uav)
            rows[uav] = index[np.argsort(self.measurements.time_s[index], kind="stable")]
        return rows

    def judged_segments(self, uav: str) -> list[tuple[int, NDArray[np.intp]]]:
        """A UAV's path split into runs of one judgement: ``(state, row indices)`` in time order.

        Consecutive runs share their boundary row, so the drawn path has no gaps.
        """
        index = self.uav_rows()[uav]
        if not len(index):
            return []
        states = self.judgement[index]
        breaks = np.flatnonzero(np.diff(states) != 0) + 1
        starts = np.concatenate([[0], breaks])
        stops = np.concatenate([breaks, [len(index)]])
        return [
            (int(states[start]), index[start : min(stop + 1, len(index))])
            for start, stop in zip(starts, stops, strict=True)
        ]

    def plane_points(self, xy_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """2-D estimates ``(K, 2)`` placed on the emitter plane: ENU ``(K, 3)`` [m]."""
        xy_m = np.asarray(xy_m, float).reshape(-1, 2)
        return np.column_stack([xy_m, np.full(len(xy_m), self.emitter_altitude_m)])

    def lon_lat_alt(self, enu_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """ENU points ``(K, 3)`` [m] as WGS84 ``(K, 3)``: longitude [deg] in [-180, 180), latitude [deg], alt [m]."""
        if self.origin is None:
            raise ValueError("a WGS84 map needs an ENU origin")
        latitude, longitude, altitude = geodetic_from_enu(enu_m, self.origin)
        longitude = (longitude + 180.0) % 360.0 - 180.0
        return np.column_stack([longitude, latitude, altitude])


def ellipse_points_m(
    centre_m: NDArray[np.float64], covariance_m2: NDArray[np.float64], sigma: float = ELLIPSE_SIGMA
) -> NDArray[np.float64] | None:
    """The ``sigma`` contour of a 2-D Gaussian as a closed ring of points.

    Parameters
    ----------
    centre_m : ndarray (2,)
        Centre, ENU east and north [m].
    covariance_m2 : ndarray (2, 2)
        Position covariance [m^2].
    sigma : float
        Mahalanobis radius of the contour (2: the 2σ ellipse).

    Returns
    -------
    ndarray (ELLIPSE_VERTICES + 1, 2) or None
        Counter-clockwise ring (first point repeated last) [m]; None when the
        covariance is unknown (NaN) or not positive semi-definite.
    """
    covariance_m2 = np.asarray(covariance_m2, float)
    if not np.all(np.isfinite(covariance_m2)) or not np.all(np.isfinite(centre_m)):
        return None
    symmetric = 0.5 * (covariance_m2 + covariance_m2.T)
    variances, axes = np.linalg.eigh(symmetric)
    if variances[0] < 0.0:
        return None
    angle = np.linspace(0.0, 2.0 * np.pi, ELLIPSE_VERTICES + 1)
    angle[-1] = 0.0  # close the ring exactly
    unit = np.column_stack([np.cos(angle), np.sin(angle)])
    # eigh gives a rotation or a reflection; a reflection would turn the ring clockwise.
    if np.linalg.det(axes) < 0:
        axes = axes[:, ::-1]
        variances = variances[::-1]
    return np.asarray(centre_m, float) + sigma * (unit * np.sqrt(variances)) @ axes.T


@dataclass(frozen=True)
class MapOutputs:
    """Files a tracking's maps go to; None for a map not wanted.

    Attributes
    ----------
    geojson, kml, html : path or None
        GeoJSON FeatureCollection, KML document, interactive web map (HTML).
    """

    geojson: Path | None = None
    kml: Path | None = None
    html: Path | None = None

    @property
    def wanted(self) -> bool:
        return any(p is not None for p in (self.geojson, self.kml, self.html))

    @property
    def needs_origin(self) -> list[str]:
        """Which wanted outputs are WGS84 only (the web map can be drawn in local metres)."""
        return [name for name in ("geojson", "kml") if getattr(self, name) is not None]


def write_maps(layers: MapLayers, outputs: MapOutputs, title: str = "sdftrack") -> list[Path]:
    """Write the wanted maps; all are rendered before any is written, each written atomically.

    Parameters
    ----------
    layers : MapLayers
        What the maps show.
    outputs : MapOutputs
        Where they go.
    title : str
        Shown in the web map's page title and the KML document name.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    ValueError
        If a GeoJSON or KML map is wanted and ``layers`` has no origin.
    """
    from sdftrack.io.atomic import atomic_write_text

    if layers.origin is None and outputs.needs_origin:
        raise ValueError(f"--{outputs.needs_origin[0]} needs a WGS84 position: give --origin LAT,LON,ALT")
    rendered: list[tuple[Path, str]] = []
    if outputs.geojson is not None:
        from sdftrack.report.geojson import geojson_text

        rendered.append((Path(outputs.geojson), geojson_text(layers)))
    if outputs.kml is not None:
        from sdftrack.report.kml import kml_text

        rendered.append((Path(outputs.kml), kml_text(layers, title)))
    if outputs.html is not None:
        from sdftrack.report.webmap import web_map_html

        rendered.append((Path(outputs.html), web_map_html(layers, title)))
    for path, text in rendered:
        atomic_write_text(path, text)
    return [path for path, _ in rendered]


def last_estimates(tracks: Mapping[str, Track]) -> dict[str, tuple[float, NDArray, NDArray]]:
    """Each method's last estimate with a finite position: ``(time_s, xy [m], 2x2 covariance [m^2])``."""
    out = {}
    for name, track in tracks.items():
        finite = np.flatnonzero(np.all(np.isfinite(track.position_m), axis=1))
        if len(finite):
            k = int(finite[-1])
            out[name] = (float(track.time_s[k]), track.position_m[k], track.covariance[k, :2, :2])
    return out


def finite_track(track: Track) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A track's times [s] and positions ``(K, 2)`` [m] where the position is finite."""
    keep = np.all(np.isfinite(track.position_m), axis=1)
    return track.time_s[keep], track.position_m[keep]


def method_order(names: Sequence[str]) -> list[str]:
    """Fused methods first (in the given order), then the per-UAV ones."""
    return [n for n in names if ":" not in n] + [n for n in names if ":" in n]


def tracker_map_layers(
    tracker,
    tracks: Mapping[str, Track],
    origin: Sequence[float] | None,
    emitter_altitude_m: float,
    truth_path: str | os.PathLike[str] | None = None,
) -> MapLayers:
    """The map layers of a ``track`` run: a finished :class:`~sdftrack.estimate.tracker.Tracker` and its tracks.

    Parameters
    ----------
    tracker : Tracker
        The finished tracker (its processed rows and LOS/NLOS judgements are drawn).
    tracks : dict str -> Track
        What ``tracker.finish()`` returned.
    origin : tuple (lat [deg], lon [deg], alt [m]) or None
        ENU origin of the log.
    emitter_altitude_m : float
        Height of the emitter plane [m].
    truth_path : path, optional
        A truth CSV (``sdftrack simulate --truth``) to draw; InputError if unreadable.
    """
    from sdftrack.io.log import read_truth

    rows, judgement = tracker.judgements()
    truth_time_s = truth_position_m = None
    if truth_path is not None:
        truth_time_s, truth_position_m, _ = read_truth(truth_path)
    return MapLayers(
        tracks=tracks,
        measurements=rows,
        judgement=judgement,
        truth_time_s=truth_time_s,
        truth_position_m=truth_position_m,
        origin=None if origin is None else tuple(origin),
        emitter_altitude_m=emitter_altitude_m,
    )


def evaluation_map_layers(result) -> MapLayers | None:
    """The map layers of an evaluation's run 0 (None when the result kept no example run).

    Drawn in local metres: a scenario has no WGS84 origin.
    """
    if result.example is None:
        return None
    simulation, tracking = result.example
    truth = simulation.truth
    return MapLayers(
        tracks=tracking.tracks,
        measurements=tracking.measurements,
        judgement=np.asarray(tracking.sensed_state, dtype=np.int64),
        truth_time_s=truth.time_s,
        truth_position_m=truth.emitter_position_m,
        origin=None,
        emitter_altitude_m=float(truth.emitter_position_m[0, 2]) if len(truth.time_s) else 0.0,
    )


def write_evaluation_web_map(result, path: str | os.PathLike[str]) -> Path | None:
    """Write ``map.html`` of an evaluation's run 0 (see :func:`evaluation_map_layers`); None if no example."""
    layers = evaluation_map_layers(result)
    if layers is None:
        return None
    from sdftrack.report.webmap import web_map_html

    Path(path).write_text(web_map_html(layers, title=f"sdftrack: {result.scenario.name}"), encoding="utf-8")
    return Path(path)
