"""The array core's kernels against highway-env's own functions, on random and on real states:
lane projections of every lane of every layout, IDM, the neighbour search, the bicycle step and
the collision test agree to rounding."""

import gymnasium as gym
import numpy as np
import pytest
from highway_env.road.road import Road
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark

import mtsafe_bench  # noqa: F401  (registers the tasks)
from mtsafe_bench.sim.core.collisions import colliding
from mtsafe_bench.sim.core.dynamics import bicycle_step, idm_acceleration
from mtsafe_bench.sim.core.lanes import (
    LaneTable,
    distance_with_heading,
    heading_at,
    local_coordinates,
    position,
)
from mtsafe_bench.sim.core.search import SearchLanes, neighbours
from mtsafe_bench.sim.drivers import RuleBasedDriver
from mtsafe_bench.sim.layouts import LAYOUTS
from mtsafe_bench.sim.traffic import ForwardOnly, TrafficVehicle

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
        got = bicycle_step(*vehicle.position, vehicle.heading, vehicle.speed, acceleration, steering, vehicle.LENGTH,
                           vehicle.crashed, vehicle.MIN_SPEED, vehicle.MAX_SPEED, 1 / 15)
        vehicle.action = {"acceleration": acceleration, "steering": steering}
        vehicle.step(1 / 15)
        np.testing.assert_allclose(got, (*vehicle.position, vehicle.heading, vehicle.speed), atol=TOLERANCE)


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
