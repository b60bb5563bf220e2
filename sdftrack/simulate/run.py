"""One simulated run: truth, propagation states and the measurements every UAV reports."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import doppler_shift_hz
from sdftrack.scenario.schema import UAV, Emitter, Route, Scenario, epoch_count
from sdftrack.simulate.measurement import ErrorModelSource, UavKinematics
from sdftrack.simulate.propagation import markov_states, scheduled_states
from sdftrack.simulate.trajectory import SampledTrajectory, emitter_trajectory, expand_fleet, uav_trajectory
from sdftrack.types import MeasurementSet, Truth


def scenario_uavs(scenario: Scenario) -> list[UAV]:
    """The scenario's UAVs as an explicit list (a fleet expanded)."""
    return list(scenario.uavs) if isinstance(scenario.uavs, list) else expand_fleet(scenario.uavs)


def epoch_times(scenario: Scenario) -> NDArray[np.float64]:
    """Centres of the DFS integration intervals over the flight [s]."""
    interval = scenario.measurement.interval_s
    return (np.arange(epoch_count(scenario.duration_s, interval)) + 0.5) * interval


class Geometry:
    """The deterministic part of a scenario: trajectories, computed once and shared by all runs."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.uavs = scenario_uavs(scenario)
        self.time_s = epoch_times(scenario)
        self.emitter = emitter_trajectory(emitter_of(scenario, self), scenario.duration_s)
        self.uav_trajectories: dict[str, SampledTrajectory] = {
            uav.id: uav_trajectory(uav, scenario.duration_s) for uav in self.uavs
        }

    @cached_property
    def city(self):
        from sdftrack.simulate.city import City

        return City.from_spec(self.scenario.city)


def emitter_route_of(scenario: Scenario, geometry: Geometry) -> Route | None:
    """The emitter's street route when ``city.route`` drives it (else None).

    Parameters
    ----------
    scenario : Scenario
    geometry : Geometry
        Its geometry; only its (cached) :attr:`Geometry.city` is used.

    Returns
    -------
    Route or None
        Waypoints along the street centre lines, the route's speed and its junction stops.
    """
    if scenario.city is None or scenario.city.route is None:
        return None
    return geometry.city.emitter_route(scenario.city.route)


def emitter_of(scenario: Scenario, geometry: Geometry) -> Emitter:
    """The scenario's emitter with its motion made explicit: a ``city.route`` becomes ``emitter.route``."""
    route = emitter_route_of(scenario, geometry)
    # model_copy skips the validator, which would (rightly) reject both a city route and an emitter route.
    return scenario.emitter if route is None else scenario.emitter.model_copy(update={"route": route})


@dataclass(frozen=True)
class Simulation:
    """Everything one run produced.

    Attributes
    ----------
    scenario : Scenario
    truth : Truth
        True emitter and UAV states on the epochs.
    measurements : MeasurementSet
        What the UAVs report, all UAVs, in time order.
    true_doppler_hz : ndarray (N,)
        Noise-free DFS for each measurement row [Hz].
    true_propagation : ndarray (N,)
        True propagation state for each measurement row.
    """

    scenario: Scenario
    truth: Truth
    measurements: MeasurementSet
    true_doppler_hz: NDArray[np.float64]
    true_propagation: NDArray[np.int64]


def run_seed(scenario: Scenario, run: int) -> np.random.SeedSequence:
    """Seed of Monte Carlo run ``run``: spawned from the scenario seed, so runs are independent of order."""
    return np.random.SeedSequence(scenario.seed).spawn(run + 1)[run]


def carrier_offset_hz(scenario: Scenario, time_s: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float64]:
    spec = scenario.emitter.carrier_offset
    offset = spec.offset_hz + spec.drift_hz_per_s * time_s
    if spec.random_walk_hz_per_sqrt_s > 0:
        steps = np.diff(np.concatenate([[0.0], time_s]))
        offset = offset + np.cumsum(spec.random_walk_hz_per_sqrt_s * np.sqrt(steps) * rng.standard_normal(len(time_s)))
    return offset


def _propagation(geometry: Geometry, uav: UAV, emitter_position_m, uav_position_m, rng) -> NDArray[np.int64]:
    scenario = geometry.scenario
    if scenario.propagation.model == "schedule":
        return scheduled_states(uav, geometry.time_s)
    if scenario.propagation.model == "markov":
        return markov_states(scenario.propagation.markov, geometry.time_s, rng)
    return geometry.city.propagation_states(emitter_position_m, uav_position_m, scenario.carrier_hz)


