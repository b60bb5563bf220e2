"""A sweep's outputs: ``sweep.csv``, ``sweep.png`` and the terminal table, drawn from the result only."""

from __future__ import annotations

import csv
import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from rich.markup import escape
from rich.table import Table

from sdftrack.evaluate.sweep import SweepResult
from sdftrack.report.figures import plain_text_figures

#: Columns after the parameter paths.
COLUMNS = ("method", "runs", "mean_error_m", "ci95_low_m", "ci95_high_m", "rmse_m", "coverage", "pcrlb_rms_m")

#: Single-UAV rows (pooled over the UAVs) are drawn dashed.
_SINGLE_UAV = ("windowed", "ekf")


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return "" if not math.isfinite(value) else f"{value:.6g}"
    return str(value)


def write_sweep_csv(result: SweepResult, path: Path) -> None:
    """One row per point per method: the parameter values, then :data:`COLUMNS` (empty: undefined)."""
    paths = result.sweep.parameter_paths
    with Path(path).open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow([*paths, *COLUMNS])
        for row in result.rows():
            writer.writerow([_cell(row[key]) for key in (*paths, *COLUMNS)])


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _axis(values: list[Any]) -> tuple[np.ndarray, list[str] | None]:
    """Numeric x positions of parameter values, and tick labels when they are not numbers."""
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=float), None
    return np.arange(len(values), dtype=float), [str(v) for v in values]


def sweep_figure(result: SweepResult, path: Path) -> None:
    """Every method's mean error with its 95 % band against the first parameter, and the PCRLB.

    With a second parameter, one panel per value of it.
    """
    plt = _pyplot()
    spec = result.sweep.spec
    first = spec.parameters[0]
    second = spec.parameters[1] if len(spec.parameters) > 1 else None
    panels = second.values if second else [None]
    rows = result.rows()
    methods = list(dict.fromkeys(row["method"] for row in rows))
    x_all, ticks = _axis(first.values)
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 4.8), sharey=True, squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, panel in zip(axes[0], panels, strict=True):
        panel_rows = [r for r in rows if second is None or r[second.path] == panel]
        for i, method in enumerate(methods):
            by_value = {r[first.path]: r for r in panel_rows if r["method"] == method}
            present = [j for j, v in enumerate(first.values) if v in by_value]
            if not present:
                continue
            x = x_all[present]
            picked = [by_value[first.values[j]] for j in present]
            mean = np.array([r["mean_error_m"] for r in picked])
            low = np.array([r["ci95_low_m"] for r in picked])
            high = np.array([r["ci95_high_m"] for r in picked])
            colour = colours[i % len(colours)]
            style = "--" if method in _SINGLE_UAV else "-"
            label = f"{method} (single UAV)" if method in _SINGLE_UAV else method
            ax.plot(x, mean, style, marker="o", ms=3, lw=1.3, color=colour, label=label)
            # A t interval of few runs may reach below zero: clip it to the log axis.
            ax.fill_between(x, np.maximum(low, 0.05 * mean), high, color=colour, alpha=0.18, lw=0)
        bound_rows = {r[first.path]: r["pcrlb_rms_m"] for r in panel_rows}
        present = [j for j, v in enumerate(first.values) if v in bound_rows]
        bound = np.array([bound_rows[first.values[j]] for j in present])
        if np.isfinite(bound).any():
            ax.plot(x_all[present], bound, "k:", lw=1.5, label="PCRLB (RMS)")
        ax.set_yscale("log")
        ax.set_xlabel(first.label or first.path)
        if ticks:
            ax.set_xticks(x_all, ticks)
        elif all(isinstance(v, int) for v in first.values):
            ax.set_xticks(x_all)
        if second is not None:
            ax.set_title(f"{second.label or second.path} = {panel}")
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].set_ylabel("position error [m]: mean over runs, 95 % CI")
    axes[0, -1].legend(fontsize=7, ncol=2, loc="best")
    runs = max((r["runs"] for r in rows), default=0)
    fig.suptitle(f"{spec.name}: {runs} run(s) per point")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def sweep_table(result: SweepResult) -> Table:
    """Mean error [m] of every method (rows) at every sweep point (columns), and the PCRLB."""
    rows = result.rows()
    paths = result.sweep.parameter_paths
    methods = list(dict.fromkeys(row["method"] for row in rows))
    names = ", ".join(paths)
    table = Table(title=escape(f"{result.sweep.spec.name}: mean error [m] over runs ({names}); CIs in sweep.csv"))
    table.add_column("method", no_wrap=True)
    cells: dict[tuple[str, int], dict] = {}
    for index, point in enumerate(result.sweep.points):
        table.add_column(escape(", ".join(str(point.values[p]) for p in paths)), justify="right", no_wrap=True)
        for row in rows:
            if all(row[p] == point.values[p] for p in paths):
                cells[row["method"], index] = row
    columns = range(len(result.sweep.points))

    def metres(value: float) -> str:
        return f"{value:,.1f}" if math.isfinite(value) else "-"

    for method in methods:
        table.add_row(
            escape(method),
            *(metres(cells[method, i]["mean_error_m"]) if (method, i) in cells else "-" for i in columns),
        )
    bounds = []
    for i in columns:
        found = [row["pcrlb_rms_m"] for (_, j), row in cells.items() if j == i]
        bounds.append(metres(found[0]) if found else "-")
    table.add_row("PCRLB (RMS)", *bounds)
    return table


def write_sweep(result: SweepResult, folder: Path, figure: bool = True) -> list[Path]:
    """Write ``sweep.csv`` (and ``sweep.png``) into ``folder``, all or nothing."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder, prefix=".sweep-") as staging_name:
        staging = Path(staging_name)
        write_sweep_csv(result, staging / "sweep.csv")
        if figure:
            with plain_text_figures():
                sweep_figure(result, staging / "sweep.png")
        written = []
        for item in sorted(staging.iterdir()):
            target = folder / item.name
            shutil.move(str(item), target)
            written.append(target)
    return written
