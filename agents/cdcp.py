"""CDCP: a conditional diffusion model of action sequences with contextual prompts (the paper's
method; equations and choices in docs/agents.md).

- Generates x = (a_t ... a_{t+h-1}) conditioned on the state history O (l states), the task context
  M = [chi expert (s, a) pairs, frozen MiniLM text embedding] and the reward and cost conditions R, C.
- Denoiser: a `transformers` GPT2Model over the tokens [R, C, text, prompt pairs, O, k, x_k], fed
  through `inputs_embeds`, each token embedded by its own MLP (the paper's table); the tokens before
  k are run once per plan (`agents/common/denoiser.py`).
- Training: DDPM noise prediction (Eq. 16) with condition dropout; per-task losses combined with the
  gradient loss synchronization weights W (Eqs. 45, 07-11), or their plain mean (`gradsync: false`).
- Acting: Eq. 03 guidance kappa (eps(R) + eps(C)) + (1 - 2 kappa) eps(none), DDPM with low-temperature
  sampling or DDIM; R = eta_R, C = eta_C (threshold - cost so far) / C_max (Eq. 20's intent), updated
  every step; the first action of x_0 is executed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from mtsafe_agents.common.diffusion import Guidance
from mtsafe_agents.common.planner import PLANNER_EVAL_KEYS, DiffusionPlanner, PlannerConfig, planner_presets
from mtsafe_agents.common.torch_agent import adam
from mtsafe_bench.eval.registry import register_agent


@dataclass(frozen=True)
class CDCPConfig(PlannerConfig):
    """CDCP's hyper-parameters; the defaults are the paper's table (the `paper` preset)."""

    gradsync: bool = True
    gradsync_eta: float = 0.12  # eta of Eq. 11
    gradsync_lambda: float = 0.5  # lambda_L of Eq. 09 (not given in the paper)
    gradsync_lr: float = 2e-4  # Adam step size for W
    state_in_actions: bool = False  # also add the current state's embedding to every action token
    # k just before x_k: the conditions and context run once per plan (half a plan's time), and on validation
    # episodes no worse than k first, where CMTDiff failed more (docs/agents.md, "The step token last")
    step_token: str = "last"
    guidance_scale: float = 0.6  # kappa of Eq. 03 (not given in the paper)


PAPER = CDCPConfig()
_SYNC_LR = {"gradsync_lr": 5e-4}  # W's step size follows the model's learning rate at the smaller presets
_LOW_BUDGET = {"reward_floor": 1 / 3, "budget_reference": 5.0}  # the reward condition below a budget of 5


class TaskWeights(nn.Module):
    """The learnable per-task loss weights W of the gradient loss synchronization."""

    def __init__(self, n_tasks: int) -> None:
        super().__init__()
        self.w = nn.Parameter(torch.ones(n_tasks))
        self.register_buffer("initial_loss", torch.zeros(n_tasks))
        self.register_buffer("previous_loss", torch.zeros(n_tasks))


class GradSync:
    """Eqs. 07-11: move W so that each task's weighted-loss gradient norm at the shared output layer
    tracks the mean norm times (relative decay rate)^eta; the target is a constant; W is then
    renormalised to sum to the number of tasks."""

    def __init__(self, weights: TaskWeights, shared: nn.Parameter, eta: float, mix: float, lr: float) -> None:
        self.weights, self.shared, self.eta, self.mix = weights, shared, eta, mix
        self.optimizer = adam([weights.w], lr)

    def step(self, task_losses: torch.Tensor) -> dict[str, float]:
        w = self.weights.w
        # ||grad_shared L_tau|| for every task in one vectorised backward pass; G_tau = w_tau * that (Eq. 07)
        eye = torch.eye(len(task_losses), device=task_losses.device, dtype=task_losses.dtype)
        (grads,) = torch.autograd.grad(task_losses, self.shared, grad_outputs=eye, retain_graph=True,
                                       is_grads_batched=True)
        norms = grads.flatten(1).norm(dim=1)
        losses = task_losses.detach()
        if not self.weights.initial_loss.any():
            self.weights.initial_loss.copy_(losses)
            self.weights.previous_loss.copy_(losses)
        decay = (self.mix * losses / self.weights.initial_loss.clamp(min=1e-8)
                 + (1 - self.mix) * losses / self.weights.previous_loss.clamp(min=1e-8))  # Eq. 09
        relative = decay / decay.mean()  # Eq. 10
        grad_norms = w * norms
        target = (grad_norms.mean() * relative ** self.eta).detach()  # Eq. 08 x Eq. 10^eta, a constant
        sync_loss = (grad_norms - target).abs().sum()  # Eq. 11
        self.optimizer.zero_grad(set_to_none=True)
        sync_loss.backward(inputs=[w])
        self.optimizer.step()
        with torch.no_grad():
            w.clamp_(min=1e-3)
            w.mul_(len(w) / w.sum())
        self.weights.previous_loss.copy_(losses)
        return {"sync_loss": sync_loss.item()}


@register_agent("cdcp")
class CDCPAgent(DiffusionPlanner):
    """CDCP: conditional diffusion over action sequences with text + trajectory prompts."""

    EVAL_KEYS = PLANNER_EVAL_KEYS
    # at the CPU presets the current state also enters every action token (docs/agents.md, "State in every
    # action token"), and Eq. 03's kappa is 1.5: the cost condition then holds the planner back ("Why eta_R ...")
    # and R falls to a third of eta_R as the remaining budget falls from 5 to 0: a spent budget asks for the
    # modest return of the data's cheap windows (threshold 0: cost 5.6 -> 1.1 and 3.9 -> 3.0 on two seeds'
    # validation episodes, the thresholds from 20 up unchanged; docs/agents.md, "The reward condition")
    PRESETS = planner_presets(PAPER, {
        "cpu": {**_SYNC_LR, **_LOW_BUDGET, "state_in_actions": True, "guidance_scale": 1.5},
        "quick": {**_SYNC_LR, **_LOW_BUDGET, "state_in_actions": True, "guidance_scale": 1.5},
        "tiny": {"gradsync_lr": 2e-3}})

    def state_context(self) -> str | None:
        return "observations" if self.config["state_in_actions"] else None

    def training_patterns(self) -> None:
        """Every non-empty subset of {R, C}: Eq. 03 queries eps(R only) and eps(C only)."""
        return None

    def guidance(self) -> Guidance:
        kappa = self.config["guidance_scale"]
        if self.config["use_cost"]:
            return Guidance.cdcp(kappa)
        return Guidance(((True,), (False,)), (kappa, 1.0 - kappa))

    def side_modules(self, spec: dict[str, Any]) -> dict[str, nn.Module]:
        return {"weights": TaskWeights(len(spec["tasks"]))}

    def start_training(self) -> dict[str, torch.optim.Optimizer]:
        c = self.config
        self._sync = GradSync(self.net["weights"], self.denoiser.head.weight, c["gradsync_eta"],
                              c["gradsync_lambda"], c["gradsync_lr"]) if c["gradsync"] else None
        return {"weights": self._sync.optimizer} if self._sync else {}

    def combine(self, task_losses: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """Gradient loss synchronization: the model trains on the W-weighted mean of the task
        losses, after W's own update (Eqs. 07-11); `gradsync: false` is the plain mean."""
        if self._sync is None:
            return task_losses.mean(), {}
        logs = self._sync.step(task_losses)
        return (self.net["weights"].w.detach() * task_losses).mean(), logs


register_agent("cdcp-nocost", overrides={"use_cost": False})(CDCPAgent)
register_agent("cdcp-noprompt", overrides={"use_prompt": False})(CDCPAgent)  # no prompt pairs and no text
register_agent("cdcp-nogradsync", overrides={"gradsync": False})(CDCPAgent)
