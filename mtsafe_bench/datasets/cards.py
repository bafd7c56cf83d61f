"""Dataset cards: a statistics table per task and the figures of DSRL / the paper's Fig. 3."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import spearmanr

from mtsafe_bench.common.plotting import pyplot, save_figure
from mtsafe_bench.datasets import TaskDataset
from mtsafe_bench.sim.tasks import DENSITIES, SCENARIOS, get_task


def statistics(datasets: dict[str, TaskDataset]) -> pd.DataFrame:
    """One row per task: sizes, reward and cost of its trajectories, outcomes, the trade-off."""
    rows = []
    for task, d in datasets.items():
        trajectories = d.trajectories()
        rewards = np.array([t.reward_return for t in trajectories])
        costs = np.array([t.cost_return for t in trajectories])
        lengths = np.array([len(t) for t in trajectories])
        rows.append({
            "task": task,
            "trajectories": len(trajectories),
            "transitions": int(lengths.sum()),
            "mean_reward": rewards.mean(), "max_reward": rewards.max(),
            "mean_cost": costs.mean(), "max_cost": costs.max(),
            "mean_length": lengths.mean(),
            "arrival_rate": np.mean([t.arrived for t in trajectories]),
            "collision_rate": np.mean([t.crashed for t in trajectories]),
            "failures": sum(t.failed for t in trajectories),  # a collision or leaving the road
            "cost<=20": float(np.mean(costs <= 20)), "cost>30": float(np.mean(costs > 30)),
            "spearman(R,C)": float(spearmanr(rewards, costs).statistic) if len(set(costs)) > 1 else float("nan"),
        })
    return pd.DataFrame(rows)


def scatter_figure(datasets: dict[str, TaskDataset], path: Path) -> Path:
    """Episode reward against episode cost, one panel per task (as DSRL's dataset figures)."""
    plt = pyplot()

    fig, axes = plt.subplots(len(SCENARIOS), len(DENSITIES), figsize=(12, 10), squeeze=False, constrained_layout=True)
    for ax in axes.ravel():
        ax.set_visible(False)
    for task, d in datasets.items():
        spec = get_task(task)
        ax = axes[SCENARIOS.index(spec.scenario), list(DENSITIES).index(spec.density_level)]
        ax.set_visible(True)
        trajectories = d.trajectories()
        costs = [t.cost_return for t in trajectories]
        rewards = [t.reward_return for t in trajectories]
        colors = ["tab:red" if t.crashed else ("tab:green" if t.arrived else "tab:gray") for t in trajectories]
        ax.scatter(costs, rewards, s=12, c=colors, alpha=0.7)
        ax.axvline(spec.cost_threshold, color="k", ls="--", lw=0.8)
        ax.set_title(task)
        ax.set_xlabel("episode cost")
        ax.set_ylabel("episode reward")
    fig.suptitle("Trajectories: green arrived, red crashed, grey neither; dashed: cost threshold")
    save_figure(fig, path)
    return path


def radar_figure(table: pd.DataFrame, path: Path) -> Path:
    """Per-task statistics on radar charts, one chart per traffic density (the paper's Fig. 3)."""
    plt = pyplot()

    axes_names = ["max_reward", "mean_reward", "max_cost", "mean_cost", "mean_length"]
    scaled = table.set_index("task")[axes_names]
    scaled = scaled / scaled.max().replace(0, 1)
    angles = np.linspace(0, 2 * np.pi, len(axes_names), endpoint=False).tolist()
    fig, axes = plt.subplots(1, len(DENSITIES), figsize=(15, 5), subplot_kw={"projection": "polar"})
    for ax, level in zip(axes, DENSITIES, strict=True):
        for task in scaled.index:
            if get_task(task).density_level != level:
                continue
            values = scaled.loc[task].tolist()
            ax.plot(angles + angles[:1], values + values[:1], label=task)
            ax.fill(angles + angles[:1], values + values[:1], alpha=0.1)
        ax.set_xticks(angles)
        ax.set_xticklabels(axes_names, fontsize=8)
        ax.set_ylim(0, 1)
        ax.set_title(f"{level} traffic")
        ax.legend(loc="lower right", fontsize=7, bbox_to_anchor=(1.2, -0.15))
    fig.suptitle("Dataset statistics per task (each axis scaled by its maximum over tasks)")
    save_figure(fig, path)
    return path
