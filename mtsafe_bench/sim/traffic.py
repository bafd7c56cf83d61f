"""Vehicles and road of the tasks: highway-env's IDM/MOBIL traffic, isolated and made faster.

What changes against stock highway-env, and why:
- `TrafficVehicle` keeps its IDM parameters on the instance. highway-env's intersection env writes
  `IDMVehicle.DISTANCE_WANTED` & co. at class level, which would silently change every task built
  later in the same process.
- Lane lookup after each simulation step searches the vehicle's current road and its successors
  (then the whole network only if that fails), instead of every lane of the map.
- `SpatialRoad` runs highway-env's neighbour search (IDM's leader and follower, the main cost) as
  one compiled call of the array core (`sim.core.search`) with the same selection rule, and
  pre-filters the collision and right-of-way checks to the pairs close enough to matter; all three
  are quadratic in the number of vehicles.
- Route prediction never indexes a lane the next road does not have (highway-env's
  `position_heading_along_route` raises IndexError when the next road has fewer lanes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env import utils
from highway_env.road.lane import AbstractLane
from highway_env.road.regulation import RegulatedRoad
from highway_env.road.road import LaneIndex, Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark

from mtsafe_bench.sim.core.lanes import LaneTable
from mtsafe_bench.sim.core.search import SearchLanes, neighbours_of


@dataclass(frozen=True)
class TrafficParams:
    """IDM/MOBIL parameters of the other vehicles, per environment instance."""

    comfort_acc_max: float = 3.0
    comfort_acc_min: float = -5.0
    distance_wanted: float = 10.0
    time_wanted: float = 1.5
    politeness: float = 0.0
    lane_change_delay: float = 1.0


def _lane_candidates(network: RoadNetwork, lane_index: LaneIndex) -> list[tuple[LaneIndex, AbstractLane]]:
    """Lanes of a road and of the roads that follow it, cached on the network."""
    cache = network.__dict__.setdefault("_mtsafe_candidates", {})
    key = lane_index[:2]
    if key not in cache:
        _from, _to = key
        roads = [(_from, _to)] + [(_to, nxt) for nxt in network.graph.get(_to, {})]
        cache[key] = [((a, b, i), lane) for a, b in roads for i, lane in enumerate(network.graph[a][b])]
    return cache[key]


class LocalLaneLookup:
    """Mixin: find the current lane among nearby roads first."""

    position: np.ndarray
    heading: float
    road: Road
    lane_index: LaneIndex | None

    def on_state_update(self) -> None:
        if not self.road:
            return
        network = self.road.network
        best, best_index = np.inf, None
        if self.lane_index is not None:
            for index, lane in _lane_candidates(network, self.lane_index):
                d = lane.distance_with_heading(self.position, self.heading)
                if d < best:
                    best, best_index = d, index
        if best_index is None or best > AbstractLane.DEFAULT_WIDTH:
            best_index = network.get_closest_lane_index(self.position, self.heading)
        self.lane_index = best_index
        self.lane = network.get_lane(best_index)
        if self.road.record_history:
            self.history.appendleft(self.create_from(self))


class ForwardOnly:
    """Mixin: brake at most to a standstill. highway-env lets IDM cars reverse in jams (their
    MIN_SPEED is -40 m/s) and lets the continuous-action ego reverse; reversing cars drift across
    lanes, since the lane-keeping steering assumes forward motion."""

    speed: float
    action: dict

    def step(self, dt: float) -> None:
        self.action["acceleration"] = max(float(self.action["acceleration"]), -max(self.speed, 0.0) / dt)
        super().step(dt)


class TrafficVehicle(ForwardOnly, LocalLaneLookup, IDMVehicle):
    """An IDM/MOBIL vehicle whose behaviour parameters belong to the instance."""

    def __init__(self, *args, params: TrafficParams | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.apply_params(params or TrafficParams())
        self.crash_time = 0.0
        self.stopped_time = 0.0

    def apply_params(self, p: TrafficParams) -> None:
        self.COMFORT_ACC_MAX = p.comfort_acc_max
        self.COMFORT_ACC_MIN = p.comfort_acc_min
        self.DISTANCE_WANTED = p.distance_wanted
        self.TIME_WANTED = p.time_wanted
        self.POLITENESS = p.politeness
        self.LANE_CHANGE_DELAY = p.lane_change_delay

    def predict_trajectory_constant_speed(self, times: np.ndarray) -> tuple[list[np.ndarray], list[float]]:
        """Positions and headings along the planned route at constant speed."""
        network = self.road.network
        lanes = [self.lane]
        lane_id = self.lane_index[2]
        for _from, _to, _id in self.route or []:
            if (_from, _to) == self.lane_index[:2]:
                continue
            road = network.graph.get(_from, {}).get(_to)
            if not road:
                break
            lanes.append(road[min(lane_id if _id is None else _id, len(road) - 1)])
        s0 = self.lane.local_coordinates(self.position)[0]
        positions, headings = [], []
        for t in times:
            s, k = s0 + self.speed * t, 0
            while k < len(lanes) - 1 and s > lanes[k].length:
                s -= lanes[k].length
                k += 1
            positions.append(lanes[k].position(s, 0.0))
            headings.append(lanes[k].heading_at(s))
        return positions, headings


class EgoVehicle(ForwardOnly, LocalLaneLookup, Vehicle):
    """The controlled car: highway-env's kinematic bicycle, with a cheap straight-line prediction.

    highway-env's default prediction deep-copies the vehicle for every right-of-way check.
    """

    def predict_trajectory_constant_speed(self, times: np.ndarray) -> tuple[list[np.ndarray], list[float]]:
        velocity = self.velocity
        return [self.position + velocity * t for t in times], [self.heading] * len(times)


class SpatialRoad(Road):
    """highway-env's Road with its quadratic searches made cheap without changing their results:
    the neighbour search in numpy, the collision check only over pairs that can touch."""

    steps: int = 0  # simulation steps taken (RegulatedRoad counts them too); keys the position cache
    _cache_key: tuple | None = None
    _positions: np.ndarray = np.zeros((0, 2))

    def _entities(self) -> list:
        return self.vehicles + self.objects

    def positions(self) -> np.ndarray:
        """Positions of all vehicles then all objects, recomputed when the scene changed."""
        entities = self._entities()
        key = (self.steps, tuple(map(id, entities)))
        if key != self._cache_key:
            self._positions = np.array([e.position for e in entities]).reshape(-1, 2)
            self._index = {id(e): i for i, e in enumerate(entities)}
            self._searchable = np.array([not isinstance(e, Landmark) for e in entities], dtype=bool)
            self._cache_key = key
        return self._positions

    def _lane_core(self) -> tuple[LaneTable, SearchLanes] | None:
        """The network's lane table and neighbour-search lanes (`sim.core`), built once per network;
        None when it has a lane the compiled kernels do not know (then highway-env's loop runs)."""
        cache = self.network.__dict__
        if "_mtsafe_core" not in cache:
            try:
                table = LaneTable.from_network(self.network)
                cache["_mtsafe_core"] = (table, SearchLanes.from_network(self.network, table))
            except TypeError:
                cache["_mtsafe_core"] = None
        return cache["_mtsafe_core"]

    def neighbour_vehicles(self, vehicle, lane_index: LaneIndex = None):
        """highway-env's `Road.neighbour_vehicles`, one compiled call (`sim.core.search.neighbours_of`,
        the same rule: tests/test_core.py checks it against highway-env's loop in real scenes)."""
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        core = self._lane_core()
        if core is None or (self.neighbour_vehicles_connected_lanes is not True):
            return super().neighbour_vehicles(vehicle, lane_index)
        table, search = core
        entities = self._entities()
        positions = self.positions()
        own = self._index.get(id(vehicle), -1)
        front, rear = neighbours_of(table.rows, search.start, search.lanes, search.offsets, table.index[lane_index],
                                    float(vehicle.position[0]), float(vehicle.position[1]), own, positions,
                                    self._searchable)
        return entities[front] if front >= 0 else None, entities[rear] if rear >= 0 else None

    def close_pairs(self, reach: np.ndarray) -> list[tuple[int, int]]:
        """Index pairs (i < j) of vehicles closer than reach[i] + reach[j]."""
        if len(self.vehicles) < 2:
            return []
        positions = np.array([v.position for v in self.vehicles])
        gaps = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=-1)
        i, j = np.nonzero(np.triu(gaps < reach[:, None] + reach[None, :], k=1))
        return list(zip(i.tolist(), j.tolist(), strict=True))

    def step(self, dt: float) -> None:
        """Road.step, checking collisions only for pairs that can touch during this step."""
        for vehicle in self.vehicles:
            vehicle.step(dt)
        reach = np.array([v.diagonal / 2 + abs(v.speed) * dt for v in self.vehicles])
        for i, j in self.close_pairs(reach):
            self.vehicles[i].handle_collisions(self.vehicles[j], dt)
        for vehicle in self.vehicles:
            for other in self.objects:
                vehicle.handle_collisions(other, dt)


