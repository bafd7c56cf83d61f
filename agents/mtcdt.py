"""MTCDT: the Constrained Decision Transformer (Liu et al., ICML 2023) made multi-task by the task-ID
embedding concatenated to the state before the state token's embedding (the paper's "Baseline"
section: the encoded task ID is incorporated into the observation).

- Tokens (R_t, C_t, s_t, a_t) over a context of K steps: the return-to-go, the cost-to-go (both
  undiscounted, scaled), the state with the task-ID embedding and the action, each embedded linearly
  plus a learned embedding of the time step, through a `transformers` GPT-2 (inputs_embeds).
- The action a_t is read at the output of the s_t token (it sees R_t, C_t, s_t and the past): a
  tanh-squashed Gaussian, trained by maximum likelihood with an entropy bonus whose temperature is
  tuned towards a target entropy of -|A|.
- At evaluation the targets start at (R*, threshold), R* the best return the task's data reaches within
  the threshold, and are decremented by the observed reward and cost after every step.
Equations as implemented and deviations: docs/agents.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from transformers import GPT2Config, GPT2Model

from mtsafe_agents.common.baselines import task_indices
from mtsafe_agents.common.networks import Normalizer, TanhGaussian, TanhGaussianHead, TaskEncoder
from mtsafe_agents.common.sequences import discounted_to_go
from mtsafe_agents.common.torch_agent import TorchAgent, adam, config_presets, rowwise
from mtsafe_agents.common.trainer import train
from mtsafe_bench.eval.agent import AgentError, TaskContext, TrainingData
from mtsafe_bench.eval.registry import register_agent
from mtsafe_bench.eval.tuning import BUDGETS, GRID_VERSION, scaled_grid
from mtsafe_bench.sim.tasks import get_task


# `paper`: OSRL's CDT defaults for its MetaDrive tasks (the public reference of the paper's baselines)
@dataclass(frozen=True)
class MTCDTConfig:
    """MTCDT's hyper-parameters; the defaults are the `paper` preset."""

    embedding_dim: int = 128  # width of the GPT-2 tokens
    layers: int = 3  # transformer blocks
    heads: int = 8  # attention heads
    inner: int = 512  # width of each block's MLP
    context: int = 10  # (R, C, s, a) steps the transformer sees
    dropout: float = 0.1
    task_dim: int = 16  # size of the task-ID embedding added to the state tokens
    lr: float = 1e-4
    weight_decay: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)  # AdamW's
    clip_grad: float = 0.25  # gradient-norm clip (0: none)
    warmup_steps: int = 500  # linear learning-rate warm-up
    batch_size: int = 2048  # windows per step, drawn across the training tasks
    steps: int = 200_000
    reward_scale: float = 0.1  # returns-to-go are multiplied by it
    cost_scale: float = 1.0  # costs-to-go likewise
    init_temperature: float = 0.1  # initial entropy temperature of the action head
    temperature_lr: float = 1e-4  # its step size (tuned towards an entropy of -|A|)
    target_return_factor: float = 1.0  # the target return at evaluation, times the frontier return at the threshold
    checkpoint_every: int = 5000  # steps between checkpoints (and model-selection snapshots)
    device: str = "auto"


# `cpu`: a narrower model, batch 128; no dropout (a third of the step time on 2 cores, as for CDCP's cpu preset)
PAPER = MTCDTConfig()
CPU = replace(PAPER, embedding_dim=64, heads=4, inner=256, dropout=0.0, batch_size=128, lr=3e-4, steps=8000,
              checkpoint_every=1000, device="cpu")
QUICK = replace(CPU, layers=2, steps=1500, checkpoint_every=500)
TINY = replace(QUICK, embedding_dim=32, heads=2, inner=64, layers=1, context=4, task_dim=8, batch_size=16, lr=1e-3,
               warmup_steps=10, steps=40, checkpoint_every=20)


