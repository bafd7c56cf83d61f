"""Cost of one observation: ours (numpy, ego frame) against highway-env's Kinematics (pandas).

    python benchmarks/observation_speed.py

Both observe the same scene of every task (after 20 steps), 8 other vehicles each; medians of 5
batches. Printed: milliseconds per observation and stock / ours.
"""

from __future__ import annotations

import statistics
import time

import gymnasium as gym
from highway_env.envs.common.observation import KinematicObservation

import mtsafe_bench


def per_call(fn, calls: int) -> float:
    batches = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        batches.append((time.perf_counter() - t0) / calls)
    return statistics.median(batches)


def main() -> None:
    print(f"{'task':13s} {'ours ms':>8s} {'stock ms':>9s} {'stock/ours':>10s}")
    for name in mtsafe_bench.TASKS:
        env = gym.make(f"mtsafe_bench/{name}-v0")
        env.reset(seed=0)
        for _ in range(20):
            env.step([0.2, 0.0])
        unwrapped = env.unwrapped
        stock = KinematicObservation(unwrapped, vehicles_count=9)
        ours_s, stock_s = per_call(unwrapped.observe, 200), per_call(stock.observe, 40)
        print(f"{name:13s} {1e3 * ours_s:8.3f} {1e3 * stock_s:9.3f} {stock_s / ours_s:10.1f}", flush=True)


if __name__ == "__main__":
    main()
