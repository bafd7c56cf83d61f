"""The fixed-size observation shared by all nine tasks: its layout, and its numpy formulas.

highway-env's Kinematics observation goes through pandas (~4 ms a step, field notes) and is not in
the ego frame; this one is identical in layout for every task, so that one multi-task policy runs
on all of them. `build_observation` is the reference; the env computes the same bits with the
scene in one compiled call (`sim.core.scene`, checked in tests/test_scene.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.observation import ObservationType

from mtsafe_bench.sim.costs import time_headway
from mtsafe_bench.sim.geometry import LANE_WIDTH
from mtsafe_bench.sim.lanes import LaneTraffic
from mtsafe_bench.sim.route import RouteState, RouteTracker

LOOKAHEAD = np.array([10.0, 25.0, 50.0])  # [m] route heading change sampled this far ahead
SPEED_SCALE = 40.0  # [m/s]
POSITION_SCALE = 60.0  # [m] also the perception radius
VELOCITY_SCALE = 20.0  # [m/s]
GOAL_SCALE = 500.0  # [m]
JUNCTION_SCALE = 100.0  # [m]
GAP_SCALE = 60.0  # [m] the reach of the lane search (1 means nothing there)
HEADWAY_SCALE = 3.0  # [s]
CONFLICT_SCALE = 4.25  # [s] lanes.CONFLICT_HORIZON + one prediction step: 1 means none, a conflict reads < 1
CLEARANCE_SCALE = 1.0  # [m] lanes.PATH_MARGIN
AIM_SCALE = 30.0  # [m]
VEHICLE_FEATURES = ("presence", "x", "y", "vx", "vy", "sin_h", "cos_h")
EGO_FEATURES = (
    "speed", "lateral_offset", "sin_heading_error", "cos_heading_error", "on_road", "speed_limit",
    "left_room", "right_room",
)
ROUTE_FEATURES = tuple(f"{f}_{int(d)}m" for d in LOOKAHEAD for f in ("sin_turn", "cos_turn")) + (
    "speed_limit_ahead", "give_way_distance", "goal_distance",
)
LANE_FEATURES = (
    "path_gap", "path_closing", "path_headway", "path_closing_rate", "path_clearance", "path_follower_gap",
    "path_follower_closing",
    *(f"{side}_{f}" for side in ("left", "right")
      for f in ("lane", "leader_gap", "leader_closing", "follower_gap", "follower_closing")),
    "crossing_gap", "crossing_clearance", "conflict_time", "aim_x", "aim_y",
)


def feature_names(observed_vehicles: int) -> list[str]:
    """Names of the observation's entries, in order (for datasets and docs)."""
    names = list(EGO_FEATURES) + list(ROUTE_FEATURES) + list(LANE_FEATURES)
    for i in range(observed_vehicles):
        names += [f"vehicle{i}_{f}" for f in VEHICLE_FEATURES]
    return names


@dataclass(frozen=True)
class Others:
    """Every other vehicle and obstacle: world positions, velocities, headings, lengths, widths, speeds."""

    positions: np.ndarray
    velocities: np.ndarray
    headings: np.ndarray
    lengths: np.ndarray
    widths: np.ndarray
    speeds: np.ndarray


