"""The array core's kernels against highway-env's own functions, on random and on real states:
lane projections of every lane of every layout, IDM, the neighbour search, the bicycle step and
the collision test agree to rounding."""

import copy

import gymnasium as gym
import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark

import mtsafe_bench  # noqa: F401  (registers the tasks)
from mtsafe_bench.sim.core.collisions import colliding
from mtsafe_bench.sim.core.dynamics import clamp_action, idm_acceleration, integrate
from mtsafe_bench.sim.core.lanes import (
    LaneTable,
    distance_with_heading,
    heading_at,
    local_coordinates,
    near_lane,
    position,
)
from mtsafe_bench.sim.core.route import project
from mtsafe_bench.sim.core.search import SearchLanes, neighbours
from mtsafe_bench.sim.drivers import RuleBasedDriver
from mtsafe_bench.sim.layouts import LAYOUTS
from mtsafe_bench.sim.traffic import ForwardOnly, TrafficVehicle, predicted_paths

TOLERANCE = 1e-9


@pytest.mark.parametrize("scenario", sorted(LAYOUTS))
def test_lane_projections_match_highway_env_on_every_lane(scenario):
    rng = np.random.default_rng(0)
    for seed in range(3):
        network = LAYOUTS[scenario](np.random.default_rng(seed)).network
        table = LaneTable.from_network(network)
        assert len(table) == sum(len(lanes) for nexts in network.graph.values() for lanes in nexts.values())
        for row, key in enumerate(table.keys):
            lane = network.get_lane(key)
            for _ in range(20):
                s, d = rng.uniform(-10, lane.length + 10), rng.uniform(-6, 6)
                heading = rng.uniform(-np.pi, np.pi)
                point = lane.position(s, d) + rng.normal(0, 0.5, 2)
                np.testing.assert_allclose(position(table.rows, row, s, d), lane.position(s, d), atol=TOLERANCE)
                assert heading_at(table.rows, row, s) == pytest.approx(lane.heading_at(s), abs=TOLERANCE)
                np.testing.assert_allclose(local_coordinates(table.rows, row, *point), lane.local_coordinates(point),
                                           atol=TOLERANCE)
                assert distance_with_heading(table.rows, row, *point, heading) == pytest.approx(
                    lane.distance_with_heading(point, heading), abs=TOLERANCE)
                if lane.on_lane(point, margin=1.0):  # the neighbour search's margin: its box skip loses nothing
                    assert near_lane(table.rows, row, *point)


@pytest.mark.parametrize("scenario", sorted(LAYOUTS))
def test_the_compiled_closest_lane_lookup_gives_highway_envs_lane(scenario, monkeypatch):
    """Where a car is placed (`Vehicle.__init__`): random points and headings, and the points where
    each lane starts and ends along its own heading, where lanes that share an end tie (the tied
    lanes are then ranked by highway-env's own distances)."""
    from mtsafe_bench.sim import network as lookup

    settled, tied_lane = [], lookup.tied_lane
    monkeypatch.setattr(lookup, "tied_lane", lambda *args: settled.append(args[1]) or tied_lane(*args))
    rng = np.random.default_rng(1)
    for seed in range(2):
        network = LAYOUTS[scenario](np.random.default_rng(seed)).network
        assert isinstance(network, lookup.LookupNetwork)
        queries = []
        for lane in network.lanes_list():
            for s in (0.0, lane.length, rng.uniform(0, lane.length)):
                queries.append((lane.position(s, 0.0), lane.heading_at(s)))
            queries.append((lane.position(rng.uniform(-5, lane.length + 5), rng.uniform(-6, 6)),
                            rng.uniform(-np.pi, np.pi)))
        for point, heading in queries:
            expected = RoadNetwork.get_closest_lane_index(network, point, heading)
            assert network.get_closest_lane_index(point, heading) == expected
    assert settled  # some lookups were near ties, settled by highway-env's distances


