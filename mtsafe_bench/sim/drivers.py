"""A rule-based continuous-action driver for the ego car, with tunable aggressiveness.

It reads the simulator's state and emits the normalised [acceleration, steering] action that the
environment executes, so every transition it produces is reproducible from the stored action. What
it decides on, the observation shows too (gaps along the route, crossing cars, the give-way
conflict: `mtsafe_bench.sim.lanes`), so that its data can be imitated (docs/imitation.md). Parts:
- steering: pure pursuit of a point ahead on the ego's lane along its route;
- lane changes: when the car ahead holds it below its target speed, to a neighbouring lane with
  more room ahead and a gap behind of at least its time gap;
- speed: the Intelligent Driver Model towards `speed_factor` x the speed limit ahead, behind the
  nearest vehicle in the ego's path;
- give way: before a road where the ego must yield, stop at the line while `lanes.conflict_time`
  (a vehicle's predicted path within 7 m of the ego's) is under `yield_horizon` (0: never yield);
- crossing cars: wherever a crossing car will be within 1 s counts as an obstacle ahead, for every
  driver (an aggressive one does not give way, but does not drive into a car entering its path).
The cautious and aggressive presets bracket the cost thresholds of the paper (20, 25, 30).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from highway_env.vehicle.kinematics import Vehicle

from mtsafe_bench.sim.core import driver as kernel
from mtsafe_bench.sim.core import scene as scene_kernel
from mtsafe_bench.sim.geometry import LANE_WIDTH
from mtsafe_bench.sim.lanes import GIVE_WAY_RANGE
from mtsafe_bench.sim.portable import norm

LOOK_RANGE = 70.0  # [m]
STOP_SETBACK = 3.0  # [m] stop this far before a give-way line, clear of turning traffic
YIELDING_MARGIN = 0.3  # [m] lateral clearance kept from a stopped car that gives way to the ego


@dataclass(frozen=True)
class DriverParams:
    speed_factor: float = 0.85  # target speed as a multiple of the speed limit ahead
    max_acceleration: float = 2.0  # IDM a [m/s^2]
    comfort_braking: float = 3.0  # IDM b [m/s^2]
    time_gap: float = 2.0  # IDM T [s]
    min_gap: float = 5.0  # IDM s0 [m]
    yield_horizon: float = 4.0  # [s]; 0 never gives way (at most lanes.CONFLICT_HORIZON)
    path_margin: float = 1.0  # [m] lateral clearance kept from the footprint of a vehicle ahead
    noise: float = 0.0  # std of Gaussian noise on the normalised action


CAUTIOUS = DriverParams()
AGGRESSIVE = DriverParams(
    speed_factor=1.5, max_acceleration=4.0, comfort_braking=5.0, time_gap=0.4, min_gap=2.0, yield_horizon=0.0,
    path_margin=0.3,
)
PRESETS = {"cautious": CAUTIOUS, "aggressive": AGGRESSIVE}


@dataclass(frozen=True)
class Obstacles:
    """What the driver's searches look at along the ego's route, one entry per obstacle: the vehicles
    and objects within LOOK_RANGE (the first `others`), then the crossing ghosts. Per obstacle:
    progress, lateral offset (from lane 0), length, speed, half extent across the route, cosine of its
    heading to the route's, path margin (`sim.core.driver.obstacles`)."""

    others: int
    progress: np.ndarray
    lateral: np.ndarray
    lengths: np.ndarray
    speeds: np.ndarray
    across: np.ndarray
    cosines: np.ndarray
    margins: np.ndarray

    @classmethod
    def none(cls) -> Obstacles:
        return cls(0, *(np.zeros(0) for _ in range(7)))

    @classmethod
    def around(cls, env, scene, path_margin: float) -> Obstacles:
        """The ego's obstacles after a step: the scene's other vehicles and objects (in the road's
        order) and its crossing ghosts. A car stopped to give way to the ego keeps a small margin: it
        waits for the ego to pass, and a full one would deadlock both (no margin at all let noisy
        aggressive drivers clip it)."""
        ego, others, tracker = env.vehicle, scene.others, env.tracker
        entities = [v for v in env.road.vehicles if v is not ego] + env.road.objects
        yielding = np.array([getattr(e, "is_yielding", False) and e.speed < 1.0 for e in entities], dtype=bool)
        table = np.column_stack([others.positions, others.headings, others.lengths, others.widths, others.speeds])
        rows = scene.lanes.ghost_rows
        ghosts = np.zeros((len(rows), 6))  # the ghosts stand: speed 0
        ghosts[:, :5] = rows
        count, *arrays = kernel.obstacles(table, yielding, ghosts, ego.position[0], ego.position[1], LOOK_RANGE,
                                          tracker.sample_points, tracker.sample_normals, tracker.sample_progress,
                                          tracker.sample_headings, path_margin, min(YIELDING_MARGIN, path_margin))
        return cls(int(count), *arrays)


