"""A tracking as a KML document (for Google Earth), written with simplekml.

Folders: each method's track (a LineString), its last estimate (a Point) and 2σ
ellipse (a Polygon); the UAV paths, one LineString per run of one LOS/NLOS judgement;
the emitter's truth when known. Altitudes are absolute (WGS84 ellipsoid heights, as
pymap3d gives them).
"""

from __future__ import annotations

import simplekml

from sdftrack.report.maps import (
    JUDGEMENT_NAMES,
    MapLayers,
    ellipse_points_m,
    finite_track,
    last_estimates,
    method_order,
)

__all__ = ["kml_text"]

#: KML colours (aabbggrr) of the judged UAV path segments.
_JUDGEMENT_KML_COLOURS = {"LOS": "ff2ca02c", "OLOS": "ff00bcbd", "NLOS": "ff2827d6", "unknown": "ff7f7f7f"}
_TRACK_KML_COLOURS = ["ffb4771f", "ff0e7fff", "ffbd6794", "ff4b568c", "ffc277e3", "ffcfbe17", "ff22bdbc"]


def _tuples(points) -> list[tuple[float, float, float]]:
    return [(float(lon), float(lat), float(alt)) for lon, lat, alt in points]


def kml_text(layers: MapLayers, title: str = "sdftrack") -> str:
    """The KML document of a tracking; ``layers`` must have an origin."""
    document = simplekml.Kml(name=title)
    last = last_estimates(layers.tracks)
    methods = document.newfolder(name="methods")
    for index, name in enumerate(method_order(list(layers.tracks))):
        time_s, xy_m = finite_track(layers.tracks[name])
        if not len(time_s):
            continue
        colour = _TRACK_KML_COLOURS[index % len(_TRACK_KML_COLOURS)]
        folder = methods.newfolder(name=name)
        line = folder.newlinestring(name=f"{name} track", coords=_tuples(layers.lon_lat_alt(layers.plane_points(xy_m))))
        line.altitudemode = simplekml.AltitudeMode.absolute
        line.style.linestyle.color = colour
        line.style.linestyle.width = 2
        last_time_s, last_xy_m, covariance_m2 = last[name]
        point = folder.newpoint(
            name=f"{name} at {last_time_s:g} s", coords=_tuples(layers.lon_lat_alt(layers.plane_points(last_xy_m)))
        )
        point.altitudemode = simplekml.AltitudeMode.absolute
        ring_m = ellipse_points_m(last_xy_m, covariance_m2)
        if ring_m is not None:
            polygon = folder.newpolygon(
                name=f"{name} 2-sigma ellipse", outerboundaryis=_tuples(layers.lon_lat_alt(layers.plane_points(ring_m)))
            )
            polygon.altitudemode = simplekml.AltitudeMode.absolute
            polygon.style.linestyle.color = colour
            polygon.style.polystyle.color = "40" + colour[2:]
    uavs = document.newfolder(name="UAV paths")
    for uav in layers.uav_rows():
        folder = uavs.newfolder(name=uav)
        for state, rows in layers.judged_segments(uav):
            if len(rows) < 2:
                continue
            judgement = JUDGEMENT_NAMES.get(state, "unknown")
            line = folder.newlinestring(
                name=f"{uav} {judgement}", coords=_tuples(layers.lon_lat_alt(layers.measurements.position_m[rows]))
            )
            line.altitudemode = simplekml.AltitudeMode.absolute
            line.style.linestyle.color = _JUDGEMENT_KML_COLOURS[judgement]
            line.style.linestyle.width = 3
    if layers.truth_position_m is not None and len(layers.truth_position_m) >= 2:
        line = document.newlinestring(name="emitter truth", coords=_tuples(layers.lon_lat_alt(layers.truth_position_m)))
        line.altitudemode = simplekml.AltitudeMode.absolute
        line.style.linestyle.color = "ff000000"
        line.style.linestyle.width = 3
    return document.kml()