@pytest.mark.parametrize("task", ["EasyDense", "MediumMean", "HardDense"])
def test_route_projection_kernel_gives_the_numpy_formulas_bits(task):
    """`sim.core.route.project` against the formula it compiles: nearest sample by squared distance
    (the first of equals), then the offset's components along and across the line there."""
    for env in driven_scenes(task):
        tracker = env.tracker
        points = np.concatenate([env.road.positions(), np.random.default_rng(1).uniform(-150, 150, (200, 2))])
        d = points[:, None, :] - tracker.sample_points[None, :, :]
        nearest = np.argmin(np.einsum("mkc,mkc->mk", d, d), axis=1)
        offset = points - tracker.sample_points[nearest]
        normal = tracker.sample_normals[nearest]
        lateral = np.einsum("mc,mc->m", offset, normal)
        along = np.einsum("mc,mc->m", offset, np.stack([normal[:, 1], -normal[:, 0]], axis=1))
        progress, compiled_lateral = project(points, tracker.sample_points, tracker.sample_normals,
                                             tracker.sample_progress)
        assert np.array_equal(progress, tracker.sample_progress[nearest] + along)
        assert np.array_equal(compiled_lateral, lateral)


def driven_scenes(task, seeds=(0, 1), steps=12):
    """Scenes of a task after some steps of the scripted driver (traffic in motion, queues formed)."""
    for seed in seeds:
        env = gym.make(f"mtsafe_bench/{task}-v0").unwrapped
        env.reset(seed=seed)
        driver = RuleBasedDriver()
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(driver.act(env))
            if terminated or truncated:
                break
        yield env


@pytest.mark.parametrize("task", ["EasyDense", "MediumMean", "HardDense"])
def test_neighbour_search_and_idm_match_highway_env_in_real_scenes(task):
    checked = 0
    for env in driven_scenes(task):
        road = env.road
        table = LaneTable.from_network(road.network)
        search = SearchLanes.from_network(road.network, table)
        entities = road.vehicles + road.objects
        x = np.array([e.position[0] for e in entities])
        y = np.array([e.position[1] for e in entities])
        searchable = np.array([not isinstance(e, Landmark) for e in entities])
        lanes = np.array([table.index[v.lane_index] for v in road.vehicles])
        front, rear = neighbours(table.rows, search.start, search.lanes, search.offsets, lanes, np.stack([x, y], 1),
                                 searchable)
        for i, vehicle in enumerate(road.vehicles):
            expected = Road.neighbour_vehicles(road, vehicle, vehicle.lane_index)  # highway-env's own loop
            found = tuple(entities[k] if k >= 0 else None for k in (front[i], rear[i]))
            assert found == expected, (task, i)
            if not isinstance(vehicle, TrafficVehicle):
                continue
            ahead = expected[0]
            gap = dv = 0.0
            if ahead is not None:
                gap = (local_coordinates(table.rows, lanes[i], *ahead.position)[0]
                       - local_coordinates(table.rows, lanes[i], *vehicle.position)[0])
                dv = float(np.dot(vehicle.velocity - ahead.velocity, vehicle.direction))
            got = idm_acceleration(vehicle.speed, vehicle.target_speed, vehicle.lane.speed_limit, vehicle.DELTA,
                                   vehicle.COMFORT_ACC_MAX, vehicle.COMFORT_ACC_MIN, vehicle.DISTANCE_WANTED,
                                   vehicle.TIME_WANTED, ahead is not None, gap, dv)
            assert got == pytest.approx(vehicle.acceleration(vehicle, ahead, expected[1]), rel=1e-9, abs=1e-7)
            checked += 1
    assert checked > 20


class ForwardVehicle(ForwardOnly, Vehicle):
    """highway-env's bicycle with the project's no-reversing clamp, off any road."""


