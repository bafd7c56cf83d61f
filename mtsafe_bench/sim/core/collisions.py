"""highway-env's collision test (`RoadObject._is_colliding`): a circle pre-check, then the
separating-axis test of two rectangles swept by their displacement over the step, as one compiled
kernel with the same loop, early exit and translation vector."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def rectangle(x: float, y: float, heading: float, length: float, width: float) -> np.ndarray:
    """The closed polygon (5 x 2, first corner repeated) of `RoadObject.polygon`."""
    c, s = math.cos(heading), math.sin(heading)
    corners = np.empty((5, 2))
    local = ((-length / 2, -width / 2), (-length / 2, width / 2), (length / 2, width / 2), (length / 2, -width / 2))
    for k in range(4):
        px, py = local[k]
        corners[k, 0] = c * px - s * py + x
        corners[k, 1] = s * px + c * py + y
    corners[4] = corners[0]
    return corners


@njit(cache=True)
def _project(polygon: np.ndarray, nx: float, ny: float) -> tuple[float, float]:
    low, high = np.inf, -np.inf
    for k in range(polygon.shape[0]):
        p = polygon[k, 0] * nx + polygon[k, 1] * ny
        low, high = min(low, p), max(high, p)
    return low, high


@njit(cache=True)
def _interval_distance(min_a: float, max_a: float, min_b: float, max_b: float) -> float:
    return min_b - max_a if min_a < min_b else min_a - max_b


@njit(cache=True)
def polygons_intersecting(a: np.ndarray, b: np.ndarray, dax: float, day: float, dbx: float,
                          dby: float) -> tuple[bool, bool, float, float]:
    """`utils.are_polygons_intersecting`: (intersecting, will intersect within the displacement,
    translation x, y that separates them; zero unless they will intersect)."""
    intersecting = will_intersect = True
    min_distance = np.inf
    ax = ay = 0.0
    for polygon in (a, b):
        stop = False
        for k in range(polygon.shape[0] - 1):
            nx, ny = -polygon[k + 1, 1] + polygon[k, 1], polygon[k + 1, 0] - polygon[k, 0]
            norm = math.sqrt(nx * nx + ny * ny)
            nx, ny = nx / norm, ny / norm
            min_a, max_a = _project(a, nx, ny)
            min_b, max_b = _project(b, nx, ny)
            if _interval_distance(min_a, max_a, min_b, max_b) > 0:
                intersecting = False
            velocity = nx * (dax - dbx) + ny * (day - dby)
            if velocity < 0:
                min_a += velocity
            else:
                max_a += velocity
            distance = _interval_distance(min_a, max_a, min_b, max_b)
            if distance > 0:
                will_intersect = False
            if not intersecting and not will_intersect:
                stop = True
                break
            if abs(distance) < min_distance:
                min_distance = abs(distance)
                cx = (a[0, 0] + a[1, 0] + a[2, 0] + a[3, 0]) / 4 - (b[0, 0] + b[1, 0] + b[2, 0] + b[3, 0]) / 4
                cy = (a[0, 1] + a[1, 1] + a[2, 1] + a[3, 1]) / 4 - (b[0, 1] + b[1, 1] + b[2, 1] + b[3, 1]) / 4
                sign = 1.0 if cx * nx + cy * ny > 0 else -1.0
                ax, ay = sign * nx, sign * ny
        if stop:
            break
    if will_intersect:
        return intersecting, True, min_distance * ax, min_distance * ay
    return intersecting, False, 0.0, 0.0


@njit(cache=True)
def colliding(x1: float, y1: float, h1: float, v1: float, l1: float, w1: float, x2: float, y2: float, h2: float,
              v2: float, l2: float, w2: float, dt: float) -> tuple[bool, bool, float, float]:
    """`RoadObject._is_colliding` of object 1 with object 2 over a step `dt` (speeds along headings)."""
    diagonal1, diagonal2 = math.sqrt(l1 * l1 + w1 * w1), math.sqrt(l2 * l2 + w2 * w2)
    if math.sqrt((x2 - x1) ** 2 + (y2 - y1) ** 2) > (diagonal1 + diagonal2) / 2 + v1 * dt:
        return False, False, 0.0, 0.0
    return polygons_intersecting(rectangle(x1, y1, h1, l1, w1), rectangle(x2, y2, h2, l2, w2),
                                 v1 * math.cos(h1) * dt, v1 * math.sin(h1) * dt,
                                 v2 * math.cos(h2) * dt, v2 * math.sin(h2) * dt)


@njit(cache=True)
def _corner_inside(x1: float, y1: float, l1: float, w1: float, a1: float, x2: float, y2: float, l2: float, w2: float,
                   a2: float) -> bool:
    """`utils.has_corner_inside`: a corner, edge midpoint or the centre of rectangle 1 lies in
    rectangle 2 (tested as highway-env tests it: the offset rotated by +a2)."""
    c1, s1 = math.cos(a1), math.sin(a1)
    c2, s2 = math.cos(a2), math.sin(a2)
    hl, hw = l1 / 2, w1 / 2
    points = ((-hl, -hw), (-hl, hw), (hl, hw), (hl, -hw), (0.0, 0.0), (-hl, 0.0), (hl, 0.0), (0.0, -hw), (0.0, hw))
    for k in range(9):
        px, py = points[k]
        wx, wy = c1 * px - s1 * py + x1, s1 * px + c1 * py + y1
        dx, dy = wx - x2, wy - y2
        ux, uy = c2 * dx - s2 * dy, s2 * dx + c2 * dy
        if -l2 / 2 <= ux <= l2 / 2 and -w2 / 2 <= uy <= w2 / 2:
            return True
    return False


@njit(cache=True)
def rectangles_intersect(x1: float, y1: float, l1: float, w1: float, a1: float, x2: float, y2: float, l2: float,
                         w2: float, a2: float) -> bool:
    """`utils.rotated_rectangles_intersect`, the right-of-way check's footprint test."""
    return (_corner_inside(x1, y1, l1, w1, a1, x2, y2, l2, w2, a2)
            or _corner_inside(x2, y2, l2, w2, a2, x1, y1, l1, w1, a1))


