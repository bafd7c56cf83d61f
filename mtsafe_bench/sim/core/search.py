"""IDM's neighbour search for every vehicle of a scene in one compiled call.

The rule is highway-env's `Road.neighbour_vehicles` with connected lanes (the project's
`SpatialRoad` vectorises the same rule per vehicle): the vehicle's lane, then the roads after it
(their lane of the same index, else lane 0; offset by the lane's length), then the roads before it
(offset by minus their length) are searched in that order; an object belongs to the first of them
whose `on_lane(margin=1)` accepts it; the nearest at or ahead of the vehicle is its front (of equal
ones the last), the nearest behind its rear (of equal ones the first).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.road.road import RoadNetwork
from numba import njit

from mtsafe_bench.sim.core.lanes import LENGTH, LaneTable, local_coordinates, near_lane, on_lane

ON_LANE_MARGIN = 1.0  # highway-env's neighbour search accepts objects within a metre of the lane


@dataclass(frozen=True)
class SearchLanes:
    """Per lane row, the rows searched for its neighbours (`lanes[start[i]:start[i + 1]]`) and the
    offset added to their longitudinal coordinate."""

    start: np.ndarray  # (n + 1,) int64
    lanes: np.ndarray  # int64
    offsets: np.ndarray  # float64

    @classmethod
    def from_network(cls, network: RoadNetwork, table: LaneTable) -> SearchLanes:
        start, lanes, offsets = [0], [], []
        graph = network.graph
        for key in table.keys:
            _from, _to, _id = key
            found = [(table.index[key], 0.0)]
            for to, road in graph.get(_to, {}).items():
                if road:
                    found.append((table.index[(_to, to, _id if _id < len(road) else 0)],
                                  table.rows[table.index[key], LENGTH]))
            for origin, nexts in graph.items():
                road = nexts.get(_from)
                if road:
                    previous = table.index[(origin, _from, _id if _id < len(road) else 0)]
                    found.append((previous, -table.rows[previous, LENGTH]))
            lanes += [lane for lane, _ in found]
            offsets += [offset for _, offset in found]
            start.append(len(lanes))
        return cls(np.array(start, dtype=np.int64), np.array(lanes, dtype=np.int64),
                   np.array(offsets, dtype=np.float64))


@njit(cache=True)
def neighbours_of(rows: np.ndarray, start: np.ndarray, lanes: np.ndarray, offsets: np.ndarray, lane: int,
                  x: float, y: float, own: int, points: np.ndarray, searchable: np.ndarray) -> tuple[int, int]:
    """Front and rear object (row of `points`, -1: none) of a vehicle at (x, y) searched on lane row
    `lane`; `own` is the vehicle's row of `points` (-1: not among them), never its own neighbour;
    objects whose `searchable` is False are ignored."""
    s_ego = local_coordinates(rows, lane, x, y)[0]
    best_front, best_rear = np.inf, -np.inf
    front = rear = -1
    for j in range(points.shape[0]):
        if j == own or not searchable[j]:
            continue
        px, py = points[j, 0], points[j, 1]
        for k in range(start[lane], start[lane + 1]):
            if not near_lane(rows, lanes[k], px, py):  # cannot be on it: skip its projection
                continue
            s, d = local_coordinates(rows, lanes[k], px, py)
            if on_lane(rows, lanes[k], s, d, ON_LANE_MARGIN):
                s += offsets[k]
                if s >= s_ego:
                    if s <= best_front:  # ties: the last
                        best_front, front = s, j
                elif s > best_rear:  # ties: the first
                    best_rear, rear = s, j
                break
    return front, rear


@njit(cache=True)
def searched_coordinates(rows: np.ndarray, start: np.ndarray, lanes: np.ndarray, offsets: np.ndarray, lane: int,
                         points: np.ndarray, searchable: np.ndarray, out: np.ndarray) -> None:
    """Each object's longitudinal coordinate as `neighbours_of` sees it from lane row `lane` (on the
    first of its search lanes that accepts the object, plus that lane's offset; nan: on none), in
    place on `out`. It depends on the lane, not on the vehicle searching: vehicles on one lane share it."""
    for j in range(points.shape[0]):
        out[j] = np.nan
        if not searchable[j]:
            continue
        px, py = points[j, 0], points[j, 1]
        for k in range(start[lane], start[lane + 1]):
            if not near_lane(rows, lanes[k], px, py):
                continue
            s, d = local_coordinates(rows, lanes[k], px, py)
            if on_lane(rows, lanes[k], s, d, ON_LANE_MARGIN):
                out[j] = s + offsets[k]
                break


@njit(cache=True)
def nearest_around(coordinates: np.ndarray, s_ego: float, own: int) -> tuple[int, int]:
    """`neighbours_of`'s choice among objects at `coordinates` (nan: not on the lane): the nearest
    at or ahead of s_ego (ties: the last) and the nearest behind (ties: the first), `own` excluded."""
    best_front, best_rear = np.inf, -np.inf
    front = rear = -1
    for j in range(coordinates.shape[0]):
        s = coordinates[j]
        if j == own or np.isnan(s):
            continue
        if s >= s_ego:
            if s <= best_front:
                best_front, front = s, j
        elif s > best_rear:
            best_rear, rear = s, j
    return front, rear


@njit(cache=True)
def cached_neighbours(rows: np.ndarray, start: np.ndarray, lanes: np.ndarray, offsets: np.ndarray, lane: int,
                      x: float, y: float, own: int, points: np.ndarray, searchable: np.ndarray, slot: np.ndarray,
                      cache: np.ndarray, used: np.ndarray) -> tuple[int, int]:
    """`neighbours_of`, the objects' coordinates on `lane` computed once per scene: `slot[lane]` is
    their row of `cache` (-1: not yet), `used[0]` the rows filled so far."""
    if slot[lane] < 0:
        slot[lane] = used[0]
        used[0] += 1
        searched_coordinates(rows, start, lanes, offsets, lane, points, searchable, cache[slot[lane]])
    return nearest_around(cache[slot[lane]], local_coordinates(rows, lane, x, y)[0], own)


@njit(cache=True)
def new_cache(lane_rows: int, queries: int, objects: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An empty (slot, cache, used) for `cached_neighbours`, room for `queries` distinct lanes."""
    return np.full(lane_rows, -1, dtype=np.int64), np.empty((queries, objects)), np.zeros(1, dtype=np.int64)


@njit(cache=True)
def neighbours(rows: np.ndarray, start: np.ndarray, lanes: np.ndarray, offsets: np.ndarray,
               vehicle_lanes: np.ndarray, points: np.ndarray, searchable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`neighbours_of` for every vehicle i < len(vehicle_lanes) of `points` (the vehicles first,
    then the obstacles), each on its lane row vehicle_lanes[i]."""
    n = vehicle_lanes.shape[0]
    front = np.full(n, -1, dtype=np.int64)
    rear = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        front[i], rear[i] = neighbours_of(rows, start, lanes, offsets, vehicle_lanes[i], points[i, 0], points[i, 1], i,
                                          points, searchable)
    return front, rear
