"""CDCP speed at a preset (default `cpu`), in one run.

    python benchmarks/cdcp_speed.py [--preset cpu] [--task HardMean] [--episodes 10] [--train-steps 60]

- training: samples/s of `fit` per step (the whole loop: batches, gradient sync, optimiser, EMA,
  progress bar; the fit of N steps subtracted from that of 2N) and the loop's overhead beyond the
  denoiser's forward + backward, timed on the same batch size;
- evaluation: time inside `act` / time in the environments, per step, over `--episodes` batched
  episodes of one task (goal <= 1), through `mtsafe_bench.eval.evaluation.evaluate_episodes`.
The data are the `tiny` datasets (only shapes matter for speed); the networks are the preset's.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from mtsafe_agents.common.diffusion import condition_masks, diffusion_loss
from mtsafe_bench.eval.evaluation import evaluate_episodes
from mtsafe_bench.eval.registry import get_agent
from mtsafe_bench.eval.runner import standard_training_data
from mtsafe_bench.sim.tasks import SPLITS


class TimedAct:
    """Wraps an agent's act to add up the time spent inside it."""

    def __init__(self, agent) -> None:
        self.agent, self.seconds, self.calls = agent, 0.0, 0
        self.real_act = agent.act
        agent.act = self

    def __call__(self, observations):
        start = time.perf_counter()
        out = self.real_act(observations)
        self.seconds += time.perf_counter() - start
        self.calls += 1
        return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--agent", default="cdcp")
    parser.add_argument("--task", default="HardMean")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--train-steps", type=int, default=60)
    args = parser.parse_args()
    tasks = list(SPLITS["all"])
    data = standard_training_data(tasks, "tiny")

    # the loop's cost per step is the difference of fits of N and 2N steps: the setup both share (data
    # windows, model build, EMA copy) is not a per-step overhead
    fits = {}
    for steps in (args.train_steps, 2 * args.train_steps):
        agent = get_agent(args.agent).create(preset=args.preset, config={"steps": steps})
        start = time.perf_counter()
        agent.fit(data)
        fits[steps] = time.perf_counter() - start
    fit_seconds = fits[2 * args.train_steps] - fits[args.train_steps]
    rows = agent.config["batch_per_task"] * len(tasks)
    generator = torch.Generator().manual_seed(0)
    denoiser = agent.denoiser.train()
    x0, batch = agent.training_batch()
    times = []
    for _ in range(max(5, args.train_steps // 4)):
        mask = condition_masks(len(x0), 0.8, len(agent.conditions()), generator, agent.device)
        t0 = time.perf_counter()
        diffusion_loss(denoiser, agent.schedule, x0, batch, mask, generator).mean().backward()
        times.append(time.perf_counter() - t0)
    denoiser.eval()
    model_seconds = statistics.median(times) * args.train_steps
    step_ms, model_ms = fit_seconds / args.train_steps * 1000, model_seconds / args.train_steps * 1000
    print(f"training ({args.preset}, {rows} rows/step): {rows * args.train_steps / fit_seconds:.0f} samples/s, "
          f"{step_ms:.0f} ms/step; forward+backward alone {model_ms:.0f} ms/step; "
          f"loop overhead {max(0.0, 1 - model_seconds / fit_seconds):.1%}")

    timer = TimedAct(agent)
    slots = [(25.0, e) for e in range(args.episodes)]
    start = time.perf_counter()
    evaluate_episodes(agent, data.contexts[args.task], slots, seed=0, on_episode=lambda r: None)
    total = time.perf_counter() - start
    env_seconds = total - timer.seconds
    sampler = f"{agent.config['sampler']} {agent.config['sampling_steps']} steps"
    print(f"evaluation ({args.task}, {args.episodes} episodes batched, {timer.calls} steps, {sampler}): "
          f"agent {timer.seconds / timer.calls * 1000:.1f} ms/step, environments "
          f"{env_seconds / timer.calls * 1000:.1f} ms/step; agent / environment = {timer.seconds / env_seconds:.2f}"
          " (goal <= 1)")


if __name__ == "__main__":
    main()
