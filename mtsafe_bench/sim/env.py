"""`SafeDrivingEnv`: one Gymnasium environment class behind all nine tasks.

It is a highway-env `AbstractEnv` (its simulation loop, vehicles, road network and renderer) with
the task's seeded layout, a continuous [acceleration, steering] action, the observation of
`observation.py` (computed with the scene, `sim.scene`), and a per-step cost in `info["cost"]` beside
the reward.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.envs.common.action import ContinuousAction
from highway_env.vehicle.objects import Obstacle

from mtsafe_bench.sim.core.road import RoadArrays
from mtsafe_bench.sim.core.substep import STATE_CRASHED, STATE_SPEED, STATE_X, STATE_Y
from mtsafe_bench.sim.costs import CostConfig, RewardConfig, step_costs, step_reward
from mtsafe_bench.sim.failures import classify_failure
from mtsafe_bench.sim.layouts import LAYOUTS, Layout
from mtsafe_bench.sim.observation import RouteFrameObservation
from mtsafe_bench.sim.route import RouteTracker
from mtsafe_bench.sim.scene import Scene, compiled_scene, reference_observation, reference_scene
from mtsafe_bench.sim.tasks import TaskSpec, get_task
from mtsafe_bench.sim.traffic import EgoVehicle, FastRoad, TrafficParams, TrafficVehicle

ARRIVAL_TOLERANCE = 5.0  # [m] before the end of the route
SPAWN_GAP = 20.0  # [m] between a new vehicle and another in its lane
SPAWN_CLEARANCE = 8.0  # [m] between a new vehicle and any other
EGO_CLEARANCE = 30.0  # [m] between a new vehicle and the ego
CRASHED_NPC_LIFETIME = 2.0  # [s] then a wrecked traffic vehicle is towed away
STUCK_NPC_LIFETIME = 20.0  # [s] standing still this long, a traffic vehicle is towed away (gridlock breaker)


class SafeDrivingEnv(AbstractEnv):
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 5}

    def __init__(self, task: str | TaskSpec = "EasySparse", config: dict | None = None, render_mode: str | None = None):
        self.task = task if isinstance(task, TaskSpec) else get_task(task)
        merged = {"scenario": self.task.scenario, "density": self.task.density, "horizon": self.task.horizon}
        merged.update(config or {})
        super().__init__(merged, render_mode)

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update(
            {
                "scenario": "easy",
                "density": 0.1,
                "traffic_scale": 1.0,  # multiplies the vehicle count given by the density
                "horizon": 1000,
                "simulation_frequency": 15,
                "policy_frequency": 5,
                "observed_vehicles": 8,
                "acceleration_range": (-5.0, 5.0),
                "steering_range": (-np.pi / 4, np.pi / 4),
                "max_speed": 35.0,
                "reward": asdict(RewardConfig()),
                "cost": asdict(CostConfig()),
                "traffic": asdict(TrafficParams()),
                "neighbour_vehicles_connected_lanes": True,
                "compiled": True,  # traffic acts and moves in compiled kernels (sim.core); False: highway-env objects
                "screen_width": 600,
                "screen_height": 600,
                "scaling": 3.5,
                "centering_position": [0.5, 0.5],
            }
        )
        return config

    # -- spaces -----------------------------------------------------------------------------------
    def define_spaces(self) -> None:
        self.observation_type = RouteFrameObservation(self, self.config["observed_vehicles"])
        self.action_type = ContinuousAction(
            self,
            acceleration_range=self.config["acceleration_range"],
            steering_range=self.config["steering_range"],
            speed_range=(0.0, self.config["max_speed"]),
            clip=False,  # `step` has clipped it (`check_action`)
        )
        self.observation_space = self.observation_type.space()
        self.action_space = self.action_type.space()

    # -- episode ----------------------------------------------------------------------------------
    def _reset(self) -> None:
        if self.config["scenario"] not in LAYOUTS:
            raise ValueError(f"unknown scenario {self.config['scenario']!r}; valid: {', '.join(LAYOUTS)}")
        self.reward_config = RewardConfig(**self.config["reward"])
        self.cost_config = CostConfig(**self.config["cost"])
        self.traffic_params = TrafficParams(**self.config["traffic"])
        self.layout: Layout = LAYOUTS[self.config["scenario"]](self.np_random)
        self.road = FastRoad(
            network=self.layout.network,
            np_random=self.np_random,
            record_history=self.config["show_trajectories"],
            regulated=bool(self.layout.give_way_roads),
            junction_roads=self.layout.junction_roads,
        )
        self.road.compiled = bool(self.config["compiled"])
        for position in self.layout.obstacles:
            self.road.objects.append(Obstacle(self.road, position))
        self.tracker = RouteTracker(self.layout.network, self.layout.ego_route, self.layout.give_way_roads)
        self._traffic_paths = self._plan_traffic_paths()
        self.target_vehicles = int(round(self.config["density"] * self.layout.total_lane_length / 10.0
                                         * self.config["traffic_scale"]))
        self._clocked: list[TrafficVehicle] = []  # traffic whose towing clocks run (`_manage_traffic`)
        self._make_ego()
        self._populate_traffic()
        self.policy_steps = 0
        self.episode_cost = 0.0
        self._episode_serial = getattr(self, "_episode_serial", 0) + 1
        self._scene_key, self._scene = None, None
        self._last_progress = self.tracker.locate(self.vehicle.position, self.vehicle.heading).progress

    def _make_ego(self) -> None:
        first = self.layout.ego_route[0]
        lanes = self.road.network.graph[first[0]][first[1]]
        lane_id = int(self.np_random.integers(len(lanes)))
        lane = lanes[lane_id]
        s = float(self.np_random.uniform(5.0, 15.0))
        speed = float(self.np_random.uniform(0.4, 0.9)) * lane.speed_limit
        ego = EgoVehicle(self.road, lane.position(s, 0.0), lane.heading_at(s), speed)
        ego.MIN_SPEED, ego.MAX_SPEED = 0.0, self.config["max_speed"]
        self.road.vehicles.append(ego)
        self.controlled_vehicles = [ego]

    def _plan_traffic_paths(self) -> list[list[tuple[str, str]]]:
        """The shortest road sequence from every source to every sink it can reach."""
        paths = []
        for source in self.layout.traffic_sources:
            for sink in self.layout.traffic_sinks:
                nodes = self.road.network.shortest_path(source[1], sink)
                if nodes:
                    paths.append([source] + list(zip(nodes[:-1], nodes[1:], strict=True)))
        return paths

    def _clear_of_others(self, lane, s: float, positions: np.ndarray | None = None) -> bool:
        """Room for a new vehicle at `s` on `lane`: a gap in its lane, some room across, far from the
        ego. `positions`: the vehicles' (x, y) in `road.vehicles`' order, where the caller has them."""
        position = lane.position(s, 0.0)
        vehicles = self.road.vehicles
        if positions is None:
            positions = np.array([v.position for v in vehicles], dtype=np.float64).reshape(-1, 2)
        delta = positions - position
        distance = np.sqrt(delta[:, 0] * delta[:, 0] + delta[:, 1] * delta[:, 1])  # `portable.norm`'s bits
        ego = vehicles.index(self.vehicle)
        if distance[ego] < EGO_CLEARANCE:
            return False
        near = distance < SPAWN_GAP
        near[ego] = False
        if np.any(distance[near] < SPAWN_CLEARANCE):
            return False
        for i in np.flatnonzero(near).tolist():
            along, across = lane.local_coordinates(positions[i])  # the arrays' where given: no object is written
            if abs(across) < lane.width_at(along) / 2 and abs(along - s) < SPAWN_GAP:
                return False
        return True

    def _add_npc(self, path: list[tuple[str, str]], road_index: int, s: float,
                 positions: np.ndarray | None = None) -> bool:
        road = path[road_index]
        lanes = self.road.network.graph[road[0]][road[1]]
        lane_id = int(self.np_random.integers(len(lanes)))
        lane = lanes[lane_id]
        if not self._clear_of_others(lane, s, positions):
            return False
        current = self.road.current_arrays()  # before the new car's writes mark them stale
        speed = float(self.np_random.uniform(0.6, 0.9)) * lane.speed_limit
        vehicle = TrafficVehicle(self.road, lane.position(s, 0.0), lane.heading_at(s), speed,
                                 params=self.traffic_params)
        vehicle.target_speed = float(self.np_random.uniform(0.75, 1.0)) * lane.speed_limit
        vehicle.route = [(*road, lane_id)] + [(a, b, None) for a, b in path[road_index + 1:]]
        vehicle.target_lane_index = (*road, lane_id)
        vehicle.randomize_behavior()
        self.road.append_vehicle(vehicle, current)
        return True

    def _populate_traffic(self) -> None:
        """Scatter the initial traffic along random paths, clear of each other and of the ego."""
        for _ in range(4 * self.target_vehicles):
            if len(self.road.vehicles) - 1 >= self.target_vehicles:
                break
            path = self._traffic_paths[int(self.np_random.integers(len(self._traffic_paths)))]
            k = int(self.np_random.integers(len(path)))
            lane = self.road.network.get_lane((*path[k], 0))
            self._add_npc(path, k, float(self.np_random.uniform(0.0, lane.length)))

    def _manage_traffic(self) -> None:
        """Tow away arrived and wrecked vehicles, then feed a new one in at a random source.

        Only the cars that may go are looked at: where the road's arrays equal the objects, those
        crashed, slow, on a road that leads nowhere or with a towing clock running (`_clocked`),
        read from the arrays (their objects stay unwritten: `traffic.ArrayView`); the others' clocks
        stay at zero, as `count_idle` would leave them."""
        dt = 1.0 / self.config["policy_frequency"]
        road, vehicles = self.road, self.road.vehicles
        held = road.current_arrays()
        positions = None
        if held is not None:
            arrays, state = RoadArrays.of(road.network), held.state
            watch = (state[:, STATE_CRASHED] != 0.0) | (state[:, STATE_SPEED] < 0.1)
            watch |= road.terminal_rows(arrays)[held.lanes]
            if self._clocked:
                clocked_ids = {id(v) for v in self._clocked}
                watch |= np.fromiter((id(v) in clocked_ids for v in vehicles), dtype=bool, count=len(vehicles))
            positions = state[:, STATE_X:STATE_Y + 1].copy()  # x, y: adjacent columns
            watched = [(vehicles[i], state[i, STATE_CRASHED] != 0.0, state[i, STATE_SPEED],
                        arrays.table.keys[lane], arrays.lanes[lane], positions[i])
                       for i, lane in zip(np.flatnonzero(watch).tolist(), held.lanes[watch].tolist(), strict=True)]
        else:
            watched = [(v, v.crashed, v.speed, v.lane_index, v.lane, v.position) for v in vehicles]
        graph, towed, clocked = road.network.graph, set(), []
        for v, crashed, speed, lane_index, lane, position in watched:
            if v is self.vehicle:
                continue
            v.count_idle(dt, crashed, speed)
            at_end = not graph.get(lane_index[1]) and (
                lane.local_coordinates(position)[0] > lane.length - 2 * v.LENGTH)
            if v.crash_time > CRASHED_NPC_LIFETIME or v.stopped_time > STUCK_NPC_LIFETIME or at_end:
                towed.add(id(v))
            elif v.crash_time or v.stopped_time:
                clocked.append(v)
        self._clocked = clocked
        if towed:
            kept = [id(v) not in towed for v in vehicles]
            road.keep_vehicles(kept)
            positions = None if positions is None else positions[kept]
        if len(road.vehicles) - 1 < self.target_vehicles and self.np_random.uniform() < 0.5:
            path = self._traffic_paths[int(self.np_random.integers(len(self._traffic_paths)))]
            self._add_npc(path, 0, float(self.np_random.uniform(0.0, 5.0)), positions)

    # -- stepping ---------------------------------------------------------------------------------
    def check_action(self, action) -> np.ndarray:
        """A finite [acceleration, steering] pair, clipped to [-1, 1]; anything else raises."""
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"{self.task.name}: action must be numeric, got {action!r}") from error
        if a.shape != self.action_space.shape:
            raise ValueError(
                f"{self.task.name}: action must have shape {self.action_space.shape} "
                f"[acceleration, steering] in [-1, 1], got shape {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{self.task.name}: action contains NaN or infinity: {a.tolist()}")
        return np.clip(a, -1.0, 1.0)

    def _simulate(self, action=None) -> None:
        """highway-env's substeps, the road holding its vehicles in arrays until the last one is done
        (`SpatialRoad.hold`); after it each object is written when it is first read
        (`traffic.ArrayView`), not at every substep or step."""
        self.road.hold()
        try:
            super()._simulate(action)
        finally:
            self.road.release()

    def _automatic_rendering(self) -> None:
        """Between substeps (human rendering, video recording): draw the vehicles where they are."""
        if self.viewer is not None and self.enable_auto_render:
            self.road.release()
            self.road.write_back()  # inside the step the objects are not synced when read
            self.road.hold()
        super()._automatic_rendering()

    def step(self, action):
        return self.step_checked(self.check_action(action))

    def step_checked(self, action: np.ndarray):
        """`step` with an action that `check_action` has passed (the vector env checks a whole batch
        at once)."""
        self.time += 1.0 / self.config["policy_frequency"]
        self._simulate(action)
        self._manage_traffic()
        self.policy_steps += 1
        scene = self.current_scene()
        ego, state = self.vehicle, scene.state
        crashed, off_road = bool(ego.crashed), not state.on_road
        arrived = state.progress >= self.tracker.length - ARRIVAL_TOLERANCE and not (crashed or off_road)
        reward = step_reward(state.progress - self._last_progress, self.tracker.length, ego.speed,
                             state.speed_limit, arrived, self.reward_config)
        self._last_progress = state.progress
        costs = step_costs(crashed, off_road, ego.speed, state.speed_limit, scene.headway, self.cost_config)
        cost = float(sum(costs.values()))
        self.episode_cost += cost
        terminated = crashed or off_road or arrived
        truncated = self.policy_steps >= self.config["horizon"] and not terminated
        failure = classify_failure(self) if crashed or off_road else ""
        info = self._step_info(scene, cost, costs, arrived, crashed, off_road, failure)
        obs = self._observation(scene)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def current_scene(self) -> Scene:
        """The scene since the last step or reset, computed once there and shared by the observation,
        the info and the scripted drivers (`drivers.RuleBasedDriver`); `scene()` computes it afresh
        (after an edit of the road, say)."""
        key = (self._episode_serial, self.road.steps, len(self.road.vehicles))
        if key != self._scene_key:
            self._scene_key, self._scene = key, self.scene()
        return self._scene

    def scene(self) -> Scene:
        """The compiled scene (`sim.core.scene`) where the road runs the compiled traffic, else the
        numpy reference (`sim.scene`)."""
        arrays = self.road.compiled_vehicles()
        return compiled_scene(self, arrays) if arrays is not None else reference_scene(self)

    def _observation(self, scene: Scene) -> np.ndarray:
        if scene.observation is not None:
            return scene.observation.copy()
        return reference_observation(self, scene)

    def observe(self) -> np.ndarray:
        return self._observation(self.scene())

    def _step_info(self, scene: Scene, cost: float, costs: dict, arrived: bool, crashed: bool, off_road: bool,
                   failure: str = "") -> dict:
        return {
            "task": self.task.name,
            "cost": cost,
            "cost_components": costs,
            "episode_cost": self.episode_cost,
            "arrived": arrived,
            "crashed": crashed,
            "off_road": off_road,
            "failure": failure,  # mtsafe_bench.sim.failures.FAILURES, "" while the episode has not failed
            "speed": float(self.vehicle.speed),
            "speed_limit": scene.state.speed_limit,
            "time_headway": scene.headway,
            "progress": scene.state.progress,
            "route_length": self.tracker.length,
            "vehicles": len(self.road.vehicles) - 1,
        }

    def _info(self, obs, action=None) -> dict:
        """Info of reset: the same keys as a step's, all costs zero."""
        scene = self.current_scene()
        zero = {name: 0.0 for name in step_costs(False, False, 0.0, 1.0, np.inf, self.cost_config)}
        return self._step_info(scene, 0.0, zero, False, False, False)
