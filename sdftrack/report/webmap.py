"""An interactive web map of a tracking (folium/Leaflet) that works offline.

Layers: the UAV paths coloured by the LOS/NLOS judgement made for each
measurement, the emitter's truth where known, each method's track, and each
method's estimate with its 2σ ellipse at the time a slider picks.

Offline: Leaflet 1.9.4 (BSD-2-Clause, ``assets/leaflet``) is inlined into the
page instead of folium's CDN links, and nothing else is loaded from the
network except the OpenStreetMap tiles of a WGS84 map: without a network the
tracks show on a blank background. A map without an ENU origin is drawn in
local metres (Leaflet's ``CRS.Simple``, no tiles).

The ellipse at the slider's time is drawn in the browser from the estimate's
centre and 2x2 covariance, with the metres-per-degree scale of the ENU origin
(the tangent-plane approximation, well under a metre off within kilometres);
the GeoJSON and KML ellipses are exact.

The page exposes ``window.sdftrackMap`` (``map``, ``overlays`` by name,
``times_s``, ``setTime(index)``) for tests and for users' own scripts.
"""

from __future__ import annotations

import base64
import html
import json
from importlib import resources

import folium
import numpy as np
from branca.element import Element, MacroElement
from jinja2 import Template

from sdftrack.io.geodetic import geodetic_from_enu
from sdftrack.report.maps import (
    ELLIPSE_SIGMA,
    ELLIPSE_VERTICES,
    JUDGEMENT_NAMES,
    MapLayers,
    finite_track,
    method_order,
)

__all__ = ["JUDGEMENT_COLOURS", "web_map_html"]

#: Colours of the judged UAV path segments.
JUDGEMENT_COLOURS = {"LOS": "#2ca02c", "OLOS": "#bcbd22", "NLOS": "#d62728", "unknown": "#7f7f7f"}
_TRACK_COLOURS = ["#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#393b79"]
_OSM_TILES = "https://tile.openstreetmap.org/{z}/{x}/{y}.png"
_OSM_ATTRIBUTION = '&copy; <a href="https://www.openstreetmap.org/copyright">OpenStreetMap</a> contributors'


def _asset(name: str) -> bytes:
    return resources.files("sdftrack.report").joinpath("assets", "leaflet", name).read_bytes()


def _inline_leaflet() -> str:
    """Leaflet's script and stylesheet as inline elements, its layer-control icons as data URIs."""
    css = _asset("leaflet.css").decode("utf-8")
    for image in ("layers.png", "layers-2x.png"):
        encoded = base64.b64encode(_asset(f"images/{image}")).decode("ascii")
        css = css.replace(f"url(images/{image})", f"url(data:image/png;base64,{encoded})")
    script = _asset("leaflet.js").decode("utf-8")
    return f"<style>{css}</style>\n<script>{script}</script>"


def _script_json(value) -> str:
    """JSON safe to place inside a <script> element (no '</script>' from user text)."""
    return json.dumps(value, allow_nan=False).replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


class _Projection:
    """ENU [m] to the map's [lat, lng]: WGS84 degrees with an origin, else [north, east] metres."""

    def __init__(self, layers: MapLayers) -> None:
        self.layers = layers
        self.geodetic = layers.origin is not None
        if self.geodetic:
            lat0, lon0, _ = layers.origin
            lat, lon, _ = geodetic_from_enu(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), layers.origin)
            self.degrees_per_m = (float(lat[1] - lat0), float(lon[0] - lon0))  # (lat per m north, lng per m east)
        else:
            self.degrees_per_m = (1.0, 1.0)

    def __call__(self, enu_m) -> list[list[float]]:
        enu_m = np.asarray(enu_m, float).reshape(-1, 3)
        if self.geodetic:
            lon_lat_alt = self.layers.lon_lat_alt(enu_m)
            return [[float(lat), float(lon)] for lon, lat, _ in lon_lat_alt]
        return [[float(north), float(east)] for east, north, _ in enu_m]