def blocks(vehicle, other) -> bool:
    """Whether `vehicle` is ahead of `other` and within its width of `other`'s heading line (any
    orientation: across it, its length counts)."""
    offset = vehicle.position - other.position
    c, s = np.cos(other.heading), np.sin(other.heading)
    return bool(offset[0] * c + offset[1] * s > 0
                and abs(-offset[0] * s + offset[1] * c) < (other.WIDTH + vehicle.LENGTH) / 2)


class FastRoad(RegulatedRoad, SpatialRoad):
    """A regulated road (right of way at junctions) on top of `SpatialRoad`.

    The method order FastRoad -> RegulatedRoad -> SpatialRoad -> Road makes RegulatedRoad's step
    land on the fast collision step. `regulated=False` turns the right-of-way logic off: roads without
    junctions need none, and on them it only makes followers stop for the car ahead.
    """

    PREDICTION_HORIZON = 3.0  # [s], as in highway-env's is_conflict_possible

    def __init__(self, *args, regulated: bool = True, junction_roads: set | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.regulated = regulated
        self.junction_roads = junction_roads or set()

    def yielding_vehicle(self, v1, v2):
        """Who gives way: a car already inside a junction is committed, so the one still outside
        yields, and traffic never drives into an ego car inside a junction; otherwise highway-env's
        rule (lane priority, then the one behind). Stock regulation also stops cars inside the
        junction, which then block it for everyone (gridlock).

        A traffic car already in the ego's path ahead of it, with the ego not in its own path, never
        yields to the ego: stopping there cannot avoid the ego, it only blocks it (behaviour clones
        crept into such cars, or were hit standing behind them in the junction; docs/imitation.md)."""
        for ego, car in ((v1, v2), (v2, v1)):
            if isinstance(ego, EgoVehicle) and blocks(car, ego) and not blocks(ego, car):
                return ego
        inside1 = v1.lane_index[:2] in self.junction_roads
        inside2 = v2.lane_index[:2] in self.junction_roads
        if inside1 and isinstance(v1, EgoVehicle):
            return v2
        if inside2 and isinstance(v2, EgoVehicle):
            return v1
        if inside1 != inside2:
            return v2 if inside1 else v1
        return self.respect_priorities(v1, v2)

    def step(self, dt: float) -> None:
        if self.regulated:
            super().step(dt)
        else:
            self.steps += 1
            SpatialRoad.step(self, dt)

    @staticmethod
    def is_conflict_possible(v1, v2, horizon: int = 3, step: float = 0.25) -> bool:
        """highway-env's check (predicted footprints 1.5 L x 0.9 W overlap within the horizon), with
        the distance pre-check over all prediction times done at once."""
        times = np.arange(step, horizon, step)
        positions_1, headings_1 = v1.predict_trajectory_constant_speed(times)
        positions_2, headings_2 = v2.predict_trajectory_constant_speed(times)
        close = np.linalg.norm(np.asarray(positions_2) - np.asarray(positions_1), axis=1) <= v1.LENGTH
        for k in np.flatnonzero(close):
            if utils.rotated_rectangles_intersect(
                (positions_1[k], 1.5 * v1.LENGTH, 0.9 * v1.WIDTH, headings_1[k]),
                (positions_2[k], 1.5 * v2.LENGTH, 0.9 * v2.WIDTH, headings_2[k]),
            ):
                return True
        return False

    def enforce_road_rules(self) -> None:
        """highway-env's rule, evaluated only for pairs that can meet within the horizon."""
        for v in self.vehicles:
            if getattr(v, "is_yielding", False):
                if v.yield_timer >= self.YIELD_DURATION * self.REGULATION_FREQUENCY:
                    v.target_speed = v.lane.speed_limit
                    v.__dict__.pop("color", None)
                    v.is_yielding = False
                else:
                    v.yield_timer += 1
        reach = np.array([abs(v.speed) * self.PREDICTION_HORIZON + v.LENGTH for v in self.vehicles])
        for i, j in self.close_pairs(reach):
            v1, v2 = self.vehicles[i], self.vehicles[j]
            if self.is_conflict_possible(v1, v2):
                yielding = self.yielding_vehicle(v1, v2)
                if isinstance(yielding, TrafficVehicle):
                    yielding.color = self.YIELDING_COLOR
                    yielding.target_speed = 0
                    yielding.is_yielding = True
                    yielding.yield_timer = 0
