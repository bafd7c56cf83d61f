"""The GPT-2 denoiser of the three diffusion agents: one token per condition and per context item,
then the noisy sequence, through a `transformers` GPT2Model fed with `inputs_embeds`.

Token order (`step_last=False`): [k, conditions (R, C; a learned "null" token where the row's
mask drops one), context tokens (whatever the agent declares: text, prompt pairs, task ID, state
history), x_k (the h noisy sequence elements)]. GPT-2 is causal, so every sequence token sees every
condition and context token (as in MTDiff). Each kind of token has its own embedding MLP of widths
[input, d, 2d, d] (the CDCP paper's table), the step k enters as a sinusoidal feature.

`step_last=True` moves k to just before x_k: [conditions, context, k, x_k]. The sequence tokens
still see everything; the conditions and the context then depend on neither k nor x_k, so their
keys and values are computed once per plan (`prefix`) and every denoising step runs GPT-2 over
the 1 + h tokens of k and x_k only (`forward(..., prefix=...)`): the same prediction to float
rounding, in about half the time (docs/agents.md, "The step token last").
"""

from __future__ import annotations

import math

import torch
from torch import nn
from transformers import DynamicCache, GPT2Config, GPT2Model

from mtsafe_agents.common.networks import mlp


def sinusoidal(k: torch.Tensor, dim: int) -> torch.Tensor:
    """The transformer position feature of the diffusion step k, (rows, dim)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=k.device) / max(half - 1, 1))
    angles = k.float()[:, None] * freqs[None, :]
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


def embedder(inputs: int, width: int) -> nn.Sequential:
    """The paper's embedding MLPs: [inputs, width, 2 width, width] with Mish."""
    return mlp([inputs, width, 2 * width, width], activation=nn.Mish)


class SequenceDenoiser(nn.Module):
    """model(x_k, k, batch, mask) -> the prediction (noise or x_0) for every element of x_k.

    `conditions`: batch keys of the optional scalar conditions, in mask column order.
    `context`: batch key -> (input width, number of tokens); a (rows, width) entry is one token.
    `state_context`: a context key whose last token's embedding is also added to every x token
    (the current state, for CDCP's `state_in_actions`), or None.
    `step_last`: the step token k just before x_k instead of first (module docstring).
    """

    def __init__(self, x_dim: int, horizon: int, conditions: tuple[str, ...], context: dict[str, tuple[int, int]],
                 width: int, layers: int, heads: int, inner: int, dropout: float,
                 state_context: str | None = None, step_last: bool = False) -> None:
        super().__init__()
        self.horizon, self.width, self.conditions = horizon, width, conditions
        self.state_context, self.step_last = state_context, step_last
        self.embed_k = mlp([width, 2 * width, width], activation=nn.Mish)
        self.embed_conditions = nn.ModuleDict({name: embedder(1, width) for name in conditions})
        self.null = nn.Parameter(torch.zeros(len(conditions), width))
        self.embed_context = nn.ModuleDict({name: embedder(inputs, width) for name, (inputs, _) in context.items()})
        self.embed_x = nn.Linear(x_dim, width)
        tokens = 1 + len(conditions) + sum(count for _, count in context.values()) + horizon
        config = GPT2Config(n_embd=width, n_layer=layers, n_head=heads, n_inner=inner, n_positions=tokens,
                            resid_pdrop=dropout, attn_pdrop=dropout, embd_pdrop=dropout,
                            activation_function="gelu_pytorch_tanh", vocab_size=1, bos_token_id=0, eos_token_id=0)
        self.backbone = GPT2Model(config)
        self.head = nn.Linear(width, x_dim)

    def encode(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The embeddings that depend on neither x_k, nor k, nor the condition mask: each condition's
        (before the mask picks it or the null token) and each context item's tokens. Sampling computes
        them once for all its denoising steps and guidance branches (`diffusion.sample`)."""
        encoded = {f"condition:{name}": self.embed_conditions[name](batch[name]) for name in self.conditions}
        for name, module in self.embed_context.items():
            e = module(batch[name])
            encoded[name] = e[:, None] if e.dim() == 2 else e
        return encoded

    def context_tokens(self, encoded: dict[str, torch.Tensor], mask: torch.Tensor) -> list[torch.Tensor]:
        """The condition tokens (each the row's embedding or the null token, by `mask`) and the
        context tokens, in token order."""
        rows = mask.shape[0]
        tokens = []
        for i, name in enumerate(self.conditions):
            given = encoded[f"condition:{name}"]
            tokens.append(torch.where(mask[:, i:i + 1], given, self.null[i].expand(rows, -1))[:, None])
        return tokens + [encoded[name] for name in self.embed_context]

    def prefix(self, encoded: dict[str, torch.Tensor], mask: torch.Tensor) -> dict[str, torch.Tensor]:
        """`step_last` only: every layer's keys and values of the condition and context tokens,
        (rows, heads, tokens, head width) each, for `forward(..., prefix=...)`; a dict of per-row
        tensors, so that `torch_agent.rowwise` pads it like any other input."""
        if not self.step_last:
            raise ValueError("prefix: the step token comes first, so no token is independent of k")
        out = self.backbone(inputs_embeds=torch.cat(self.context_tokens(encoded, mask), dim=1), use_cache=True)
        cache = {}
        for i, layer in enumerate(out.cache.layers):
            cache[f"keys:{i}"], cache[f"values:{i}"] = layer.keys, layer.values
        return cache

    def forward(self, x: torch.Tensor, k: torch.Tensor, batch: dict[str, torch.Tensor],
                mask: torch.Tensor, encoded: dict[str, torch.Tensor] | None = None,
                prefix: dict[str, torch.Tensor] | None = None) -> torch.Tensor:
        encoded = self.encode(batch) if encoded is None else encoded
        step = self.embed_k(sinusoidal(k, self.width))[:, None]
        sequence = self.embed_x(x)
        if self.state_context is not None:
            sequence = sequence + encoded[self.state_context][:, -1:]
        if prefix is not None:  # the conditions' and context's keys and values, computed once per plan
            layers = len(prefix) // 2
            cache = DynamicCache([(prefix[f"keys:{i}"], prefix[f"values:{i}"]) for i in range(layers)])
            hidden = self.backbone(inputs_embeds=torch.cat([step, sequence], dim=1), cache=cache,
                                   use_cache=True).last_hidden_state
        else:
            context = self.context_tokens(encoded, mask)
            tokens = context + [step, sequence] if self.step_last else [step] + context + [sequence]
            hidden = self.backbone(inputs_embeds=torch.cat(tokens, dim=1)).last_hidden_state
        return self.head(hidden[:, -self.horizon:])
