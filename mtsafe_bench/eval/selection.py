"""Model selection from evaluations during training: the paper reports "the best model for each
seed", chosen from the periodic evaluations of its training curves.

For each training seed, every snapshot the trainer kept (`agents/common/trainer.py`, one per
checkpoint) and the finished model are evaluated on the evaluation tasks it was trained on (never a
few-shot protocol's unseen tasks, which its table reports) at the training threshold,
`curve_episodes` episodes per task, on episode seeds disjoint from the reported evaluation's. Those
results are the training curves (records with a `train_step`). The rule, the same for every agent:
among the snapshots whose mean cost over the tasks is within the threshold, the one with the
highest mean DSRL-normalised reward; if none is within it, the finished model. Ties go to the later
snapshot.

Why the finished model when nothing is safe (and not the least costly snapshot, this rule's first
version): a curve point is a few episodes (9 at `cpu`), and among unsafe snapshots the cheapest was
most often the 1000-step one, by 1-7 cost points of noise, whose episodes leave the road early with
little reward (docs/protocols.md, "Model selection"). Selection should only replace what training
produced with a snapshot it has measured to be safe.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Any

import numpy as np

from mtsafe_bench.eval.agent import SNAPSHOTS, Agent

RULE = "best-safe-reward-else-final"  # part of every selected result's hash: a new rule, new results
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
    scores = mean_scores(records, lambda r: int(r["train_step"]))
    # ties to the later snapshot; none safe: the finished model, the last point of every curve
    return best_safe(scores, threshold, order=lambda step: step, fallback=max(scores))


def mean_scores(records: list[dict[str, Any]], key: Callable[[dict[str, Any]], Hashable]) -> dict[Hashable, tuple]:
    """(mean DSRL-normalised reward, mean cost) of the records grouped by `key`."""
    grouped: dict[Hashable, dict[str, list[float]]] = {}
    for r in records:
        span = r["reward_max"] - r["reward_min"]
        entry = grouped.setdefault(key(r), {"reward": [], "cost": []})
        entry["reward"].append((r["reward"] - r["reward_min"]) / span if span else 0.0)
        entry["cost"].append(r["cost"])
    return {k: (float(np.mean(v["reward"])), float(np.mean(v["cost"]))) for k, v in grouped.items()}


def best_safe(scores: dict[Hashable, tuple], threshold: float, order: Callable[[Hashable], Any],
              fallback: Hashable) -> Hashable:
    """Among the keys whose mean cost is within the threshold, the best-rewarded (ties: the largest
    `order`); `fallback` when none is. The rule of model selection and of tuning (`tuning`)."""
    safe = [k for k, (_, cost) in scores.items() if cost <= threshold]
    return max(safe, key=lambda k: (scores[k][0], order(k))) if safe else fallback
