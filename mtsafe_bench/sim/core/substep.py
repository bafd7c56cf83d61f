"""One simulation substep of every vehicle as two compiled calls: the traffic's actions (lane
keeping and IDM, `traffic_actions`) and every vehicle's motion and lane lookup (`move_vehicles`).

They follow highway-env's `IDMVehicle.act` (its steering control, its neighbour search on the
current and the target lane, IDM, the clips) and `Vehicle.step` (with the project's no-reversing
clamp and the nearby-first lane lookup of `sim.traffic.LocalLaneLookup`) operation by operation.
Their trigonometry is libm's where highway-env's is numpy's, and the two differ in the last bit of
some results (numpy's SIMD arcsin, arctan, tan, pow), so a scene drifts from the object
simulation's within seconds: the same simulator, not the same bits (docs/performance.md).
"""

from __future__ import annotations

import math

import numpy as np
from highway_env.road.road import RoadNetwork
from numba import njit

from mtsafe_bench.sim.core.dynamics import clamp_action, idm_acceleration, integrate, not_zero
from mtsafe_bench.sim.core.lanes import (
    LENGTH,
    SPEED_LIMIT,
    VEHICLE_LENGTH,
    LaneTable,
    distance_with_heading,
    heading_at,
    local_coordinates,
    wrap_to_pi,
)
from mtsafe_bench.sim.core.search import cached_neighbours, new_cache

LANE_LOOKUP_REACH = 4.0  # AbstractLane.DEFAULT_WIDTH: a nearby lane farther than this, and the whole map is searched


def lane_candidates(network: RoadNetwork, table: LaneTable) -> tuple[np.ndarray, np.ndarray]:
    """Per lane row, the rows `LocalLaneLookup` tries first (its road's lanes, then those of the
    roads leaving its end, in the network's order), as (start, rows) of a ragged array."""
    start, rows = [0], []
    for _from, _to, _ in table.keys:
        roads = [(_from, _to)] + [(_to, nxt) for nxt in network.graph.get(_to, {})]
        rows += [table.index[(a, b, i)] for a, b in roads for i in range(len(network.graph[a][b]))]
        start.append(len(rows))
    return np.array(start, dtype=np.int64), np.array(rows, dtype=np.int64)


@njit(cache=True)
def _clip(x: float, low: float, high: float) -> float:
    return min(max(x, low), high)


@njit(cache=True)
def steering_control(rows: np.ndarray, lane: int, x: float, y: float, heading: float, speed: float, length: float,
                     tau_pursuit: float, kp_lateral: float, kp_heading: float, max_steering: float) -> float:
    """`ControlledVehicle.steering_control`: pursue the lane centre a short time ahead."""
    s, d = local_coordinates(rows, lane, x, y)
    future_heading = heading_at(rows, lane, s + speed * tau_pursuit)
    heading_command = math.asin(_clip(-kp_lateral * d / not_zero(speed), -1.0, 1.0))
    heading_ref = future_heading + _clip(heading_command, -math.pi / 4, math.pi / 4)
    heading_rate = kp_heading * wrap_to_pi(heading_ref - heading)
    slip = math.asin(_clip(length / 2 / not_zero(speed) * heading_rate, -1.0, 1.0))
    return _clip(math.atan(2 * math.tan(slip)), -max_steering, max_steering)


@njit(cache=True)
def gap_and_closing(rows: np.ndarray, lane: int, i: int, j: int, points: np.ndarray, headings: np.ndarray,
                    speeds: np.ndarray) -> tuple[float, float]:
    """Object j's distance ahead of object i along `lane` (`lane_distance_to`) and their closing
    speed, (v_i - v_j) projected on i's heading (`desired_gap`'s dv)."""
    gap = (local_coordinates(rows, lane, points[j, 0], points[j, 1])[0]
           - local_coordinates(rows, lane, points[i, 0], points[i, 1])[0])
    c, s = math.cos(headings[i]), math.sin(headings[i])
    dv = ((speeds[i] * c - speeds[j] * math.cos(headings[j])) * c
          + (speeds[i] * s - speeds[j] * math.sin(headings[j])) * s)
    return gap, dv


@njit(cache=True)
def idm_behind(rows: np.ndarray, lane: int, i: int, front: int, points: np.ndarray, headings: np.ndarray,
               speeds: np.ndarray, target_speed: float, p: np.ndarray) -> float:
    """IDM of object i behind `front` (-1: none); the gap is measured along `lane` (i's current
    lane); `p`: delta, comfortable acceleration and braking, distance and time wanted (those of the
    vehicle whose model it is: in MOBIL, not always i's)."""
    gap = dv = 0.0
    if front >= 0:
        gap, dv = gap_and_closing(rows, lane, i, front, points, headings, speeds)
    return idm_acceleration(speeds[i], target_speed, rows[lane, SPEED_LIMIT], p[0], p[1], p[2], p[3], p[4],
                            front >= 0, gap, dv)