def measurement_source(scenario: Scenario):
    """The scenario's measurement source (error model or signal level)."""
    if scenario.measurement.model == "signal":
        from sdftrack.simulate.signal import SignalSource

        return SignalSource(scenario.measurement, scenario.carrier_hz)
    return ErrorModelSource(scenario.measurement, scenario.carrier_hz)


def reporting_mask(scenario: Scenario, uav_id: str, time_s: NDArray[np.float64]) -> NDArray[np.bool_]:
    """True where UAV ``uav_id`` reports: outside every one of its ``measurement.outages``."""
    reports = np.ones(len(time_s), dtype=bool)
    for outage in scenario.measurement.outages:
        if outage.uav == uav_id:
            reports &= ~((time_s >= outage.from_s) & (time_s < outage.until_s))
    return reports


def _without_outages(scenario: Scenario, parts, true_doppler, true_state):
    """Each UAV's rows with its outage windows left out (drawn first, so the other rows are unchanged)."""
    kept_parts, kept_doppler, kept_state = [], [], []
    for part, doppler, state in zip(parts, true_doppler, true_state, strict=True):
        mask = reporting_mask(scenario, str(part.uav[0]), part.time_s) if len(part.uav) else np.ones(0, bool)
        kept_parts.append(part.take(mask))
        kept_doppler.append(doppler[mask])
        kept_state.append(state[mask])
    return kept_parts, kept_doppler, kept_state


def simulate(scenario: Scenario, run: int = 0, geometry: Geometry | None = None) -> Simulation:
    """Simulate Monte Carlo run ``run`` of a scenario.

    Parameters
    ----------
    scenario : Scenario
    run : int
        Run index; its random streams are spawned from ``scenario.seed``.
    geometry : Geometry, optional
        Precomputed trajectories of this scenario (saves time over many runs).
    """
    geometry = geometry or Geometry(scenario)
    rng_offset, rng_navigation, *uav_rngs = np.random.default_rng(run_seed(scenario, run)).spawn(2 + len(geometry.uavs))
    time_s = geometry.time_s
    emitter_position, emitter_velocity = geometry.emitter.state_at(time_s)
    offset = carrier_offset_hz(scenario, time_s, rng_offset)
    source = measurement_source(scenario)
    navigation = scenario.measurement.navigation
    parts, true_doppler, true_state = [], [], []
    uav_position, uav_velocity, propagation = {}, {}, {}
    for uav, uav_rng in zip(geometry.uavs, uav_rngs, strict=True):
        rng_propagation, rng_source = uav_rng.spawn(2)
        position, velocity = geometry.uav_trajectories[uav.id].state_at(time_s)
        state = _propagation(geometry, uav, emitter_position, position, rng_propagation)
        kinematics = UavKinematics(
            time_s, position, velocity, emitter_position, emitter_velocity, offset, state,
            geometry.uav_trajectories[uav.id], geometry.emitter,
        )  # fmt: skip
        output = source.measure(kinematics, rng_source)
        n = len(time_s)
        parts.append(
            MeasurementSet(
                time_s=time_s.copy(),
                uav=np.full(n, uav.id),
                position_m=position + navigation.position_sigma_m * rng_navigation.standard_normal((n, 3)),
                velocity_mps=velocity + navigation.velocity_sigma_mps * rng_navigation.standard_normal((n, 3)),
                doppler_hz=output.doppler_hz,
                power_dbm=output.power_dbm,
                doppler_sigma_hz=output.doppler_sigma_hz,
                propagation_cue=output.propagation_cue,
            )
        )
        true_doppler.append(
            doppler_shift_hz(emitter_position, emitter_velocity, position, velocity, scenario.carrier_hz, offset)
        )
        true_state.append(state)
        uav_position[uav.id], uav_velocity[uav.id], propagation[uav.id] = position, velocity, state
    if scenario.measurement.outages:
        parts, true_doppler, true_state = _without_outages(scenario, parts, true_doppler, true_state)
    order = np.lexsort((np.concatenate([p.uav for p in parts]), np.concatenate([p.time_s for p in parts])))
    measurements = MeasurementSet.concatenate(parts).take(order)
    truth = Truth(time_s, emitter_position, emitter_velocity, uav_position, uav_velocity, propagation, offset)
    return Simulation(
        scenario, truth, measurements, np.concatenate(true_doppler)[order], np.concatenate(true_state)[order]
    )
