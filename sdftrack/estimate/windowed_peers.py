"""Covariance matching between UAVs: the excess covariance of each UAV's estimate, learned from its peers.

A per-UAV Doppler estimate (a stationary windowed fit, or one UAV's filter) cannot see its own
largest errors in its own DFSs: the emitter's motion absorbed by a stationary fit, NLOS rows that
sensing missed, a filter linearised far from the truth that still fits every DFS. All UAVs look
at the same emitter, so the difference of two UAVs' estimates, ``e_ij = x_i - x_j``, is the
difference of their errors, and if both reported covariances were honest (and the errors
independent) ``E[e_ij e_ij^T] = P_i + P_j``. With ``X_i`` the covariance UAV ``i`` leaves out
(negative where it reports more than its error),
``E[e_ij e_ij^T] - P_i - P_j = X_i + X_j``: over the pairs of three or more UAVs the ``X_i`` are
found by least squares (each of the three entries ``xx, xy, yy`` separately; with two UAVs the
minimum-norm solution splits the excess equally), then each made positive semi-definite (its
negative eigenvalues set to 0), so honest covariances are not shrunk. Errors that two UAVs
share (the same street's multipath, the same emitter motion absorbed alike) cancel in ``e_ij``, so
what is learned errs low, never high, for those.

``E[e_ij e_ij^T]`` is a running mean per pair over its last ``window`` epochs together (an
exponentially weighted mean of weight ``1 / min(n, window)``, bounded memory), used once a pair has
``min_epochs``; ``P_i + P_j`` are the covariances reported now (a filter's shrink by orders of
magnitude while it converges: their past mean would hide the excess for a window). That errs high
after a converging transient, so a pair counts as consistent, ``X_i + X_j = 0``, unless its mean
NEES ``e^T (P_i + P_j)^-1 e`` (each epoch under the covariances of that epoch, running mean as
above) exceeds the ``gate_probability`` quantile of chi-square(2): a window's errors are slow
biases, correlated, so its epochs count as one draw. Without that test honest filters converging
from a start were made conservative (tests/test_ekf.py's LOS consistency case: U1's mean NEES,
dof 4, 2.2, below its band). Used by
:class:`~sdftrack.estimate.windowed_bank.WindowedSolverBank` and :class:`~sdftrack.estimate.ekf.EkfBank`
on their reported covariances only: their fixes, filters and tests are unchanged.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["PeerCovarianceMatching"]


class PeerCovarianceMatching:
    """Learns the position covariance each UAV's estimate leaves out from the other UAVs' estimates.

    Parameters
    ----------
    window : int
        Epochs of a pair's running mean of ``e e^T`` [-].
    min_epochs : int
        Epochs a pair needs before it takes part [-].
    gate_probability : float
        A pair adds only if the mean NEES of its differences exceeds this quantile of chi-square(2) [-].
    """

    def __init__(self, window: int, min_epochs: int, gate_probability: float) -> None:
        if window < 1 or min_epochs < 1 or not 0 < gate_probability < 1:
            raise ValueError(
                f"need window, min_epochs >= 1, 0 < gate_probability < 1: {window}, {min_epochs}, {gate_probability}"
            )
        self.window, self.min_epochs, self.gate_probability = int(window), int(min_epochs), float(gate_probability)
        # The errors of a window are correlated (slow biases), so its epochs count as one draw: chi2(2),
        # whose quantile has the closed form -2 ln(1 - p) (scipy.stats would cost a second of import).
        self._gate = float(-2.0 * np.log1p(-self.gate_probability))
        self._slot: dict[str, int] = {}
        self._count = np.zeros((0, 0), dtype=np.int64)  # per slot pair (i < j): epochs seen together
        self._mean = np.zeros((0, 0, 3))  # per slot pair: running mean of (xx, xy, yy) of e e^T [m^2]
        self._nees = np.zeros((0, 0))  # per slot pair: running mean of e^T (P_i + P_j)^-1 e, each epoch's P [-]
        self._pairs: dict[tuple[int, ...], tuple[NDArray[np.int64], NDArray[np.int64]]] = {}
        self._inverses: dict[tuple[tuple[int, ...], bytes], NDArray[np.float64]] = {}

    def _slots(self, names: list[str]) -> NDArray[np.int64]:
        for name in names:
            if name not in self._slot:
                self._slot[name] = len(self._slot)
        size = len(self._slot)
        if size > len(self._count):
            grow = max(2 * size, 4)
            count, mean, nees = (
                np.zeros((grow, grow), dtype=np.int64),
                np.zeros((grow, grow, 3)),
                np.zeros((grow, grow)),
            )
            old = len(self._count)
            count[:old, :old], mean[:old, :old], nees[:old, :old] = self._count, self._mean, self._nees
            self._count, self._mean, self._nees = count, mean, nees
        return np.array([self._slot[name] for name in names], dtype=np.int64)

    def excess(
        self, names: list[str], positions_m: NDArray[np.float64], covariances: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Add this epoch's estimates and return each one's excess covariance (M, 2, 2) [m^2].

        ``names`` identifies the UAVs (distinct), ``positions_m`` (M, 2) and ``covariances`` (M, 2, 2)
        their reported estimates, all finite. A UAV with no pair that has ``min_epochs`` gets zero.
        """
        count = len(names)
        out = np.zeros((count, 2, 2))
        if count < 2:
            return out
        slots = self._slots(names)
        key = tuple(slots.tolist())
        pairs = self._pairs.get(key)
        if pairs is None:
            pairs = self._pairs[key] = np.triu_indices(count, 1)
        first, second = pairs
        a, b = slots[first], slots[second]
        low, high = np.minimum(a, b), np.maximum(a, b)
        difference = positions_m[first] - positions_m[second]
        # (xx, xy, yy) of e e^T, filled column by column (np.stack's own Python costs more than the products).
        sample = np.empty((len(first), 3))
        dx, dy = difference[:, 0], difference[:, 1]
        np.multiply(dx, dx, out=sample[:, 0])
        np.multiply(dx, dy, out=sample[:, 1])
        np.multiply(dy, dy, out=sample[:, 2])
        seen = self._count[low, high] + 1
        self._count[low, high] = seen
        weight = 1.0 / np.minimum(seen, self.window)
        spread = self._mean[low, high]
        spread += weight[:, None] * (sample - spread)
        self._mean[low, high] = spread
        ready = seen >= self.min_epochs
        total = covariances[first] + covariances[second]
        determinant = total[:, 0, 0] * total[:, 1, 1] - total[:, 0, 1] * total[:, 1, 0]
        nees = (
            total[:, 1, 1] * sample[:, 0]
            - (total[:, 0, 1] + total[:, 1, 0]) * sample[:, 1]
            + total[:, 0, 0] * sample[:, 2]
        ) / determinant
        nees_mean = self._nees[low, high]
        nees_mean += weight * (nees - nees_mean)
        self._nees[low, high] = nees_mean
        # Against the covariances reported now: a filter's covariance shrinks by orders of magnitude
        # as it converges, and a mean of past ones would hide the excess for a whole window.
        reported = np.empty((len(first), 3))
        reported[:, 0], reported[:, 2] = total[:, 0, 0], total[:, 1, 1]
        np.multiply(0.5, total[:, 0, 1] + total[:, 1, 0], out=reported[:, 1])
        mean = spread - reported
        # A pair whose disagreement its covariances explain (mean NEES of e under P_i + P_j, each epoch
        # under its own, below the chi-square quantile of its epochs) says X_i + X_j = 0: chance, not excess.
        consistent = ~(nees_mean > self._gate)
        mean[consistent] = 0.0
        if not ready.any():
            return out
        # X_i + X_j = mean_ij over the ready pairs, each entry by least squares (minimum norm): the
        # design's pseudo-inverse, kept per set of UAVs and ready pairs (they recur epoch after epoch).
        inverse_key = (key, ready.tobytes())
        inverse = self._inverses.get(inverse_key)
        if inverse is None:
            design = np.zeros((int(ready.sum()), count))
            rows = np.arange(len(design))
            design[rows, first[ready]] = 1.0
            design[rows, second[ready]] = 1.0
            inverse = self._inverses[inverse_key] = np.linalg.pinv(design)
        solution = inverse @ mean[ready]  # (M, 3)
        matrices = np.empty((count, 2, 2))
        matrices[:, 0, 0], matrices[:, 1, 1] = solution[:, 0], solution[:, 2]
        matrices[:, 0, 1] = matrices[:, 1, 0] = solution[:, 1]
        values, vectors = np.linalg.eigh(matrices)
        out = (vectors * np.maximum(values, 0.0)[:, None, :]) @ vectors.transpose(0, 2, 1)
        paired = np.zeros(count, dtype=bool)
        paired[first[ready]] = paired[second[ready]] = True
        out[~paired] = 0.0
        return out