class CDTModel(nn.Module):
    """The decision transformer over (R, C, s, a) tokens with a tanh-Gaussian action head."""

    def __init__(self, obs_dim: int, act_dim: int, n_tasks: int, horizon: int, c: dict[str, Any]) -> None:
        super().__init__()
        d = c["embedding_dim"]
        self.normalizer = Normalizer(obs_dim)
        self.task_encoder = TaskEncoder(n_tasks, c["task_dim"])
        self.embed_time = nn.Embedding(horizon, d)
        self.embed_return = nn.Linear(1, d)
        self.embed_cost = nn.Linear(1, d)
        self.embed_state = nn.Linear(obs_dim + c["task_dim"], d)
        self.embed_action = nn.Linear(act_dim, d)
        self.embed_norm = nn.LayerNorm(d)
        config = GPT2Config(n_embd=d, n_layer=c["layers"], n_head=c["heads"], n_inner=c["inner"],
                            n_positions=4 * c["context"], resid_pdrop=c["dropout"], attn_pdrop=c["dropout"],
                            embd_pdrop=c["dropout"], activation_function="gelu_pytorch_tanh", vocab_size=1,
                            bos_token_id=0, eos_token_id=0)
        self.backbone = GPT2Model(config)
        # time enters through embed_time, as in the Decision Transformer: GPT-2's positions are switched off
        with torch.no_grad():
            self.backbone.wpe.weight.zero_()
        self.backbone.wpe.weight.requires_grad_(False)
        self.head = TanhGaussianHead(d, act_dim)
        self.log_temperature = nn.Parameter(torch.tensor(math.log(c["init_temperature"])))
        self.horizon = horizon

    def forward(self, states: torch.Tensor, actions: torch.Tensor, returns: torch.Tensor, costs: torch.Tensor,
                timesteps: torch.Tensor, task_ids: torch.Tensor) -> TanhGaussian:
        """The action distribution at every step of (B, K) windows."""
        rows, steps = states.shape[:2]
        time = self.embed_time(timesteps.clamp(max=self.horizon - 1))
        task = self.task_encoder(task_ids)[:, None].expand(rows, steps, -1)
        tokens = torch.stack([
            self.embed_return(returns[..., None]) + time,
            self.embed_cost(costs[..., None]) + time,
            self.embed_state(torch.cat([self.normalizer(states), task], dim=-1)) + time,
            self.embed_action(actions) + time,
        ], dim=2).reshape(rows, 4 * steps, -1)
        hidden = self.backbone(inputs_embeds=self.embed_norm(tokens)).last_hidden_state
        return self.head(hidden.reshape(rows, steps, 4, -1)[:, :, 2])


class TaskSequences:
    """One task's trajectories, flattened, with the CDT labels of every step: undiscounted return-
    and cost-to-go, the step's time index and the end of its episode."""

    def __init__(self, dataset: Any) -> None:
        trajectories = dataset.trajectories()
        self.observations = np.concatenate([t.observations for t in trajectories]).astype(np.float32)
        self.actions = np.concatenate([t.actions for t in trajectories]).astype(np.float32)
        self.returns = np.concatenate([discounted_to_go(t.rewards, 1.0) for t in trajectories]).astype(np.float32)
        self.costs = np.concatenate([discounted_to_go(t.costs, 1.0) for t in trajectories]).astype(np.float32)
        self.timesteps = np.concatenate([np.arange(len(t)) for t in trajectories])
        offsets = np.cumsum([0] + [len(t) for t in trajectories])
        self.ends = np.concatenate([np.full(len(t), offsets[i + 1]) for i, t in enumerate(trajectories)])
        # (episode cost, episode return) of every trajectory: where the evaluation targets come from
        self.frontier = [[t.cost_return, t.reward_return] for t in trajectories]

    def windows(self, starts: np.ndarray, context: int) -> dict[str, np.ndarray]:
        """K steps from each start, right-padded with zeros after the episode's end (mask 0 there)."""
        index = starts[:, None] + np.arange(context)[None, :]
        valid = index < self.ends[starts][:, None]
        index = np.minimum(index, self.ends[starts][:, None] - 1)
        out = {"states": self.observations[index], "actions": self.actions[index], "returns": self.returns[index],
               "costs": self.costs[index], "timesteps": self.timesteps[index]}
        out = {k: np.where(valid.reshape(valid.shape + (1,) * (v.ndim - 2)), v, 0) for k, v in out.items()}
        out["mask"] = valid.astype(np.float32)
        return out


