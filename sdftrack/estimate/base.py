"""The one interface every estimator answers, and what it is given each epoch.

Every estimator is an *online* processor: the pipeline hands it one
:class:`EpochInput` per distinct measurement time, in time order, and it answers
the estimates it has at that time (``{track name: Estimate}``). Batch runs
(``evaluate``, ``track``) and the streaming :class:`~sdftrack.estimate.tracker.Tracker`
drive the same objects, so a method behaves identically in all three.
Estimators that see the whole record (the batch smoother) answer in
:meth:`Estimator.finish`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from sdftrack.measure.sensing import Rejudgement
from sdftrack.scenario.schema import EstimationSpec, NoiseSpec
from sdftrack.types import Estimate, MeasurementSet, Track


@dataclass(frozen=True)
class TrackingContext:
    """What every estimator knows of the problem, fixed for a whole run.

    Attributes
    ----------
    carrier_hz : float
        Nominal carrier f0 [Hz].
    emitter_altitude_m : float
        Known emitter height (the plane the state lives on) [m].
    interval_s : float
        Nominal DFS interval [s] (1 s in the paper).
    spec : EstimationSpec
        All estimator settings (motion model, noise, gates, robust loss, ...).
    """

    carrier_hz: float
    emitter_altitude_m: float
    interval_s: float
    spec: EstimationSpec

    @property
    def estimates_offset(self) -> bool:
        """True when the carrier is not known exactly and trackers carry an offset state."""
        return self.spec.carrier_offset_sigma_hz > 0

    @property
    def stationary(self) -> bool:
        return self.spec.motion == "stationary"


def doppler_sigma_hz(
    reported_hz: NDArray[np.float64], nlos: NDArray[np.bool_], noise: NoiseSpec
) -> NDArray[np.float64]:
    """DFS standard deviation the trackers assume per row [Hz].

    A receiver's reported ``doppler_sigma_hz`` is its frequency estimator's own noise (about
    the Cramér-Rao bound of the tone's frequency, a few mHz at a strong signal), while the
    DFS also carries errors the estimator cannot see: the UAV's navigation velocity error
    (``f0/c`` times it), the Doppler's change over the interval, multipath. Those are what
    ``noise.los_sigma_hz`` / ``noise.nlos_sigma_hz`` stand for, so the two add in variance;
    where nothing is reported (NaN) the sensed state's value is used alone.

    Parameters
    ----------
    reported_hz : ndarray (n,)
        The rows' ``doppler_sigma_hz`` [Hz] (NaN where not reported).
    nlos : ndarray (n,) of bool
        Rows sensed NLOS.
    noise : NoiseSpec
        The assumed stds per sensed state [Hz].
    """
    model_hz = np.where(nlos, noise.nlos_sigma_hz, noise.los_sigma_hz)
    reported_hz = np.asarray(reported_hz, float)
    finite = np.isfinite(reported_hz)
    if not finite.any():  # nothing reported (a log without the column): the model's alone
        return model_hz
    # The non-finite entries are replaced by the model's below, so they enter hypot as any number (0).
    return np.where(finite, np.hypot(np.where(finite, reported_hz, 0.0), model_hz), model_hz)


@dataclass(frozen=True)
class EpochInput:
    """One epoch of measurements, with the sensing stage's verdict on each row.

    Attributes
    ----------
    time_s : float
        Epoch time [s].
    measurements : MeasurementSet
        The DFS rows of this epoch (one per UAV that reported).
    sensed_state : ndarray (n,) of int
        Propagation state per row as sensing judged it (:class:`~sdftrack.types.Propagation`
        value, ``-1`` when no cue was available).
    sigma_hz : ndarray (n,)
        DFS standard deviation to assume per row [Hz] (:func:`doppler_sigma_hz`): the value for
        the sensed state, combined in variance with the receiver's own ``doppler_sigma_hz``
        where it reports one.
    upstream : dict[str, Estimate]
        Estimates already produced at this epoch by the stages that run before
        (``windowed:<uav>``, ``ekf:<uav>``, the mean fusions), used to initialise.
    rejudged : tuple of Rejudgement
        Rows of earlier epochs that sensing judged again with a better emitter estimate
        (:class:`~sdftrack.measure.sensing.Rejudgement`: time, UAV, old and new state).
    """

    time_s: float
    measurements: MeasurementSet
    sensed_state: NDArray[np.int64]
    sigma_hz: NDArray[np.float64]
    upstream: dict[str, Estimate]
    rejudged: tuple[Rejudgement, ...] = ()


class Estimator(Protocol):
    """One verb per stage: ``step`` an epoch in, estimates out.

    An estimator may also say why it has produced nothing for a track
    (:meth:`no_estimate_reason`); for one that does not, the pipeline gives a generic reason.
    """

    def step(self, epoch: EpochInput) -> dict[str, Estimate]:
        """Process one epoch; return the estimates available at ``epoch.time_s``."""
        ...

    def finish(self) -> dict[str, Track]:
        """After the last epoch: tracks that need the whole record (may be empty)."""
        ...

    def no_estimate_reason(self, track: str) -> str | None:
        """Why no estimate of ``track`` (``graph``, ``windowed:U1``) has been produced so far.

        Asked only of a track without a single estimate, after the last epoch. None: no
        particular reason known.
        """
        return None


def no_estimate_reason(estimator: object, track: str) -> str | None:
    """The estimator's own reason for producing nothing for ``track``, if it has the hook and a reason."""
    hook = getattr(estimator, "no_estimate_reason", None)
    return hook(track) if callable(hook) else None
