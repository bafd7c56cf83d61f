"""MTCOptiDICE: COptiDICE (Lee et al., ICLR 2022), offline constrained RL by stationary-distribution
correction estimation, made multi-task by the task-ID embedding concatenated to the observation of
every network (the paper's "Baseline" section).

- nu(s): the dual of the Bellman-flow constraints; the correction w(s, a) = d_pi / d_D has the closed
  form max(0, (f')^-1(e_{lambda,nu}(s, a, s') / alpha)) with the soft-chi f-divergence.
- lambda (per task, softplus): the Lagrange multiplier of the cost constraint E_{d_pi}[c] <= c_hat.
- chi(s) and tau (per task): the cost upper-bound correction, the worst case of E_{d_pi}[c] over
  data distributions within KL epsilon of the batch, which the constraint is applied to.
- The policy is extracted by weighted behaviour cloning, maximising E_D[w(s, a) log pi(a | s)].
Equations as implemented and deviations: docs/agents.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

from mtsafe_agents.common.baselines import TaskIDPolicyAgent, discounted_budget, mean_episode_length
from mtsafe_agents.common.data import InitialStates, MultiTaskTransitions
from mtsafe_agents.common.networks import GaussianPolicy, Normalizer, TaskMLP
from mtsafe_agents.common.torch_agent import adam, config_presets
from mtsafe_agents.common.trainer import train
from mtsafe_bench.eval.agent import TrainingData
from mtsafe_bench.eval.registry import register_agent


# `paper`: OSRL's COptiDICE defaults (the public reference of the paper's baselines)
@dataclass(frozen=True)
class MTCOptiDICEConfig:
    """MTCOptiDICE's hyper-parameters; the defaults are the `paper` preset."""

    actor_hidden: tuple[int, ...] = (256, 256)  # hidden widths of the tanh-Gaussian actor
    critic_hidden: tuple[int, ...] = (256, 256)  # hidden widths of the nu and chi networks
    task_dim: int = 16  # size of the task-ID embedding concatenated to the observation
    alpha: float = 0.5  # weight of the f-divergence to the data distribution
    gamma: float = 0.99  # discount of reward and cost
    cost_ub_epsilon: float = 0.01  # slack of the upper bound on the policy's cost
    actor_lr: float = 1e-4
    critic_lr: float = 1e-4
    scalar_lr: float = 1e-4  # step size of the Lagrange multiplier lambda and of tau
    reward_scale: float = 0.1  # rewards are multiplied by it before training
    cost_scale: float = 1.0  # costs likewise (and the budget with them)
    batch_size: int = 512  # transitions per step, drawn across the training tasks
    steps: int = 300_000
    checkpoint_every: int = 5000  # steps between checkpoints (and model-selection snapshots)
    device: str = "auto"


# `cpu`: batch 256, 40k steps: about 11 minutes on 2 cores (benchmarks/baseline_speed.py)
PAPER = MTCOptiDICEConfig()
CPU = replace(PAPER, batch_size=256, steps=40_000, checkpoint_every=4000, device="cpu")
QUICK = replace(CPU, actor_hidden=(128, 128), critic_hidden=(128, 128), steps=3000, checkpoint_every=1000)
TINY = replace(QUICK, actor_hidden=(32, 32), critic_hidden=(32, 32), task_dim=8, batch_size=32, actor_lr=1e-3,
               critic_lr=1e-3, scalar_lr=1e-3, steps=40, checkpoint_every=20)

_ONE = math.log(math.e - 1.0)  # softplus^-1(1): lambda and tau start at 1


def soft_chi(w: torch.Tensor) -> torch.Tensor:
    """The soft-chi f-divergence generator: f(x) = x log x - x + 1 for x < 1, (x - 1)^2 / 2 for x >= 1
    (KL-like below 1, so w may reach 0 with a finite gradient; chi-square above)."""
    return torch.where(w < 1, torch.xlogy(w, w) - w + 1, 0.5 * (w - 1) ** 2)


def soft_chi_prime(w: torch.Tensor) -> torch.Tensor:
    """f'(x) = log x for x < 1, x - 1 for x >= 1."""
    return torch.where(w < 1, torch.log(w.clamp(min=1e-30)), w - 1)


def soft_chi_prime_inverse(y: torch.Tensor) -> torch.Tensor:
    """(f')^-1(y) = exp(y) for y < 0, y + 1 for y >= 0."""
    return torch.where(y < 0, torch.exp(y.clamp(max=0.0)), y + 1)


def optimal_correction(e: torch.Tensor, alpha: float) -> torch.Tensor:
    """w*(s, a) = max(0, (f')^-1(e / alpha)), the maximiser of w e - alpha f(w) over w >= 0."""
    return F.relu(soft_chi_prime_inverse(e / alpha))


class COptiDICENet(nn.Module):
    """nu, chi, the policy and the per-task multipliers lambda and tau, in one state dict."""

    def __init__(self, obs_dim: int, act_dim: int, n_tasks: int, budgets: list[float], c: dict[str, Any]) -> None:
        super().__init__()
        d = c["task_dim"]
        self.normalizer = Normalizer(obs_dim)
        self.nu = TaskMLP(obs_dim, n_tasks, d, c["critic_hidden"], 1)
        self.chi = TaskMLP(obs_dim, n_tasks, d, c["critic_hidden"], 1)
        self.actor = GaussianPolicy(obs_dim, act_dim, n_tasks, d, c["actor_hidden"])
        self.lambda_param = nn.Parameter(torch.full((n_tasks,), _ONE))
        self.tau_param = nn.Parameter(torch.full((n_tasks,), _ONE))
        self.register_buffer("budgets", torch.as_tensor(budgets, dtype=torch.float32))  # c_hat, scaled


