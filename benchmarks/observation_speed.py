"""Cost of one observation: ours (the scene and its observation in one compiled call, and the numpy
reference of the same bits) against highway-env's Kinematics observation (pandas).

    python benchmarks/observation_speed.py

All three observe the same scene of every task (after 20 steps), 8 other vehicles each; ours
computes the whole scene with it (the route state, the lane traffic, the crossing cars and the
give-way conflict that the reward, the cost and the drivers read). Medians of 5 batches. Printed:
milliseconds per observation, reference / compiled and stock / compiled.
"""

from __future__ import annotations

import functools
import statistics
import time

import gymnasium as gym
from highway_env.envs.common.observation import KinematicObservation

import mtsafe_bench
from mtsafe_bench.sim.scene import reference_observation, reference_scene


def numpy_observation(env, road_index: int) -> None:
    """The reference scene and observation (its `locate` moves the tracker's road index: put back)."""
    reference_observation(env, reference_scene(env))
    env.tracker.road_index = road_index


def per_call(fn, calls: int) -> float:
    batches = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        batches.append((time.perf_counter() - t0) / calls)
    return statistics.median(batches)


def main() -> None:
    print(f"{'task':13s} {'ours ms':>8s} {'numpy ms':>9s} {'stock ms':>9s} {'numpy/ours':>10s} {'stock/ours':>10s}")
    for name in mtsafe_bench.TASKS:
        env = gym.make(f"mtsafe_bench/{name}-v0")
        env.reset(seed=0)
        for _ in range(20):
            env.step([0.2, 0.0])
        unwrapped = env.unwrapped
        road_index = unwrapped.tracker.road_index
        stock = KinematicObservation(unwrapped, vehicles_count=9)
        ours_s = per_call(unwrapped.observe, 200)
        numpy_s = per_call(functools.partial(numpy_observation, unwrapped, road_index), 200)
        stock_s = per_call(stock.observe, 40)
        print(f"{name:13s} {1e3 * ours_s:8.3f} {1e3 * numpy_s:9.3f} {1e3 * stock_s:9.3f} {numpy_s / ours_s:10.1f} "
              f"{stock_s / ours_s:10.1f}", flush=True)


if __name__ == "__main__":
    main()
