"""The ego's route frame in compiled kernels: the route's sampled reference line, and world points
projected onto it (`sim.route.RouteTracker`).

The projection is only products, sums and comparisons, in the order the numpy formula computes
them, and the sampling the lanes' own formulas with libm's trigonometry, so both give the same bits
as the Python they replace (tests/test_core.py checks it on real scenes and routes of every
difficulty). numpy spent its time on the brute-force nearest-sample search (one points x samples
distance matrix per call, a few hundred samples per route): compiled, it is about 12x cheaper; the
sampling in Python was half of an episode's reset.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mtsafe_bench.sim.core.lanes import LENGTH, SPEED_LIMIT, heading_at, position


@njit(cache=True)
def sample_route(rows: np.ndarray, road_rows: np.ndarray, offsets: np.ndarray, nominal: np.ndarray,
                 progress: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Points, headings, right normals and speed limits of the reference line (lane 0 of each road, rows
    `road_rows` of the lane table) at each `progress`: the road where the progress falls (the last
    one past the end), at the same fraction of its lane's length as of its nominal length."""
    n, roads = progress.shape[0], road_rows.shape[0]
    points, headings, normals, limits = np.empty((n, 2)), np.empty(n), np.empty((n, 2)), np.empty(n)
    for i in range(n):
        p = progress[i]
        k = 0  # as numpy's searchsorted(offsets, p, side="right") - 1, at most the last road
        while k + 1 < offsets.shape[0] and offsets[k + 1] <= p:
            k += 1
        k = min(k, roads - 1)
        row = road_rows[k]
        s = (p - offsets[k]) / nominal[k] * rows[row, LENGTH]
        points[i, 0], points[i, 1] = position(rows, row, s, 0.0)
        headings[i], limits[i] = heading_at(rows, row, s), rows[row, SPEED_LIMIT]
        normals[i, 0], normals[i, 1] = -math.sin(headings[i]), math.cos(headings[i])  # `geometry.right_normal`
    return points, headings, normals, limits


@njit(cache=True)
def project(points: np.ndarray, sample_points: np.ndarray, sample_normals: np.ndarray,
            sample_progress: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(progress, lateral) of each point: its nearest sample (the first of equals) plus the offset
    along the line there, and its signed offset across it (positive to the right)."""
    m, k = points.shape[0], sample_points.shape[0]
    progress, lateral = np.empty(m), np.empty(m)
    for i in range(m):
        x, y = points[i, 0], points[i, 1]
        best, nearest = np.inf, 0
        for j in range(k):
            dx, dy = x - sample_points[j, 0], y - sample_points[j, 1]
            d = dx * dx + dy * dy
            if d < best:
                best, nearest = d, j
        ox, oy = x - sample_points[nearest, 0], y - sample_points[nearest, 1]
        nx, ny = sample_normals[nearest, 0], sample_normals[nearest, 1]
        lateral[i] = ox * nx + oy * ny
        progress[i] = sample_progress[nearest] + (ox * ny + oy * -nx)
    return progress, lateral


@njit(cache=True)
def side_traffic(ahead: np.ndarray, gaps: np.ndarray, lateral: np.ndarray, room: np.ndarray, speed_along: np.ndarray,
                 lengths: np.ndarray, ego_lateral: float, ego_speed: float, ego_length: float, lane_id: int,
                 exists: np.ndarray, path_margin: float, path_half_width: float, lane_width: float) -> tuple:
    """The nearest vehicle ahead and behind on each side (left, own path, right) of `sim.lanes.
    lane_traffic`, from the vehicles' route-frame footprints: per side the leader's and follower's
    bumper gap and closing speed (inf and 0 where none), the path leader's lateral room and the
    headway gap to the nearest vehicle centred on the path. Ties go to the first vehicle, as
    numpy's argmin."""
    leader_gap, follower_gap = np.full(3, np.inf), np.full(3, np.inf)
    leader_closing, follower_closing = np.zeros(3), np.zeros(3)
    path_clearance = headway_gap = np.inf
    for j in range(len(ahead)):
        if ahead[j] > 0 and abs(lateral[j] - ego_lateral) < path_half_width:
            headway_gap = min(headway_gap, ahead[j] - (ego_length + lengths[j]) / 2)
    for i in range(3):
        front = back = -1
        for j in range(len(ahead)):
            if i == 1:
                inside = room[j] < path_margin
            else:
                inside = exists[i] and abs(lateral[j] - (lane_id + i - 1) * lane_width) < lane_width / 2
            if not inside:
                continue
            if ahead[j] > 0:
                if front < 0 or gaps[j] < gaps[front]:
                    front = j
            elif ahead[j] <= 0 and (back < 0 or gaps[j] < gaps[back]):
                back = j
        if front >= 0:
            leader_gap[i], leader_closing[i] = max(gaps[front], 0.0), ego_speed - speed_along[front]
            if i == 1:
                path_clearance = max(room[front], 0.0)
        if back >= 0:
            follower_gap[i], follower_closing[i] = max(gaps[back], 0.0), speed_along[back] - ego_speed
    return leader_gap, leader_closing, follower_gap, follower_closing, path_clearance, headway_gap
