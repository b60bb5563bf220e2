"""The Doppler residuals' evidence on a row's propagation state, against the fused (graph) prediction.

Power alone cannot split an OLOS row (a few dB down, unbiased DFS) from a shallow NLOS one (biased
DFS) when their clusters lie a few dB apart (docs/suite.md, "Session 7"). The DFS tells them apart
where power cannot: against the online graph's previous estimate carried to the row's time, the
residual ``r = z - h(x) - offset`` of a LOS/OLOS row is ``N(0, k s^2)`` with
``s^2 = sigma_0^2 + H P H^T + var(offset)`` (the row's nominal std and the prediction's variance),
and of an NLOS row ``N(0, k s^2 + sigma_b^2)``, its stretch's bias spread ``sigma_b`` on top. Each
row's log-likelihood ratio (NLOS over LOS) is

    l = -1/2 log(1 + sigma_b^2 / (k s^2)) + 1/2 r^2 (1 / (k s^2) - 1 / (k s^2 + sigma_b^2)).

Both ``k`` (how much wider the LOS residuals are than the prediction says: an over-confident
graph) and ``sigma_b^2`` are learned from the rows whose power leaves no doubt (further than the
Doppler band from the power threshold), with exponential forgetting, started from ``k = 1`` and
the graph's ``nlos_bias_prior_hz`` held as pseudo-rows. The rate at which a UAV's state changes
from one row to the next (the stretch prior) is learned from the verdicts themselves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import planar_doppler_and_jacobian
from sdftrack.motion import constant_velocity_process_noises, constant_velocity_transitions
from sdftrack.types import Estimate


@dataclass(frozen=True)
class DopplerPrediction:
    """Each row's DFS residual against the fused prediction and the prediction's variance.

    Attributes
    ----------
    residual_hz : ndarray (n,)
        ``z - h(x) - offset`` at the prediction [Hz]; NaN where there is none.
    variance_hz2 : ndarray (n,)
        ``sigma_0^2 + H P H^T + var(offset)`` [Hz^2]; NaN where there is none.
    """

    residual_hz: NDArray[np.float64]
    variance_hz2: NDArray[np.float64]


def predict_doppler(
    estimate: Estimate,
    time_s: float,
    position_m: NDArray[np.float64],
    velocity_mps: NDArray[np.float64],
    doppler_hz: NDArray[np.float64],
    nominal_sigma_hz: NDArray[np.float64],
    carrier_hz: float,
    altitude_m: float,
    accel_sigma: float,
) -> DopplerPrediction:
    """The rows' residuals against ``estimate`` carried by the CV model to ``time_s``, and their variances.

    The offset is the estimate's where it has one (else 0: a known carrier); its variance adds to the
    prediction's (the graph reports no cross-covariance of the offset with the state).
    """
    dt = float(time_s) - float(estimate.time_s)
    state = np.nan_to_num(np.asarray(estimate.state, float))
    covariance = np.nan_to_num(np.asarray(estimate.covariance, float))
    transition = constant_velocity_transitions(np.array([dt]))[0]
    process = constant_velocity_process_noises(np.array([abs(dt)]), accel_sigma)[0]
    predicted = transition @ state
    predicted_cov = transition @ covariance @ transition.T + process
    value, jacobian = planar_doppler_and_jacobian(predicted, position_m, velocity_mps, carrier_hz, altitude_m)
    offset = estimate.carrier_offset_hz if np.isfinite(estimate.carrier_offset_hz) else 0.0
    offset_var = estimate.carrier_offset_std_hz**2 if np.isfinite(estimate.carrier_offset_std_hz) else 0.0
    residual = np.asarray(doppler_hz, float) - value - offset
    variance = np.einsum("ni,ij,nj->n", jacobian, predicted_cov, jacobian) + offset_var
    variance = variance + np.asarray(nominal_sigma_hz, float) ** 2
    return DopplerPrediction(residual, variance)


class DopplerEvidence:
    """The learned LOS/NLOS residual mixture and stretch prior; per-row log-likelihood ratios (NLOS over LOS).

    Parameters
    ----------
    bias_prior_hz : float
        Starting NLOS bias spread ``sigma_b`` [Hz] (the graph's ``nlos_bias_prior_hz``).
    prior_rows : float
        Weight of the starting values, in rows [-] (the graph's ``error_model_prior_rows``).
    memory_rows : float
        A row's weight falls by e after this many later rows [-] (the graph's ``error_model_memory_rows``).
    """

    def __init__(self, bias_prior_hz: float, prior_rows: float, memory_rows: float) -> None:
        self._forget = 1.0 - 1.0 / float(memory_rows)
        # LOS: the forgotten sum of r^2 / s^2 and its weight; NLOS: of r^2 - k s^2.
        self._los_weight, self._los_sum = float(prior_rows), float(prior_rows)
        self._nlos_weight = float(prior_rows)
        self._nlos_sum = float(prior_rows) * float(bias_prior_hz) ** 2
        # The verdicts' changes per row (Laplace's rule: one change in two rows to start).
        self._changes, self._rows = 1.0, 2.0

    @property
    def los_scale(self) -> float:
        """Learned ``k``: the LOS residuals' variance over the predicted one [-]."""
        return self._los_sum / self._los_weight

    @property
    def bias_variance_hz2(self) -> float:
        """Learned ``sigma_b^2``: the NLOS residuals' variance beyond the LOS one [Hz^2] (at least 1e-6)."""
        return max(self._nlos_sum / self._nlos_weight, 1e-6)

    @property
    def switch_probability(self) -> float:
        """Learned chance that a UAV's state changes from one row to the next [-]."""
        return self._changes / self._rows

    @property
    def stay_log_odds(self) -> float:
        """``log((1 - p) / p)`` of the switch probability ``p``: the prior's pull towards the previous state [-]."""
        p = self.switch_probability
        return float(np.log((1.0 - p) / p))

    def log_likelihood_ratio(self, prediction: DopplerPrediction) -> NDArray[np.float64]:
        """Per row ``log p(r | NLOS) - log p(r | LOS)`` at the learned parameters [-]; NaN where no prediction."""
        los = self.los_scale * prediction.variance_hz2
        nlos = los + self.bias_variance_hz2
        r2 = prediction.residual_hz**2
        return -0.5 * np.log(nlos / los) + 0.5 * r2 * (1.0 / los - 1.0 / nlos)

    def learn(self, prediction: DopplerPrediction, los: NDArray[np.bool_], nlos: NDArray[np.bool_]) -> None:
        """Update ``k`` from the rows ``los`` and ``sigma_b^2`` from the rows ``nlos`` (power beyond doubt)."""
        finite = np.isfinite(prediction.residual_hz) & np.isfinite(prediction.variance_hz2)
        finite &= prediction.variance_hz2 > 0
        r2, s2 = prediction.residual_hz**2, prediction.variance_hz2
        for i in np.flatnonzero(finite & los).tolist():
            self._los_weight = self._forget * self._los_weight + 1.0
            self._los_sum = self._forget * self._los_sum + float(r2[i] / s2[i])
        k = self.los_scale
        for i in np.flatnonzero(finite & nlos).tolist():
            self._nlos_weight = self._forget * self._nlos_weight + 1.0
            self._nlos_sum = self._forget * self._nlos_sum + float(r2[i] - k * s2[i])

    def count_verdicts(self, changed: int, rows: int) -> None:
        """Add ``rows`` verdicts of UAVs judged before, ``changed`` of them different from the previous one."""
        self._changes += changed
        self._rows += rows
