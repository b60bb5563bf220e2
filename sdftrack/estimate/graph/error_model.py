"""The DFS error model learned online from the graph's own residuals.

Two parts, each a running estimate with exponential forgetting, started from the schema's values
(``estimation.noise``, ``GraphSpec.nlos_bias_walk_hz_per_sqrt_s``) held as a few pseudo-rows:

* **LOS rows**: a two-component mixture of the residuals at a settled estimate (an epoch
  ``error_model_settle_s`` old, smoothed by the data since): an inlier Gaussian of variance
  ``scale^2 sigma_0^2 (1 - leverage)`` (the residual of a row the estimate used varies less than its
  noise; the leverage ``H P H^T / sigma^2`` is a ratio, free of a common error in the stds)
  and an outlier one of std ``error_model_outlier_sigma_hz``, ``sigma_0`` the row's nominal std (the
  receiver's ``doppler_sigma_hz`` where reported, else ``noise.los_sigma_hz``). Every epoch, EM steps
  over a buffer of the recent rows (forgotten exponentially) give each row its inlier responsibility
  at the current parameters and update the outlier share and the variance scale (residual-based
  covariance adaptation as in Watson et al. 2020, a learned mixture as in Pfeifer & Protzel 2019, with
  two components); the schema's values count as ``error_model_los_prior_rows`` rows of the buffer's mean
  weight. Residuals rather than innovations: at the
  prediction the state's share ``H P H^T`` is often ten times the LOS noise, and any error in ``P``
  then swamps the noise's estimate; and the leverage as a ratio, since ``P`` comes from factors whose
  stds are the ones being learned (subtracting ``H P H^T`` itself converged only slowly to the truth).
* **NLOS rows** (sensed NLOS, carrying a bias variable): the residual ``r(t) = z - h(x(t)) - offset``
  at the online estimate is the stretch's bias plus white noise. Its variogram
  ``gamma(tau) = E[(r(t + tau) - r(t))^2] / 2`` over each stretch is ``w^2 + q^2 tau / 2`` for a
  random-walk bias of intensity ``q`` with white noise ``w``, and ``w^2`` for a bias constant over the
  stretch; a weighted straight-line fit over lags up to ``error_model_variogram_lag_s`` gives both.
  A Gauss-Markov bias looks like a walk at lags short against its correlation time.
* **The NLOS velocity share** ``s`` (:class:`~sdftrack.estimate.graph.velocity_share.VelocityShareFilter`): a path
  scattered near the emitter keeps only the share ``s`` of the emitter's own motion along the line of sight, so an
  NLOS residual against the direct-path model is ``r = b + (1 - s) m + w``, ``m = (u . v_emitter) / lambda``. The
  variogram and the bias level see ``r - (1 - s) m``.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from sdftrack.estimate.graph.velocity_share import VelocityShareFilter

_HALF_LOG_TWO_PI = 0.5 * np.log(2.0 * np.pi)
#: Rows of higher leverage ``H P H^T / sigma^2`` keep under a tenth of their noise in the residual [-].
MAX_LEVERAGE = 0.9


class DopplerErrorModel:
    """Online estimate of the LOS DFS std, the outlier share and the NLOS bias's kind and strength.

    Parameters
    ----------
    spec : GraphSpec
        ``error_model_*`` settings and the prior walk ``nlos_bias_walk_hz_per_sqrt_s``.
    noise : NoiseSpec
        Prior LOS and NLOS stds [Hz].
    interval_s : float
        Nominal DFS interval [s] (the variogram's lag bins).

    Attributes
    ----------
    adaptive : bool
        False with ``error_model: fixed``: the schema's values are used as they are.
    """

    def __init__(self, spec, noise, interval_s: float) -> None:
        self.adaptive = spec.error_model == "adaptive"
        self._prior_walk = float(spec.nlos_bias_walk_hz_per_sqrt_s)
        self._prior_white = float(noise.nlos_sigma_hz)
        self._outlier_variance = float(spec.error_model_outlier_sigma_hz) ** 2
        self._forget = 1.0 - 1.0 / float(spec.error_model_memory_rows)
        self._scale_range = (float(spec.error_model_los_scale_min), float(spec.error_model_los_scale_max))
        self._min_walk = float(spec.error_model_min_walk_hz_per_sqrt_s)
        self._interval_s = float(interval_s)
        prior_rows = float(spec.error_model_prior_rows)
        # LOS: the schema's values as `error_model_los_prior_rows` pseudo-rows (scale^2 = 1, the prior inlier
        # share), forgotten like rows; the rows themselves in a buffer, so that every EM step re-weighs them all
        # at the current parameters (running sums of responsibilities taken at an earlier, smaller scale kept the
        # tails of a wider noise in the outlier component and the scale low for minutes: docs/graph.md, Session 7).
        # A weight of its own, weaker than the NLOS part's: the nominal std can be 2.5x off (Session 8).
        self._prior_rows = float(spec.error_model_los_prior_rows)
        self._prior_share = float(spec.error_model_inlier_share_prior)
        self._prior_weight = self._prior_rows
        self._buffer_rows = max(1, int(np.ceil(spec.error_model_buffer_memories * spec.error_model_memory_rows)))
        self._em_iterations = int(spec.error_model_em_iterations)
        self._em_tolerance = float(spec.error_model_em_tolerance)
        self._squared = np.zeros(0)  # per buffered row: e^2 [Hz^2]
        self._kept = np.zeros(0)  # 1 - leverage (cut at 0.1) [-]
        self._nominal2 = np.zeros(0)  # sigma_0^2 [Hz^2]
        self._age_weight = np.zeros(0)  # forget^(rows since) [-]
        self._share = self._prior_share
        self._scale_squared = 1.0
        self._nis_sum = 0.0
        self._nis_weight = 0.0
        # NLOS: variogram sums per lag bin; the schema's values hold until `prior_rows` pairs in all (mixing
        # pseudo-pairs of the prior's large variogram into the bins' means would bias them for long).
        bins = max(2, round(spec.error_model_variogram_lag_s / self._interval_s))
        self._lags_s = self._interval_s * np.arange(1, bins + 1)
        # Per lag bin: the forgotten count of pairs and sum of half squared differences (lists of floats).
        self._pairs = [0.0] * bins
        self._gamma_sum = [0.0] * bins
        self._min_pairs = prior_rows
        self._max_lag_s = float(self._lags_s[-1]) + 0.5 * self._interval_s
        self._history: dict[str, deque[tuple[float, float]]] = {}
        self._white_sigma_hz = self._prior_white
        self._walk = self._prior_walk
        # The NLOS residuals' mean square (bias level plus white noise), from the prior bias and white stds.
        self._prior_bias = float(spec.nlos_bias_prior_hz)
        self._square_rows = prior_rows
        self._square_sum = prior_rows * (self._prior_bias**2 + self._prior_white**2)
        # The share of the emitter's velocity an NLOS DFS loses, 1 - s: the schema's, or the filter's.
        self._fixed_lost = 1.0 - float(spec.nlos_velocity_share)
        self._share_filter = VelocityShareFilter(spec, interval_s)

    # -- what the factors use ---------------------------------------------------------------------
    @property
    def los_scale(self) -> float:
        """Learned std over nominal std of LOS rows [-] (1 when not adaptive)."""
        return float(np.sqrt(self._scale_squared)) if self.adaptive else 1.0

    @property
    def inlier_share(self) -> float:
        """Learned share of LOS-sensed rows that fit the inlier Gaussian [-]."""
        return self._share

    @property
    def inlier_nis(self) -> float:
        """Mean normalised squared residual of the LOS rows, weighted by inlier responsibility, over the run [-].

        About 1 when the learned std and the predicted covariance are consistent (a diagnostic; NaN before
        any LOS row).
        """
        return self._nis_sum / self._nis_weight if self._nis_weight > 0 else float("nan")

    @property
    def nlos_white_sigma_hz(self) -> float:
        """Learned std of an NLOS row about its bias [Hz] (the white part of the variogram)."""
        return self._white_sigma_hz

    @property
    def nlos_walk_hz_per_sqrt_s(self) -> float:
        """Learned random-walk intensity of an NLOS bias [Hz/sqrt(s)] (floored at ``error_model_min_walk``)."""
        return self._walk

    @property
    def nlos_bias_sigma_hz(self) -> float:
        """Learned std of an NLOS bias [Hz]: the residuals' RMS without the white part, at least the white std.

        The prior of a new stretch's bias (the schema's ``nlos_bias_prior_hz`` when not adaptive).
        """
        if not self.adaptive:
            return self._prior_bias
        level = self._square_sum / self._square_rows - self._white_sigma_hz**2
        return float(np.sqrt(max(level, self._white_sigma_hz**2)))

    @property
    def _lost(self) -> float:
        """``1 - s`` in force [-]."""
        return self._share_filter.lost_share if self.adaptive else self._fixed_lost

    @property
    def nlos_velocity_share(self) -> float:
        """Learned share of the emitter's velocity an NLOS DFS carries [-] (the schema's when not adaptive)."""
        return 1.0 - self._lost

    @property
    def nlos_bias_kind(self) -> str:
        """``constant`` when the walk adds less than a tenth of the white variance over the variogram's longest lag."""
        return "constant" if 0.5 * self._walk**2 * self._lags_s[-1] < 0.1 * self._white_sigma_hz**2 else "walk"

    def los_sigma_hz(self, nominal_sigma_hz: NDArray[np.float64]) -> NDArray[np.float64]:
        """DFS std of LOS rows of nominal std ``nominal_sigma_hz`` [Hz]."""
        return np.asarray(nominal_sigma_hz, float) * self.los_scale

    # -- what the residuals teach -----------------------------------------------------------------
    def observe_los(
        self,
        residual_hz: NDArray[np.float64],
        leverage: NDArray[np.float64],
        nominal_sigma_hz: NDArray[np.float64],
    ) -> None:
        """One EM step on the residuals of an epoch's LOS rows at a settled (smoothed) estimate.

        Parameters
        ----------
        residual_hz : ndarray (n,)
            ``z - h(x) - offset`` at the estimate [Hz].
        leverage : ndarray (n,)
            Each row's leverage ``(H P H^T + var(offset)) / sigma^2``, ``P`` the estimate's marginal and
            ``sigma`` the std its factor carries [-]: a residual varies as the noise times ``1 - leverage``.
            A ratio, so it does not depend on a common error in the factors' stds.
        nominal_sigma_hz : ndarray (n,)
            The rows' nominal std [Hz].
        """
        residual = np.asarray(residual_hz, float)
        leverage = np.maximum(np.asarray(leverage, float), 0.0)
        # Rows the estimate rests on almost wholly say little about the noise: left out. Clipping their leverage
        # instead (at 0.9) claimed ten times the residual variance a row of leverage 0.99 has, and where one UAV
        # alone was LOS the learned scale fell to a third of the truth (t03, docs/graph.md, Session 11).
        usable = leverage <= MAX_LEVERAGE
        residual, leverage = residual[usable], leverage[usable]
        if not residual.size:
            return
        kept = 1.0 - leverage
        nominal2 = np.asarray(nominal_sigma_hz, float)[usable] ** 2
        decay = self._forget**residual.size
        self._prior_weight *= decay
        keep = self._buffer_rows - residual.size
        self._squared = np.concatenate([self._squared[-keep:] if keep > 0 else self._squared[:0], residual**2])
        self._kept = np.concatenate([self._kept[-keep:] if keep > 0 else self._kept[:0], kept])
        self._nominal2 = np.concatenate([self._nominal2[-keep:] if keep > 0 else self._nominal2[:0], nominal2])
        # A row's weight falls by `forget` per later row; the newest epoch's rows count in full.
        older = self._age_weight[-keep:] * decay if keep > 0 else self._age_weight[:0]
        self._age_weight = np.concatenate([older, np.ones(residual.size)])
        responsibility = self._em()
        new = responsibility[-residual.size :]
        inlier_var = self._scale_squared * nominal2 * kept
        self._nis_sum += float((new * residual**2 / inlier_var).sum())
        self._nis_weight += float(new.sum())

    def _em(self) -> NDArray[np.float64]:
        """EM steps over the buffered rows from the current scale and share (warm start); their responsibilities.

        Each step: every row's inlier responsibility at the current parameters, then the share (the mean
        responsibility) and ``scale^2`` (the mean of ``e^2 / ((1 - L) sigma_0^2)`` weighted by responsibility
        times ``(1 - L)^2``: that estimate's variance grows as ``1 / (1 - L)^2``), each with the prior's
        pseudo-rows and the rows' forgetting weights.
        """
        squared, kept, nominal2, age = self._squared, self._kept, self._nominal2, self._age_weight
        estimate = squared / (kept * nominal2)
        kept2_age = kept**2 * age
        outlier_var = self._outlier_variance
        log_outlier_density = -0.5 * np.log(outlier_var) - 0.5 * squared / outlier_var
        log_kept_nominal = 0.5 * np.log(kept * nominal2)
        prior, rows = self._prior_weight, float(age.sum())
        # The prior's pseudo-rows count as rows of the buffer's mean weight: a row of leverage L weighs
        # (1 - L)^2 in the scale's mean, and with few UAVs that is a tenth, so prior pseudo-rows of weight 1
        # outweighed several times as many real rows.
        kept2_age = kept2_age * (rows / max(float(kept2_age.sum()), 1e-300))
        low, high = self._scale_range
        responsibility = np.ones_like(squared)
        for _ in range(self._em_iterations):
            scale2, share = self._scale_squared, self._share
            log_in = np.log(share) - 0.5 * np.log(scale2) - log_kept_nominal - 0.5 * estimate / scale2
            log_out = np.log1p(-share) + log_outlier_density
            responsibility = 1.0 / (1.0 + np.exp(np.clip(log_out - log_in, -50.0, 50.0)))
            weight = responsibility * kept2_age
            self._share = float((prior * self._prior_share + (responsibility * age).sum()) / (prior + rows))
            updated = float((prior + (weight * estimate).sum()) / (prior + weight.sum()))
            self._scale_squared = float(np.clip(updated, low**2, high**2))
            if abs(self._scale_squared - scale2) <= self._em_tolerance * scale2:
                break
        return responsibility

    def observe_nlos(
        self,
        time_s: float,
        uav: NDArray[np.str_],
        biased: NDArray[np.bool_],
        residual_hz,
        direction_per_m=None,
        velocity_mps=None,
        velocity_covariance=None,
        settled=None,
    ) -> None:
        """Add an epoch's NLOS residuals ``z - h(x) - offset`` [Hz] to each UAV's stretch variogram, and its settled
        ones to the velocity share's filter.

        Parameters
        ----------
        time_s : float
            The epoch [s].
        uav, biased, residual_hz : ndarray (n,)
            Each row's UAV, whether it carries a bias variable, and its residual at the settled estimate [Hz].
        direction_per_m : ndarray (n, 2), optional
            Each row's horizontal line of sight over the wavelength, ``u_h / lambda`` [1/m]: with the estimate's
            velocity ``velocity_mps`` (2,) [m/s] (and its covariance ``velocity_covariance`` (2, 2)),
            ``m = (u . v) / lambda``, the direct path's DFS due to the emitter's motion, of which an NLOS DFS loses
            ``1 - s``. Without them the share is not learned.
        settled : ndarray (n,) of bool, optional
            Rows whose bias is past its stretch's onset: only they enter the share's filter (default all).

        A UAV's row that carries no bias ends its stretch; a UAV silent for longer than the variogram's longest lag
        starts a new one.
        """
        residual = np.asarray(residual_hz, float)
        learn = direction_per_m is not None and velocity_mps is not None
        direction = np.zeros((len(residual), 2)) if not learn else np.asarray(direction_per_m, float).reshape(-1, 2)
        velocity = np.zeros(2) if not learn else np.asarray(velocity_mps, float)
        motion = direction @ velocity
        lost = self._lost
        changed = False
        # The lag bins as Python floats while pairs are added (the same arithmetic as on numpy scalars, cheaper).
        pairs, gamma_sum = self._pairs, self._gamma_sum
        forget, interval_s, bins = self._forget, self._interval_s, len(pairs)
        for name, is_biased, value, moved in zip(map(str, uav), biased, residual, motion, strict=True):
            if not is_biased or not np.isfinite(value) or not np.isfinite(moved):
                self._history.pop(name, None)
                continue
            value, moved = float(value), float(moved)
            history = self._history.setdefault(name, deque())
            while history and time_s - history[0][0] > self._max_lag_s:
                history.popleft()
            for then_s, then_value, then_moved in history:
                lag = round((time_s - then_s) / interval_s) - 1
                if 0 <= lag < bins:
                    # The bias's change alone: the share's part taken out at the share learned now.
                    change = (value - then_value) - lost * (moved - then_moved)
                    pairs[lag] = forget * pairs[lag] + 1.0
                    gamma_sum[lag] = forget * gamma_sum[lag] + 0.5 * change**2
                    changed = True
            history.append((time_s, value, moved))
            self._square_rows = self._forget * self._square_rows + 1.0
            self._square_sum = self._forget * self._square_sum + (value - lost * moved) ** 2
        if learn and self.adaptive:
            steady = np.asarray(biased, bool) & np.isfinite(residual)
            if settled is not None:
                steady &= np.asarray(settled, bool)
            if steady.any():
                covariance = np.zeros((2, 2)) if velocity_covariance is None else np.asarray(velocity_covariance)
                lines = direction[steady]
                self._share_filter.observe(
                    time_s, np.asarray(uav)[steady], residual[steady], motion[steady],
                    np.einsum("ni,ij,nj->n", lines, covariance, lines), self._white_sigma_hz, self._walk,
                    self.nlos_bias_sigma_hz,
                )  # fmt: skip
        if changed and np.sum(pairs) >= self._min_pairs and np.count_nonzero(pairs) >= 2:
            self._fit_variogram()

    def _fit_variogram(self) -> None:
        """Weighted least squares of ``gamma(tau) = w^2 + (q^2 / 2) tau`` over the lag bins, both terms >= 0."""
        pairs = np.array(self._pairs)
        filled = pairs > 0
        gamma = np.array(self._gamma_sum)[filled] / pairs[filled]
        lags = self._lags_s[filled]
        # The variance of a bin's mean squared difference grows with gamma^2 / pairs; gamma from the last fit
        # (weights from the bins' own noisy means would favour the low ones, and bias the fit down).
        model = self._white_sigma_hz**2 + 0.5 * self._walk**2 * lags
        weight = pairs[filled] / np.maximum(model, 1e-12) ** 2
        design = np.stack([np.ones_like(lags), lags], axis=1)
        root = np.sqrt(weight)
        (white2, slope), *_ = np.linalg.lstsq(design * root[:, None], gamma * root, rcond=None)
        if slope < 0.0:  # no growth with lag: a constant bias, the white part is the mean level
            slope, white2 = 0.0, float(np.sum(weight * gamma) / np.sum(weight))
        elif white2 < 0.0:
            white2, slope = 0.0, float(np.sum(weight * gamma * lags) / np.sum(weight * lags**2))
        self._walk = max(float(np.sqrt(2.0 * slope)), self._min_walk)
        self._white_sigma_hz = float(np.sqrt(white2))
