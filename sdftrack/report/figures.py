"""Figures of an evaluation, drawn from the result object only (no simulation, no estimation here)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sdftrack.evaluate.results import EvaluationResult
from sdftrack.methods import GRAPH, PER_UAV_METHODS, SMOOTHER, WEIGHTED, WINDOWED, method_of
from sdftrack.types import Propagation

_STATE_COLOURS = {Propagation.LOS: "tab:green", Propagation.OLOS: "tab:olive", Propagation.NLOS: "tab:red"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def propagation_timeline(result: EvaluationResult, path: Path) -> None:
    """LOS/OLOS/NLOS of each UAV over time (the founding paper's Fig. 3), run 0."""
    plt = _pyplot()
    simulation = result.example[0]
    truth = simulation.truth
    uavs = list(truth.propagation)
    fig, ax = plt.subplots(figsize=(9, 0.6 * len(uavs) + 1.2))
    for row, uav in enumerate(uavs):
        states = truth.propagation[uav]
        for state, colour in _STATE_COLOURS.items():
            mask = states == state
            ax.scatter(truth.time_s[mask], np.full(mask.sum(), row), c=colour, marker="|", s=120, label=state.name)
    handles = {h.get_label(): h for h in ax.collections if h.get_offsets().size}
    if handles:
        ax.legend(handles.values(), handles.keys(), loc="upper right", ncol=3, fontsize=8)
    ax.set_yticks(range(len(uavs)), uavs)
    ax.set_xlabel("time [s]")
    ax.set_title("Propagation state per UAV")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def doppler_curves(result: EvaluationResult, path: Path, uavs: list[str] | None = None) -> None:
    """True and measured DFS of two UAVs, NLOS epochs marked (the founding paper's Fig. 4), run 0."""
    plt = _pyplot()
    simulation = result.example[0]
    measurements = simulation.measurements
    uavs = uavs or measurements.uav_ids[:2]
    fig, axes = plt.subplots(len(uavs), 1, figsize=(9, 3 * len(uavs)), sharex=True, squeeze=False)
    for ax, uav in zip(axes[:, 0], uavs, strict=True):
        rows = measurements.uav == uav
        nlos = simulation.true_propagation[rows] == Propagation.NLOS
        time_s = measurements.time_s[rows]
        ax.plot(time_s, simulation.true_doppler_hz[rows], "k-", lw=1.2, label="true")
        ax.plot(
            time_s[~nlos], measurements.doppler_hz[rows][~nlos], ".", c="tab:blue", ms=3, label="measured (LOS/OLOS)"
        )
        ax.plot(time_s[nlos], measurements.doppler_hz[rows][nlos], ".", c="tab:red", ms=3, label="measured (NLOS)")
        ax.set_ylabel(f"{uav} DFS [Hz]")
        ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def single_uav_errors(result: EvaluationResult, path: Path) -> None:
    """RMS error over runs of each UAV's own estimates (windowed and, if run, EKF) against time."""
    plt = _pyplot()
    names = [n for n in result.track_names if method_of(n) in PER_UAV_METHODS]
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for name in names:
        style = "-" if method_of(name) == WINDOWED else "--"
        ax.plot(result.time_s, result.rms_error_m(name), style, lw=1, label=name)
    ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("RMS position error [m]")
    ax.set_title("Single-UAV errors")
    if names:
        ax.legend(fontsize=7, ncol=2)
    else:  # e.g. --method graph: say so rather than draw an empty legend
        ax.text(0.5, 0.5, "no per-UAV method in this evaluation", transform=ax.transAxes, ha="center")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fusion_errors(result: EvaluationResult, path: Path) -> None:
    """Fused errors against time with the band of the per-UAV windowed errors (the paper's Fig. 6)."""
    plt = _pyplot()
    windowed = [n for n in result.track_names if method_of(n) == WINDOWED]
    fig, ax = plt.subplots(figsize=(9, 4.5))
    if windowed:
        per_uav = np.array([result.rms_error_m(n) for n in windowed])
        finite = np.isfinite(per_uav)
        covered = finite.any(axis=0)
        # Epochs where no UAV has a fix yet stay blank rather than warn.
        low = np.where(covered, np.where(finite, per_uav, np.inf).min(axis=0), np.nan)
        high = np.where(covered, np.where(finite, per_uav, -np.inf).max(axis=0), np.nan)
        ax.fill_between(result.time_s, low, high, where=covered, color="0.85", label="single UAVs (min-max)")
    for name in (n for n in result.track_names if method_of(n) not in PER_UAV_METHODS):
        ax.plot(result.time_s, result.rms_error_m(name), lw=1.2, label=name)
    bound = result.bound_m
    if np.isfinite(bound).any():
        ax.plot(result.time_s, bound, "k:", lw=1.2, label="PCRLB")
    ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("RMS position error [m]")
    ax.set_title("Cooperative fusion")
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def trajectory_map(result: EvaluationResult, path: Path) -> None:
    """Map of the UAV and emitter trajectories and the fused estimates of run 0."""
    plt = _pyplot()
    simulation, tracking = result.example
    truth = simulation.truth
    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    for uav, position in truth.uav_position_m.items():
        ax.plot(position[:, 0], position[:, 1], lw=0.8, label=f"{uav} flight")
    ax.plot(truth.emitter_position_m[:, 0], truth.emitter_position_m[:, 1], "k-", lw=2.5, label="emitter (truth)")
    for name in (WEIGHTED, GRAPH, SMOOTHER):
        if name in tracking.tracks:
            track = tracking.tracks[name]
            ax.plot(track.position_m[:, 0], track.position_m[:, 1], ".", ms=2, label=name)
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


FIGURES = {
    "propagation.png": propagation_timeline,
    "doppler.png": doppler_curves,
    "single_uav_errors.png": single_uav_errors,
    "fusion_errors.png": fusion_errors,
    "map.png": trajectory_map,
}


def plain_text_figures():
    """A context in which matplotlib draws every text as given: UAV ids and scenario names come from
    users, and a ``$`` in one would otherwise start a mathtext formula that may not parse."""
    import matplotlib

    return matplotlib.rc_context({"text.parse_math": False})


def write_figures(result: EvaluationResult, folder: Path) -> list[Path]:
    """Draw every figure into ``folder``; return the paths."""
    paths = []
    with plain_text_figures():
        for name, draw in FIGURES.items():
            draw(result, folder / name)
            paths.append(folder / name)
        if result.scenario.city is not None:
            from sdftrack.report.city_map import city_map

            city_map(result, folder / "city_map.png")
            paths.append(folder / "city_map.png")
    return paths
