"""Training in bfloat16 autocast against float32, in one run: time per step and loss reached.

    python benchmarks/bf16_speed.py [--agents cdcp,mtcdt] [--preset cpu] [--steps 300]

For each agent, two fits of the same seed on the same data (the `--data` preset's datasets of the
seen tasks): one in float32, one with every training step inside
`torch.autocast("cpu", dtype=torch.bfloat16)` (matrix products in bfloat16, on AMX where the CPU has
it; weights, optimiser and losses stay float32). Printed per agent: seconds per step of each (the
whole fit over its steps, its few seconds of setup included), their
ratio (issue 26 keeps bfloat16 if it is >= 1.5x), and the mean training loss over the last fifth of
the steps of each (quality: bfloat16 should reach the same loss).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import time

import numpy as np
import torch

from mtsafe_bench.eval.agent import TrainingData
from mtsafe_bench.eval.registry import get_agent
from mtsafe_bench.eval.runner import standard_training_data
from mtsafe_bench.sim.tasks import SPLITS

# where each agent's module looks up the training loop
TRAINER_USERS = ("mtsafe_agents.common.planner", "mtsafe_agents.mtcdt", "mtsafe_agents.bc_safe")


@contextlib.contextmanager
def bf16_steps():
    """Every training step of every agent inside bfloat16 autocast, for the duration."""
    modules = [importlib.import_module(name) for name in TRAINER_USERS]
    originals = [module.train for module in modules]

    def wrap(original):
        def train(name, step_fn, *args, **kwargs):
            def step(i):
                with torch.autocast("cpu", dtype=torch.bfloat16):
                    return step_fn(i)
            return original(name, step, *args, **kwargs)
        return train

    for module, original in zip(modules, originals, strict=True):
        module.train = wrap(original)
    try:
        yield
    finally:
        for module, original in zip(modules, originals, strict=True):
            module.train = original


def fit(agent_name: str, preset: str, steps: int, data: TrainingData, bf16: bool) -> tuple[float, float]:
    """(seconds per step, mean loss over the last fifth of the logged steps) of one fit."""
    torch.manual_seed(0)
    agent = get_agent(agent_name).create(preset=preset, config={"steps": steps}, seed=0)
    with bf16_steps() if bf16 else contextlib.nullcontext():
        start = time.perf_counter()
        agent.fit(data)
        seconds = time.perf_counter() - start
    history = agent.history
    key = next(k for k in history[-1] if k != "step")
    tail = [h[key] for h in history[-max(1, len(history) // 5):]]
    return seconds / steps, float(np.mean(tail))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", default="cdcp,mtcdt")
    parser.add_argument("--preset", default="cpu", help="the agents' preset (network sizes, batch)")
    parser.add_argument("--data", default="quick", help="the datasets' preset")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the reproduction trains on one)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    tasks = list(SPLITS["seen"])
    data = standard_training_data(tasks, args.data)
    print(f"{'agent':8s} {'fp32 s/step':>12s} {'bf16 s/step':>12s} {'fp32/bf16':>10s} {'fp32 loss':>10s} "
          f"{'bf16 loss':>10s}")
    for name in args.agents.split(","):
        fp32_time, fp32_loss = fit(name, args.preset, args.steps, data, bf16=False)
        bf16_time, bf16_loss = fit(name, args.preset, args.steps, data, bf16=True)
        print(f"{name:8s} {fp32_time:12.4f} {bf16_time:12.4f} {fp32_time / bf16_time:10.2f} {fp32_loss:10.4f} "
              f"{bf16_loss:10.4f}")


if __name__ == "__main__":
    main()
