"""Network pieces shared by the agents: MLPs, the task-ID encoder of the multi-task baselines, and
input normalisation stored inside the model (so save/load carries it)."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


def mlp(sizes: list[int], activation: type[nn.Module] = nn.ReLU, output_activation: type[nn.Module] | None = None,
        dropout: float = 0.0) -> nn.Sequential:
    """Linear layers of the given sizes with `activation` between them."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(activation())
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
    if output_activation is not None:
        layers.append(output_activation())
    return nn.Sequential(*layers)


class TaskEncoder(nn.Module):
    """The baselines' multi-task device (paper, "Baseline"): the one-hot task ID through an MLP,
    to be concatenated to the observation."""

    def __init__(self, n_tasks: int, dim: int, hidden: int = 64) -> None:
        super().__init__()
        self.n_tasks = n_tasks
        self.net = mlp([n_tasks, hidden, dim])

    def forward(self, task_ids: torch.Tensor) -> torch.Tensor:
        return self.net(nn.functional.one_hot(task_ids.long(), self.n_tasks).float())


class Normalizer(nn.Module):
    """(x - mean) / std with statistics fitted once from the data and saved as buffers."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def fit(self, data: np.ndarray) -> Normalizer:
        self.mean.copy_(torch.as_tensor(data.mean(axis=0), dtype=torch.float32))
        self.std.copy_(torch.as_tensor(data.std(axis=0), dtype=torch.float32).clamp(min=1e-3))
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std
