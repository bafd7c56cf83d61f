"""A road's vehicles as the arrays the compiled substep reads and writes, kept from step to step.

`sim.traffic.SpatialRoad` gathers its vehicles into a `TrafficArrays`, runs the kernels of every
substep on it, the right of way included. After an environment step (`SafeDrivingEnv._simulate`)
each object is written from its row when it is first read (`scatter_row`, `traffic.ArrayView`);
where nobody asked the road to hold the arrays, all are written at once (`scatter`). The next step
starts from the same arrays unless an object was written in between (`traffic.TrackedWrites`);
then they are gathered again. A car fed in or towed away adds or drops its rows (`with_vehicle`,
`without`). A vehicle's road following at a lane's end reads and writes that one vehicle
(`follow_road`).
"""

from __future__ import annotations

import operator
from dataclasses import dataclass

import numpy as np

from mtsafe_bench.sim.core.mobil import PARAMETERS as MOBIL_PARAMETERS
from mtsafe_bench.sim.core.regulation import route_table
from mtsafe_bench.sim.core.road import RoadArrays
from mtsafe_bench.sim.core.substep import PARAMETERS as ACTION_PARAMETERS
from mtsafe_bench.sim.core.substep import (
    STATE_ACCELERATION,
    STATE_COLUMNS,
    STATE_CRASHED,
    STATE_HAS_IMPACT,
    STATE_HEADING,
    STATE_IMPACT_X,
    STATE_IMPACT_Y,
    STATE_MAX_SPEED,
    STATE_MIN_SPEED,
    STATE_SPEED,
    STATE_STEERING,
    STATE_X,
    STATE_Y,
)


