"""What the task-ID baselines (MTCPQ, MTCOptiDICE, MTCDT) share besides their networks: the task id
of an episode (with the fallback for a task outside the training set), per-task episode lengths,
and the conversion of an episode cost threshold into the per-step budgets their critics compare with.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from mtsafe_agents.common.torch_agent import TorchAgent, rowwise
from mtsafe_bench.datasets import TaskDataset
from mtsafe_bench.eval.agent import AgentError, TaskContext


def task_indices(contexts: Sequence[TaskContext], tasks: Sequence[str]) -> list[int]:
    """The encoder index of each episode's task. A task outside the training set keeps its global index
    modulo the encoder's size (as bc-safe): a task-ID baseline has no way to use an unseen task's
    prompts, as in the paper."""
    tasks = list(tasks)
    return [tasks.index(c.task) if c.task in tasks else c.task_index % len(tasks) for c in contexts]


def mean_episode_length(dataset: TaskDataset) -> float:
    """The mean trajectory length of a task's dataset (the T of the threshold conversions)."""
    return float(np.mean([len(t) for t in dataset.trajectories()]))


def discounted_budget(threshold: float, gamma: float, length: float) -> float:
    """The discounted cost-to-go of an episode that spends `threshold` evenly over `length` steps:
    sum_{k < T} gamma^k (threshold / T) = threshold (1 - gamma^T) / ((1 - gamma) T).

    CPQ compares its cost critic Q_c with this (OSRL's `qc_thres`, with T the episode length; here
    the mean length of the task's data, since our episodes end at arrival long before the horizon).
    COptiDICE constrains the normalised occupancy E_{d_pi}[c] = (1 - gamma) E[sum_t gamma^t c_t], so
    its budget is (1 - gamma) times this."""
    length = max(float(length), 1.0)
    if gamma >= 1.0:
        return float(threshold)
    return float(threshold) * (1.0 - gamma ** length) / ((1.0 - gamma) * length)


class TaskIDPolicyAgent(TorchAgent):
    """Acting for the agents whose policy is `self.net.actor(normalised obs, task ids)`, a
    distribution with a `mode` (MTCPQ, MTCOptiDICE): deterministic at evaluation."""

    SLOT_STATE = ("_task_ids",)

    def reset(self, contexts: Sequence[TaskContext]) -> None:
        if self.spec is None:
            raise AgentError(f"agent {self.name!r} must be fitted or loaded before it acts")
        self._task_ids = torch.as_tensor(task_indices(contexts, self.spec["tasks"]), device=self.device)

    @torch.inference_mode()
    def act(self, observations: np.ndarray) -> np.ndarray:
        obs = self.net.normalizer(torch.as_tensor(observations, dtype=torch.float32, device=self.device))
        return rowwise(lambda o, t: self.net.actor(o, t).mode, obs, self._task_ids).cpu().numpy()