def test_bicycle_step_matches_highway_env():
    rng = np.random.default_rng(1)
    for trial in range(300):
        speed = rng.uniform(-2, 45)
        vehicle = ForwardVehicle(None, rng.uniform(-100, 100, 2), rng.uniform(-np.pi, np.pi), speed)
        vehicle.MIN_SPEED, vehicle.MAX_SPEED = 0.0, 35.0
        vehicle.crashed = trial % 7 == 0
        acceleration, steering = rng.uniform(-6, 6), rng.uniform(-np.pi / 4, np.pi / 4)
        executed = clamp_action(vehicle.speed, acceleration, steering, vehicle.crashed, vehicle.MIN_SPEED,
                                vehicle.MAX_SPEED, 1 / 15)
        got = integrate(*vehicle.position, vehicle.heading, vehicle.speed, *executed, vehicle.LENGTH, 1 / 15)
        vehicle.action = {"acceleration": acceleration, "steering": steering}
        vehicle.step(1 / 15)
        np.testing.assert_allclose(got, (*vehicle.position, vehicle.heading, vehicle.speed), atol=TOLERANCE)
        # the executed action is written back, as highway-env writes it to the vehicle's action
        np.testing.assert_allclose(executed, (vehicle.action["acceleration"], vehicle.action["steering"]),
                                   atol=TOLERANCE)


def test_collision_test_matches_highway_env():
    rng = np.random.default_rng(2)
    outcomes = set()
    for _ in range(2000):
        a = Vehicle(None, rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi), rng.uniform(0, 30))
        b = Vehicle(None, rng.uniform(-6, 6, 2), rng.uniform(-np.pi, np.pi), rng.uniform(0, 30))
        intersecting, will, translation = a._is_colliding(b, 1 / 15)
        got = colliding(*a.position, a.heading, a.speed, a.LENGTH, a.WIDTH, *b.position, b.heading, b.speed,
                        b.LENGTH, b.WIDTH, 1 / 15)
        assert got[:2] == (intersecting, will)
        np.testing.assert_allclose(got[2:], translation if will else (0.0, 0.0), atol=TOLERANCE)
        outcomes.add((intersecting, will))
    assert {(True, True), (False, True), (False, False)} <= outcomes  # every case was exercised


def scene_arrays(road):
    from mtsafe_bench.sim.core.road import RoadArrays

    arrays = RoadArrays.of(road.network)
    entities = road.vehicles + road.objects
    return arrays, entities, np.array([e.position for e in entities], dtype=float).reshape(-1, 2)


@pytest.mark.parametrize("task", ["EasyDense", "HardDense"])
def test_traffic_actions_match_the_objects_steering_and_idm(task):
    from mtsafe_bench.sim.core.substep import PARAMETERS, traffic_actions

    for env in driven_scenes(task):
        road = env.road
        arrays, entities, points = scene_arrays(road)
        traffic = [i for i, v in enumerate(road.vehicles) if isinstance(v, TrafficVehicle) and not v.crashed]
        vehicles = [road.vehicles[i] for i in traffic]
        params = np.array([[v.target_speed, v.DELTA, v.COMFORT_ACC_MAX, v.COMFORT_ACC_MIN, v.DISTANCE_WANTED,
                            v.TIME_WANTED, v.ACC_MAX, v.LENGTH, v.TAU_PURSUIT, v.KP_LATERAL, v.KP_HEADING,
                            v.MAX_STEERING_ANGLE] for v in vehicles])
        assert params.shape[1] == PARAMETERS
        index = arrays.table.index
        search = arrays.search
        steering, acceleration = traffic_actions(
            arrays.table.rows, search.start, search.lanes, search.offsets, points,
            np.array([e.heading for e in entities], float), np.array([e.speed for e in entities], float),
            np.array([not isinstance(e, Landmark) for e in entities]), np.array(traffic),
            np.array([index[v.lane_index] for v in vehicles]), np.array([index[v.target_lane_index] for v in vehicles]),
            params)
        for n, v in enumerate(vehicles):  # IDMVehicle.act's arithmetic, without its lane decisions
            steer = np.clip(v.steering_control(v.target_lane_index), -v.MAX_STEERING_ANGLE, v.MAX_STEERING_ANGLE)
            accelerate = v.acceleration(v, *Road.neighbour_vehicles(road, v, v.lane_index))
            if v.lane_index != v.target_lane_index:
                accelerate = min(accelerate, v.acceleration(v, *Road.neighbour_vehicles(road, v, v.target_lane_index)))
            assert steering[n] == pytest.approx(steer, abs=1e-9)
            assert acceleration[n] == pytest.approx(np.clip(accelerate, -v.ACC_MAX, v.ACC_MAX), rel=1e-9, abs=1e-7)


