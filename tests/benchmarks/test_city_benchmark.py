"""Speed of the city ray test: 5 UAVs x 600 epochs (3000 rays) in a generated city of ~3000 buildings.

Run: ``/tmp/venv/bin/pytest tests/benchmarks/test_city_benchmark.py --benchmark-enable --benchmark-only``. The time is
measured, not asserted: a busy machine must not fail the suite.
"""

from __future__ import annotations

import numpy as np
import pytest

from sdftrack.scenario.city_schema import CitySpec
from sdftrack.simulate.city import City

pytestmark = pytest.mark.benchmark

CARRIER_HZ = 433e6
N_EPOCHS = 600
EPOCH_S = 1.0


def benchmark_city() -> City:
    """28 x 27 blocks of 2 x 2 buildings = 3024 buildings over ~2.8 km x 2.7 km."""
    grid = dict(
        blocks_x=28,
        blocks_y=27,
        block_size_m=80.0,
        street_width_m=20.0,
        height_mean_m=20.0,
        height_sigma_m=10.0,
        buildings_per_block=4,
        setback_m=2.0,
        seed=0,
    )
    return City.from_spec(CitySpec(grid=grid))


def emitter_positions(city: City) -> np.ndarray:
    """The emitter drives a street route at 8 m/s, one position per epoch, shape (600, 3) [m]."""
    route = city.street_route((350.0, 420.0), (2450.0, 2230.0))
    travelled_m = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(route.waypoints_m, axis=0), axis=1))])
    along_m = np.minimum(8.0 * EPOCH_S * np.arange(N_EPOCHS), travelled_m[-1])
    xy = np.stack([np.interp(along_m, travelled_m, route.waypoints_m[:, axis]) for axis in (0, 1)], axis=1)
    return np.c_[xy, np.full(N_EPOCHS, 1.5)]


def uav_positions() -> np.ndarray:
    """Five UAVs on circles round the city centre at 100-400 m, shape (5, 600, 3) [m]."""
    time_s = EPOCH_S * np.arange(N_EPOCHS)
    centre = np.array([1400.0, 1350.0])
    radius_m = np.array([600.0, 900.0, 1200.0, 1500.0, 1800.0])
    altitude_m = np.array([100.0, 175.0, 250.0, 325.0, 400.0])
    phase = radius_m[:, None] ** -1 * 30.0 * time_s + np.arange(5)[:, None] * 2 * np.pi / 5  # 30 m/s
    xy = centre + radius_m[:, None, None] * np.stack([np.cos(phase), np.sin(phase)], axis=-1)
    return np.concatenate([xy, np.broadcast_to(altitude_m[:, None, None], (5, N_EPOCHS, 1))], axis=-1)


def test_city_propagation_speed(benchmark):
    city = benchmark_city()
    assert 2900 <= len(city) <= 3100
    emitter = np.broadcast_to(emitter_positions(city), (5, N_EPOCHS, 3)).reshape(-1, 3)
    uav = uav_positions().reshape(-1, 3)
    states = benchmark(city.propagation_states, emitter, uav, CARRIER_HZ)
    assert states.shape == (5 * N_EPOCHS,)
    shares = np.bincount(states, minlength=3) / len(states)
    benchmark.extra_info["los_olos_nlos_share"] = shares.round(3).tolist()
    assert shares[0] > 0 and shares[2] > 0  # a real mix, not a degenerate case
    # Speed is measured and reported by pytest-benchmark (target: well under 2 s), never asserted.
