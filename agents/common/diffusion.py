"""The diffusion core of the three diffusion agents (CDCP, CMTDD, CMTDiff): one noise schedule, one
DDPM/DDIM sampler, one classifier-free-guidance mechanism.

A denoiser is any module called as `eps = model(x_k, k, batch, mask)`: `x_k` the noisy sequence,
`k` the diffusion step per row (0-based: 0 is the least noisy), `batch` the agent's conditioning
tensors, and `mask` a (rows, n_conditions) boolean tensor saying which optional conditions (for
example return R and cost C) the row is given. Guidance is a weighted sum of the noise predicted
under several masks (`Guidance`), all evaluated in one batched forward pass.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import nn

from mtsafe_agents.common.torch_agent import rowwise


class NoiseSchedule:
    """The forward noising and the reverse steps, from `diffusers`' DDIMScheduler on the cosine
    ("squaredcos_cap_v2") schedule of Decision Diffuser and MTDiff.

    One scheduler serves both samplers. DDIM: eta = 0 over a few evenly spaced ("trailing") steps.
    DDPM: all K steps at eta = 1, where DDIM's step is exactly the DDPM posterior N(mu, Sigma); the
    paper's low-temperature sampling N(mu, alpha Sigma) passes noise scaled by sqrt(alpha) as the
    step's `variance_noise`.
    """

    def __init__(self, steps: int, clip: float | None = 1.0, prediction: str = "epsilon") -> None:
        from diffusers import DDIMScheduler

        if prediction not in ("epsilon", "sample"):
            raise ValueError(f"unknown prediction target {prediction!r}; use epsilon or sample")
        self.steps, self.prediction = steps, prediction
        self.scheduler = DDIMScheduler(
            num_train_timesteps=steps, beta_schedule="squaredcos_cap_v2", prediction_type=prediction,
            clip_sample=clip is not None, clip_sample_range=clip or 1.0, set_alpha_to_one=True,
            timestep_spacing="trailing")

    @property
    def alpha_bar(self) -> torch.Tensor:
        return self.scheduler.alphas_cumprod

    def add_noise(self, x0: torch.Tensor, k: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        return self.scheduler.add_noise(x0, noise, k)

    def timesteps(self, method: str, count: int | None) -> list[int]:
        if method not in ("ddpm", "ddim"):
            raise ValueError(f"unknown sampler {method!r}; use ddpm or ddim")
        self.scheduler.set_timesteps(self.steps if method == "ddpm" else max(1, min(count or 10, self.steps)))
        return [int(t) for t in self.scheduler.timesteps]

    def step(self, eps: torch.Tensor, k: int, x: torch.Tensor, noise: torch.Tensor | None = None,
             temperature: float = 1.0) -> torch.Tensor:
        """One reverse step from k (to the previous step of the last `timesteps` call); with `noise`
        a DDPM step of variance temperature x Sigma, without it a deterministic DDIM step."""
        if noise is None:
            return self.scheduler.step(eps, k, x, eta=0.0).prev_sample
        return self.scheduler.step(eps, k, x, eta=1.0, variance_noise=math.sqrt(temperature) * noise).prev_sample


@dataclass(frozen=True)
class Guidance:
    """eps_hat = sum_i weight_i * eps(x, mask_i): classifier-free guidance as data.

    CDCP (Eq. 03): masks (R only, C only, none), weights (kappa, kappa, 1 - 2 kappa).
    The usual CFG of Decision Diffuser / MTDiff: (all conditions, none), weights (w, 1 - w).
    """

    masks: tuple[tuple[bool, ...], ...]
    weights: tuple[float, ...]

    @classmethod
    def cdcp(cls, kappa: float) -> Guidance:
        return cls(((True, False), (False, True), (False, False)), (kappa, kappa, 1.0 - 2.0 * kappa))

    @classmethod
    def cfg(cls, w: float, given: tuple[bool, ...] = (True, True)) -> Guidance:
        return cls((given, tuple(False for _ in given)), (w, 1.0 - w))


def branch_mask(guidance: Guidance, rows: int, device: torch.device) -> torch.Tensor:
    """The condition mask of every branch's rows, branch after branch: (branches x rows, conditions)."""
    return torch.as_tensor(guidance.masks, device=device).repeat_interleave(rows, dim=0)


def per_branch(values: dict[str, torch.Tensor], branches: int) -> dict[str, torch.Tensor]:
    """Each per-row tensor repeated once per guidance branch, branch after branch."""
    return {name: value.repeat(branches, *([1] * (value.dim() - 1))) for name, value in values.items()}