@pytest.mark.parametrize("task", ["EasyDense", "HardDense"])
def test_lane_changes_match_highway_env_mobil(task):
    """Every traffic vehicle's `change_lane_policy`, in the road's order, with every timer past its
    delay (so MOBIL is asked everywhere) and some lane changes under way (so the abort rule runs)."""
    from functools import partial

    from highway_env.vehicle.behavior import IDMVehicle

    decided = changes = 0
    for env in driven_scenes(task, seeds=(0, 1, 2), steps=15):
        road = env.road
        arrays, entities, points = scene_arrays(road)
        every = [i for i, v in enumerate(road.vehicles) if type(v) is TrafficVehicle]
        traffic = [road.vehicles[i] for i in every]
        for n, v in enumerate(traffic):
            v.timer = 2.0 * v.LANE_CHANGE_DELAY if n % 3 else 0.5 * v.LANE_CHANGE_DELAY
            side = road.network.side_lanes(v.lane_index)
            if n % 4 == 0 and side:  # a lane change under way, into a lane others may be changing into too
                v.target_lane_index = side[0]
        before = [(v.target_lane_index, v.timer) for v in traffic]
        road.neighbour_vehicles = partial(Road.neighbour_vehicles, road)  # highway-env's own search
        for v in traffic:
            if not v.crashed:
                IDMVehicle.change_lane_policy(v)
        expected = [(v.target_lane_index, v.timer) for v in traffic]
        del road.neighbour_vehicles
        for v, (target, timer) in zip(traffic, before, strict=True):
            v.target_lane_index, v.timer = target, timer
        acting = [not v.crashed for v in traffic]
        held = road._traffic_arrays(arrays)  # the road's vehicles gathered into arrays
        assert held.traffic.tolist() == every
        road._act_traffic(held, arrays, held.targets[held.traffic])
        road._scatter()
        assert [(v.target_lane_index, v.timer) for v in traffic] == expected
        decided += sum(acting)
        changes += sum(target != b[0] for (target, _), b in zip(expected, before, strict=True))
    assert decided > 30
    if task == "EasyDense":  # Hard's roads are mostly one lane wide: no lane to change into
        assert changes > 0  # some decisions changed a target


def test_collision_pass_matches_the_objects():
    """Vehicles packed on a straight road, some overlapping, two against an obstacle."""
    from highway_env.road.lane import StraightLane
    from highway_env.road.road import RoadNetwork
    from highway_env.vehicle.objects import Obstacle

    from mtsafe_bench.sim.core.collisions import collide

    rng, crashes = np.random.default_rng(3), 0
    for _ in range(20):
        network = RoadNetwork()
        network.add_lane("a", "b", StraightLane([0, 0], [100, 0]))
        results, seed = [], int(rng.integers(1 << 30))
        for compiled in (False, True):
            road = Road(network)
            gen = np.random.default_rng(seed)
            road.vehicles = [Vehicle(road, [gen.uniform(0, 40), gen.uniform(-2, 2)], gen.normal(0, 0.3),
                                     gen.uniform(0, 20)) for _ in range(8)]
            road.objects = [Obstacle(road, [gen.uniform(0, 40), 0.0]) for _ in range(2)]
            entities = road.vehicles + road.objects
            if compiled:
                state = np.array([[*e.position, e.heading, e.speed, e.LENGTH, e.WIDTH] for e in entities])
                crashed, impact, has = collide(state, len(road.vehicles), 1 / 15)
                results.append((crashed.tolist(), [tuple(impact[k]) if has[k] else None for k in range(8)]))
            else:
                for i, a in enumerate(road.vehicles):
                    for b in road.vehicles[i + 1:]:
                        a.handle_collisions(b, 1 / 15)
                for a in road.vehicles:
                    for b in road.objects:
                        a.handle_collisions(b, 1 / 15)
                results.append(([e.crashed for e in entities],
                                [None if v.impact is None else tuple(v.impact) for v in road.vehicles]))
        assert results[0][0] == results[1][0]
        crashes += sum(results[0][0])
        for expected, got in zip(results[0][1], results[1][1], strict=True):
            assert (expected is None) == (got is None)
            if expected is not None:
                np.testing.assert_allclose(got, expected, atol=TOLERANCE)
    assert crashes > 20  # the scenes did collide


