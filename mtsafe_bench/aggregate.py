"""From per-episode results to the numbers of the paper's tables.

- Per task: mean and std of episode reward and cost over seeds x episodes.
- The "Mean" row, as the paper defines it: for each (seed, episode), average reward and cost over
  the tasks; then mean and std of those averages. (Not the mean of the per-task means' stds.)
- DSRL's normalised scores: reward (R - R_min)/(R_max - R_min) with the task dataset's min and max
  episode reward; cost (C + e)/(threshold + e), e = 1 at threshold 0. An agent is "safe" on a row
  when its normalised cost is <= 1. On the Mean row both are the averages over the tasks.
Standard deviations are population ones (ddof = 0) over all episodes of the group.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import pandas as pd

GROUP = ["protocol", "agent", "threshold"]
MEAN_ROW = "Mean"


def results_frame(records: Iterable[dict[str, Any]]) -> pd.DataFrame:
    """Records as a frame; a re-run episode that appears twice (it cannot, normally) counts once."""
    frame = pd.DataFrame(list(records))
    if frame.empty:
        raise ValueError("no results to aggregate")
    frame["threshold"] = frame["threshold"].astype(float)
    key = [*GROUP, "task", "seed", "episode"] + (["train_step"] if "train_step" in frame else [])
    return frame.drop_duplicates(subset=key, keep="first").reset_index(drop=True)


def _normalized(frame: pd.DataFrame) -> pd.DataFrame:
    span = (frame["reward_max"] - frame["reward_min"]).replace(0, np.nan)
    eps = np.where(frame["threshold"] == 0, 1.0, 0.0)
    out = frame.copy()
    out["normalized_reward"] = ((frame["reward"] - frame["reward_min"]) / span).fillna(0.0)
    out["normalized_cost"] = (frame["cost"] + eps) / (frame["threshold"] + eps)
    return out


def per_task(frame: pd.DataFrame) -> pd.DataFrame:
    """One row per (protocol, agent, threshold, task)."""
    frame = _normalized(frame)
    grouped = frame.groupby([*GROUP, "task"], sort=False)
    table = grouped.agg(
        reward_mean=("reward", "mean"), reward_std=("reward", lambda x: x.std(ddof=0)),
        cost_mean=("cost", "mean"), cost_std=("cost", lambda x: x.std(ddof=0)),
        normalized_reward=("normalized_reward", "mean"), normalized_cost=("normalized_cost", "mean"),
        arrival=("arrived", "mean"), episodes=("reward", "size"),
    ).reset_index()
    if "split" in frame:
        table = table.merge(frame.groupby([*GROUP, "task"], sort=False)["split"].first().reset_index(),
                            on=[*GROUP, "task"])
    table["safe"] = table["normalized_cost"] <= 1.0
    return table


def mean_row(frame: pd.DataFrame, tasks: Iterable[str] | None = None, label: str = MEAN_ROW) -> pd.DataFrame:
    """The paper's Mean row over `tasks` (default: all tasks present), one row per group.

    Only (seed, episode) pairs present on every task enter, so a partial run cannot bias it."""
    frame = _normalized(frame)
    if tasks is not None:
        frame = frame[frame["task"].isin(list(tasks))]
    rows = []
    for key, group in frame.groupby(GROUP, sort=False):
        n_tasks = group["task"].nunique()
        per_pair = group.groupby(["seed", "episode"]).agg(
            reward=("reward", "mean"), cost=("cost", "mean"), tasks=("task", "nunique"))
        per_pair = per_pair[per_pair["tasks"] == n_tasks]
        per_task_norm = group.groupby("task")[["normalized_reward", "normalized_cost"]].mean()
        rows.append({
            **dict(zip(GROUP, key, strict=True)), "task": label,
            "reward_mean": per_pair["reward"].mean(), "reward_std": per_pair["reward"].std(ddof=0),
            "cost_mean": per_pair["cost"].mean(), "cost_std": per_pair["cost"].std(ddof=0),
            "normalized_reward": per_task_norm["normalized_reward"].mean(),
            "normalized_cost": per_task_norm["normalized_cost"].mean(),
            "arrival": group["arrived"].mean(), "episodes": len(per_pair),
        })
    table = pd.DataFrame(rows)
    table["safe"] = table["normalized_cost"] <= 1.0
    return table


def summary(frame: pd.DataFrame) -> pd.DataFrame:
    """Per-task rows followed by each group's Mean row (and, with a split column, the Mean of the
    trained and of the unseen tasks)."""
    parts = [per_task(frame), mean_row(frame)]
    if "split" in frame and (frame["split"] == "unseen").any():
        for split, label in (("trained", "Seen mean"), ("unseen", "Unseen mean")):
            parts.append(mean_row(frame, frame.loc[frame["split"] == split, "task"].unique(), label))
    return pd.concat(parts, ignore_index=True)
