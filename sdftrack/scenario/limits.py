"""The limits every scenario value is checked against, and the strict base of the schema's sections.

Values beyond these are refused when the scenario is read, with the field's path, so that a typo
(``runs: 1000000000000``, ``sigma_hz: 1e300``, ``duration_s: 0.001``) stops at once with a message
instead of exhausting memory, overflowing to inf, or failing after the work. docs/scenario.md
lists them (generated from this module).
"""

from __future__ import annotations

import typing
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationInfo, field_validator

#: Largest magnitude of any number in a scenario [-]. 1e12 m is 7 times the Sun's distance and
#: 1e12 Hz is above every radio band; its square and fourth power stay far below float overflow
#: (1.8e308), so no product of a few scenario values can reach inf.
MAX_MAGNITUDE = 1e12
#: Most Monte Carlo runs of one evaluation [-]: the task list and the run store (one file per run)
#: stay small; the paper's evaluations use 20-100.
MAX_RUNS = 100_000
#: Most DFS epochs of one flight, ``duration_s / measurement.interval_s`` [-]: 10^6 is 11.6 days of
#: 1 s epochs, far above the paper's 400.
MAX_EPOCHS = 1_000_000
#: Highest carrier frequency [Hz]: 300 GHz, the top of the radio spectrum (EHF band).
MAX_CARRIER_HZ = 300e9
#: Largest |altitude| of an emitter or a UAV above the ground plane [m]: 100 km, the edge of space.
MAX_ALTITUDE_M = 100_000.0
#: Largest white-acceleration density the trackers may assume [m/s^1.5]: 100 lets the velocity
#: change by 100 m/s within 1 s at 1 sigma, beyond any vehicle; the paper's is 0.5.
MAX_ACCEL_SIGMA = 100.0
#: Most complex samples per DFS interval of the signal-level simulation,
#: ``measurement.signal.sample_rate_hz * measurement.interval_s`` [-] (10^7 samples: 160 MB per UAV).
MAX_SAMPLES_PER_INTERVAL = 10_000_000


def check_magnitude(value: Any) -> None:
    """Raise ValueError if ``value`` (a number, or a list/tuple of them) exceeds :data:`MAX_MAGNITUDE`."""
    if isinstance(value, list | tuple):
        for item in value:
            try:
                check_magnitude(item)
            except ValueError:
                raise ValueError(f"each number must be at most {MAX_MAGNITUDE:g} in magnitude, got {item!r}") from None
    elif isinstance(value, float | int) and not isinstance(value, bool) and abs(value) > MAX_MAGNITUDE:
        # The caller's message adds the value as given.
        raise ValueError(f"must be at most {MAX_MAGNITUDE:g} in magnitude")


def _has_bool(value: Any) -> bool:
    if isinstance(value, bool):
        return True
    return isinstance(value, list | tuple) and any(_has_bool(item) for item in value)


def _takes_bool(annotation: Any) -> bool:
    return annotation is bool or any(_takes_bool(arg) for arg in typing.get_args(annotation))


class StrictModel(BaseModel):
    """A schema section: unknown fields, inf/NaN, true/false for a number and magnitudes above
    :data:`MAX_MAGNITUDE` (seeds excepted) are refused; sections are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def _no_bool_for_number(cls, value: Any, info: ValidationInfo) -> Any:
        # pydantic reads `true` as 1 for an int or float field: `runs: true` would mean one run.
        field = cls.model_fields.get(info.field_name or "")
        if field is not None and _has_bool(value) and not _takes_bool(field.annotation):
            raise ValueError("expected a number, not true/false")
        return value

    @field_validator("*", mode="after")
    @classmethod
    def _bounded(cls, value: Any, info: ValidationInfo) -> Any:
        # A seed is only a name for a random stream: any whole number >= 0 will do.
        if info.field_name != "seed":
            check_magnitude(value)
        return value
