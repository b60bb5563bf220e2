"""Figure of a city scenario: buildings, the emitter's street route, UAV tracks coloured by propagation state.

Drawn from the evaluation result only (run 0, ``result.example``) and the scenario's ``city``
section (the buildings are regenerated from it, which is cheap and deterministic).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sdftrack.evaluate.results import EvaluationResult
from sdftrack.methods import GRAPH, SMOOTHER, WEIGHTED
from sdftrack.types import Propagation

#: Colours of the propagation states, as in the propagation timeline of :mod:`sdftrack.report.figures`.
STATE_COLOURS = {Propagation.LOS: "tab:green", Propagation.OLOS: "tab:olive", Propagation.NLOS: "tab:red"}
#: Fused tracks drawn as estimates, when they were run.
ESTIMATE_TRACKS = (WEIGHTED, GRAPH, SMOOTHER)
_ESTIMATE_COLOURS = {WEIGHTED: "tab:blue", GRAPH: "tab:purple", SMOOTHER: "tab:cyan"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def state_segments(position_m: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Segments between consecutive epochs of one track, each coloured by the state at its start.

    Parameters
    ----------
    position_m : ndarray (K, 2 or 3)
        Track positions on the epochs [m].
    states : ndarray (K,) of int
        Propagation state per epoch.

    Returns
    -------
    segments : ndarray (K - 1, 2, 2)
        Segment ends (x, y) [m].
    colours : list of str
        Matplotlib colour per segment.
    """
    xy = np.asarray(position_m, float)[:, :2]
    segments = np.stack([xy[:-1], xy[1:]], axis=1)
    colours = [STATE_COLOURS[Propagation(int(s))] for s in np.asarray(states)[:-1]]
    return segments, colours


def city_map(result: EvaluationResult, path: Path) -> None:
    """Map of run 0 in its city: buildings shaded by height, the emitter's route, the UAV tracks
    coloured by LOS / OLOS / NLOS at each epoch, and the fused estimates.

    Parameters
    ----------
    result : EvaluationResult
        An evaluation of a scenario with a ``city`` section.
    path : Path
        PNG file to write.

    Raises
    ------
    ValueError
        When the scenario has no ``city``.
    """
    from matplotlib.collections import LineCollection, PolyCollection
    from matplotlib.lines import Line2D

    from sdftrack.simulate.city import City

    scenario = result.scenario
    if scenario.city is None:
        raise ValueError("city_map needs a scenario with a `city` section")
    plt = _pyplot()
    city = City.from_spec(scenario.city)
    simulation, tracking = result.example
    truth = simulation.truth

    fig, ax = plt.subplots(figsize=(8.5, 8.0))
    footprints, heights_m = city.footprints()
    outlines = [np.asarray(polygon.exterior.coords)[:-1] for polygon in footprints]
    buildings = PolyCollection(outlines, array=heights_m, cmap="Greys", edgecolors="none", alpha=0.75, zorder=1)
    buildings.set_clim(0.0, float(np.max(heights_m)) if len(heights_m) else 1.0)
    ax.add_collection(buildings)
    fig.colorbar(buildings, ax=ax, shrink=0.7, pad=0.02, label="building height [m]")

    for uav, position in truth.uav_position_m.items():
        segments, colours = state_segments(position, truth.propagation[uav])
        ax.add_collection(LineCollection(segments, colors=colours, linewidths=1.3, zorder=3))
        ax.annotate(uav, position[-1, :2], fontsize=8, xytext=(3, 3), textcoords="offset points", zorder=5)
    starts = np.array([p[0, :2] for p in truth.uav_position_m.values()])
    ax.plot(starts[:, 0], starts[:, 1], "o", c="tab:blue", ms=8, mec="k", zorder=6)

    emitter = truth.emitter_position_m
    ax.plot(emitter[:, 0], emitter[:, 1], "-", c="k", lw=2.5, zorder=4)
    ax.plot(*emitter[0, :2], "o", c="tab:red", ms=8, mec="k", zorder=6)
    ax.plot(*emitter[-1, :2], "s", c="tab:red", ms=7, mec="k", zorder=6)
    drawn_estimates = []
    for name in ESTIMATE_TRACKS:
        if name in tracking.tracks and len(tracking.tracks[name]):
            xy = tracking.tracks[name].position_m
            ax.plot(xy[:, 0], xy[:, 1], ".", ms=2.0, c=_ESTIMATE_COLOURS[name], alpha=0.7, zorder=4)
            drawn_estimates.append(name)

    states = np.concatenate(list(truth.propagation.values()))
    shares = {state: float(np.mean(states == state)) for state in STATE_COLOURS}
    handles = [
        Line2D([], [], color=colour, lw=2, label=f"UAV track, {state.name} ({100 * shares[state]:.0f} %)")
        for state, colour in STATE_COLOURS.items()
    ]
    handles += [
        Line2D([], [], color="k", lw=2.5, label="emitter route (truth)"),
        Line2D([], [], ls="", marker="o", c="tab:red", mec="k", label="emitter start (square: end)"),
        Line2D([], [], ls="", marker="o", c="tab:blue", mec="k", label="UAV launch point"),
    ]
    handles += [
        Line2D([], [], ls="", marker=".", c=_ESTIMATE_COLOURS[n], ms=8, label=f"{n} estimates") for n in drawn_estimates
    ]
    ax.legend(handles=handles, fontsize=7, loc="upper left", framealpha=0.9)

    # Frame: the city and every track, with a margin.
    x_min, y_min, x_max, y_max = city.bounds_m
    track_xy = np.concatenate([p[:, :2] for p in truth.uav_position_m.values()] + [emitter[:, :2]])
    low = np.minimum([x_min, y_min], track_xy.min(axis=0))
    high = np.maximum([x_max, y_max], track_xy.max(axis=0))
    margin = 0.03 * float(np.max(high - low))
    ax.set_xlim(low[0] - margin, high[0] + margin)
    ax.set_ylim(low[1] - margin, high[1] + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    guided = " (closed-loop guidance)" if scenario.guidance.enabled else ""
    ax.set_title(f"{scenario.name}: {len(city)} buildings, run 0{guided}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
