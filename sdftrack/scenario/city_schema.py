"""Scenario fields of the city model (propagation model `city`).

A city is a set of flat-roofed buildings (vertical prisms over a footprint
polygon, standing on the ground plane z = 0), given either explicitly or as a
generated Manhattan grid. The propagation state of each emitter-UAV ray is
decided from this geometry (rule: ``docs/city.md``); the carrier that sets the
Fresnel radius is the scenario's ``carrier_hz``, not a city field.
"""

from __future__ import annotations

from typing import Annotated

import shapely
from pydantic import Field, model_validator

from sdftrack.scenario.limits import StrictModel

XY = Annotated[tuple[float, float], Field(description="(x, y) [m]")]


class _CityModel(StrictModel):
    """A section of the city model (the schema's strict base)."""


def lot_grid(buildings_per_block: int) -> tuple[int, int]:
    """Lots of a block as ``(nx, ny)``: ``nx * ny == buildings_per_block``, ``nx >= ny``, as square as possible."""
    ny = max(d for d in range(1, int(buildings_per_block**0.5) + 1) if buildings_per_block % d == 0)
    return buildings_per_block // ny, ny


class BuildingSpec(_CityModel):
    """One building: a flat-roofed vertical prism over a footprint polygon."""

    footprint_m: list[XY] = Field(
        min_length=3,
        description="Footprint polygon as (x, y) vertices [m], in order (either winding), without repeating the first.",
    )
    height_m: float = Field(gt=0, description="Roof height above the ground plane z = 0 [m].")

    @model_validator(mode="after")
    def _valid_footprint(self) -> BuildingSpec:
        polygon = shapely.Polygon(self.footprint_m)
        if not polygon.is_valid or polygon.area <= 0:
            raise ValueError("`footprint_m` must be a simple polygon with a positive area (no self-intersection)")
        return self


class GridCitySpec(_CityModel):
    """A generated Manhattan grid: square blocks between streets of one width; streets also ring the city."""

    origin_m: XY = Field(
        (0.0, 0.0),
        description="South-west street junction (x, y) [m]: where the westmost and southmost street centre lines meet.",
    )
    blocks_x: int = Field(ge=1, le=500, description="Number of blocks from west to east [-].")
    blocks_y: int = Field(ge=1, le=500, description="Number of blocks from south to north [-].")
    block_size_m: float = Field(gt=0, description="Side of a square block, kerb to kerb [m].")
    street_width_m: float = Field(gt=0, description="Width of every street, kerb to kerb [m].")
    height_mean_m: float = Field(gt=0, description="Mean building height [m].")
    height_sigma_m: float = Field(
        ge=0,
        description="Standard deviation of the building heights [m]; heights are lognormal with this mean and "
        "standard deviation (of the height itself, not of its log); 0 = every building `height_mean_m` tall.",
    )
    buildings_per_block: int = Field(
        4,
        ge=1,
        le=64,
        description="Buildings per block [-]: the block is cut into nx x ny equal lots (nx * ny = this, nx >= ny, "
        "as square as possible, nx along x), one footprint per lot.",
    )
    setback_m: float = Field(
        2.0,
        ge=0,
        description="Gap between each footprint and its lot boundary [m]: walls stand this far back from the kerb "
        "and twice this apart inside a block.",
    )
    seed: int = Field(0, ge=0, description="Seed of the random building heights [-].")

    @model_validator(mode="after")
    def _lots_fit(self) -> GridCitySpec:
        nx, ny = lot_grid(self.buildings_per_block)
        if self.block_size_m / nx <= 2 * self.setback_m or self.block_size_m / ny <= 2 * self.setback_m:
            raise ValueError("`setback_m` leaves no footprint: block_size_m / lots per side must exceed 2 * setback_m")
        return self


class StreetRouteSpec(_CityModel):
    """An emitter route along the street network of a grid city, between two points."""

    start_m: XY = Field(description="Requested start (x, y) [m]; snapped to the nearest street centre-line point.")
    end_m: XY = Field(description="Requested end (x, y) [m]; snapped to the nearest street centre-line point.")
    speed_mps: float = Field(gt=0, description="Driving speed along the route [m/s].")
    stop_at_junctions_s: float = Field(
        0.0, ge=0, description="Stop at every street junction passed on the way for this long [s]; 0 = no stops."
    )
    turn_penalty_m: float = Field(
        1.0,
        ge=0,
        description="Extra length charged per turn when choosing the route [m]; a small value picks, among the "
        "shortest routes, the one with the fewest turns.",
    )


class CitySpec(_CityModel):
    """Building geometry for propagation model `city`: explicit `buildings` or a generated `grid`."""

    buildings: list[BuildingSpec] | None = Field(
        None, description="Explicit buildings; give this or `grid`. Street routing needs a `grid`."
    )
    grid: GridCitySpec | None = Field(None, description="Generated grid city; give this or `buildings`.")
    fresnel_fraction_olos: float = Field(
        0.6,
        ge=0,
        le=1,
        description="Required clearance as a fraction of the local first-Fresnel-zone radius [-]: a ray that "
        "passes no building but comes within this fraction of r1 = sqrt(lambda d1 d2 / d) of one (3D distance) "
        "is OLOS; 0.6 is the classic 60 % clearance rule, 0 turns the Fresnel test off.",
    )
    roof_margin_m: float = Field(
        2.0,
        ge=0,
        description="A ray passing through a building no deeper than this below its roof grazes the roof edge "
        "and is OLOS; deeper it is NLOS [m].",
    )
    route: StreetRouteSpec | None = Field(
        None, description="Emitter route along the streets (needs `grid`); the emitter drives it from start to end."
    )

    @model_validator(mode="after")
    def _one_geometry(self) -> CitySpec:
        if (self.buildings is None) == (self.grid is None):
            raise ValueError("give exactly one of `buildings` (explicit) or `grid` (generated)")
        if self.route is not None and self.grid is None:
            raise ValueError("`route` follows the street network, which needs a `grid` city")
        return self
