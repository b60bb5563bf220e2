"""Every estimation method sdftrack offers, named once.

The CLI's help, the validation of ``--method``/``--methods`` and of scenario fields, the report
order and the track names (``windowed:U1``, ``ekf:U1``, ``graph``) all come from here. A track of
a per-UAV method is named ``<method>:<uav id>``; a fused method's track has the method's name.
"""

from __future__ import annotations

from collections.abc import Sequence

WINDOWED = "windowed"
EKF = "ekf"
ARITHMETIC = "arithmetic"
WEIGHTED = "weighted"
ARITHMETIC_EKF = "arithmetic_ekf"
WEIGHTED_EKF = "weighted_ekf"
GRAPH = "graph"
SMOOTHER = "smoother"

#: What each method is, in report order (the order of every table).
DESCRIPTIONS: dict[str, str] = {
    WINDOWED: "per UAV: the classic windowed SDF solver",
    EKF: "per UAV: extended Kalman filter, initialised by the windowed solver",
    ARITHMETIC: "arithmetic mean of the windowed fixes",
    WEIGHTED: "LOS-weighted mean of the windowed fixes (the founding paper's fusion)",
    ARITHMETIC_EKF: "arithmetic mean of the EKF estimates",
    WEIGHTED_EKF: "LOS-weighted mean of the EKF estimates",
    GRAPH: "online fixed-lag factor graph over every DFS of every UAV",
    SMOOTHER: "batch factor-graph smoother over the whole record",
}

#: Every method name a user may ask for, in report order.
METHODS: tuple[str, ...] = tuple(DESCRIPTIONS)
#: Methods that give one track per UAV.
PER_UAV_METHODS: frozenset[str] = frozenset({WINDOWED, EKF})
#: The word that asks for every method.
ALL = "all"


class UnknownMethodError(ValueError):
    """A method name that sdftrack does not offer."""


def track_name(method: str, uav: str | None = None) -> str:
    """Name of a track: ``<method>:<uav>`` for a per-UAV method, the method itself for a fused one."""
    return f"{method}:{uav}" if uav is not None else method


def windowed_name(uav: str) -> str:
    """Track name of one UAV's windowed solver."""
    return track_name(WINDOWED, uav)


def ekf_name(uav: str) -> str:
    """Track name of one UAV's EKF."""
    return track_name(EKF, uav)


def method_of(name: str) -> str:
    """The method a track name belongs to: ``windowed:U1`` -> ``windowed``, ``graph`` -> ``graph``."""
    return name.split(":", 1)[0]


def report_rank(name: str) -> int:
    """Position of a track's method in report order (unknown methods last)."""
    method = method_of(name)
    return METHODS.index(method) if method in METHODS else len(METHODS)


def validate_methods(methods: str | Sequence[str]) -> tuple[str, ...]:
    """Expand ``all`` and check every name; raise :class:`UnknownMethodError` naming the bad one."""
    names = [methods] if isinstance(methods, str) else list(methods)
    if not names or not all(names):
        raise UnknownMethodError(f"no method given: expected {ALL} or one of {', '.join(METHODS)}")
    if ALL in names:
        return METHODS
    for name in names:
        if name not in METHODS:
            raise UnknownMethodError(f"unknown method {name!r}: expected one of {ALL}, {', '.join(METHODS)}")
    return tuple(dict.fromkeys(names))


def methods_help() -> str:
    """One line listing every choice, for a CLI option's help."""
    return f"{ALL} (default) or one of: " + ", ".join(METHODS)
