"""Writing an evaluation's files: metrics.json, errors.csv, runs.csv and the figures, all or nothing."""

from __future__ import annotations

import csv
import json
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np

from sdftrack.evaluate.results import EvaluationResult
from sdftrack.report.figures import write_figures


def json_safe(value):
    """NaN and infinities as JSON null, through dicts and lists (metrics.json, suite.json)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [json_safe(v) for v in value]
    return value


def write_errors_csv(result: EvaluationResult, path: Path) -> None:
    """``time_s,method,error_m``: the RMS error over runs at each epoch (the error itself for one run)."""
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["time_s", "method", "error_m"])
        for name in [*result.track_names, "bound"]:
            values = result.bound_m if name == "bound" else result.rms_error_m(name)
            for time_s, value in zip(result.time_s, values, strict=True):
                if np.isfinite(value):
                    writer.writerow([f"{time_s:.6g}", name, f"{value:.6g}"])


def write_runs_csv(result: EvaluationResult, path: Path) -> None:
    """``run,method,mean_error_m,rmse_m``: each Monte Carlo run's summary per method."""
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["run", "method", "mean_error_m", "rmse_m"])
        for run in result.runs:
            for name in result.track_names:
                errors = run.errors_m.get(name)
                if errors is None or not np.isfinite(errors).any():
                    continue
                values = errors[np.isfinite(errors)]
                writer.writerow([run.run, name, f"{values.mean():.6g}", f"{np.sqrt(np.mean(values**2)):.6g}"])


def write_evaluation(result: EvaluationResult, folder: Path, figures: bool = True) -> list[Path]:
    """Write every output of an evaluation into ``folder``.

    The files are made in a temporary folder beside it and moved in only when all
    succeeded, so a failure leaves no half-written output.
    """
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder.parent, prefix=f".{folder.name}-") as staging_name:
        staging = Path(staging_name)
        (staging / "metrics.json").write_text(json.dumps(json_safe(result.summary()), indent=2) + "\n")
        write_errors_csv(result, staging / "errors.csv")
        write_runs_csv(result, staging / "runs.csv")
        if figures:
            # Imported here: folium and simplekml cost a third of a second of start-up to runs without maps.
            from sdftrack.report.map_files import write_evaluation_web_map

            write_figures(result, staging)
            write_evaluation_web_map(result, staging / "map.html")
        folder.mkdir(exist_ok=True)
        written = []
        for item in sorted(staging.iterdir()):
            target = folder / item.name
            shutil.move(str(item), target)
            written.append(target)
    return written
