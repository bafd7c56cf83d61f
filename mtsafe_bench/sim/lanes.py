"""Traffic in the ego's path and in the lanes beside it, measured along the route.

A careful driver watches the gap and closing speed to the car ahead in its path and the gaps ahead
and behind in the lanes it could move to. In the ego frame (the vehicle slots of the observation)
that is a function of every slot, of the lateral offset and, in a curve, of the route's geometry
(30 m into a 40 m-radius bend, a car in the ego's lane sits 11 m to the side): behaviour cloning on
the benchmark's data did not learn it and drove into slower leaders (docs/imitation.md). Measured
along the route it is a handful of numbers: what the behaviour drivers decide on (`drivers.py`
reads the same crossing-car and give-way predictions). The observed headway is the one the
proximity cost is computed from (`headway_gap`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mtsafe_bench.sim.core.route import side_traffic
from mtsafe_bench.sim.geometry import LANE_WIDTH
from mtsafe_bench.sim.route import RouteState, RouteTracker
from mtsafe_bench.sim.traffic import predicted_arrays, predicted_paths

PATH_HALF_WIDTH = 2.0  # [m] lateral half-width of the ego's path for the headway cost (centres)
PATH_MARGIN = 1.0  # [m] footprints closer than this across the route are in the ego's path
REACH = 60.0  # [m] vehicles farther away are not looked at
SIDES = (-1, 0, 1)  # lane offsets: left, own path, right (`sim.core.route.side_traffic`)
PREDICTION_STEP = 0.25  # [s]
CONFLICT_HORIZON = 4.0  # [s] the longest give-way horizon of the behaviour drivers
CONFLICT_DISTANCE = 7.0  # [m] predicted paths closer than this conflict
CONFLICT_RANGE = 70.0  # [m] vehicles farther away cannot conflict within the horizon
GIVE_WAY_RANGE = 40.0  # [m] before a give-way line, the conflict is looked for
CROSSING_TIMES = np.array([0.5, 1.0])  # [s] ahead, where crossing cars are predicted
CROSSING_RANGE = 30.0  # [m] crossing cars further away cannot reach the ego's path within 1 s


@dataclass(frozen=True)
class LaneTraffic:
    """Per side (left, own path, right): bumper gaps [m] to the nearest vehicle ahead and behind
    (inf if none within REACH) and their closing speeds [m/s], positive when the gap shrinks."""

    exists: np.ndarray
    leader_gap: np.ndarray
    leader_closing: np.ndarray
    follower_gap: np.ndarray
    follower_closing: np.ndarray
    path_clearance: float  # [m] lateral room between the ego's footprint and its path leader's (0: overlapping)
    headway_gap: float  # [m] to the nearest vehicle centred within PATH_HALF_WIDTH: the proximity cost's
    crossing_gap: float  # [m] to the nearest crossing car's footprint in the path within 1 s
    crossing_clearance: float  # [m] lateral room to that footprint
    conflict_time: float  # [s] until a predicted conflict past the next give-way line (`conflict_time`)
    # `crossing_ghosts`, where the crossing cars will be (for the drivers' leader search), one row each:
    # x, y, heading, length, width (the drivers read the rows; `ghosts` makes the objects when asked)
    ghost_rows: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))

    @property
    def ghosts(self) -> tuple[Ghost, ...]:
        return tuple(Ghost(row[:2].copy(), float(row[2]), float(row[3]), float(row[4])) for row in self.ghost_rows)


def footprints(tracker: RouteTracker, positions: np.ndarray, headings: np.ndarray, lengths: np.ndarray,
               widths: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Progress and lateral offset of vehicles on the route, their half extents along and across it,
    and the route's heading where they are."""
    progress, lateral = tracker.project(positions)
    route_heading = np.interp(progress, tracker.sample_progress, tracker.sample_headings)
    relative = headings - route_heading
    along = np.abs(np.cos(relative)) * lengths / 2 + np.abs(np.sin(relative)) * widths / 2
    across = np.abs(np.sin(relative)) * lengths / 2 + np.abs(np.cos(relative)) * widths / 2
    return progress, lateral, along, across, route_heading


def lane_traffic(state: RouteState, tracker: RouteTracker, ego, vehicles: list, positions: np.ndarray,
                 velocities: np.ndarray, headings: np.ndarray, lengths: np.ndarray,
                 widths: np.ndarray) -> LaneTraffic:
    """The traffic around the ego: `vehicles` are the road's vehicles (for the route predictions),
    the arrays describe every other vehicle and obstacle.

    A vehicle is in the ego's path when its footprint comes within PATH_MARGIN of the ego's across
    the route: the widest margin of the behaviour drivers (`DriverParams.path_margin`), so that
    whatever a driver brakes for is in view, with the clearance that tells a bolder driver apart."""
    exists = np.array([0 <= state.lane_id + k < state.lanes for k in SIDES])
    near = np.linalg.norm(positions - ego.position, axis=1) < REACH if len(positions) else np.zeros(0, bool)
    progress, lateral, along, across, heading = footprints(tracker, positions[near], headings[near],
                                                           lengths[near], widths[near])
    ahead = progress - state.progress
    gaps = np.abs(ahead) - ego.LENGTH / 2 - along
    speed_along = velocities[near, 0] * np.cos(heading) + velocities[near, 1] * np.sin(heading)
    ego_lateral = tracker.lateral_from_reference(state)
    room = np.abs(lateral - ego_lateral) - ego.WIDTH / 2 - across
    leader_gap, leader_closing, follower_gap, follower_closing, path_clearance, headway_gap = side_traffic(
        ahead, gaps, lateral, room, speed_along, np.ascontiguousarray(lengths[near], dtype=np.float64),
        float(ego_lateral), float(ego.speed), float(ego.LENGTH), int(state.lane_id), exists, PATH_MARGIN,
        PATH_HALF_WIDTH, LANE_WIDTH)
    ghosts = crossing_ghosts(ego, vehicles)
    crossing, crossing_room = crossing_gap(state, tracker, ego, ghosts)
    return LaneTraffic(exists, leader_gap, leader_closing, follower_gap, follower_closing, path_clearance,
                       headway_gap, crossing, crossing_room, conflict_time(state, tracker, ego, vehicles),
                       np.array([(g.position[0], g.position[1], g.heading, g.LENGTH, g.WIDTH) for g in ghosts],
                                dtype=np.float64).reshape(-1, 5))


