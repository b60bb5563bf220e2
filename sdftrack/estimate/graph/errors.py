"""GTSAM's own errors that the graph expects, told apart from every other error.

GTSAM's Python binding (pybind11) raises its C++ exceptions, ``IndeterminateLinearSystemException``
included, as plain :class:`RuntimeError` (there are no exception classes in the ``gtsam`` module), so
the one expected error is recognised by the message GTSAM writes for it; anything else is re-raised.
"""

from __future__ import annotations

#: How ``gtsam::IndeterminateLinearSystemException::what()`` starts (after a newline).
INDETERMINATE_MESSAGE = "Indeterminate linear system"


def is_indeterminate(error: BaseException) -> bool:
    """Whether ``error`` is GTSAM's ``IndeterminateLinearSystemException`` (an ill-posed linear system)."""
    return isinstance(error, RuntimeError) and str(error).lstrip().startswith(INDETERMINATE_MESSAGE)
