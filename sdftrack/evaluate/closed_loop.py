"""Closed-loop runs: the simulation stepped epoch by epoch, the UAVs steered from the fused estimate.

Each epoch: the UAVs' trajectories are flown up to the end of the DFS interval, the
propagation states and the measurements of the epoch are drawn, the estimation
:class:`~sdftrack.estimate.pipeline.Pipeline` takes them, and the fused estimate (``graph``
when run and available, else ``weighted``; ``guidance.steering_method``) steers the UAVs for
what follows: from the end of the interval, each UAV turns towards the heading of
:func:`sdftrack.simulate.guidance.guidance_command` at its turn-rate limit. Until guidance
engages (``guidance.start_s`` passed and an estimate within ``guidance.engage_position_std_m``)
the UAVs fly their scenario paths.

Simulation only: the results are the open-loop objects (:class:`~sdftrack.simulate.run.Simulation`,
:class:`~sdftrack.estimate.pipeline.TrackingResult`), and the runner
(:func:`sdftrack.evaluate.runner.evaluate_many`) runs a scenario whose ``guidance.enabled`` is set
through :func:`simulate_closed_loop`, so scoring, the run store, resuming, retries, files and
figures are those of the open loop.

Random streams are those of :func:`sdftrack.simulate.run.simulate` (same spawning from the run
seed, same draws): with the measurement model ``error``, a run in which guidance never engages
(``enabled: false``) reproduces the open-loop run exactly, and the closed loop differs from it
only through the UAVs' paths. The error model is therefore measured one epoch at a time
(:meth:`ErrorModelSource.run <sdftrack.simulate.measurement.ErrorModelSource.run>`: the same
noise, NLOS bias, outlier and power draws as the whole run at once); any other source
(``signal``) is called with one-epoch arrays and a stream spawned per epoch (statistically the
same, not draw for draw).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from sdftrack.doppler import doppler_shift_hz
from sdftrack.estimate.pipeline import Pipeline, SensedRecord, TrackingResult, validate_methods
from sdftrack.evaluate.scoring import tracking_context
from sdftrack.methods import GRAPH, SMOOTHER, WEIGHTED
from sdftrack.scenario.guidance_schema import GuidanceSpec
from sdftrack.scenario.schema import Scenario
from sdftrack.simulate.guidance import bearing_rad, fly_toward, guidance_command, worst_position_std_m
from sdftrack.simulate.measurement import ErrorModelSource, SourceOutput, UavKinematics
from sdftrack.simulate.propagation import markov_states, scheduled_states
from sdftrack.simulate.run import Geometry, Simulation, carrier_offset_hz, measurement_source, run_seed
from sdftrack.simulate.trajectory import GRID_STEP_S, SampledTrajectory
from sdftrack.types import Estimate, MeasurementSet, Track, Truth

# --- measurements one epoch at a time ----------------------------------------------------------


class _SourceEpochs:
    """Any other measurement source called with one-epoch arrays, one spawned stream per epoch."""

    def __init__(self, source, n_epochs: int, rng: np.random.Generator) -> None:
        self._source = source
        self._rngs = rng.spawn(n_epochs)
        self._next_epoch = 0

    def measure(self, kinematics: UavKinematics) -> SourceOutput:
        """DFS and power of the next epoch (``kinematics`` holds that one epoch)."""
        rng = self._rngs[self._next_epoch]
        self._next_epoch += 1
        return self._source.measure(kinematics, rng)


# --- the UAVs' flight -------------------------------------------------------------------------------


class _Flight:
    """The UAVs' trajectories on the trajectory grid, flown forward as the heading commands come in.

    Starts as the scenario paths; from the grid index where a UAV gets its first command, its
    path is overwritten by :func:`~sdftrack.simulate.guidance.fly_toward` flights.
    """

    def __init__(self, geometry: Geometry, turn_rate_deg_s: float | None) -> None:
        first = geometry.uav_trajectories[geometry.uavs[0].id]
        self.time_s = first.time_s
        self.position_m = np.stack([geometry.uav_trajectories[u.id].position_m for u in geometry.uavs]).copy()
        self.velocity_mps = np.stack([geometry.uav_trajectories[u.id].velocity_mps for u in geometry.uavs]).copy()
        self.heading_rad = np.arctan2(self.velocity_mps[..., 0], self.velocity_mps[..., 1])
        self.speed_mps = np.array([u.speed_mps for u in geometry.uavs], float)
        rates_deg_s = [turn_rate_deg_s or u.turn_rate_deg_s for u in geometry.uavs]
        self.turn_rate_rad_s = np.radians(np.array(rates_deg_s, float))
        self.command_rad = np.full(len(geometry.uavs), np.nan)  # NaN: still on the scenario path
        self.flown_index = 0  # the grid is final up to and including this index

    @property
    def last_index(self) -> int:
        return len(self.time_s) - 1

    def index_at(self, time_s: float) -> int:
        """First grid index at or after ``time_s``, within the grid."""
        return int(min(np.ceil(time_s / GRID_STEP_S - 1e-9), self.last_index))

    def fly_to(self, index: int) -> None:
        """Make the trajectories final up to grid ``index``: the commanded UAVs fly their commands."""
        steps = index - self.flown_index
        if steps <= 0:
            return
        start = self.flown_index
        for u in np.flatnonzero(np.isfinite(self.command_rad)):
            heading, xy = fly_toward(
                self.position_m[u, start, :2],
                self.heading_rad[u, start],
                self.command_rad[u],
                self.speed_mps[u],
                self.turn_rate_rad_s[u],
                steps,
                GRID_STEP_S,
            )
            span = slice(start, index + 1)
            self.heading_rad[u, span] = heading
            self.position_m[u, span, :2] = xy
            self.velocity_mps[u, span, 0] = self.speed_mps[u] * np.sin(heading)
            self.velocity_mps[u, span, 1] = self.speed_mps[u] * np.cos(heading)
            self.velocity_mps[u, span, 2] = 0.0
        self.flown_index = index

    def trajectory(self, u: int) -> SampledTrajectory:
        """UAV ``u``'s trajectory (final up to :attr:`flown_index`; the arrays are shared, not copied)."""
        return SampledTrajectory(self.time_s, self.position_m[u], self.velocity_mps[u])


