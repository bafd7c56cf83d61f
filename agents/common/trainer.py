"""The one training loop of every learned agent: steps with a progress bar, a loss log, checks for
non-finite losses, and periodic checkpoints from which an interrupted `fit` resumes bit for bit
(model, optimisers, step, loss log and both random streams are saved). Beside the checkpoint it
keeps a snapshot of the weights at every checkpoint step (`snapshots/<step>.pt`), so that a runner
can evaluate the model during training and pick the best one (`mtsafe_bench.eval.selection`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from mtsafe_bench.common.files import atomic_write
from mtsafe_bench.eval.agent import SNAPSHOTS, AgentError

CHECKPOINT = "checkpoint.pt"


def train(
    agent_name: str,
    step_fn: Callable[[int], dict[str, float]],
    steps: int,
    net: nn.Module,
    optimizers: dict[str, torch.optim.Optimizer],
    rng: np.random.Generator,
    checkpoint_dir: Path | None = None,
    checkpoint_every: int = 1000,
    log_every: int = 10,
    history: list[dict[str, float]] | None = None,
    progress: bool = True,
) -> list[dict[str, float]]:
    """Run `step_fn(step)` (one gradient step; returns its losses) until `steps`, resuming from
    `checkpoint_dir` when it holds a checkpoint. Returns the loss log (every `log_every` steps)."""
    history = [] if history is None else history
    start = 0
    path = Path(checkpoint_dir) / CHECKPOINT if checkpoint_dir else None
    if path is not None and path.exists():
        start = _restore(path, net, optimizers, rng, history)
    net.train()
    bar = tqdm(range(start, steps), initial=start, total=steps, desc=f"training {agent_name}", unit="step",
               disable=not progress, mininterval=1.0)
    for step in bar:
        losses = step_fn(step)
        if not all(math.isfinite(v) for v in losses.values()):
            raise AgentError(f"agent {agent_name!r}: non-finite loss at step {step}: {losses}")
        if step % log_every == 0 or step == steps - 1:
            history.append({"step": step, **losses})
            bar.set_postfix({k: f"{v:.3g}" for k, v in list(losses.items())[:3]}, refresh=False)
        if path is not None and (step + 1) % checkpoint_every == 0 and step + 1 < steps:
            _save(path, step + 1, net, optimizers, rng, history)
            snapshot = path.parent / SNAPSHOTS / f"{step + 1:08d}.pt"
            snapshot.parent.mkdir(exist_ok=True)
            atomic_write(snapshot, lambda handle: torch.save(net.state_dict(), handle))
    net.eval()
    if path is not None:
        path.unlink(missing_ok=True)  # the finished model is saved by the caller
    return history


def _save(path: Path, step: int, net: nn.Module, optimizers: dict, rng: np.random.Generator,
          history: list) -> None:
    payload = {"step": step, "net": net.state_dict(), "optimizers": {k: o.state_dict() for k, o in optimizers.items()},
               "numpy_rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(), "history": history}
    atomic_write(path, lambda handle: torch.save(payload, handle))


def _restore(path: Path, net: nn.Module, optimizers: dict, rng: np.random.Generator, history: list) -> int:
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
        net.load_state_dict(payload["net"])
        for name, optimizer in optimizers.items():
            optimizer.load_state_dict(payload["optimizers"][name])
    except Exception as error:  # noqa: BLE001 - a corrupt checkpoint: start over rather than fail
        import warnings

        warnings.warn(f"ignoring unreadable checkpoint {path} ({type(error).__name__}); training from scratch",
                      stacklevel=3)
        return 0
    rng.bit_generator.state = payload["numpy_rng"]
    torch.set_rng_state(payload["torch_rng"])
    history[:] = payload["history"]
    return int(payload["step"])
