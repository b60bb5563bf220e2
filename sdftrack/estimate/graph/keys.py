"""The graph's variables: their GTSAM keys and dimensions.

``x<k>``: the emitter state ``[x, y, vx, vy]`` at epoch ``k`` (a Vector4) [m, m, m/s, m/s];
``o<k>``: a carrier offset [Hz] (one per epoch as a random walk, or ``o0`` for the whole run);
``b<j>``: the DFS bias [Hz] of one UAV over one sensed NLOS stretch (or one block of it);
``d<k>``: the carrier offset's drift rate [Hz/s] at epoch ``k`` (with ``carrier_drift_sigma_hz_per_s > 0``).
"""

from __future__ import annotations

import functools

import gtsam

from sdftrack.motion import STATE_DIM

__all__ = ["STATE_DIM", "bias_key", "drift_key", "key_dimension", "offset_key", "state_key", "unit_noise"]


def state_key(epoch_index: int) -> int:
    """GTSAM key of the emitter state at an epoch."""
    return gtsam.symbol("x", epoch_index)


def offset_key(index: int) -> int:
    """GTSAM key of a carrier-offset variable."""
    return gtsam.symbol("o", index)


def drift_key(index: int) -> int:
    """GTSAM key of a carrier-drift-rate variable."""
    return gtsam.symbol("d", index)


def bias_key(index: int) -> int:
    """GTSAM key of an NLOS-bias variable."""
    return gtsam.symbol("b", index)


def key_dimension(key: int) -> int:
    """Dimension of the variable ``key``: :data:`STATE_DIM` for a state, 1 for an offset or a bias [-]."""
    return STATE_DIM if gtsam.Symbol(key).chr() == ord("x") else 1


@functools.lru_cache(maxsize=64)
def unit_noise(dim: int) -> gtsam.noiseModel.Unit:
    """The unit noise model of dimension ``dim`` (for pre-whitened factors), one object per dimension."""
    return gtsam.noiseModel.Unit.Create(dim)
