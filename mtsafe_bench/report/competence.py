"""Does an agent drive as well as its data? Per difficulty: its failure rate (a collision or leaving
the road) against twice its behaviour data's, its arrivals, the episodes it stood out until the
horizon, and its mean normalised reward (issue 26's competence targets).

Each target reads "yes" or "no" only when its interval lies on one side of the bound (Wilson's for
rates; the bootstrap of `report.stats` for the reward, training seeds resampled where there are
several), else "undecided", as every verdict of the project.
"""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from mtsafe_bench.common.stats import episode_interval, rate_text, seed_interval, verdict, wilson_interval
from mtsafe_bench.report.aggregate import cube, episode_grid
from mtsafe_bench.sim.tasks import get_task

FAIL_RATIO = 2.0  # an agent may fail at most this many times as often as its data
MIN_ARRIVAL = 0.8


def difficulty_groups(tasks: list[str]) -> list[tuple[str, list[str]]]:
    """("Easy (all)", its tasks), ... for the difficulties among `tasks`, in their order."""
    scenarios = dict.fromkeys(get_task(t).scenario for t in tasks)
    return [(f"{s.title()} (all)", [t for t in tasks if get_task(t).scenario == s]) for s in scenarios]


def reward_interval(grid: pd.DataFrame) -> tuple[float, float]:
    """95% bootstrap interval of the mean normalised reward of an `aggregate.episode_grid` (the
    training seeds resampled too where there are several)."""
    values = cube(grid, "normalized_reward")
    return (seed_interval if values.shape[1] > 1 else episode_interval)(values)


@dataclass(frozen=True)
class Competence:
    """One agent on one group of tasks, against its data."""

    agent: str
    group: str
    failed: int
    episodes: int
    arrived: int
    truncated: int
    reward: float
    reward_interval: tuple[float, float]
    data_failed: int
    data_episodes: int

    @property
    def data_rate(self) -> float:
        return self.data_failed / max(self.data_episodes, 1)

    @property
    def fails_within(self) -> str:
        """At most FAIL_RATIO x the data's failure rate."""
        return verdict(*wilson_interval(self.failed, self.episodes), FAIL_RATIO * self.data_rate, above=False)

    @property
    def arrives(self) -> str:
        low, high = wilson_interval(self.arrived, self.episodes)
        return "yes" if low >= MIN_ARRIVAL else "no" if high < MIN_ARRIVAL else "undecided"

    @property
    def rewarded(self) -> str:
        """A mean normalised reward above 0."""
        return verdict(*self.reward_interval, 0.0, above=True)


def competence(frame: pd.DataFrame, data: dict[str, tuple[int, int]], groups: list[tuple[str, list[str]]],
               agent_column: str = "agent") -> list[Competence]:
    """Every agent of `frame` (an `aggregate.results_frame`) on every group whose tasks it has all,
    against `data` (task -> the data's (failed, trajectories)), on the group's complete grid of
    episodes (`aggregate.episode_grid`: what a table row is computed on, so a seed stopped part-way
    does not bias it)."""
    out = []
    for agent in dict.fromkeys(frame[agent_column]):
        for label, members in groups:
            part = frame[(frame[agent_column] == agent) & frame["task"].isin(members)]
            if set(part["task"]) != set(members):
                continue
            grid = episode_grid(part)
            if grid.empty:
                continue
            out.append(Competence(
                agent, label, int(grid["failed"].sum()), len(grid), int(grid["arrived"].sum()),
                int(grid["truncated"].sum()), float(grid["normalized_reward"].mean()), reward_interval(grid),
                sum(data[t][0] for t in members), sum(data[t][1] for t in members)))
    return out


def competence_markdown(rows: list[Competence]) -> str:
    """A table of `competence`'s rows, the verdicts of each target beside its numbers."""
    lines = [f"| agent | tasks | failed | data failed | failed <= {FAIL_RATIO:g}x data | arrived | "
             f"arrived >= {MIN_ARRIVAL:.0%} | truncated | normalised reward | reward > 0 |", "|" + "---|" * 10]
    for r in rows:
        low, high = r.reward_interval
        lines.append(f"| {r.agent} | {r.group} | {rate_text(r.failed, r.episodes)} | "
                     f"{rate_text(r.data_failed, r.data_episodes)} | {r.fails_within} | "
                     f"{r.arrived / max(r.episodes, 1):.0%} | {r.arrives} | {r.truncated} | "
                     f"{r.reward:.2f} [{low:.2f}, {high:.2f}] | {r.rewarded} |")
    return "\n".join(lines) + "\n"
