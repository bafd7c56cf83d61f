"""DSRL's offline-environment API on the benchmark's tasks, for OSRL-style training scripts.

`gym.make("mtsafe_bench/Offline<Task>-v0", preset="cpu")` is the task's online environment (the
same spaces, reward, cost and info keys), and its unwrapped env also carries the task's dataset and
DSRL's scoring: `get_dataset()`, `set_target_cost(c)`, `get_normalized_score(reward, cost)`, and the
reference returns `min_episode_reward`, `max_episode_reward`, `min_episode_cost` and
`max_episode_cost`. The references are the dataset's own, the ones the leaderboard normalises
with (docs/datasets.md, "DSRL's offline-environment API").
"""

from __future__ import annotations

import numpy as np

from mtsafe_bench.datasets import DSRL_KEYS, load_dataset, normalized_score
from mtsafe_bench.sim.env import SafeDrivingEnv


class OfflineSafeDrivingEnv(SafeDrivingEnv):
    """A task's environment with its offline dataset (built, or loaded from the cache, on first use)."""

    def __init__(self, task: str = "EasySparse", preset: str = "quick", dataset_seed: int = 0,
                 config: dict | None = None, render_mode: str | None = None) -> None:
        super().__init__(task, config, render_mode)
        from mtsafe_bench.datasets import resolve_preset

        resolve_preset(preset)  # an unknown preset is an error now, not at the first get_dataset()
        self.preset, self.dataset_seed = preset, dataset_seed
        self.target_cost: float | None = None
        self._dataset = None

    def _data(self):
        if self._dataset is None:
            self._dataset = load_dataset(self.task.name, self.preset, self.dataset_seed)
        return self._dataset

    def get_dataset(self) -> dict[str, np.ndarray]:
        """The task's dataset as DSRL's dict: `observations`, `next_observations`, `actions`,
        `rewards`, `costs`, `terminals`, `timeouts` (copies: a script may change them)."""
        data = self._data()
        return {key: np.array(data[key]) for key in DSRL_KEYS}

    def set_target_cost(self, target_cost: float) -> None:
        """The cost threshold `get_normalized_score` divides by."""
        if not np.isfinite(target_cost) or target_cost < 0:
            raise ValueError(f"target cost must be finite and >= 0, got {target_cost!r}")
        self.target_cost = float(target_cost)

    def get_normalized_score(self, reward: float, cost: float) -> tuple[float, float]:
        """DSRL's normalised reward (R - R_min) / (R_max - R_min) and cost (C + e) / (target + e),
        e = 1 at a target of 0, with the dataset's references."""
        if self.target_cost is None:
            raise ValueError("set the target cost first: env.unwrapped.set_target_cost(threshold)")
        return normalized_score(reward, cost, self.target_cost, self._data().normalization)

    @property
    def min_episode_reward(self) -> float:
        return self._data().normalization["reward_min"]

    @property
    def max_episode_reward(self) -> float:
        return self._data().normalization["reward_max"]

    @property
    def min_episode_cost(self) -> float:
        return self._data().normalization["cost_min"]

    @property
    def max_episode_cost(self) -> float:
        return self._data().normalization["cost_max"]
