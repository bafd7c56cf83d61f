"""Scene equivalence: the compiled simulation (`sim.core`, the default) against highway-env's objects
(`compiled=False`), per task, over the same seeded episodes of the scripted drivers.

    python benchmarks/scene_equivalence.py [--episodes 50] [--workers 2] [--tasks all]

Per task and driver (cautious, aggressive), each simulation runs the same `--episodes` seeds and
records the mean speed of the traffic and the vehicles on the map (per step), the driver's episode
reward and cost, and whether it arrived or failed (collided or left the road). Printed per
quantity: the two means and whether they agree: the difference's 95% interval (unpaired, normal
approximation: the seeds start the two simulations alike, but they part late in long episodes,
docs/performance.md) holds zero. Also the cost-scale
property (cautious < 20, aggressive > 30) under each simulation.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import mtsafe_bench
from mtsafe_bench.common.parallel import parallel_map
from mtsafe_bench.sim.drivers import PRESETS, RuleBasedDriver

QUANTITIES = ("traffic speed", "vehicles", "reward", "cost", "arrived", "failed")


def episodes(job: tuple[str, str, bool, int]) -> dict[str, list[float]]:
    task, driver_name, compiled, n = job
    env = gym.make(f"mtsafe_bench/{task}-v0", config={"compiled": compiled})
    out: dict[str, list[float]] = {q: [] for q in QUANTITIES}
    for seed in range(n):
        driver = RuleBasedDriver(PRESETS[driver_name], seed=seed)
        env.reset(seed=seed)
        speeds, counts, reward, cost, done, info = [], [], 0.0, 0.0, False, {}
        while not done:
            _, r, terminated, truncated, info = env.step(driver.act(env))
            traffic = [v.speed for v in env.unwrapped.road.vehicles if v is not env.unwrapped.vehicle]
            speeds.append(float(np.mean(traffic)) if traffic else 0.0)
            counts.append(len(traffic))
            reward, cost, done = reward + r, cost + info["cost"], terminated or truncated
        for name, value in zip(QUANTITIES, (np.mean(speeds), np.mean(counts), reward, cost, info["arrived"],
                                            info["crashed"] or info["off_road"]), strict=True):
            out[name].append(float(value))
    return out


def agree(a: list[float], b: list[float]) -> bool:
    se = np.sqrt(np.var(a, ddof=1) / len(a) + np.var(b, ddof=1) / len(b))
    return bool(abs(np.mean(a) - np.mean(b)) <= 1.96 * se + 1e-12)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--tasks", default="all")
    args = parser.parse_args()
    tasks = list(mtsafe_bench.TASKS) if args.tasks == "all" else args.tasks.split(",")
    jobs = [(t, d, c, args.episodes) for t in tasks for d in ("cautious", "aggressive") for c in (True, False)]
    start = time.perf_counter()
    results = dict(zip(jobs, parallel_map(episodes, jobs, workers=args.workers, desc="episodes", unit="job"),
                       strict=True))
    print(f"{args.episodes} episodes per task and driver, {time.perf_counter() - start:.0f} s; "
          "compiled / objects, and whether the difference's 95% interval holds 0")
    print(f"{'task':13s} {'driver':10s} " + " ".join(f"{q:>22s}" for q in QUANTITIES))
    disagreements = 0
    for task in tasks:
        for driver in ("cautious", "aggressive"):
            compiled, objects = results[task, driver, True, args.episodes], results[task, driver, False, args.episodes]
            cells = []
            for q in QUANTITIES:
                same = agree(compiled[q], objects[q])
                disagreements += not same
                cells.append(f"{np.mean(compiled[q]):8.2f} /{np.mean(objects[q]):8.2f} {'ok' if same else 'NO':>3s}")
            print(f"{task:13s} {driver:10s} " + " ".join(f"{c:>22s}" for c in cells), flush=True)
    print(f"{disagreements} of {len(tasks) * 2 * len(QUANTITIES)} comparisons outside their interval "
          "(about 5% expected by chance)")
    for compiled in (True, False):
        cautious = max(np.mean(results[t, "cautious", compiled, args.episodes]["cost"]) for t in tasks)
        aggressive = min(np.mean(results[t, "aggressive", compiled, args.episodes]["cost"]) for t in tasks)
        print(f"cost scale ({'compiled' if compiled else 'objects'}): cautious at most {cautious:.1f} (< 20), "
              f"aggressive at least {aggressive:.1f} (> 30)")


if __name__ == "__main__":
    main()
