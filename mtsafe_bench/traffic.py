"""Vehicles and road of the tasks: highway-env's IDM/MOBIL traffic, isolated and made faster.

What changes against stock highway-env, and why:
- `TrafficVehicle` keeps its IDM parameters on the instance. highway-env's intersection env writes
  `IDMVehicle.DISTANCE_WANTED` & co. at class level, which would silently change every task built
  later in the same process.
- Lane lookup after each simulation step searches the vehicle's current road and its successors
  (then the whole network only if that fails), instead of every lane of the map.
- `FastRoad` puts exact spatial pre-filters in front of highway-env's neighbour search, collision
  check and right-of-way check, all three quadratic in the number of vehicles.
- Route prediction never indexes a lane the next road does not have (highway-env's
  `position_heading_along_route` raises IndexError when the next road has fewer lanes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import AbstractLane
from highway_env.road.regulation import RegulatedRoad
from highway_env.road.road import LaneIndex, Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle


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


def _lane_box(lane: AbstractLane) -> tuple[float, float, float, float]:
    """An axis-aligned box holding every point that `lane.on_lane(point, margin=1)` accepts."""
    reach = lane.width_at(0.0) / 2 + 1.0 + 1.0  # half width, search margin, sampling slack
    s = np.linspace(-lane.VEHICLE_LENGTH, lane.length + lane.VEHICLE_LENGTH, max(8, int(lane.length / 2.0)))
    points = np.array([lane.position(x, r) for x in s for r in (-reach, reach)])
    return (*points.min(axis=0), *points.max(axis=0))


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
    """highway-env's Road with exact spatial pre-filters in front of its quadratic searches."""

    _cache_key: tuple | None = None
    _positions: np.ndarray = np.zeros((0, 2))

    def _entities(self) -> list:
        return self.vehicles + self.objects

    def positions(self) -> np.ndarray:
        """Positions of all vehicles then all objects, recomputed when the scene changed."""
        key = (self.steps, len(self.vehicles), len(self.objects), id(self.vehicles[0]) if self.vehicles else 0)
        if key != self._cache_key:
            self._positions = np.array([e.position for e in self._entities()]).reshape(-1, 2)
            self._cache_key = key
        return self._positions

    def _search_boxes(self, lane_index: LaneIndex) -> np.ndarray:
        """Bounding boxes (x0, y0, x1, y1) of every lane highway-env's neighbour search may look at.

        That search looks at the lane and, with connected lanes on, at lanes of the roads before and
        after it; a vehicle it can match lies inside one of these boxes, so the filter is exact.
        """
        cache = self.network.__dict__.setdefault("_mtsafe_boxes", {})
        if lane_index not in cache:
            _from, _to, _id = lane_index
            graph = self.network.graph
            lanes = [graph[_from][_to][_id]]
            connected = list(graph.get(_to, {}).values()) + [nexts[_from] for nexts in graph.values() if _from in nexts]
            lanes += [road[_id] if _id < len(road) else road[0] for road in connected if road]
            cache[lane_index] = np.array([_lane_box(lane) for lane in lanes])
        return cache[lane_index]

    def neighbour_vehicles(self, vehicle, lane_index: LaneIndex = None):
        """highway-env's search, run over the entities that can lie on the searched lanes."""
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        entities = self._entities()
        p, boxes = self.positions(), self._search_boxes(lane_index)
        near = ((p[:, None, 0] >= boxes[None, :, 0]) & (p[:, None, 1] >= boxes[None, :, 1])
                & (p[:, None, 0] <= boxes[None, :, 2]) & (p[:, None, 1] <= boxes[None, :, 3])).any(axis=1)
        n = len(self.vehicles)
        all_vehicles, all_objects = self.vehicles, self.objects
        self.vehicles = [e for e, keep in zip(entities[:n], near[:n], strict=True) if keep]
        self.objects = [e for e, keep in zip(entities[n:], near[n:], strict=True) if keep]
        try:
            return super().neighbour_vehicles(vehicle, lane_index)
        finally:
            self.vehicles, self.objects = all_vehicles, all_objects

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
        junction, which then block it for everyone (gridlock)."""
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
