"""The evaluation protocols of the paper, as data, and the run presets that scale them.

A protocol says what an agent trains on and how it is evaluated; a run preset says how big the
run is (dataset preset, agent preset, seeds x episodes). `paper` runs the protocols as the paper
defines them; the smaller presets keep the same structure at a size this machine can afford.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

from mtsafe_bench.sim.tasks import DEFAULT_COST_THRESHOLD, PAPER_COST_THRESHOLDS, SPLITS, get_task


@dataclass(frozen=True)
class Protocol:
    name: str
    description: str
    train_split: str  # the tasks whose datasets the agent trains on
    eval_split: str  # the tasks it is evaluated on
    thresholds: tuple[float, ...]  # evaluated without retraining; training uses `train_threshold`
    seeds: int = 3  # training seeds
    episodes: int = 10  # evaluation episodes per (task, threshold, seed)
    fewshot_k: int | None = None  # tasks outside the training split get only k expert prompts
    train_threshold: float = DEFAULT_COST_THRESHOLD
    paper_table: str = ""
    only: tuple[str, ...] | None = None  # restrict training and evaluation to these tasks

    @property
    def train_tasks(self) -> tuple[str, ...]:
        return tuple(t for t in SPLITS[self.train_split] if self.only is None or t in self.only)

    @property
    def eval_tasks(self) -> tuple[str, ...]:
        return tuple(t for t in SPLITS[self.eval_split] if self.only is None or t in self.only)

    def restricted(self, tasks: Sequence[str]) -> Protocol:
        """The same protocol on a subset of the tasks (a quicker check; its models and results are
        kept apart from the full protocol's)."""
        names = tuple(get_task(t).name for t in tasks)
        if not any(t in names for t in SPLITS[self.train_split]):
            raise ValueError(f"protocol {self.name!r} trains on {self.train_split} tasks; none of {list(names)} is one")
        return replace(self, only=names)

    def is_fewshot(self, task: str) -> bool:
        return self.fewshot_k is not None and task not in self.train_tasks


PROTOCOLS: dict[str, Protocol] = {p.name: p for p in (
    Protocol("standard", "train on all nine tasks, evaluate each at threshold 25", "all", "all",
             (DEFAULT_COST_THRESHOLD,), paper_table="Tables I-II"),
    Protocol("thresholds", "the standard models evaluated at thresholds 30, 25, 20, 0 without retraining",
             "all", "all", PAPER_COST_THRESHOLDS, paper_table="Table III"),
    Protocol("fewshot", "train on the six seen tasks; evaluate all nine, the unseen ones from 5 expert prompts",
             "seen", "all", (DEFAULT_COST_THRESHOLD,), fewshot_k=5, paper_table="Table IV"),
)}


@dataclass(frozen=True)
class RunPreset:
    name: str
    dataset: str  # dataset preset (mtsafe_bench.datasets.PRESETS)
    agent: str  # agent preset (each agent's PRESETS)
    seeds: int | None = None  # None: the protocol's
    episodes: int | None = None
    max_steps: int | None = None  # cap on evaluation episodes (None: the task's horizon)
    curve_episodes: int = 2  # episodes per task at each snapshot, for model selection (`--select`)
    curve_points: int = 6  # at most this many snapshots evaluated (evenly spaced, the final one included)
    tuning_episodes: int = 1  # with tuning (`--tune`): episodes per task for each candidate setting


RUN_PRESETS: dict[str, RunPreset] = {p.name: p for p in (
    RunPreset("tiny", dataset="tiny", agent="tiny", seeds=1, episodes=2, max_steps=40, curve_episodes=1),
    RunPreset("smoke", dataset="tiny", agent="tiny", seeds=1, episodes=1, max_steps=30, curve_episodes=1,
              curve_points=3),
    RunPreset("quick", dataset="quick", agent="quick", seeds=1, episodes=2),
    # the `cpu` datasets (300 trajectories per task: 6 cannot teach a cost condition); 3 episodes per task
    # and seed (the protocols' 10 at `paper`) and 3 one-episode points per training curve keep
    # `mtsafe-bench run --preset cpu` short; `reproduce --preset cpu` evaluates the paper's 10 per task
    # (repro.jobs.EVALUATION_EPISODES), 9-11 h of 2 cores at the published run's job times (docs/performance.md)
    RunPreset("cpu", dataset="cpu", agent="cpu", episodes=3, curve_episodes=1, curve_points=3),
    RunPreset("paper", dataset="full", agent="paper"),
)}


def get_protocol(name: str) -> Protocol:
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}; valid: {', '.join(PROTOCOLS)}")
    return PROTOCOLS[name]


def get_run_preset(name: str) -> RunPreset:
    if name not in RUN_PRESETS:
        raise ValueError(f"unknown run preset {name!r}; valid: {', '.join(RUN_PRESETS)}")
    return RUN_PRESETS[name]
