"""Scenario field saying which half of a scenario suite a scenario belongs to (docs/suite.md)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from sdftrack.scenario.limits import StrictModel


class SuiteSpec(StrictModel):
    """Membership of a scenario suite (docs/suite.md): which half the scenario belongs to."""

    split: Literal["tune", "check"] = Field(
        description="`tune`: constants may be chosen on it, its `seed` below 100; `check`: only measured, its `seed` "
        "100 or above (docs/suite.md)."
    )


#: Seeds below this are for tuning; the check half of a suite runs from this seed up (docs/suite.md).
CHECK_SEED_START = 100
