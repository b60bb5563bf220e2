"""Parameter sweeps: one base scenario, one or two of its fields over lists of values, N runs per point.

A sweep file (YAML)::

    name: sweep-uav-count
    scenario: fleet.yaml        # a path relative to this file, or the scenario mapping inline
    runs: 20                    # Monte Carlo runs per point (default: the scenario's `runs`)
    methods: all                # or a list of method names
    parameters:
      - path: uavs.count        # a field of the scenario, by its path
        values: [1, 2, 3, 4, 5, 6, 7, 8]

A parameter's ``path`` names a scenario field the way error messages do:
``measurement.nlos.bias_sigma_hz``, ``uavs[0].speed_mps``. Each point's value is set
in the scenario mapping (missing sections are created) and the result is validated
like a scenario file, so a bad path or value gets the usual message naming the field.
Two parameters sweep their full grid (every pair of values).
"""

from __future__ import annotations

import copy
import itertools
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from sdftrack.evaluate.results import EvaluationResult, ProgressCallback, RetryCallback
from sdftrack.evaluate.runner import evaluate_many
from sdftrack.scenario.limits import MAX_RUNS
from sdftrack.scenario.load import ScenarioError, format_validation_error, read_yaml_file, scenario_from_dict
from sdftrack.scenario.schema import Scenario

if TYPE_CHECKING:
    from sdftrack.evaluate.parallel import Executor
    from sdftrack.evaluate.store import RunStore

#: Confidence level of the interval on the mean error [-].
CONFIDENCE = 0.95

_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")


class SweepError(ScenarioError):
    """A sweep file that cannot be used; one message per problem, naming the field."""


# --- the sweep file --------------------------------------------------------------------------------


