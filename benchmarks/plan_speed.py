"""A diffusion planner's plan (one `act` that replans) with the step token first and last, in one run.

    OMP_NUM_THREADS=1 python benchmarks/plan_speed.py [--agent cdcp] [--preset cpu] [--rows 10,90,270]

`step_token: first` runs GPT-2 over every token, the conditions and the context included, at each
denoising step and guidance branch; `last` runs the conditions and the context once per plan and
each step over k and x_k only (`agents/common/denoiser.py`). Both networks have the preset's sizes
and the same weights (the one's state dict loaded into the other: the token order changes no
parameter); their `act` is timed on the same observations, the two alternating, `--repeats` times,
after a warm-up. Printed per batch size (episodes acting at once): the median milliseconds of a
plan for each and their ratio. The data are the `tiny` datasets (only shapes matter for speed).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from mtsafe_bench.eval.registry import get_agent
from mtsafe_bench.eval.runner import standard_training_data
from mtsafe_bench.sim.tasks import SPLITS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", default="cdcp")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--task", default="HardMean")
    parser.add_argument("--rows", default="10,90,270")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    data = standard_training_data(list(SPLITS["all"]), "tiny")
    agents = {}
    for token in ("first", "last"):
        agents[token] = get_agent(args.agent).create(preset=args.preset, config={"steps": 1, "step_token": token})
        agents[token].fit(data)
    agents["last"].net.load_state_dict(agents["first"].net.state_dict())
    context = data.contexts[args.task]
    observations = data.datasets[args.task]["observations"]
    c, branches = agents["first"].config, len(agents["first"].guidance().masks)
    print(f"{args.agent} {args.preset}: {c['sampler']} {c['sampling_steps']} steps, {branches} guidance branches, "
          f"horizon {c['horizon']}")
    for rows in (int(r) for r in args.rows.split(",")):
        batch = observations[np.arange(rows) % len(observations)]
        times = {token: [] for token in agents}
        for repeat in range(args.repeats + 1):
            for token, agent in agents.items():
                agent.reset([context.with_(seed=i) for i in range(rows)])
                start = time.perf_counter()
                agent.act(batch)  # the first act of an episode plans
                if repeat:  # the first round warms up
                    times[token].append(time.perf_counter() - start)
        first, last = (statistics.median(times[t]) * 1000 for t in ("first", "last"))
        print(f"{rows:4d} episodes: step token first {first:8.1f} ms, last {last:8.1f} ms per plan; "
              f"first / last {first / last:.2f}", flush=True)


if __name__ == "__main__":
    main()
