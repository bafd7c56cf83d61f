"""Lane geometry as one float array: highway-env's `StraightLane` and `CircularLane` of a
`RoadNetwork`, one row per lane, so compiled kernels project any point on any lane without Python.

The kernels reproduce the lane classes' formulas (`local_coordinates`, `position`, `heading_at`,
`distance_with_heading`, `on_lane`) operation by operation, so they agree to rounding; every lane
of every layout is checked against them (tests/test_core.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import CircularLane, SineLane, StraightLane
from highway_env.road.road import LaneIndex, RoadNetwork
from numba import njit

STRAIGHT, CIRCULAR = 0.0, 1.0
# columns of the lane table
KIND, X0, Y0, A, B, SIGN, LENGTH, WIDTH, HEADING, SPEED_LIMIT, PRIORITY, FORBIDDEN = range(12)
X_MIN, X_MAX, Y_MIN, Y_MAX = range(12, 16)  # a box around every point that `on_lane` can accept (`near_lane`)
COLUMNS = 16
VEHICLE_LENGTH = 5.0  # AbstractLane.VEHICLE_LENGTH: the margin of on_lane beyond each end
BOX_REACH = 3.0  # [m] beyond the lane's half width: the neighbour search's margin (1 m) and room for rounding


@dataclass(frozen=True)
class LaneTable:
    """The lanes of a network: `rows[i]` describes lane `keys[i]` (a highway-env lane index).

    A straight lane keeps its start (X0, Y0), unit direction (A, B) and heading; a circular one its
    centre (X0, Y0), radius (A), start phase (B) and SIGN (+1 clockwise in highway-env's sense, -1
    otherwise); both their length, width, speed limit, priority and whether changing into them is
    forbidden. `successors[i]` lists the rows of the lanes of every road leaving lane i's end.
    """

    keys: tuple[LaneIndex, ...]
    rows: np.ndarray  # (n, COLUMNS) float64
    index: dict[LaneIndex, int]

    @classmethod
    def from_network(cls, network: RoadNetwork) -> LaneTable:
        keys, rows = [], []
        for start, nexts in network.graph.items():
            for end, lanes in nexts.items():
                for i, lane in enumerate(lanes):
                    keys.append((start, end, i))
                    rows.append(_row(lane))
        return cls(tuple(keys), np.array(rows, dtype=np.float64).reshape(-1, COLUMNS),
                   {key: i for i, key in enumerate(keys)})

    def __len__(self) -> int:
        return len(self.keys)


def _row(lane) -> list[float]:
    row = [0.0] * COLUMNS
    # highway-env's classes or subclasses that keep their geometry (`sim.portable`'s round alike on any CPU)
    straight = isinstance(lane, StraightLane) and not isinstance(lane, SineLane)
    if straight:
        row[KIND], (row[X0], row[Y0]), (row[A], row[B]) = STRAIGHT, lane.start, lane.direction
        row[HEADING], row[SIGN] = lane.heading, 1.0
    elif isinstance(lane, CircularLane):
        row[KIND], (row[X0], row[Y0]) = CIRCULAR, lane.center
        row[A], row[B], row[SIGN] = lane.radius, lane.start_phase, float(lane.direction)
    else:
        raise TypeError(f"the array core knows straight and circular lanes, not {type(lane).__name__}")
    row[LENGTH], row[WIDTH], row[SPEED_LIMIT] = lane.length, lane.width, lane.speed_limit
    row[PRIORITY], row[FORBIDDEN] = lane.priority, float(lane.forbidden)
    reach = lane.width / 2 + BOX_REACH
    if straight:  # the centre line from VEHICLE_LENGTH before the start to as far past the end
        ends = np.array([lane.start - VEHICLE_LENGTH * lane.direction,
                         lane.start + (lane.length + VEHICLE_LENGTH) * lane.direction])
        (row[X_MIN], row[Y_MIN]), (row[X_MAX], row[Y_MAX]) = ends.min(axis=0) - reach, ends.max(axis=0) + reach
    else:  # the whole circle
        radius = lane.radius + reach
        row[X_MIN], row[X_MAX] = lane.center[0] - radius, lane.center[0] + radius
        row[Y_MIN], row[Y_MAX] = lane.center[1] - radius, lane.center[1] + radius
    return row


@njit(cache=True)
def wrap_to_pi(x: float) -> float:
    """highway-env's `utils.wrap_to_pi` (Python's float modulo: the result takes the divisor's sign)."""
    return ((x + math.pi) % (2 * math.pi)) - math.pi