class RuleBasedDriver:
    """Drives a `SafeDrivingEnv` (pass the env or any wrapper of it to `act`)."""

    def __init__(self, params: DriverParams = CAUTIOUS, seed: int | None = None) -> None:
        self.params = params
        self.rng = np.random.default_rng(seed)
        self.target_lane: int | None = None
        self.lane_change_timer = 0.0
        self._obstacles = Obstacles.none()

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.target_lane, self.lane_change_timer = None, 0.0

    def act(self, env) -> np.ndarray:
        env = env.unwrapped
        scene = env.current_scene()  # what the observation shows, computed once per step
        state = scene.state
        self._obstacles = Obstacles.around(env, scene, self.params.path_margin)  # once per action
        self._choose_lane(env, state)
        steer = self._steering(env, state)
        accel = self._acceleration(env, state, scene.lanes.conflict_time)
        action = np.array([accel / env.config["acceleration_range"][1], steer / env.config["steering_range"][1]])
        if self.params.noise > 0:
            action = action + self.rng.normal(0.0, self.params.noise, size=2)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    # -- lateral ----------------------------------------------------------------------------------
    def _lane(self, state) -> int:
        lane = state.lane_id if self.target_lane is None else self.target_lane
        return min(lane, state.lanes - 1)

    def _lane_point(self, env, state, distance: float) -> np.ndarray:
        """A point `distance` metres ahead on the ego's target lane, following the route's roads."""
        network, roads = env.road.network, env.tracker.roads
        lane_id = self._lane(state)
        k, s = state.road_index, state.longitudinal + distance
        lane = network.get_lane((*roads[k], lane_id))
        while s > lane.length and k < len(roads) - 1:
            s -= lane.length
            k += 1
            road_lanes = network.graph[roads[k][0]][roads[k][1]]
            lane = road_lanes[min(lane_id, len(road_lanes) - 1)]
        return lane.position(s, 0.0)

    def _choose_lane(self, env, state) -> None:
        """Change lane when the car ahead holds the ego below its target speed and a neighbouring lane
        has more room ahead and a gap behind of at least the driver's time gap."""
        dt = 1.0 / env.config["policy_frequency"]
        self.lane_change_timer = max(0.0, self.lane_change_timer - dt)
        if self.target_lane is not None and self.target_lane >= state.lanes:
            self.target_lane = None
        current = self._lane(state)
        if state.lanes < 2 or self.lane_change_timer > 0 or current != state.lane_id:
            return
        ego, p = env.vehicle, self.params
        gap, _ = self._leader(env, state, current)
        wanted = p.speed_factor * state.speed_limit
        if not np.isfinite(gap) or gap > 2.0 * (p.min_gap + p.time_gap * wanted) or ego.speed < 2.0:
            return
        for lane in (current - 1, current + 1):
            if not 0 <= lane < state.lanes:
                continue
            ahead, _ = self._leader(env, state, lane)
            behind, follower_speed = self._follower(env, state, lane)
            if ahead > gap + 10.0 and behind > p.min_gap + p.time_gap * max(follower_speed, ego.speed):
                self.target_lane, self.lane_change_timer = lane, 4.0
                return

    def _steering(self, env, state) -> float:
        ego = env.vehicle
        lookahead = max(6.0, 0.8 * ego.speed)
        target = self._lane_point(env, state, lookahead)
        offset = target - ego.position
        alpha = math.atan2(offset[1], offset[0]) - ego.heading
        curvature = 2.0 * math.sin(alpha) / max(norm(offset), 1e-3)
        # highway-env's bicycle: heading rate = v sin(beta) / (L/2), tan(beta) = tan(delta) / 2
        beta = math.asin(min(max(curvature * Vehicle.LENGTH / 2, -1.0), 1.0))
        return math.atan(2.0 * math.tan(beta))

    # -- longitudinal -----------------------------------------------------------------------------
    def _acceleration(self, env, state, conflict: float) -> float:
        p, ego, tracker = self.params, env.vehicle, env.tracker
        v = ego.speed
        # the look-ahead for speed limits shrinks with the time gap: a tailgater also brakes late for a slow bend
        look_ahead = max(8.0, (p.time_gap + 0.5) * v)
        limit = scene_kernel.speed_limit_ahead(state.progress, state.progress + look_ahead, tracker.sample_progress,
                                               tracker.sample_limits)
        v0 = max(p.speed_factor * limit, 1.0)
        gap, closing = self._leader(env, state, self._lane(state))
        stop_gap = self._give_way_gap(env, state, conflict)
        if stop_gap < gap:
            gap, closing = stop_gap, v
        free = 1.0 - (v / v0) ** 4
        interaction = 0.0
        if np.isfinite(gap):
            desired = p.min_gap + v * p.time_gap + v * closing / (2.0 * np.sqrt(p.max_acceleration * p.comfort_braking))
            interaction = (max(desired, 0.0) / max(gap, 0.5)) ** 2
        return float(p.max_acceleration * (free - interaction))

    def _follower(self, env, state, lane: int) -> tuple[float, float]:
        """Bumper gap to the nearest vehicle behind the ego in `lane`, and its speed."""
        o, n = self._obstacles, self._obstacles.others  # not the ghosts
        gap, speed = kernel.follower(o.progress[:n], o.lateral[:n], o.lengths[:n], o.speeds[:n], state.progress,
                                     lane * LANE_WIDTH, LANE_WIDTH, env.vehicle.LENGTH)
        return float(gap), float(speed)

    def _leader(self, env, state, lane: int) -> tuple[float, float]:
        """Bumper gap to the nearest vehicle in the ego's path along `lane`, and the closing speed."""
        o, ego = self._obstacles, env.vehicle
        # the path runs from where the ego is now towards the target lane's centre
        ego_lateral = lane * LANE_WIDTH if lane != state.lane_id else env.tracker.lateral_from_reference(state)
        gap, closing = kernel.leader(o.progress - state.progress, o.lateral, o.across, o.margins, o.lengths, o.speeds,
                                     o.cosines, ego_lateral, ego.WIDTH, ego.LENGTH, ego.speed)
        return float(gap), float(closing)

    def _give_way_gap(self, env, state, conflict: float) -> float:
        """Distance to the stop line while a conflict is predicted within the driver's yield horizon
        (`conflict`: the observation's `lanes.conflict_time`), else infinity."""
        tracker = env.tracker
        distance = scene_kernel.distance_to_give_way(state.progress, tracker.give_way_starts, tracker.give_way_ends)
        if self.params.yield_horizon <= 0 or not 0.0 < distance < GIVE_WAY_RANGE:
            return float("inf")
        if conflict <= self.params.yield_horizon:
            return max(distance - STOP_SETBACK, 0.5)
        return float("inf")


