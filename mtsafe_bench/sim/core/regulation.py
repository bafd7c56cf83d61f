"""The right-of-way check of highway-env's `RegulatedRoad` (`is_conflict_possible`) for many pairs
in one compiled call: every vehicle's positions over the prediction horizon at constant speed (a
traffic car along its planned route, the ego in a straight line), then, per pair, whether their
enlarged footprints (1.5 lengths x 0.9 widths) meet at a time they are within a length."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mtsafe_bench.sim.core.collisions import rectangles_intersect
from mtsafe_bench.sim.core.lanes import LENGTH, PRIORITY, heading_at, local_coordinates, position


@njit(cache=True)
def route_table(road: np.ndarray, lane_id: np.ndarray, road_rows: np.ndarray, road_lanes: np.ndarray,
                lanes: np.ndarray, slots: np.ndarray, spec: np.ndarray, spec_count: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Every traffic vehicle's route as lane rows, concatenated, and where each vehicle's begin
    (`traffic.route_table`'s result; `TrafficVehicle.route_lanes`' rule). Vehicle i is on lane row
    `lanes[i]`; `slots[i]`: its index among the traffic, -1 (no route: the ego). Traffic vehicle t's
    route is `spec[t, :spec_count[t]]`, per planned road its number (-1: not in the network) and the
    lane index asked for there (-1: any, which keeps the current lane's index)."""
    n = lanes.shape[0]
    start = np.empty(n + 1, dtype=np.int64)
    out = np.empty(n + spec_count.sum(), dtype=np.int64)
    k = 0
    for i in range(n):
        start[i] = k
        t = slots[i]
        if t < 0:
            continue
        current = lanes[i]
        out[k] = current
        k += 1
        for j in range(spec_count[t]):
            r = spec[t, j, 0]
            if r == road[current]:
                continue
            if r < 0:
                break
            wanted = lane_id[current] if spec[t, j, 1] < 0 else spec[t, j, 1]
            out[k] = road_rows[r, min(wanted, road_lanes[r] - 1)]
            k += 1
    start[n] = k
    return start, out[:k].copy()