@njit(cache=True)
def local_coordinates(rows: np.ndarray, lane: int, x: float, y: float) -> tuple[float, float]:
    """(longitudinal, lateral) of a point in a lane's frame."""
    dx, dy = x - rows[lane, X0], y - rows[lane, Y0]
    a, b = rows[lane, A], rows[lane, B]
    if rows[lane, KIND] == STRAIGHT:
        return dx * a + dy * b, dx * -b + dy * a
    phi = math.atan2(dy, dx)
    phi = b + wrap_to_pi(phi - b)
    radius = math.sqrt(dx * dx + dy * dy)
    return rows[lane, SIGN] * (phi - b) * a, rows[lane, SIGN] * (a - radius)


@njit(cache=True)
def position(rows: np.ndarray, lane: int, s: float, d: float) -> tuple[float, float]:
    """World position of (longitudinal, lateral) on a lane."""
    x0, y0, a, b = rows[lane, X0], rows[lane, Y0], rows[lane, A], rows[lane, B]
    if rows[lane, KIND] == STRAIGHT:
        return x0 + s * a + d * -b, y0 + s * b + d * a
    sign = rows[lane, SIGN]
    phi = sign * s / a + b
    scale = a - d * sign
    return x0 + scale * math.cos(phi), y0 + scale * math.sin(phi)


@njit(cache=True)
def heading_at(rows: np.ndarray, lane: int, s: float) -> float:
    if rows[lane, KIND] == STRAIGHT:
        return rows[lane, HEADING]
    sign = rows[lane, SIGN]
    return sign * s / rows[lane, A] + rows[lane, B] + math.pi / 2 * sign


@njit(cache=True)
def distance_with_heading(rows: np.ndarray, lane: int, x: float, y: float, heading: float) -> float:
    """highway-env's lane-lookup distance: lateral offset, distance beyond either end, heading error."""
    s, d = local_coordinates(rows, lane, x, y)
    angle = abs(wrap_to_pi(heading - heading_at(rows, lane, s)))
    return abs(d) + max(s - rows[lane, LENGTH], 0.0) + max(-s, 0.0) + angle


@njit(cache=True)
def near_lane(rows: np.ndarray, lane: int, x: float, y: float) -> bool:
    """Whether (x, y) lies in the lane's box: `on_lane` with a margin up to BOX_REACH - 1 m accepts
    no point outside it, so a search may skip the projection of those (the same result, cheaper).
    Bitwise `&`, not `and`: the chained branches kept numba's callers from inlining it (about 3x slower)."""
    return (rows[lane, X_MIN] <= x) & (x <= rows[lane, X_MAX]) & (rows[lane, Y_MIN] <= y) & (y <= rows[lane, Y_MAX])


@njit(cache=True)
def on_lane(rows: np.ndarray, lane: int, s: float, d: float, margin: float) -> bool:
    return ((abs(d) <= rows[lane, WIDTH] / 2 + margin) & (s >= -VEHICLE_LENGTH)
            & (s < rows[lane, LENGTH] + VEHICLE_LENGTH))  # `&`: as `near_lane`


@njit(cache=True)
def distances_with_heading(rows: np.ndarray, x: float, y: float, heading: float) -> np.ndarray:
    """`distance_with_heading` of the point to every lane of the table, in the table's order."""
    out = np.empty(rows.shape[0])
    for lane in range(rows.shape[0]):
        out[lane] = distance_with_heading(rows, lane, x, y, heading)
    return out
