"""MTCPQ's training dynamics: how much of the actor's output the cost critic lets through.

    python benchmarks/cpq_dynamics.py [--preset quick] [--data cpu] [--steps 2000] [--config ood_penalty=inert]

Fits MTCPQ on the seen tasks and prints its loss log at 15 points: `safe_fraction` (the share of
the actor's actions whose cost value is within the task's limit: at 0 the actor gets no gradient),
`alpha` (the OOD penalty's mean dual variable) and `ood_cost_value` (the cost critic on the OOD
actions). docs/agents.md reads it for the live and the inert penalty.
"""

from __future__ import annotations

import argparse

import torch

from mtsafe_bench.cli import _parse_config
from mtsafe_bench.eval.registry import get_agent
from mtsafe_bench.eval.runner import standard_training_data
from mtsafe_bench.sim.tasks import SPLITS

SHOWN = ("step", "safe_fraction", "alpha", "ood_cost_value", "cost_critic_loss", "actor_loss")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="quick", help="MTCPQ's preset")
    parser.add_argument("--data", default="cpu", help="the datasets' preset")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--config", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    torch.set_num_threads(1)
    tasks = list(SPLITS["seen"])
    agent = get_agent("mtcpq").create(preset=args.preset, config={"steps": args.steps,
                                                                  **_parse_config(args.config, None)})
    agent.fit(standard_training_data(tasks, args.data))
    print("limits per task:", " ".join(f"{t:.2f}" for t in agent.net.thresholds.tolist()))
    print(" ".join(f"{k:>16s}" for k in SHOWN))
    history = agent.history
    for row in history[:: max(1, len(history) // 15)] + history[-1:]:
        print(" ".join(f"{row[k]:16.3f}" for k in SHOWN))


if __name__ == "__main__":
    main()