@dataclass
class TrafficArrays:
    """Vehicles (first) and objects of a road. Per vehicle: `state`, lane and target lane rows,
    lane-change timer; per traffic vehicle (`traffic`, indices of vehicles): IDM and MOBIL
    parameters, route lane; per entity (vehicles, then objects): position, heading, speed, body
    (x, y, heading, speed, length, width), target speed, searchable."""

    vehicles: list
    objects: list
    state: np.ndarray  # (vehicles, STATE_COLUMNS): `sim.core.substep.move_vehicles`' layout
    lanes: np.ndarray  # (vehicles,) int64
    targets: np.ndarray  # (vehicles,) int64, -1 for vehicles without a target lane (the ego)
    timers: np.ndarray  # (vehicles,)
    traffic: np.ndarray  # int64 indices of the traffic vehicles
    slots: list  # per vehicle, its index among the traffic vehicles, -1 for the others (the ego)
    slot_rows: np.ndarray  # (vehicles,) int64: `slots` as an array
    lane_changing: np.ndarray  # (traffic,) bool: enable_lane_change
    action_params: np.ndarray  # (traffic, sim.core.substep.PARAMETERS)
    mobil_params: np.ndarray  # (traffic, sim.core.mobil.PARAMETERS)
    route_lanes: np.ndarray  # (traffic,) int64: the lane index of the route's first road, -1: any
    route_spec: np.ndarray  # (traffic, longest route, 2) int64: per planned road its number and lane index
    route_count: np.ndarray  # (traffic,) int64: the planned roads in `route_spec` (`route_spec_of`)
    points: np.ndarray  # (entities, 2)
    headings: np.ndarray  # (entities,)
    speeds: np.ndarray  # (entities,)
    body: np.ndarray  # (entities, 6): x, y, heading, speed, length, width (`sim.core.collisions.collide`'s)
    target_speeds: np.ndarray  # (entities,)
    searchable: np.ndarray  # (entities,) bool

    @classmethod
    def gather(cls, vehicles: list, objects: list, traffic_class: type, arrays: RoadArrays,
               searchable: np.ndarray) -> TrafficArrays:
        index = arrays.table.index
        state = np.array([[v.position[0], v.position[1], v.heading, v.speed, v.action["acceleration"],
                           v.action["steering"], v.LENGTH, v.crashed, v.MIN_SPEED, v.MAX_SPEED,
                           *(v.impact if v.impact is not None else (0.0, 0.0)), v.impact is not None]
                          for v in vehicles], dtype=np.float64).reshape(-1, STATE_COLUMNS)
        traffic = [i for i, v in enumerate(vehicles) if type(v) is traffic_class]
        cars = [vehicles[i] for i in traffic]
        entities = vehicles + objects
        body = np.array([[e.position[0], e.position[1], e.heading, e.speed, e.LENGTH, e.WIDTH] for e in entities],
                        dtype=np.float64).reshape(-1, 6)
        is_traffic = np.zeros(len(vehicles), dtype=bool)
        is_traffic[traffic] = True
        slots = [-1] * len(vehicles)
        for n, i in enumerate(traffic):
            slots[i] = n
        specs = [route_spec_of(v.route, arrays.road_numbers) for v in cars]
        route_spec = np.full((len(cars), max(map(len, specs), default=0) or 1, 2), -1, dtype=np.int64)
        for n, spec in enumerate(specs):
            if spec:
                route_spec[n, :len(spec)] = spec
        return cls(
            vehicles=list(vehicles), objects=list(objects), state=state,
            lanes=np.array([index[v.lane_index] for v in vehicles], dtype=np.int64),
            targets=np.array([index[v.target_lane_index] if t else -1 for v, t in zip(vehicles, is_traffic,
                                                                                        strict=True)], dtype=np.int64),
            timers=np.array([v.timer if t else 0.0 for v, t in zip(vehicles, is_traffic, strict=True)],
                            dtype=np.float64),
            traffic=np.array(traffic, dtype=np.int64),
            slots=slots,
            slot_rows=np.array(slots, dtype=np.int64),
            lane_changing=np.array([v.enable_lane_change for v in cars], dtype=bool),
            action_params=np.array([[v.target_speed, v.DELTA, v.COMFORT_ACC_MAX, v.COMFORT_ACC_MIN, v.DISTANCE_WANTED,
                                     v.TIME_WANTED, v.ACC_MAX, v.LENGTH, v.TAU_PURSUIT, v.KP_LATERAL, v.KP_HEADING,
                                     v.MAX_STEERING_ANGLE] for v in cars],
                                   dtype=np.float64).reshape(-1, ACTION_PARAMETERS),
            mobil_params=np.array([[v.DELTA, v.COMFORT_ACC_MAX, v.COMFORT_ACC_MIN, v.DISTANCE_WANTED, v.TIME_WANTED,
                                    v.POLITENESS, v.LANE_CHANGE_DELAY, v.LANE_CHANGE_MIN_ACC_GAIN,
                                    v.LANE_CHANGE_MAX_BRAKING_IMPOSED] for v in cars],
                                  dtype=np.float64).reshape(-1, MOBIL_PARAMETERS),
            route_lanes=np.array([route_lane(v) for v in cars], dtype=np.int64),
            route_spec=route_spec,
            route_count=np.array(list(map(len, specs)), dtype=np.int64),
            points=np.ascontiguousarray(body[:, :2]), headings=body[:, 2].copy(), speeds=body[:, 3].copy(),
            body=body,
            target_speeds=np.array([getattr(e, "target_speed", 0.0) if i < len(vehicles) else 0.0
                                    for i, e in enumerate(entities)], dtype=np.float64),
            searchable=searchable,
        )

    def with_vehicle(self, vehicle, traffic_class: type, arrays: RoadArrays, searchable: np.ndarray) -> TrafficArrays:
        """These arrays with one more vehicle after the others (a car fed in): its rows as `gather`
        makes them, so that the arrays stay equal to the objects without gathering them all again.
        `searchable`: the road's, for the entities with the new vehicle."""
        n = len(self.vehicles)
        new = TrafficArrays.gather([vehicle], [], traffic_class, arrays, searchable[n:n + 1])
        is_traffic = len(new.traffic) == 1
        width = max(self.route_spec.shape[1], new.route_spec.shape[1])

        def widen(spec: np.ndarray) -> np.ndarray:
            if spec.shape[1] == width:
                return spec
            wide = np.full((spec.shape[0], width, 2), -1, dtype=np.int64)
            wide[:, :spec.shape[1]] = spec
            return wide

        def per_entity(mine: np.ndarray, its: np.ndarray) -> np.ndarray:
            return np.concatenate([mine[:n], its, mine[n:]])

        def per_traffic(mine: np.ndarray, its: np.ndarray) -> np.ndarray:
            return np.concatenate([mine, its]) if is_traffic else mine

        return TrafficArrays(
            vehicles=[*self.vehicles, vehicle], objects=list(self.objects),
            state=np.concatenate([self.state, new.state]), lanes=np.concatenate([self.lanes, new.lanes]),
            targets=np.concatenate([self.targets, new.targets]), timers=np.concatenate([self.timers, new.timers]),
            traffic=np.append(self.traffic, n) if is_traffic else self.traffic.copy(),
            slots=[*self.slots, len(self.traffic) if is_traffic else -1],
            slot_rows=np.append(self.slot_rows, len(self.traffic) if is_traffic else -1),
            lane_changing=per_traffic(self.lane_changing, new.lane_changing),
            action_params=per_traffic(self.action_params, new.action_params),
            mobil_params=per_traffic(self.mobil_params, new.mobil_params),
            route_lanes=per_traffic(self.route_lanes, new.route_lanes),
            route_spec=per_traffic(widen(self.route_spec), widen(new.route_spec)),
            route_count=per_traffic(self.route_count, new.route_count),
            points=per_entity(self.points, new.points), headings=per_entity(self.headings, new.headings),
            speeds=per_entity(self.speeds, new.speeds), body=per_entity(self.body, new.body),
            target_speeds=per_entity(self.target_speeds, new.target_speeds), searchable=searchable,
        )

    def without(self, kept: np.ndarray, searchable: np.ndarray) -> TrafficArrays:
        """These arrays less the vehicles not `kept` (a bool per vehicle: those towed away), the
        others in their order. `searchable`: the road's, for the entities left."""
        entities = np.concatenate([kept, np.ones(len(self.objects), dtype=bool)])
        renumbered = np.cumsum(kept) - 1  # a kept vehicle's new index
        kept_traffic = kept[self.traffic]
        traffic = renumbered[self.traffic[kept_traffic]]
        slot_rows = np.full(int(kept.sum()), -1, dtype=np.int64)
        slot_rows[traffic] = np.arange(len(traffic))
        return TrafficArrays(
            vehicles=[v for v, keep in zip(self.vehicles, kept.tolist(), strict=True) if keep],
            objects=list(self.objects), state=self.state[kept], lanes=self.lanes[kept], targets=self.targets[kept],
            timers=self.timers[kept], traffic=traffic, slots=slot_rows.tolist(), slot_rows=slot_rows,
            lane_changing=self.lane_changing[kept_traffic], action_params=self.action_params[kept_traffic],
            mobil_params=self.mobil_params[kept_traffic], route_lanes=self.route_lanes[kept_traffic],
            route_spec=self.route_spec[kept_traffic], route_count=self.route_count[kept_traffic],
            points=self.points[entities], headings=self.headings[entities], speeds=self.speeds[entities],
            body=self.body[entities], target_speeds=self.target_speeds[entities], searchable=searchable,
        )

    def describes(self, vehicles: list, objects: list) -> bool:
        """Whether these are still the road's entities within a step (cheap: their counts)."""
        return len(vehicles) == len(self.vehicles) and len(objects) == len(self.objects)

    def holds(self, vehicles: list, objects: list) -> bool:
        """Whether these are the very entities of the arrays, in their order (the arrays keep them
        alive, so no new one can take an old one's identity)."""
        return (self.describes(vehicles, objects) and all(map(operator.is_, vehicles, self.vehicles))
                and all(map(operator.is_, objects, self.objects)))

    def read_step_inputs(self) -> None:
        """Re-read what may change between steps without marking the arrays stale: the action and
        speed range of every vehicle that is not traffic (highway-env's action type sets the ego's at
        each step; the traffic's actions are the kernels' output) and the objects' bodies
        (highway-env's classes, whose writes nobody tracks)."""
        state = self.state
        for i in (i for i, slot in enumerate(self.slots) if slot < 0):
            vehicle = self.vehicles[i]
            state[i, STATE_ACCELERATION] = vehicle.action["acceleration"]
            state[i, STATE_STEERING] = vehicle.action["steering"]
            state[i, STATE_MIN_SPEED], state[i, STATE_MAX_SPEED] = vehicle.MIN_SPEED, vehicle.MAX_SPEED
        if self.objects:
            n = len(self.vehicles)
            body = np.array([[o.position[0], o.position[1], o.heading, o.speed, o.LENGTH, o.WIDTH]
                             for o in self.objects], dtype=np.float64)
            self.body[n:] = body
            self.points[n:], self.headings[n:], self.speeds[n:] = body[:, :2], body[:, 2], body[:, 3]

    def follow_road(self, i: int, n: int, arrays: RoadArrays) -> None:
        """Vehicle i's (traffic vehicle n's) `follow_road`, on its object brought up to date first."""
        vehicle = self.vehicles[i]
        vehicle.position[0], vehicle.position[1] = self.state[i, STATE_X], self.state[i, STATE_Y]
        road = vehicle.road
        stale = road._stale  # this road's own write, read back below
        vehicle.target_lane_index = arrays.table.keys[self.targets[i]]
        vehicle.follow_road()
        road._stale = stale
        self.targets[i] = arrays.table.index[vehicle.target_lane_index]
        self.route_lanes[n] = route_lane(vehicle)
        spec = route_spec_of(vehicle.route, arrays.road_numbers)  # the road following pops the route
        if len(spec) > self.route_spec.shape[1]:
            self.route_spec = np.pad(self.route_spec, ((0, 0), (0, len(spec) - self.route_spec.shape[1]), (0, 0)),
                                     constant_values=-1)
        if spec:
            self.route_spec[n, :len(spec)] = spec
        self.route_count[n] = len(spec)

    def route_table(self, arrays: RoadArrays) -> tuple[np.ndarray, np.ndarray]:
        """`traffic.route_table(arrays, vehicles, lanes)` of these vehicles on their held lanes, in one
        compiled call (`sim.core.regulation.route_table`)."""
        return route_table(arrays.road, arrays.lane_id, arrays.road_rows, arrays.road_lanes, self.lanes,
                           self.slot_rows, self.route_spec, self.route_count)

    def set_target_speed(self, i: int, n: int, speed: float) -> None:
        """Vehicle i's (traffic vehicle n's) target speed, in its object and the arrays."""
        self.vehicles[i].target_speed = speed
        self.action_params[n, 0] = self.target_speeds[i] = speed

    def read_target_speeds(self) -> None:
        """Re-read the traffic's target speeds from the objects (the right of way sets them)."""
        speeds = [self.vehicles[i].target_speed for i in self.traffic.tolist()]
        self.action_params[:, 0] = speeds
        self.target_speeds[self.traffic] = speeds

    def scatter(self, arrays: RoadArrays, traffic_class: type) -> None:
        """Write the vehicles' state back into their objects (the objects' own collisions were written
        as they happened)."""
        keys, lanes = arrays.table.keys, arrays.lanes
        for vehicle, row, lane, target, timer in zip(self.vehicles, self.state.tolist(), self.lanes.tolist(),
                                                     self.targets.tolist(), self.timers.tolist(), strict=True):
            write_state(vehicle, row, keys[lane], lanes[lane], keys[target] if type(vehicle) is traffic_class else None,
                        timer)

    def scatter_row(self, i: int, arrays: RoadArrays, traffic_class: type) -> None:
        """`scatter` of vehicle i alone."""
        vehicle, lane, target = self.vehicles[i], int(self.lanes[i]), int(self.targets[i])
        keys = arrays.table.keys
        write_state(vehicle, self.state[i].tolist(), keys[lane], arrays.lanes[lane],
                    keys[target] if type(vehicle) is traffic_class else None, float(self.timers[i]))