@pytest.mark.parametrize("task", ["EasyDense", "MediumMean", "HardDense"])
def test_the_compiled_simulation_follows_the_objects_to_rounding(task):
    """Stepped side by side with the same actions, the compiled scene stays within float rounding
    of highway-env's objects: the same simulator (docs/performance.md)."""
    envs = [gym.make(f"mtsafe_bench/{task}-v0", config={"compiled": compiled}).unwrapped for compiled in (False, True)]
    for env in envs:
        env.reset(seed=5)
    driver = RuleBasedDriver()
    for _ in range(25):
        action = driver.act(envs[0])
        steps = [env.step(action) for env in envs]
        objects, compiled = (env.road.vehicles for env in envs)
        assert len(objects) == len(compiled)
        for a, b in zip(objects, compiled, strict=True):
            np.testing.assert_allclose(b.position, a.position, atol=1e-6)
            assert (b.lane_index, b.crashed) == (a.lane_index, a.crashed)
        np.testing.assert_allclose(steps[1][0], steps[0][0], atol=1e-5)
        if steps[0][2] or steps[0][3]:
            break


def test_right_of_way_predictions_match_the_objects():
    checked = 0
    for env in driven_scenes("HardDense", seeds=(0, 1, 2), steps=20):
        road = env.road
        pairs = [(i, j) for i in range(len(road.vehicles)) for j in range(i + 1, len(road.vehicles))]
        road.compiled = False
        expected = [road.is_conflict_possible(road.vehicles[i], road.vehicles[j]) for i, j in pairs]
        routes = [v.predict_trajectory_constant_speed(np.arange(0.25, 3, 0.25)) for v in road.vehicles]
        road.compiled = True
        assert road.possible_conflicts(pairs) == expected
        traffic = [v for v in road.vehicles if isinstance(v, TrafficVehicle)]
        batched = predicted_paths(traffic, np.arange(0.25, 3, 0.25))
        for v, (positions, headings) in zip(road.vehicles, routes, strict=True):
            got = v.predict_trajectory_constant_speed(np.arange(0.25, 3, 0.25))
            np.testing.assert_allclose(np.array(got[0]), np.array(positions), atol=TOLERANCE)
            np.testing.assert_allclose(got[1], headings, atol=TOLERANCE)
            if v in traffic:  # one call for all gives each one's own numbers
                np.testing.assert_array_equal(batched[traffic.index(v)][0], np.array(got[0]))
        checked += sum(expected)
    assert checked > 0  # some pairs did conflict