@njit(cache=True)
def collide(state: np.ndarray, vehicles: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`SpatialRoad.step`'s collision pass in one call: every pair of vehicles (i < j, in order)
    whose reach over the step (half diagonal + |speed| dt) can meet, then every vehicle against
    every obstacle, each through `colliding` and highway-env's `handle_collisions` rule (vehicles
    share the separating translation, an obstacle's goes all to the vehicle; overlapping objects are
    both wrecked). `state` rows: x, y, heading, speed, length, width; the first `vehicles` rows are
    vehicles, the others obstacles. Returns which rows are wrecked now, and each vehicle's impact
    for its next step (and whether it has one); a later pair overwrites an earlier pair's impact."""
    m = state.shape[0]
    crashed = np.zeros(m, dtype=np.bool_)
    impact = np.zeros((m, 2))
    has_impact = np.zeros(m, dtype=np.bool_)
    reach = np.empty(vehicles)
    for i in range(vehicles):
        reach[i] = math.sqrt(state[i, 4] ** 2 + state[i, 5] ** 2) / 2 + abs(state[i, 3]) * dt
    for i in range(vehicles):
        for j in range(i + 1, vehicles):
            # indexed, as the lane helpers index their table (no row views in the pairs loop)
            if math.sqrt((state[i, 0] - state[j, 0]) ** 2 + (state[i, 1] - state[j, 1]) ** 2) < reach[i] + reach[j]:
                _handle(state, i, j, False, dt, crashed, impact, has_impact)
    for i in range(vehicles):
        for j in range(vehicles, m):
            _handle(state, i, j, True, dt, crashed, impact, has_impact)
    return crashed, impact, has_impact


@njit(cache=True)
def _handle(state: np.ndarray, i: int, j: int, obstacle: bool, dt: float, crashed: np.ndarray, impact: np.ndarray,
            has_impact: np.ndarray) -> None:
    a, b = state[i], state[j]
    intersecting, will, tx, ty = colliding(a[0], a[1], a[2], a[3], a[4], a[5], b[0], b[1], b[2], b[3], b[4], b[5], dt)
    if will:
        if obstacle:
            impact[i, 0], impact[i, 1], has_impact[i] = tx, ty, True
        else:
            impact[i, 0], impact[i, 1], has_impact[i] = tx / 2, ty / 2, True
            impact[j, 0], impact[j, 1], has_impact[j] = -tx / 2, -ty / 2, True
    if intersecting:
        crashed[i] = crashed[j] = True