class SweepParameter(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    path: str = Field(description="Scenario field to vary, e.g. `uavs.count` or `measurement.nlos.bias_sigma_hz`.")
    values: list[Any] = Field(min_length=1, description="Values the field takes, one sweep point each.")
    label: str | None = Field(None, description="Axis label of the plot (default: the path).")

    @field_validator("path")
    @classmethod
    def _path_syntax(cls, path: str) -> str:
        parse_path(path)
        return path


class SweepSpec(BaseModel):
    """The sweep file's schema."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field("sweep", description="Name used for the output folder and the plot title.")
    scenario: str | dict[str, Any] = Field(
        description="Base scenario: a path relative to the sweep file, or the scenario mapping inline."
    )
    parameters: list[SweepParameter] = Field(
        min_length=1, max_length=2, description="One or two scenario fields and their values."
    )
    runs: int | None = Field(
        None, ge=1, le=MAX_RUNS, strict=True, description="Monte Carlo runs per point (default: the scenario's `runs`)."
    )
    methods: str | list[str] = Field("all", description="Method names, or `all`.")


def parse_path(path: str) -> list[str | int]:
    """Split ``a.b[2].c`` into ``["a", "b", 2, "c"]``; raise ValueError if malformed."""
    steps: list[str | int] = []
    for part in path.split("."):
        match = _STEP.fullmatch(part)
        if not match:
            raise ValueError(f"not a field path: {path!r} (expected e.g. `uavs.count` or `uavs[0].speed_mps`)")
        steps.append(match.group(1))
        steps.extend(int(index) for index in re.findall(r"\[(\d+)\]", match.group(2)))
    return steps


def apply_path(data: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    """A deep copy of a scenario mapping with the field at ``path`` set to ``value``.

    Missing mappings along the path are created (the schema fills their defaults);
    a list index must exist.

    Raises
    ------
    ValueError
        When the path runs through something that is not a mapping or list, or past a list's end.
    """
    data = copy.deepcopy(data)
    steps = parse_path(path)
    node: Any = data
    walked = ""
    for step, following in zip(steps, [*steps[1:], None], strict=True):
        if isinstance(step, int):
            if not isinstance(node, list) or step >= len(node):
                size = f"a list of {len(node)}" if isinstance(node, list) else "not a list"
                raise ValueError(f"{path}: {walked or '(top level)'} is {size}, no index [{step}]")
            walked += f"[{step}]"
        else:
            if not isinstance(node, dict):
                raise ValueError(f"{path}: {walked} is not a mapping of fields")
            walked += ("." if walked else "") + step
        if following is None:
            node[step] = value
        else:
            if isinstance(step, str) and node.get(step) is None:
                node[step] = {} if isinstance(following, str) else []
            node = node[step]
    return data


@dataclass(frozen=True)
class SweepPoint:
    """One point of a sweep.

    Attributes
    ----------
    values : dict[str, Any]
        Parameter path -> value at this point.
    scenario : Scenario
        The base scenario with those values, validated.
    """

    values: dict[str, Any]
    scenario: Scenario

    @property
    def label(self) -> str:
        return ", ".join(f"{path}={value}" for path, value in self.values.items())


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: its spec and every point's scenario.

    Attributes
    ----------
    spec : SweepSpec
    points : list[SweepPoint]
        In grid order (the first parameter outermost).
    """

    spec: SweepSpec
    points: list[SweepPoint]

    @property
    def parameter_paths(self) -> list[str]:
        return [p.path for p in self.spec.parameters]


def sweep_from_dict(data: Any, source: str = "<sweep>", base_folder: Path | None = None) -> Sweep:
    """Validate a parsed sweep mapping and build every point's scenario.

    Parameters
    ----------
    data : mapping
        The sweep file's content.
    source : str
        Name of the file, for messages.
    base_folder : path, optional
        Folder a relative ``scenario`` path is resolved against (default: the working directory).

    Raises
    ------
    SweepError
        A bad sweep field, an unreadable base scenario, or a point whose scenario does not validate.
    """
    if not isinstance(data, dict):
        raise SweepError(source, ["expected a mapping of sweep fields at the top level"])
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as error:
        raise SweepError(source, format_validation_error(error)) from None
    if isinstance(spec.scenario, str):
        scenario_path = Path(base_folder or ".") / spec.scenario
        base_source = str(scenario_path)
        base = _read_yaml(scenario_path)
    else:
        base_source, base = f"{source}: scenario", spec.scenario
    if not isinstance(base, dict):
        raise SweepError(base_source, ["expected a mapping of scenario fields at the top level"])
    paths = [p.path for p in spec.parameters]
    if len(set(paths)) != len(paths):
        raise SweepError(source, [f"parameters: the same path twice ({paths[0]})"])
    points = []
    for combination in itertools.product(*(p.values for p in spec.parameters)):
        values = dict(zip(paths, combination, strict=True))
        point_data = base
        try:
            for path, value in values.items():
                point_data = apply_path(point_data, path, value)
        except ValueError as error:
            raise SweepError(source, [f"parameters: {error}"]) from None
        where = ", ".join(f"{path}={value!r}" for path, value in values.items())
        try:
            scenario = scenario_from_dict(point_data, f"{base_source} with {where}")
        except ScenarioError as error:
            raise SweepError(error.source, error.problems) from None
        points.append(SweepPoint(values, scenario))
    return Sweep(spec, points)


def _read_yaml(path: Path) -> Any:
    return read_yaml_file(path, SweepError)


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep YAML file (a relative base-scenario path is relative to it)."""
    path = Path(path)
    return sweep_from_dict(_read_yaml(path), str(path), path.parent)


# --- statistics of a point ------------------------------------------------------------------------------


@dataclass(frozen=True)
class MethodStatistics:
    """Error statistics of one method at one sweep point.

    Attributes
    ----------
    runs : int
        Runs in which the method gave at least one estimate [-].
    mean_error_m : float
        Mean over those runs of each run's mean position error [m].
    ci_low_m, ci_high_m : float
        95 % confidence interval of ``mean_error_m`` (Student t over runs) [m]; NaN for one run.
    rmse_m : float
        Root mean square error over every run and epoch with an estimate [m].
    coverage : float
        Share of (run, epoch) with an estimate [-].
    """

    runs: int
    mean_error_m: float
    ci_low_m: float
    ci_high_m: float
    rmse_m: float
    coverage: float


def method_statistics(errors: ArrayLike) -> MethodStatistics:
    """Statistics of an error array (runs, epochs) [m], NaN where no estimate."""
    errors = np.asarray(errors, dtype=float)
    finite = np.isfinite(errors)
    with_estimate = finite.any(axis=1)
    if not with_estimate.any():
        nan = float("nan")
        return MethodStatistics(0, nan, nan, nan, nan, 0.0)
    per_run = np.array([row[ok].mean() for row, ok in zip(errors, finite, strict=True) if ok.any()])
    n = len(per_run)
    mean = float(per_run.mean())
    if n > 1:
        from scipy.special import stdtrit  # Student t quantile (lighter to import than scipy.stats)

        half = float(stdtrit(n - 1, 0.5 + CONFIDENCE / 2) * per_run.std(ddof=1) / math.sqrt(n))
    else:
        half = float("nan")
    values = errors[finite]
    return MethodStatistics(n, mean, mean - half, mean + half, float(np.sqrt(np.mean(values**2))), float(finite.mean()))


#: Pooled single-UAV rows: every ``<method>:<uav>`` track's errors together.
_POOLED = ("windowed", "ekf")


def point_statistics(result: EvaluationResult) -> dict[str, MethodStatistics]:
    """Statistics of every method of one point.

    Whole-fleet methods (``arithmetic``, ``weighted``, ``graph``, ...) by name; the
    single-UAV methods (``windowed``, ``ekf``) with the errors of all their per-UAV
    tracks pooled (each UAV's track is one more sample of a single-UAV estimate).
    """
    names = result.track_names
    stats: dict[str, MethodStatistics] = {}
    for pooled in _POOLED:
        tracks = [n for n in names if n.startswith(f"{pooled}:")]
        if tracks:
            errors = np.concatenate([result.errors(n) for n in tracks], axis=1)
            stats[pooled] = method_statistics(errors)
    for name in names:
        if ":" not in name:
            stats[name] = method_statistics(result.errors(name))
    return stats


def pcrlb_rms_m(result: EvaluationResult) -> float:
    """RMS over epochs of the PCRLB (as in ``summary()['pcrlb_rms_m']``) [m]."""
    bound = result.bound_m
    return float(np.sqrt(np.mean(bound**2)))


@dataclass(frozen=True)
class SweepResult:
    """A sweep's points with their evaluations.

    Attributes
    ----------
    sweep : Sweep
    results : list[EvaluationResult]
        One per point, in the order of ``sweep.points``.
    """

    sweep: Sweep
    results: list[EvaluationResult]

    @property
    def retried_runs(self) -> list[tuple[str, int]]:
        """(point label, run) of every run executed again after its worker died."""
        return [(p.label, run) for p, r in zip(self.sweep.points, self.results, strict=True) for run in r.retried_runs]

    def rows(self) -> list[dict[str, Any]]:
        """One row per point per method: parameter values, runs, mean, 95 % CI, RMSE, coverage, PCRLB."""
        rows = []
        for point, result in zip(self.sweep.points, self.results, strict=True):
            bound = pcrlb_rms_m(result)
            for method, stats in point_statistics(result).items():
                rows.append(
                    {
                        **point.values,
                        "method": method,
                        "runs": stats.runs,
                        "mean_error_m": stats.mean_error_m,
                        "ci95_low_m": stats.ci_low_m,
                        "ci95_high_m": stats.ci_high_m,
                        "rmse_m": stats.rmse_m,
                        "coverage": stats.coverage,
                        "pcrlb_rms_m": bound,
                    }
                )
        return rows


def run_sweep(
    sweep: Sweep,
    runs: int | None = None,
    methods: str | Sequence[str] | None = None,
    *,
    executor: Executor | None = None,
    store: RunStore | None = None,
    resume: bool = False,
    fresh: bool = False,
    progress: ProgressCallback | None = None,
    on_retry: RetryCallback | None = None,
) -> SweepResult:
    """Evaluate every point of a sweep, all runs of all points sharing one executor.

    Parameters
    ----------
    sweep : Sweep
    runs : int, optional
        Runs per point (default: the sweep's ``runs``, else each scenario's).
    methods : str or sequence of str, optional
        Method names (default: the sweep's ``methods``).
    executor, store, resume, fresh, progress, on_retry
        As for :func:`~sdftrack.evaluate.runner.evaluate_many`.
    """
    results = evaluate_many(
        [point.scenario for point in sweep.points],
        sweep.spec.methods if methods is None else methods,
        sweep.spec.runs if runs is None else runs,
        executor=executor,
        store=store,
        resume=resume,
        fresh=fresh,
        progress=progress,
        on_retry=on_retry,
    )
    return SweepResult(sweep, results)