@pytest.mark.parametrize("task", ["EasyDense", "MediumDense", "HardMean"])
def test_holding_the_vehicles_in_arrays_across_substeps_changes_no_bit(task, monkeypatch):
    """A step's substeps on arrays held from the first to the last (`SpatialRoad.hold`) give the
    bits of writing the objects back after every substep, for both drivers (lane changes, road
    following at lane ends, the right of way, crashes)."""
    from mtsafe_bench.sim.drivers import AGGRESSIVE, CAUTIOUS
    from mtsafe_bench.sim.traffic import SpatialRoad

    def episodes():
        out = []
        for seed, style in ((0, CAUTIOUS), (1, AGGRESSIVE)):
            env = gym.make(f"mtsafe_bench/{task}-v0")
            obs, _ = env.reset(seed=seed)
            driver = RuleBasedDriver(style)
            for _ in range(60):
                obs, reward, terminated, truncated, info = env.step(driver.act(env))
                road = env.unwrapped.road
                out.append((obs.tobytes(), reward, info["cost"],
                            np.array([[*v.position, v.heading, v.speed] for v in road.vehicles]).tobytes()))
                if terminated or truncated:
                    break
        return out

    held = episodes()
    with monkeypatch.context() as patch:
        patch.setattr(SpatialRoad, "hold", lambda self: None)
        assert episodes() == held
    with monkeypatch.context() as patch:  # and kept from step to step, against gathering them at every step
        release = SpatialRoad.release
        patch.setattr(SpatialRoad, "release", lambda self: release(self) or self._scatter())
        assert episodes() == held
    with monkeypatch.context() as patch:  # the right of way on the arrays, against on the objects
        from mtsafe_bench.sim.traffic import FastRoad

        def on_objects(self, arrays, held):
            self.write_back()
            self._enforce_road_rules()
            held.read_target_speeds()

        patch.setattr(FastRoad, "_enforce_on_arrays", on_objects)
        assert episodes() == held
    with monkeypatch.context() as patch:  # a car fed in or towed away: its rows added or dropped, against gathering
        adopted = []
        append = SpatialRoad.append_vehicle
        patch.setattr(SpatialRoad, "append_vehicle", lambda self, vehicle, current: adopted.append(
            current is not None) or append(self, vehicle, current))
        assert episodes() == held and any(adopted)
        patch.setattr(SpatialRoad, "append_vehicle", lambda self, vehicle, current: self.vehicles.append(vehicle))
        patch.setattr(SpatialRoad, "keep_vehicles", lambda self, kept: setattr(
            self, "vehicles", [v for v, keep in zip(self.vehicles, kept, strict=True) if keep]))
        assert episodes() == held


def test_arrays_kept_between_steps_are_gathered_again_after_an_object_is_written(monkeypatch):
    """The arrays of one step serve the next (a car fed in or towed away adds or drops its rows),
    unless a vehicle's attribute is set in between: then all are gathered again, and a car stopped by
    hand stays stopped."""
    from mtsafe_bench.sim.traffic_arrays import TrafficArrays

    env = gym.make("mtsafe_bench/EasyMean-v0").unwrapped
    env.reset(seed=0)
    driver = RuleBasedDriver()
    gathered = []
    gather = TrafficArrays.gather.__func__
    counting = classmethod(lambda cls, vehicles, *args: (vehicles is env.road.vehicles and gathered.append(1))
                           or gather(cls, vehicles, *args))  # a whole road's, not a new car's rows
    monkeypatch.setattr(TrafficArrays, "gather", counting)
    for _ in range(10):
        env.step(driver.act(env))
    assert 1 <= len(gathered) < 10
    road = env.road
    while not road._held.holds(road.vehicles, road.objects):  # a step whose arrays the next one would use
        env.step(driver.act(env))
    car = next(v for v in road.vehicles if v is not env.vehicle)
    assert car.speed > 5.0
    car.speed, before = 0.0, len(gathered)
    env.step(driver.act(env))
    assert len(gathered) == before + 1 and car.speed < 1.0



