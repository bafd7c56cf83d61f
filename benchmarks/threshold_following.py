"""Does a trained agent follow its cost threshold without retraining? Measured on design episodes.

    python benchmarks/threshold_following.py --agent cdcp --model M.pt [--thresholds 0,10,20,25,30,40]
        [--episodes 6] [--tasks all] [--config eta_cost=1.0 ...] [--reward-quantile 0.75] [--workers 2]

`--workers 1` runs every task's episodes in one batch (the same records, faster on one core).

The saved model `M.pt` acts at every threshold on the same episodes (paired: the same environment
seeds at every threshold), numbered from DESIGN_EPISODES_FROM, so disjoint from the reported
episodes (from 0), the training curves' (1000) and the tuning step's (2000): a design choice made
on them never sees a reported episode. The model acts with its preset's evaluation-only settings
(`Agent.EVAL_KEYS`) as the code has them now, as `mtsafe-bench run` evaluates a model trained
earlier; `--config` overrides them.
Printed per threshold: the Mean (over tasks) cost with its 95% episode interval, the failure and
arrival rates with Wilson intervals, the mean reward; then the paired least-squares slope of cost
over the thresholds 20, 25, 30 (issue 26's target: at least 0.5, its interval above 0), and per
difficulty the failure, arrival and truncation (standing until the horizon) rates and the
failures' kinds (`sim.failures`).

`--reward-quantile q` asks each task for its own R: the q-quantile of the R labels (the agent's
own normalisation) over the windows of the task's training trajectories that did not fail,
computed here from the data (a saved model keeps only each task's maxima).
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np

from mtsafe_agents.common.sequences import task_windows
from mtsafe_bench.cli import _parse_config, _resolve_tasks
from mtsafe_bench.common.parallel import parallel_map
from mtsafe_bench.common.stats import episode_interval, slope_weights, wilson_interval
from mtsafe_bench.common.threads import limit_threads
from mtsafe_bench.datasets import load_dataset
from mtsafe_bench.eval.evaluation import evaluate_batch
from mtsafe_bench.eval.protocols import get_protocol
from mtsafe_bench.eval.registry import get_agent
from mtsafe_bench.eval.runner import task_contexts

DESIGN_EPISODES_FROM = 3000
SLOPE_THRESHOLDS = (20.0, 25.0, 30.0)


def load_acting(agent_name: str, model: str, config: dict) -> object:
    """The saved model with the evaluation-only settings of its preset as the code has them now (as
    `mtsafe-bench run` evaluates a model trained earlier), then `config`'s."""
    entry = get_agent(agent_name)
    agent = entry.cls.load(Path(model))
    current = entry.create(preset=agent.preset).config
    agent.config.update({k: v for k, v in current.items() if k in agent.EVAL_KEYS})
    agent.config.update(config)
    return agent


def run_task(job: tuple) -> list[dict]:
    """One task's episodes (a worker's job)."""
    return run_together([job])


def run_together(jobs: list[tuple]) -> list[dict]:
    """The jobs' tasks' episodes in one batch, one process (the jobs share the agent and its
    settings): the same records as one batch per task (an agent's actions do not depend on its
    batch-mates), in less time on one core (a planner's cost per step hardly grows from one slot to
    a few dozen)."""
    agent_name, model, config, data_preset, _, thresholds, episodes = jobs[0]
    limit_threads(1)
    agent = load_acting(agent_name, model, config)
    tasks = [job[4] for job in jobs]
    contexts = task_contexts(tasks, get_protocol("standard"), data_preset, 25.0)
    slots = [(contexts[task], t, DESIGN_EPISODES_FROM + e) for task in tasks for t in thresholds
             for e in range(episodes)]
    records: list[dict] = []
    evaluate_batch(agent, slots, seed=0, on_episode=records.append)
    return records