class _TimeSlider(MacroElement):
    """A Leaflet control with a range input; moving it redraws each method's ellipse at that time."""

    _template = Template(
        """
{% macro script(this, kwargs) %}
(function () {
  var map = {{ this._parent.get_name() }};
  var data = {{ this.data_json }};
  var ellipseGroups = {{ this.ellipse_groups }};
  var overlays = {{ this.overlays_js }};
  var shapes = {};
  data.methods.forEach(function (m) {
    shapes[m.name] = {
      ellipse: L.polygon([], {color: m.colour, weight: 2, fillOpacity: 0.15, className: "sdftrack-ellipse"})
        .bindTooltip(m.label),
      centre: L.circleMarker([0, 0], {radius: 4, color: m.colour, fillOpacity: 1, className: "sdftrack-centre"})
        .bindTooltip(m.label)
    };
  });
  function lastAtOrBefore(times, t) {
    var lo = 0, hi = times.length - 1, found = -1;
    while (lo <= hi) {
      var mid = (lo + hi) >> 1;
      if (times[mid] <= t) { found = mid; lo = mid + 1; } else { hi = mid - 1; }
    }
    return found;
  }
  function ring(c, cov) {
    // cov = [ee, en, nn] [m^2]; the sigma contour from the 2x2 Cholesky factor.
    var a = Math.sqrt(Math.max(cov[0], 0)), b = a > 0 ? cov[1] / a : 0;
    var d = Math.sqrt(Math.max(cov[2] - b * b, 0)), pts = [];
    for (var k = 0; k < data.vertices; k++) {
      var t = 2 * Math.PI * k / data.vertices, u = Math.cos(t) * data.sigma, v = Math.sin(t) * data.sigma;
      var east = a * u, north = b * u + d * v;
      pts.push([c[0] + north * data.degreesPerM[0], c[1] + east * data.degreesPerM[1]]);
    }
    return pts;
  }
  function setTime(index) {
    var t = data.times[index];
    label.innerHTML = "t = " + t.toFixed(1) + " s";
    data.methods.forEach(function (m) {
      var k = lastAtOrBefore(m.times, t), s = shapes[m.name], ellipseGroup = ellipseGroups[m.group];
      if (k < 0 || t - m.times[k] > data.staleS) {
        ellipseGroup.removeLayer(s.ellipse); ellipseGroup.removeLayer(s.centre); return;
      }
      s.centre.setLatLng(m.centres[k]);
      ellipseGroup.addLayer(s.centre);
      if (m.covariances[k] === null) { ellipseGroup.removeLayer(s.ellipse); return; }
      s.ellipse.setLatLngs(ring(m.centres[k], m.covariances[k]));
      ellipseGroup.addLayer(s.ellipse);
    });
  }
  var label, slider;
  var Control = L.Control.extend({
    options: {position: "bottomleft"},
    onAdd: function () {
      var box = L.DomUtil.create("div", "leaflet-bar sdftrack-time");
      box.style.background = "white"; box.style.padding = "6px 10px"; box.style.font = "12px sans-serif";
      label = L.DomUtil.create("div", "", box);
      slider = L.DomUtil.create("input", "sdftrack-slider", box);
      slider.type = "range"; slider.min = 0; slider.max = data.times.length - 1; slider.step = 1;
      slider.value = data.times.length - 1; slider.style.width = "320px";
      var legend = L.DomUtil.create("div", "", box);
      legend.innerHTML = data.legend;
      L.DomEvent.disableClickPropagation(box);
      L.DomEvent.on(slider, "input change", function () { setTime(parseInt(slider.value, 10)); });
      return box;
    }
  });
  new Control().addTo(map);
  setTime(data.times.length - 1);
  window.sdftrackMap = {map: map, overlays: overlays, times_s: data.times, setTime: function (i) {
    slider.value = i; setTime(i);
  }};
})();
{% endmacro %}
"""
    )

    def __init__(self, data: dict, ellipse_groups: list[str], overlays: dict[str, str]) -> None:
        super().__init__()
        self._name = "TimeSlider"
        self.data_json = _script_json(data)
        self.ellipse_groups = "[" + ",".join(ellipse_groups) + "]"
        # Overlay names are escaped JSON keys; values are the JavaScript variable names folium gave.
        self.overlays_js = "{" + ",".join(f"{_script_json(k)}: {v}" for k, v in overlays.items()) + "}"


