"""Evaluation batched per task against one batch across tasks, in one run.

    python benchmarks/batch_speed.py [--agent cdcp] [--preset cpu] [--model DIR/model] [--episodes 1]
                                     [--max-steps 200] [--repeats 3]

The same episodes (`--episodes` per task of all nine tasks, threshold 25) are run three ways per
repeat: as nine batches, one per task, the agent acting for every slot until its batch ends (how
`mtsafe-bench run` evaluated before); as one batch over the nine tasks, every slot
(`mtsafe_bench.eval.evaluation.evaluate_batch` with the agent's `SLOT_STATE` off); and as one batch whose
finished slots are dropped (what one worker does now). Printed: the wall time of each (median of
`--repeats`), the time inside `act` per environment step, and the ratios to the first. With
`--model` a trained agent is loaded (its episodes last as long as real ones); without, the agent is
trained for a few steps on the `tiny` data (only shapes matter, but such an agent's episodes end
early).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from cdcp_speed import TimedAct  # the same timer (benchmarks/ is the script's folder)

from mtsafe_bench.eval.evaluation import evaluate_batch, evaluate_episodes
from mtsafe_bench.eval.protocols import get_protocol
from mtsafe_bench.eval.registry import get_agent
from mtsafe_bench.eval.runner import standard_training_data, task_contexts
from mtsafe_bench.eval.selection import load_agent
from mtsafe_bench.sim.tasks import SPLITS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agent", default="cdcp")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--model", type=Path, help="a trained model (a run folder's .../model)")
    parser.add_argument("--episodes", type=int, default=1, help="episodes per task")
    parser.add_argument("--max-steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    tasks = list(SPLITS["all"])
    contexts = task_contexts(tasks, get_protocol("standard"), "tiny", 25.0)
    entry = get_agent(args.agent)
    if args.model:
        agent = load_agent(entry.cls, args.model)
    else:
        agent = entry.create(preset=args.preset, config={"steps": 20})
        agent.fit(standard_training_data(tasks, "tiny"))
    timer = TimedAct(agent)
    slots = [(25.0, e) for e in range(args.episodes)]
    env_steps: list[int] = []

    def count(record: dict) -> None:
        env_steps.append(record["length"])

    slot_state = type(agent).SLOT_STATE
    modes = ("per task, every slot", "across tasks, every slot", "across tasks, finished dropped")
    times: dict[str, list[float]] = {mode: [] for mode in modes}
    act: dict[str, list[float]] = {mode: [] for mode in modes}
    for _ in range(args.repeats):
        for mode in modes:
            agent.SLOT_STATE = slot_state if mode.endswith("dropped") else None
            timer.seconds, timer.calls = 0.0, 0
            env_steps.clear()
            start = time.perf_counter()
            if mode.startswith("per task"):
                for task in tasks:
                    evaluate_episodes(agent, contexts[task], slots, seed=0, on_episode=count, max_steps=args.max_steps)
            else:
                evaluate_batch(agent, [(contexts[t], th, e) for t in tasks for th, e in slots], seed=0,
                               on_episode=count, max_steps=args.max_steps)
            times[mode].append(time.perf_counter() - start)
            act[mode].append(timer.seconds / max(sum(env_steps), 1))
    steps = sum(env_steps)
    base = statistics.median(times[modes[0]])
    for mode in modes:
        wall = statistics.median(times[mode])
        print(f"{mode:32s} {wall:6.1f} s for {steps} environment steps ({wall / steps * 1000:.1f} ms each, of "
              f"which inside act {statistics.median(act[mode]) * 1000:.1f} ms); / per task = {wall / base:.2f}")
    print(f"{args.agent} ({args.preset}), {len(tasks)} tasks x {args.episodes} episode(s), medians of {args.repeats}")


if __name__ == "__main__":
    main()