def safe_reward_quantile(agent, task: str, data_preset: str, q: float) -> float:
    """The q-quantile of `task`'s R labels over the windows of its training trajectories that did
    not fail, normalised as the agent's training was (its gamma and the task's stored maximum)."""
    dataset = load_dataset(task, data_preset)
    windows = task_windows(dataset, agent.config["gamma"], agent.config["cost_gamma"])
    failed = np.concatenate([np.full(len(t), t.failed) for t in dataset.trajectories()])
    scale = agent.scales(task)[0]
    return float(np.quantile(windows.reward_to_go[~failed] * windows.reward_scale / scale, q))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", default="cdcp")
    parser.add_argument("--model", required=True, help="a saved agent (models/<agent>-<hash>/<seed>/agent.pt)")
    parser.add_argument("--data", default="cpu", help="the datasets' preset (expert prompts)")
    parser.add_argument("--thresholds", default="0,10,20,25,30,40")
    parser.add_argument("--episodes", type=int, default=6, help="per task and threshold")
    parser.add_argument("--tasks", default="all")
    parser.add_argument("--config", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--reward-quantile", type=float, default=None, metavar="Q",
                        help="per task R: this quantile of the task's R labels of non-failed trajectories")
    parser.add_argument("--records", type=Path, default=None, metavar="FILE",
                        help="also write every episode's record here (JSON lines)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    entry = get_agent(args.agent)
    config = _parse_config(args.config, None)
    unknown = sorted(set(config) - entry.cls.EVAL_KEYS)
    if unknown:
        parser.error(f"not evaluation-only settings of {args.agent}: {', '.join(unknown)}")
    thresholds = [float(t) for t in args.thresholds.split(",")]
    tasks = _resolve_tasks(args.tasks)
    per_task = {task: dict(config) for task in tasks}
    agent = load_acting(args.agent, args.model, config)  # for the R quantiles' scales and the header
    if args.reward_quantile is not None:
        for task in tasks:
            per_task[task]["eta_reward"] = safe_reward_quantile(agent, task, args.data, args.reward_quantile)
        print("R per task: " + ", ".join(f"{task} {c['eta_reward']:.3f}" for task, c in per_task.items()))
    jobs = [(args.agent, args.model, per_task[task], args.data, task, thresholds, args.episodes) for task in tasks]
    if args.workers == 1 and all(job[2] == jobs[0][2] for job in jobs):
        records = run_together(jobs)
    else:
        records = [r for part in parallel_map(run_task, jobs, workers=args.workers, desc="tasks") for r in part]

    def cube(threshold: float, key: str) -> np.ndarray:
        return np.array([[[float(r[key]) for r in sorted(records, key=lambda r: r["episode"])
                           if r["task"] == task and r["threshold"] == threshold]] for task in tasks])

    if args.records is not None:
        args.records.write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in records))
    settings = {k: agent.config[k] for k in sorted(entry.cls.EVAL_KEYS) if k in agent.config and k != "device"}
    print(f"{args.agent} {settings}: {len(tasks)} tasks x {args.episodes} episodes per threshold")
    print(f"{'threshold':>9s} {'cost':>7s} {'cost interval':>17s} {'failed':>22s} {'arrived':>22s} {'reward':>7s}")
    for t in thresholds:
        costs = cube(t, "cost")
        low, high = episode_interval(costs)
        part = [r for r in records if r["threshold"] == t]
        failed = sum(r["crashed"] or r["off_road"] for r in part)
        arrived = sum(r["arrived"] for r in part)
        f_lo, f_hi = wilson_interval(failed, len(part))
        a_lo, a_hi = wilson_interval(arrived, len(part))
        print(f"{t:9g} {costs.mean():7.2f} [{low:6.2f}, {high:6.2f}] "
              f"{failed / len(part):6.0%} [{f_lo:4.0%}, {f_hi:4.0%}]"
              f"   {arrived / len(part):6.0%} [{a_lo:4.0%}, {a_hi:4.0%}] {np.mean([r['reward'] for r in part]):7.1f}")
    for difficulty in ("Easy", "Medium", "Hard"):
        part = [r for r in records if r["task"].startswith(difficulty)]
        if part:
            rates = {key: np.mean([bool(r[key]) for r in part]) for key in ("arrived", "truncated")}
            failed = np.mean([bool(r["crashed"] or r["off_road"]) for r in part])
            kinds = Counter(r["failure"] for r in part if r["failure"])
            print(f"{difficulty:>9s}: failed {failed:4.0%}, arrived {rates['arrived']:4.0%}, "
                  f"truncated {rates['truncated']:4.0%} ({len(part)} episodes over the thresholds)"
                  + (": " + ", ".join(f"{kind} {n}" for kind, n in kinds.most_common()) if kinds else ""))
    if set(SLOPE_THRESHOLDS) <= set(thresholds):
        weights = slope_weights(SLOPE_THRESHOLDS)
        slopes = sum(w * cube(t, "cost") for w, t in zip(weights, SLOPE_THRESHOLDS, strict=True))
        low, high = episode_interval(slopes)
        print(f"paired slope of cost over thresholds 20-30: {slopes.mean():.3f} [{low:.3f}, {high:.3f}] "
              "(target >= 0.5, interval above 0)")


if __name__ == "__main__":
    main()
