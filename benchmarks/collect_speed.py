"""Dataset collection speed: transitions per second against raw stepping, and 1 vs 2 workers.

    python benchmarks/collect_speed.py [--tasks EasyMean,MediumMean,HardMean] [--episodes 4]

Three measurements in one run, on the same episode jobs (same seeds, so the same transitions):
- raw: `env.step` alone with the jobs' behaviour policies, their actions precomputed in a first pass
  (so neither the driver nor any recording is timed);
- collection with 1 worker: `mtsafe_bench.datasets.collection.run_jobs` (driver, recording, arrays);
- collection with 2 workers.
Printed: transitions/s of each, collection(1) / raw (goal >= 0.75) and 2 workers / 1 (goal >= 1.6).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym

from mtsafe_bench.datasets.collection import TRAINING, EpisodeJob, run_jobs
from mtsafe_bench.sim.drivers import RuleBasedDriver
from mtsafe_bench.sim.tasks import get_task


def recorded_actions(job: EpisodeJob) -> list:
    env = gym.make(get_task(job.task).env_id)
    driver = RuleBasedDriver(job.policy(), seed=job.env_seed)
    env.reset(seed=job.env_seed)
    actions, done = [], False
    while not done:
        actions.append(driver.act(env))
        _, _, terminated, truncated, _ = env.step(actions[-1])
        done = terminated or truncated
    return actions


def raw_rate(jobs: list[EpisodeJob]) -> tuple[float, int]:
    """Transitions per second of replaying the jobs' actions, counting env.step only."""
    plans = [recorded_actions(job) for job in jobs]
    steps, elapsed = 0, 0.0
    for job, actions in zip(jobs, plans, strict=True):
        env = gym.make(get_task(job.task).env_id)
        env.reset(seed=job.env_seed)
        t0 = time.perf_counter()
        for action in actions:
            env.step(action)
        elapsed += time.perf_counter() - t0
        steps += len(actions)
    return steps / elapsed, steps


def collection_rate(jobs: list[EpisodeJob], workers: int) -> tuple[float, int]:
    t0 = time.perf_counter()
    episodes = run_jobs(jobs, workers=workers, desc=f"{workers} worker(s)")
    elapsed = time.perf_counter() - t0
    steps = sum(len(e["rewards"]) for e in episodes)
    return steps / elapsed, steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="EasyMean,MediumMean,HardMean")
    parser.add_argument("--episodes", type=int, default=4, help="per task")
    args = parser.parse_args()
    jobs = [EpisodeJob(t, TRAINING, i, 0, None) for t in args.tasks.split(",") for i in range(args.episodes)]
    raw, n_raw = raw_rate(jobs)
    one, n_one = collection_rate(jobs, 1)
    two, n_two = collection_rate(jobs, 2)
    assert n_raw == n_one == n_two, "the same jobs must give the same transitions"
    print(f"jobs: {len(jobs)} episodes, {n_raw} transitions ({args.tasks})")
    print(f"raw env.step           {raw:8.1f} transitions/s")
    print(f"collection, 1 worker   {one:8.1f} transitions/s   collection / raw = {one / raw:.2f}  (goal >= 0.75)")
    print(f"collection, 2 workers  {two:8.1f} transitions/s   2 workers / 1    = {two / one:.2f}  (goal >= 1.6)")


if __name__ == "__main__":
    main()
