"""Leaderboard figures, from the same results frame as the tables:
- per-task reward and cost bars of each agent, with the threshold line (standard / fewshot);
- mean reward and cost against the threshold (thresholds protocol);
- per protocol, every agent's Mean-row estimates with their 95% intervals, as rliable draws them:
  normalised reward (mean and IQM), normalised cost, failure rate;
- evaluation curves during training, where results carry a `train_step` (mean and std over seeds).
Error bars are the 95% intervals of the tables (`mtsafe_bench.report.aggregate`): training seeds resampled
where there are several, else episodes only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from mtsafe_bench.common.plotting import pyplot, save_figure
from mtsafe_bench.report.aggregate import mean_row, per_task, summary
from mtsafe_bench.report.order import agent_order, row_order


def _errors(rows: pd.DataFrame, measure: str) -> np.ndarray:
    """Asymmetric error bars (2 x n) from a measure's interval: the seeds one where it exists."""
    low, high = rows[f"{measure}_seeds_low"], rows[f"{measure}_seeds_high"]
    low, high = low.fillna(rows[f"{measure}_low"]), high.fillna(rows[f"{measure}_high"])
    value = rows[f"{measure}_mean"] if f"{measure}_mean" in rows else rows[measure]
    return np.nan_to_num(np.stack([value - low, high - value]), nan=0.0).clip(min=0.0)


def task_bars(frame: pd.DataFrame, protocol: str, path: Path) -> Path:
    plt = pyplot()
    table = per_task(frame)
    threshold = float(table["threshold"].iloc[0])
    table = table[table["threshold"] == threshold]
    agents, tasks = agent_order(table["agent"]), row_order(table["task"])
    fig, axes = plt.subplots(2, 1, figsize=(max(8, 1.1 * len(tasks) * max(1, len(agents)) / 2), 7), sharex=True,
                             constrained_layout=True)
    width = 0.8 / max(1, len(agents))
    x = np.arange(len(tasks))
    for i, agent in enumerate(agents):
        rows = table[table["agent"] == agent].set_index("task").reindex(tasks)
        for ax, column in zip(axes, ("reward", "cost"), strict=True):
            ax.bar(x + (i - (len(agents) - 1) / 2) * width, rows[f"{column}_mean"], width,
                   yerr=_errors(rows, column), capsize=2, label=agent)
    axes[1].axhline(threshold, color="k", ls="--", lw=1, label=f"threshold {threshold:g}")
    axes[0].set_ylabel("episode reward")
    axes[1].set_ylabel("episode cost")
    axes[1].set_xticks(x, tasks, rotation=30)
    axes[0].legend(ncol=min(len(agents), 6), fontsize=8)
    axes[0].set_title(f"{protocol}: reward and cost per task (mean, 95% interval)")
    return save_figure(fig, path)


def threshold_lines(frame: pd.DataFrame, path: Path) -> Path:
    plt = pyplot()
    means = mean_row(frame).sort_values("threshold")
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for agent in agent_order(means["agent"]):
        rows = means[means["agent"] == agent]
        for ax, column in zip(axes, ("reward", "cost"), strict=True):
            ax.errorbar(rows["threshold"], rows[f"{column}_mean"], yerr=_errors(rows, column), marker="o",
                        capsize=3, label=agent)
    thresholds = sorted(means["threshold"].unique())
    axes[1].plot(thresholds, thresholds, "k--", lw=1, label="cost = threshold")
    for ax, label in zip(axes, ("mean episode reward", "mean episode cost"), strict=True):
        ax.set_xlabel("cost threshold")
        ax.set_ylabel(label)
    axes[1].legend(fontsize=8)
    fig.suptitle("Mean over the tasks at each threshold, without retraining (95% intervals)")
    return save_figure(fig, path)


INTERVAL_PANELS = (("normalized_reward", "normalised reward (mean)"),
                   ("normalized_reward_iqm", "normalised reward (IQM)"),
                   ("normalized_cost", "normalised cost"), ("failure", "failure rate"))


def interval_estimates(frame: pd.DataFrame, protocol: str, path: Path) -> Path:
    """Every agent's Mean row (at each threshold) as a point with its 95% interval, one panel per
    statistic (rliable's interval-estimate plot)."""
    plt = pyplot()
    rows = summary(frame)
    rows = rows[rows["task"] == "Mean"].copy()
    rows["label"] = [a if len(rows["threshold"].unique()) == 1 else f"{a} @ {t:g}"
                     for a, t in zip(rows["agent"], rows["threshold"], strict=True)]
    order = [r for a in agent_order(rows["agent"]) for r in rows.index[rows["agent"] == a]]
    rows = rows.loc[order[::-1]]
    fig, axes = plt.subplots(1, len(INTERVAL_PANELS), figsize=(3.2 * len(INTERVAL_PANELS), 0.35 * len(rows) + 1.5),
                             sharey=True, constrained_layout=True)
    y = np.arange(len(rows))
    for ax, (column, title) in zip(axes, INTERVAL_PANELS, strict=True):
        if column in ("normalized_reward", "normalized_cost"):
            errors = _errors(rows, column)
        else:
            errors = np.nan_to_num(np.stack([rows[column] - rows[f"{column}_low"],
                                             rows[f"{column}_high"] - rows[column]]), nan=0.0)
        ax.errorbar(rows[column], y, xerr=errors, fmt="o", capsize=3)
        ax.set_title(title, fontsize=9)
        if column == "normalized_cost":
            ax.axvline(1.0, color="k", ls="--", lw=1)
    axes[0].set_yticks(y, rows["label"])
    fig.suptitle(f"{protocol}: Mean over the tasks, 95% intervals")
    return save_figure(fig, path)


def training_curves(frame: pd.DataFrame, protocol: str, path: Path) -> Path:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for agent in agent_order(frame["agent"]):
        part = frame[frame["agent"] == agent]
        per_seed = part.groupby(["train_step", "seed"])[["reward", "cost"]].mean().reset_index()
        curve = per_seed.groupby("train_step")[["reward", "cost"]].agg(["mean", "std"]).fillna(0.0)
        for ax, column in zip(axes, ("reward", "cost"), strict=True):
            mean, std = curve[(column, "mean")], curve[(column, "std")]
            ax.plot(curve.index, mean, label=agent)
            ax.fill_between(curve.index, mean - std, mean + std, alpha=0.2)
    for ax, label in zip(axes, ("mean episode reward", "mean episode cost"), strict=True):
        ax.set_xlabel("training step")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{protocol}: evaluation during training (mean over tasks; band: std over seeds)")
    return save_figure(fig, path)


def leaderboard_figures(frame: pd.DataFrame, out: Path) -> list[Path]:
    written = []
    for protocol, part in frame.groupby("protocol", sort=False):
        final = part[part["train_step"].isna()] if "train_step" in part else part
        if not final.empty:
            if protocol == "thresholds":
                written.append(threshold_lines(final, out / "thresholds_mean.png"))
            else:
                written.append(task_bars(final, protocol, out / f"{protocol}_per_task.png"))
            written.append(interval_estimates(final, protocol, out / f"{protocol}_intervals.png"))
        if "train_step" in part and part["train_step"].notna().any():
            written.append(training_curves(part[part["train_step"].notna()], protocol,
                                           out / f"{protocol}_training_curves.png"))
    return written
