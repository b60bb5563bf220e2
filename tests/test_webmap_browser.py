"""The web map in a real headless browser (Debian's Chromium driven by playwright), with no network.

Every request that is not for the page itself is refused, as on a machine offline:
the page must load with no JavaScript error, show its layers, and the slider must
move the ellipses. Skipped where Chromium is not installed, except in CI
(``CI`` set), where .ci/run installs it and a missing browser is a failure.
"""

from __future__ import annotations

import os
import shutil

import pytest

from sdftrack.estimate.tracker import Tracker
from sdftrack.report.maps import MapLayers, MapOutputs, write_maps
from sdftrack.scenario.load import scenario_from_dict
from sdftrack.simulate.run import simulate

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

if not os.path.exists(CHROMIUM):
    if os.environ.get("CI"):
        pytest.fail("Chromium is not installed (.ci/run installs Debian's chromium)", pytrace=False)
    pytest.skip("Chromium is not installed (apt-get install chromium)", allow_module_level=True)
sync_playwright = pytest.importorskip("playwright.sync_api").sync_playwright


@pytest.fixture(scope="module")
def pages(tmp_path_factory, scenario_dict_factory):
    """The small scenario's web map, in WGS84 (with tiles) and in local metres."""
    folder = tmp_path_factory.mktemp("webmap")
    scenario = scenario_from_dict(scenario_dict_factory())
    simulation = simulate(scenario, 0)
    tracker = Tracker(scenario.carrier_hz, methods=["windowed", "weighted", "graph"], emitter_altitude_m=1.5)
    tracker.add(simulation.measurements)
    tracks = tracker.finish()
    rows, judgement = tracker.judgements()
    out = {}
    for name, origin in (("wgs84", (52.23, 21.01, 100.0)), ("local", None)):
        layers = MapLayers(
            tracks, rows, judgement, simulation.truth.time_s, simulation.truth.emitter_position_m, origin, 1.5
        )
        (out[name],) = write_maps(layers, MapOutputs(html=folder / f"{name}.html"))
    return out


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        yield browser
        browser.close()


def open_offline(browser, path):
    """The page loaded with every non-file request refused; returns (page, JavaScript errors, refused URLs)."""
    page = browser.new_page(viewport={"width": 1000, "height": 760})
    errors, refused = [], []
    page.on("pageerror", lambda error: errors.append(str(error)))

    def refuse(route):
        refused.append(route.request.url)
        route.abort()

    page.route(lambda url: not url.startswith("file:"), refuse)
    page.goto(path.as_uri())
    page.wait_for_function("window.sdftrackMap !== undefined", timeout=20000)
    return page, errors, refused


def ellipse_paths(page) -> list[str]:
    return page.eval_on_selector_all("path.sdftrack-ellipse", "paths => paths.map(p => p.getAttribute('d'))")


@pytest.mark.parametrize("name", ["wgs84", "local"])
def test_page_loads_offline_with_its_layers(browser, pages, name):
    page, errors, refused = open_offline(browser, pages[name])
    assert errors == []
    labels = page.eval_on_selector_all(
        ".leaflet-control-layers-overlays label", "ls => ls.map(l => l.innerText.trim())"
    )
    assert {"UAV paths (LOS/NLOS judgement)", "truth", "track: graph", "track: weighted"} <= set(labels)
    assert any(label.startswith("fused estimates") for label in labels)
    # Drawn as SVG: the judged UAV paths (LOS and NLOS stretches), the truth, the tracks, the ellipses.
    assert page.locator("path.sdftrack-LOS").count() >= 3
    assert page.locator("path.sdftrack-NLOS").count() >= 3
    assert page.locator("path.sdftrack-truth").count() == 1
    assert page.locator("path.sdftrack-track").count() >= 2
    assert len(ellipse_paths(page)) >= 1
    # Only map tiles were asked for over the network (and none at all in local metres).
    assert all("tile.openstreetmap.org" in url for url in refused)
    if name == "local":
        assert refused == []
    else:
        assert refused
    page.close()


def test_slider_moves_the_ellipses(browser, pages):
    page, errors, _ = open_offline(browser, pages["wgs84"])
    slider = page.locator("input.sdftrack-slider")
    times = page.evaluate("window.sdftrackMap.times_s")
    assert int(slider.get_attribute("max")) == len(times) - 1
    at_end = ellipse_paths(page)
    label_at_end = page.locator(".sdftrack-time div").first.inner_text()
    # Drag the slider as a user would: focus it and step it back with the keyboard.
    slider.focus()
    page.keyboard.press("Home")
    for _ in range(40):
        page.keyboard.press("ArrowRight")
    assert int(slider.input_value()) == 40
    moved = ellipse_paths(page)
    assert moved and moved != at_end
    assert page.locator(".sdftrack-time div").first.inner_text() != label_at_end
    assert f"t = {times[40]:.1f} s" in page.locator(".sdftrack-time div").first.inner_text()
    assert errors == []
    page.close()
