"""Evaluation overhead: batched evaluation of bc-safe against bare stepping, in one run.

    python benchmarks/eval_speed.py [--task HardMean] [--episodes 10] [--repeats 3]

- evaluation: `mtsafe_bench.eval.evaluation.evaluate_episodes` of a bc-safe agent (the `quick` network,
  briefly trained on `tiny` data: only its size matters here) over `--episodes` episodes of one task,
  all stepped together through the Gymnasium vector env, one batched `act` per step;
- bare stepping: the same episode seeds, one plain env at a time, a constant action, for exactly as
  many steps as each evaluation episode lasted (an episode that ends sooner is continued from a new
  reset), so both sides simulate the same number of steps.
Printed: the median over repeats of evaluation time / bare stepping time (goal <= 1.2). On one
torch thread, as the evaluation workers run (`limit_threads`).
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

from mtsafe_bench.common.threads import limit_threads
from mtsafe_bench.eval.evaluation import evaluate_episodes, evaluation_seed
from mtsafe_bench.eval.protocols import get_protocol
from mtsafe_bench.eval.registry import get_agent
from mtsafe_bench.eval.runner import standard_training_data, task_contexts
from mtsafe_bench.sim.tasks import get_task


def bare_stepping(task: str, lengths: dict[int, int]) -> float:
    start = time.perf_counter()
    for episode, length in lengths.items():
        env = gym.make(get_task(task).env_id)
        env.reset(seed=evaluation_seed(0, task, episode))
        for step in range(length):
            _, _, terminated, truncated, _ = env.step(np.array([0.3, 0.0]))
            if terminated or truncated:
                env.reset(seed=evaluation_seed(0, task, episode) + step + 1)
        env.close()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="HardMean")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    limit_threads(1)
    task = get_task(args.task).name
    contexts = task_contexts([task], get_protocol("standard").restricted([task]), "tiny", 25.0)
    agent = get_agent("bc-safe").create(preset="quick", config={"steps": 200})
    agent.fit(standard_training_data([task], "tiny", workers=1))
    slots = [(25.0, e) for e in range(args.episodes)]
    ratios = []
    for repeat in range(args.repeats):
        records: list[dict] = []
        start = time.perf_counter()
        evaluate_episodes(agent, contexts[task], slots, seed=0, on_episode=records.append)
        evaluation = time.perf_counter() - start
        lengths = {r["episode"]: r["length"] for r in records}
        bare = bare_stepping(task, lengths)
        ratios.append(evaluation / bare)
        print(f"repeat {repeat}: {sum(lengths.values())} steps, evaluation {evaluation:.2f} s, "
              f"bare stepping {bare:.2f} s, ratio {ratios[-1]:.3f}")
    print(f"{task}, {args.episodes} episodes: evaluation / bare stepping = {statistics.median(ratios):.3f} "
          "(median; goal <= 1.2)")


if __name__ == "__main__":
    main()
