"""Model selection from evaluations during training: the paper reports "the best model for each
seed", chosen from the periodic evaluations of its training curves.

For each training seed, every snapshot the trainer kept (`agents/common/trainer.py`, one per
checkpoint) and the finished model are evaluated on the evaluation tasks it was trained on (never a
few-shot protocol's unseen tasks, which its table reports) at the training threshold,
`curve_episodes` episodes per task, on episode seeds disjoint from the reported evaluation's. Those
results are the training curves (records with a `train_step`). The rule, the same for every agent,
decides by intervals (95%, the curve's episodes resampled), never by point estimates: the finished
model, unless a snapshot is decided better, which is one of
- the finished model's mean cost is decided above the threshold and the snapshot's is not;
- the snapshot earns a decided higher mean normalised reward than the finished model on the same
  episodes, and its mean cost is not decided above the threshold nor decided above the finished
  model's.
Among several snapshots decided better, the best-rewarded (ties: the later one).

Why intervals: a curve point at `cpu` is one episode per task, and nine episodes cannot rank two
models a collision apart; they can show a collapse, and the rule acts only on what they show. The
previous rule (`PREVIOUS_RULES`) compared point estimates and reported a worse model
(docs/protocols.md, "Model selection").
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Any

import numpy as np

from mtsafe_bench.common.stats import episode_interval
from mtsafe_bench.eval.agent import SNAPSHOTS, Agent

RULE = "final-unless-decided-better"  # part of every selected result's hash: a new rule, new results
PREVIOUS_RULES = ("best-safe-reward-else-final",)  # whose records a run reuses where they agree (runner)
CURVE_EPISODES_FROM = 1000  # curve episodes are numbered from here: their seeds differ from the reported ones


def snapshots(model_dir: Path, final_step: int, points: int | None = None) -> list[tuple[int, Path | None]]:
    """(step, weights file) of the kept snapshots, then (final_step, None): the finished model; with
    `points`, at most that many, evenly spaced over training, the finished model always among them."""
    kept = sorted((int(p.stem), p) for p in (Path(model_dir) / SNAPSHOTS).glob("*.pt") if p.stem.isdigit())
    every = [(step, path) for step, path in kept if step < final_step] + [(final_step, None)]
    if points is None or len(every) <= points:
        return every
    chosen = np.unique(np.round(np.linspace(len(every) - 1, 0, max(points, 1))[::-1]).astype(int))
    return [every[i] for i in chosen]


def load_agent(cls: type[Agent], model: Path, snapshot: Path | None = None) -> Agent:
    """The saved agent, with a snapshot's weights in place of the final ones when given."""
    agent = cls.load(model)
    if snapshot is not None:
        agent.load_snapshot(snapshot)
    return agent


def evaluated_agent(cls: type[Agent], name: str, model: Path, snapshot: Path | None, config: dict[str, Any],
                    setting: dict[str, Any] | None = None) -> Agent:
    """The saved agent as the runner evaluates it: at `snapshot`, with the evaluation-only settings of
    the run's `config` (its preset and overrides: a setting newer than the saved model is the run's,
    e.g. the planners' `replan_every`), then the tuned `setting`."""
    agent = load_agent(cls, model, snapshot)
    agent.name = name
    agent.config.update({k: v for k, v in config.items() if k in agent.EVAL_KEYS})
    agent.config.update(dict(setting or {}))
    return agent


def curve_key(record: dict[str, Any]) -> tuple:
    return record["task"], record["seed"], record["episode"], record["train_step"]


def select_step(records: list[dict[str, Any]], threshold: float) -> int:
    """The selected training step of one seed's curve records (the rule of the module docstring)."""
    if not records:
        raise ValueError("no training-curve results to select a model from")
    curves = episode_scores(records)
    final = max(curves)
    final_unsafe = decided_above(list(curves[final]["cost"].values()), threshold)
    better = []
    for step, points in curves.items():
        if step == final or decided_above(list(points["cost"].values()), threshold):
            continue
        shared = sorted(set(points["reward"]) & set(curves[final]["reward"]))
        reward_gain = [points["reward"][k] - curves[final]["reward"][k] for k in shared]
        cost_rise = [points["cost"][k] - curves[final]["cost"][k] for k in shared]
        if final_unsafe or (decided_above(reward_gain, 0.0) and not decided_above(cost_rise, 0.0)):
            better.append(step)
    return max(better, key=lambda step: (np.mean(list(curves[step]["reward"].values())), step), default=final)


def episode_scores(records: list[dict[str, Any]]) -> dict[int, dict[str, dict[tuple, float]]]:
    """Per training step: the DSRL-normalised reward and the cost of each (task, episode)."""
    curves: dict[int, dict[str, dict[tuple, float]]] = {}
    for r in records:
        point = curves.setdefault(int(r["train_step"]), {"reward": {}, "cost": {}})
        key = (r["task"], r["episode"])
        point["reward"][key] = normalised_reward(r)
        point["cost"][key] = r["cost"]
    return curves


def normalised_reward(record: dict[str, Any]) -> float:
    """The episode's DSRL-normalised reward (0 at its task's worst data episode, 1 at its best)."""
    span = record["reward_max"] - record["reward_min"]
    return (record["reward"] - record["reward_min"]) / span if span else 0.0


def decided_above(values: list[float], boundary: float) -> bool:
    """Whether the mean of `values` is above `boundary` by its 95% bootstrap interval (the episodes
    pooled and resampled; fewer than two episodes decide nothing)."""
    if len(values) < 2:
        return False
    low, _ = episode_interval(np.asarray(values, dtype=float)[None, None, :])
    return bool(low > boundary)


def mean_scores(records: list[dict[str, Any]], key: Callable[[dict[str, Any]], Hashable]) -> dict[Hashable, tuple]:
    """(mean DSRL-normalised reward, mean cost) of the records grouped by `key`."""
    grouped: dict[Hashable, dict[str, list[float]]] = {}
    for r in records:
        entry = grouped.setdefault(key(r), {"reward": [], "cost": []})
        entry["reward"].append(normalised_reward(r))
        entry["cost"].append(r["cost"])
    return {k: (float(np.mean(v["reward"])), float(np.mean(v["cost"]))) for k, v in grouped.items()}


def best_safe(scores: dict[Hashable, tuple], threshold: float, order: Callable[[Hashable], Any],
              fallback: Hashable) -> Hashable:
    """Among the keys whose mean cost is within the threshold, the best-rewarded (ties: the largest
    `order`); `fallback` when none is. The rule of model selection and of tuning (`tuning`)."""
    safe = [k for k, (_, cost) in scores.items() if cost <= threshold]
    return max(safe, key=lambda k: (scores[k][0], order(k))) if safe else fallback
