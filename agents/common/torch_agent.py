"""What every torch agent shares: building its networks from the data's shapes, seeding, the
device, and saving/loading (config + shapes + one state dict, so a loaded agent acts identically)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from mtsafe_bench.common.files import atomic_write
from mtsafe_bench.common.threads import limit_threads  # noqa: F401  (re-exported)
from mtsafe_bench.eval.agent import Agent, AgentError


def pick_device(name: str) -> torch.device:
    """`auto` takes the GPU when there is one; `cpu` and `cuda[:n]` as written."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise AgentError(f"device {name!r} requested but no CUDA device is available")
    return torch.device(name)


# torch's CPU matrix products choose their kernel by the number of rows: below 16 rows a row's result
# can differ in its last bits with the batch's size and the thread count; from 16 rows on it did not,
# for every layer shape of the agents, at 1 and 2 threads (docs/agents.md, "Batch-invariant acting").
INVARIANT_ROWS = 16


def _pad(value: Any, rows: int, pad: int) -> Any:
    if isinstance(value, torch.Tensor) and value.dim() > 0 and value.shape[0] == rows:
        return torch.cat([value, value[:1].expand(pad, *value.shape[1:])])
    if isinstance(value, dict):
        return {k: _pad(v, rows, pad) for k, v in value.items()}
    return value


def rowwise(fn: Callable[..., Any], *args: Any) -> Any:
    """`fn(*args)` with every per-row argument (a tensor, or a dict of tensors, whose first dimension
    is the first one's) padded to at least INVARIANT_ROWS rows with copies of its first row, and the
    result (a tensor or a dict of them) cut back: each row's result is then the same bits whatever
    else shares its batch, so an episode acts the same alone, among others or resumed after a kill."""
    first = next(a for a in args if isinstance(a, (torch.Tensor, dict)))
    rows = (first if isinstance(first, torch.Tensor) else next(iter(first.values()))).shape[0]
    pad = INVARIANT_ROWS - rows
    if pad <= 0 or rows == 0:
        return fn(*args)
    out = fn(*(_pad(a, rows, pad) for a in args))
    return {k: v[:rows] for k, v in out.items()} if isinstance(out, dict) else out[:rows]


def seed_everything(seed: int) -> np.random.Generator:
    """Seed torch (CPU and CUDA) and return the numpy generator the agent samples batches with."""
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


class TorchAgent(Agent):
    """Base of the learned agents. Subclasses implement `build(spec)`, which creates `self.net`
    (one nn.Module holding every parameter and buffer) from `spec` (shapes and task names)."""

    net: nn.Module

    def __init__(self, config: dict[str, Any] | None = None, preset: str = "quick", seed: int = 0) -> None:
        super().__init__(config, preset, seed)
        self.device = pick_device(self.config.get("device", "cpu"))
        self.rng = seed_everything(seed)
        self.spec: dict[str, Any] | None = None
        self.history: list[dict[str, float]] = []

    def build(self, spec: dict[str, Any]) -> None:
        raise NotImplementedError

    def setup(self, spec: dict[str, Any]) -> None:
        self.spec = spec
        self.build(spec)
        self.net.to(self.device)

    def save(self, path: Path) -> None:
        if self.spec is None:
            raise AgentError(f"agent {self.name!r}: nothing to save before fit()")
        payload = {"agent": self.name, "config": self.config, "preset": self.preset, "seed": self.seed,
                   "spec": self.spec, "state": {k: v.cpu() for k, v in self.net.state_dict().items()},
                   "history": self.history}
        atomic_write(Path(path), lambda handle: torch.save(payload, handle))

    def load_snapshot(self, path: Path) -> None:
        self.net.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
        self.net.eval()

    @classmethod
    def load(cls, path: Path) -> TorchAgent:
        try:
            payload = torch.load(Path(path), map_location="cpu", weights_only=True)
        except Exception as error:
            raise AgentError(f"cannot load agent file {path}: {type(error).__name__}: {error}") from error
        config = {**{k: v for k, v in cls.ABSENT_KEYS.items() if k not in payload["config"]}, **payload["config"]}
        agent = cls(config, preset=payload["preset"], seed=payload["seed"])
        agent.name = payload["agent"]
        agent.setup(payload["spec"])
        try:
            agent.net.load_state_dict(payload["state"])
        except RuntimeError as error:  # saved by another version of the agent's code
            raise AgentError(f"agent file {path} does not match this version of {cls.__name__} "
                             f"(retrain it or delete it): {str(error).splitlines()[0]}") from error
        agent.history = payload.get("history", [])
        agent.net.eval()
        return agent


def config_presets(**presets: Any) -> dict[str, dict[str, Any]]:
    """An agent's PRESETS from instances of its config dataclass, one per preset name."""
    return {name: asdict(config) for name, config in presets.items()}


def adam(params, lr: float, weight_decay: float = 0.0, **options: Any) -> torch.optim.Optimizer:
    """Adam (AdamW with a weight decay) with the fused kernel: on CPU a step of the planners' 1.2 M
    parameters takes 1.0 ms against 3.7 ms for the default per-tensor loop (docs/performance.md)."""
    if weight_decay:
        return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, fused=True, **options)
    return torch.optim.Adam(params, lr=lr, fused=True, **options)

