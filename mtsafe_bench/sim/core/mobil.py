"""The traffic's lane-change decisions of one substep in one compiled call: highway-env's
`IDMVehicle.change_lane_policy` and `mobil`, vehicle by vehicle in the road's order.

The order matters because a vehicle aborting its lane change looks at the other vehicles' target
lanes: those before it have decided this substep, those after it have not (not even followed their
road), exactly as in `Road.act`'s loop over `IDMVehicle.act`. highway-env's `acceleration` is a
method of the deciding vehicle: its IDM parameters, applied to another vehicle's speed, target
speed (0 for a vehicle without one: the ego) and lane.
"""

from __future__ import annotations

import numpy as np
from highway_env.road.road import RoadNetwork
from numba import njit

from mtsafe_bench.sim.core.dynamics import desired_gap
from mtsafe_bench.sim.core.lanes import (
    FORBIDDEN,
    LENGTH,
    VEHICLE_LENGTH,
    WIDTH,
    LaneTable,
    local_coordinates,
)
from mtsafe_bench.sim.core.search import cached_neighbours, new_cache
from mtsafe_bench.sim.core.substep import gap_and_closing, idm_behind

# columns of `lane_changes`' parameters, one row per traffic vehicle
DELTA, ACC_MAX_COMFORT, ACC_MIN_COMFORT, DISTANCE_WANTED, TIME_WANTED = range(5)
POLITENESS, LANE_CHANGE_DELAY, MIN_ACC_GAIN, MAX_BRAKING_IMPOSED = range(5, 9)
PARAMETERS = 9


def lane_structure(network: RoadNetwork, table: LaneTable) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per lane row: its road's number, its index within the road, and its side lanes' rows
    (`RoadNetwork.side_lanes`: left, then right; -1 where there is none)."""
    roads = {key[:2]: n for n, key in enumerate(dict.fromkeys(k[:2] for k in table.keys))}
    road = np.array([roads[key[:2]] for key in table.keys], dtype=np.int64)
    lane_id = np.array([key[2] for key in table.keys], dtype=np.int64)
    side = np.full((len(table), 2), -1, dtype=np.int64)
    for row, (_from, _to, _id) in enumerate(table.keys):
        if _id > 0:
            side[row, 0] = table.index[(_from, _to, _id - 1)]
        if _id < len(network.graph[_from][_to]) - 1:
            side[row, 1] = table.index[(_from, _to, _id + 1)]
    return road, lane_id, side


@njit(cache=True)
def _acceleration(rows: np.ndarray, entity_lanes: np.ndarray, points: np.ndarray, headings: np.ndarray,
                  speeds: np.ndarray, target_speeds: np.ndarray, is_vehicle: np.ndarray, x: int, front: int,
                  p: np.ndarray) -> float:
    """`IDMVehicle.acceleration(ego_vehicle=x, front_vehicle=front)` with the deciding vehicle's
    parameters `p`: 0 when x is none (-1) or not a vehicle; the gap is measured along x's lane."""
    if x < 0 or not is_vehicle[x]:
        return 0.0
    return idm_behind(rows, entity_lanes[x], x, front, points, headings, speeds, target_speeds[x], p[:TIME_WANTED + 1])


@njit(cache=True)
def _sign(x: int) -> int:
    return (x > 0) - (x < 0)


