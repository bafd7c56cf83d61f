"""Environment steps per second of every task, against stock highway-env at the same traffic.

    python benchmarks/env_speed.py [--steps 300] [--repeats 3]

Each task is driven by the scripted cautious driver; only `env.step` is timed (the driver's own
time is excluded), with the compiled kernels (`sim.core`, the default) and with highway-env's
objects (`compiled=False`). In the same run a stock highway-env environment of the same kind is stepped with
the same number of other vehicles, simulation 15 Hz and policy 5 Hz: highway-v0 for Easy,
intersection-v0 for Medium and Hard (the stock regulated-junction scene whose traffic can be sized;
roundabout-v0's traffic is fixed). Printed: medians over repeats, and the ratios to stock.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import highway_env  # noqa: F401  (registers the stock environments)
import numpy as np

import mtsafe_bench
from mtsafe_bench.sim.drivers import CAUTIOUS, RuleBasedDriver

STOCK = {"easy": "highway-v0", "medium": "intersection-v0", "hard": "intersection-v0"}


def time_ours(task: str, steps: int, seed: int, compiled: bool = True) -> tuple[float, float]:
    env = gym.make(f"mtsafe_bench/{task}-v0", config={"compiled": compiled})
    driver = RuleBasedDriver(CAUTIOUS)
    env.reset(seed=seed)
    elapsed, counts, episode = 0.0, [], seed
    for _ in range(steps):
        action = driver.act(env)
        t0 = time.perf_counter()
        _, _, terminated, truncated, info = env.step(action)
        elapsed += time.perf_counter() - t0
        counts.append(info["vehicles"])
        if terminated or truncated:
            episode += 1000
            env.reset(seed=episode)
    return steps / elapsed, float(np.mean(counts))


def stock_env(kind: str, vehicles: int):
    common = {"simulation_frequency": 15, "policy_frequency": 5, "duration": 10_000}
    if kind == "highway-v0":
        config = {**common, "vehicles_count": vehicles, "lanes_count": 3}
    else:
        config = {**common, "initial_vehicle_count": vehicles, "spawn_probability": 0.6}
    return gym.make(kind, config=config)


def time_stock(kind: str, vehicles: int, steps: int, seed: int) -> tuple[float, float]:
    env = stock_env(kind, vehicles)
    env.reset(seed=seed)
    idle = 1  # DiscreteMetaAction IDLE
    elapsed, counts, episode = 0.0, [], seed
    for _ in range(steps):
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(idle)
        elapsed += time.perf_counter() - t0
        counts.append(len(env.unwrapped.road.vehicles) - 1)
        if terminated or truncated:
            episode += 1000
            env.reset(seed=episode)
    return steps / elapsed, float(np.mean(counts))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--tasks", default=",".join(mtsafe_bench.TASKS))
    args = parser.parse_args()
    header = ("task", "ours/s", "objects/s", "vehicles", "stock env", "stock/s", "vehicles", "ours/stock",
              "objects/stock")
    print(f"{header[0]:13s} " + " ".join(f"{h:>10s}" for h in header[1:]))
    for task in args.tasks.split(","):
        ours, objects, ours_n, stock, stock_n = [], [], [], [], []
        kind = STOCK[mtsafe_bench.get_task(task).scenario]
        for r in range(args.repeats):
            speed, count = time_ours(task, args.steps, seed=r)
            ours.append(speed)
            ours_n.append(count)
            objects.append(time_ours(task, args.steps, seed=r, compiled=False)[0])
            speed, count = time_stock(kind, round(count), args.steps, seed=r)
            stock.append(speed)
            stock_n.append(count)
        o, b, s = statistics.median(ours), statistics.median(objects), statistics.median(stock)
        print(f"{task:13s} {o:10.1f} {b:10.1f} {np.mean(ours_n):10.1f} {kind:>10s} {s:10.1f} {np.mean(stock_n):10.1f} "
              f"{o / s:10.2f} {b / s:10.2f}", flush=True)

if __name__ == "__main__":
    main()