def test_vehicle_objects_are_views_of_the_arrays_written_when_first_read(monkeypatch):
    """After a step the road writes no object (`SpatialRoad.release`): a car's state reaches its
    object when it is read or written (`traffic.ArrayView`), with the arrays' values; episodes in
    which nobody reads the traffic give the bits of writing every object back after each step."""
    from mtsafe_bench.sim.drivers import AGGRESSIVE, CAUTIOUS
    from mtsafe_bench.sim.traffic import SpatialRoad

    def episodes(check):
        out = []
        for seed, style in ((0, CAUTIOUS), (1, AGGRESSIVE)):
            env = gym.make("mtsafe_bench/MediumDense-v0").unwrapped
            obs, _ = env.reset(seed=seed)
            driver = RuleBasedDriver(style)
            for _ in range(80):
                obs, reward, terminated, truncated, info = env.step(driver.act(env))
                out.append((obs.tobytes(), reward, info["cost"]))
                check(env.road)
                if terminated or truncated:
                    break
            out.append(np.array([[*v.position, v.heading, v.speed, v.crashed, *v.action.values()]
                                 for v in env.road.vehicles]).tobytes())
        return out

    behind = []
    lazy = episodes(lambda road: behind.append(len(road._behind)))
    assert max(behind) >= 10  # most cars were never read between two steps
    with monkeypatch.context() as patch:
        release = SpatialRoad.release
        patch.setattr(SpatialRoad, "release", lambda self: release(self) or self.write_back())
        assert episodes(lambda road: None) == lazy

    env = gym.make("mtsafe_bench/MediumDense-v0").unwrapped
    env.reset(seed=0)
    driver = RuleBasedDriver()
    for _ in range(20):
        env.step(driver.act(env))
    road, held = env.road, env.road._held
    i = next(i for i in road._behind.values() if held.state[i, 3] > 1.0)  # a car that moved
    car = held.vehicles[i]
    assert car.__dict__["position"][0] != held.state[i, 0]  # the object is behind
    speed = held.state[i, 3]
    car.heading = 0.5  # a write brings the object up to date first
    assert id(car) not in road._behind
    assert car.position.tolist() == held.state[i, :2].tolist() and car.speed == speed and car.heading == 0.5
    j = next(j for j in road._behind.values() if held.state[j, 3] > 1.0)
    assert copy.deepcopy(held.vehicles[j]).position.tolist() == held.state[j, :2].tolist()  # copies see the arrays


def test_the_drivers_searches_are_the_numpy_formulas_bit_for_bit():
    """`sim.core.driver` against the scripted driver's former numpy, on a Hard route: random
    obstacles (some out of reach, some stopped to give way, ties of gaps and distances) and ghosts,
    and none at all."""
    from mtsafe_bench.sim.core import driver
    from mtsafe_bench.sim.portable import sin_cos

    env = gym.make("mtsafe_bench/HardMean-v0").unwrapped
    env.reset(seed=2)
    tracker = env.tracker
    rng = np.random.default_rng(3)
    for n, g in ((0, 0), (1, 0), (6, 2), (40, 5)):
        def bodies(count):
            points = tracker.points_at(rng.uniform(0, tracker.length, count)) + rng.uniform(-6, 6, (count, 2))
            return np.column_stack([points, rng.uniform(-np.pi, np.pi, count), rng.choice([5.0, 4.5], count),
                                    rng.choice([2.0, 1.8], count), rng.uniform(0, 15, count).round()])
        others, ghosts, yielding = bodies(n), bodies(g), rng.uniform(size=n) < 0.3
        ego = tracker.points_at(np.array([tracker.length / 3]))[0]
        count, progress, lateral, lengths, speeds, across, cosines, margins = driver.obstacles(
            others, yielding, ghosts, ego[0], ego[1], 70.0, tracker.sample_points, tracker.sample_normals,
            tracker.sample_progress, tracker.sample_headings, 1.0, 0.3)
        near = np.linalg.norm(others[:, :2] - ego, axis=1) < 70.0
        rows = np.concatenate([others[near], ghosts])
        want_progress, want_lateral = tracker.project(rows[:, :2])
        sines, want_cosines = sin_cos(rows[:, 2] - np.interp(want_progress, tracker.sample_progress,
                                                             tracker.sample_headings))
        assert count == near.sum() and np.array_equal(progress, want_progress)
        assert np.array_equal(lateral, want_lateral) and np.array_equal(cosines, want_cosines)
        assert np.array_equal(across, np.abs(sines) * rows[:, 3] / 2 + np.abs(want_cosines) * rows[:, 4] / 2)
        assert np.array_equal(margins, np.where(np.concatenate([yielding[near], np.zeros(g, bool)]), 0.3, 1.0))
        for ego_lateral in (0.0, 3.7, 1.85):
            ahead = progress.round(0) - tracker.length / 3  # rounded: ties
            in_path = (ahead > 0) & ~(np.abs(lateral - ego_lateral) > 2.0 / 2 + across + margins)
            gaps = ahead - (5.0 + lengths) / 2
            if in_path.any():
                j = int(np.flatnonzero(in_path)[np.argmin(gaps[in_path])])
                want = (gaps[j], 10.0 - speeds[j] * cosines[j])
            else:
                want = (np.inf, 0.0)
            assert driver.leader(ahead, lateral, across, margins, lengths, speeds, cosines, ego_lateral, 2.0, 5.0,
                                 10.0) == want
            behind = [(-a, k) for k, (a, r) in enumerate(zip(ahead[:count], lateral[:count], strict=True))
                      if a <= 0 and abs(r - ego_lateral) < 4.0 / 2]
            if behind:
                distance, k = min(behind, key=lambda item: item[0])
                want = (distance - (5.0 + lengths[k]) / 2, speeds[k])
            else:
                want = (np.inf, 0.0)
            assert driver.follower(ahead[:count], lateral[:count], lengths[:count], speeds[:count], 0.0, ego_lateral,
                                   4.0, 5.0) == want