def write_state(vehicle, row: list, lane_index: tuple, lane, target_lane_index: tuple | None, timer: float) -> None:
    """One vehicle's row of `TrafficArrays.state` and its lanes into its object: into the instance
    dictionary, since these writes make the object equal to the arrays, which `traffic.TrackedWrites`
    would take for a change (and `traffic.ArrayView` would answer by reading the arrays again).
    `target_lane_index` None: not a traffic vehicle (no target lane or lane-change timer)."""
    attributes = vehicle.__dict__
    position, action = attributes["position"], attributes["action"]
    position[0], position[1] = row[STATE_X], row[STATE_Y]
    attributes["heading"], attributes["speed"] = row[STATE_HEADING], row[STATE_SPEED]
    action["acceleration"], action["steering"] = row[STATE_ACCELERATION], row[STATE_STEERING]
    attributes["crashed"] = row[STATE_CRASHED] != 0.0
    impact = row[STATE_HAS_IMPACT] != 0.0
    attributes["impact"] = np.array([row[STATE_IMPACT_X], row[STATE_IMPACT_Y]]) if impact else None
    attributes["lane_index"], attributes["lane"] = lane_index, lane
    if target_lane_index is not None:
        attributes["target_lane_index"], attributes["timer"] = target_lane_index, timer


def route_spec_of(route: list | None, numbers: dict) -> list[tuple[int, int]]:
    """A route as `sim.core.regulation.route_table` reads it: per planned road, its number in the
    network (-1: none such) and the lane index asked for there (-1: any)."""
    return [(numbers.get((_from, _to), -1), -1 if _id is None else _id) for _from, _to, _id in route or ()]


def route_lane(vehicle) -> int:
    """The lane index the route asks for on its first road (-1: any), as MOBIL reads it."""
    route = vehicle.route
    return route[0][2] if route and route[0][2] is not None else -1
