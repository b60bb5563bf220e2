"""GTSAM's own errors that the graph expects, told apart from every other error.

GTSAM's Python binding (pybind11) raises its C++ exceptions, ``IndeterminateLinearSystemException``
included, as plain :class:`RuntimeError` (there are no exception classes in the ``gtsam`` module), so
an expected error is recognised by the message GTSAM writes for it; anything else is re-raised.
"""

from __future__ import annotations

#: How ``gtsam::IndeterminateLinearSystemException::what()`` starts (after a newline).
INDETERMINATE_MESSAGE = "Indeterminate linear system"

#: What iSAM2's elimination raises when the fixed-lag smoother's marginalisation has left a variable in
#: its linearisation point without any factor (the timestamp erased, the Bayes tree not freed of it):
#: the next update cannot order it. A defect of ``IncrementalFixedLagSmoother`` (borglab/gtsam#1752,
#: open; seen with gtsam 4.3.0 on t03 run 0 with the true propagation as the receivers' cue).
ORPHANED_KEY_MESSAGE = "Requested to eliminate a key that is not in the factors"


def is_indeterminate(error: BaseException) -> bool:
    """Whether ``error`` is GTSAM's ``IndeterminateLinearSystemException`` (an ill-posed linear system)."""
    return isinstance(error, RuntimeError) and str(error).lstrip().startswith(INDETERMINATE_MESSAGE)


def online_failure(error: BaseException) -> str | None:
    """What went wrong, if ``error`` is one the online smoother recovers from by a restart (else None).

    The indeterminate system, and the fixed-lag smoother's orphaned key after a marginalisation
    (:data:`ORPHANED_KEY_MESSAGE`); both leave the smoother unusable but the graph's record intact.
    """
    if is_indeterminate(error):
        return "GTSAM found the system indeterminate (IndeterminateLinearSystemException)"
    if isinstance(error, RuntimeError) and str(error).strip() == ORPHANED_KEY_MESSAGE:
        return (
            "GTSAM's fixed-lag smoother left a marginalised variable without factors "
            f"({ORPHANED_KEY_MESSAGE!r}, borglab/gtsam#1752)"
        )
    return None
