"""Scenario field saying which half of a scenario suite a scenario belongs to (docs/suite.md)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class SuiteSpec(BaseModel):
    """Membership of a scenario suite (docs/suite.md): which half the scenario belongs to."""

    # Same config as `schema.Strict` (not imported from there: schema imports this module).
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    split: Literal["tune", "check"] = Field(
        description="`tune`: constants may be chosen on it, its `seed` below 100; `check`: only measured, its `seed` "
        "100 or above (docs/suite.md)."
    )


#: Seeds below this are for tuning; the check half of a suite runs from this seed up (docs/suite.md).
CHECK_SEED_START = 100
