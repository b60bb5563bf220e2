"""A scenario suite: every scenario file of a folder, each in its half (tune or check), evaluated together.

The rule (docs/suite.md): constants are chosen only on the ``tune`` half, whose files have
seeds below :data:`~sdftrack.scenario.suite_schema.CHECK_SEED_START` (100); the ``check`` half,
seeds 100 and above, is only measured. The schema enforces the seed range of each file
(``suite.split``), and a seed override is validated against it again here, so a check
scenario cannot be run on tuning seeds by mistake.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from sdftrack.estimate.graph.errors import is_indeterminate
from sdftrack.evaluate.parallel import WorkerLostError
from sdftrack.evaluate.results import EvaluationResult, ProgressCallback, RetryCallback
from sdftrack.evaluate.runner import StoredRunsError, evaluate_many, results_key
from sdftrack.methods import validate_methods
from sdftrack.scenario.load import ScenarioError, load_scenario, scenario_from_dict
from sdftrack.scenario.schema import Scenario

if TYPE_CHECKING:
    from sdftrack.evaluate.parallel import Executor
    from sdftrack.evaluate.store import RunStore

Split = Literal["tune", "check"]
SPLITS: tuple[Split, ...] = ("tune", "check")


@dataclass(frozen=True)
class SuiteEntry:
    """One scenario of a suite.

    Attributes
    ----------
    path : Path
        Its file.
    scenario : Scenario
        Validated, with any seed override applied.
    """

    path: Path
    scenario: Scenario

    @property
    def name(self) -> str:
        """The scenario's ``name``."""
        return self.scenario.name

    @property
    def split(self) -> Split:
        """``tune`` or ``check``."""
        assert self.scenario.suite is not None  # load_suite admits only files with a `suite` section
        return self.scenario.suite.split


def suite_files(folder: Path) -> list[Path]:
    """The scenario files of a suite folder: ``*.yaml`` and ``*.yml``, in name order."""
    return sorted(p for p in Path(folder).iterdir() if p.is_file() and p.suffix in (".yaml", ".yml"))


def load_suite(folder: str | Path, split: Split | None = None, seed: int | None = None) -> list[SuiteEntry]:
    """Read and validate every scenario of a suite folder.

    Parameters
    ----------
    folder : str or Path
        Folder of scenario files, each with a ``suite: {split: ...}`` section.
    split : {"tune", "check"}, optional
        Keep only this half (default: both).
    seed : int, optional
        Seed for every scenario kept instead of its own; it must lie in the half's range
        (tune below 100, check 100 and above).

    Raises
    ------
    ScenarioError
        Naming the file: no scenario files, a bad file, a file without ``suite``, a seed out of
        its half's range, or two scenarios with one name.
    """
    folder = Path(folder)
    files = suite_files(folder)
    if not files:
        raise ScenarioError(str(folder), ["no scenario files (*.yaml) in this folder"])
    entries: list[SuiteEntry] = []
    names: dict[str, Path] = {}
    for path in files:
        scenario = load_scenario(path)
        if scenario.suite is None:
            raise ScenarioError(str(path), ["suite: required in a suite folder ({split: tune} or {split: check})"])
        if split is not None and scenario.suite.split != split:
            continue
        if seed is not None:
            # Validated again, so the seed range of the file's half holds for the override too.
            scenario = scenario_from_dict({**scenario.model_dump(mode="json"), "seed": seed}, f"{path} (--seed)")
        if scenario.name in names:
            raise ScenarioError(str(path), [f"name: {scenario.name!r} is also the name in {names[scenario.name]}"])
        names[scenario.name] = path
        entries.append(SuiteEntry(path, scenario))
    if not entries:
        raise ScenarioError(str(folder), [f"no scenario of the {split} half in this folder"])
    return entries


