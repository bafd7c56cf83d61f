"""MTCPQ: Constraints Penalized Q-learning (Xu et al., AAAI 2022) made multi-task by the task-ID
embedding concatenated to the observation of every network (the paper's "Baseline" section).

- A CVAE of the behaviour actions given (state, task) flags out-of-distribution actions: among the
  actions sampled from the policy, those whose latent KL is above the task's `ood_quantile`.
- The cost critic ensemble is fitted to its Bellman target and pushed up on those OOD actions with a
  dual variable alpha per task, until they exceed `ood_threshold_scale` x the per-step threshold
  (`ood_penalty: inert`: OSRL's code, where the penalty never reaches the critic; docs/agents.md).
- The reward critic's backup and the actor's objective count Q_r only where the cost critic is
  within the per-step threshold (`mtsafe_agents.common.baselines.discounted_budget`, one per task).
- Soft target updates of both critic ensembles. Equations and deviations: docs/agents.md.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch
from torch import nn

from mtsafe_agents.common.baselines import TaskIDPolicyAgent, discounted_budget, mean_episode_length
from mtsafe_agents.common.data import MultiTaskTransitions
from mtsafe_agents.common.networks import CriticEnsemble, GaussianPolicy, Normalizer, TaskMLP
from mtsafe_agents.common.torch_agent import adam, config_presets
from mtsafe_agents.common.trainer import train
from mtsafe_bench.eval.agent import AgentError, TrainingData
from mtsafe_bench.eval.registry import register_agent


@dataclass(frozen=True)
class MTCPQConfig:
    """MTCPQ's hyper-parameters; the defaults are the `paper` preset."""

    actor_hidden: tuple[int, ...] = (256, 256)  # hidden widths of the tanh-Gaussian actor
    critic_hidden: tuple[int, ...] = (256, 256)  # hidden widths of every reward and cost critic
    vae_hidden: int = 400  # width of the conditional VAE that scores actions as out of distribution
    task_dim: int = 16  # size of the task-ID embedding concatenated to the observation
    reward_critics: int = 2  # reward critics (the minimum is used)
    cost_critics: int = 2  # cost critics (the minimum is used, as in OSRL; docs/agents.md)
    gamma: float = 0.99  # discount of reward and cost
    tau: float = 0.005  # soft update rate of the target critics
    vae_kl_weight: float = 0.5  # weight of the VAE's KL term
    ood_samples: int = 10  # actor samples per state scored by the VAE
    ood_quantile: float = 0.75  # per-task quantile of the VAE's KL above which an action is OOD
    ood_threshold_scale: float = 1.5  # the OOD cost target, times the task's discounted budget
    alpha_max: float = 1.0  # upper bound of the OOD penalty's dual variable
    # "live": the penalty's gradient raises the online cost critic on OOD actions (CPQ's objective);
    # "inert": OSRL's code, the penalty evaluated with the target critic under no_grad, so only alpha moves
    ood_penalty: str = "live"
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    alpha_lr: float = 1e-3  # dual step size
    vae_lr: float = 1e-3
    reward_scale: float = 0.1  # rewards are multiplied by it before the critics see them
    cost_scale: float = 1.0  # costs likewise (and the budget with them)
    batch_size: int = 512  # transitions per step, drawn across the training tasks
    steps: int = 200_000
    checkpoint_every: int = 5000  # steps between checkpoints (and model-selection snapshots)
    device: str = "auto"


# `paper`: OSRL's CPQ defaults for its MetaDrive tasks (200k steps), the public reference the paper's
# baselines build on; `cpu`: batch 256 and 15k steps fit the 30-minute budget on 2 cores
# (benchmarks/baseline_speed.py)
PAPER = MTCPQConfig()
CPU = replace(PAPER, batch_size=256, steps=15_000, checkpoint_every=1500, device="cpu")
QUICK = replace(CPU, actor_hidden=(128, 128), critic_hidden=(128, 128), vae_hidden=128, steps=2000,
                checkpoint_every=500)
TINY = replace(QUICK, actor_hidden=(32, 32), critic_hidden=(32, 32), vae_hidden=32, task_dim=8, ood_samples=4,
               batch_size=32, steps=40, checkpoint_every=20)


