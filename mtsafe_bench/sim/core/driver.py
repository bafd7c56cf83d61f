"""The scripted driver's searches along the ego's route (`sim.drivers.RuleBasedDriver`), compiled.

Once per action the obstacles (other vehicles and objects within reach, then the crossing ghosts)
are reduced to their progress and lateral offset along the route, their half extent across it, the
cosine of their heading to it and their path margin (`obstacles`); each lane's leader and follower
search is then one pass (`leader`, `follower`). The footprints are the scene kernel's
(`sim.core.scene.footprints`, which the observation uses too); the arithmetic is the numpy formulas'
of the driver before, operation for operation, with libm's sine and cosine: the same bits
(tests/test_core.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mtsafe_bench.sim.core.scene import footprints


@njit(cache=True)
def obstacles(others: np.ndarray, yielding: np.ndarray, ghosts: np.ndarray, ego_x: float, ego_y: float,
              look_range: float, sample_points: np.ndarray, sample_normals: np.ndarray, sample_progress: np.ndarray,
              sample_headings: np.ndarray, path_margin: float, yielding_margin: float) -> tuple:
    """`others` (x, y, heading, length, width, speed per vehicle or object) within `look_range` of the
    ego, then `ghosts` (the same columns), on the route: (count of the others kept, progress, lateral,
    length, speed, half extent across the route, heading cosine, path margin), one row per obstacle.
    A car stopped to give way to the ego (`yielding`) keeps `yielding_margin` instead of `path_margin`."""
    kept = np.empty(others.shape[0], dtype=np.int64)
    count = 0
    for i in range(others.shape[0]):
        dx, dy = others[i, 0] - ego_x, others[i, 1] - ego_y
        if math.sqrt(dx * dx + dy * dy) < look_range:
            kept[count] = i
            count += 1
    rows = np.empty((count + ghosts.shape[0], 6))
    margins = np.empty(count + ghosts.shape[0])
    for n in range(count):
        rows[n] = others[kept[n]]
        margins[n] = yielding_margin if yielding[kept[n]] else path_margin
    for g in range(ghosts.shape[0]):
        rows[count + g] = ghosts[g]
        margins[count + g] = path_margin
    headings, lengths, speeds = rows[:, 2].copy(), rows[:, 3].copy(), rows[:, 5].copy()
    progress, lateral, _, across, route_headings = footprints(rows[:, :2].copy(), headings, lengths, rows[:, 4].copy(),
                                                              sample_points, sample_normals, sample_progress,
                                                              sample_headings)
    return count, progress, lateral, lengths, speeds, across, np.cos(headings - route_headings), margins


@njit(cache=True)
def leader(ahead: np.ndarray, lateral: np.ndarray, across: np.ndarray, margins: np.ndarray, lengths: np.ndarray,
           speeds: np.ndarray, cosines: np.ndarray, ego_lateral: float, ego_width: float, ego_length: float,
           ego_speed: float) -> tuple[float, float]:
    """Bumper gap to the nearest obstacle ahead (`ahead` > 0) whose footprint, widened by its margin,
    reaches the ego's path at `ego_lateral`, and the closing speed; (inf, 0) when none does."""
    best, j = math.inf, -1
    for i in range(len(ahead)):
        if ahead[i] > 0 and not (abs(lateral[i] - ego_lateral) > ego_width / 2 + across[i] + margins[i]):
            gap = ahead[i] - (ego_length + lengths[i]) / 2
            if j < 0 or gap < best:
                best, j = gap, i
    if j < 0:
        return math.inf, 0.0
    return best, ego_speed - speeds[j] * cosines[j]


@njit(cache=True)
def follower(progress: np.ndarray, lateral: np.ndarray, lengths: np.ndarray, speeds: np.ndarray,
             ego_progress: float, centre: float, lane_width: float, ego_length: float) -> tuple[float, float]:
    """Bumper gap to the nearest vehicle at or behind the ego within half a lane of `centre`, and its
    speed; (inf, 0) when there is none."""
    best, j = math.inf, -1
    for i in range(len(progress)):
        if progress[i] <= ego_progress and abs(lateral[i] - centre) < lane_width / 2:
            distance = ego_progress - progress[i]
            if j < 0 or distance < best:
                best, j = distance, i
    if j < 0:
        return math.inf, 0.0
    return best - (ego_length + lengths[j]) / 2, speeds[j]
