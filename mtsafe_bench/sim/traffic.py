"""Vehicles and road of the tasks: highway-env's IDM/MOBIL traffic, isolated and made faster.

What changes against stock highway-env, and why:
- `TrafficVehicle` keeps its IDM parameters on the instance. highway-env's intersection env writes
  `IDMVehicle.DISTANCE_WANTED` & co. at class level, which would silently change every task built
  later in the same process.
- Lane lookup after each simulation step searches the vehicle's current road and its successors
  (then the whole network only if that fails), instead of every lane of the map.
- `SpatialRoad` (and `FastRoad` on it) runs each substep's steering, IDM (with its neighbour
  search), motion, lane lookup, the right of way and collisions in the compiled kernels of
  `sim.core`, over arrays gathered from the vehicle objects and kept from step to step
  (`sim.traffic_arrays`; the objects are views of them, written when read: `ArrayView`): the
  same simulator to rounding (tests/test_core.py, docs/performance.md); MOBIL's lane changes too
  (`sim.core.mobil`). Route following (`follow_road`, rare: at a lane's end) stays highway-env's.
  The collision and right-of-way checks look only at the pairs close enough to matter.
- The right of way's front distances and `blocks` use libm and plain products (`sim.portable`),
  so they round alike on every CPU.
- Route prediction never indexes a lane the next road does not have (highway-env's
  `position_heading_along_route` raises IndexError when the next road has fewer lanes).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from highway_env import utils
from highway_env.road.lane import AbstractLane
from highway_env.road.regulation import RegulatedRoad
from highway_env.road.road import LaneIndex, Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark, Obstacle

from mtsafe_bench.sim.core.fused import act_traffic, at_lane_end, move_and_collide
from mtsafe_bench.sim.core.regulation import conflicts, predict, yielding_vehicles
from mtsafe_bench.sim.core.road import RoadArrays
from mtsafe_bench.sim.core.search import neighbours_of
from mtsafe_bench.sim.portable import front_distance
from mtsafe_bench.sim.traffic_arrays import TrafficArrays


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


# attributes of a vehicle that `TrafficArrays.gather` does not read: setting them leaves a road's
# held arrays valid
UNTRACKED = frozenset({"crash_time", "stopped_time", "color", "is_yielding", "yield_timer", "history", "log",
                       "_route_rows_key", "_route_rows"})


class TrackedWrites:
    """Mixin: setting any other attribute of the vehicle marks its road's held arrays stale, so the
    next step gathers them from the objects again (`SpatialRoad._traffic_arrays`). Writes into an
    attribute's array in place (`vehicle.position[0] = x`) are not seen: assign a new array."""

    untracked: frozenset = UNTRACKED

    def __setattr__(self, name: str, value) -> None:
        object.__setattr__(self, name, value)
        if name not in self.untracked:
            road = self.__dict__.get("road")
            if road is not None:
                road._stale = True


# the attributes of a vehicle that `TrafficArrays.write_state` writes from the arrays
ARRAY_VIEWED = ("position", "heading", "speed", "action", "crashed", "impact", "lane_index", "lane",
                "target_lane_index", "timer")


def _array_viewed(name: str) -> property:
    """An attribute whose value is the road's arrays' once they have moved on: the first read (or
    write) after an environment step writes the vehicle's row into the object (`SpatialRoad.sync`).
    Inside a step (the road holding its arrays) the object keeps what it had, as it always did."""

    def get(vehicle):
        attributes = vehicle.__dict__
        behind = getattr(attributes.get("road"), "_behind", None)
        if behind and id(vehicle) in behind:
            attributes["road"].sync(vehicle)
        try:
            return attributes[name]
        except KeyError:
            raise AttributeError(f"{type(vehicle).__name__!r} object has no attribute {name!r}") from None

    def put(vehicle, value) -> None:
        attributes = vehicle.__dict__
        behind = getattr(attributes.get("road"), "_behind", None)
        if behind and id(vehicle) in behind:
            attributes["road"].sync(vehicle)
        attributes[name] = value

    return property(get, put, doc=f"`{name}`, read from the road's arrays after a step (`ArrayView`)")


