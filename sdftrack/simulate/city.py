"""City geometry: buildings and the LOS/OLOS/NLOS state of emitter-UAV rays (street routes: :mod:`.streets`).

Buildings are flat-roofed vertical prisms over a footprint polygon standing on
the ground plane z = 0 (local ENU frame, [m]). The propagation rule (exact
statement in ``docs/city.md``), for a straight 3D ray from the emitter (``t = 0``)
to the UAV (``t = 1``) of length ``d`` [m] and a carrier of wavelength ``lambda``:

* **NLOS** when the ray passes through a building deeper than ``roof_margin_m``
  below its roof;
* **OLOS** when it passes through a building only within ``roof_margin_m`` of
  the roof (grazing the roof edge), or when it passes through none but comes
  within ``clearance(t) = fresnel_fraction_olos * sqrt(lambda * d * t * (1 - t))``
  (3D distance) of some building at some point ``t`` of the ray;
* **LOS** otherwise. The state of a ray is the worst over all buildings.

Internally every building is split into convex parts (a footprint that is not
convex is triangulated), so both tests are exact and vectorised: Cyrus-Beck
clipping for the pass-through test, and a golden-section search of the convex
function ``distance(t) - clearance(t)`` for the Fresnel test.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from sdftrack.doppler import wavelength_m
from sdftrack.scenario.city_schema import CitySpec, GridCitySpec, StreetRouteSpec, lot_grid
from sdftrack.scenario.schema import Route
from sdftrack.simulate.streets import StreetGrid, StreetRoute
from sdftrack.types import Propagation

#: Golden-section iterations of the Fresnel test: shrinks the search interval by 0.618**40 ~ 4e-9.
_GOLDEN_ITERATIONS = 40
_GOLDEN_RATIO = (np.sqrt(5.0) - 1.0) / 2.0
#: A crossing shorter than this counts as touching, not passing through [m].
_MIN_CROSSING_M = 1e-6


def grid_city_buildings(grid: GridCitySpec) -> tuple[NDArray[np.object_], NDArray[np.float64]]:
    """Footprints and heights of a generated grid city.

    Parameters
    ----------
    grid : GridCitySpec
        Layout, heights and seed.

    Returns
    -------
    footprints : ndarray (N,) of shapely.Polygon
        Rectangular footprints [m], block by block (x fastest), lot by lot inside a block.
    heights_m : ndarray (N,)
        Roof heights [m], lognormal with mean ``height_mean_m`` and std ``height_sigma_m``.
    """
    nx, ny = lot_grid(grid.buildings_per_block)
    pitch_m = grid.block_size_m + grid.street_width_m
    block_i, block_j, lot_a, lot_b = np.meshgrid(
        np.arange(grid.blocks_x), np.arange(grid.blocks_y), np.arange(nx), np.arange(ny), indexing="ij"
    )
    # Order: block j slowest, then block i, then the lots.
    order = (1, 0, 2, 3)
    block_i, block_j, lot_a, lot_b = (np.transpose(v, order).ravel() for v in (block_i, block_j, lot_a, lot_b))
    lot_x_m, lot_y_m = grid.block_size_m / nx, grid.block_size_m / ny
    x0 = grid.origin_m[0] + block_i * pitch_m + grid.street_width_m / 2 + lot_a * lot_x_m + grid.setback_m
    y0 = grid.origin_m[1] + block_j * pitch_m + grid.street_width_m / 2 + lot_b * lot_y_m + grid.setback_m
    footprints = shapely.box(x0, y0, x0 + lot_x_m - 2 * grid.setback_m, y0 + lot_y_m - 2 * grid.setback_m)
    rng = np.random.default_rng(grid.seed)
    if grid.height_sigma_m == 0:
        heights_m = np.full(len(footprints), grid.height_mean_m)
    else:
        # Moment matching: the height itself has the requested mean and standard deviation.
        log_sigma = np.sqrt(np.log1p((grid.height_sigma_m / grid.height_mean_m) ** 2))
        log_mean = np.log(grid.height_mean_m) - log_sigma**2 / 2
        heights_m = rng.lognormal(log_mean, log_sigma, size=len(footprints))
    return footprints, heights_m


class City:
    """Buildings with an STRtree, the ray propagation test and (grid cities) street routing.

    Parameters
    ----------
    footprints_m : sequence of shapely.Polygon or of (n, 2) vertex arrays
        Building footprints [m] (holes allowed).
    heights_m : array_like (N,)
        Roof heights above z = 0 [m].
    fresnel_fraction_olos : float
        Required clearance as a fraction of the local first-Fresnel radius [-].
    roof_margin_m : float
        Largest depth below the roof of a pass-through that still counts as grazing (OLOS) [m].
    grid : GridCitySpec, optional
        Layout of a grid city: enables :meth:`street_route`. The footprints should be the grid's
        (:func:`grid_city_buildings`), or at least leave its streets free.
    """

    def __init__(
        self,
        footprints_m: Sequence[shapely.Polygon | ArrayLike],
        heights_m: ArrayLike,
        *,
        fresnel_fraction_olos: float = 0.6,
        roof_margin_m: float = 2.0,
        grid: GridCitySpec | None = None,
    ) -> None:
        polygons = np.array(
            [p if isinstance(p, shapely.Polygon) else shapely.Polygon(p) for p in footprints_m], dtype=object
        ).reshape(-1)
        heights = np.asarray(heights_m, float).reshape(-1)
        if len(polygons) != len(heights):
            raise ValueError(f"{len(polygons)} footprints but {len(heights)} heights")
        if np.any(heights <= 0) or not np.all(np.isfinite(heights)):
            raise ValueError("building heights must be finite and positive")
        if len(polygons) and not np.all(shapely.is_valid(polygons)):
            raise ValueError("every footprint must be a valid polygon")
        self._footprints = polygons
        self._heights_m = heights
        self.fresnel_fraction_olos = float(fresnel_fraction_olos)
        self.roof_margin_m = float(roof_margin_m)
        self.grid = grid
        self._streets = StreetGrid(grid) if grid is not None else None
        self._build_parts()
        #: Length of the ray pieces whose envelopes query the STRtree [m] (a speed knob only).
        self.query_piece_m = float(max(2.0, 2.0 * np.median(self._part_size_m))) if len(self._parts) else 100.0

    @classmethod
    def from_spec(cls, spec: CitySpec) -> City:
        """Build the city of a scenario's ``city`` section."""
        if spec.grid is not None:
            footprints, heights = grid_city_buildings(spec.grid)
        else:
            buildings = spec.buildings or []
            footprints = [shapely.Polygon(b.footprint_m) for b in buildings]
            heights = np.array([b.height_m for b in buildings], float)
        return cls(
            footprints,
            heights,
            fresnel_fraction_olos=spec.fresnel_fraction_olos,
            roof_margin_m=spec.roof_margin_m,
            grid=spec.grid,
        )

    # --- geometry ---------------------------------------------------------------

    def _build_parts(self) -> None:
        """Split the footprints into convex parts and pad their vertices into arrays for numpy."""
        polygons = self._footprints
        if len(polygons):
            convex = (shapely.get_num_interior_rings(polygons) == 0) & (
                shapely.area(polygons) >= shapely.area(shapely.convex_hull(polygons)) * (1 - 1e-9)
            )
        else:
            convex = np.zeros(0, bool)
        part_lists = [
            [polygon] if is_convex else list(shapely.get_parts(shapely.constrained_delaunay_triangles(polygon)))
            for polygon, is_convex in zip(polygons, convex, strict=True)
        ]
        self._part_building = np.array(
            [b for b, parts in enumerate(part_lists) for _ in parts], dtype=np.int64
        ).reshape(-1)
        parts = np.array([p for parts in part_lists for p in parts], dtype=object).reshape(-1)
        # Counter-clockwise exteriors, so that (dy, -dx) of an edge is its outward normal.
        parts = shapely.orient_polygons(parts, exterior_cw=False) if len(parts) else parts
        self._parts = parts
        self._part_height_m = self._heights_m[self._part_building]
        self._part_bounds_m = shapely.bounds(parts).reshape(-1, 4)
        self._part_size_m = np.hypot(*(self._part_bounds_m[:, 2:] - self._part_bounds_m[:, :2]).T)
        self._tree = shapely.STRtree(parts)
        self._max_height_m = float(self._heights_m.max()) if len(self._heights_m) else 0.0

        # Closed exterior rings padded with the first vertex: extra edges are zero-length and harmless.
        coords, ring_index = shapely.get_coordinates(shapely.get_exterior_ring(parts), return_index=True)
        counts = np.bincount(ring_index, minlength=len(parts))
        width = int(counts.max()) if len(parts) else 2
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(parts) else np.zeros(0, np.int64)
        rings = np.repeat(coords[starts][:, None, :], width, axis=1) if len(parts) else np.zeros((0, width, 2))
        rings[ring_index, np.arange(len(coords)) - starts[ring_index]] = coords
        self._edge_start_m = rings[:, :-1]
        self._edge_vector_m = rings[:, 1:] - rings[:, :-1]
        edge_length_m = np.linalg.norm(self._edge_vector_m, axis=-1)
        self._edge_length_sq = edge_length_m**2
        with np.errstate(invalid="ignore", divide="ignore"):
            normal = np.stack([self._edge_vector_m[..., 1], -self._edge_vector_m[..., 0]], axis=-1)
            self._edge_normal = np.where(edge_length_m[..., None] > 0, normal / edge_length_m[..., None], 0.0)

    def __len__(self) -> int:
        return len(self._footprints)

    def footprints(self) -> tuple[NDArray[np.object_], NDArray[np.float64]]:
        """Building footprints and heights, for plotting.

        Returns
        -------
        polygons : ndarray (N,) of shapely.Polygon
            Footprints [m].
        heights_m : ndarray (N,)
            Roof heights [m].
        """
        return self._footprints.copy(), self._heights_m.copy()

    @property
    def bounds_m(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of all footprints (and of the street grid, if any) [m]."""
        boxes = [self._part_bounds_m] if len(self._parts) else []
        if self._streets is not None:
            x, y = self._streets.street_lines_m()
            boxes.append(np.array([[x[0], y[0], x[-1], y[-1]]]))
        if not boxes:
            return (0.0, 0.0, 0.0, 0.0)
        stacked = np.concatenate(boxes)
        return (*map(float, stacked[:, :2].min(axis=0)), *map(float, stacked[:, 2:].max(axis=0)))

    # --- propagation ------------------------------------------------------------

    def propagation_states(
        self, emitter_position_m: ArrayLike, uav_position_m: ArrayLike, carrier_hz: float
    ) -> NDArray:
        """Propagation state of each emitter-UAV ray.

        Parameters
        ----------
        emitter_position_m, uav_position_m : array_like (K, 3)
            Ray ends [m] (ENU, z above the ground plane); broadcast against each other.
        carrier_hz : float
            Carrier frequency that sets the Fresnel radius [Hz].

        Returns
        -------
        ndarray (K,) of int64
            :class:`~sdftrack.types.Propagation` values (LOS 0, OLOS 1, NLOS 2).
        """
        emitter, uav = np.broadcast_arrays(np.asarray(emitter_position_m, float), np.asarray(uav_position_m, float))
        emitter, uav = emitter.reshape(-1, 3), uav.reshape(-1, 3)
        n_rays = len(emitter)
        states = np.full(n_rays, int(Propagation.LOS), dtype=np.int64)
        if n_rays == 0 or len(self._parts) == 0:
            return states

        ray = uav - emitter
        length_m = np.linalg.norm(ray, axis=1)
        # Clearance c(t) = clearance_scale * sqrt(t (1 - t)); the first Fresnel radius is sqrt(lambda d t (1-t)).
        clearance_scale = self.fresnel_fraction_olos * np.sqrt(wavelength_m(carrier_hz) * length_m)

        # Only the stretch of the ray below the tallest roof plus the largest clearance can touch a building.
        top_m = self._max_height_m + clearance_scale / 2
        t_lo, t_hi = _below_height_interval(emitter[:, 2], ray[:, 2], top_m)
        active = np.flatnonzero(t_lo <= t_hi)
        if len(active) == 0:
            return states
        # Largest clearance on [t_lo, t_hi]: c(t) peaks at t = 0.5.
        t_peak = np.clip(0.5, t_lo, t_hi)
        max_clearance_m = clearance_scale * np.sqrt(t_peak * (1 - t_peak))

        # Candidates: STRtree envelope query of short pieces of the ray stretch, each grown by the clearance
        # (pieces keep the envelopes tight around diagonal rays; GEOS line predicates cost ~10x more here).
        # Each (piece, part) pair keeps the piece's t-range, so no de-duplication is needed.
        stretch_m = (t_hi[active] - t_lo[active]) * np.linalg.norm(ray[active, :2], axis=1)
        n_pieces = np.maximum(1, np.ceil(stretch_m / self.query_piece_m).astype(np.int64))
        piece_ray = np.repeat(active, n_pieces)
        piece_rank = np.arange(len(piece_ray)) - np.repeat(np.cumsum(n_pieces) - n_pieces, n_pieces)
        piece_span = (t_hi - t_lo)[piece_ray] / np.repeat(n_pieces, n_pieces)
        piece_lo = t_lo[piece_ray] + piece_rank * piece_span
        piece_hi = piece_lo + piece_span
        piece_a = emitter[piece_ray, :2] + piece_lo[:, None] * ray[piece_ray, :2]
        piece_b = emitter[piece_ray, :2] + piece_hi[:, None] * ray[piece_ray, :2]
        grow = max_clearance_m[piece_ray, None]
        box_min, box_max = np.minimum(piece_a, piece_b) - grow, np.maximum(piece_a, piece_b) + grow
        query_piece, part = self._tree.query(shapely.box(box_min[:, 0], box_min[:, 1], box_max[:, 0], box_max[:, 1]))
        ray_index = piece_ray[query_piece]

        # Exact cut in numpy: the piece must cross the part's box grown by the clearance, and not stay above
        # roof + clearance there.
        lo, hi = _box_interval(
            emitter[ray_index, :2],
            ray[ray_index, :2],
            self._part_bounds_m[part] + max_clearance_m[ray_index, None] * np.array([-1, -1, 1, 1]),
            piece_lo[query_piece],
            piece_hi[query_piece],
        )
        z_lo = emitter[ray_index, 2] + lo * ray[ray_index, 2]
        z_hi = emitter[ray_index, 2] + hi * ray[ray_index, 2]
        near = (lo <= hi) & (np.minimum(z_lo, z_hi) <= self._part_height_m[part] + max_clearance_m[ray_index])
        ray_index, part, lo, hi = ray_index[near], part[near], lo[near], hi[near]
        if len(part) == 0:
            return states

        # Pass-through test: depth of the ray below the roof over its crossing of the part.
        depth_m = self._pass_through_depth(emitter[ray_index], ray[ray_index], part, lo, hi)
        worst_depth_m = np.full(n_rays, -np.inf)
        np.maximum.at(worst_depth_m, ray_index, depth_m)
        states[worst_depth_m > 0] = int(Propagation.OLOS)
        states[worst_depth_m > self.roof_margin_m] = int(Propagation.NLOS)

        # Fresnel test, only for the rays that pass through no building.
        if self.fresnel_fraction_olos > 0:
            todo = worst_depth_m[ray_index] <= 0
            ray_index, part, lo, hi = ray_index[todo], part[todo], lo[todo], hi[todo]
            if len(part):
                excess_m = self._min_clearance_excess(
                    emitter[ray_index], ray[ray_index], clearance_scale[ray_index], part, lo, hi
                )
                states[np.unique(ray_index[excess_m <= 0])] = int(Propagation.OLOS)
        return states

    def _pass_through_depth(
        self, emitter: NDArray, ray: NDArray, part: NDArray, lo: NDArray, hi: NDArray
    ) -> NDArray[np.float64]:
        """Depth below the roof of the lowest point of each (ray, part) crossing [m]; -inf when it does not cross.

        Cyrus-Beck clipping of the 2D segment ``t in [lo, hi]`` against the convex part; the ray height is
        linear in ``t``, so its lowest point over the crossing is at one of the two ends.
        """
        normal = self._edge_normal[part]
        # Inside the part: normal . (p(t) - q) <= 0 for every edge, i.e. offset + t * rate <= 0.
        offset = np.einsum("pmk,pmk->pm", normal, emitter[:, None, :2] - self._edge_start_m[part])
        rate = np.einsum("pmk,pk->pm", normal, ray[:, :2])
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = -offset / rate
        parallel = np.abs(rate) < 1e-12
        t_in = np.maximum(lo, np.where(~parallel & (rate < 0), bound, -np.inf).max(axis=1))
        t_out = np.minimum(hi, np.where(~parallel & (rate > 0), bound, np.inf).min(axis=1))
        outside = np.any(parallel & (offset > 0), axis=1)
        ray_length_2d = np.linalg.norm(ray[:, :2], axis=1)
        crossing_m = (t_out - t_in) * ray_length_2d
        crosses = ~outside & (t_out >= t_in) & ((crossing_m > _MIN_CROSSING_M) | (ray_length_2d < 1e-9))
        lowest_m = emitter[:, 2] + np.minimum(t_in * ray[:, 2], t_out * ray[:, 2])
        return np.where(crosses, self._part_height_m[part] - lowest_m, -np.inf)

    def _min_clearance_excess(
        self, emitter: NDArray, ray: NDArray, clearance_scale: NDArray, part: NDArray, lo: NDArray, hi: NDArray
    ) -> NDArray[np.float64]:
        """Minimum over ``t in [lo, hi]`` of (3D distance from the ray point to the part) - clearance(t) [m].

        Both terms are convex in ``t`` (distance to a convex solid along a line; minus a concave
        ``sqrt(t (1 - t))``), so a golden-section search finds the minimum.
        """
        edge_start = self._edge_start_m[part]
        edge_vector = self._edge_vector_m[part]
        edge_length_sq = self._edge_length_sq[part]
        normal = self._edge_normal[part]
        height = self._part_height_m[part]

        def excess(t: NDArray) -> NDArray:
            point = emitter[:, :2] + t[:, None] * ray[:, :2]
            relative = point[:, None, :] - edge_start
            along = np.einsum("pmk,pmk->pm", relative, edge_vector)
            with np.errstate(divide="ignore", invalid="ignore"):
                fraction = np.clip(np.where(edge_length_sq > 0, along / edge_length_sq, 0.0), 0.0, 1.0)
            gap = relative - fraction[..., None] * edge_vector
            horizontal_sq = np.einsum("pmk,pmk->pm", gap, gap).min(axis=1)
            inside = np.all(np.einsum("pmk,pmk->pm", relative, normal) <= 0, axis=1)
            horizontal_sq = np.where(inside, 0.0, horizontal_sq)
            above_roof = np.maximum(emitter[:, 2] + t * ray[:, 2] - height, 0.0)
            clearance = clearance_scale * np.sqrt(np.clip(t * (1 - t), 0.0, None))
            return np.sqrt(horizontal_sq + above_roof**2) - clearance

        best = np.minimum(excess(lo), excess(hi))
        a, b = lo.copy(), hi.copy()
        x1, x2 = b - _GOLDEN_RATIO * (b - a), a + _GOLDEN_RATIO * (b - a)
        f1, f2 = excess(x1), excess(x2)
        for _ in range(_GOLDEN_ITERATIONS):
            best = np.minimum(best, np.minimum(f1, f2))
            left = f1 < f2  # the minimum lies in [a, x2]
            b = np.where(left, x2, b)
            a = np.where(left, a, x1)
            new_t = np.where(left, b - _GOLDEN_RATIO * (b - a), a + _GOLDEN_RATIO * (b - a))
            new_f = excess(new_t)
            x1, x2, f1, f2 = (
                np.where(left, new_t, x2),
                np.where(left, x1, new_t),
                np.where(left, new_f, f2),
                np.where(left, f1, new_f),
            )
        return np.minimum(best, np.minimum(f1, f2))

    # --- streets ----------------------------------------------------------------

    def _require_streets(self) -> StreetGrid:
        if self._streets is None:
            raise ValueError(
                "street routing needs a grid city (`city.grid`); a city of explicit `buildings` has no street network"
            )
        return self._streets

    @property
    def junctions_m(self) -> NDArray[np.float64]:
        """Street junctions (x, y) [m] (:attr:`StreetGrid.junctions_m`); a grid city only."""
        return self._require_streets().junctions_m

    def street_centre_lines(self) -> NDArray[np.object_]:
        """Street centre lines as shapely LineStrings, for plotting (:meth:`StreetGrid.street_centre_lines`)."""
        return self._require_streets().street_centre_lines()

    def snap_to_street(self, point_m: ArrayLike) -> NDArray[np.float64]:
        """Nearest point (x, y) [m] on a street centre line (:meth:`StreetGrid.snap_to_street`)."""
        return self._require_streets().snap_to_street(point_m)

    def street_route(self, start_m: ArrayLike, end_m: ArrayLike, turn_penalty_m: float = 1.0) -> StreetRoute:
        """Shortest route along the street centre lines between two points (:meth:`StreetGrid.street_route`).

        Raises
        ------
        ValueError
            When the city has no grid (explicit buildings only).
        """
        return self._require_streets().street_route(start_m, end_m, turn_penalty_m)

    def emitter_route(self, route_spec: StreetRouteSpec) -> Route:
        """The scenario :class:`~sdftrack.scenario.schema.Route` of a street route spec (see :class:`StreetGrid`)."""
        return self._require_streets().emitter_route(route_spec)


def _below_height_interval(z0: NDArray, dz: NDArray, top: NDArray) -> tuple[NDArray, NDArray]:
    """``[t_lo, t_hi]`` within [0, 1] where ``z0 + t dz <= top`` (empty when ``t_lo > t_hi``)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        crossing = (top - z0) / dz
    t_lo = np.where(dz < 0, np.maximum(crossing, 0.0), 0.0)
    t_hi = np.where(dz > 0, np.minimum(crossing, 1.0), 1.0)
    flat_above = (dz == 0) & (z0 > top)
    t_lo = np.where(flat_above, 1.0, t_lo)
    t_hi = np.where(flat_above, 0.0, t_hi)
    return t_lo, t_hi


def _box_interval(
    start: NDArray, direction: NDArray, box: NDArray, t_lo: NDArray, t_hi: NDArray
) -> tuple[NDArray, NDArray]:
    """Slab clipping of ``start + t direction`` (2D) with ``t in [t_lo, t_hi]`` against boxes ``(x0, y0, x1, y1)``."""
    lo, hi = t_lo.copy(), t_hi.copy()
    for axis in (0, 1):
        d = direction[:, axis]
        moving = np.abs(d) > 1e-12
        with np.errstate(divide="ignore", invalid="ignore"):
            t_a = (box[:, axis] - start[:, axis]) / d
            t_b = (box[:, axis + 2] - start[:, axis]) / d
        lo = np.where(moving, np.maximum(lo, np.minimum(t_a, t_b)), lo)
        hi = np.where(moving, np.minimum(hi, np.maximum(t_a, t_b)), hi)
        outside = ~moving & ((start[:, axis] < box[:, axis]) | (start[:, axis] > box[:, axis + 2]))
        hi = np.where(outside, -np.inf, hi)
    return lo, hi
