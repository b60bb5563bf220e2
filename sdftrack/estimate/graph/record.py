"""What the factor book writes per epoch: the record of its variables and factors, its rows' assignment, and the
event of a bias given to earlier rows (:mod:`sdftrack.estimate.graph.book` writes them; both solvers read them)."""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np
from numpy.typing import NDArray

from sdftrack.estimate.graph.factors import DopplerRows


@dataclass(frozen=True)
class RowAssignment:
    """What each DFS row of an epoch carries besides the model: its std and its additive variables.

    Attributes
    ----------
    sigma_hz : ndarray (n,)
        Assumed DFS std per row [Hz].
    additive_keys : tuple of tuple of int
        Offset and bias keys added to each row's DFS.
    biased : ndarray (n,) of bool
        Rows that carry an NLOS bias variable.
    """

    sigma_hz: NDArray[np.float64]
    additive_keys: tuple[tuple[int, ...], ...]
    biased: NDArray[np.bool_]


@dataclass(frozen=True)
class BackdatedBias:
    """Event: a new NLOS stretch's bias given to a UAV's rows of an earlier epoch (sensing reacts late).

    Attributes
    ----------
    record_index : int
        Epoch whose rows are re-assigned.
    rows : tuple of int
        The rows (the UAV's LOS-sensed DFSs of that epoch).
    bias_key : int
        The stretch's bias variable.
    sigma_hz : float
        Least DFS std of those rows from now on [Hz].
    """

    record_index: int
    rows: tuple[int, ...]
    bias_key: int
    sigma_hz: float


@dataclass(frozen=True)
class EpochRecord:
    """One epoch's variables and factors as created when it arrived, kept for both solvers.

    Attributes
    ----------
    index : int
        Epoch number.
    state_key : int
        The emitter state variable the epoch's DFSs observe: ``x<index>``, or ``x0`` for the whole run when
        the emitter is stationary (one position, no motion factors).
    time_s : float
        Epoch time [s].
    rows : DopplerRows
        The epoch's usable DFS rows.
    arrival : RowAssignment
        The rows' std and additive keys when the epoch arrived (later events: :meth:`FactorBook.assignment`).
    uav : ndarray (n,) of str
        UAV of each row.
    offset_key : int or None
        Carrier-offset key in use at this epoch.
    motion : gtsam factor or None
        Motion factor from the previous epoch (None at the first epoch).
    offset_link : gtsam factor or None
        Offset random-walk factor from the previous epoch (with a drift state: the offset's and the drift
        rate's step, one factor).
    bias_factors : list
        Priors of the NLOS stretches opened here and random-walk factors of new bias blocks.
    new_keys : dict int -> str
        Variables created here and their kind (``state``, ``offset``, ``bias``).
    stamp_keys : list of int
        Keys to (re)stamp with this epoch's time in the fixed-lag smoother.
    bias_previous : dict int -> int
        New bias block -> the block before it in the same stretch.
    los_sigma_hz : ndarray (n,) or None
        Each row's nominal LOS std [Hz] (:func:`~sdftrack.estimate.base.doppler_sigma_hz`: the receiver's
        ``doppler_sigma_hz`` where reported, in variance with ``noise.los_sigma_hz``, else that alone), which the
        learned error model scales.
    scaled : ndarray (n,) of bool or None
        Rows sensed LOS (their std is the learned LOS std).
    bias_links : tuple of (int, int, float)
        The random-walk links opened here: (previous block, new block, the previous block's length [s]).
    drift_key : int or None
        Carrier drift-rate key at this epoch (``carrier_drift_sigma_hz_per_s > 0`` and an unknown carrier).
    """

    index: int
    state_key: int
    time_s: float
    rows: DopplerRows
    arrival: RowAssignment
    uav: NDArray[np.str_]
    offset_key: int | None
    motion: gtsam.NonlinearFactor | None
    offset_link: gtsam.NonlinearFactor | None
    bias_factors: list[gtsam.NonlinearFactor] = field(default_factory=list)
    new_keys: dict[int, str] = field(default_factory=dict)
    stamp_keys: list[int] = field(default_factory=list)
    bias_previous: dict[int, int] = field(default_factory=dict)
    los_sigma_hz: NDArray[np.float64] | None = None
    scaled: NDArray[np.bool_] | None = None
    bias_links: tuple[tuple[int, int, float], ...] = ()
    drift_key: int | None = None
