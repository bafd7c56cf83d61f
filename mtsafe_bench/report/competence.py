"""Does an agent drive as well as its data? Per difficulty: its failure rate (a collision or leaving
the road) against twice its behaviour data's, its arrivals, the episodes it stood out until the
horizon, and its mean normalised reward (issue 26's competence targets).

Each target reads "yes" or "no" only when its interval lies on one side of the bound (Wilson's for
rates; the bootstrap of `report.stats` for the reward, training seeds resampled where there are
several), else "undecided", as every verdict of the project.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from mtsafe_bench.report.stats import episode_interval, rate_text, seed_interval, wilson_interval
from mtsafe_bench.sim.tasks import get_task

FAIL_RATIO = 2.0  # an agent may fail at most this many times as often as its data
MIN_ARRIVAL = 0.8


def difficulty_groups(tasks: list[str]) -> list[tuple[str, list[str]]]:
    """("Easy (all)", its tasks), ... for the difficulties among `tasks`, in their order."""
    scenarios = dict.fromkeys(get_task(t).scenario for t in tasks)
    return [(f"{s.title()} (all)", [t for t in tasks if get_task(t).scenario == s]) for s in scenarios]


def episode_frame(records: list[dict]) -> pd.DataFrame:
    """Result records with `failed` and the DSRL-normalised reward `normalised` added."""
    frame = pd.DataFrame(records)
    frame["failed"] = frame["crashed"] | frame["off_road"]
    frame["normalised"] = (frame["reward"] - frame["reward_min"]) / (frame["reward_max"] - frame["reward_min"])
    return frame


def reward_interval(part: pd.DataFrame, tasks: list[str]) -> tuple[float, float]:
    """95% bootstrap interval of the mean normalised reward over `tasks` (tasks x seeds x episodes;
    the seeds resampled too where there are several)."""
    seeds = sorted(part["seed"].unique())
    cube = np.array([[part[(part["task"] == t) & (part["seed"] == s)].sort_values("episode")["normalised"]
                      for s in seeds] for t in tasks])
    return (seed_interval if len(seeds) > 1 else episode_interval)(cube)


def _side(low: float, high: float, bound: float, above: bool) -> str:
    """"yes" when the interval lies on the wanted side of `bound` (above it, or at most it), "no" when
    it lies on the other, else "undecided"."""
    if above:
        return "yes" if low > bound else "no" if high <= bound else "undecided"
    return "yes" if high <= bound else "no" if low > bound else "undecided"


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
        return _side(*wilson_interval(self.failed, self.episodes), FAIL_RATIO * self.data_rate, above=False)

    @property
    def arrives(self) -> str:
        low, high = wilson_interval(self.arrived, self.episodes)
        return "yes" if low >= MIN_ARRIVAL else "no" if high < MIN_ARRIVAL else "undecided"

    @property
    def rewarded(self) -> str:
        """A mean normalised reward above 0."""
        return _side(*self.reward_interval, 0.0, above=True)


def complete_seeds(part: pd.DataFrame, tasks: list[str]) -> pd.DataFrame:
    """The rows of the training seeds that have as many episodes on every one of `tasks` as the most
    complete seed (a run stopped part-way leaves a seed with some tasks evaluated)."""
    counts = part.groupby(["seed", "task"]).size().unstack("task").reindex(columns=tasks)
    full = counts.index[(counts == counts.max().max()).all(axis=1)] if len(counts) else []
    return part[part["seed"].isin(full)]


def competence(frame: pd.DataFrame, data: dict[str, tuple[int, int]], groups: list[tuple[str, list[str]]],
               agent_column: str = "agent") -> list[Competence]:
    """Every agent of `frame` (an `episode_frame`) on every group, against `data` (task -> the data's
    (failed, trajectories)), over the seeds complete on the group (`complete_seeds`)."""
    out = []
    for agent in dict.fromkeys(frame[agent_column]):
        for label, members in groups:
            part = complete_seeds(frame[(frame[agent_column] == agent) & frame["task"].isin(members)], members)
            if part.empty:
                continue
            out.append(Competence(
                agent, label, int(part["failed"].sum()), len(part), int(part["arrived"].sum()),
                int(part["truncated"].sum()), float(part["normalised"].mean()), reward_interval(part, members),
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