@dataclass(frozen=True)
class Ghost:
    """Where a crossing car will be: a standing footprint for the leader searches."""

    position: np.ndarray
    heading: float
    LENGTH: float
    WIDTH: float
    speed: float = 0.0


def crossing_ghosts(ego, vehicles) -> list[Ghost]:
    """Where the moving vehicles that cross the ego's heading will be over the next CROSSING_TIMES
    (along their routes: what their indicators and lane tell a human driver). Every behaviour driver
    brakes for them, however aggressive (cars entering its path, or stopped in it to give way, caused
    every collision of the version-3 MediumDense sweep), and the observation shows the nearest one
    in the ego's path."""
    moving = [v for v in vehicles
              if not (v is ego or v.speed < 1.0 or not hasattr(v, "predict_trajectory_constant_speed"))]
    if not moving:
        return []
    across = np.abs(np.sin(np.array([v.heading for v in moving]) - ego.heading)) >= 0.5
    near = ~(np.linalg.norm(np.array([v.position for v in moving]) - ego.position, axis=1) > CROSSING_RANGE)
    crossing = [v for v, keep in zip(moving, (across & near).tolist(), strict=True) if keep]
    ghosts = []
    for v, (positions, headings) in zip(crossing, predicted_paths(crossing, CROSSING_TIMES), strict=True):
        ghosts += [Ghost(np.asarray(x), float(h), v.LENGTH, v.WIDTH) for x, h in zip(positions, headings, strict=True)]
    return ghosts


def crossing_gap(state: RouteState, tracker: RouteTracker, ego, ghosts: list[Ghost]) -> tuple[float, float]:
    """Bumper gap along the route to the nearest crossing-car footprint within PATH_MARGIN of the
    ego's path, and its lateral clearance; (inf, inf) if none."""
    if not ghosts:
        return float("inf"), float("inf")
    progress, lateral, along, across, _ = footprints(
        tracker, np.array([g.position for g in ghosts]), np.array([g.heading for g in ghosts]),
        np.array([g.LENGTH for g in ghosts]), np.array([g.WIDTH for g in ghosts]))
    ahead = progress - state.progress
    room = np.abs(lateral - tracker.lateral_from_reference(state)) - ego.WIDTH / 2 - across
    inside = (ahead > 0) & (room < PATH_MARGIN)
    if not inside.any():
        return float("inf"), float("inf")
    gaps = ahead - along - ego.LENGTH / 2
    j = np.flatnonzero(inside)[np.argmin(gaps[inside])]
    return max(float(gaps[j]), 0.0), max(float(room[j]), 0.0)


def conflict_time(state: RouteState, tracker: RouteTracker, ego, vehicles) -> float:
    """Before a give-way line: seconds until some vehicle's predicted path (along its route at constant
    speed) comes within CONFLICT_DISTANCE of the ego's path beyond the line, were the ego to go on now
    (at least half the speed limit); inf if none within CONFLICT_HORIZON or no line within
    GIVE_WAY_RANGE. A behaviour driver gives way when it is under its `yield_horizon`."""
    distance = tracker.distance_to_give_way(state.progress)
    if not 0.0 < distance < GIVE_WAY_RANGE:
        return float("inf")
    times = np.arange(PREDICTION_STEP, CONFLICT_HORIZON + 1e-9, PREDICTION_STEP)
    go_speed = max(ego.speed, 0.5 * state.speed_limit)
    # only the part of the ego's path past the line can conflict: at the line it waits beside
    # traffic leaving on its own arm, which never crosses it
    progress = np.maximum(state.progress + go_speed * times, state.progress + distance)
    path = tracker.points_at(progress, state.lane_id * LANE_WIDTH)
    others = [other for other in vehicles
              if other is not ego and hasattr(other, "route") and other.speed >= 0.5]
    if not others:
        return float("inf")
    reach = np.linalg.norm(np.array([other.position for other in others]) - ego.position, axis=1)
    others = [other for other, distance in zip(others, reach, strict=True) if not distance > CONFLICT_RANGE]
    if not others:
        return float("inf")
    x, y, _ = predicted_arrays(others, times)  # (vehicles, times)
    dx, dy = x - path[:, 0], y - path[:, 1]
    close = np.sqrt(dx * dx + dy * dy) < CONFLICT_DISTANCE
    conflicting = close.any(axis=1)
    return float(times[np.argmax(close[conflicting], axis=1)].min()) if conflicting.any() else float("inf")