@dataclass(frozen=True)
class SuiteResult:
    """Monte Carlo results of every scenario of a suite.

    Attributes
    ----------
    entries : list[SuiteEntry]
    results : list[EvaluationResult or None]
        One per entry, in the same order; None where the scenario failed.
    failures : dict[str, str]
        Scenario name -> what stopped its evaluation (exception type and message).
    """

    entries: list[SuiteEntry]
    results: list[EvaluationResult | None]
    failures: dict[str, str] = field(default_factory=dict)

    def summary(self) -> dict:
        """The suite.json content: ``{"scenarios": {name: {"split": ..., **metrics.json fields}}}``.

        A scenario whose evaluation failed has ``{"split": ..., "failed": "<reason>"}`` instead.
        """
        scenarios = {}
        for entry, result in zip(self.entries, self.results, strict=True):
            if result is None:
                scenarios[entry.name] = {"split": entry.split, "failed": self.failures[entry.name]}
            else:
                scenarios[entry.name] = {"split": entry.split, **result.summary()}
        return {"scenarios": scenarios}

    @property
    def resumed_runs(self) -> int:
        """Runs taken from the store instead of computed."""
        return sum(r.resumed_runs for r in self.results if r is not None)

    @property
    def retried_runs(self) -> list[tuple[str, int]]:
        """(scenario name, run) of the runs executed again after their worker died."""
        pairs = zip(self.entries, self.results, strict=True)
        return [(e.name, run) for e, r in pairs if r is not None for run in r.retried_runs]


def _reason(error: BaseException) -> str:
    first_lines = " ".join(line.strip() for line in str(error).strip().splitlines()[:2])
    return f"{type(error).__name__}: {first_lines}"


def evaluate_suite(
    entries: Sequence[SuiteEntry],
    methods: str | Sequence[str] = "all",
    runs: int | None = None,
    *,
    executor: Executor | None = None,
    store: RunStore | None = None,
    resume: bool = False,
    fresh: bool = False,
    progress: ProgressCallback | None = None,
    on_retry: RetryCallback | None = None,
) -> SuiteResult:
    """Evaluate every scenario of a suite, one scenario after the other, its runs on ``executor``.

    A scenario whose evaluation raises gtsam's indeterminate-linear-system error (a ``RuntimeError`` from its binding)
    is recorded as failed with the reason, and the
    other scenarios are still evaluated: a crash is a measured result of the suite, not hidden
    (:attr:`SuiteResult.failures`, suite.json, and the CLI's exit status). Lost workers
    (:class:`~sdftrack.evaluate.parallel.WorkerLostError`) and any other exception propagate.

    Parameters
    ----------
    entries : sequence of SuiteEntry
        From :func:`load_suite`.
    methods : str or sequence of str
        Method names or ``"all"``.
    runs : int, optional
        Runs per scenario (default: each scenario's ``runs``).
    executor, store, resume, fresh, on_retry
        As for :func:`~sdftrack.evaluate.runner.evaluate_many`; runs of any scenario of the suite
        already in ``store`` raise :class:`~sdftrack.evaluate.runner.StoredRunsError` before any
        work unless ``resume`` or ``fresh``.
    progress : callable(done, total), optional
        Called with the runs finished over the whole suite.
    """
    counts = [entry.scenario.runs if runs is None else runs for entry in entries]
    if store is not None and not (resume or fresh):
        # Checked for the whole suite first: a later scenario's stored runs must not stop it halfway.
        stored = sum(store.count(results_key(entry.scenario, validate_methods(methods))) for entry in entries)
        if stored:
            raise StoredRunsError(store.folder, stored)
    total = sum(counts)
    results: list[EvaluationResult | None] = []
    failures: dict[str, str] = {}
    for index, entry in enumerate(entries):
        before = sum(counts[:index])

        def scenario_progress(done: int, _total: int, before: int = before) -> None:
            if progress:
                progress(before + done, total)

        try:
            (result,) = evaluate_many(
                [entry.scenario], methods, counts[index], executor=executor, store=store, resume=resume,
                fresh=fresh, progress=scenario_progress, on_retry=on_retry,
            )  # fmt: skip
        except WorkerLostError:
            raise  # the machinery failed, not the scenario: the caller reports it and how to resume
        except RuntimeError as error:
            if not is_indeterminate(error):
                raise  # a bug, not a property of the scenario
            failures[entry.name] = _reason(error)
            result = None
        results.append(result)
    return SuiteResult(list(entries), results, failures)
