"""The ego's route frame in a compiled kernel: world points projected onto the route's sampled
reference line (`sim.route.RouteTracker`).

Only products, sums and comparisons, in the order the numpy formula computes them, so both give
the same bits (tests/test_core.py checks it on real scenes of every task). numpy spent its time on
the brute-force nearest-sample search (one points x samples distance matrix per call, a few
hundred samples per route): compiled, it is about 12x cheaper.
"""

from __future__ import annotations

import numpy as np
from numba import njit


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
