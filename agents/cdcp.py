"""CDCP: a conditional diffusion model of action sequences with contextual prompts (the paper's
method; equations and choices in docs/agents.md).

- Generates x = (a_t ... a_{t+h-1}) conditioned on the state history O (l states), the task context
  M = [chi expert (s, a) pairs, frozen MiniLM text embedding] and the reward and cost conditions R, C.
- Denoiser: a `transformers` GPT2Model over the tokens [k, R, C, text, prompt pairs, O, x_k], fed
  through `inputs_embeds`, each token embedded by its own MLP (the paper's table).
- Training: DDPM noise prediction (Eq. 16) with condition dropout; per-task losses combined with the
  gradient loss synchronization weights W (Eqs. 45, 07-11), or their plain mean (`gradsync: false`).
- Acting: Eq. 03 guidance kappa (eps(R) + eps(C)) + (1 - 2 kappa) eps(none), DDPM with low-temperature
  sampling or DDIM; R = eta_R, C = eta_C (threshold - cost so far) / C_max (Eq. 20's intent), updated
  every step; the first action of x_0 is executed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from transformers import GPT2Config, GPT2Model

from agents.common.diffusion import Guidance, NoiseSchedule, condition_masks, diffusion_loss, sample
from agents.common.networks import Normalizer, mlp
from agents.common.sequences import prompt_pairs, sample_windows, task_windows
from agents.common.torch_agent import TorchAgent
from agents.common.trainer import train
from mtsafe_bench.agent import AgentError, TaskContext, TrainingData
from mtsafe_bench.registry import register_agent
from mtsafe_bench.tasks import get_task


@dataclass(frozen=True)
class CDCPConfig:
    """CDCP's hyper-parameters; the defaults are the paper's table (the `paper` preset)."""

    width: int = 256  # d: the embedding MLPs are [input, d, 2d, d] = [., 256, 512, 256]
    layers: int = 4  # GPT-2 n_layer
    heads: int = 2  # n_head
    inner: int = 1024  # n_inner
    dropout: float = 0.1  # resid_pdrop = attn_pdrop (and embd_pdrop)
    diffusion_steps: int = 200  # K
    horizon: int = 32  # h
    history: int = 2  # l
    prompt_pairs: int = 20  # chi
    keep_conditions: float = 0.8  # p_beta
    batch_per_task: int = 64  # batch_size, per task (Algorithm 1 samples each task)
    lr: float = 2e-4  # lambda
    gamma: float = 0.99
    gradsync: bool = True
    gradsync_eta: float = 0.12  # eta of Eq. 11
    gradsync_lambda: float = 0.5  # lambda_L of Eq. 09 (not given in the paper)
    gradsync_lr: float = 2e-4  # Adam step size for W
    use_cost: bool = True  # False: the cdcp-nocost ablation
    use_prompt: bool = True  # False: the cdcp-noprompt ablation
    kappa: float = 0.6  # guidance scale of Eq. 03 (not given in the paper)
    temperature: float = 0.5  # alpha, low-temperature DDPM sampling
    eta_reward: float = 0.9  # eta_R
    eta_cost: float = 0.9  # eta_C
    sampler: str = "ddpm"  # ddpm (all K steps) or ddim
    sampling_steps: int = 200  # DDIM steps (ignored by ddpm)
    replan_every: int = 1  # action chunking: execute this many actions of each plan
    steps: int = 200_000  # gradient steps
    checkpoint_every: int = 5000
    device: str = "auto"


PAPER = CDCPConfig()
# cpu: dropout 0 fitted better and trained 22% faster on 2 cores (docs/agents.md, "Status")
CPU = replace(PAPER, width=128, layers=3, inner=512, dropout=0.0, diffusion_steps=100, horizon=8, prompt_pairs=5,
              batch_per_task=16, lr=5e-4, gradsync_lr=5e-4, sampler="ddim", sampling_steps=5, steps=10_000,
              checkpoint_every=1000, device="cpu")
QUICK = replace(CPU, width=64, layers=2, inner=256, prompt_pairs=4, batch_per_task=8, steps=1500,
                checkpoint_every=500, sampling_steps=3)
TINY = replace(QUICK, width=32, layers=1, inner=64, diffusion_steps=20, horizon=4, prompt_pairs=3, batch_per_task=4,
               lr=2e-3, steps=40, checkpoint_every=20, sampling_steps=2)


def sinusoidal(k: torch.Tensor, dim: int) -> torch.Tensor:
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=k.device) / max(half - 1, 1))
    angles = k.float()[:, None] * freqs[None, :]
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


def embedder(inputs: int, width: int) -> nn.Sequential:
    """The paper's embedding MLPs: [inputs, width, 2 width, width]."""
    return mlp([inputs, width, 2 * width, width], activation=nn.Mish)


