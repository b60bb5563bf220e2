"""The Levenberg-Marquardt loop, written once, for solvers whose linear algebra differs.

A caller brings its own linearisation and damped solve (GTSAM's sparse elimination for the batch
smoother, a banded Cholesky for the manoeuvring start); this loop owns the rest: a step is kept only
where it does not raise the cost, the damping grows by ``grow`` after a refused or unsolvable step and
shrinks by ``shrink`` after a kept one, and the loop stops when the damping passes its ceiling (stalled)
or when ``converged(old cost, new cost)`` says so after a kept step.

(:func:`sdftrack.estimate.least_squares.robust_levenberg_marquardt` is the other one: many small dense
problems at once, each with its own damping, as arrays.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

__all__ = ["DampingSchedule", "damped_descent"]

X = TypeVar("X")
S = TypeVar("S")


@dataclass(frozen=True)
class DampingSchedule:
    """The damping's start, bounds and steps.

    Attributes
    ----------
    initial : float
        Damping of the first trial [-].
    floor : float
        Smallest damping after a kept step [-].
    ceiling : float
        The loop stops (stalled) once the damping exceeds this [-].
    grow, shrink : float
        Factors applied after a refused and after a kept step [-].
    """

    initial: float
    floor: float
    ceiling: float
    grow: float = 10.0
    shrink: float = 10.0


@dataclass(frozen=True)
class Descent(Generic[X]):
    """Where the loop ended: the last kept point, its cost and how many steps were kept."""

    x: X
    cost: float
    iterations: int


def damped_descent(
    x: X,
    cost: float,
    linearise: Callable[[X], S],
    damped_step: Callable[[X, S, float], tuple[X, float] | None],
    *,
    schedule: DampingSchedule,
    max_iterations: int,
    converged: Callable[[float, float], bool],
) -> Descent[X]:
    """Levenberg-Marquardt from ``x`` (of cost ``cost``).

    ``linearise(x)`` gives the system at ``x``; ``damped_step(x, system, damping)`` the trial point and its
    cost, or None where the damped system cannot be solved (counted as a refused step).
    """
    damping = schedule.initial
    iterations = 0
    for _ in range(max_iterations):
        system = linearise(x)
        while True:
            trial = damped_step(x, system, damping)
            if trial is not None and trial[1] <= cost:
                break
            damping *= schedule.grow
            if damping > schedule.ceiling:
                return Descent(x, cost, iterations)
        trial_x, trial_cost = trial
        done = converged(cost, trial_cost)
        x, cost = trial_x, trial_cost
        damping = max(damping / schedule.shrink, schedule.floor)
        iterations += 1
        if done:
            break
    return Descent(x, cost, iterations)
