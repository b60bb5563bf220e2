"""Writing the maps of a tracking or an evaluation: GeoJSON, KML and the web map, each written whole or not at all.

The layers and their geometry are :mod:`sdftrack.report.maps`; each format renders them in its own
module (:mod:`~sdftrack.report.geojson`, :mod:`~sdftrack.report.kml`, :mod:`~sdftrack.report.webmap`).
"""

from __future__ import annotations

import os
from pathlib import Path

from sdftrack.io.atomic import atomic_write_text
from sdftrack.report.geojson import geojson_text
from sdftrack.report.kml import kml_text
from sdftrack.report.maps import MapLayers, MapOutputs, evaluation_map_layers
from sdftrack.report.webmap import web_map_html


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
    if layers.origin is None and outputs.needs_origin:
        raise ValueError(f"--{outputs.needs_origin[0]} needs a WGS84 position: give --origin LAT,LON,ALT")
    rendered: list[tuple[Path, str]] = []
    if outputs.geojson is not None:
        rendered.append((Path(outputs.geojson), geojson_text(layers)))
    if outputs.kml is not None:
        rendered.append((Path(outputs.kml), kml_text(layers, title)))
    if outputs.html is not None:
        rendered.append((Path(outputs.html), web_map_html(layers, title)))
    for path, text in rendered:
        atomic_write_text(path, text)
    return [path for path, _ in rendered]


def write_evaluation_web_map(result, path: str | os.PathLike[str]) -> Path | None:
    """Write ``map.html`` of an evaluation's run 0 (see :func:`evaluation_map_layers`); None if no example."""
    layers = evaluation_map_layers(result)
    if layers is None:
        return None
    atomic_write_text(path, web_map_html(layers, title=f"sdftrack: {result.scenario.name}"))
    return Path(path)