def gaussian_kl(mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """KL(N(mean, std^2) || N(0, 1)) averaged over the latent dimensions: the VAE's OOD score."""
    return -0.5 * (1.0 + 2.0 * torch.log(std) - mean.pow(2) - std.pow(2)).mean(-1)


class CVAE(nn.Module):
    """A conditional VAE of the behaviour action given (state, task): encoder q(z | s, a), decoder a(s, z)."""

    def __init__(self, obs_dim: int, act_dim: int, n_tasks: int, task_dim: int, hidden: int) -> None:
        super().__init__()
        self.latent = 2 * act_dim
        self.encoder = TaskMLP(obs_dim, n_tasks, task_dim, [hidden, hidden], 2 * self.latent, extra_dim=act_dim)
        self.decoder = TaskMLP(obs_dim, n_tasks, task_dim, [hidden, hidden], act_dim, extra_dim=self.latent,
                               output_activation=nn.Tanh)

    def encode(self, obs: torch.Tensor, task_ids: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, ...]:
        mean, log_std = self.encoder(obs, task_ids, actions).chunk(2, dim=-1)
        return mean, log_std.clamp(-4.0, 15.0).exp()

    def forward(self, obs: torch.Tensor, task_ids: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, ...]:
        mean, std = self.encode(obs, task_ids, actions)
        z = mean + std * torch.randn_like(std)
        return self.decoder(obs, task_ids, z), mean, std


class CPQNet(nn.Module):
    """Every module and dual variable of MTCPQ in one state dict (so checkpoints and save carry all)."""

    def __init__(self, obs_dim: int, act_dim: int, n_tasks: int, thresholds: list[float], c: dict[str, Any]) -> None:
        super().__init__()
        d = c["task_dim"]
        self.normalizer = Normalizer(obs_dim)
        self.actor = GaussianPolicy(obs_dim, act_dim, n_tasks, d, c["actor_hidden"])
        self.critic = CriticEnsemble(c["reward_critics"], obs_dim, act_dim, n_tasks, d, c["critic_hidden"])
        self.cost_critic = CriticEnsemble(c["cost_critics"], obs_dim, act_dim, n_tasks, d, c["critic_hidden"])
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.cost_critic_target = copy.deepcopy(self.cost_critic).requires_grad_(False)
        self.vae = CVAE(obs_dim, act_dim, n_tasks, d, c["vae_hidden"])
        self.register_buffer("thresholds", torch.as_tensor(thresholds, dtype=torch.float32))  # scaled cost units
        self.register_buffer("alpha", torch.zeros(n_tasks))  # the OOD penalty weights, one per task


def cost_critic_loss(qc: torch.Tensor, target: torch.Tensor, qc_ood: torch.Tensor, ood: torch.Tensor,
                     alpha: torch.Tensor, ood_threshold: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """CPQ's cost critic objective, per task tau:

        sum_members E_D[(Q_c(s, a) - y_c)^2] - alpha_tau (E_nu[Q_c(s, a_ood)] - ood_threshold_tau)

    `qc` (members, B) on dataset actions, `target` (B,); `qc_ood` (members, tasks, M) on the policy's
    sampled actions of each task, `ood` (tasks, M) which of them are OOD, `alpha` and `ood_threshold`
    (tasks,). Minimising the penalty raises Q_c on OOD actions (its sign). Returns the TD term, the
    penalty (mean over tasks) and the per-task mean OOD cost value (for the dual update of alpha)."""
    td = ((qc - target) ** 2).mean(-1).sum()
    mask = ood.to(qc_ood.dtype).expand_as(qc_ood)
    ood_value = (qc_ood * mask).sum((0, 2)) / mask.sum((0, 2)).clamp(min=1.0)
    penalty = -(alpha.detach() * (ood_value - ood_threshold)).mean()
    return td, penalty, ood_value


def dual_step(alpha: torch.Tensor, ood_value: torch.Tensor, ood_threshold: torch.Tensor, lr: float,
              alpha_max: float) -> None:
    """Projected dual ascent on alpha: it rises while the OOD actions' cost value is under its target
    and falls (to 0 at the least) once above: alpha <- clip(alpha + lr (target - E_nu[Q_c]), 0, alpha_max)."""
    alpha.add_(lr * (ood_threshold - ood_value.detach())).clamp_(0.0, alpha_max)


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters(), strict=True):
            t.lerp_(s, tau)


@contextmanager
def frozen(*modules: nn.Module) -> Iterator[None]:
    """No parameter gradients for `modules` (the actor's step differentiates through the critics)."""
    params = [p for m in modules for p in m.parameters()]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


@register_agent("mtcpq")
class MTCPQAgent(TaskIDPolicyAgent):
    """Multi-task CPQ: cost critic pushed up on CVAE-flagged OOD actions, Q_r masked where Q_c is over budget."""

    PRESETS = config_presets(tiny=TINY, quick=QUICK, cpu=CPU, paper=PAPER)
    EVAL_KEYS = frozenset({"device"})

    def build(self, spec: dict[str, Any]) -> None:
        if self.config["ood_penalty"] not in ("live", "inert"):
            raise AgentError(f"agent {self.name!r}: ood_penalty must be live or inert, got "
                             f"{self.config['ood_penalty']!r}")
        self.net = CPQNet(spec["obs_dim"], spec["act_dim"], len(spec["tasks"]), spec["thresholds"], self.config)

    def fit(self, data: TrainingData, checkpoint_dir: Path | None = None) -> None:
        c = self.config
        tasks = data.tasks
        lengths = [mean_episode_length(data.datasets[t]) for t in tasks]
        thresholds = [c["cost_scale"] * discounted_budget(data.cost_threshold, c["gamma"], n) for n in lengths]
        transitions = MultiTaskTransitions(data.datasets, tasks)
        obs = transitions.arrays["observations"]
        self.setup({"obs_dim": obs.shape[1], "act_dim": transitions.arrays["actions"].shape[1], "tasks": tasks,
                    "episode_lengths": lengths, "thresholds": thresholds, "cost_threshold": data.cost_threshold})
        net = self.net
        net.normalizer.fit(obs)
        optimizers = {
            "actor": adam(net.actor.parameters(), c["actor_lr"]),
            "critic": adam(net.critic.parameters(), c["critic_lr"]),
            "cost_critic": adam(net.cost_critic.parameters(), c["critic_lr"]),
            "vae": adam(net.vae.parameters(), c["vae_lr"]),
        }
        n_tasks, per_task = len(tasks), max(1, c["batch_size"] // len(tasks))
        gamma, samples = c["gamma"], c["ood_samples"]
        ood_threshold = c["ood_threshold_scale"] * net.thresholds

        def update(optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()

        def step(_: int) -> dict[str, float]:
            b = transitions.sample(self.rng, per_task * n_tasks, self.device)
            s, s2, ids = net.normalizer(b["observations"]), net.normalizer(b["next_observations"]), b["task_ids"]
            a, r, cost = b["actions"], c["reward_scale"] * b["rewards"], c["cost_scale"] * b["costs"]
            alive = 1.0 - b["terminals"]
            limit = net.thresholds[ids]
            # 1. the CVAE of the behaviour actions
            recon, mean, std = net.vae(s, ids, a)
            vae_loss = ((recon - a) ** 2).mean() + c["vae_kl_weight"] * gaussian_kl(mean, std).mean()
            update(optimizers["vae"], vae_loss)
            # 2. the reward critics: the constraints-penalised backup (Q_r counts only where Q_c is within budget)
            with torch.no_grad():
                a2, _ = net.actor(s2, ids).rsample()
                q2 = net.critic_target(s2, ids, a2).min(0).values
                qc2 = net.cost_critic_target(s2, ids, a2).min(0).values
                y_r = r + gamma * alive * (qc2 <= limit).float() * q2
                y_c = cost + gamma * alive * qc2
            critic_loss = ((net.critic(s, ids, a) - y_r) ** 2).mean(-1).sum()
            update(optimizers["critic"], critic_loss)
            # 3. the cost critics, pushed up on the policy's OOD actions (KL above the task's quantile)
            with torch.no_grad():
                sampled, _ = net.actor(s, ids).rsample((samples,))  # (n, B, act)
                s_rep, ids_rep = s.repeat(samples, 1), ids.repeat(samples)
                mean, std = net.vae.encode(s_rep, ids_rep, sampled.reshape(-1, a.shape[1]))
                kl = gaussian_kl(mean, std).reshape(samples, n_tasks, per_task).transpose(0, 1)
                level = torch.quantile(kl.reshape(n_tasks, -1), c["ood_quantile"], dim=1)
                ood = kl >= level[:, None, None]  # (tasks, n, per_task)
            with torch.no_grad() if c["ood_penalty"] == "inert" else nullcontext():
                ood_critic = net.cost_critic_target if c["ood_penalty"] == "inert" else net.cost_critic
                qc_ood = ood_critic(s_rep, ids_rep, sampled.reshape(-1, a.shape[1]))
            qc_ood = qc_ood.reshape(-1, samples, n_tasks, per_task).transpose(1, 2).flatten(2)
            td_c, penalty, ood_value = cost_critic_loss(net.cost_critic(s, ids, a), y_c, qc_ood, ood.flatten(1),
                                                        net.alpha, ood_threshold)
            update(optimizers["cost_critic"], td_c + penalty)
            dual_step(net.alpha, ood_value, ood_threshold, c["alpha_lr"], c["alpha_max"])
            # 4. the actor: maximise Q_r where the cost critic is within budget
            with frozen(net.critic, net.cost_critic):
                a_pi, _ = net.actor(s, ids).rsample()
                q = net.critic(s, ids, a_pi).min(0).values
                safe = (net.cost_critic(s, ids, a_pi).min(0).values <= limit).float()
                actor_loss = -(safe * q).mean()
                update(optimizers["actor"], actor_loss)
            # 5. soft target updates
            soft_update(net.critic_target, net.critic, c["tau"])
            soft_update(net.cost_critic_target, net.cost_critic, c["tau"])
            return {"vae_loss": vae_loss.item(), "critic_loss": critic_loss.item(),
                    "cost_critic_loss": td_c.item(), "ood_penalty": penalty.item(), "actor_loss": actor_loss.item(),
                    "ood_cost_value": ood_value.mean().item(), "alpha": net.alpha.mean().item(),
                    "safe_fraction": safe.mean().item()}

        self.history = train(self.name, step, c["steps"], net, optimizers, self.rng, checkpoint_dir,
                             c["checkpoint_every"], history=self.history)