@pytest.mark.parametrize("task", ["EasyMean", "MediumMean", "HardMean"])
def test_the_compiled_route_samples_are_the_lane_objects(task, monkeypatch):
    """`RouteTracker`'s reference line from the lane table, bit for bit what the lane objects give."""
    import mtsafe_bench.sim.route as route

    env = gym.make(f"mtsafe_bench/{task}-v0").unwrapped
    for seed in range(2):
        env.reset(seed=seed)
        tracker = env.tracker
        compiled = {name: getattr(tracker, name).copy() for name in
                    ("sample_progress", "sample_points", "sample_headings", "sample_normals", "sample_limits")}
        with monkeypatch.context() as patch:
            patch.setattr(route.RoadArrays, "of", staticmethod(lambda network: None))
            tracker._sample()
        for name, values in compiled.items():
            assert np.array_equal(getattr(tracker, name), values), name


@pytest.mark.parametrize("task", ["MediumDense", "HardDense"])
def test_the_compiled_route_table_is_every_cars_route_lanes(task, monkeypatch):
    """`TrafficArrays.route_table` (one compiled call on routes kept up to date through the road
    following, which pops them) gives the rows of every traffic car's `route_lanes` on its held lane,
    wherever the right of way and the scene ask for it."""
    from mtsafe_bench.sim.drivers import AGGRESSIVE, CAUTIOUS
    from mtsafe_bench.sim.traffic import route_table
    from mtsafe_bench.sim.traffic_arrays import TrafficArrays

    compiled, follow_road, calls, followed = TrafficArrays.route_table, TrafficArrays.follow_road, [], []

    def checked(self, arrays):
        start, rows = compiled(self, arrays)
        expected_start, expected_rows = route_table(arrays, self.vehicles, self.lanes.tolist())
        np.testing.assert_array_equal(start, expected_start)
        np.testing.assert_array_equal(rows, expected_rows)
        calls.append(len(rows))
        return start, rows

    monkeypatch.setattr(TrafficArrays, "route_table", checked)
    monkeypatch.setattr(TrafficArrays, "follow_road",
                        lambda self, *args: followed.append(1) or follow_road(self, *args))
    for seed, style in ((0, CAUTIOUS), (1, AGGRESSIVE)):
        env = gym.make(f"mtsafe_bench/{task}-v0").unwrapped
        env.reset(seed=seed)
        driver = RuleBasedDriver(style, seed=seed)
        for _ in range(120):
            _, _, terminated, truncated, _ = env.step(driver.act(env))
            if terminated or truncated:
                break
    assert len(calls) > 100 and len(followed) > 10
