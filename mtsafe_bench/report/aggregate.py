"""From per-episode results to the numbers of the paper's tables, each with its uncertainty.

- Every row (a task, or the paper's "Mean" over tasks) is computed on one grid of episodes: the
  (seed, episode) pairs present on every task of the row, for every seed. On it, the Mean row is
  what the paper defines (per (seed, episode), the average over the tasks; then mean and std of
  those averages), and its normalised scores, rates and intervals come from the same episodes.
- DSRL's normalised scores: reward (R - R_min)/(R_max - R_min) with the task dataset's min and max
  episode reward; cost (C + e)/(threshold + e), e = 1 at threshold 0. An agent is "safe" on a row
  when its normalised cost is <= 1; `safe_verdict` says whether the interval decides it (the
  seeds-resampled one where there are several seeds, as for the claims).
- Intervals (`mtsafe_bench.common.stats`): `*_low/_high` resample episodes within each (task, training
  seed), `*_seeds_low/_high` resample training seeds too; IQM of the normalised reward beside its mean;
  failure (collision or off the road), arrival and truncation rates with Wilson intervals.
- A table never mixes configurations: records of one (protocol, agent, threshold) must carry one
  `config_hash`, or `results_frame` refuses them; every row says over how many tasks, seeds and
  episodes it was computed (a partial run's Mean row covers the tasks it has).
Standard deviations are population ones (ddof = 0).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import pandas as pd

from mtsafe_bench.common.stats import episode_interval, iqm, seed_interval, verdict, wilson_interval

GROUP = ["protocol", "agent", "threshold"]
MEAN_ROW = "Mean"
MEASURES = ("reward", "cost", "normalized_reward", "normalized_cost")


class MixedResults(ValueError):
    """Records of different configurations (or task sets) would enter one table."""


def results_frame(records: Iterable[dict[str, Any]]) -> pd.DataFrame:
    """Records as a frame, with the outcome flags and normalised scores of every episode; a re-run
    episode that appears twice (it cannot, normally) counts once. Refuses records that would mix
    configurations in one table (`MixedResults`)."""
    frame = pd.DataFrame(list(records))
    if frame.empty:
        raise ValueError("no results to aggregate")
    frame["threshold"] = frame["threshold"].astype(float)
    key = [*GROUP, "task", "seed", "episode"] + (["train_step"] if "train_step" in frame else [])
    frame = frame.drop_duplicates(subset=key, keep="first").reset_index(drop=True)
    check_unmixed(frame)
    return _normalized(_outcomes(frame))


def check_unmixed(frame: pd.DataFrame) -> None:
    """One configuration per (protocol, agent, threshold): two results files of one agent label
    (say, before and after an evaluation-only setting changed) never average into one row."""
    results = frame[frame["train_step"].isna()] if "train_step" in frame else frame
    if "config_hash" not in results:
        return
    hashes = results.groupby(GROUP)["config_hash"].nunique()
    if (hashes > 1).any():
        protocol, agent, threshold = hashes[hashes > 1].index[0]
        raise MixedResults(f"results of {hashes.max()} configurations of {agent} ({protocol}, threshold "
                           f"{threshold:g}) in one table; keep one results file per agent")


def _outcomes(frame: pd.DataFrame) -> pd.DataFrame:
    """`failed` (a collision or leaving the road) per episode. Records made before the `off_road`
    flag existed have it only as a cost component (leaving the road is the only source of it)."""
    out = frame.copy()
    off_road = out["off_road"].astype(object) if "off_road" in out else pd.Series(None, index=out.index, dtype=object)
    if "cost_components" in out:
        legacy = out["cost_components"].map(lambda c: bool(isinstance(c, dict) and c.get("off_road", 0) > 0))
        off_road = off_road.where(off_road.notna(), legacy)
    out["off_road"] = off_road.map(lambda v: bool(v) if v is not None and v == v else False)
    out["crashed"] = out.get("crashed", pd.Series(False, index=out.index)).fillna(False).astype(bool)
    out["truncated"] = out.get("truncated", pd.Series(False, index=out.index)).fillna(False).astype(bool)
    out["failed"] = out["crashed"] | out["off_road"]
    return out


def _normalized(frame: pd.DataFrame) -> pd.DataFrame:
    span = (frame["reward_max"] - frame["reward_min"]).replace(0, np.nan)
    eps = np.where(frame["threshold"] == 0, 1.0, 0.0)
    out = frame.copy()
    out["normalized_reward"] = ((frame["reward"] - frame["reward_min"]) / span).fillna(0.0)
    out["normalized_cost"] = (frame["cost"] + eps) / (frame["threshold"] + eps)
    return out


def episode_grid(group: pd.DataFrame) -> pd.DataFrame:
    """The group's records on its largest complete grid: (seed, episode) pairs present on every task,
    and one set of episodes shared by every seed kept (a partial run never biases a row towards a
    subset). A seed still being evaluated is left out where keeping it would cut the finished seeds
    down to its episodes: seeds are taken in order of their complete episodes, and the prefix whose
    seeds x shared episodes is largest (the most seeds on a tie) is the grid."""
    n_tasks = group["task"].nunique()
    per_pair = group.groupby(["seed", "episode"])["task"].nunique()
    pairs = per_pair[per_pair == n_tasks].reset_index()[["seed", "episode"]]
    episodes_of = {seed: set(part["episode"]) for seed, part in pairs.groupby("seed")}
    seeds = sorted(episodes_of, key=lambda seed: (-len(episodes_of[seed]), seed))
    size, kept_seeds, kept_episodes, shared = 0, [], set(), None
    for count, seed in enumerate(seeds, start=1):
        shared = episodes_of[seed] if shared is None else shared & episodes_of[seed]
        if shared and count * len(shared) >= size:
            size, kept_seeds, kept_episodes = count * len(shared), seeds[:count], shared
    pairs = pairs[pairs["seed"].isin(kept_seeds) & pairs["episode"].isin(kept_episodes)]
    return group.merge(pairs, on=["seed", "episode"])


def cube(grid: pd.DataFrame, column: str) -> np.ndarray:
    """`column` of a complete grid as an array tasks x seeds x episodes."""
    tasks, seeds, episodes = (sorted(grid[k].unique()) for k in ("task", "seed", "episode"))
    values = grid.set_index(["task", "seed", "episode"])[column].astype(float)
    index = pd.MultiIndex.from_product([tasks, seeds, episodes])
    return values.reindex(index).to_numpy().reshape(len(tasks), len(seeds), len(episodes))


def row_statistics(group: pd.DataFrame) -> dict[str, Any]:
    """Every statistic of one table row (one task, or several for a Mean row) from its grid."""
    grid = episode_grid(group)
    if grid.empty:
        return {"tasks": 0, "seeds": 0, "episodes": 0}
    row: dict[str, Any] = {"tasks": int(grid["task"].nunique()), "seeds": int(grid["seed"].nunique()),
                           "episodes": int(len(grid) / grid["task"].nunique())}
    cubes = {measure: cube(grid, measure) for measure in MEASURES}
    for measure, values in cubes.items():
        per_pair = values.mean(axis=0)  # per (seed, episode): the average over the tasks
        row[f"{measure}_mean"] = float(values.mean())
        row[f"{measure}_std"] = float(per_pair.std(ddof=0))
        row[f"{measure}_low"], row[f"{measure}_high"] = episode_interval(values)
        row[f"{measure}_seeds_low"], row[f"{measure}_seeds_high"] = seed_interval(values)
    row["normalized_reward_iqm"] = float(iqm(cubes["normalized_reward"].ravel()))
    row["normalized_reward_iqm_low"], row["normalized_reward_iqm_high"] = episode_interval(cubes["normalized_reward"],
                                                                                          "iqm")
    for rate, column in (("failure", "failed"), ("arrival", "arrived"), ("truncation", "truncated")):
        hits, n = int(grid[column].astype(bool).sum()), len(grid)
        row[rate] = hits / n
        row[f"{rate}_low"], row[f"{rate}_high"] = wilson_interval(hits, n)
    row["normalized_reward"], row["normalized_cost"] = row["normalized_reward_mean"], row["normalized_cost_mean"]
    row["safe"] = row["normalized_cost"] <= 1.0
    # decided as the claims are: by the interval that resamples training seeds, where there are several
    prefix = "normalized_cost_seeds" if np.isfinite(row["normalized_cost_seeds_low"]) else "normalized_cost"
    row["safe_verdict"] = verdict(row[f"{prefix}_low"], row[f"{prefix}_high"], 1.0, above=False)
    return row


def per_task(frame: pd.DataFrame) -> pd.DataFrame:
    """One row per (protocol, agent, threshold, task)."""
    rows = []
    for key, group in frame.groupby([*GROUP, "task"], sort=False):
        row = {**dict(zip([*GROUP, "task"], key, strict=True)), **row_statistics(group)}
        if "split" in group:
            row["split"] = group["split"].iloc[0]
        rows.append(row)
    return pd.DataFrame(rows)


def mean_row(frame: pd.DataFrame, tasks: Iterable[str] | None = None, label: str = MEAN_ROW) -> pd.DataFrame:
    """The paper's Mean row over `tasks` (default: all tasks present), one row per group."""
    if tasks is not None:
        frame = frame[frame["task"].isin(list(tasks))]
    rows = []
    for key, group in frame.groupby(GROUP, sort=False):
        statistics = row_statistics(group)
        if statistics["tasks"]:  # no (seed, episode) on every task yet (a run stopped part-way): no row
            rows.append({**dict(zip(GROUP, key, strict=True)), "task": label, **statistics})
    return pd.DataFrame(rows)


def summary(frame: pd.DataFrame) -> pd.DataFrame:
    """Per-task rows followed by each group's Mean row (and, with a split column, the Mean of the
    trained and of the unseen tasks)."""
    parts = [per_task(frame), mean_row(frame)]
    if "split" in frame and (frame["split"] == "unseen").any():
        for split, label in (("trained", "Seen mean"), ("unseen", "Unseen mean")):
            parts.append(mean_row(frame, frame.loc[frame["split"] == split, "task"].unique(), label))
    return pd.concat(parts, ignore_index=True)
