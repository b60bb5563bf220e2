"""Per-UAV extended (or unscented) Kalman filter of the emitter from one UAV's DFSs.

Each UAV gets its own filter on the emitter's planar state ``[x, y, vx, vy]``
(plus the transmitter's carrier offset [Hz] when the carrier is not known, and a
Gauss-Markov NLOS DFS bias [Hz]), driven only by that UAV's DFSs through
:func:`sdftrack.doppler.planar_doppler_hz` and its analytic Jacobian. The filters
are initialised, and re-initialised after a divergence, from the classic windowed
SDF solver (``windowed:<uav>`` upstream).

The SDF geometry has a mirror ambiguity: a UAV flying straight sees exactly the
same Doppler curve from the emitter and from its mirror image about the UAV's
track. Every (re-)initialisation therefore starts both (each split into a few
tangential-velocity components); all are filtered in parallel, a hypothesis is
dropped once its accumulated log-likelihood falls ``EkfSpec.mirror_llr_threshold``
below the best one, and the most likely is reported meanwhile.

One concern per module: :mod:`.consistency` (NEES, NIS), :mod:`.model` (state layout,
motion and measurement model), :mod:`.filters` (the gated EKF and UKF), :mod:`.hypotheses`
(mirror and velocity components, merging), :mod:`.uav_tracker` (one UAV's hypotheses and
divergence tests) and :mod:`.bank` (:class:`EkfBank`, every UAV). See ``docs/ekf.md`` for the
model, the gate, the divergence tests and measured accuracy and speed.
"""

from __future__ import annotations

from sdftrack.estimate.ekf.bank import EkfBank
from sdftrack.estimate.ekf.consistency import normalized_estimation_error_squared, normalized_innovation_squared
from sdftrack.estimate.ekf.filters import (
    FILTER_CLASSES,
    DopplerEkf,
    DopplerUkf,
    GatedFilter,
    ScalarDopplerEkf,
    UpdateRecord,
)
from sdftrack.estimate.ekf.hypotheses import (
    Hypothesis,
    close_pairs,
    mirror_about_track,
    tangential_velocity_components,
)
from sdftrack.estimate.ekf.model import FilterConfig, MotionModel, StateLayout
from sdftrack.estimate.ekf.uav_tracker import UavTracker

__all__ = [
    "FILTER_CLASSES",
    "DopplerEkf",
    "DopplerUkf",
    "EkfBank",
    "FilterConfig",
    "GatedFilter",
    "Hypothesis",
    "MotionModel",
    "ScalarDopplerEkf",
    "StateLayout",
    "UavTracker",
    "UpdateRecord",
    "close_pairs",
    "mirror_about_track",
    "normalized_estimation_error_squared",
    "normalized_innovation_squared",
    "tangential_velocity_components",
]
