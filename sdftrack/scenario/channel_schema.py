"""Scenario fields of the channel's less common effects: NLOS multipath spread and UAV outages.

Both are off by default (no multipath spread, every UAV reports throughout); they are used by
the regimes of the scenario suite (docs/suite.md) and simulated in :mod:`sdftrack.simulate`.
"""

from __future__ import annotations

from pydantic import Field, model_validator

from sdftrack.scenario.limits import StrictModel


class MultipathSpread(StrictModel):
    """NLOS DFS as the power-weighted mean Doppler of paths arriving from around the direct bearing.

    Each path k arrives at the UAV from the direct UAV-to-emitter direction turned about the
    vertical by an angle drawn from N(0, `azimuth_spread_deg`^2); its power is exponential
    (Rayleigh amplitude) with mean 1; the emitter's departure direction is the direct one. The
    reported NLOS DFS is sum(w_k f_k) / sum(w_k) with f_k = (f0/c)(v_uav . u_k - v_emitter . u),
    the white noise, bias and outliers of `measurement.nlos` added on top. No default of its
    own: a scenario that wants the spread states it.
    """

    paths: int = Field(ge=1, le=1000, description="Paths drawn per NLOS DFS interval [-].")
    azimuth_spread_deg: float = Field(
        gt=0, le=180, description="Std of the paths' azimuths of arrival about the direct bearing [deg]."
    )


class Outage(StrictModel):
    """A UAV that reports nothing for a while: a drop-out, or with `from_s` 0 a late joiner."""

    uav: str = Field(min_length=1, description="Id of the UAV (U1..Un for a fleet).")
    from_s: float = Field(0.0, ge=0, description="Start of the silence [s]; 0: the UAV joins late.")
    until_s: float = Field(gt=0, description="End of the silence: the UAV reports again from here [s].")

    @model_validator(mode="after")
    def _ordered(self) -> Outage:
        if self.until_s <= self.from_s:
            raise ValueError("`until_s` must be after `from_s`")
        return self