# --- steering ---------------------------------------------------------------------------------------


def steering_methods(spec: GuidanceSpec, methods: Sequence[str]) -> tuple[str, ...]:
    """Fused methods the UAVs steer by, in order of preference (the first with an estimate is used)."""
    if spec.steering_method != "auto":
        return (spec.steering_method,)
    return (GRAPH, WEIGHTED) if (GRAPH in methods or SMOOTHER in methods) else (WEIGHTED,)


class _Steering:
    """When to engage, which estimate to trust, and the commands of every UAV."""

    def __init__(self, spec: GuidanceSpec, flight: _Flight, preference: tuple[str, ...]) -> None:
        self._spec, self._flight, self._preference = spec, flight, preference
        self.engaged_s: float | None = None
        self._accepted: Estimate | None = None
        self._next_update_s = -np.inf

    def _trusted(self, estimates: dict[str, Estimate]) -> Estimate | None:
        for name in self._preference:
            estimate = estimates.get(name)
            if estimate is not None and np.all(np.isfinite(estimate.position_m)):
                std = worst_position_std_m(estimate.covariance)
                return estimate if std <= self._spec.engage_position_std_m else None
        return None

    def update(self, time_s: float, index: int, estimates: dict[str, Estimate]) -> None:
        """Take this epoch's estimates; at update times command every UAV from grid ``index`` on."""
        spec = self._spec
        if not spec.enabled:
            return
        trusted = self._trusted(estimates)
        if trusted is not None:
            self._accepted = trusted
        if self._accepted is None or time_s < spec.start_s - 1e-9:
            return
        if self.engaged_s is None:
            self.engaged_s = time_s
            self._next_update_s = time_s
        if time_s < self._next_update_s - 1e-9:
            return
        while self._next_update_s <= time_s + 1e-9:
            self._next_update_s += spec.update_interval_s
        flight = self._flight
        estimate_xy = self._accepted.position_m
        positions = flight.position_m[:, index, :2]
        bearings = np.array([bearing_rad(p, estimate_xy) for p in positions])
        for u in range(len(positions)):
            command = guidance_command(
                positions[u],
                estimate_xy,
                self._accepted.covariance,
                np.delete(bearings, u),
                spec,
                turn_radius_m=float(flight.speed_mps[u] / flight.turn_rate_rad_s[u]),
            )
            flight.command_rad[u] = command.heading_rad


