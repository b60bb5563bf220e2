"""The online graph's manoeuvre search: which motion steps take the stop-and-go model's manoeuvre component.

Max-mixture needs the choice of component made at the estimate, but iSAM2 linearises a factor where
its variables were when last relinearised (metres off), so the online graph makes the choice itself,
at the current estimate, and swaps a step's motion factor (removes it and adds it again) when the
choice changes. :class:`ManoeuvreSearch` owns every piece of that state: the alarm, the tries, their
probation and the keep-or-drop decision; the online graph only carries out the swaps it returns.

* *alarm*: each UAV's normalised innovation squared (NIS) divided by its own recent level
  (:meth:`ManoeuvreSearch.scaled_nis`), the largest over the rows without an NLOS bias, above
  ``manoeuvre_nis_threshold`` (and, above ``manoeuvre_outlier_nis``, again at the next epoch:
  a gross outlier looks like a manoeuvre seen by one row for one epoch; unless two rows or more are
  above it at once, which no one gross outlier makes);
* *try*: the step into the first alarm takes the manoeuvre component. At the first bias-free rows
  after ``manoeuvre_blind_epochs`` without any, a jump inside the blind stretch would have gone
  unseen: its steps (and the one into the last quiet epoch) are tried as a group whatever the NIS,
  at most ``manoeuvre_search_steps``; an alarm that goes on past the probation of what it tried
  (those steps decided, the data still unexplained) is searched again from the epoch after them;
* *keep or drop*: once a tried step is ``manoeuvre_probation_s`` old, it keeps the manoeuvre
  component max-mixture prefers at the current estimate (``0.5 |r|^2 + cost`` lowest: the jump, or the
  turn whose velocity change scales with the speed), or returns to the steady one; of a group, only the
  likeliest step stays a candidate. A step is tried with the jump: the turn, much wider, is taken when the
  estimate after the probation prefers it (a corner: the jump cannot explain the step).

The settings are :class:`~sdftrack.scenario.schema.GraphSpec`'s (``manoeuvre_*``, ``nis_level_s``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sdftrack.estimate.graph.motion_factors import (
    MotionComponent,
    component_costs,
    manoeuvre_components,
    turn_sigma_mps,
)
from sdftrack.scenario.schema import GraphSpec


@dataclass
class MotionStep:
    """One live motion step, into epoch ``index``.

    Attributes
    ----------
    time_s : float
        Time of the epoch the step leads into [s].
    dt_s : float
        Length of the step [s].
    component : int
        Its factor's component: 0 steady (CV), 1 the stop-and-go jump, 2 the turn.
    """

    time_s: float
    dt_s: float
    component: int

    @property
    def manoeuvre(self) -> bool:
        """Whether its factor is a manoeuvre component (else the steady CV one)."""
        return self.component > 0


@dataclass(frozen=True)
class ManoeuvreDecision:
    """What the online graph is to do at one epoch.

    Attributes
    ----------
    swaps : list of (int, int)
        Steps (by the index of the epoch they lead into) whose factor is to be replaced, and the new one's
        component (0 steady, 1 jump, 2 turn; :attr:`MotionStep.component`); in this order.
    current : int
        The component of the new epoch's own step (0: steady).
    """

    swaps: list[tuple[int, int]]
    current: int


class ManoeuvreSearch:
    """The alarm / try / probation / keep state of the online stop-and-go model (module docstring).

    Parameters
    ----------
    spec : GraphSpec
        The stop-and-go model (``manoeuvre_rate_per_s``, ``manoeuvre_velocity_sigma_mps``) and the search's
        settings (``manoeuvre_nis_threshold``, ``manoeuvre_outlier_nis``, ``manoeuvre_probation_s``,
        ``manoeuvre_blind_epochs``, ``manoeuvre_search_steps``, ``nis_level_s``).
    accel_sigma : float
        CV process noise [m/s^1.5].
    interval_s : float
        Nominal DFS interval [s] (the step of the running NIS levels).
    """

    def __init__(self, spec: GraphSpec, accel_sigma: float, interval_s: float) -> None:
        self.spec = spec
        self.accel_sigma = accel_sigma
        self.interval_s = interval_s
        #: The live steps by the index of the epoch they lead into, in the order they arrived.
        self.steps: dict[int, MotionStep] = {}
        #: Times [s] of the epochs whose step into them was tried as a manoeuvre (kept or not).
        self.tried_times_s: list[float] = []
        self._alarm_record: int | None = None
        self._quiet_record = -1
        self._alarm_tried = False
        self._blind_epochs = 0
        self._nis_level: dict[str, float] = {}
        self._group: list[int] = []
        # Bias-free rows of the last scaled_nis call above manoeuvre_outlier_nis: a gross outlier is one row's.
        self._rows_above_outlier = 0
        # The latest step tried (its epoch index) and when the try was made [s].
        self._last_tried_index, self._last_tried_s = -1, -np.inf
        #: The component a step is tried with: the stop-and-go jump (a turn is taken only once the estimate prefers it).
        self.try_component = 1

    @property
    def alarm_epoch(self) -> int | None:
        """First epoch of the current run of alarms (None when the last epoch did not alarm)."""
        return self._alarm_record

    @property
    def pending_group(self) -> tuple[int, ...]:
        """Steps tried together after a blind stretch and not decided yet (by the epoch they lead into)."""
        return tuple(self._group)

    def scaled_nis(self, uav: NDArray[np.str_], nis: NDArray[np.float64], clipped: NDArray[np.float64]) -> float:
        """The largest NIS of the rows, each divided by its UAV's running level; the levels then move on [-].

        An OLOS UAV sensed LOS (true std 0.8 Hz against the 0.4 Hz assumed) sits at about 4 and raised most
        false alarms before the scaling.

        Parameters
        ----------
        uav : ndarray (m,) of str
            UAV of each bias-free row.
        nis, clipped : ndarray (m,)
            Its NIS, and the NIS clipped as it enters the level [-].
        """
        scaled = 0.0
        above = 0
        level_weight = self.interval_s / self.spec.nis_level_s
        for name, value, bounded in zip(uav, nis, clipped, strict=True):
            level = self._nis_level.get(name, 1.0)
            row = float(value) / max(level, 1.0)
            scaled = max(scaled, row)
            above += row > self.spec.manoeuvre_outlier_nis
            self._nis_level[name] = (1 - level_weight) * level + level_weight * float(bounded)
        self._rows_above_outlier = above
        return scaled

    def jump_sigma_mps(self, component: int, previous_state: NDArray[np.float64]) -> float:
        """Std per axis of the velocity change of ``component`` for a step from ``previous_state`` [m/s] (0: steady)."""
        spec = self.spec
        if component == 0:
            return 0.0
        if component == 1:
            return spec.manoeuvre_velocity_sigma_mps
        speed = float(np.hypot(previous_state[2], previous_state[3]))
        return turn_sigma_mps(spec.manoeuvre_velocity_sigma_mps, spec.manoeuvre_turn_speed_ratio, speed)

    def components(self, dt_s: float, previous_state: NDArray[np.float64]) -> tuple[MotionComponent, ...]:
        """The mixture's components for a step of ``dt_s`` from ``previous_state`` (the turn's std from its speed)."""
        spec = self.spec
        turn = self.jump_sigma_mps(2, previous_state) if spec.manoeuvre_turn_rate_per_s > 0 else 0.0
        return manoeuvre_components(
            round(dt_s, 9), self.accel_sigma, spec.manoeuvre_rate_per_s, spec.manoeuvre_velocity_sigma_mps,
            spec.manoeuvre_turn_rate_per_s, turn,
        )  # fmt: skip

    def costs(self, index: int, state_of: Callable[[int], NDArray[np.float64]]) -> list[float]:
        """``0.5 |r|^2 + cost`` of each component for the step into epoch ``index`` at the states ``state_of``."""
        previous = state_of(index - 1)
        costs, _ = component_costs(self.components(self.steps[index].dt_s, previous), previous, state_of(index))
        return costs

    def advantage(self, index: int, state_of: Callable[[int], NDArray[np.float64]]) -> float:
        """How much lower the likeliest manoeuvre component's cost is than the steady one's for the step into
        epoch ``index`` at the states ``state_of(epoch)`` (``0.5 |r|^2 + cost`` of each) [-]."""
        costs = self.costs(index, state_of)
        return costs[0] - min(costs[1:])

    def decide(
        self,
        index: int,
        time_s: float,
        largest_nis: float,
        seen: bool,
        live_after_s: float,
        state_of: Callable[[int], NDArray[np.float64]],
    ) -> ManoeuvreDecision:
        """Decide the steps to swap at the new epoch ``index`` (module docstring), and update the state.

        Parameters
        ----------
        index : int
            The new epoch.
        time_s : float
            Its time [s].
        largest_nis : float
            Largest scaled NIS of its bias-free rows (:meth:`scaled_nis`; 0 if none) [-].
        seen : bool
            Whether it has any row without an NLOS bias.
        live_after_s : float
            Steps into epochs at or before this time are being marginalised and left alone [s].
        state_of : callable
            The current state estimate of an epoch, ``[x, y, vx, vy]``.
        """
        changes = self._keep_or_drop(time_s, live_after_s, state_of)
        tries, current = self._try(index, time_s, largest_nis, seen, live_after_s)
        swaps = changes + [(step_index, self.try_component) for step_index in tries]
        # The swaps take effect now: both phases chose from the components before them.
        for step_index, component in swaps:
            self.steps[step_index].component = component
        return ManoeuvreDecision(swaps, self.try_component if current else 0)

    def _keep_or_drop(
        self, time_s: float, live_after_s: float, state_of: Callable[[int], NDArray[np.float64]]
    ) -> list[tuple[int, int]]:
        """The tried steps past their probation whose component max-mixture no longer prefers, with the one it
        prefers (0: drop to steady)."""
        steps = self.steps
        decide_before_s = time_s - self.spec.manoeuvre_probation_s
        live = {
            i for i, step in steps.items()
            if step.manoeuvre and live_after_s < step.time_s <= decide_before_s
        }  # fmt: skip
        costs = {i: self.costs(i, state_of) for i in live}
        advantage = {i: c[0] - min(c[1:]) for i, c in costs.items()}
        # A group is decided at once, when its last step has had its probation.
        group = [i for i in self._group if i in steps and steps[i].time_s > live_after_s]
        best = None
        if group and all(i in live for i in group):
            best, self._group = max(group, key=advantage.get), []
        changes = []
        for step_index in sorted(live):
            if step_index in self._group:
                continue
            if (step_index in group and step_index != best) or advantage[step_index] <= 0:
                changes.append((step_index, 0))
                continue
            preferred = 1 + int(np.argmin(costs[step_index][1:]))
            if preferred != steps[step_index].component:
                changes.append((step_index, preferred))
        return changes

    def _try(
        self, index: int, time_s: float, largest_nis: float, seen: bool, live_after_s: float
    ) -> tuple[list[int], bool]:
        """Update the alarm; the earlier steps to try as manoeuvres now, and whether the new one is tried."""
        spec, steps = self.spec, self.steps
        alarm = largest_nis > spec.manoeuvre_nis_threshold
        if alarm and self._alarm_tried and time_s - self._last_tried_s > spec.manoeuvre_probation_s:
            # The alarm outlasted the probation of what it tried: those steps have been decided and
            # did not explain the data, so a later manoeuvre is searched from the epoch after them.
            self._alarm_tried, self._alarm_record = False, None
            self._quiet_record = max(self._quiet_record, self._last_tried_index)
        blind_end = seen and self._blind_epochs >= spec.manoeuvre_blind_epochs
        self._blind_epochs = 0 if seen else self._blind_epochs + 1
        first = (index if self._alarm_record is None else self._alarm_record) if alarm or blind_end else None
        tries: list[int] = []
        current = False
        # A gross outlier looks like a manoeuvre seen by one row for one epoch: only a repeat counts then.
        # Two rows or more that far off at once are no one gross outlier: all UAVs see a manoeuvre.
        several = self._rows_above_outlier >= 2
        needed = 1 if largest_nis <= spec.manoeuvre_outlier_nis or blind_end or several else 2
        if first is not None and not self._alarm_tried and index - first + 1 >= needed:
            self._alarm_tried = True
            # The jump happened after the last epoch whose bias-free rows were quiet: with such rows
            # all along that is the step into the first alarm; after a blind stretch, any step in it or
            # the step into the quiet epoch (one epoch barely shows a jump).
            start = self._quiet_record + (0 if blind_end else 1)
            onset = [
                i for i in range(max(start, first - spec.manoeuvre_search_steps), first + 1)
                if i == index or (i in steps and not steps[i].manoeuvre and steps[i].time_s > live_after_s)
            ]  # fmt: skip
            for step_index in onset:
                if step_index == index:
                    current = True
                    self.tried_times_s.append(time_s)
                else:
                    tries.append(step_index)
                    self.tried_times_s.append(steps[step_index].time_s)
            self._group = onset if len(onset) > 1 else []
            self._last_tried_index, self._last_tried_s = max(onset), time_s
        # The first epoch of the current run of alarms, and the last quiet one.
        self._alarm_record = first
        self._alarm_tried = self._alarm_tried and first is not None
        if largest_nis > 0 and not alarm:
            self._quiet_record = index
        return tries, current

    def add_step(self, index: int, time_s: float, dt_s: float, component: int) -> None:
        """Record the new step into epoch ``index`` (``time_s`` [s], ``dt_s`` [s]) and its component (0 steady)."""
        self.steps[index] = MotionStep(time_s, dt_s, int(component))

    def forget_before(self, index: int) -> None:
        """Drop the steps into epochs before ``index`` (marginalised)."""
        for old in [i for i in self.steps if i < index]:
            del self.steps[old]