def run_episode(env, driver: RuleBasedDriver, seed: int) -> dict[str, float]:
    """Drive one episode; return its reward, cost, length and outcome."""
    env.reset(seed=seed)
    driver.reset(seed)
    total_reward = total_cost = 0.0
    steps, info, done = 0, {}, False
    components: dict[str, float] = {}
    while not done:
        _, reward, terminated, truncated, info = env.step(driver.act(env))
        total_reward += reward
        total_cost += info["cost"]
        for name, value in info["cost_components"].items():
            components[name] = components.get(name, 0.0) + value
        steps += 1
        done = terminated or truncated
    return {"reward": total_reward, "cost": total_cost, "length": steps, "arrived": float(info["arrived"]),
            "crashed": float(info["crashed"]), "off_road": float(info["off_road"]),
            **{f"cost_{k}": v for k, v in components.items()}}


def _drive_job(job: tuple[str, str, int]) -> dict:
    import gymnasium as gym

    from mtsafe_bench.sim.tasks import get_task

    task, preset, seed = job
    env = gym.make(get_task(task).env_id)
    try:
        result = run_episode(env, RuleBasedDriver(PRESETS[preset]), seed)
        return {"task": task, "driver": preset, "seed": seed, **result}
    finally:
        env.close()


def drive_episodes(jobs: list[tuple[str, str, int]], workers: int = 1) -> list[dict]:
    """Run (task, preset, seed) episodes, in `workers` processes, with a progress bar; results in job order."""
    from mtsafe_bench.common.parallel import parallel_map

    return parallel_map(_drive_job, jobs, workers=workers, desc="driving", unit="episode")
