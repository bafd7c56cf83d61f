"""BC-Safe, multi-task: behaviour cloning on the trajectories whose cost is within the threshold
(OSRL's BC-Safe), with the task ID encoded by an MLP and concatenated to the observation (the
paper's way of making single-task baselines multi-task).

Loss: mean squared error between the deterministic tanh policy and the dataset action.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from mtsafe_agents.common.data import MultiTaskTransitions
from mtsafe_agents.common.networks import Normalizer, TaskEncoder, mlp
from mtsafe_agents.common.torch_agent import TorchAgent, adam, config_presets, rowwise
from mtsafe_agents.common.trainer import train
from mtsafe_bench.eval.agent import AgentError, TaskContext, TrainingData
from mtsafe_bench.eval.registry import register_agent


@dataclass(frozen=True)
class BCSafeConfig:
    """BC-Safe's hyper-parameters; the defaults are the `quick` preset."""

    hidden: int = 256  # width of each hidden layer of the policy MLP
    layers: int = 3  # hidden layers
    task_dim: int = 16  # size of the task-ID embedding concatenated to the observation
    lr: float = 1e-3  # Adam step size
    batch_size: int = 256  # transitions per step, drawn across the training tasks
    steps: int = 3000  # training steps
    checkpoint_every: int = 1000  # steps between checkpoints (and model-selection snapshots)
    device: str = "cpu"


QUICK = BCSafeConfig()


class BCPolicy(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, n_tasks: int, hidden: int, layers: int, task_dim: int) -> None:
        super().__init__()
        self.normalizer = Normalizer(obs_dim)
        self.task_encoder = TaskEncoder(n_tasks, task_dim)
        self.body = mlp([obs_dim + task_dim, *[hidden] * layers, act_dim], output_activation=nn.Tanh)

    def forward(self, observations: torch.Tensor, task_ids: torch.Tensor) -> torch.Tensor:
        return self.body(torch.cat([self.normalizer(observations), self.task_encoder(task_ids)], dim=-1))


@register_agent("bc-safe")
class BCSafeAgent(TorchAgent):
    """Multi-task behaviour cloning on the trajectories under the cost threshold (OSRL BC-Safe)."""

    SLOT_STATE = ("_task_ids",)

    PRESETS = config_presets(
        tiny=replace(QUICK, hidden=32, layers=2, batch_size=36, steps=40, checkpoint_every=20), quick=QUICK,
        cpu=replace(QUICK, steps=20000, checkpoint_every=2000),
        paper=replace(QUICK, layers=2, batch_size=512, steps=100000, checkpoint_every=5000))

    def build(self, spec: dict[str, Any]) -> None:
        c = self.config
        self.net = BCPolicy(spec["obs_dim"], spec["act_dim"], len(spec["tasks"]), c["hidden"], c["layers"],
                            c["task_dim"])

    def fit(self, data: TrainingData, checkpoint_dir: Path | None = None) -> None:
        threshold = data.cost_threshold
        transitions = MultiTaskTransitions(data.datasets, data.tasks, keep=lambda t: t.cost_return <= threshold)
        obs = transitions.arrays["observations"]
        self.setup({"obs_dim": obs.shape[1], "act_dim": transitions.arrays["actions"].shape[1],
                    "tasks": data.tasks})
        self.net.normalizer.fit(obs)
        optimizer = adam(self.net.parameters(), self.config["lr"])

        def step(_: int) -> dict[str, float]:
            batch = transitions.sample(self.rng, self.config["batch_size"], self.device)
            loss = ((self.net(batch["observations"], batch["task_ids"]) - batch["actions"]) ** 2).mean()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            return {"bc_loss": loss.item()}

        self.history = train(self.name, step, self.config["steps"], self.net, {"policy": optimizer}, self.rng,
                             checkpoint_dir, self.config["checkpoint_every"], history=self.history)

    def reset(self, contexts: Sequence[TaskContext]) -> None:
        if self.spec is None:
            raise AgentError(f"agent {self.name!r} must be fitted or loaded before it acts")
        tasks = self.spec["tasks"]
        # a task outside the training set keeps its global index (modulo the encoder's size): the
        # baseline has no way to use an unseen task's prompts, as in the paper
        ids = [tasks.index(c.task) if c.task in tasks else c.task_index % len(tasks) for c in contexts]
        self._task_ids = torch.as_tensor(ids, device=self.device)

    @torch.inference_mode()
    def act(self, observations: np.ndarray) -> np.ndarray:
        obs = torch.as_tensor(observations, dtype=torch.float32, device=self.device)
        return rowwise(self.net, obs, self._task_ids).cpu().numpy()
