"""Training speed of the task-ID baselines (MTCPQ, MTCOptiDICE, MTCDT) at a preset (default `cpu`).

    python benchmarks/baseline_speed.py [--preset cpu] [--agents mtcpq mtcoptidice mtcdt] [--steps 50]
                                        [--dataset tiny] [--threads N]

For each agent: gradient steps/s of `fit` over `--steps` steps on all nine tasks (the whole loop:
batches, every network's update, progress bar), the preset's batch size, and the projected wall time
of the preset's full training at that speed (the `cpu` preset's goal: under 30 minutes on 2 cores).
The step cost depends on the networks and the batch size, not on the data's size, so the default
data are the `tiny` datasets (`--dataset quick` uses the quick ones, building them if needed).
"""

from __future__ import annotations

import argparse
import time

import torch

from mtsafe_bench.eval.registry import get_agent
from mtsafe_bench.eval.runner import standard_training_data
from mtsafe_bench.sim.tasks import SPLITS

AGENTS = ("mtcpq", "mtcoptidice", "mtcdt")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--agents", nargs="+", default=list(AGENTS))
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--dataset", default="tiny")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's own)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    tasks = list(SPLITS["all"])
    data = standard_training_data(tasks, args.dataset)
    print(f"{len(tasks)} tasks, {args.dataset} data, {torch.get_num_threads()} torch threads, {args.steps} steps each")
    for name in args.agents:
        preset_steps = get_agent(name).create(preset=args.preset).config["steps"]
        agent = get_agent(name).create(preset=args.preset, config={"steps": args.steps})
        start = time.perf_counter()
        agent.fit(data)
        seconds = time.perf_counter() - start
        rate = args.steps / seconds
        print(f"{name:12s} ({args.preset}, batch {agent.config['batch_size']}): {rate:6.1f} steps/s, "
              f"{1000 / rate:6.1f} ms/step; {preset_steps} steps would take {preset_steps / rate / 60:5.1f} min")


if __name__ == "__main__":
    main()
