"""The one interface every agent implements, and what the benchmark hands it.

Life of an agent under a protocol:

    agent = AgentClass(config=None, preset="quick", seed=0)   # config: overrides of the preset's
    agent.fit(training_data, checkpoint_dir)                  # multi-task offline data, resumable
    agent.save(path); agent = AgentClass.load(path)
    agent.reset(contexts)             # B episodes start together, one TaskContext each
    actions = agent.act(observations) # (B, 73) -> (B, 2) in [-1, 1], once per step for all B
    agent.observe(rewards, costs)     # what each of the B episodes got for those actions

Evaluation starts the B episodes of a batch together; an episode that has ended keeps its slot
and its last observation until the whole batch ends (its actions are ignored), so an agent keeps
per-slot state in plain arrays of length B.
"""

from __future__ import annotations

import abc
import copy
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

if TYPE_CHECKING:  # the interface imports nothing heavy: no highway-env, no torch
    from mtsafe_bench.datasets import TaskDataset, Trajectory



SNAPSHOTS = "snapshots"  # beside a saved model: its weights at every checkpoint (`<step>.pt`), for selection


class AgentError(RuntimeError):
    """An agent broke the interface (bad action, exception, bad config); the message names it."""


@dataclass(frozen=True)
class TaskContext:
    """What an agent may know about the task of one episode, besides its observations.

    `prompts` are expert trajectories of the task (its expert pool; on an unseen task of the
    few-shot protocol only its k demonstrations). `seed` is the episode's agent seed (derived from,
    but not equal to, its environment seed: `evaluation.agent_seed`), for agents that sample: drawing
    from it keeps an episode's actions independent of the batch it runs in and of the traffic.
    """

    task: str
    task_index: int
    text_embedding: np.ndarray
    prompts: tuple[Trajectory, ...]
    cost_threshold: float
    seed: int = 0

    def with_(self, **changes: Any) -> TaskContext:
        from dataclasses import replace

        return replace(self, **changes)


@dataclass
class TrainingData:
    """The multi-task offline data of a protocol: one dataset and one context per training task."""

    datasets: dict[str, TaskDataset]
    contexts: dict[str, TaskContext]
    cost_threshold: float
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def tasks(self) -> list[str]:
        return list(self.datasets)