@njit(cache=True)
def predict(rows: np.ndarray, route_start: np.ndarray, route_lanes: np.ndarray, state: np.ndarray,
            times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, y, heading) of each vehicle (state rows: x, y, heading, speed) at each time: along its
    route's lanes (`route_lanes[route_start[i]:route_start[i + 1]]`, the current lane first; an
    empty route: a straight line along its heading)."""
    n, m = state.shape[0], times.shape[0]
    px, py, ph = np.empty((n, m)), np.empty((n, m)), np.empty((n, m))
    for i in range(n):
        x, y, heading, speed = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
        first, last = route_start[i], route_start[i + 1]
        if first == last:
            vx, vy = speed * np.cos(heading), speed * np.sin(heading)
            for t in range(m):
                px[i, t], py[i, t], ph[i, t] = x + vx * times[t], y + vy * times[t], heading
            continue
        s0 = local_coordinates(rows, route_lanes[first], x, y)[0]
        for t in range(m):
            s, k = s0 + speed * times[t], first
            while k < last - 1 and s > rows[route_lanes[k], LENGTH]:
                s -= rows[route_lanes[k], LENGTH]
                k += 1
            px[i, t], py[i, t] = position(rows, route_lanes[k], s, 0.0)
            ph[i, t] = heading_at(rows, route_lanes[k], s)
    return px, py, ph


@njit(cache=True)
def conflicts(px: np.ndarray, py: np.ndarray, ph: np.ndarray, lengths: np.ndarray, widths: np.ndarray,
              first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """`FastRoad.is_conflict_possible` of each pair (first[k], second[k])."""
    out = np.zeros(first.shape[0], dtype=np.bool_)
    for k in range(first.shape[0]):
        out[k] = conflict_possible(px, py, ph, lengths, widths, first[k], second[k])
    return out


@njit(cache=True)
def conflict_possible(px: np.ndarray, py: np.ndarray, ph: np.ndarray, lengths: np.ndarray, widths: np.ndarray,
                      i: int, j: int) -> bool:
    """Whether vehicles i and j's predicted footprints meet at a time they are within i's length."""
    for t in range(px.shape[1]):
        if np.sqrt((px[j, t] - px[i, t]) ** 2 + (py[j, t] - py[i, t]) ** 2) > lengths[i]:
            continue
        if rectangles_intersect(px[i, t], py[i, t], 1.5 * lengths[i], 0.9 * widths[i], ph[i, t],
                                px[j, t], py[j, t], 1.5 * lengths[j], 0.9 * widths[j], ph[j, t]):
            return True
    return False


@njit(cache=True)
def _blocks(state: np.ndarray, lengths: np.ndarray, widths: np.ndarray, v: int, o: int) -> bool:
    """`traffic.blocks`: vehicle v is ahead of o and within o's width of o's heading line."""
    ox, oy = state[v, 0] - state[o, 0], state[v, 1] - state[o, 1]
    c, s = math.cos(state[o, 2]), math.sin(state[o, 2])
    return ox * c + oy * s > 0 and abs(-ox * s + oy * c) < (widths[o] + lengths[v]) / 2


@njit(cache=True)
def _front_distance(state: np.ndarray, a: int, b: int) -> float:
    """`portable.front_distance`: b's offset along a's heading."""
    return math.cos(state[a, 2]) * (state[b, 0] - state[a, 0]) + math.sin(state[a, 2]) * (state[b, 1] - state[a, 1])


@njit(cache=True)
def _yielder(rows: np.ndarray, junction: np.ndarray, state: np.ndarray, lengths: np.ndarray, widths: np.ndarray,
             lanes: np.ndarray, is_ego: np.ndarray, i: int, j: int) -> int:
    """`FastRoad.yielding_vehicle` of vehicles i and j, then highway-env's priorities (lane priority,
    then the vehicle behind)."""
    if is_ego[i] and _blocks(state, lengths, widths, j, i) and not _blocks(state, lengths, widths, i, j):
        return i
    if is_ego[j] and _blocks(state, lengths, widths, i, j) and not _blocks(state, lengths, widths, j, i):
        return j
    inside_i, inside_j = junction[lanes[i]], junction[lanes[j]]
    if inside_i and is_ego[i]:
        return j
    if inside_j and is_ego[j]:
        return i
    if inside_i != inside_j:
        return j if inside_i else i
    if rows[lanes[i], PRIORITY] > rows[lanes[j], PRIORITY]:
        return j
    if rows[lanes[i], PRIORITY] < rows[lanes[j], PRIORITY]:
        return i
    return i if _front_distance(state, i, j) > _front_distance(state, j, i) else j


@njit(cache=True)
def yielding_vehicles(rows: np.ndarray, junction: np.ndarray, state: np.ndarray, lengths: np.ndarray,
                      widths: np.ndarray, lanes: np.ndarray, is_ego: np.ndarray, route_start: np.ndarray,
                      route_lanes: np.ndarray, times: np.ndarray, horizon: float) -> np.ndarray:
    """`FastRoad._enforce_road_rules`' conflict pass in one call: of every pair closer than their
    reaches (|speed| x `horizon` + length each), those whose predictions conflict, and of each such
    pair the one that gives way. `state` rows: x, y, heading, speed; `junction`: per lane row,
    whether its road is inside a junction. Returns, per vehicle, whether it gives way to another."""
    n = state.shape[0]
    reach = np.empty(n)
    for i in range(n):
        reach[i] = abs(state[i, 3]) * horizon + lengths[i]
    px, py, ph = predict(rows, route_start, route_lanes, state, times)
    gives_way = np.zeros(n, dtype=np.bool_)
    for i in range(n - 1):
        for j in range(i + 1, n):
            dx, dy = state[i, 0] - state[j, 0], state[i, 1] - state[j, 1]
            if not math.sqrt(dx * dx + dy * dy) < reach[i] + reach[j]:
                continue
            if conflict_possible(px, py, ph, lengths, widths, i, j):
                gives_way[_yielder(rows, junction, state, lengths, widths, lanes, is_ego, i, j)] = True
    return gives_way
