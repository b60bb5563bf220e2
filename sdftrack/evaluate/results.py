"""The records an evaluation passes around: one run's result, a scenario's results, a retry notice.

Data only: the orchestrators (:mod:`~sdftrack.evaluate.runner`, :mod:`~sdftrack.evaluate.sweep`),
the run store (:mod:`~sdftrack.evaluate.store`) and the reports import these records, and
none of them imports another orchestrator for them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from sdftrack import __version__
from sdftrack.evaluate.metrics import rms_over_runs, summarise_errors
from sdftrack.methods import report_rank
from sdftrack.scenario.schema import Scenario

if TYPE_CHECKING:
    from sdftrack.estimate.pipeline import TrackingResult
    from sdftrack.simulate.run import Simulation

#: Called with (runs finished, runs in all); the first call counts the runs taken from a store.
ProgressCallback = Callable[[int, int], None]


@dataclass(frozen=True)
class RunResult:
    """What one Monte Carlo run contributes (small, picklable).

    Attributes
    ----------
    run : int
        Run index.
    errors_m : dict[str, ndarray (K,)]
        Position error per track name on the epoch grid [m], NaN where none.
    inside_two_sigma : dict[str, ndarray (K,)]
        1/0 where the truth is inside/outside the reported 2-sigma ellipse, NaN unknown.
    offset_error_hz : dict[str, ndarray (K,)]
        Carrier-offset error of the methods that estimate it [Hz].
    bound_m : ndarray (K,)
        PCRLB on the position RMSE along this run's truth [m].
    confusion : dict[str, int]
        NLOS-sensing confusion counts of this run.
    no_estimate : dict[str, str]
        Track names that gave no estimate in this run, with the reason.
    """

    run: int
    errors_m: dict[str, NDArray[np.float64]]
    inside_two_sigma: dict[str, NDArray[np.float64]]
    offset_error_hz: dict[str, NDArray[np.float64]]
    bound_m: NDArray[np.float64]
    confusion: dict[str, int]
    no_estimate: dict[str, str] = field(default_factory=dict)


def _no_estimate_text(reasons: dict[int, str], runs: int) -> str:
    """One line for a track's reasons by run: the reason alone when every run gives it."""
    distinct = list(dict.fromkeys(reasons.values()))
    if len(reasons) == runs and len(distinct) == 1:
        return distinct[0]
    return "; ".join(f"run {run}: {reason}" for run, reason in sorted(reasons.items()))


@dataclass(frozen=True)
class EvaluationResult:
    """Monte Carlo results of one scenario.

    Attributes
    ----------
    scenario : Scenario
    methods : tuple[str, ...]
        Requested method names.
    time_s : ndarray (K,)
        Epoch grid [s].
    runs : list[RunResult]
        Per-run results, in run order.
    example : tuple[Simulation, TrackingResult] or None
        Run 0 in full, for figures (None when not asked for, as in a sweep).
    retried_runs : tuple[int, ...]
        Runs whose worker died and that were executed again.
    resumed_runs : int
        Runs taken from the results store instead of computed.
    """

    scenario: Scenario
    methods: tuple[str, ...]
    time_s: NDArray[np.float64]
    runs: list[RunResult]
    example: tuple[Simulation, TrackingResult] | None = field(default=None, repr=False)
    retried_runs: tuple[int, ...] = ()
    resumed_runs: int = 0

    @property
    def track_names(self) -> list[str]:
        """Track names with an estimate in at least one run, in report order."""
        names = {name for r in self.runs for name in r.errors_m}
        return sorted(names, key=lambda n: (report_rank(n), n))

    @property
    def no_estimate(self) -> dict[str, str]:
        """Track names without an estimate over a whole run, with the reason (runs named unless all)."""
        reasons: dict[str, dict[int, str]] = {}
        for r in self.runs:
            for name, reason in r.no_estimate.items():
                reasons.setdefault(name, {})[r.run] = reason
        ordered = sorted(reasons, key=lambda n: (report_rank(n), n))
        return {name: _no_estimate_text(reasons[name], len(self.runs)) for name in ordered}

    def errors(self, name: str) -> NDArray[np.float64]:
        """Errors of one track name, (runs, K) [m]."""
        k = len(self.time_s)
        return np.array([r.errors_m.get(name, np.full(k, np.nan)) for r in self.runs])

    def rms_error_m(self, name: str) -> NDArray[np.float64]:
        """RMS error over runs at each epoch [m]."""
        return rms_over_runs(self.errors(name))

    @property
    def bound_m(self) -> NDArray[np.float64]:
        """PCRLB on the position RMSE at each epoch, averaged over runs in the square [m]."""
        return np.sqrt(np.mean(np.array([r.bound_m for r in self.runs]) ** 2, axis=0))

    def summary(self) -> dict:
        """The metrics.json content."""
        bound = self.bound_m
        no_estimate = self.no_estimate
        names = sorted({*self.track_names, *no_estimate}, key=lambda n: (report_rank(n), n))
        methods: dict[str, dict] = {}
        for name in names:
            errors = self.errors(name)
            entry = summarise_errors(errors)
            # The ratio to the bound over the epochs the method covers.
            covered = np.isfinite(errors)
            bound_rms = (
                float(np.sqrt(np.mean(np.broadcast_to(bound**2, errors.shape)[covered]))) if covered.any() else 0
            )
            entry["rmse_over_bound"] = entry["rmse_m"] / bound_rms if bound_rms > 0 else float("nan")
            inside = np.array([r.inside_two_sigma.get(name, np.full(len(self.time_s), np.nan)) for r in self.runs])
            entry["inside_two_sigma"] = float(np.nanmean(inside)) if np.isfinite(inside).any() else None
            offsets = [r.offset_error_hz[name] for r in self.runs if name in r.offset_error_hz]
            if offsets:
                entry["carrier_offset_rmse_hz"] = float(np.sqrt(np.nanmean(np.array(offsets) ** 2)))
            if name in no_estimate:
                entry["no_estimate"] = no_estimate[name]
            methods[name] = entry
        confusion = {key: sum(r.confusion[key] for r in self.runs) for key in self.runs[0].confusion}
        true_nlos = confusion["nlos_sensed_nlos"] + confusion["nlos_sensed_los"]
        true_los = confusion["los_sensed_nlos"] + confusion["los_sensed_los"]
        return {
            "sdftrack_version": __version__,
            "scenario": self.scenario.model_dump(mode="json"),
            "runs": len(self.runs),
            "pcrlb_mean_m": float(np.mean(bound)),
            "pcrlb_rms_m": float(np.sqrt(np.mean(bound**2))),
            "methods": methods,
            "nlos_sensing": {
                **confusion,
                "recall": confusion["nlos_sensed_nlos"] / true_nlos if true_nlos else None,
                "false_alarm_rate": confusion["los_sensed_nlos"] / true_los if true_los else None,
            },
        }


@dataclass(frozen=True)
class RetriedRuns:
    """Runs executed again because the worker running them died.

    Attributes
    ----------
    runs : tuple[tuple[str, int], ...]
        (scenario name, run index) of each run that was in flight on the lost worker(s).
    attempt : int
        The attempt now starting (2 = first retry).
    reason : str
        What happened, e.g. ``"a worker process died (BrokenProcessPool)"``.
    """

    runs: tuple[tuple[str, int], ...]
    attempt: int
    reason: str


#: Told of runs executed again after their worker died.
RetryCallback = Callable[[RetriedRuns], None]