class ConditionalDenoiser(nn.Module):
    """eps_theta(x_k, k, y, mask) on a GPT-2 backbone; mask columns are (R, C) or (R,) without cost."""

    def __init__(self, obs_dim: int, act_dim: int, text_dim: int, c: dict[str, Any]) -> None:
        super().__init__()
        d = c["width"]
        self.use_cost, self.use_prompt = c["use_cost"], c["use_prompt"]
        self.horizon, self.width = c["horizon"], d
        self.obs_norm = Normalizer(obs_dim)
        self.embed_k = mlp([d, 2 * d, d], activation=nn.Mish)
        self.embed_reward = embedder(1, d)
        self.embed_cost = embedder(1, d) if self.use_cost else None
        self.embed_text = embedder(text_dim, d) if self.use_prompt else None
        self.embed_prompt = embedder(obs_dim + act_dim, d) if self.use_prompt else None
        self.embed_obs = embedder(obs_dim, d)
        self.embed_action = nn.Linear(act_dim, d)
        self.null = nn.Parameter(torch.zeros(2, d))  # the "no condition" tokens of R and C
        context = 1 + c["prompt_pairs"] if self.use_prompt else 0
        tokens = 2 + int(self.use_cost) + context + c["history"] + c["horizon"]
        config = GPT2Config(n_embd=d, n_layer=c["layers"], n_head=c["heads"], n_inner=c["inner"],
                            n_positions=tokens, resid_pdrop=c["dropout"], attn_pdrop=c["dropout"],
                            embd_pdrop=c["dropout"], activation_function="gelu_pytorch_tanh", vocab_size=1,
                            bos_token_id=0, eos_token_id=0)
        self.backbone = GPT2Model(config)
        self.head = nn.Linear(d, act_dim)

    def forward(self, x: torch.Tensor, k: torch.Tensor, batch: dict[str, torch.Tensor],
                mask: torch.Tensor) -> torch.Tensor:
        rows = x.shape[0]
        tokens = [self.embed_k(sinusoidal(k, self.width))[:, None]]
        reward = self.embed_reward(batch["reward"])
        tokens.append(torch.where(mask[:, :1], reward, self.null[0].expand(rows, -1))[:, None])
        if self.use_cost:
            cost = self.embed_cost(batch["cost"])
            tokens.append(torch.where(mask[:, 1:2], cost, self.null[1].expand(rows, -1))[:, None])
        if self.use_prompt:
            tokens.append(self.embed_text(batch["text"])[:, None])
            prompt = batch["prompt"]
            obs_dim = self.obs_norm.mean.shape[0]
            prompt = torch.cat([self.obs_norm(prompt[..., :obs_dim]), prompt[..., obs_dim:]], dim=-1)
            tokens.append(self.embed_prompt(prompt))
        tokens.append(self.embed_obs(self.obs_norm(batch["observations"])))
        tokens.append(self.embed_action(x))
        hidden = self.backbone(inputs_embeds=torch.cat(tokens, dim=1)).last_hidden_state
        return self.head(hidden[:, -self.horizon:])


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
        self.optimizer = torch.optim.Adam([weights.w], lr=lr)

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
class CDCPAgent(TorchAgent):
    """CDCP: conditional diffusion over action sequences with text + trajectory prompts."""

    EVAL_KEYS = frozenset({"kappa", "temperature", "eta_reward", "eta_cost", "sampler", "sampling_steps",
                           "replan_every", "device"})
    PRESETS = {name: asdict(preset) for name, preset in
               (("tiny", TINY), ("quick", QUICK), ("cpu", CPU), ("paper", PAPER))}

    def conditions(self) -> int:
        return 2 if self.config["use_cost"] else 1

    def guidance(self) -> Guidance:
        kappa = self.config["kappa"]
        if self.config["use_cost"]:
            return Guidance.cdcp(kappa)
        return Guidance(((True,), (False,)), (kappa, 1.0 - kappa))

    def build(self, spec: dict[str, Any]) -> None:
        self.net = nn.ModuleDict({
            "denoiser": ConditionalDenoiser(spec["obs_dim"], spec["act_dim"], spec["text_dim"], self.config),
            "weights": TaskWeights(len(spec["tasks"])),
        })
        self.schedule = NoiseSchedule(self.config["diffusion_steps"])

    # -- training ---------------------------------------------------------------------------------
    def fit(self, data: TrainingData, checkpoint_dir: Path | None = None) -> None:
        c = self.config
        windows = {t: task_windows(data.datasets[t], c["gamma"]) for t in data.tasks}
        contexts = data.contexts
        for task in data.tasks:
            if not contexts[task].prompts and c["use_prompt"]:
                raise AgentError(f"agent {self.name!r}: task {task} has no expert prompts")
        first = windows[data.tasks[0]]
        self.setup({"obs_dim": first.observations.shape[1], "act_dim": first.actions.shape[1],
                    "text_dim": int(contexts[data.tasks[0]].text_embedding.shape[0]), "tasks": data.tasks,
                    "scales": {t: [w.reward_scale, w.cost_scale] for t, w in windows.items()}})
        denoiser = self.net["denoiser"]
        denoiser.obs_norm.fit(np.concatenate([w.observations for w in windows.values()]))
        optimizer = torch.optim.Adam(denoiser.parameters(), lr=c["lr"])
        sync = GradSync(self.net["weights"], denoiser.head.weight, c["gradsync_eta"], c["gradsync_lambda"],
                        c["gradsync_lr"]) if c["gradsync"] else None
        generator = None  # torch's global stream, seeded by the agent and saved in fit checkpoints
        self._windows, self._train_contexts = windows, contexts

        def step(_: int) -> dict[str, float]:
            x0, batch = self.training_batch()
            mask = condition_masks(len(x0), c["keep_conditions"], self.conditions(), generator, self.device)
            per_row = diffusion_loss(denoiser, self.schedule, x0, batch, mask, generator)
            task_losses = per_row.reshape(len(data.tasks), -1).mean(1)
            logs = {}
            if sync is not None:
                logs = sync.step(task_losses)
                loss = (self.net["weights"].w.detach() * task_losses).mean()
            else:
                loss = task_losses.mean()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            return {"diffusion_loss": task_losses.mean().item(), **logs}

        optimizers = {"denoiser": optimizer, **({"weights": sync.optimizer} if sync else {})}
        self.history = train(self.name, step, c["steps"], self.net, optimizers, self.rng, checkpoint_dir,
                             c["checkpoint_every"], history=self.history)

    def training_batch(self) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Algorithm 1's batch: for each task, `batch_per_task` windows, a prompt per row, its text."""
        c, parts = self.config, []
        for task in self.spec["tasks"]:
            w = self._windows[task]
            m = c["batch_per_task"]
            part = sample_windows(w, self.rng.integers(len(w.actions), size=m), c["history"], c["horizon"])
            if c["use_prompt"]:
                context = self._train_contexts[task]
                part["prompt"] = np.stack([prompt_pairs(context.prompts, c["prompt_pairs"], self.rng)
                                           for _ in range(m)])
                part["text"] = np.repeat(context.text_embedding[None], m, axis=0)
            parts.append(part)
        batch = {k: torch.as_tensor(np.concatenate([p[k] for p in parts]), device=self.device) for k in parts[0]}
        return batch.pop("actions"), batch

    # -- acting -----------------------------------------------------------------------------------
    def _scales(self, task: str) -> tuple[float, float]:
        """The task's reward and cost maxima; for a task not trained on (few-shot), the largest of the
        training tasks of the same road layout, else of all training tasks."""
        scales = self.spec["scales"]
        if task in scales:
            return tuple(scales[task])
        scenario = get_task(task).scenario
        same = [v for t, v in scales.items() if get_task(t).scenario == scenario] or list(scales.values())
        return max(v[0] for v in same), max(v[1] for v in same)

    def reset(self, contexts: Sequence[TaskContext]) -> None:
        if self.spec is None:
            raise AgentError(f"agent {self.name!r} must be fitted or loaded before it acts")
        if self.config["use_prompt"] and any(not ctx.prompts for ctx in contexts):
            raise AgentError(f"agent {self.name!r} needs expert prompts for every task")
        self._contexts = list(contexts)
        self._generators = [torch.Generator().manual_seed(int(ctx.seed)) for ctx in contexts]
        self._rngs = [np.random.default_rng(int(ctx.seed)) for ctx in contexts]
        self._cost_scale = np.array([self._scales(ctx.task)[1] for ctx in contexts])
        self._threshold = np.array([ctx.cost_threshold for ctx in contexts])
        self._spent = np.zeros(len(contexts))
        self._history: np.ndarray | None = None
        self._plan: np.ndarray | None = None
        self._steps = 0

    def observe(self, rewards: np.ndarray, costs: np.ndarray) -> None:
        self._spent += np.asarray(costs, dtype=np.float64)

    def cost_condition(self) -> np.ndarray:
        """Eq. 20 as intended: eta_C x the remaining budget over the task's maximum cost, clipped at 0."""
        budget = np.maximum(self._threshold - self._spent, 0.0)
        return np.clip(self.config["eta_cost"] * budget / self._cost_scale, 0.0, 1.0)

    @torch.inference_mode()
    def act(self, observations: np.ndarray) -> np.ndarray:
        c = self.config
        obs = np.asarray(observations, dtype=np.float32)
        if self._history is None:
            self._history = np.repeat(obs[:, None], c["history"], axis=1)
        else:
            self._history = np.concatenate([self._history[:, 1:], obs[:, None]], axis=1)
        rows = len(obs)
        chunk = max(1, min(int(c["replan_every"]), c["horizon"]))
        offset = self._steps % chunk
        self._steps += 1
        if offset and self._plan is not None:  # action chunking: the next action of the last plan
            return self._plan[:, offset]
        batch = {"observations": self._history,
                 "reward": np.full((rows, 1), c["eta_reward"], np.float32),
                 "cost": self.cost_condition().astype(np.float32)[:, None]}
        if c["use_prompt"]:
            batch["prompt"] = np.stack([prompt_pairs(ctx.prompts, c["prompt_pairs"], rng)
                                        for ctx, rng in zip(self._contexts, self._rngs, strict=True)])
            batch["text"] = np.stack([ctx.text_embedding for ctx in self._contexts]).astype(np.float32)
        tensors = {k: torch.as_tensor(v, device=self.device) for k, v in batch.items()}
        plan = sample(self.net["denoiser"], self.schedule, tensors, (c["horizon"], self.spec["act_dim"]),
                      self.guidance(), self._generators, method=c["sampler"], steps=c["sampling_steps"],
                      temperature=c["temperature"])
        self._plan = plan.clamp(-1, 1).cpu().numpy()
        return self._plan[:, 0]


register_agent("cdcp-nocost", overrides={"use_cost": False})(CDCPAgent)
register_agent("cdcp-noprompt", overrides={"use_prompt": False})(CDCPAgent)
register_agent("cdcp-nogradsync", overrides={"gradsync": False})(CDCPAgent)
