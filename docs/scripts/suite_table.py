"""The tables of docs/suite.md from the suite.json files that `sdftrack evaluate scenarios/suite/` writes.

Prints, per file, the Markdown table of one row per scenario and the #14 target figures of that
half: the median and worst graph RMSE/PCRLB, the worst smoother RMSE/PCRLB, the graph's 2σ
coverage range, the NLOS recall and false-alarm extremes, and the scenarios that failed.

Usage::

    sdftrack evaluate scenarios/suite --split check --runs 10 --workers 2 -o results/suite-check
    sdftrack evaluate scenarios/suite --split tune --runs 10 --workers 2 -o results/suite-tune
    .venv/bin/python docs/scripts/suite_table.py results/suite-check/suite.json results/suite-tune/suite.json
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from sdftrack.report.suite import UAV_COVERAGE_METHODS, suite_markdown, suite_rows, uav_coverage_keys


def target_figures(summary: dict) -> list[str]:
    """One line per #14 target: what this suite.json measured."""
    rows = suite_rows(summary)
    failed = [name for name, row in rows.items() if "failed" in row]
    measured = {name: row for name, row in rows.items() if "failed" not in row}

    def values(key: str) -> list[tuple[float, str]]:
        return sorted((row[key], name) for name, row in measured.items() if row[key] is not None)

    lines = []
    graph = values("graph_rmse_over_bound")
    if graph:
        median = statistics.median(v for v, _ in graph)
        lines.append(f"- graph RMSE/bound: median {median:.2f}, worst {graph[-1][0]:.2f} ({graph[-1][1]})")
    smoother = values("smoother_rmse_over_bound")
    if smoother:
        lines.append(f"- smoother RMSE/bound: worst {smoother[-1][0]:.2f} ({smoother[-1][1]})")
    inside = values("graph_inside_two_sigma")
    if inside:
        low, high = inside[0], inside[-1]
        lines.append(f"- graph in 2σ: {100 * low[0]:.1f}% ({low[1]}) to {100 * high[0]:.1f}% ({high[1]})")
    recall, alarms = values("nlos_recall"), values("nlos_false_alarm_rate")
    if recall:
        lines.append(f"- NLOS recall: lowest {100 * recall[0][0]:.1f}% ({recall[0][1]})")
    if alarms:
        lines.append(f"- NLOS false alarms: highest {100 * alarms[-1][0]:.1f}% ({alarms[-1][1]})")
    for method, heading in UAV_COVERAGE_METHODS:
        lowest_key, highest_key = uav_coverage_keys(method)
        lowest, highest = values(lowest_key), values(highest_key)
        if lowest:
            outside = sorted(
                name
                for name, row in measured.items()
                if row[lowest_key] is not None and (row[lowest_key] < 0.80 or row[highest_key] > 0.98)
            )
            lines.append(
                f"- {heading} per UAV: {100 * lowest[0][0]:.1f}% ({lowest[0][1]}) to {100 * highest[-1][0]:.1f}%"
                f" ({highest[-1][1]}); a UAV outside 80-98 % in: {', '.join(outside) or 'none'}"
            )
    for name in failed:
        lines.append(f"- {name}: failed ({rows[name]['failed']})")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("suite_json", nargs="+", type=Path, help="suite.json files")
    args = parser.parse_args()
    for path in args.suite_json:
        summary = json.loads(path.read_text())
        runs = sorted({entry["runs"] for entry in summary["scenarios"].values() if "runs" in entry})
        print(f"### {path} ({'/'.join(map(str, runs))} runs per scenario)\n")
        print(suite_markdown(summary))
        print("\n".join(target_figures(summary)) + "\n")


if __name__ == "__main__":
    main()