def guided_eps(model: nn.Module, x: torch.Tensor, k: int, batch: dict[str, torch.Tensor],
               guidance: Guidance, encoded: dict[str, torch.Tensor] | None = None,
               prefix: dict[str, torch.Tensor] | None = None) -> torch.Tensor:
    """The guided noise for every row of `x`, all branches of `guidance` in one forward pass;
    `encoded`: `model.encode(batch)`, if already computed; `prefix`: the branches' `model.prefix`
    (a denoiser with its step token last), if computed."""
    branches = len(guidance.masks)
    rows = x.shape[0]
    kk = torch.full((rows * branches,), k, device=x.device, dtype=torch.long)
    inputs = [x.repeat(branches, *([1] * (x.dim() - 1))), kk, per_branch(batch, branches),
              branch_mask(guidance, rows, x.device)]
    if encoded is not None:
        inputs.append(per_branch(encoded, branches))
    if prefix is not None:
        inputs.append(prefix)
    eps = rowwise(model, *inputs).reshape(branches, *x.shape)
    weights = torch.as_tensor(guidance.weights, device=x.device, dtype=x.dtype).reshape(-1, *([1] * x.dim()))
    return (weights * eps).sum(0)


def slot_noise(generators: Sequence[torch.Generator], shape: tuple[int, ...], device: torch.device) -> torch.Tensor:
    """Gaussian noise with one generator per row, so a row's draws do not depend on its batch."""
    return torch.stack([torch.randn(shape, generator=g) for g in generators]).to(device)


def sample(
    model: nn.Module,
    schedule: NoiseSchedule,
    batch: dict[str, torch.Tensor],
    shape: tuple[int, ...],
    guidance: Guidance,
    generators: Sequence[torch.Generator],
    method: str = "ddim",
    steps: int | None = None,
    temperature: float = 0.5,
    project: Callable[[torch.Tensor], torch.Tensor] | None = None,
    initial_scale: float = 1.0,
    reuse_context: bool = True,
) -> torch.Tensor:
    """Generate one sequence of `shape` per generator (row): DDPM over all K steps, or DDIM over
    `steps` evenly spaced ones, from x_K ~ N(0, initial_scale^2 I) (below 1: DDIM's counterpart of
    low-temperature sampling). `project` (CMTDD imposes the current state) runs after each step.
    `reuse_context`: embed the conditions and the context once for every step and branch (the same
    bits as embedding them each time: tests/test_diffusion_agents.py; ~15% of a CPU act), and, for a
    denoiser whose step token comes last, run GPT-2 over them once per branch too (`prefix`; the
    same prediction to float rounding, about half a plan's time)."""
    device = next(iter(batch.values())).device
    x = initial_scale * slot_noise(generators, shape, device)
    if project is not None:
        x = project(x)
    encoded = rowwise(model.encode, batch) if reuse_context else None
    prefix = None
    if reuse_context and getattr(model, "step_last", False):
        branches, rows = len(guidance.masks), x.shape[0]
        prefix = rowwise(model.prefix, per_branch(encoded, branches), branch_mask(guidance, rows, device))
    for k in schedule.timesteps(method, steps):
        eps = guided_eps(model, x, k, batch, guidance, encoded, prefix)
        noise = slot_noise(generators, shape, device) if method == "ddpm" else None
        x = schedule.step(eps, k, x, noise, temperature)
        if project is not None:
            x = project(x)
    return x


def condition_masks(rows: int, keep: float, n_conditions: int, generator: torch.Generator | None,
                    device: torch.device, patterns: Sequence[Sequence[bool]] | None = None) -> torch.Tensor:
    """Training-time condition dropout (Eq. 16). With probability `keep` (p_beta) a row is
    conditioned, on a pattern drawn uniformly from `patterns` (default: every non-empty subset of
    the conditions, so that every pattern CDCP's sampler queries, R only, C only, both, is
    trained; classifier-free guidance on all conditions at once needs only all-or-none); otherwise
    it gets none."""
    conditioned = torch.rand(rows, generator=generator) < keep
    if patterns is None:
        patterns = [[bool(i >> j & 1) for j in range(n_conditions)] for i in range(1, 2 ** n_conditions)]
    patterns = torch.tensor(patterns, dtype=torch.bool).reshape(-1, n_conditions)
    choice = torch.randint(len(patterns), (rows,), generator=generator)
    return (patterns[choice] & conditioned[:, None]).to(device)


def diffusion_loss(model: nn.Module, schedule: NoiseSchedule, x0: torch.Tensor, batch: dict[str, torch.Tensor],
                   mask: torch.Tensor, generator: torch.Generator | None = None,
                   first_weight: float = 1.0) -> torch.Tensor:
    """Per-row prediction error, ||eps - eps_theta(x_k, k, y, mask)||^2 (or ||x0 - x0_theta||^2 when
    the schedule predicts the sample), averaged over the sequence with the first element weighted
    `first_weight` times the others (Diffuser's action weight: the first action is the one executed);
    for the caller to weight per task."""
    rows = x0.shape[0]
    k = torch.randint(schedule.steps, (rows,), generator=generator).to(x0.device)
    noise = torch.randn(x0.shape, generator=generator).to(x0.device)
    out = model(schedule.add_noise(x0, k, noise), k, batch, mask)
    target = noise if schedule.prediction == "epsilon" else x0
    error = (out - target) ** 2
    weights = torch.ones(x0.shape[1], device=x0.device, dtype=x0.dtype)
    weights[0] = first_weight
    weights = weights / weights.mean()
    return (error * weights.reshape(1, -1, *([1] * (x0.dim() - 2)))).flatten(1).mean(1)
