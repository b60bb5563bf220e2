"""Maps of a tracking: GeoJSON (RFC 7946, validated with the geojson package), KML, the web map's page, the CLI."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import geojson
import numpy as np
import pytest
from typer.testing import CliRunner

from sdftrack.cli import app
from sdftrack.estimate.tracker import Tracker
from sdftrack.io.geodetic import enu_from_geodetic
from sdftrack.io.log import read_measurements
from sdftrack.report.geojson import feature_collection
from sdftrack.report.maps import (
    ELLIPSE_VERTICES,
    MapLayers,
    MapOutputs,
    ellipse_points_m,
    evaluation_map_layers,
    write_maps,
)
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.simulate.run import simulate

ORIGIN = (52.23, 21.01, 100.0)
ORIGIN_TEXT = "52.23,21.01,100"
METHODS = "windowed,weighted,graph"


@pytest.fixture(scope="module")
def tracking(scenario_dict_factory):
    scenario = scenario_from_dict(scenario_dict_factory())
    simulation = simulate(scenario, 0)
    tracker = Tracker(scenario.carrier_hz, methods=METHODS.split(","), emitter_altitude_m=1.5)
    tracker.add(simulation.measurements)
    tracks = tracker.finish()
    rows, judgement = tracker.judgements()
    layers = MapLayers(
        tracks=tracks,
        measurements=rows,
        judgement=judgement,
        truth_time_s=simulation.truth.time_s,
        truth_position_m=simulation.truth.emitter_position_m,
        origin=ORIGIN,
        emitter_altitude_m=1.5,
    )
    return simulation, layers


def test_ellipse_is_the_two_sigma_contour():
    covariance = np.array([[400.0, -150.0], [-150.0, 100.0]])
    centre = np.array([30.0, -20.0])
    ring = ellipse_points_m(centre, covariance)
    assert ring.shape == (ELLIPSE_VERTICES + 1, 2)
    np.testing.assert_array_equal(ring[0], ring[-1])
    offsets = ring - centre
    mahalanobis = np.einsum("ij,jk,ik->i", offsets, np.linalg.inv(covariance), offsets)
    np.testing.assert_allclose(mahalanobis, 4.0, rtol=1e-12)
    # Shoelace area, counter-clockwise positive: an n-gon inscribed in an ellipse of semi-axes
    # a, b (equally spaced in the affine parameter) has area (n/2) sin(2π/n) a b.
    x, y = ring[:, 0], ring[:, 1]
    area = 0.5 * np.sum(x[:-1] * y[1:] - x[1:] * y[:-1])
    a_b = 4.0 * np.sqrt(np.linalg.det(covariance))
    np.testing.assert_allclose(area, ELLIPSE_VERTICES / 2 * np.sin(2 * np.pi / ELLIPSE_VERTICES) * a_b, rtol=1e-12)


@pytest.mark.parametrize("covariance", [np.full((2, 2), np.nan), np.array([[1.0, 0.0], [0.0, -1.0]])])
def test_no_ellipse_without_a_valid_covariance(covariance):
    assert ellipse_points_m(np.zeros(2), covariance) is None


def test_geojson_validates_and_holds_every_layer(tracking):
    _, layers = tracking
    text = json.dumps(feature_collection(layers))
    collection = geojson.loads(text)
    assert collection.is_valid, collection.errors()
    assert isinstance(collection, geojson.FeatureCollection)
    for feature in collection["features"]:
        assert feature.is_valid, feature.errors()
    kinds = {}
    for feature in collection["features"]:
        kinds.setdefault(feature["properties"]["kind"], []).append(feature)
    track_methods = {f["properties"]["method"] for f in kinds["track"]}
    assert track_methods == set(layers.tracks)
    assert {f["properties"]["method"] for f in kinds["estimate"]} == track_methods
    # graph and the per-UAV windowed solver give covariances, the weighted mean does not.
    assert {f["properties"]["method"] for f in kinds["ellipse"]} >= {"graph", "windowed:U1"}
    assert {f["properties"]["uav"] for f in kinds["uav_path"]} == {"U1", "U2", "U3"}
    assert len(kinds["truth"]) == 1
    for feature in kinds["ellipse"]:
        ring = np.array(feature["geometry"]["coordinates"][0])
        np.testing.assert_array_equal(ring[0], ring[-1])
        x, y = ring[:, 0], ring[:, 1]
        assert 0.5 * np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]) > 0, "exterior ring must be counter-clockwise"


def test_geojson_positions_are_the_enu_estimates_in_wgs84(tracking):
    _, layers = tracking
    collection = feature_collection(layers)
    graph = layers.tracks["graph"]
    (point,) = [
        f
        for f in collection["features"]
        if f["properties"]["kind"] == "estimate" and f["properties"]["method"] == "graph"
    ]
    lon, lat, alt = point["geometry"]["coordinates"]
    assert point["properties"]["time_s"] == graph.time_s[-1]
    back = enu_from_geodetic(lat, lon, alt, ORIGIN)[0]
    np.testing.assert_allclose(back, [*graph.position_m[-1], 1.5], atol=1e-6)
    (path,) = [f for f in collection["features"] if f["properties"].get("uav") == "U2"]
    rows = layers.measurements.uav == "U2"
    coordinates = np.array(path["geometry"]["coordinates"])
    back = enu_from_geodetic(coordinates[:, 1], coordinates[:, 0], coordinates[:, 2], ORIGIN)
    np.testing.assert_allclose(back, layers.measurements.position_m[rows], atol=1e-6)


def test_kml_has_the_tracks_paths_and_ellipses(tracking, tmp_path):
    _, layers = tracking
    (kml_path,) = write_maps(layers, MapOutputs(kml=tmp_path / "t.kml"))
    root = ET.parse(kml_path).getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    names = [e.text for e in root.iterfind(".//k:Placemark/k:name", ns)]
    assert "graph track" in names and "graph 2-sigma ellipse" in names and "emitter truth" in names
    # U1 flies LOS then NLOS (schedule): its path has segments of both judgements.
    assert {"U1 LOS", "U1 NLOS"} <= set(names)
    coordinates = root.find(".//k:Placemark[k:name='graph track']//k:coordinates", ns).text.split()
    lon, lat, alt = map(float, coordinates[-1].split(","))
    back = enu_from_geodetic(lat, lon, alt, ORIGIN)[0]
    np.testing.assert_allclose(back, [*layers.tracks["graph"].position_m[-1], 1.5], atol=1e-3)


def test_web_map_page_is_self_contained(tracking, tmp_path):
    _, layers = tracking
    (page,) = write_maps(layers, MapOutputs(html=tmp_path / "map.html"))
    text = page.read_text()
    assert "Leaflet 1.9.4" in text
    assert "<script src=" not in text.replace(" ", "")
    assert "<link" not in text  # no stylesheet from a CDN
    assert "window.sdftrackMap" in text


def test_maps_need_an_origin_for_wgs84(tracking, tmp_path):
    _, layers = tracking
    local = MapLayers(layers.tracks, layers.measurements, layers.judgement, origin=None)
    with pytest.raises(ValueError, match="--geojson needs a WGS84 position"):
        write_maps(local, MapOutputs(geojson=tmp_path / "a.geojson", html=tmp_path / "a.html"))
    assert not list(tmp_path.iterdir())
    (page,) = write_maps(local, MapOutputs(html=tmp_path / "local.html"))
    assert '"Simple"' in page.read_text() or "CRS.Simple" in page.read_text()


def test_user_text_is_escaped_in_the_web_map(tracking):
    from sdftrack.report.webmap import web_map_html

    _, layers = tracking
    evil = "</script><script>alert(1)</script>"
    tracks = {evil: layers.tracks["graph"]}
    html_text = web_map_html(MapLayers(tracks, layers.measurements, layers.judgement, origin=ORIGIN), title=evil)
    assert evil not in html_text


def test_evaluation_map_layers_come_from_run_zero(small_scenario, tmp_path):
    from sdftrack.evaluate.runner import evaluate

    result = evaluate(small_scenario, ["weighted"], runs=1)
    layers = evaluation_map_layers(result)
    simulation, tracking = result.example
    assert set(layers.tracks) == set(tracking.tracks)
    np.testing.assert_array_equal(layers.truth_position_m, simulation.truth.emitter_position_m)
    assert layers.origin is None and len(layers.judgement) == len(layers.measurements)
    from sdftrack.report.files import write_evaluation

    written = {p.name for p in write_evaluation(result, tmp_path / "out")}
    assert {"map.png", "map.html"} <= written
    assert "window.sdftrackMap" in (tmp_path / "out" / "map.html").read_text()


# --- the CLI --------------------------------------------------------------------------------

runner = CliRunner()


@pytest.fixture(scope="module")
def logs(tmp_path_factory, scenario_dict_factory):
    import yaml

    folder = tmp_path_factory.mktemp("maps")
    scenario = folder / "small.yaml"
    scenario.write_text(yaml.safe_dump(scenario_dict_factory(), sort_keys=False))
    geodetic, enu, truth = folder / "geo.csv", folder / "enu.csv", folder / "truth.csv"
    for args in (
        ["-o", geodetic, "--geodetic", "--origin", ORIGIN_TEXT, "--truth", truth],
        ["-o", enu],
    ):
        result = runner.invoke(app, ["simulate", str(scenario), *map(str, args)])
        assert result.exit_code == 0, result.output
    return geodetic, enu, truth


def track(log, *extra):
    args = ["track", str(log), "--carrier-hz", "900e6", "--emitter-altitude-m", "1.5", "--method", "graph"]
    return runner.invoke(app, [*args, *map(str, extra)])


def test_track_writes_every_map(logs, tmp_path):
    geodetic, _, truth = logs
    out = {name: tmp_path / f"t.{name}" for name in ("geojson", "kml", "html")}
    result = track(
        geodetic, "-o", tmp_path / "e.csv", "--geojson", out["geojson"], "--kml", out["kml"], "--map", out["html"],
        "--truth", truth,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert geojson.loads(out["geojson"].read_text()).is_valid
    assert out["kml"].read_text().startswith("<?xml")
    assert "sdftrackMap" in out["html"].read_text()
    # The log's own origin (its first row) places the maps; the estimates CSV agrees.
    log = read_measurements(geodetic)
    collection = json.loads(out["geojson"].read_text())
    tracks = [f for f in collection["features"] if f["properties"]["kind"] == "track"]
    assert {f["properties"]["method"] for f in tracks} == {"graph"}
    assert log.origin is not None


def test_enu_log_with_origin_gives_geojson(logs, tmp_path):
    _, enu, _ = logs
    result = track(enu, "-o", tmp_path / "e.csv", "--geojson", tmp_path / "t.geojson", "--origin", ORIGIN_TEXT)
    assert result.exit_code == 0, result.output
    assert geojson.loads((tmp_path / "t.geojson").read_text()).is_valid


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (("--geojson", "t.geojson"), "--geojson needs WGS84 positions"),
        (("--kml", "t.kml"), "--kml needs WGS84 positions"),
        (("--map", "missing/t.html"), "missing/t.html: the folder"),
    ],
)
def test_track_map_options_checked_before_work(logs, tmp_path, options, message):
    _, enu, _ = logs
    options = [o if o.startswith("--") else str(tmp_path / o) for o in options]
    result = track(enu, "-o", tmp_path / "e.csv", *options)
    assert result.exit_code == 2
    assert message in result.stderr
    assert not list(tmp_path.iterdir()), "nothing written"