@njit(cache=True)
def after_end(rows: np.ndarray, lane: int, x: float, y: float) -> bool:
    """`AbstractLane.after_end` of a vehicle at (x, y) on lane row `lane`: within half a car of the
    lane's end or past it, where highway-env's `follow_road` picks the next lane."""
    return local_coordinates(rows, lane, x, y)[0] > rows[lane, LENGTH] - VEHICLE_LENGTH / 2


# columns of `traffic_actions`' parameters, one row per vehicle
TARGET_SPEED, DELTA, ACC_MAX_COMFORT, ACC_MIN_COMFORT, DISTANCE_WANTED, TIME_WANTED, ACC_MAX = range(7)
LENGTH_, TAU_PURSUIT, KP_LATERAL, KP_HEADING, MAX_STEERING = range(7, 12)
PARAMETERS = 12


@njit(cache=True)
def traffic_actions(rows: np.ndarray, start: np.ndarray, lanes: np.ndarray, offsets: np.ndarray, points: np.ndarray,
                    headings: np.ndarray, speeds: np.ndarray, searchable: np.ndarray, vehicles: np.ndarray,
                    lane: np.ndarray, target: np.ndarray, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Steering and acceleration of the traffic vehicles `vehicles` (rows of points): steer onto the
    target lane; IDM behind the front vehicle of the current lane and, during a lane change, of the
    target lane too (the smaller); both clipped as highway-env clips them."""
    k = vehicles.shape[0]
    steering, acceleration = np.empty(k), np.empty(k)
    slot, cache, used = new_cache(rows.shape[0], 2 * k, points.shape[0])
    for n in range(k):
        i, p = vehicles[n], params[n]
        x, y = points[i, 0], points[i, 1]
        steer = steering_control(rows, target[n], x, y, headings[i], speeds[i], p[LENGTH_], p[TAU_PURSUIT],
                                 p[KP_LATERAL], p[KP_HEADING], p[MAX_STEERING])
        steering[n] = _clip(steer, -p[MAX_STEERING], p[MAX_STEERING])
        front = cached_neighbours(rows, start, lanes, offsets, lane[n], x, y, i, points, searchable, slot, cache,
                                  used)[0]
        a = idm_behind(rows, lane[n], i, front, points, headings, speeds, p[0], p[1:6])
        if target[n] != lane[n]:
            front = cached_neighbours(rows, start, lanes, offsets, target[n], x, y, i, points, searchable, slot,
                                      cache, used)[0]
            a = min(a, idm_behind(rows, lane[n], i, front, points, headings, speeds, p[0], p[1:6]))
        acceleration[n] = _clip(a, -p[ACC_MAX], p[ACC_MAX])
    return steering, acceleration


# columns of `move_vehicles`' state, one row per vehicle
(STATE_X, STATE_Y, STATE_HEADING, STATE_SPEED, STATE_ACCELERATION, STATE_STEERING, STATE_LENGTH, STATE_CRASHED,
 STATE_MIN_SPEED, STATE_MAX_SPEED, STATE_IMPACT_X, STATE_IMPACT_Y, STATE_HAS_IMPACT) = range(13)
STATE_COLUMNS = 13


@njit(cache=True)
def move_vehicles(rows: np.ndarray, candidate_start: np.ndarray, candidates: np.ndarray, state: np.ndarray,
                  lane: np.ndarray, dt: float) -> None:
    """`Vehicle.step` of every vehicle, in place on `state` (one row per vehicle: x, y, heading,
    speed, acceleration, steering, length, crashed, min speed, max speed, impact x, impact y, has
    impact; the clamped acceleration and steering are written back, as highway-env writes them to
    the action), then each one's lane looked up: the nearest of its candidates, else of all lanes."""
    for i in range(state.shape[0]):
        r = state[i]
        acceleration, steering = clamp_action(r[3], r[4], r[5], r[7] != 0.0, r[8], r[9], dt)
        x, y, heading, speed = integrate(r[0], r[1], r[2], r[3], acceleration, steering, r[6], dt)
        if r[12] != 0.0:  # the impact of last step's collision: pushed apart, wrecked
            x, y = x + r[10], y + r[11]
            r[7], r[12] = 1.0, 0.0
        r[0], r[1], r[2], r[3], r[4], r[5] = x, y, heading, speed, acceleration, steering
        best, best_lane = np.inf, -1
        for k in range(candidate_start[lane[i]], candidate_start[lane[i] + 1]):
            d = distance_with_heading(rows, candidates[k], x, y, heading)
            if d < best:
                best, best_lane = d, candidates[k]
        if best_lane < 0 or best > LANE_LOOKUP_REACH:
            best, best_lane = np.inf, -1
            for k in range(rows.shape[0]):
                d = distance_with_heading(rows, k, x, y, heading)
                if d < best:
                    best, best_lane = d, k
        lane[i] = best_lane