@njit(cache=True)
def _mobil(rows: np.ndarray, lane_id: np.ndarray, start: np.ndarray, lanes: np.ndarray, offsets: np.ndarray,
           points: np.ndarray, headings: np.ndarray, speeds: np.ndarray, searchable: np.ndarray,
           target_speeds: np.ndarray, entity_lanes: np.ndarray, is_vehicle: np.ndarray, i: int, candidate: int,
           target: int, route_lane: int, p: np.ndarray, cache: tuple) -> bool:
    """`IDMVehicle.mobil(candidate)` of entity i, whose target lane row is `target` and whose
    route's first lane index is `route_lane` (-1: none given); `cache`: `cached_neighbours`' (slot,
    cache, used)."""
    x, y = points[i, 0], points[i, 1]
    new_preceding, new_following = cached_neighbours(rows, start, lanes, offsets, candidate, x, y, i, points,
                                                     searchable, *cache)
    args = (rows, entity_lanes, points, headings, speeds, target_speeds, is_vehicle)
    new_following_a = _acceleration(*args, new_following, new_preceding, p)
    new_following_pred_a = _acceleration(*args, new_following, i, p)
    if new_following_pred_a < -p[MAX_BRAKING_IMPOSED]:
        return False
    old_preceding, old_following = cached_neighbours(rows, start, lanes, offsets, entity_lanes[i], x, y, i, points,
                                                     searchable, *cache)
    self_pred_a = _acceleration(*args, i, new_preceding, p)
    if route_lane >= 0:
        if _sign(lane_id[candidate] - lane_id[target]) != _sign(route_lane - lane_id[target]):
            return False  # the wrong direction
        return not self_pred_a < -p[MAX_BRAKING_IMPOSED]
    self_a = _acceleration(*args, i, old_preceding, p)
    old_following_a = _acceleration(*args, old_following, i, p)
    old_following_pred_a = _acceleration(*args, old_following, old_preceding, p)
    jerk = self_pred_a - self_a + p[POLITENESS] * (new_following_pred_a - new_following_a + old_following_pred_a
                                                   - old_following_a)
    return not jerk < p[MIN_ACC_GAIN]


@njit(cache=True)
def _reachable(rows: np.ndarray, lane: int, x: float, y: float) -> bool:
    """`AbstractLane.is_reachable_from`."""
    if rows[lane, FORBIDDEN] != 0.0:
        return False
    s, d = local_coordinates(rows, lane, x, y)
    return abs(d) <= 2 * rows[lane, WIDTH] and 0 <= s < rows[lane, LENGTH] + VEHICLE_LENGTH


@njit(cache=True)
def lane_changes(rows: np.ndarray, road: np.ndarray, lane_id: np.ndarray, side: np.ndarray, start: np.ndarray,
                 lanes: np.ndarray, offsets: np.ndarray, points: np.ndarray, headings: np.ndarray, speeds: np.ndarray,
                 searchable: np.ndarray, target_speeds: np.ndarray, entity_lanes: np.ndarray, is_vehicle: np.ndarray,
                 traffic: np.ndarray, deciding: np.ndarray, targets: np.ndarray, followed: np.ndarray,
                 timers: np.ndarray, route_lanes: np.ndarray, params: np.ndarray) -> None:
    """`change_lane_policy` of each traffic vehicle (entity `traffic[n]`) whose `deciding` is set,
    in order, in place on `targets` (target lane rows, before this substep's `follow_road`) and
    `timers`; `followed[n]` is vehicle n's target after its `follow_road`, which replaces
    targets[n] when its turn comes, deciding or not."""
    cache = new_cache(rows.shape[0], rows.shape[0], points.shape[0])  # positions stay put while lanes are chosen
    for n in range(traffic.shape[0]):
        targets[n] = followed[n]
        if not deciding[n]:
            continue
        i, p = traffic[n], params[n]
        lane, target = entity_lanes[i], targets[n]
        if lane != target:  # a lane change under way: abort it if another car is changing into the same lane
            if road[lane] == road[target]:
                for m in range(traffic.shape[0]):
                    j = traffic[m]
                    if m == n or entity_lanes[j] == target or targets[m] != target:
                        continue
                    d, dv = gap_and_closing(rows, lane, i, j, points, headings, speeds)
                    if 0 < d < desired_gap(speeds[i], dv, p[DISTANCE_WANTED], p[TIME_WANTED], p[ACC_MAX_COMFORT],
                                           p[ACC_MIN_COMFORT]):
                        targets[n] = lane
                        break
            continue
        if not p[LANE_CHANGE_DELAY] < timers[n]:
            continue
        timers[n] = 0.0
        for k in range(2):
            candidate = side[lane, k]
            if candidate < 0 or not _reachable(rows, candidate, points[i, 0], points[i, 1]) or abs(speeds[i]) < 1:
                continue
            if _mobil(rows, lane_id, start, lanes, offsets, points, headings, speeds, searchable, target_speeds,
                      entity_lanes, is_vehicle, i, candidate, targets[n], route_lanes[n], p, cache):
                targets[n] = candidate