# --- one run ------------------------------------------------------------------------------------------


def _propagation_schedule(geometry: Geometry, rngs: list[np.random.Generator]) -> NDArray[np.int64] | None:
    """States (U, K) of the models that do not depend on the geometry; None for ``city``."""
    scenario = geometry.scenario
    if scenario.propagation.model == "schedule":
        return np.array([scheduled_states(uav, geometry.time_s) for uav in geometry.uavs])
    if scenario.propagation.model == "markov":
        return np.array([markov_states(scenario.propagation.markov, geometry.time_s, rng) for rng in rngs])
    return None


def simulate_closed_loop(
    scenario: Scenario,
    run: int = 0,
    methods: str | Sequence[str] = "weighted",
    geometry: Geometry | None = None,
) -> tuple[Simulation, TrackingResult]:
    """Simulate and track Monte Carlo run ``run`` with the UAVs steered by ``scenario.guidance``.

    Parameters
    ----------
    scenario : Scenario
    run : int
        Run index; its random streams are spawned from ``scenario.seed`` as in
        :func:`~sdftrack.simulate.run.simulate`.
    methods : str or sequence of str
        Methods to run (validated names or ``all``); the steering method is run as well.
    geometry : Geometry, optional
        Precomputed scenario paths and city (saves time over many runs).

    Returns
    -------
    simulation : Simulation
        Truth (the flown paths), measurements and true states, as the open loop reports them.
    tracking : TrackingResult
        Tracks of the requested methods only.
    """
    geometry = geometry or Geometry(scenario)
    requested = validate_methods(methods)
    preference = steering_methods(scenario.guidance, requested)
    pipeline = Pipeline(tracking_context(scenario), tuple(dict.fromkeys((*requested, *preference))))
    uav_ids = np.array([u.id for u in geometry.uavs])
    n_uavs, time_s = len(uav_ids), geometry.time_s
    n_epochs = len(time_s)
    interval_s = scenario.measurement.interval_s

    # The random streams of `simulate`, spawned and drawn in the same order.
    rng_offset, rng_navigation, *uav_rngs = np.random.default_rng(run_seed(scenario, run)).spawn(2 + n_uavs)
    offset_hz = carrier_offset_hz(scenario, time_s, rng_offset)
    propagation_rngs, source_rngs = zip(*(rng.spawn(2) for rng in uav_rngs), strict=True)
    scheduled = _propagation_schedule(geometry, list(propagation_rngs))
    source = measurement_source(scenario)
    sources = [
        source.run(n_epochs, rng) if isinstance(source, ErrorModelSource) else _SourceEpochs(source, n_epochs, rng)
        for rng in source_rngs
    ]
    navigation = scenario.measurement.navigation
    navigation_noise = [
        (rng_navigation.standard_normal((n_epochs, 3)), rng_navigation.standard_normal((n_epochs, 3)))
        for _ in range(n_uavs)
    ]
    emitter_position, emitter_velocity = geometry.emitter.state_at(time_s)

    flight = _Flight(geometry, scenario.guidance.turn_rate_deg_s)
    steering = _Steering(scenario.guidance, flight, preference)
    row_order = np.argsort(uav_ids, kind="stable")  # rows in UAV-id order within an epoch, as `simulate` sorts
    collected: dict[str, list[Estimate]] = {}
    row_parts, true_doppler_parts, true_state_parts = [], [], []
    sensed_record = SensedRecord()
    states = np.zeros((n_uavs, n_epochs), dtype=np.int64)
    for k, now_s in enumerate(time_s):
        interval_end = flight.index_at(now_s + interval_s / 2)
        flight.fly_to(interval_end)
        epoch_time = time_s[k : k + 1]
        kinematics = [flight.trajectory(u).state_at(epoch_time) for u in range(n_uavs)]
        uav_position = np.concatenate([p for p, _ in kinematics])
        uav_velocity = np.concatenate([v for _, v in kinematics])
        emitter_p, emitter_v = emitter_position[k : k + 1], emitter_velocity[k : k + 1]
        if scheduled is not None:
            states[:, k] = scheduled[:, k]
        else:
            states[:, k] = geometry.city.propagation_states(
                np.repeat(emitter_p, n_uavs, axis=0), uav_position, scenario.carrier_hz
            )
        outputs = [
            sources[u].measure(
                UavKinematics(
                    time_s=epoch_time,
                    position_m=uav_position[u : u + 1],
                    velocity_mps=uav_velocity[u : u + 1],
                    emitter_position_m=emitter_p,
                    emitter_velocity_mps=emitter_v,
                    carrier_offset_hz=offset_hz[k : k + 1],
                    propagation=states[u, k : k + 1],
                    trajectory=flight.trajectory(u),
                    emitter_trajectory=geometry.emitter,
                ),
            )
            for u in range(n_uavs)
        ]
        rows = MeasurementSet(
            time_s=np.full(n_uavs, now_s),
            uav=uav_ids.copy(),
            position_m=uav_position
            + navigation.position_sigma_m * np.array([noise[0][k] for noise in navigation_noise]),
            velocity_mps=uav_velocity
            + navigation.velocity_sigma_mps * np.array([noise[1][k] for noise in navigation_noise]),
            doppler_hz=np.concatenate([o.doppler_hz for o in outputs]),
            power_dbm=np.concatenate([o.power_dbm for o in outputs]),
            doppler_sigma_hz=np.concatenate([o.doppler_sigma_hz for o in outputs]),
            propagation_cue=np.concatenate([o.propagation_cue for o in outputs]),
        ).take(row_order)
        estimates, sensed = pipeline.step(float(now_s), rows)
        for name, estimate in estimates.items():
            if name.split(":", 1)[0] in requested:
                collected.setdefault(name, []).append(estimate)
        row_parts.append(rows)
        sensed_record.add(float(now_s), rows, sensed, pipeline.rejudged)
        true_doppler_parts.append(
            doppler_shift_hz(
                np.repeat(emitter_p, n_uavs, axis=0),
                np.repeat(emitter_v, n_uavs, axis=0),
                uav_position,
                uav_velocity,
                scenario.carrier_hz,
                np.repeat(offset_hz[k : k + 1], n_uavs),
            )[row_order]
        )
        true_state_parts.append(states[row_order, k])
        # The DFS of this interval is in at its end: the new commands take effect from there.
        steering.update(float(now_s + interval_s / 2), interval_end, estimates)
    flight.fly_to(flight.last_index)

    tracks = {name: Track.from_estimates(name, items) for name, items in collected.items()}
    tracks.update({k: v for k, v in pipeline.finish().items() if k.split(":", 1)[0] in requested})
    measurements = MeasurementSet.concatenate(row_parts)
    sensed_state = sensed_record.states()
    uav_states = [flight.trajectory(u).state_at(time_s) for u in range(n_uavs)]
    truth = Truth(
        time_s,
        emitter_position,
        emitter_velocity,
        {str(uav_ids[u]): uav_states[u][0] for u in range(n_uavs)},
        {str(uav_ids[u]): uav_states[u][1] for u in range(n_uavs)},
        {str(uav_ids[u]): states[u] for u in range(n_uavs)},
        offset_hz,
    )
    simulation = Simulation(
        scenario,
        truth,
        measurements,
        np.concatenate(true_doppler_parts) if true_doppler_parts else np.zeros(0),
        np.concatenate(true_state_parts) if true_state_parts else np.zeros(0, dtype=np.int64),
    )
    return simulation, TrackingResult(tracks, measurements, sensed_state, pipeline.no_estimate(tracks, requested))
