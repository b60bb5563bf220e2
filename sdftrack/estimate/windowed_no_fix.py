"""Why a UAV has no windowed fix: shared by the solver and its bank (their settings are in ``WindowedSpec``)."""

from __future__ import annotations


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
