"""Shared fixtures: small, fast, fixed-seed scenarios built like ``scenarios/paper.yaml``."""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from sdftrack.scenario.load import scenario_from_dict
from sdftrack.scenario.schema import Scenario

#: Three UAVs launched from the origin, each flying two legs with one turn (paper.yaml style).
_UAVS: list[dict[str, Any]] = [
    {
        "id": "U1",
        "start_m": [0, 0],
        "altitude_m": 300,
        "speed_mps": 25,
        "legs": [{"heading_deg": 20, "duration_s": 50}, {"heading_deg": 110, "duration_s": 50}],
        "schedule": [{"state": "LOS", "until_s": 60}, {"state": "NLOS", "until_s": 100}],
    },
    {
        "id": "U2",
        "start_m": [0, 0],
        "altitude_m": 300,
        "speed_mps": 25,
        "legs": [{"heading_deg": 60, "duration_s": 45}, {"heading_deg": -30, "duration_s": 55}],
        "schedule": [{"state": "NLOS", "until_s": 40}, {"state": "LOS", "until_s": 100}],
    },
    {
        "id": "U3",
        "start_m": [0, 0],
        "altitude_m": 300,
        "speed_mps": 25,
        "legs": [{"heading_deg": 0, "duration_s": 55}, {"heading_deg": 90, "duration_s": 45}],
        "schedule": [
            {"state": "OLOS", "until_s": 30},
            {"state": "LOS", "until_s": 70},
            {"state": "NLOS", "until_s": 100},
        ],
    },
]

_BASE: dict[str, Any] = {
    "name": "small",
    "seed": 7,
    "runs": 2,
    "carrier_hz": 900.0e6,
    "duration_s": 100,
    "emitter": {"altitude_m": 1.5, "position_m": [1400, 1700]},
    "uavs": _UAVS,
    "propagation": {"model": "schedule"},
    "measurement": {
        "model": "error",
        "interval_s": 1.0,
        "los": {"sigma_hz": 0.3},
        "olos": {"sigma_hz": 0.8},
        "nlos": {
            "sigma_hz": 3.0,
            "bias_sigma_hz": 4.0,
            "bias_correlation_s": 30,
            "outlier_probability": 0.05,
            "outlier_sigma_hz": 20,
        },
        "power": {
            "transmit_power_dbm": 37,
            "olos_excess_loss_db": 6,
            "nlos_excess_loss_db": 25,
            "shadowing_sigma_db": 2,
            "noise_floor_dbm": -130,
        },
        "navigation": {"position_sigma_m": 2.0, "velocity_sigma_mps": 0.05},
    },
    "estimation": {"motion": "cv", "accel_sigma": 0.5},
}

#: A vehicle driving a short street route with one stop (replaces the stationary emitter).
MOVING_EMITTER: dict[str, Any] = {
    "altitude_m": 1.5,
    "route": {
        "waypoints_m": [[1200, 1500], [1200, 1900], [1600, 1900]],
        "speed_mps": 8.0,
        "pauses": [{"at_waypoint": 1, "duration_s": 20}],
    },
}


def make_small_scenario_dict(moving: bool = False) -> dict[str, Any]:
    """A fresh (deep-copied) small scenario: 3 UAVs, 100 s, stationary or moving emitter, schedules."""
    data = copy.deepcopy(_BASE)
    if moving:
        data["emitter"] = copy.deepcopy(MOVING_EMITTER)
    return data


@pytest.fixture(scope="session")
def scenario_dict_factory() -> Callable[..., dict[str, Any]]:
    """``factory(moving=False)``: a fresh small scenario mapping (for module-scoped fixtures)."""
    return make_small_scenario_dict


@pytest.fixture
def small_scenario_dict() -> dict[str, Any]:
    """The small scenario as a plain mapping (stationary emitter); tests may modify it freely."""
    return make_small_scenario_dict()


@pytest.fixture
def small_moving_scenario_dict() -> dict[str, Any]:
    """The small scenario with an emitter driving a route with one stop."""
    return make_small_scenario_dict(moving=True)


@pytest.fixture
def small_scenario(small_scenario_dict) -> Scenario:
    """The small scenario, validated."""
    return scenario_from_dict(small_scenario_dict)


@pytest.fixture
def small_moving_scenario(small_moving_scenario_dict) -> Scenario:
    """The small scenario with the moving emitter, validated."""
    return scenario_from_dict(small_moving_scenario_dict)


def _write_yaml(directory: Path, data: Any, name: str = "scenario.yaml") -> Path:
    path = Path(directory) / name
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


@pytest.fixture
def write_yaml() -> Callable[..., Path]:
    """``write_yaml(tmp_path, data, name="scenario.yaml") -> path``: dump a mapping as a YAML file."""
    return _write_yaml
