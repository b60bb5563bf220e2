"""The street network of a grid city: centre lines, junctions, snapping, and shortest routes with turn costs.

The streets of a :class:`~sdftrack.scenario.city_schema.GridCitySpec` run between its blocks,
their centre lines ``block_size_m + street_width_m`` apart from ``origin_m``. A route is a
shortest path on a state-expanded junction graph (state = junction and heading of arrival),
so that turns can be charged and U-turns at junctions refused. :class:`~sdftrack.simulate.city.City`
offers these as its street methods.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from sdftrack.scenario.city_schema import GridCitySpec, StreetRouteSpec
from sdftrack.scenario.schema import Pause, Route

#: Headings of the street grid: +x, -x, +y, -y (index = direction id); reverse of d is d ^ 1.
_HEADINGS = np.array([[1, 0], [-1, 0], [0, 1], [0, -1]])


@dataclass(frozen=True)
class StreetRoute:
    """A route along street centre lines.

    Attributes
    ----------
    waypoints_m : ndarray (M, 2)
        Waypoints (x, y) [m]: the snapped start, every junction passed, the snapped end (M >= 2).
    junction_indices : ndarray (J,) of int
        Indices into ``waypoints_m`` of the junctions passed (first and last waypoint excluded).
    length_m : float
        Driven length [m].
    """

    waypoints_m: NDArray[np.float64]
    junction_indices: NDArray[np.int64]
    length_m: float


class StreetGrid:
    """The streets of one grid city.

    Parameters
    ----------
    grid : GridCitySpec
        Layout of the grid city (blocks, street width, origin).
    """

    def __init__(self, grid: GridCitySpec) -> None:
        self.grid = grid

    def street_lines_m(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """x of the north-south and y of the east-west street centre lines [m]."""
        grid = self.grid
        pitch_m = grid.block_size_m + grid.street_width_m
        return (
            grid.origin_m[0] + pitch_m * np.arange(grid.blocks_x + 1),
            grid.origin_m[1] + pitch_m * np.arange(grid.blocks_y + 1),
        )

    @property
    def junctions_m(self) -> NDArray[np.float64]:
        """Street junctions (x, y) [m], shape ((blocks_x + 1) * (blocks_y + 1), 2); node ``k * (ny + 1) + l``."""
        x, y = self.street_lines_m()
        xx, yy = np.meshgrid(x, y, indexing="ij")
        return np.stack([xx.ravel(), yy.ravel()], axis=1)

    def street_centre_lines(self) -> NDArray[np.object_]:
        """Street centre lines as shapely LineStrings (north-south streets first), for plotting."""
        x, y = self.street_lines_m()
        north_south = [shapely.LineString([(xk, y[0]), (xk, y[-1])]) for xk in x]
        east_west = [shapely.LineString([(x[0], yl), (x[-1], yl)]) for yl in y]
        return np.array(north_south + east_west, dtype=object)

    def snap_to_street(self, point_m: ArrayLike) -> NDArray[np.float64]:
        """Nearest point on a street centre line (clamped to the grid).

        Parameters
        ----------
        point_m : array_like (2,) or (N, 2)
            Points (x, y) [m].

        Returns
        -------
        ndarray, same shape as ``point_m``
            Snapped points (x, y) [m].
        """
        point = np.asarray(point_m, float)
        return self._snap(point.reshape(-1, 2))[0].reshape(point.shape)

    def _snap(self, point_m: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """Snapped points (N, 2), and the street edge each lies on as (lower node, heading id +x or +y)."""
        x, y = self.street_lines_m()
        ny = len(y)
        pitch_m = x[1] - x[0]
        k = np.clip(np.rint((point_m[:, 0] - x[0]) / pitch_m), 0, len(x) - 1).astype(np.int64)
        l = np.clip(np.rint((point_m[:, 1] - y[0]) / pitch_m), 0, ny - 1).astype(np.int64)  # noqa: E741
        on_north_south = np.stack([x[k], np.clip(point_m[:, 1], y[0], y[-1])], axis=1)
        on_east_west = np.stack([np.clip(point_m[:, 0], x[0], x[-1]), y[l]], axis=1)
        north_south = np.linalg.norm(point_m - on_north_south, axis=1) <= np.linalg.norm(point_m - on_east_west, axis=1)
        lower_l = np.clip(np.floor((on_north_south[:, 1] - y[0]) / pitch_m), 0, ny - 2).astype(np.int64)
        lower_k = np.clip(np.floor((on_east_west[:, 0] - x[0]) / pitch_m), 0, len(x) - 2).astype(np.int64)
        snapped = np.where(north_south[:, None], on_north_south, on_east_west)
        lower_node = np.where(north_south, k * ny + lower_l, lower_k * ny + l)
        heading = np.where(north_south, 2, 0)
        return snapped, lower_node, heading

    def street_route(self, start_m: ArrayLike, end_m: ArrayLike, turn_penalty_m: float = 1.0) -> StreetRoute:
        """Shortest route along the street centre lines between two points.

        Parameters
        ----------
        start_m, end_m : array_like (2,)
            Requested ends (x, y) [m]; each is snapped to the nearest street centre-line point.
        turn_penalty_m : float
            Extra length charged per turn [m]; a small value picks the fewest-turn route among the shortest.

        Returns
        -------
        StreetRoute
            Waypoints (consecutive ones axis-aligned), indices of the junctions passed, length.
        """
        junctions = self.junctions_m
        ny = len(self.street_lines_m()[1])
        n_nodes = len(junctions)
        (start, end), (start_node, end_node), (start_heading, end_heading) = self._snap(
            np.array([start_m, end_m], float).reshape(2, 2)
        )
        start_node, end_node, start_heading, end_heading = map(int, (start_node, end_node, start_heading, end_heading))
        grid = self.grid
        pitch_m = grid.block_size_m + grid.street_width_m

        # State-expanded graph: state 4 * node + heading of arrival, so that turns can be charged.
        node = np.repeat(np.arange(n_nodes), 4 * 4)
        heading_in = np.tile(np.repeat(np.arange(4), 4), n_nodes)
        heading_out = np.tile(np.arange(4), 4 * n_nodes)
        k, l = np.divmod(node, ny)  # noqa: E741
        k_next, l_next = k + _HEADINGS[heading_out, 0], l + _HEADINGS[heading_out, 1]
        exists = (k_next >= 0) & (k_next < n_nodes // ny) & (l_next >= 0) & (l_next < ny)
        keep = exists & (heading_out != (heading_in ^ 1))  # no U-turns at junctions
        sources = 4 * node[keep] + heading_in[keep]
        targets = 4 * (k_next[keep] * ny + l_next[keep]) + heading_out[keep]
        costs = pitch_m + turn_penalty_m * (heading_out[keep] != heading_in[keep])

        source_state, end_state = 4 * n_nodes, 4 * n_nodes + 1
        extra_sources, extra_targets, extra_costs = [], [], []
        # Start: drive either way along its street edge to the edge's two nodes.
        start_upper = start_node + (ny if start_heading == 0 else 1)
        for to_node, heading in ((start_upper, start_heading), (start_node, start_heading ^ 1)):
            distance = float(np.linalg.norm(junctions[to_node] - start))
            headings = range(4) if distance < 1e-9 else [heading]  # at a junction: leave in any direction
            for h in headings:
                extra_sources.append(source_state)
                extra_targets.append(4 * to_node + h)
                extra_costs.append(distance)
        # End: reach it from either node of its edge, charging a turn onto its street.
        end_upper = end_node + (ny if end_heading == 0 else 1)
        for from_node, heading in ((end_node, end_heading), (end_upper, end_heading ^ 1)):
            distance = float(np.linalg.norm(junctions[from_node] - end))
            for h in range(4):
                if distance >= 1e-9 and h == heading ^ 1:
                    continue  # would be a U-turn
                extra_sources.append(4 * from_node + h)
                extra_targets.append(end_state)
                extra_costs.append(distance + (turn_penalty_m * (h != heading) if distance >= 1e-9 else 0.0))
        if start_node == end_node and start_heading == end_heading:
            # Same street edge: drive straight there.
            extra_sources.append(source_state)
            extra_targets.append(end_state)
            extra_costs.append(float(np.linalg.norm(end - start)))

        # Zero costs are dropped by a sparse matrix, so shift every cost by a tiny epsilon.
        all_costs = np.concatenate([costs, extra_costs]) + 1e-9
        graph = coo_matrix(
            (all_costs, (np.concatenate([sources, extra_sources]), np.concatenate([targets, extra_targets]))),
            shape=(4 * n_nodes + 2, 4 * n_nodes + 2),
        ).tocsr()
        _, predecessors = dijkstra(graph, indices=source_state, return_predecessors=True)
        path_states = []
        state = predecessors[end_state]
        while state != source_state and state >= 0:
            path_states.append(state)
            state = predecessors[state]
        path_nodes = [s // 4 for s in reversed(path_states)]

        points = [start, *junctions[path_nodes], end]
        is_junction = [False, *([True] * len(path_nodes)), False]
        waypoints, junction_flags = [points[0]], [is_junction[0]]
        for point, flag in zip(points[1:], is_junction[1:], strict=True):
            if np.linalg.norm(point - waypoints[-1]) < 1e-9:
                junction_flags[-1] = junction_flags[-1] or flag
                continue
            waypoints.append(point)
            junction_flags.append(flag)
        if len(waypoints) == 1:
            waypoints.append(waypoints[0])
            junction_flags.append(False)
        waypoints_m = np.array(waypoints, float)
        junction_indices = np.flatnonzero(junction_flags)
        junction_indices = junction_indices[(junction_indices > 0) & (junction_indices < len(waypoints_m) - 1)]
        length_m = float(np.linalg.norm(np.diff(waypoints_m, axis=0), axis=1).sum())
        return StreetRoute(waypoints_m, junction_indices.astype(np.int64), length_m)

    def emitter_route(self, route_spec: StreetRouteSpec) -> Route:
        """The scenario :class:`~sdftrack.scenario.schema.Route` of a street route spec.

        The route follows :meth:`street_route`; with ``stop_at_junctions_s > 0`` the emitter
        stops that long at every junction passed.
        """
        street = self.street_route(route_spec.start_m, route_spec.end_m, route_spec.turn_penalty_m)
        pauses = (
            [Pause(at_waypoint=int(i), duration_s=route_spec.stop_at_junctions_s) for i in street.junction_indices]
            if route_spec.stop_at_junctions_s > 0
            else []
        )
        return Route(
            waypoints_m=[(float(x), float(y)) for x, y in street.waypoints_m],
            speed_mps=route_spec.speed_mps,
            pauses=pauses,
        )
