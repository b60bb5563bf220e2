"""City model: ray propagation states, street routes, schema."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import shapely
from pydantic import ValidationError

from sdftrack.doppler import wavelength_m
from sdftrack.scenario.city_schema import CitySpec
from sdftrack.simulate.city import City, grid_city_buildings
from sdftrack.types import Propagation

LOS, OLOS, NLOS = int(Propagation.LOS), int(Propagation.OLOS), int(Propagation.NLOS)
CARRIER_HZ = 1e9  # wavelength ~0.3 m

SQUARE = [(0.0, 0.0), (20.0, 0.0), (20.0, 20.0), (0.0, 20.0)]  # 20 m tall building below
EMITTER_WEST = np.array([-10.0, 10.0, 1.5])  # 10 m west of its wall, on its axis


def one_building_city(**kwargs) -> City:
    return City.from_spec(CitySpec(buildings=[{"footprint_m": SQUARE, "height_m": 20.0}], **kwargs))


def uav_for_height_at_wall(height_at_wall_m: float, uav_x_m: float = 200.0) -> np.ndarray:
    """UAV east of the building whose ray from EMITTER_WEST is at this height over the west wall (x = 0)."""
    fraction_at_wall = 10.0 / (uav_x_m + 10.0)
    z_m = 1.5 + (height_at_wall_m - 1.5) / fraction_at_wall
    return np.array([uav_x_m, 10.0, z_m])


def state(city: City, emitter, uav, carrier_hz: float = CARRIER_HZ) -> int:
    return int(city.propagation_states(np.asarray(emitter, float)[None], np.asarray(uav, float)[None], carrier_hz)[0])


def grid_spec(**overrides) -> dict:
    grid = dict(
        blocks_x=5,
        blocks_y=5,
        block_size_m=80.0,
        street_width_m=20.0,
        height_mean_m=30.0,
        height_sigma_m=0.0,
        buildings_per_block=4,
        setback_m=2.0,
        seed=3,
    )
    grid.update(overrides)
    return grid


# --- single rays --------------------------------------------------------------------------------


def test_ray_over_a_building_is_los():
    assert state(one_building_city(), EMITTER_WEST, (100.0, 10.0, 300.0)) == LOS


def test_ray_through_a_building_is_nlos():
    assert state(one_building_city(), EMITTER_WEST, (100.0, 10.0, 20.0)) == NLOS


def test_ray_between_two_buildings_is_los():
    south = [(0.0, 0.0), (50.0, 0.0), (50.0, 20.0), (0.0, 20.0)]
    north = [(0.0, 40.0), (50.0, 40.0), (50.0, 60.0), (0.0, 60.0)]
    city = City.from_spec(
        CitySpec(buildings=[{"footprint_m": south, "height_m": 30.0}, {"footprint_m": north, "height_m": 30.0}])
    )
    emitter = (-20.0, 30.0, 1.5)
    assert state(city, emitter, (300.0, 30.0, 100.0)) == LOS  # along the gap, 10 m from each wall
    assert state(city, emitter, (100.0, -50.0, 100.0)) == NLOS  # slants into the southern building


def test_grazing_a_roof_edge_is_olos_within_the_margin():
    uav = uav_for_height_at_wall(19.0)  # 1 m below the roof at the wall, rising above it inside
    assert state(one_building_city(roof_margin_m=2.0), EMITTER_WEST, uav) == OLOS
    assert state(one_building_city(roof_margin_m=0.5), EMITTER_WEST, uav) == NLOS


def test_fresnel_zone_only_obstruction_is_olos():
    uav = uav_for_height_at_wall(21.0)  # the ray clears the roof edge by 1 m
    # The first Fresnel radius there is ~2.5 m at 1 GHz: 60 % of it is more than the 1 m clearance.
    length_m = np.linalg.norm(uav - EMITTER_WEST)
    t = 10.0 / 210.0
    assert 0.6 * np.sqrt(wavelength_m(CARRIER_HZ) * length_m * t * (1 - t)) > 1.2
    assert state(one_building_city(), EMITTER_WEST, uav) == OLOS
    assert state(one_building_city(fresnel_fraction_olos=0.0), EMITTER_WEST, uav) == LOS
    # At 30 GHz the Fresnel zone is ~0.5 m: 1 m of clearance is enough.
    assert state(one_building_city(), EMITTER_WEST, uav, carrier_hz=30e9) == LOS


def test_fresnel_zone_obstruction_beside_a_wall_is_olos():
    city = one_building_city()
    # Ray at y = 21 passes 1 m north of the north wall, below its roof; at y = 30 it is 10 m away.
    assert state(city, (-10.0, 21.0, 1.5), (300.0, 21.0, 100.0)) == OLOS
    assert state(city, (-10.0, 30.0, 1.5), (300.0, 30.0, 100.0)) == LOS


def test_street_canyon_along_the_street_is_los_across_is_nlos():
    city = City.from_spec(CitySpec(grid=grid_spec()))
    emitter = (230.0, 200.0, 1.5)  # in the east-west street y = 200, facing the middle of a footprint
    assert state(city, emitter, (1230.0, 200.0, 100.0)) == LOS  # along the street axis
    assert state(city, emitter, (230.0, 1200.0, 100.0)) == NLOS  # low and far across the blocks
    assert state(city, emitter, (230.0, 1200.0, 5000.0)) == LOS  # steep enough to clear the canyon wall


def test_non_convex_footprint_is_handled_exactly():
    ell = [(0.0, 0.0), (40.0, 0.0), (40.0, 20.0), (20.0, 20.0), (20.0, 40.0), (0.0, 40.0)]
    city = City.from_spec(CitySpec(buildings=[{"footprint_m": ell, "height_m": 30.0}]))
    # From inside the notch (inside the convex hull) out through the open corner: nothing in the way.
    assert state(city, (28.0, 28.0, 1.5), (300.0, 300.0, 100.0)) == LOS
    # Over the notch, then into the arm 4 m below its roof.
    assert state(city, (60.0, 30.0, 1.5), (-100.0, 30.0, 100.0)) == NLOS


def test_courtyard_and_empty_city():
    courtyard = shapely.Polygon([(0, 0), (60, 0), (60, 60), (0, 60)], [[(20, 20), (40, 20), (40, 40), (20, 40)]])
    city = City([courtyard], [15.0])
    emitter = (30.0, 30.0, 1.5)  # in the courtyard
    assert city.propagation_states(emitter, [[30.0, 31.0, 300.0], [300.0, 30.0, 100.0]], CARRIER_HZ).tolist() == [
        LOS,
        NLOS,
    ]
    empty = City.from_spec(CitySpec(buildings=[]))
    assert len(empty) == 0
    assert empty.propagation_states(emitter, [[300.0, 30.0, 100.0]], CARRIER_HZ).tolist() == [LOS]


def test_vectorised_and_broadcast():
    city = one_building_city()
    uavs = np.array([[100.0, 10.0, 300.0], [100.0, 10.0, 20.0], uav_for_height_at_wall(19.0)])
    states = city.propagation_states(EMITTER_WEST, uavs, CARRIER_HZ)
    assert states.dtype == np.int64
    assert states.tolist() == [LOS, NLOS, OLOS]
    assert city.propagation_states(np.zeros((0, 3)), np.zeros((0, 3)), CARRIER_HZ).shape == (0,)
    # A vertical ray from a street point and one from inside a footprint.
    assert city.propagation_states(
        [[-10.0, 10.0, 1.5], [10.0, 10.0, 1.5]], [[-10.0, 10.0, 300.0], [10.0, 10.0, 300.0]], CARRIER_HZ
    ).tolist() == [LOS, NLOS]


def reference_states(city_grid: dict, emitter: np.ndarray, uav: np.ndarray, carrier_hz: float, f: float, margin: float):
    """Brute force by dense sampling along each ray, for axis-aligned rectangular footprints.

    Returns the states and a mask of rays whose margins are too close to a threshold to compare.
    """
    footprints, heights = grid_city_buildings(CitySpec(grid=city_grid).grid)
    bounds = shapely.bounds(footprints)
    t = np.linspace(0.0, 1.0, 3001)
    states, ambiguous = [], []
    for a, b in zip(emitter, uav, strict=True):
        points = a + t[:, None] * (b - a)
        dx = np.maximum(np.maximum(bounds[:, None, 0] - points[:, 0], points[:, 0] - bounds[:, None, 2]), 0.0)
        dy = np.maximum(np.maximum(bounds[:, None, 1] - points[:, 1], points[:, 1] - bounds[:, None, 3]), 0.0)
        inside = (dx == 0) & (dy == 0)
        depth = np.where(inside, heights[:, None] - points[:, 2], -np.inf).max()
        above = np.maximum(points[:, 2] - heights[:, None], 0.0)
        clearance = f * np.sqrt(wavelength_m(carrier_hz) * np.linalg.norm(b - a) * t * (1 - t))
        excess = (np.sqrt(dx**2 + dy**2 + above**2) - clearance).min()
        states.append(NLOS if depth > margin else OLOS if depth > 0 else OLOS if excess <= 0 else LOS)
        tolerance = 0.75  # the sampling step is up to ~0.55 m along the ray
        ambiguous.append(
            abs(depth - margin) < tolerance
            or (np.isfinite(depth) and abs(depth) < tolerance)
            or abs(excess) < tolerance
        )
    return np.array(states), np.array(ambiguous)


def test_agrees_with_brute_force_sampling():
    rng = np.random.default_rng(7)
    grid = grid_spec(blocks_x=4, blocks_y=4, height_sigma_m=12.0, height_mean_m=25.0)
    spec = CitySpec(grid=grid, fresnel_fraction_olos=0.6, roof_margin_m=2.0)
    city = City.from_spec(spec)
    n = 200
    emitter = np.c_[rng.uniform(0, 400, n), rng.choice([0.0, 100.0, 200.0, 300.0, 400.0], n), np.full(n, 1.5)]
    emitter[::2, :2] = emitter[::2, 1::-1]  # half on north-south streets
    uav = np.c_[rng.uniform(-600, 1000, (n, 2)), rng.uniform(30, 400, n)]
    expected, ambiguous = reference_states(grid, emitter, uav, 400e6, 0.6, 2.0)
    got = city.propagation_states(emitter, uav, 400e6)
    assert ambiguous.mean() < 0.1
    assert set(expected[~ambiguous]) == {LOS, OLOS, NLOS}  # the sample exercises all three
    np.testing.assert_array_equal(got[~ambiguous], expected[~ambiguous])


# --- LOS share trends ----------------------------------------------------------------------------


def los_share(city: City, altitude_m: float, seed: int = 11, n: int = 1500) -> float:
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = city.bounds_m
    emitter_xy = city.snap_to_street(rng.uniform((x0, y0), (x1, y1), (n, 2)))
    uav_xy = rng.uniform((x0 - 500, y0 - 500), (x1 + 500, y1 + 500), (n, 2))
    emitter = np.c_[emitter_xy, np.full(n, 1.5)]
    uav = np.c_[uav_xy, np.full(n, altitude_m)]
    return float(np.mean(city.propagation_states(emitter, uav, CARRIER_HZ) == LOS))


def test_los_share_falls_with_lower_uavs():
    city = City.from_spec(CitySpec(grid=grid_spec(blocks_x=8, blocks_y=8, height_mean_m=25.0, height_sigma_m=10.0)))
    shares = [los_share(city, altitude_m) for altitude_m in (400.0, 250.0, 150.0, 80.0)]
    assert all(high > low for high, low in itertools.pairwise(shares)), shares


def test_los_share_falls_with_taller_buildings():
    shares = []
    for height_mean_m in (10.0, 20.0, 40.0, 60.0):
        grid = grid_spec(blocks_x=8, blocks_y=8, height_mean_m=height_mean_m, height_sigma_m=0.4 * height_mean_m)
        shares.append(los_share(City.from_spec(CitySpec(grid=grid)), 200.0))
    assert all(high > low for high, low in itertools.pairwise(shares)), shares


# --- grid generation and street routes -------------------------------------------------------------


def test_grid_city_layout_and_heights():
    grid = grid_spec(blocks_x=6, blocks_y=5, buildings_per_block=6, height_mean_m=20.0, height_sigma_m=8.0, seed=1)
    city = City.from_spec(CitySpec(grid=grid))
    polygons, heights = city.footprints()
    assert len(polygons) == len(heights) == len(city) == 6 * 5 * 6
    assert np.all(heights > 0)
    assert abs(heights.mean() - 20.0) < 2.5 and abs(heights.std() - 8.0) < 2.5
    # No footprint reaches into a street (street centre lines are 100 m apart, 20 m wide).
    for line in city.street_centre_lines():
        assert not np.any(shapely.intersects(polygons, line.buffer(10.0 + 2.0 - 1e-6)))
    # Same seed, same city.
    _, again_heights = City.from_spec(CitySpec(grid=grid)).footprints()
    np.testing.assert_array_equal(heights, again_heights)


def check_route(city: City, start, end, inside: bool = True) -> np.ndarray:
    route = city.street_route(start, end)
    waypoints = route.waypoints_m
    polygons, _ = city.footprints()
    np.testing.assert_allclose(waypoints[0], city.snap_to_street(start))
    np.testing.assert_allclose(waypoints[-1], city.snap_to_street(end))
    if inside:  # requested points inside the city are at most half a block + half a street from a street
        assert np.linalg.norm(waypoints[0] - start) <= 50.0 + 1e-9
        assert np.linalg.norm(waypoints[-1] - end) <= 50.0 + 1e-9
    # Every waypoint and every leg stays in the streets.
    assert not np.any(shapely.intersects(polygons[:, None], shapely.points(waypoints)[None, :]))
    if len(waypoints) > 1 and route.length_m > 0:
        assert not np.any(shapely.intersects(polygons, shapely.LineString(waypoints)))
    # Grid streets: each leg is axis-aligned.
    legs = np.diff(waypoints, axis=0)
    assert np.all(np.min(np.abs(legs), axis=1) < 1e-9)
    # Junction indices point at junctions.
    junctions = city.junctions_m
    for i in route.junction_indices:
        assert np.min(np.linalg.norm(junctions - waypoints[i], axis=1)) < 1e-9
    np.testing.assert_allclose(route.length_m, np.linalg.norm(legs, axis=1).sum())
    return waypoints


def test_street_route_follows_streets():
    city = City.from_spec(CitySpec(grid=grid_spec(blocks_x=10, blocks_y=8)))
    waypoints = check_route(city, np.array([130.0, 40.0]), np.array([870.0, 655.0]))
    # Both ends on north-south streets far apart: the shortest route is Manhattan, with the fewest turns.
    start, end = waypoints[0], waypoints[-1]
    route = city.street_route(start, end)
    assert route.length_m == pytest.approx(np.abs(end - start).sum())
    headings = np.sign(np.diff(route.waypoints_m, axis=0))
    turns = np.sum(np.any(headings[1:] != headings[:-1], axis=1))
    assert turns <= 2
    # Parallel streets, same height: must drive round a block.
    route = city.street_route((100.0, 50.0), (200.0, 50.0))
    assert route.length_m == pytest.approx(200.0)
    # Other cases: same street edge, start at a junction, points outside the city.
    check_route(city, np.array([100.0, 20.0]), np.array([100.0, 80.0]))
    check_route(city, np.array([300.0, 300.0]), np.array([500.0, 300.0]))
    check_route(city, np.array([-300.0, -200.0]), np.array([2000.0, 2000.0]), inside=False)
    check_route(city, np.array([150.0, 150.0]), np.array([150.0, 150.0]))


def test_emitter_route_with_junction_stops():
    spec = CitySpec(
        grid=grid_spec(),
        route={"start_m": (50.0, 0.0), "end_m": (400.0, 350.0), "speed_mps": 10.0, "stop_at_junctions_s": 5.0},
    )
    city = City.from_spec(spec)
    route = city.emitter_route(spec.route)
    street = city.street_route(spec.route.start_m, spec.route.end_m)
    assert [p.at_waypoint for p in route.pauses] == street.junction_indices.tolist()
    assert len(route.pauses) > 0 and all(p.duration_s == 5.0 for p in route.pauses)
    np.testing.assert_allclose(route.waypoints_m, street.waypoints_m)
    no_stops = city.emitter_route(spec.route.model_copy(update={"stop_at_junctions_s": 0.0}))
    assert no_stops.pauses == []


def test_explicit_city_has_no_street_routing():
    with pytest.raises(ValueError, match="grid"):
        one_building_city().street_route((0.0, 0.0), (10.0, 10.0))


# --- schema ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("city", "field"),
    [
        ({"grid": grid_spec(block_size_m=-5.0)}, "block_size_m"),
        ({"grid": grid_spec(blocks_x=0)}, "blocks_x"),
        ({"grid": grid_spec(), "fresnel_fraction_olos": 1.5}, "fresnel_fraction_olos"),
        ({"grid": grid_spec(), "roof_margin_m": -1.0}, "roof_margin_m"),
        ({"grid": grid_spec(), "route": {"start_m": (0, 0), "end_m": (1, 1), "speed_mps": 0}}, "speed_mps"),
        ({"buildings": [{"footprint_m": SQUARE, "height_m": 0.0}]}, "height_m"),
        ({"buildings": [{"footprint_m": [(0, 0), (1, 1), (1, 0), (0, 1)], "height_m": 5.0}]}, "footprint_m"),
        ({"grid": grid_spec(), "carrier_hz": 1e9}, "carrier_hz"),
        ({"grid": grid_spec(setback_m=25.0)}, "setback_m"),
    ],
)
def test_bad_field_names_the_field(city, field):
    with pytest.raises(ValidationError, match=field):
        CitySpec.model_validate(city)


def test_schema_needs_exactly_one_geometry_and_grid_for_route():
    with pytest.raises(ValidationError, match="exactly one"):
        CitySpec()
    with pytest.raises(ValidationError, match="exactly one"):
        CitySpec(grid=grid_spec(), buildings=[{"footprint_m": SQUARE, "height_m": 10.0}])
    with pytest.raises(ValidationError, match="grid"):
        CitySpec(
            buildings=[{"footprint_m": SQUARE, "height_m": 10.0}],
            route={"start_m": (0, 0), "end_m": (1, 1), "speed_mps": 5},
        )
    spec = CitySpec.model_validate({"grid": grid_spec()})
    with pytest.raises(ValidationError):
        spec.roof_margin_m = 3.0  # frozen