def target_return(frontier: Sequence[Sequence[float]], threshold: float) -> float:
    """The best episode return among the data's trajectories whose cost is within `threshold` (that of
    the cheapest trajectory when none is): the return target that goes with the cost target."""
    within = [r for c, r in frontier if c <= threshold]
    return max(within) if within else min(frontier, key=lambda cr: cr[0])[1]


@register_agent("mtcdt")
class MTCDTAgent(TorchAgent):
    """Multi-task Constrained Decision Transformer: (R, C, s, a) tokens, stochastic head, threshold as cost target."""

    PRESETS = config_presets(tiny=TINY, quick=QUICK, cpu=CPU, paper=PAPER)
    EVAL_KEYS = frozenset({"target_return_factor", "device"})

    @classmethod
    def tuning_grid(cls, config: dict[str, Any], version: int = GRID_VERSION) -> list[dict[str, Any]]:
        """The target return at 0.4-2.0 times the preset's factor, nine settings (`mtsafe_bench.eval.tuning`;
        version 1: 0.6-1.6, six)."""
        if version == 1:
            return scaled_grid(config, {"target_return_factor": (0.6, 0.8, 1.0, 1.2, 1.4, 1.6)}, budget=BUDGETS[1])
        return scaled_grid(config, {"target_return_factor": (0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 1.8, 2.0)})
    SLOT_STATE = ("_task_ids", "return_to_go", "cost_to_go", "window")

    def build(self, spec: dict[str, Any]) -> None:
        self.net = CDTModel(spec["obs_dim"], spec["act_dim"], len(spec["tasks"]), spec["horizon"], self.config)

    def fit(self, data: TrainingData, checkpoint_dir: Path | None = None) -> None:
        c = self.config
        tasks = data.tasks
        sequences = [TaskSequences(data.datasets[t]) for t in tasks]
        horizon = max(get_task(t).horizon for t in tasks)
        self.setup({"obs_dim": sequences[0].observations.shape[1], "act_dim": sequences[0].actions.shape[1],
                    "tasks": tasks, "horizon": horizon, "frontiers": [s.frontier for s in sequences]})
        net = self.net
        net.normalizer.fit(np.concatenate([s.observations for s in sequences]))
        weights = [p for n, p in net.named_parameters() if p.requires_grad and n != "log_temperature"]
        optimizer = adam(weights, c["lr"], c["weight_decay"], betas=tuple(c["betas"]))
        temperature_optimizer = adam([net.log_temperature], c["temperature_lr"])
        per_task = max(1, c["batch_size"] // len(tasks))
        target_entropy = -float(self.spec["act_dim"])

        def step(index: int) -> dict[str, float]:
            for group in optimizer.param_groups:  # linear warm-up, a function of the step (resumes exactly)
                group["lr"] = c["lr"] * min((index + 1) / max(c["warmup_steps"], 1), 1.0)
            parts = [s.windows(self.rng.integers(len(s.actions), size=per_task), c["context"]) for s in sequences]
            b = {k: torch.as_tensor(np.concatenate([p[k] for p in parts]), device=self.device) for k in parts[0]}
            ids = torch.as_tensor(np.repeat(np.arange(len(tasks)), per_task), device=self.device)
            dist = net(b["states"], b["actions"], c["reward_scale"] * b["returns"], c["cost_scale"] * b["costs"],
                       b["timesteps"], ids)
            mask, count = b["mask"], b["mask"].sum().clamp(min=1.0)
            nll = -(dist.log_prob(b["actions"]) * mask).sum() / count
            entropy = (dist.entropy() * mask).sum() / count
            temperature = net.log_temperature.exp()
            loss = nll - temperature.detach() * entropy
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if c["clip_grad"]:
                nn.utils.clip_grad_norm_(weights, c["clip_grad"])
            optimizer.step()
            temperature_loss = temperature * (entropy.detach() - target_entropy)  # rises while entropy < target
            temperature_optimizer.zero_grad(set_to_none=True)
            temperature_loss.backward()
            temperature_optimizer.step()
            return {"action_nll": nll.item(), "entropy": entropy.item(), "temperature": temperature.item()}

        optimizers = {"model": optimizer, "temperature": temperature_optimizer}
        self.history = train(self.name, step, c["steps"], net, optimizers, self.rng, checkpoint_dir,
                             c["checkpoint_every"], history=self.history)

    # -- acting -----------------------------------------------------------------------------------
    def reset(self, contexts: Sequence[TaskContext]) -> None:
        if self.spec is None:
            raise AgentError(f"agent {self.name!r} must be fitted or loaded before it acts")
        ids = task_indices(contexts, self.spec["tasks"])
        self._task_ids = torch.as_tensor(ids, device=self.device)
        factor = self.config["target_return_factor"]
        # the targets to go, in the data's units; a few-shot task uses the frontier of its fallback ID's task
        self.return_to_go = np.array([factor * target_return(self.spec["frontiers"][i], ctx.cost_threshold)
                                      for i, ctx in zip(ids, contexts, strict=True)], dtype=np.float64)
        self.cost_to_go = np.array([ctx.cost_threshold for ctx in contexts], dtype=np.float64)
        rows, obs_dim, act_dim = len(contexts), self.spec["obs_dim"], self.spec["act_dim"]
        self.window = {"states": np.zeros((rows, 0, obs_dim), np.float32),
                       "actions": np.zeros((rows, 0, act_dim), np.float32),
                       "returns": np.zeros((rows, 0), np.float32), "costs": np.zeros((rows, 0), np.float32),
                       "timesteps": np.zeros((rows, 0), np.int64)}
        self._step = 0

    def observe(self, rewards: np.ndarray, costs: np.ndarray) -> None:
        """CDT's bookkeeping: the next step's targets are the current ones less what was just received."""
        self.return_to_go = self.return_to_go - np.asarray(rewards, dtype=np.float64)
        self.cost_to_go = self.cost_to_go - np.asarray(costs, dtype=np.float64)

    def _append(self, **values: np.ndarray) -> None:
        k = self.config["context"]
        for name, value in values.items():
            self.window[name] = np.concatenate([self.window[name], value[:, None]], axis=1)[:, -k:]

    @torch.inference_mode()
    def act(self, observations: np.ndarray) -> np.ndarray:
        c, rows = self.config, len(observations)
        self._append(states=np.asarray(observations, dtype=np.float32),
                     actions=np.zeros((rows, self.spec["act_dim"]), np.float32),  # a_t: not seen by its own prediction
                     returns=(c["reward_scale"] * self.return_to_go).astype(np.float32),
                     costs=(c["cost_scale"] * self.cost_to_go).astype(np.float32),
                     timesteps=np.full(rows, self._step, np.int64))
        batch = {k: torch.as_tensor(v, device=self.device) for k, v in self.window.items()}
        mode = rowwise(lambda *inputs: self.net(*inputs).mode, batch["states"], batch["actions"], batch["returns"],
                       batch["costs"], batch["timesteps"], self._task_ids)
        action = mode[:, -1].clamp(-1.0, 1.0).cpu().numpy()
        self.window["actions"][:, -1] = action
        self._step += 1
        return action
