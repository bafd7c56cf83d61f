"""The array core's hot path, prototyped three ways on real scenes: which to build it with.

    python benchmarks/core_prototype.py [--repeats 200]

The hot path of a simulation substep (docs/performance.md's profile): every vehicle's front and
rear neighbour (IDM's leader search) and its IDM acceleration. Timed on scenes of MediumMean and
HardDense after 12 policy steps of the scripted driver:
- objects: highway-env's own `Road.neighbour_vehicles` (a Python loop over the objects per vehicle)
  and `IDMVehicle.acceleration` for each traffic vehicle;
- numpy: all objects projected onto all lanes in one vectorised pass, then each vehicle's search
  lanes gathered (a Python loop over vehicles remains: the first accepting lane is a ragged choice);
- numba: `mtsafe_bench.sim.core.search.neighbours` and the IDM kernel in one compiled loop.
All three give the same leaders (checked here; tests/test_core.py checks against highway-env).
Printed: microseconds per call (median of repeats) and speed-ups over the objects, and the numba
compile time a user pays once per machine (cold cache) and its cached load (warm cache).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import gymnasium as gym
import numpy as np
from highway_env.road.road import Road
from highway_env.vehicle.objects import Landmark
from numba import njit

import mtsafe_bench  # noqa: F401  (registers the tasks)
from mtsafe_bench.sim.core.lanes import (
    CIRCULAR,
    KIND,
    LENGTH,
    SIGN,
    SPEED_LIMIT,
    VEHICLE_LENGTH,
    WIDTH,
    X0,
    Y0,
    A,
    B,
    LaneTable,
)
from mtsafe_bench.sim.core.search import ON_LANE_MARGIN, SearchLanes, neighbours
from mtsafe_bench.sim.core.substep import idm_behind
from mtsafe_bench.sim.drivers import RuleBasedDriver
from mtsafe_bench.sim.traffic import TrafficVehicle


def scene(task: str, seed: int = 0, steps: int = 12):
    env = gym.make(f"mtsafe_bench/{task}-v0").unwrapped
    env.reset(seed=seed)
    driver = RuleBasedDriver()
    for _ in range(steps):
        env.step(driver.act(env))
    return env


class Arrays:
    """The scene as the array core holds it."""

    def __init__(self, env) -> None:
        road = env.road
        self.table = LaneTable.from_network(road.network)
        self.search = SearchLanes.from_network(road.network, self.table)
        entities = road.vehicles + road.objects
        self.x = np.array([e.position[0] for e in entities])
        self.y = np.array([e.position[1] for e in entities])
        self.points = np.stack([self.x, self.y], 1)
        self.heading = np.array([e.heading for e in entities])
        self.speed = np.array([e.speed for e in entities])
        self.searchable = np.array([not isinstance(e, Landmark) for e in entities])
        self.lanes = np.array([self.table.index[v.lane_index] for v in road.vehicles])
        traffic = [isinstance(v, TrafficVehicle) for v in road.vehicles]
        self.traffic = np.array(traffic)
        params = [(v.target_speed, v.DELTA, v.COMFORT_ACC_MAX, v.COMFORT_ACC_MIN, v.DISTANCE_WANTED,
                   v.TIME_WANTED) if t else (1.0, 4.0, 3.0, -5.0, 10.0, 1.5)
                  for v, t in zip(road.vehicles, traffic, strict=True)]
        self.params = np.array(params, dtype=np.float64)


def objects_path(env) -> list:
    road = env.road
    out = []
    for vehicle in road.vehicles:
        front, rear = Road.neighbour_vehicles(road, vehicle, vehicle.lane_index)
        if isinstance(vehicle, TrafficVehicle):
            out.append(vehicle.acceleration(vehicle, front, rear))
        out.append((front, rear))
    return out


def numpy_path(s: Arrays) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows = s.table.rows
    dx, dy = s.x[None, :] - rows[:, X0, None], s.y[None, :] - rows[:, Y0, None]
    straight_s = dx * rows[:, A, None] + dy * rows[:, B, None]
    straight_d = -dx * rows[:, B, None] + dy * rows[:, A, None]
    phi = np.arctan2(dy, dx)
    phi = rows[:, B, None] + ((phi - rows[:, B, None] + np.pi) % (2 * np.pi) - np.pi)
    circular_s = rows[:, SIGN, None] * (phi - rows[:, B, None]) * rows[:, A, None]
    circular_d = rows[:, SIGN, None] * (rows[:, A, None] - np.hypot(dx, dy))
    circular = rows[:, KIND, None] == CIRCULAR
    along, across = np.where(circular, circular_s, straight_s), np.where(circular, circular_d, straight_d)
    on = ((np.abs(across) <= rows[:, WIDTH, None] / 2 + ON_LANE_MARGIN) & (along >= -VEHICLE_LENGTH)
          & (along < rows[:, LENGTH, None] + VEHICLE_LENGTH) & s.searchable[None, :])
    n = len(s.lanes)
    front, rear = np.full(n, -1), np.full(n, -1)
    gaps = np.zeros(n)
    for i, lane in enumerate(s.lanes):
        search = s.search.lanes[s.search.start[lane]:s.search.start[lane + 1]]
        offsets = s.search.offsets[s.search.start[lane]:s.search.start[lane + 1]]
        accepted = on[search].copy()
        accepted[:, i] = False
        first = np.argmax(accepted, axis=0)
        found = accepted.any(axis=0)
        longitudinal = np.where(found, along[search[first], np.arange(len(s.x))] + offsets[first], np.nan)
        ego = along[lane, i]
        ahead, behind = np.flatnonzero(longitudinal >= ego), np.flatnonzero(longitudinal < ego)
        if len(ahead):
            nearest = longitudinal[ahead].min()
            front[i] = ahead[longitudinal[ahead] == nearest][-1]
            gaps[i] = along[lane, front[i]] - ego
        if len(behind):
            rear[i] = behind[np.argmax(longitudinal[behind])]
    has = front >= 0
    ego_v = np.stack([np.cos(s.heading[:n]), np.sin(s.heading[:n])], 1)
    velocity = s.speed[:, None] * np.stack([np.cos(s.heading), np.sin(s.heading)], 1)
    dv = np.where(has, np.einsum("ij,ij->i", velocity[:n] - velocity[np.maximum(front, 0)], ego_v), 0.0)
    target, delta, acc_max, acc_min, d0, tau = s.params.T
    limit = rows[s.lanes, SPEED_LIMIT]
    v = s.speed[:n]
    free = acc_max * (1 - np.power(np.maximum(v, 0) / np.maximum(np.clip(target, 0, limit), 1e-2), delta))
    star = d0 + v * tau + v * dv / (2 * np.sqrt(-acc_max * acc_min))
    gap = np.where(np.abs(gaps) > 1e-2, gaps, np.where(gaps >= 0, 1e-2, -1e-2))
    acceleration = np.where(has, free - acc_max * (star / gap) ** 2, free)
    return front, rear, acceleration


@njit(cache=True)
def _accelerations(rows, lanes, points, heading, speed, params, traffic, front):
    out = np.zeros(lanes.shape[0])
    for i in range(lanes.shape[0]):
        if traffic[i]:
            out[i] = idm_behind(rows, lanes[i], i, front[i], points, heading, speed, params[i, 0], params[i, 1:6])
    return out


def numba_path(s: Arrays) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    front, rear = neighbours(s.table.rows, s.search.start, s.search.lanes, s.search.offsets, s.lanes, s.points,
                             s.searchable)
    return front, rear, _accelerations(s.table.rows, s.lanes, s.points, s.heading, s.speed, s.params, s.traffic,
                                       front)


def median_us(function, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        function()
        times.append(time.perf_counter() - t0)
    return 1e6 * statistics.median(times)


COMPILE = """
import time; t0 = time.perf_counter()
import benchmarks.core_prototype as p
s = p.Arrays(p.scene("MediumMean", steps=1)); t1 = time.perf_counter(); p.numba_path(s)
print(time.perf_counter() - t1)
"""


def compile_seconds(cache_dir: str) -> float:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir, "PYTHONPATH": os.getcwd()}
    out = subprocess.run([sys.executable, "-c", COMPILE], env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.split()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args()
    for task in ("MediumMean", "HardDense"):
        env = scene(task)
        arrays = Arrays(env)
        expected = [(front, rear) for front, rear in (x for x in objects_path(env) if isinstance(x, tuple))]
        entities = env.road.vehicles + env.road.objects
        for name, path in (("numpy", numpy_path), ("numba", numba_path)):
            front, rear, acceleration = path(arrays)
            got = [tuple(entities[k] if k >= 0 else None for k in pair) for pair in zip(front, rear, strict=True)]
            assert got == expected, f"{name} found other neighbours than the objects on {task}"
        objects = median_us(lambda env=env: objects_path(env), args.repeats)
        vectorised = median_us(lambda a=arrays: numpy_path(a), args.repeats)
        compiled = median_us(lambda a=arrays: numba_path(a), args.repeats)
        print(f"{task:10s} {len(env.road.vehicles):3d} vehicles: objects {objects:8.0f} us, numpy {vectorised:7.0f} us "
              f"({objects / vectorised:5.1f}x), numba {compiled:6.1f} us ({objects / compiled:6.1f}x)")
    with tempfile.TemporaryDirectory() as cache:
        cold = compile_seconds(cache)
        warm = compile_seconds(cache)
    print(f"numba compile, first run on a machine: {cold:.2f} s; later runs (cache): {warm:.2f} s")


if __name__ == "__main__":
    main()