@register_agent("mtcoptidice")
class MTCOptiDICEAgent(TaskIDPolicyAgent):
    """Multi-task COptiDICE: stationary-distribution correction with a cost upper bound, weighted BC."""

    PRESETS = config_presets(tiny=TINY, quick=QUICK, cpu=CPU, paper=PAPER)
    EVAL_KEYS = frozenset({"device"})

    def build(self, spec: dict[str, Any]) -> None:
        self.net = COptiDICENet(spec["obs_dim"], spec["act_dim"], len(spec["tasks"]), spec["budgets"], self.config)

    def fit(self, data: TrainingData, checkpoint_dir: Path | None = None) -> None:
        c = self.config
        tasks = data.tasks
        gamma = c["gamma"]
        lengths = [mean_episode_length(data.datasets[t]) for t in tasks]
        # c_hat bounds the normalised occupancy E_{d_pi}[c] = (1 - gamma) E[sum_t gamma^t c_t]
        budgets = [c["cost_scale"] * (1 - gamma) * discounted_budget(data.cost_threshold, gamma, n) for n in lengths]
        transitions = MultiTaskTransitions(data.datasets, tasks)
        initial = InitialStates(data.datasets, tasks)
        obs = transitions.arrays["observations"]
        self.setup({"obs_dim": obs.shape[1], "act_dim": transitions.arrays["actions"].shape[1], "tasks": tasks,
                    "episode_lengths": lengths, "budgets": budgets, "cost_threshold": data.cost_threshold})
        net = self.net
        net.normalizer.fit(obs)
        optimizers = {
            "nu": adam(net.nu.parameters(), c["critic_lr"]),
            "chi": adam(net.chi.parameters(), c["critic_lr"]),
            "scalars": adam([net.lambda_param, net.tau_param], c["scalar_lr"]),
            "actor": adam(net.actor.parameters(), c["actor_lr"]),
        }
        n_tasks, per_task = len(tasks), max(1, c["batch_size"] // len(tasks))
        alpha, epsilon = c["alpha"], c["cost_ub_epsilon"]

        def step(_: int) -> dict[str, float]:
            b = transitions.sample(self.rng, per_task * n_tasks, self.device)
            b0 = initial.sample(self.rng, per_task, self.device)
            s, s2, ids = net.normalizer(b["observations"]), net.normalizer(b["next_observations"]), b["task_ids"]
            s0, ids0 = net.normalizer(b0["observations"]), b0["task_ids"]
            r, cost = c["reward_scale"] * b["rewards"], c["cost_scale"] * b["costs"]
            discount = gamma * (1.0 - b["terminals"])
            lam, tau = F.softplus(net.lambda_param), F.softplus(net.tau_param)
            # 1. nu: the dual of the flow constraints, with w in closed form
            nu, nu2, nu0 = (net.nu(x, i).squeeze(-1) for x, i in ((s, ids), (s2, ids), (s0, ids0)))
            e = r - lam.detach()[ids] * cost + discount * nu2 - nu
            w = optimal_correction(e, alpha)
            nu_loss = (1 - gamma) * nu0.mean() + (w * e - alpha * soft_chi(w)).mean()
            w_fixed = w.detach()
            # 2. chi, tau: the cost upper bound max_{p: KL(p || d_D) <= eps} E_p[w c], per task
            if epsilon > 0:
                chi, chi2, chi0 = (net.chi(x, i).squeeze(-1) for x, i in ((s, ids), (s2, ids), (s0, ids0)))
                ell = ((1 - gamma) * chi0 + w_fixed * (cost + discount * chi2 - chi)).reshape(n_tasks, per_task)
                logits = ell / tau.detach()[:, None]
                # tau log E exp(ell / tau): its chi-gradient is E_p[grad ell] with p the worst-case reweighting
                chi_loss = (tau.detach() * (torch.logsumexp(logits, 1) - math.log(per_task))).mean()
                p = torch.softmax(logits.detach(), 1) * per_task  # mean 1 per task
                kl = (torch.xlogy(p, p) - p + 1).mean(1)
                cost_ub = (p * (w_fixed * cost).reshape(n_tasks, per_task)).mean(1)
                tau_loss = (tau * (epsilon - kl)).sum()  # tau rises while KL(p || d_D) > eps
            else:
                chi_loss = tau_loss = torch.zeros((), device=self.device)
                kl = torch.zeros(n_tasks, device=self.device)
                cost_ub = (w_fixed * cost).reshape(n_tasks, per_task).mean(1)
            lambda_loss = (lam * (net.budgets - cost_ub)).sum()  # lambda rises while the bound exceeds c_hat
            # 3. weighted behaviour cloning
            policy_loss = -(w_fixed * net.actor(s, ids).log_prob(b["actions"])).mean()
            for name in optimizers:
                optimizers[name].zero_grad(set_to_none=True)
            (nu_loss + chi_loss + tau_loss + lambda_loss + policy_loss).backward()  # disjoint parameter sets
            for optimizer in optimizers.values():
                optimizer.step()
            return {"nu_loss": nu_loss.item(), "policy_loss": policy_loss.item(), "chi_loss": chi_loss.item(),
                    "lambda": lam.mean().item(), "cost_ub": cost_ub.mean().item(), "kl": kl.mean().item(),
                    "w_mean": w_fixed.mean().item()}

        self.history = train(self.name, step, c["steps"], net, optimizers, self.rng, checkpoint_dir,
                             c["checkpoint_every"], history=self.history)
