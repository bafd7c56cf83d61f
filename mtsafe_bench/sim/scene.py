"""The ego's scene after a step, from which the observation, the reward, the cost and the scripted
drivers' decisions are computed.

Two builders of the same scene: `compiled_scene`, one call of `sim.core.scene.scene` (the default,
wherever the road runs the compiled traffic), and `reference_scene`, the numpy formulas of
`sim.route`, `sim.lanes` and `sim.observation` (the objects simulation, and the reference that
tests/test_scene.py checks the kernel against).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mtsafe_bench.sim import costs, lanes, observation, route
from mtsafe_bench.sim.core import scene as kernel
from mtsafe_bench.sim.costs import time_headway
from mtsafe_bench.sim.geometry import LANE_WIDTH
from mtsafe_bench.sim.lanes import LaneTraffic, lane_traffic
from mtsafe_bench.sim.observation import LOOKAHEAD, Others, build_observation
from mtsafe_bench.sim.route import RouteState
from mtsafe_bench.sim.traffic import route_table


@dataclass(frozen=True)
class Scene:
    """The ego's situation after a step."""

    state: RouteState
    others: Others
    lanes: LaneTraffic
    headway: float  # [s] to the nearest vehicle or obstacle in the ego's path (the proximity cost's)
    observation: np.ndarray | None = None  # computed with the scene (the compiled builder), else None


def _params() -> np.ndarray:
    """The constants of `sim.lanes`, `sim.route`, `sim.observation` and `sim.costs` in the kernel's layout."""
    p = np.zeros(kernel.PARAMS)
    p[kernel.REACH], p[kernel.PATH_MARGIN], p[kernel.PATH_HALF_WIDTH] = lanes.REACH, lanes.PATH_MARGIN, \
        lanes.PATH_HALF_WIDTH
    p[kernel.LANE_WIDTH], p[kernel.CROSSING_RANGE] = LANE_WIDTH, lanes.CROSSING_RANGE
    p[kernel.CONFLICT_RANGE], p[kernel.CONFLICT_DISTANCE] = lanes.CONFLICT_RANGE, lanes.CONFLICT_DISTANCE
    p[kernel.GIVE_WAY_RANGE], p[kernel.OFF_ROAD_MARGIN] = lanes.GIVE_WAY_RANGE, route.OFF_ROAD_MARGIN
    for name in ("SPEED_SCALE", "POSITION_SCALE", "VELOCITY_SCALE", "GOAL_SCALE", "JUNCTION_SCALE", "GAP_SCALE",
                 "HEADWAY_SCALE", "CONFLICT_SCALE", "CLEARANCE_SCALE", "AIM_SCALE"):
        p[getattr(kernel, name)] = getattr(observation, name)
    p[kernel.STANDSTILL] = costs.STANDSTILL
    return p


PARAMS = _params()
CONFLICT_TIMES = np.arange(lanes.PREDICTION_STEP, lanes.CONFLICT_HORIZON + 1e-9, lanes.PREDICTION_STEP)


def reference_scene(env) -> Scene:
    """The scene by the numpy formulas, from highway-env's objects."""
    ego, tracker = env.vehicle, env.tracker
    state = tracker.locate(ego.position, ego.heading)
    entities = [v for v in env.road.vehicles if v is not ego] + env.road.objects
    others = Others(
        positions=np.array([e.position for e in entities]).reshape(-1, 2),
        velocities=np.array([e.velocity for e in entities]).reshape(-1, 2),
        headings=np.array([e.heading for e in entities], dtype=float),
        lengths=np.array([e.LENGTH for e in entities], dtype=float),
        widths=np.array([e.WIDTH for e in entities], dtype=float),
        speeds=np.array([e.speed for e in entities], dtype=float),
    )
    traffic = lane_traffic(state, tracker, ego, env.road.vehicles, others.positions, others.velocities,
                           others.headings, others.lengths, others.widths)
    return Scene(state, others, traffic, time_headway(traffic.headway_gap, ego.speed))


def reference_observation(env, scene: Scene) -> np.ndarray:
    ego = env.vehicle
    return build_observation(scene.state, env.tracker, ego.position, ego.heading, ego.speed, scene.others,
                             scene.lanes, env.config["observed_vehicles"])


def compiled_scene(env, arrays) -> Scene:
    """The scene and its observation in one kernel call (`arrays`: the road's `RoadArrays`)."""
    ego, tracker = env.vehicle, env.tracker
    held = env.road.current_arrays()  # the held arrays, where they still equal the objects
    if held is not None:
        own = env.road.vehicles.index(ego)
        traffic_count = len(held.vehicles) - 1
        entities = np.concatenate((held.body[:own], held.body[own + 1:]))
        start, rows = held.route_table(arrays)
        start = np.concatenate((start[:own], start[own + 1:]))  # the ego's route is empty: its start is the next's
    else:
        vehicles = [v for v in env.road.vehicles if v is not ego]
        traffic_count = len(vehicles)
        entities = np.array([(e.position[0], e.position[1], e.heading, e.speed, e.LENGTH, e.WIDTH)
                             for e in vehicles + env.road.objects], dtype=np.float64).reshape(-1, 6)
        start, rows = route_table(arrays, vehicles)  # all traffic cars: `compiled_vehicles` checked their classes
    positions, headings, speeds = entities[:, :2].copy(), entities[:, 2].copy(), entities[:, 3].copy()
    lengths, widths = entities[:, 4].copy(), entities[:, 5].copy()
    ego_state = np.array([ego.position[0], ego.position[1], ego.heading, ego.speed, ego.LENGTH, ego.WIDTH])
    lane_rows = tracker.lane_rows(arrays.table)
    numbers, exists, leader_gap, leader_closing, follower_gap, follower_closing, ghosts, velocities, obs = kernel.scene(
        arrays.table.rows, lane_rows, tracker.offsets, tracker.nominal, tracker.road_index,
        tracker.sample_progress, tracker.sample_points, tracker.sample_normals, tracker.sample_headings,
        tracker.sample_limits, tracker.give_way_starts, tracker.give_way_ends, tracker.length, ego_state, positions,
        headings, lengths, widths, speeds, traffic_count, start, rows, lanes.CROSSING_TIMES, CONFLICT_TIMES, LOOKAHEAD,
        int(env.config["observed_vehicles"]), PARAMS)
    n = numbers.tolist()
    tracker.road_index = int(n[kernel.ROAD_INDEX])
    state = RouteState(
        road_index=int(n[kernel.ROAD_INDEX]), lane_id=int(n[kernel.LANE_ID]), lanes=int(n[kernel.LANES]),
        longitudinal=n[kernel.LONGITUDINAL], lateral=n[kernel.LATERAL], heading_error=n[kernel.HEADING_ERROR],
        progress=n[kernel.PROGRESS], on_road=bool(n[kernel.ON_ROAD]), speed_limit=n[kernel.ROUTE_SPEED_LIMIT],
    )
    traffic = LaneTraffic(
        exists, leader_gap, leader_closing, follower_gap, follower_closing, n[kernel.PATH_CLEARANCE],
        n[kernel.HEADWAY_GAP], n[kernel.CROSSING_GAP], n[kernel.CROSSING_CLEARANCE], n[kernel.CONFLICT_TIME],
        ghosts,
    )
    others = Others(positions, velocities, headings, lengths, widths, speeds)
    return Scene(state, others, traffic, n[kernel.HEADWAY], obs)
