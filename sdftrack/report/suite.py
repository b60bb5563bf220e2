"""Reporting a scenario suite: one row per scenario, suite.json, suite.csv and the RMSE/bound figure.

Everything here reads the suite summary (:meth:`~sdftrack.evaluate.suite.SuiteResult.summary`,
the content of suite.json) only, so a stored suite.json can be tabulated again
(docs/scripts/suite_table.py).
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import tempfile
from pathlib import Path

from rich.markup import escape
from rich.table import Table

from sdftrack.evaluate.suite import SuiteResult
from sdftrack.methods import EKF, GRAPH, SMOOTHER, WEIGHTED, WEIGHTED_EKF, WINDOWED, method_of
from sdftrack.report.files import json_safe

#: Methods drawn in the figure, in this order (those a suite's scenarios have).
FIGURE_METHODS: tuple[str, ...] = (WEIGHTED, WEIGHTED_EKF, GRAPH, SMOOTHER)

#: Columns of a suite row: key, heading, kind (``ratio``, ``share`` or ``metres``).
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("graph_rmse_over_bound", "graph /bound", "ratio"),
    ("smoother_rmse_over_bound", "smoother /bound", "ratio"),
    ("graph_inside_two_sigma", "graph in 2σ", "share"),
    ("graph_coverage", "graph epochs", "share"),
    ("nlos_recall", "NLOS recall", "share"),
    ("nlos_false_alarm_rate", "NLOS false alarms", "share"),
    ("graph_over_weighted", "graph /weighted", "ratio"),
    ("graph_rmse_m", "graph RMSE [m]", "metres"),
    ("pcrlb_rms_m", "bound RMS [m]", "metres"),
)

#: Per-UAV methods whose 2σ coverage a row gives as the range over the scenario's UAVs (#14 F): the
#: lowest and the highest of the ``<method>:<uav>`` tracks' ``inside_two_sigma``.
UAV_COVERAGE_METHODS: tuple[tuple[str, str], ...] = ((WINDOWED, "windowed in 2σ"), (EKF, "EKF in 2σ"))


def uav_coverage_keys(method: str) -> tuple[str, str]:
    """Row keys of a per-UAV method's lowest and highest 2σ coverage over the UAVs."""
    return f"{method}_inside_two_sigma_lowest", f"{method}_inside_two_sigma_highest"


#: Every numeric key of a row, in suite.csv's order.
ROW_KEYS: tuple[str, ...] = (
    *(key for key, _, _ in COLUMNS),
    *(key for method, _ in UAV_COVERAGE_METHODS for key in uav_coverage_keys(method)),
)


def _number(value) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def suite_row(metrics: dict) -> dict[str, float | str | None]:
    """The row of one scenario: its split and every :data:`COLUMNS` value (None where not measured).

    Parameters
    ----------
    metrics : dict
        One scenario's entry of suite.json (its metrics.json fields and ``split``).
    """
    if "failed" in metrics:
        return {"split": metrics["split"], "failed": metrics["failed"], **{key: None for key in ROW_KEYS}}
    methods = metrics.get("methods", {})
    graph, smoother, weighted = (methods.get(name, {}) for name in (GRAPH, SMOOTHER, WEIGHTED))
    graph_rmse, weighted_rmse = _number(graph.get("rmse_m")), _number(weighted.get("rmse_m"))
    sensing = metrics.get("nlos_sensing", {})
    return {
        "split": metrics["split"],
        "graph_rmse_over_bound": _number(graph.get("rmse_over_bound")),
        "smoother_rmse_over_bound": _number(smoother.get("rmse_over_bound")),
        "graph_inside_two_sigma": _number(graph.get("inside_two_sigma")),
        "graph_coverage": _number(graph.get("coverage")),
        "nlos_recall": _number(sensing.get("recall")),
        "nlos_false_alarm_rate": _number(sensing.get("false_alarm_rate")),
        "graph_over_weighted": graph_rmse / weighted_rmse if graph_rmse is not None and weighted_rmse else None,
        "graph_rmse_m": graph_rmse,
        "pcrlb_rms_m": _number(metrics.get("pcrlb_rms_m")),
        **_uav_coverage(methods),
    }


def _uav_coverage(methods: dict) -> dict[str, float | None]:
    """Each per-UAV method's lowest and highest 2σ coverage over its UAV tracks (None: no track)."""
    row: dict[str, float | None] = {}
    for method, _ in UAV_COVERAGE_METHODS:
        shares = [
            value
            for name, entry in methods.items()
            if ":" in name and method_of(name) == method
            if (value := _number(entry.get("inside_two_sigma"))) is not None
        ]
        lowest, highest = uav_coverage_keys(method)
        row[lowest], row[highest] = (min(shares), max(shares)) if shares else (None, None)
    return row


def _uav_coverage_cell(row: dict, method: str) -> str:
    """``lowest-highest %`` over the UAVs, one value when they agree, ``-`` where not measured."""
    lowest, highest = (row[key] for key in uav_coverage_keys(method))
    if lowest is None:
        return "-"
    if f"{100 * lowest:.0f}" == f"{100 * highest:.0f}":
        return f"{100 * lowest:.0f}%"
    return f"{100 * lowest:.0f}-{100 * highest:.0f}%"


