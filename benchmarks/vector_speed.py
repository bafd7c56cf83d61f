"""Batched stepping: environment steps per second per core of the native vector env at N scenes,
against one stock highway-env environment, in one process (one core).

    python benchmarks/vector_speed.py [--task MediumMean] [--sizes 1,8,64] [--steps 60]

Each size steps `gym.make_vec(..., num_envs=N, vectorization_mode="vector_entry_point")` for
`--steps` calls, counting N environment steps per call; episodes that end reset themselves inside
the next call, as in a collection run. `--policy cautious` (the default) drives every scene with the
scripted cautious driver, whose actions are computed outside the timed `step` calls, so episodes
last as long as a collection run's (100-600 steps); `--policy fixed` gives every scene a mild fixed
action (0.2 throttle, straight wheels), which leaves the road at the first bend or junction, so an
episode of about 35 steps and its reset (5-10 ms) weigh more. The stock env (intersection-v0 for
Medium and Hard, highway-v0 for Easy, as in env_speed.py) idles at the same traffic. Printed:
steps/s, the ratio to stock (issue 25's target at N = 64: 100x) and how many steps an episode lasts.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext

import gymnasium as gym
import numpy as np
from env_speed import STOCK, time_stock

import mtsafe_bench
from mtsafe_bench.sim.drivers import CAUTIOUS, RuleBasedDriver


def time_vector(task: str, size: int, calls: int, policy: str,
                around: Callable[[], AbstractContextManager] = nullcontext) -> tuple[float, float, float]:
    """Steps per second, the mean traffic and the steps per episode; `around()` is entered around
    each timed `step` call after the warm-up (kernel_share.py times the kernels inside it)."""
    env = gym.make_vec(f"mtsafe_bench/{task}-v0", num_envs=size, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    scenes = env.unwrapped.envs
    drivers = [RuleBasedDriver(CAUTIOUS, seed=i) for i in range(size)]
    fixed = np.tile([0.2, 0.0], (size, 1))
    done = np.zeros(size, dtype=bool)  # the scenes the next call resets (their action is ignored)

    def actions() -> np.ndarray:
        if policy == "fixed":
            return fixed
        chosen = np.zeros((size, 2))
        for i in np.flatnonzero(~done):
            chosen[i] = drivers[i].act(scenes[i])
        return chosen

    def step(context: Callable[[], AbstractContextManager] = nullcontext) -> tuple[float, dict]:
        """One timed call: the drivers act outside the timing, and a scene that ended is reset by
        the call, its driver beforehand."""
        nonlocal done
        chosen = actions()
        for i in np.flatnonzero(done):
            drivers[i].reset()
        with context():
            start = time.perf_counter()
            _, _, terminated, truncated, infos = env.step(chosen)
            seconds = time.perf_counter() - start
        done = terminated | truncated
        return seconds, infos

    for _ in range(5):  # warm up: numba's cached kernels load on the first step
        step()
    counts, ended, elapsed = [], 0, 0.0
    for _ in range(calls):
        seconds, infos = step(around)
        elapsed += seconds
        counts.append(float(np.mean(infos["vehicles"])))
        ended += int(np.sum(done))
    return size * calls / elapsed, float(np.mean(counts)), size * calls / max(ended, 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="MediumMean")
    parser.add_argument("--sizes", default="1,8,64")
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--policy", choices=("cautious", "fixed"), default="cautious")
    args = parser.parse_args()
    kind = STOCK[mtsafe_bench.get_task(args.task).scenario]
    for size in (int(s) for s in args.sizes.split(",")):
        rate, vehicles, length = time_vector(args.task, size, args.steps, args.policy)
        stock, stock_vehicles = time_stock(kind, round(vehicles), 300, seed=0)
        print(f"{args.task} N={size:3d}: {rate:8.1f} steps/s ({vehicles:.1f} vehicles); {kind} {stock:6.1f} steps/s "
              f"({stock_vehicles:.1f} vehicles); ratio {rate / stock:6.2f}; an episode ends (and resets) every "
              f"{length:.0f} steps", flush=True)


if __name__ == "__main__":
    main()