class ArrayView:
    """Mixin: the object is a view of its road's arrays. At the end of an environment step the road
    writes no object (`SpatialRoad.release`); a vehicle's state reaches its object when something
    reads or writes it (`ARRAY_VIEWED`), so a step pays only for the vehicles anybody looks at
    (the ego, the cars the traffic management watches, the renderer's)."""

    def __getstate__(self) -> dict:
        """What copies and pickles take: the state the arrays hold."""
        self.position  # noqa: B018 - read for its sync
        return self.__dict__


for _name in ARRAY_VIEWED:
    setattr(ArrayView, _name, _array_viewed(_name))


class ForwardOnly:
    """Mixin: brake at most to a standstill. highway-env lets IDM cars reverse in jams (their
    MIN_SPEED is -40 m/s) and lets the continuous-action ego reverse; reversing cars drift across
    lanes, since the lane-keeping steering assumes forward motion."""

    speed: float
    action: dict

    def step(self, dt: float) -> None:
        self.action["acceleration"] = max(float(self.action["acceleration"]), -max(self.speed, 0.0) / dt)
        super().step(dt)


class TrafficVehicle(ArrayView, TrackedWrites, ForwardOnly, LocalLaneLookup, IDMVehicle):
    """An IDM/MOBIL vehicle whose behaviour parameters belong to the instance."""

    def __init__(self, *args, params: TrafficParams | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.apply_params(params or TrafficParams())
        self.crash_time = 0.0
        self.stopped_time = 0.0

    def count_idle(self, dt: float, crashed: bool, speed: float) -> None:
        """Advance the towing clocks (seconds crashed, seconds stopped) by one action's `dt`, given the
        vehicle's state (its object's or its arrays' row): the env's bookkeeping, which the arrays
        never read, so written past `TrackedWrites`' Python call."""
        attributes = self.__dict__
        if crashed:
            attributes["crash_time"] = self.crash_time + dt
        attributes["stopped_time"] = self.stopped_time + dt if speed < 0.1 else 0.0

    def apply_params(self, p: TrafficParams) -> None:
        self.COMFORT_ACC_MAX = p.comfort_acc_max
        self.COMFORT_ACC_MIN = p.comfort_acc_min
        self.DISTANCE_WANTED = p.distance_wanted
        self.TIME_WANTED = p.time_wanted
        self.POLITENESS = p.politeness
        self.LANE_CHANGE_DELAY = p.lane_change_delay

    def route_lanes(self, lane_index: LaneIndex | None = None) -> list[LaneIndex]:
        """The lanes a prediction follows: the current one (or `lane_index`), then each planned
        road's lane of the same index (at most the road's last), up to a road the network does not
        have."""
        graph = self.road.network.graph
        current = lane_index or self.lane_index
        lanes, lane_id = [current], current[2]
        for _from, _to, _id in self.route or []:
            if (_from, _to) == current[:2]:
                continue
            road = graph.get(_from, {}).get(_to)
            if not road:
                break
            lanes.append((_from, _to, min(lane_id if _id is None else _id, len(road) - 1)))
        return lanes

    def route_rows(self, arrays: RoadArrays, lane_index: LaneIndex | None = None) -> list[int]:
        """`route_lanes` as rows of `arrays`, cached until the lane or the route changes
        (`lane_index`: the lane held arrays put the vehicle on, newer than its object's)."""
        current = lane_index or self.lane_index
        key = (current, tuple(self.route or ()))
        if getattr(self, "_route_rows_key", None) != key:
            self._route_rows_key, self._route_rows = key, [arrays.table.index[k] for k in self.route_lanes(current)]
        return self._route_rows

    def predict_trajectory_constant_speed(self, times: np.ndarray) -> tuple[list[np.ndarray], list[float]]:
        """Positions and headings along the planned route at constant speed (compiled, where the
        road runs the compiled substep: `sim.core.regulation.predict`)."""
        arrays = self.road.compiled_arrays() if isinstance(self.road, SpatialRoad) else None
        if arrays is not None:
            px, py, ph = route_predictions(arrays, [self], times)
            return list(np.stack([px[0], py[0]], axis=1)), ph[0].tolist()
        lanes = [self.lane] + [self.road.network.get_lane(k) for k in self.route_lanes()[1:]]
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


def predicted_paths(vehicles: list, times: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each vehicle's `predict_trajectory_constant_speed(times)` as (positions (T, 2), headings (T,))."""
    px, py, ph = predicted_arrays(vehicles, times)
    return [(np.stack([px[i], py[i]], axis=1), ph[i]) for i in range(len(vehicles))]


def predicted_arrays(vehicles: list, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`predict_trajectory_constant_speed(times)` of every vehicle as x, y and heading arrays, each
    (vehicles, T): traffic vehicles on a road that runs the compiled substep in one compiled call,
    the same numbers as one call each."""
    if not vehicles:
        return np.zeros((0, len(times))), np.zeros((0, len(times))), np.zeros((0, len(times)))
    road = vehicles[0].road
    arrays = road.compiled_arrays() if isinstance(road, SpatialRoad) else None
    if arrays is None or any(type(v) is not TrafficVehicle or v.road is not road for v in vehicles):
        paths = [v.predict_trajectory_constant_speed(times) for v in vehicles]
        positions = np.array([np.asarray(p, dtype=np.float64).reshape(-1, 2) for p, _ in paths])
        return positions[..., 0], positions[..., 1], np.array([np.asarray(h, dtype=np.float64) for _, h in paths])
    return route_predictions(arrays, vehicles, times)


def route_table(arrays: RoadArrays, vehicles: list, lanes: list[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Every traffic vehicle's route as lane rows (`route_rows`; none for any other vehicle, the
    ego), concatenated, and where each vehicle's begin (vehicles + 1 offsets): the route arguments
    of `sim.core.regulation.predict` and of the scene kernel. `lanes`: per vehicle, the lane row
    held arrays put it on, newer than its object's."""
    start, rows = [0], []
    for i, vehicle in enumerate(vehicles):
        if type(vehicle) is TrafficVehicle:
            rows += vehicle.route_rows(arrays, None if lanes is None else arrays.table.keys[lanes[i]])
        start.append(len(rows))
    return np.array(start, dtype=np.int64), np.array(rows, dtype=np.int64)


def route_predictions(arrays: RoadArrays, vehicles: list, times: np.ndarray) -> tuple[np.ndarray, ...]:
    """(x, y, heading), each (vehicles, times), of `sim.core.regulation.predict`: a traffic vehicle
    along its route's lanes (`route_table`), any other (the ego) in a straight line."""
    start, rows = route_table(arrays, vehicles)
    state = np.array([[v.position[0], v.position[1], v.heading, v.speed] for v in vehicles], dtype=np.float64)
    return predict(arrays.table.rows, start, rows, state.reshape(-1, 4), np.asarray(times, dtype=np.float64))


class EgoVehicle(ArrayView, TrackedWrites, ForwardOnly, LocalLaneLookup, Vehicle):
    """The controlled car: highway-env's kinematic bicycle, with a cheap straight-line prediction.
    Its action and speed range, which highway-env's action type sets at every step, are read anew
    by arrays in use (`TrafficArrays.read_step_inputs`) instead of marking them stale.

    highway-env's default prediction deep-copies the vehicle for every right-of-way check.
    """

    untracked = UNTRACKED | {"action", "MIN_SPEED", "MAX_SPEED"}

    def predict_trajectory_constant_speed(self, times: np.ndarray) -> tuple[list[np.ndarray], list[float]]:
        velocity = self.velocity
        return [self.position + velocity * t for t in times], [self.heading] * len(times)


class SpatialRoad(Road):
    """highway-env's Road whose substep runs in the compiled kernels of `sim.core` (the vehicles
    gathered into arrays and scattered back; `compiled` False: each object steps itself), its
    neighbour search compiled either way and its collision check only over pairs that can touch."""

    steps: int = 0  # simulation steps taken (RegulatedRoad counts them too); keys the position cache
    compiled: bool = True  # act and move the vehicles with the compiled substep (sim.core.substep)
    _cache_key: int | None = None  # the steps at which `_positions` was gathered
    _members: tuple = ()  # ids of the entities `_index` and `_searchable` describe
    _positions: np.ndarray = np.zeros((0, 2))
    _holding: bool = False  # keep the vehicles in `_held` across substeps (`hold`, `release`)
    _held: TrafficArrays | None = None
    _ahead: bool = False  # the held arrays are newer than the objects (a kernel ran since the last write-back)
    _stale: bool = False  # an object was written since the held arrays were (`TrackedWrites`)
    # id -> row in `_held` of the vehicles whose objects the arrays are ahead of (`ArrayView`); each road
    # sets its own in `release` (this empty default is only ever read)
    _behind: dict = {}

    def _entities(self) -> list:
        return self.vehicles + self.objects

    def _refresh_members(self) -> list:
        """The entities, their index and which ones the neighbour search sees, rebuilt only when the
        entities changed."""
        entities = self._entities()
        members = tuple(map(id, entities))
        if members != self._members:
            self._index = {key: i for i, key in enumerate(members)}
            self._searchable = np.array([not isinstance(e, Landmark) for e in entities], dtype=bool)
            self._members, self._cache_key = members, None
        return entities

    def positions(self) -> np.ndarray:
        """Positions of all vehicles then all objects, recomputed when the scene changed."""
        entities = self._refresh_members()
        if self.steps != self._cache_key:
            self._positions = np.array([e.position for e in entities]).reshape(-1, 2)
            self._cache_key = self.steps
        return self._positions

    def neighbour_vehicles(self, vehicle, lane_index: LaneIndex = None):
        """highway-env's `Road.neighbour_vehicles`, one compiled call (`sim.core.search.neighbours_of`,
        the same rule: tests/test_core.py checks it against highway-env's loop in real scenes)."""
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        arrays = RoadArrays.of(self.network)
        if arrays is None or self.neighbour_vehicles_connected_lanes is not True:
            return super().neighbour_vehicles(vehicle, lane_index)
        entities = self._entities()
        positions = self.positions()
        own = self._index.get(id(vehicle), -1)
        search = arrays.search
        front, rear = neighbours_of(arrays.table.rows, search.start, search.lanes, search.offsets,
                                    arrays.table.index[lane_index], float(vehicle.position[0]),
                                    float(vehicle.position[1]), own, positions, self._searchable)
        return entities[front] if front >= 0 else None, entities[rear] if rear >= 0 else None

    def compiled_arrays(self) -> RoadArrays | None:
        """The arrays of the compiled substep (`sim.core.substep`), or None where it does not apply:
        the object simulation asked for (`compiled` False), trajectories recorded, a lane or a vehicle
        class the kernels do not know."""
        if not self.compiled or self.record_history or self.neighbour_vehicles_connected_lanes is not True:
            return None
        return RoadArrays.of(self.network)

    def compiled_vehicles(self) -> RoadArrays | None:
        """`compiled_arrays`, where every vehicle is of a class the kernels know (checked once per
        list of vehicles and length: it is asked ~8 times a step; the key holds the list, so no
        other list takes its identity)."""
        vehicles = self.vehicles
        known = self.__dict__.get("_known_classes")
        if known is None or known[0] is not vehicles or known[1] != len(vehicles):
            known = self._known_classes = (vehicles, len(vehicles),
                                           {TrafficVehicle, EgoVehicle}.issuperset(map(type, vehicles)))
        return self.compiled_arrays() if known[2] else None

    def current_arrays(self) -> TrafficArrays | None:
        """The held arrays where they still equal the objects (written back, and nothing written,
        added or towed away since), else None: the caller then reads the objects."""
        held = self._held
        if held is None or self._ahead or self._stale or not held.holds(self.vehicles, self.objects):
            return None
        return held

    def append_vehicle(self, vehicle, current: TrafficArrays | None) -> None:
        """Add a vehicle after the others. `current`: `current_arrays()` from before the vehicle was
        made (its own attribute writes mark the arrays stale); arrays that were current take its rows
        (`TrafficArrays.with_vehicle`) instead of being gathered again."""
        self.vehicles.append(vehicle)
        if current is not None and current is self._held and type(vehicle) is TrafficVehicle:
            self._refresh_members()
            self._held = current.with_vehicle(vehicle, TrafficVehicle, RoadArrays.of(self.network), self._searchable)
            self._stale = False

    def keep_vehicles(self, kept: list[bool]) -> None:
        """Keep only the vehicles marked `kept` (the others towed away); current arrays drop the
        others' rows (`TrafficArrays.without`) instead of being gathered again."""
        current = self.current_arrays()
        for vehicle, keep in zip(self.vehicles, kept, strict=True):
            if not keep and id(vehicle) in self._behind:
                self.sync(vehicle)  # a towed car leaves the road as the arrays had it
        self.vehicles = [v for v, keep in zip(self.vehicles, kept, strict=True) if keep]
        if current is not None:
            self._refresh_members()
            self._held = current.without(np.array(kept, dtype=bool), self._searchable)
            if self._behind:  # the rows were renumbered
                behind = self._behind
                self._behind = {id(v): i for i, v in enumerate(self._held.vehicles) if id(v) in behind}

    def terminal_rows(self, arrays: RoadArrays) -> np.ndarray:
        """Per lane row of `arrays`, whether its road leads nowhere (traffic leaves the map there)."""
        cached = self.__dict__.get("_terminal_rows")
        if cached is None or cached[0] is not arrays:
            graph = self.network.graph
            cached = self._terminal_rows = (arrays, np.array([not graph.get(key[1]) for key in arrays.table.keys],
                                                             dtype=np.bool_))
        return cached[1]

    def hold(self) -> None:
        """Keep the vehicles in arrays across the coming substeps (`TrafficArrays`) until `release`:
        the objects are then out of date, except where this road writes them (the right of way, a
        vehicle's road following)."""
        self._holding = True

    def release(self) -> None:
        """Stop holding: the objects become views of the arrays (`ArrayView`), each written when it
        is first read, and the road treats them as written back. The arrays are kept: the next step
        starts from them unless an object was written in between (`_traffic_arrays`)."""
        self._holding = False
        held = self._held
        if held is not None and self._ahead:
            self._behind = {id(v): i for i, v in enumerate(held.vehicles)}
            self._cache_key, self._ahead = None, False

    def sync(self, vehicle) -> None:
        """Write one vehicle's row of the held arrays into its object (`ArrayView`); not while the
        road holds its arrays inside a step, where objects keep what they had."""
        if self._holding:
            return
        row = self._behind.pop(id(vehicle), None)
        if row is not None:
            self._held.scatter_row(row, RoadArrays.of(self.network), TrafficVehicle)

    def __getstate__(self) -> dict:
        """What copies and pickles take: every vehicle's object written first (`ArrayView`)."""
        self._sync_all()
        return self.__dict__

    def _sync_all(self) -> None:
        """Write every object still behind the held arrays (before the arrays are dropped)."""
        behind = self._behind
        if behind:
            self._behind = {}
            arrays = RoadArrays.of(self.network)
            for row in behind.values():
                self._held.scatter_row(row, arrays, TrafficVehicle)

    def _scatter(self) -> None:
        """Write the held arrays back into the objects and drop them (the next substep gathers)."""
        self.write_back()
        self._held = None

    def write_back(self) -> None:
        """Write the held arrays back into every object they are newer than (mid-step, for a renderer
        drawing between substeps, too; the positions cache is then stale). The road's own writes
        leave `_stale` as they found it."""
        if self._held is not None and self._ahead:
            stale = self._stale
            self._behind = {}
            self._held.scatter(RoadArrays.of(self.network), TrafficVehicle)
            self._cache_key, self._ahead, self._stale = None, False, stale
        else:
            self._sync_all()

    def _traffic_arrays(self, arrays: RoadArrays) -> TrafficArrays:
        """The held arrays, about to be changed by a kernel. Arrays that were written back are used
        again while the objects still equal them: no object written since (`TrackedWrites`: a
        vehicle's attribute set, a car added or towed away), apart from what is read anew
        (`TrafficArrays.read_step_inputs`). Otherwise they are gathered from the objects, as they
        are when the entities change within a step."""
        held = self._held
        if held is not None and not self._ahead:
            if self._stale or not held.holds(self.vehicles, self.objects):
                self._sync_all()
                held = self._held = None
            else:
                held.read_step_inputs()
        if held is None or not held.describes(self.vehicles, self.objects):
            self._scatter()
            self._refresh_members()
            held = self._held = TrafficArrays.gather(self.vehicles, self.objects, TrafficVehicle, arrays,
                                                     self._searchable)
            self._stale = False
        self._ahead = True
        return held

    def _done(self) -> None:
        """After a substep's act or step: write the objects back unless asked to hold them."""
        if not self._holding:
            self.write_back()

    def act(self) -> None:
        """`Road.act`: each traffic vehicle's road following in Python, in the vehicles' order (it may
        draw from the road's generator; which vehicles are at a lane's end is one compiled call), then
        their lane changes (MOBIL), in that order too, and all their steering and IDM, in one more
        compiled call. The split keeps highway-env's results: a
        vehicle's steering and acceleration are read by no other's decisions within the same
        substep, and `sim.core.mobil` replays the order in which the decisions read each other. The
        ego's own `act()` (no action given) changes nothing and is not called."""
        arrays = self.compiled_vehicles()
        if arrays is None:
            return super().act()
        held = self._traffic_arrays(arrays)
        before = held.targets[held.traffic]  # the targets before this substep's road following
        for n in at_lane_end(arrays.table.rows, held.targets, held.points, held.state, held.traffic).tolist():
            held.follow_road(int(held.traffic[n]), n, arrays)
        self._act_traffic(held, arrays, before)
        self._done()

    @staticmethod
    def _act_traffic(held: TrafficArrays, arrays: RoadArrays, before: np.ndarray) -> None:
        """The traffic's lane changes (MOBIL), steering and IDM after its road following, in one
        compiled call (`sim.core.fused.act_traffic`); `before`: the traffic's target lane rows from
        before the road following."""
        search = arrays.search
        act_traffic(arrays.table.rows, arrays.road, arrays.lane_id, arrays.side, arrays.beside, search.start,
                    search.lanes, search.offsets, held.points, held.headings, held.speeds, held.searchable,
                    held.target_speeds, held.state, held.lanes, held.targets, held.timers, held.traffic, before,
                    held.lane_changing, held.route_lanes, held.mobil_params, held.action_params)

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
        arrays = self.compiled_vehicles()
        if arrays is not None:
            held = self._traffic_arrays(arrays)
            plain = self._plain_objects()  # the compiled collision pass knows obstacles only
            crashed, impact, has_impact = move_and_collide(
                arrays.table.rows, arrays.candidate_start, arrays.candidates, held.state, held.lanes, held.timers,
                held.traffic, held.points, held.headings, held.speeds, held.body, dt, plain)
            if plain:
                for k in np.flatnonzero(crashed | has_impact).tolist():
                    if crashed[k]:
                        held.objects[k].crashed = True
                    if has_impact[k]:
                        held.objects[k].impact = impact[k].copy()
                self._done()
                return
            self._scatter()
        else:
            for vehicle in self.vehicles:
                vehicle.step(dt)
        reach = np.array([v.diagonal / 2 + abs(v.speed) * dt for v in self.vehicles])
        for i, j in self.close_pairs(reach):
            self.vehicles[i].handle_collisions(self.vehicles[j], dt)
        for vehicle in self.vehicles:
            for other in self.objects:
                vehicle.handle_collisions(other, dt)

    def _plain_objects(self) -> bool:
        """Whether every object is an obstacle (the compiled collision pass knows no other)."""
        return all(type(o) is Obstacle for o in self.objects)


def blocks(vehicle, other) -> bool:
    """Whether `vehicle` is ahead of `other` and within its width of `other`'s heading line (any
    orientation: across it, its length counts)."""
    offset = vehicle.position - other.position
    c, s = math.cos(other.heading), math.sin(other.heading)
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

    @staticmethod
    def respect_priorities(v1, v2):
        """highway-env's rule (the lane of lower priority yields, else the vehicle behind), with
        the front distances of `sim.portable` (highway-env's go through numpy's CPU-dependent `dot`)."""
        if v1.lane.priority > v2.lane.priority:
            return v2
        if v1.lane.priority < v2.lane.priority:
            return v1
        return v1 if front_distance(v1, v2) > front_distance(v2, v1) else v2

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

    def possible_conflicts(self, pairs: list[tuple[int, int]]) -> list[bool]:
        """`is_conflict_possible` of each pair of vehicle indices: in one compiled call
        (`sim.core.regulation`) where the compiled substep applies, else pair by pair."""
        arrays = self.compiled_vehicles()
        if arrays is None or not pairs:
            return [self.is_conflict_possible(self.vehicles[i], self.vehicles[j]) for i, j in pairs]
        px, py, ph = route_predictions(arrays, self.vehicles, np.arange(0.25, 3, 0.25))
        first, second = (np.array(side, dtype=np.int64) for side in zip(*pairs, strict=True))
        return conflicts(px, py, ph, np.array([v.LENGTH for v in self.vehicles], dtype=np.float64),
                         np.array([v.WIDTH for v in self.vehicles], dtype=np.float64), first, second).tolist()

    def enforce_road_rules(self) -> None:
        """`_enforce_road_rules`, on the held arrays (`_enforce_on_arrays`) where the compiled
        substep runs, else on the vehicle objects (held arrays written back first, the target speeds
        it sets read back)."""
        arrays, held = self.compiled_vehicles(), self._held
        if arrays is not None and held is not None and held.describes(self.vehicles, self.objects):
            return self._enforce_on_arrays(arrays, held)
        self.write_back()
        stale = self._stale
        self._enforce_road_rules()
        if self._held is not None:
            self._held.read_target_speeds()  # the only attribute it writes that the arrays read
            self._stale = stale

    def _enforce_on_arrays(self, arrays: RoadArrays, held: TrafficArrays) -> None:
        """`_enforce_road_rules` with positions, speeds and lanes read from the held arrays and the
        conflict pass compiled (`sim.core.regulation.yielding_vehicles`); it writes only the yielding
        state of the cars it stops or releases, into their objects and the arrays' target speeds."""
        stale, vehicles, lanes, slots = self._stale, held.vehicles, held.lanes.tolist(), held.slots
        self._release_yielders(vehicles, lambda i, v: held.set_target_speed(i, slots[i],
                                                                             arrays.lanes[lanes[i]].speed_limit))
        start, rows = held.route_table(arrays)
        gives_way = yielding_vehicles(
            arrays.table.rows, self.junction_rows(arrays), np.ascontiguousarray(held.state[:, :4]),
            held.body[:len(vehicles), 4].copy(), held.body[:len(vehicles), 5].copy(), held.lanes,
            np.array(slots) < 0, start, rows, np.arange(0.25, 3, 0.25), self.PREDICTION_HORIZON)
        for i in np.flatnonzero(gives_way).tolist():
            if slots[i] >= 0:  # a traffic car (the ego is the only other vehicle the kernels know)
                self._stop_to_yield(vehicles[i], lambda i=i: held.set_target_speed(i, slots[i], 0))
        self._stale = stale

    def _release_yielders(self, vehicles: list, restore: Callable[[int, TrafficVehicle], None]) -> None:
        """The rule's first half: a car that has yielded for YIELD_DURATION drives on (`restore(i, v)`
        gives it its lane's speed limit back), the others count on."""
        for i, v in enumerate(vehicles):
            if getattr(v, "is_yielding", False):
                if v.yield_timer >= self.YIELD_DURATION * self.REGULATION_FREQUENCY:
                    restore(i, v)
                    v.__dict__.pop("color", None)
                    v.is_yielding = False
                else:
                    v.yield_timer += 1

    def _stop_to_yield(self, vehicle: TrafficVehicle, stop: Callable[[], None]) -> None:
        """A car that gives way: `stop()` sets its target speed to 0."""
        vehicle.color = self.YIELDING_COLOR
        stop()
        vehicle.is_yielding = True
        vehicle.yield_timer = 0

    def junction_rows(self, arrays: RoadArrays) -> np.ndarray:
        """Per lane row of `arrays`, whether its road is inside a junction (`junction_roads`)."""
        cached = self.__dict__.get("_junction_rows")
        if cached is None or cached[0] is not arrays:
            cached = self._junction_rows = (arrays, np.array([key[:2] in self.junction_roads
                                                              for key in arrays.table.keys], dtype=np.bool_))
        return cached[1]

    def _enforce_road_rules(self) -> None:
        """highway-env's rule, evaluated only for pairs that can meet within the horizon."""
        self._release_yielders(self.vehicles, lambda i, v: setattr(v, "target_speed", v.lane.speed_limit))
        reach = np.array([abs(v.speed) * self.PREDICTION_HORIZON + v.LENGTH for v in self.vehicles])
        pairs = self.close_pairs(reach)
        possible = self.possible_conflicts(pairs)
        for (i, j), conflict in zip(pairs, possible, strict=True):
            v1, v2 = self.vehicles[i], self.vehicles[j]
            if conflict:
                yielding = self.yielding_vehicle(v1, v2)
                if isinstance(yielding, TrafficVehicle):
                    self._stop_to_yield(yielding, lambda v=yielding: setattr(v, "target_speed", 0))