def _cells(row: dict) -> list[str]:
    """A measured row's display cells: :data:`COLUMNS`, then :data:`UAV_COVERAGE_METHODS`' ranges."""
    return [
        *(format_value(row[key], kind) for key, _, kind in COLUMNS),
        *(_uav_coverage_cell(row, method) for method, _ in UAV_COVERAGE_METHODS),
    ]


def _headings() -> list[str]:
    return [*(heading for _, heading, _ in COLUMNS), *(heading for _, heading in UAV_COVERAGE_METHODS)]


def suite_rows(summary: dict) -> dict[str, dict]:
    """Every scenario's :func:`suite_row`, tune half first, each half in name order."""
    scenarios = summary["scenarios"]
    order = sorted(scenarios, key=lambda name: (scenarios[name]["split"] != "tune", name))
    return {name: suite_row(scenarios[name]) for name in order}


def format_value(value: float | None, kind: str) -> str:
    """A table cell: ``-`` where not measured."""
    if value is None:
        return "-"
    if kind == "share":
        return f"{100 * value:.1f}%"
    if kind == "metres":
        return f"{value:,.1f}"
    return f"{value:.2f}" if value >= 0.1 else f"{value:.2g}"


def _runs(summary: dict) -> str:
    counts = sorted({entry["runs"] for entry in summary["scenarios"].values() if "runs" in entry})
    return "/".join(map(str, counts))


def suite_table(summary: dict, title: str | None = None) -> Table:
    """The suite's rows as a rich table (scenario names escaped: they are user text)."""
    table = Table(title=title or f"scenario suite: {len(summary['scenarios'])} scenarios, {_runs(summary)} run(s) each")
    table.add_column("scenario")
    table.add_column("split")
    headings = _headings()
    for heading in headings:
        table.add_column(heading, justify="right")
    for name, row in suite_rows(summary).items():
        if "failed" in row:
            table.add_row(escape(name), row["split"], "[red]failed[/red]", *("" for _ in headings[1:]))
            continue
        table.add_row(escape(name), row["split"], *_cells(row))
    return table


def suite_markdown(summary: dict) -> str:
    """The suite's rows as a Markdown table (for docs/suite.md)."""
    headings = _headings()
    lines = [
        "| scenario | split | " + " | ".join(headings) + " |",
        "| --- | --- | " + " | ".join("---:" for _ in headings) + " |",
    ]
    for name, row in suite_rows(summary).items():
        cells = [f"failed ({row['failed']})", *("" for _ in headings[1:])] if "failed" in row else _cells(row)
        lines.append(f"| {name} | {row['split']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_suite_csv(summary: dict, path: Path) -> None:
    """``scenario,split,<ROW_KEYS>``: the rows of the table as numbers (empty where not measured)."""
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["scenario", "split", *ROW_KEYS, "failed"])
        for name, row in suite_rows(summary).items():
            cells = ["" if row[key] is None else f"{row[key]:.6g}" for key in ROW_KEYS]
            writer.writerow([name, row["split"], *cells, row.get("failed", "")])


def suite_figure(summary: dict, path: Path) -> None:
    """RMSE over the PCRLB per scenario and method (log scale), the bound's 1 marked; suite.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    scenarios = summary["scenarios"]
    names = list(suite_rows(summary))
    methods = [m for m in FIGURE_METHODS if any(m in scenarios[n].get("methods", {}) for n in names)]
    fig, ax = plt.subplots(figsize=(max(8.0, 0.55 * len(names) * max(len(methods), 1)), 4.8))
    width = 0.8 / max(len(methods), 1)
    x = np.arange(len(names))
    for i, method in enumerate(methods):
        values = [_number(scenarios[n].get("methods", {}).get(method, {}).get("rmse_over_bound")) for n in names]
        heights = [v if v is not None else np.nan for v in values]
        ax.bar(x + (i - (len(methods) - 1) / 2) * width, heights, width, label=method)
    for i, name in enumerate(names):
        if "failed" in scenarios[name]:
            ax.text(i, 1.0, "failed", ha="center", va="bottom", color="tab:red", fontsize=8, rotation=90)
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="bound (PCRLB)")
    ax.set_yscale("log")
    ax.set_xticks(x, [f"{n}\n({scenarios[n]['split']})" for n in names], rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("RMSE / PCRLB")
    ax.set_title(f"Scenario suite: RMSE over the bound, {_runs(summary)} run(s) per scenario")
    ax.legend(fontsize=8, ncol=len(methods) + 1)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_suite(result: SuiteResult, folder: Path, figure: bool = True) -> list[Path]:
    """Write suite.json, suite.csv and (with ``figure``) suite.png into ``folder``, all or nothing."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    summary = json_safe(result.summary())
    with tempfile.TemporaryDirectory(dir=folder.parent, prefix=f".{folder.name}-") as staging_name:
        staging = Path(staging_name)
        (staging / "suite.json").write_text(json.dumps(summary, indent=2) + "\n")
        write_suite_csv(summary, staging / "suite.csv")
        if figure:
            suite_figure(summary, staging / "suite.png")
        folder.mkdir(exist_ok=True)
        written = []
        for item in sorted(staging.iterdir()):
            target = folder / item.name
            shutil.move(str(item), target)
            written.append(target)
    return written