def _ellipse_data(layers: MapLayers, project: _Projection, colours: dict[str, str]) -> dict:
    methods, all_times = [], []
    for name in method_order(list(layers.tracks)):
        track = layers.tracks[name]
        keep = np.all(np.isfinite(track.position_m), axis=1)
        if not keep.any():
            continue
        time_s = track.time_s[keep]
        covariance = track.covariance[keep][:, :2, :2]
        centres = project(layers.plane_points(track.position_m[keep]))
        covariances = [
            [float(c[0, 0]), float(c[0, 1]), float(c[1, 1])]
            if np.all(np.isfinite(c)) and c[0, 0] >= 0 and c[1, 1] >= 0
            else None
            for c in covariance
        ]
        methods.append(
            {
                "name": name,
                "group": 1 if ":" in name else 0,  # fused methods, then the per-UAV ones
                "label": html.escape(name),
                "colour": colours[name],
                "times": [float(t) for t in time_s],
                "centres": centres,
                "covariances": covariances,
            }
        )
        all_times.append(time_s)
    times = np.unique(np.concatenate(all_times)) if all_times else np.array([0.0])
    steps = np.diff(times)
    legend = " ".join(
        f'<span style="color:{colour}">&#9644; {name}</span>' for name, colour in JUDGEMENT_COLOURS.items()
    )
    return {
        "times": [float(t) for t in times],
        "methods": methods,
        "degreesPerM": list(project.degrees_per_m),
        "sigma": ELLIPSE_SIGMA,
        "vertices": ELLIPSE_VERTICES,
        # An estimate older than a few epochs is not shown as current (a per-UAV method that lost its UAV).
        "staleS": float(5 * np.median(steps)) if len(steps) else 1.0,
        "legend": f"UAV path: {legend}; ellipses: {ELLIPSE_SIGMA:g}σ",
    }


def web_map_html(layers: MapLayers, title: str = "sdftrack") -> str:
    """The web map of a tracking as one self-contained HTML page."""
    project = _Projection(layers)
    points = [layers.measurements.position_m]
    points += [layers.plane_points(finite_track(t)[1]) for t in layers.tracks.values()]
    if layers.truth_position_m is not None:
        points.append(layers.truth_position_m)
    every_point = np.concatenate([np.asarray(p, float).reshape(-1, 3) for p in points])
    corners = project(np.array([every_point.min(axis=0), every_point.max(axis=0)])) if len(every_point) else None

    web_map = folium.Map(
        location=corners[0] if corners else [0.0, 0.0],
        tiles=None,
        crs="EPSG3857" if project.geodetic else "Simple",
        zoom_start=14 if project.geodetic else 0,
        control_scale=project.geodetic,
        prefer_canvas=False,
    )
    # Leaflet inline instead of folium's CDN links (jQuery, Bootstrap and the marker fonts are not used).
    web_map.default_js = []
    web_map.default_css = []
    root = web_map.get_root()
    root.header.add_child(Element(_inline_leaflet()), name="leaflet_inline")
    root.header.add_child(Element(f"<title>{html.escape(title)}</title>"), name="title")
    if project.geodetic:
        folium.TileLayer(_OSM_TILES, attr=_OSM_ATTRIBUTION, name="OpenStreetMap", max_zoom=19).add_to(web_map)

    overlays: dict[str, str] = {}

    def group(name: str, show: bool = True) -> folium.FeatureGroup:
        layer = folium.FeatureGroup(name=html.escape(name), show=show).add_to(web_map)
        overlays[name] = layer.get_name()
        return layer

    uav_group = group("UAV paths (LOS/NLOS judgement)")
    for uav in layers.uav_rows():
        for state, rows in layers.judged_segments(uav):
            judgement = JUDGEMENT_NAMES.get(state, "unknown")
            folium.PolyLine(
                project(layers.measurements.position_m[rows]),
                color=JUDGEMENT_COLOURS[judgement],
                weight=4,
                opacity=0.9,
                tooltip=html.escape(f"{uav}: {judgement}"),
                class_name=f"sdftrack-uav sdftrack-{judgement}",
            ).add_to(uav_group)
    if layers.truth_position_m is not None and len(layers.truth_position_m):
        folium.PolyLine(
            project(layers.truth_position_m),
            color="black",
            weight=3,
            dash_array="6 4",
            tooltip="emitter truth",
            class_name="sdftrack-truth",
        ).add_to(group("truth"))
    colours = {}
    for index, name in enumerate(method_order(list(layers.tracks))):
        colours[name] = _TRACK_COLOURS[index % len(_TRACK_COLOURS)]
        _, xy_m = finite_track(layers.tracks[name])
        if not len(xy_m):
            continue
        folium.PolyLine(
            project(layers.plane_points(xy_m)),
            color=colours[name],
            weight=2,
            opacity=0.8,
            tooltip=html.escape(name),
            class_name="sdftrack-track",
        ).add_to(group(f"track: {name}", show=":" not in name))
    fused = group(f"fused estimates, {ELLIPSE_SIGMA:g}σ ellipses")
    per_uav = group(f"per-UAV estimates, {ELLIPSE_SIGMA:g}σ ellipses", show=False)
    folium.LayerControl(collapsed=False).add_to(web_map)
    _TimeSlider(_ellipse_data(layers, project, colours), [fused.get_name(), per_uav.get_name()], overlays).add_to(
        web_map
    )
    if corners:
        web_map.fit_bounds([corners[0], corners[1]], padding=(20, 20))
    return root.render()
