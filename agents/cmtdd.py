"""CMTDD: the Decision Diffuser (Ajay et al., ICLR 2023) made multi-task and safe, as in the CDCP
paper's baseline: a diffusion model of the next h **states**, the current state imposed at every
denoising step (inpainting), the task ID one-hot through an MLP as a context token, classifier-free
guidance on the return and cost conditions together, and an inverse-dynamics network mapping two
consecutive states to the action between them.

Deviation: the denoiser is the shared GPT-2 of the three diffusion agents, not DD's temporal U-Net,
so that the Table II comparison is between conditioning schemes, not backbones (docs/agents.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from mtsafe_agents.common.networks import mlp
from mtsafe_agents.common.planner import PLANNER_EVAL_KEYS, DiffusionPlanner, PlannerConfig, planner_presets
from mtsafe_agents.common.torch_agent import rowwise
from mtsafe_bench.eval.registry import register_agent


@dataclass(frozen=True)
class CMTDDConfig(PlannerConfig):
    inverse_hidden: int = 256  # DD's inverse dynamics MLP width
    inverse_weight: float = 1.0  # its loss beside the diffusion loss (DD trains both together)


# paper: DD's published K = 200, guidance w = 1.2, condition dropout 0.25, lr 2e-4; the GPT-2 sizes of
# the CDCP paper's table; states only (no prompts, no text, no history tokens), task ID token.
# The denoiser predicts the states themselves (x_0), not the noise: standardised states are unbounded,
# so x_0 is not clipped, and recovering it from predicted noise at the first DDIM step divides by
# sqrt(alpha_bar_K) (0.0005 for the cosine schedule at K = 100): plans of 300-500 std at `cpu`,
# the car off the road within 12 steps (docs/agents.md, CMTDD).
PAPER = CMTDDConfig(use_prompt=False, use_text=False, use_task_id=True, history_tokens=False, history=1,
                    keep_conditions=0.75, guidance_scale=1.2, prediction="sample")


class InverseDynamics(nn.Module):
    """a_t = f(s_t, s_{t+1}) in [-1, 1]; states standardised. Shared by all tasks (one car)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int) -> None:
        super().__init__()
        self.net = mlp([2 * obs_dim, hidden, hidden, act_dim], output_activation=nn.Tanh)

    def forward(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([state, next_state], dim=-1))

    def loss(self, state: torch.Tensor, next_state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Per-row squared error of the predicted action."""
        return ((self(state, next_state) - action) ** 2).mean(-1)


@register_agent("cmtdd")
class CMTDDAgent(DiffusionPlanner):
    """Decision Diffuser + task ID + cost condition: plan states, act by inverse dynamics."""

    target = "states"
    EVAL_KEYS = PLANNER_EVAL_KEYS
    PRESETS = planner_presets(PAPER, {"quick": {"inverse_hidden": 128}, "tiny": {"inverse_hidden": 32}})

    def extra_modules(self, spec: dict[str, Any]) -> dict[str, nn.Module]:
        return {"inverse": InverseDynamics(spec["obs_dim"], spec["act_dim"], self.config["inverse_hidden"])}

    def auxiliary_loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        inverse = self.net["model"]["inverse"]
        loss = inverse.loss(batch["observations"][:, -1], batch["next_observations"], batch["first_actions"])
        return self.config["inverse_weight"] * loss

    def projection(self, batch: dict[str, torch.Tensor]) -> Callable[[torch.Tensor], torch.Tensor]:
        """DD's conditioning on the present: the plan's first state is the current state, exactly."""
        current = batch["observations"][:, -1]

        def impose(x: torch.Tensor) -> torch.Tensor:
            x = x.clone()
            x[:, 0] = current
            return x

        return impose

    def plan_actions(self, plan: torch.Tensor, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """The action between each pair of consecutive planned states, (rows, h - 1, act)."""
        return rowwise(self.acting_model()["inverse"], plan[:, :-1], plan[:, 1:])