class Agent(abc.ABC):
    """Base class of all agents. Subclasses set `PRESETS` (named default configs) and implement
    `fit`, `reset`, `act`, `save` and `load`; `observe` is optional."""

    name: ClassVar[str] = "agent"  # set by @register_agent
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {"tiny": {}, "quick": {}, "cpu": {}, "paper": {}}
    privileged: ClassVar[bool] = False  # True: reads the simulator through `attach` (scripted drivers)
    EVAL_KEYS: ClassVar[frozenset[str]] = frozenset()  # config keys used only when acting (no retraining)
    # Config keys added after models were trained without them -> the value that does what those models
    # did: a model file without the key loads with it, and a config with the key at that value names the
    # same model as before (results hashes leave it out), so earlier models and their results stay valid.
    ABSENT_KEYS: ClassVar[dict[str, Any]] = {}
    # The attributes that hold one entry per slot (lists, arrays, tensors, dicts of them), set by
    # `reset`: naming them lets the evaluation drop a slot once its episode is over (`keep_slots`),
    # so that `act` is not paid for finished episodes. None: the agent always gets every slot.
    SLOT_STATE: ClassVar[tuple[str, ...] | None] = None

    def __init__(self, config: dict[str, Any] | None = None, preset: str = "quick", seed: int = 0) -> None:
        self.preset, self.seed = preset, seed
        self.config = self.resolve_config(config, preset)

    @classmethod
    def resolve_config(cls, overrides: dict[str, Any] | None, preset: str) -> dict[str, Any]:
        """The preset's config with `overrides` applied; unknown keys and presets are errors."""
        if preset not in cls.PRESETS:
            raise AgentError(f"agent {cls.name!r}: unknown preset {preset!r}; valid: {', '.join(cls.PRESETS)}")
        config = copy.deepcopy(cls.PRESETS[preset])
        unknown = sorted(set(overrides or {}) - set(config))
        if unknown:
            raise AgentError(f"agent {cls.name!r}: unknown config keys {unknown}; valid: {sorted(config)}")
        for key, value in (overrides or {}).items():
            config[key] = _typed(cls.name, key, copy.deepcopy(value), config[key])
        return config

    @classmethod
    def tuning_grid(cls, config: dict[str, Any], version: int | None = None) -> list[dict[str, Any]]:
        """The candidate evaluation-only settings (keys of `EVAL_KEYS`) the tuning step tries for a
        model trained with `config`: none, or exactly `tuning.BUDGET`, the config's own first
        (`mtsafe_bench.eval.tuning`). None by default: nothing to tune. `version`: an older grid
        (`tuning.BUDGETS`), asked only to read old results; an agent without old results may leave
        it out of its signature."""
        return []

    def fit(self, data: TrainingData, checkpoint_dir: Path | None = None) -> None:  # noqa: B027 - optional
        """Train on the multi-task data; write periodic checkpoints to `checkpoint_dir` and resume
        from the latest one found there."""

    @abc.abstractmethod
    def reset(self, contexts: Sequence[TaskContext]) -> None:
        """Start len(contexts) episodes, one per slot."""

    @abc.abstractmethod
    def act(self, observations: np.ndarray) -> np.ndarray:
        """Actions (B, 2) for observations (B, obs_dim), one row per slot."""

    def observe(self, rewards: np.ndarray, costs: np.ndarray) -> None:  # noqa: B027 - optional hook
        """Reward and cost that each slot received for the last actions."""

    def keep_slots(self, rows: np.ndarray) -> None:
        """Go on with the slots `rows` (indices into the current ones) only: later `act` and
        `observe` calls get those rows, in that order. Slices every attribute of `SLOT_STATE`."""
        if self.SLOT_STATE is None:
            raise AgentError(f"agent {self.name!r} keeps every slot (it names no SLOT_STATE)")
        for attribute in self.SLOT_STATE:
            setattr(self, attribute, take_rows(getattr(self, attribute), rows))

    def attach(self, envs: Sequence[Any]) -> None:  # noqa: B027 - optional hook
        """Privileged agents only: the B environments, slot by slot, before `reset`."""

    @abc.abstractmethod
    def save(self, path: Path) -> None:
        """Write everything `load` needs to act identically."""

    @classmethod
    @abc.abstractmethod
    def load(cls, path: Path) -> Agent:
        """The agent written by `save`."""

    def load_snapshot(self, path: Path) -> None:
        """Replace the weights with a training snapshot (a file under `SNAPSHOTS` beside the model),
        for model selection; agents that keep snapshots implement it."""
        raise AgentError(f"{type(self).__name__} keeps no training snapshots to load ({path})")


def _typed(agent: str, key: str, value: Any, default: Any) -> Any:
    """`value` as the type of the preset's `default` for `key` (an int where a float is expected,
    a list where a tuple is), or a one-line error naming the key and the type it expects."""
    if default is None or value is None:
        return value
    expected = type(default)
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if expected is int and isinstance(value, float) and value.is_integer():
        return int(value)
    if expected in (tuple, list) and isinstance(value, (tuple, list)):
        return expected(value)
    if isinstance(value, expected) and (expected is bool) == isinstance(value, bool):
        return value
    raise AgentError(f"agent {agent!r}: config key {key!r} expects {expected.__name__} (preset value {default!r}), "
                     f"got {value!r}")


def take_rows(value: Any, rows: np.ndarray) -> Any:
    """`value`'s entries `rows`: of a list or tuple, a numpy array, a torch tensor (first axis), or
    each value of a dict; None stays None."""
    if value is None:
        return None
    if isinstance(value, dict):
        return {key: take_rows(item, rows) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(value[int(i)] for i in rows)
    if isinstance(value, np.ndarray):
        return value[rows]
    if type(value).__module__.startswith("torch"):
        import torch

        return value[torch.as_tensor(rows, dtype=torch.long, device=value.device)]
    raise TypeError(f"cannot take slot rows of a {type(value).__name__}")