def build_observation(
    state: RouteState,
    tracker: RouteTracker,
    ego_position: np.ndarray,
    ego_heading: float,
    ego_speed: float,
    others: Others,
    lanes: LaneTraffic,
    observed_vehicles: int,
) -> np.ndarray:
    lanes_left = state.lane_id * LANE_WIDTH + LANE_WIDTH / 2 + state.lateral
    lanes_right = (state.lanes - state.lane_id - 1) * LANE_WIDTH + LANE_WIDTH / 2 - state.lateral
    ego = [
        ego_speed / SPEED_SCALE,
        state.lateral / LANE_WIDTH,
        np.sin(state.heading_error),
        np.cos(state.heading_error),
        float(state.on_road),
        state.speed_limit / SPEED_SCALE,
        lanes_left / (4 * LANE_WIDTH),
        lanes_right / (4 * LANE_WIDTH),
    ]
    turns = tracker.heading_ahead(state.progress, LOOKAHEAD) - ego_heading
    route = np.stack([np.sin(turns), np.cos(turns)], axis=1).ravel().tolist() + [
        tracker.speed_limit_ahead(state.progress, LOOKAHEAD[-1]) / SPEED_SCALE,
        min(tracker.distance_to_give_way(state.progress), JUNCTION_SCALE) / JUNCTION_SCALE,
        min(tracker.length - state.progress, GOAL_SCALE) / GOAL_SCALE,
    ]
    traffic = lane_features(lanes, ego_speed) + aim_point(state, tracker, ego_position, ego_heading, ego_speed)
    vehicles = np.zeros((observed_vehicles, len(VEHICLE_FEATURES)))
    if len(others.positions):
        offsets = others.positions - ego_position
        distance = np.linalg.norm(offsets, axis=1)
        nearest = np.argsort(distance, kind="stable")[:observed_vehicles]
        nearest = nearest[distance[nearest] < POSITION_SCALE]
        c, s = np.cos(ego_heading), np.sin(ego_heading)
        to_ego = np.array([[c, s], [-s, c]])
        ego_velocity = ego_speed * np.array([c, s])
        rel_pos = offsets[nearest] @ to_ego.T / POSITION_SCALE
        rel_vel = (others.velocities[nearest] - ego_velocity) @ to_ego.T / VELOCITY_SCALE
        rel_heading = others.headings[nearest] - ego_heading
        n = len(nearest)
        vehicles[:n, 0] = 1.0
        vehicles[:n, 1:3] = rel_pos
        vehicles[:n, 3:5] = rel_vel
        vehicles[:n, 5] = np.sin(rel_heading)
        vehicles[:n, 6] = np.cos(rel_heading)
    obs = np.concatenate([ego, route, traffic, vehicles.ravel()])
    return np.clip(obs, -1.0, 1.0).astype(np.float32)


def lane_features(lanes: LaneTraffic, ego_speed: float) -> list[float]:
    """The own path's leader (gap, closing speed, the cost's time headway, closing speed over gap in
    1/s, lateral clearance) and follower, each side lane's presence, leader and follower, the nearest
    crossing car in the path and the time to a conflict past the next give-way line; a missing
    vehicle reads as a gap of 1."""

    def gap(g: float) -> float:
        return min(g, GAP_SCALE) / GAP_SCALE

    def clearance(c: float) -> float:
        return min(c, CLEARANCE_SCALE) / CLEARANCE_SCALE

    path = 1
    g, closing = float(lanes.leader_gap[path]), float(lanes.leader_closing[path])
    features = [gap(g), closing / VELOCITY_SCALE,
                min(time_headway(lanes.headway_gap, ego_speed), HEADWAY_SCALE) / HEADWAY_SCALE,
                closing / max(g, 1.0) if np.isfinite(g) else 0.0, clearance(lanes.path_clearance),
                gap(float(lanes.follower_gap[path])), float(lanes.follower_closing[path]) / VELOCITY_SCALE]
    for side in (0, 2):
        features += [float(lanes.exists[side]), gap(float(lanes.leader_gap[side])),
                     float(lanes.leader_closing[side]) / VELOCITY_SCALE, gap(float(lanes.follower_gap[side])),
                     float(lanes.follower_closing[side]) / VELOCITY_SCALE]
    return features + [gap(lanes.crossing_gap), clearance(lanes.crossing_clearance),
                       min(lanes.conflict_time, CONFLICT_SCALE) / CONFLICT_SCALE]


def aim_point(state: RouteState, tracker: RouteTracker, ego_position: np.ndarray, ego_heading: float,
              ego_speed: float) -> list[float]:
    """The centre of the ego's lane max(6 m, 0.8 s x speed) ahead along the route, in the ego frame:
    the point the drivers' pure-pursuit steering aims at (a tight junction turn is a few metres of
    the 10-50 m heading samples)."""
    at = state.progress + max(6.0, 0.8 * ego_speed)
    offset = tracker.points_at(at, state.lane_id * LANE_WIDTH)[0] - ego_position
    c, s = np.cos(ego_heading), np.sin(ego_heading)
    return [(offset[0] * c + offset[1] * s) / AIM_SCALE, (-offset[0] * s + offset[1] * c) / AIM_SCALE]


class RouteFrameObservation(ObservationType):
    """highway-env observation type that delegates to the environment's scene."""

    def __init__(self, env, observed_vehicles: int) -> None:
        super().__init__(env)
        self.size = len(feature_names(observed_vehicles))

    def space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(self.size,), dtype=np.float32)

    def observe(self) -> np.ndarray:
        return self.env._observation(self.env.current_scene())
