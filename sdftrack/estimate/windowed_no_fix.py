"""The windowed SDF solver's fixed constants and the reason a UAV has no fix: shared by the solver and its bank."""

from __future__ import annotations

import numpy as np

#: Largest |F| used by the closed form: beyond it, B = F/sqrt(1-F^2) is noise-dominated.
MAX_NORMALISED_DOPPLER = 0.995
#: Headings within this of the window's latest heading count as one straight leg [rad].
STRAIGHT_TOLERANCE_RAD = np.radians(4.0)
#: A mirror candidate is ruled out when its robust cost exceeds the other's by this much.
AMBIGUITY_COST_MARGIN = 9.0
#: Huber threshold of the refinement's reweighting [sigmas].
HUBER_K = 2.0
#: Most Gauss-Newton steps of a refinement [-]: over runs 1-12 of paper.yaml ten gave the same errors
#: (weighted mean 31.4 against 31.3 m) for 9 % more CPU (see :func:`sdftrack.estimate.windowed.refine`).
REFINE_ITERATIONS = 8


def no_fix_reason(spec, has_fix: bool, count: int, solves: int, unsolvable: int) -> str | None:
    """Why a UAV has no fix yet, from its counts of DFSs, solves and unsolvable fits (None once it has one)."""
    if has_fix:
        return None
    if count < spec.window:
        return f"fewer DFSs ({count}) than one window holds ({spec.window})"
    if solves == 0:
        return (
            f"no window of {spec.window} DFSs had a well-conditioned pair for the closed form "
            "(a straight leg and enough curvature in the Doppler curve)"
        )
    unsolvable_text = (
        f"; {unsolvable} fits could not be solved (singular normal equations or a non-finite fit)" if unsolvable else ""
    )
    return (
        f"none of the {solves} windowed fits was plausible (position std below "
        f"{spec.max_position_std_m:g} m, range below {spec.max_range_m:g} m){unsolvable_text}"
    )
