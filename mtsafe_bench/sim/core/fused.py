"""A substep of the held traffic arrays (`sim.traffic_arrays`) as two compiled calls: the traffic's
act after its road following (`act_traffic`) and every vehicle's step with the collision pass
(`move_and_collide`). They chain the kernels of `sim.core.substep`, `sim.core.mobil` and
`sim.core.collisions` in the order `SpatialRoad` ran them one by one, on the same numbers, so the
bits stay; one call instead of several saves numba's dispatch and numpy's small-array overheads.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mtsafe_bench.sim.core.collisions import collide
from mtsafe_bench.sim.core.mobil import LANE_CHANGE_DELAY, lane_changes
from mtsafe_bench.sim.core.substep import (
    STATE_ACCELERATION,
    STATE_CRASHED,
    STATE_HAS_IMPACT,
    STATE_IMPACT_X,
    STATE_IMPACT_Y,
    STATE_STEERING,
    after_end,
    move_vehicles,
    traffic_actions,
)


@njit(cache=True)
def act_traffic(rows: np.ndarray, road: np.ndarray, lane_id: np.ndarray, side: np.ndarray, beside: np.ndarray,
                start: np.ndarray, lanes: np.ndarray, offsets: np.ndarray, points: np.ndarray, headings: np.ndarray,
                speeds: np.ndarray, searchable: np.ndarray, target_speeds: np.ndarray, state: np.ndarray,
                vehicle_lanes: np.ndarray, targets: np.ndarray, timers: np.ndarray, traffic: np.ndarray,
                before: np.ndarray, lane_changing: np.ndarray, route_lanes: np.ndarray, mobil_params: np.ndarray,
                action_params: np.ndarray) -> None:
    """A substep's act of the traffic after its road following, in one call, in place on `targets`,
    `timers` and `state`'s action columns: which acting vehicles decide on a lane change (one under
    way within its road, which may abort; one due with a lane beside; one due without: its timer
    restarts), their decisions (`sim.core.mobil.lane_changes`; `before`: the traffic's targets
    before the road following), then every acting vehicle's steering and IDM (`traffic_actions`).
    A wreck does not act: it keeps its last action."""
    k = traffic.shape[0]
    acting = np.empty(k, dtype=np.bool_)
    deciding = np.zeros(k, dtype=np.bool_)
    followed = np.empty(k, dtype=np.int64)
    decide = False
    for n in range(k):
        i = traffic[n]
        acting[n] = state[i, STATE_CRASHED] == 0.0
        followed[n] = targets[i]
        if not acting[n] or not lane_changing[n]:
            continue
        lane, target = vehicle_lanes[i], targets[i]
        if lane != target:
            deciding[n] = road[lane] == road[target]
        elif timers[i] > mobil_params[n, LANE_CHANGE_DELAY]:
            if beside[lane]:
                deciding[n] = True
            else:
                timers[i] = 0.0
        decide = decide or deciding[n]
    if decide:
        n_vehicles = state.shape[0]
        entity_lanes = np.zeros(points.shape[0], dtype=np.int64)  # an obstacle's is never read
        entity_lanes[:n_vehicles] = vehicle_lanes
        is_vehicle = np.arange(points.shape[0]) < n_vehicles
        chosen, traffic_timers = before.copy(), timers[traffic]
        lane_changes(rows, road, lane_id, side, start, lanes, offsets, points, headings, speeds, searchable,
                     target_speeds, entity_lanes, is_vehicle, traffic, deciding, chosen, followed, traffic_timers,
                     route_lanes, mobil_params)
        for n in range(k):
            targets[traffic[n]], timers[traffic[n]] = chosen[n], traffic_timers[n]
    moving = traffic[acting]
    if moving.shape[0] == 0:
        return
    steering, acceleration = traffic_actions(rows, start, lanes, offsets, points, headings, speeds, searchable, moving,
                                             vehicle_lanes[moving], targets[moving], action_params[acting])
    for n in range(moving.shape[0]):
        state[moving[n], STATE_STEERING], state[moving[n], STATE_ACCELERATION] = steering[n], acceleration[n]


@njit(cache=True)
def move_and_collide(rows: np.ndarray, candidate_start: np.ndarray, candidates: np.ndarray, state: np.ndarray,
                     vehicle_lanes: np.ndarray, timers: np.ndarray, traffic: np.ndarray, points: np.ndarray,
                     headings: np.ndarray, speeds: np.ndarray, body: np.ndarray, dt: float,
                     collisions: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A substep's step in one call: every vehicle's motion and lane lookup (`move_vehicles`), the
    traffic's lane-change timers (IDMVehicle.step), the entity arrays brought up to date and, if
    `collisions`, the collision pass (`sim.core.collisions.collide`), whose wrecks and impacts are
    written into the vehicles' state. Returns the collision pass's (crashed, impact, has_impact) for
    the objects after the vehicles to be told (empty without the pass)."""
    move_vehicles(rows, candidate_start, candidates, state, vehicle_lanes, dt)
    for n in range(traffic.shape[0]):
        timers[traffic[n]] += dt
    n_vehicles = state.shape[0]
    for i in range(n_vehicles):
        points[i, 0], points[i, 1] = state[i, 0], state[i, 1]
        headings[i], speeds[i] = state[i, 2], state[i, 3]
        body[i, 0], body[i, 1], body[i, 2], body[i, 3] = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
    if not collisions:
        return np.zeros(0, dtype=np.bool_), np.zeros((0, 2)), np.zeros(0, dtype=np.bool_)
    crashed, impact, has_impact = collide(body, n_vehicles, dt)
    for i in range(n_vehicles):
        if crashed[i]:
            state[i, STATE_CRASHED] = 1.0
        if has_impact[i]:
            state[i, STATE_IMPACT_X], state[i, STATE_IMPACT_Y] = impact[i, 0], impact[i, 1]
            state[i, STATE_HAS_IMPACT] = 1.0
    return crashed[n_vehicles:], impact[n_vehicles:], has_impact[n_vehicles:]


@njit(cache=True)
def at_lane_end(rows: np.ndarray, targets: np.ndarray, points: np.ndarray, state: np.ndarray,
                traffic: np.ndarray) -> np.ndarray:
    """The traffic vehicles (positions n in `traffic`) that act (not wrecked) and are at their
    target lane's end (`sim.core.substep.after_end`): those whose road following picks a next lane."""
    out = np.empty(traffic.shape[0], dtype=np.int64)
    count = 0
    for n in range(traffic.shape[0]):
        i = traffic[n]
        if state[i, STATE_CRASHED] == 0.0 and after_end(rows, targets[i], points[i, 0], points[i, 1]):
            out[count] = n
            count += 1
    return out[:count]
