"""The right-of-way check of highway-env's `RegulatedRoad` (`is_conflict_possible`) for many pairs
in one compiled call: every vehicle's positions over the prediction horizon at constant speed (a
traffic car along its planned route, the ego in a straight line), then, per pair, whether their
enlarged footprints (1.5 lengths x 0.9 widths) meet at a time they are within a length."""

from __future__ import annotations

import numpy as np
from numba import njit

from mtsafe_bench.sim.core.collisions import rectangles_intersect
from mtsafe_bench.sim.core.lanes import LENGTH, heading_at, local_coordinates, position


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
        i, j = first[k], second[k]
        for t in range(px.shape[1]):
            if np.sqrt((px[j, t] - px[i, t]) ** 2 + (py[j, t] - py[i, t]) ** 2) > lengths[i]:
                continue
            if rectangles_intersect(px[i, t], py[i, t], 1.5 * lengths[i], 0.9 * widths[i], ph[i, t],
                                    px[j, t], py[j, t], 1.5 * lengths[j], 0.9 * widths[j], ph[j, t]):
                out[k] = True
                break
    return out
