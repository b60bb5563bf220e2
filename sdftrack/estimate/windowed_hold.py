"""A windowed fix held until the next valid solve: shared by the solver and its bank."""

from __future__ import annotations

from sdftrack.motion import constant_velocity_transition
from sdftrack.types import Estimate


def held_fix(fix: Estimate, time_s: float) -> Estimate:
    """``fix`` reported at the later ``time_s`` [s]: the same position, its covariance carried by the motion.

    The fix's 4x4 covariance holds the emitter velocity's prior (the velocity itself is not estimated: zero
    mean), so over the fix's age the constant-velocity model moves the position's uncertainty by it,
    ``F P F^T`` (``sdftrack.motion``): a fix held through a gap does not claim the accuracy of its solve
    while the emitter moves on. Under the stationary model the velocity prior is zero and the covariance
    is unchanged.
    """
    if time_s == fix.time_s:
        return fix
    transition = constant_velocity_transition(time_s - fix.time_s)
    covariance = transition @ fix.covariance @ transition.T
    return Estimate(time_s, fix.state, covariance, fix.carrier_offset_hz, fix.carrier_offset_std_hz)
