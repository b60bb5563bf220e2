"""The error table of an evaluation, as rich renders it in the terminal.

Every text is escaped before rich sees it: scenario names and UAV ids come from users, and the
units in the headers (``[m]``) would otherwise be read as markup tags.
"""

from __future__ import annotations

from rich.markup import escape
from rich.table import Table


def _metres(value: float | None) -> str:
    return "-" if value is None or value != value else f"{value:,.1f}"


def error_table(summary: dict, title: str | None = None) -> Table:
    """Every method's mean and RMS error, its ratio to the PCRLB and its 2-sigma coverage.

    Parameters
    ----------
    summary : dict
        :meth:`~sdftrack.evaluate.results.EvaluationResult.summary` output. A method without
        an estimate over a whole run has the reason under the table (coverage ``none`` when no run has one).
    """
    table = Table(title=escape(title or f"{summary['scenario']['name']}: {summary['runs']} run(s)"))
    table.add_column("method")
    for header in ("mean error [m]", "RMSE [m]", "RMSE / bound", "in 2σ", "coverage"):
        table.add_column(escape(header), justify="right")
    reasons = {name: entry["no_estimate"] for name, entry in summary["methods"].items() if "no_estimate" in entry}
    if reasons:
        # The reasons can be long: under the table, one line per track, not squeezed into a column.
        table.caption = "\n".join(escape(f"{name}: no estimate: {reason}") for name, reason in reasons.items())
        table.caption_justify = "left"
    for name, entry in summary["methods"].items():
        ratio = entry.get("rmse_over_bound")
        inside = entry.get("inside_two_sigma")
        table.add_row(
            escape(name),
            _metres(entry["mean_error_m"]),
            _metres(entry["rmse_m"]),
            "-" if ratio is None or ratio != ratio else f"{ratio:.2f}",
            "-" if inside is None else f"{100 * inside:.0f}%",
            f"{100 * entry['coverage']:.0f}%" if entry["coverage"] > 0 else "none",
        )
    table.add_row("bound (PCRLB)", _metres(summary["pcrlb_mean_m"]), _metres(summary["pcrlb_rms_m"]), "1.00", "", "")
    return table
