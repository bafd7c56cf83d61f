"""Evaluate a run's trained model on validation episodes, or compare two such evaluations, paired.

    python benchmarks/validate.py --run runs/reproduce-cpu --agent cdcp --out /tmp/cdcp.jsonl
        [--seed 0] [--tasks all] [--episodes 20] [--threshold 25] [--config guidance_scale=0.6]
        [--snapshot 3000 | final] [--model <run>/models/<agent>-<hash>/all-s0/model]
    python benchmarks/validate.py --compare /tmp/a.jsonl /tmp/b.jsonl

Validation episodes are numbered from 2100 (`VALIDATION_FROM`): their seeds are none of the reported
episodes' (from 0), the training curves' (from 1000) or the first hundred tuning episodes' (from
2000), so a design question (an evaluation setting, a variant of an agent) is decided without test
episodes. The model gets what the runner gives it: the preset's evaluation-only settings, then the
tuned setting its standard records report, then `--config`; at the snapshot those records report
(`--snapshot` overrides). Printed per difficulty: failure, arrival and standing (truncated at the
horizon) rates with Wilson intervals, mean cost and reward. `--compare A B`: the paired differences
B - A over the episodes both hold, per difficulty, with 95% intervals (episodes resampled within
each task: `mtsafe_bench.common.stats.episode_interval`) and whether each is decided; two files
of one threshold each pair on task and episode number, so a threshold's effect compares too.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from mtsafe_bench.eval.tuning import TUNING_EPISODES_FROM

VALIDATION_FROM = TUNING_EPISODES_FROM + 100
DIFFICULTIES = ("Easy", "Medium", "Hard")
MEASURES = {"cost": lambda r: r["cost"], "reward": lambda r: r["reward"], "failed": lambda r: float(bool(r["failure"])),
            "arrived": lambda r: float(r["arrived"]), "stood": lambda r: float(r["truncated"])}


def reported_setting(run: Path, agent: str, seed: int, model: Path, preset: str = "cpu") -> tuple[int | None, dict]:
    """The snapshot step and tuned setting of the agent's standard records of this seed: those of the
    current code's configuration first (an older selection rule's stay beside them), of this model
    first (records name it since f582fa6); (None, {}) where there are none."""
    from replay_episode import current_hashes

    from mtsafe_bench.eval.results import model_id, read_results

    records = [r for r in read_results(sorted((run / "results" / "standard").glob(f"{agent}-*.jsonl")))
               if r["agent"] == agent and r["seed"] == seed]
    current = current_hashes(agent, "standard", preset)
    identity = model_id(model)
    for record in sorted(records, key=lambda r: (r.get("config_hash") not in current, r.get("model_id") != identity)):
        return record.get("snapshot_step"), record.get("tuned") or {}
    return None, {}


def evaluate(args: argparse.Namespace) -> None:
    import torch
    from replay_episode import find_model  # the same model lookup

    from mtsafe_bench.cli import _parse_config, _resolve_tasks
    from mtsafe_bench.eval.evaluation import evaluate_batch
    from mtsafe_bench.eval.protocols import get_protocol
    from mtsafe_bench.eval.registry import get_agent
    from mtsafe_bench.eval.runner import task_contexts
    from mtsafe_bench.eval.selection import evaluated_agent

    torch.set_num_threads(1)  # as the evaluation workers
    protocol, entry = get_protocol("standard"), get_agent(args.agent)
    model = args.model or find_model(args.run, args.agent, protocol.train_split, args.seed, {})
    step, tuned = reported_setting(args.run, args.agent, args.seed, model, args.preset)
    if args.snapshot is not None:
        step = None if args.snapshot == "final" else int(args.snapshot)
    snapshot = None if step is None else model.parent / "snapshots" / f"{step:08d}.pt"
    overrides = _parse_config(args.config, None)  # JSON values, else text (sampler=ddim), as `run --config`
    unknown = sorted(set(overrides) - entry.cls.EVAL_KEYS)
    if unknown:
        raise SystemExit(f"--config takes evaluation-only settings of {args.agent} "
                         f"({', '.join(sorted(entry.cls.EVAL_KEYS))}), not {', '.join(unknown)}")
    snapshot = snapshot if snapshot is not None and snapshot.exists() else None
    agent = evaluated_agent(entry.cls, entry.name, model, snapshot, entry.create(preset=args.preset).config,
                            {**tuned, **overrides})
    tasks = _resolve_tasks(args.tasks)
    contexts = task_contexts(tasks, protocol, args.preset, protocol.train_threshold)
    slots = [(contexts[t], args.threshold, VALIDATION_FROM + e) for t in tasks for e in range(args.episodes)]
    print(f"{args.agent} seed {args.seed}, snapshot {step or 'final'}, settings "
          f"{ {k: agent.config[k] for k in sorted(agent.EVAL_KEYS) if k != 'device'} }: {len(slots)} episodes")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w") as out:
        evaluate_batch(agent, slots, args.seed, lambda summary: out.write(json.dumps(summary) + "\n"))
    summarise(load(args.out))


def load(path: Path) -> dict[tuple, dict]:
    return {(r["task"], float(r["threshold"]), r["episode"]): r for r in map(json.loads, path.open())}


def by_difficulty(keys) -> dict[str, list]:
    groups = {d: [k for k in keys if k[0].startswith(d)] for d in DIFFICULTIES}
    return {**{d: ks for d, ks in groups.items() if ks}, "all": list(keys)}


def summarise(records: dict[tuple, dict]) -> None:
    from mtsafe_bench.common.stats import rate_text

    for group, keys in by_difficulty(sorted(records)).items():
        rows = [records[k] for k in keys]
        rates = " ".join(f"{m} {rate_text(int(sum(MEASURES[m](r) for r in rows)), len(rows))}"
                         for m in ("failed", "arrived", "stood"))
        print(f"{group:6s} n={len(rows):3d}  {rates}  cost {np.mean([r['cost'] for r in rows]):.1f}  "
              f"reward {np.mean([r['reward'] for r in rows]):.1f}")


def compare(first: Path, second: Path) -> None:
    """Paired B - A per difficulty: episodes resampled within each task (as many per task as the
    task with the fewest shared episodes has). Two files of one threshold each pair on task and
    episode number (the same environment seeds), so a threshold's effect compares too."""
    from mtsafe_bench.common.stats import episode_interval

    a, b = load(first), load(second)
    if len({k[1] for k in a}) == len({k[1] for k in b}) == 1:  # one threshold each: pair on task and episode
        a, b = ({(k[0], k[2]): r for k, r in x.items()} for x in (a, b))
    shared = sorted(set(a) & set(b))
    if not shared:
        raise SystemExit(f"{first} and {second} share no (task, episode): nothing to pair")
    print(f"B - A over {len(shared)} shared episodes (A: {first}, B: {second})")
    for group, keys in by_difficulty(shared).items():
        per_task = defaultdict(list)
        for key in keys:
            per_task[key[0]].append(key)
        n = min(map(len, per_task.values()))
        parts = [f"{group:6s} n={n * len(per_task):3d}"]
        for name, measure in MEASURES.items():
            cube = np.array([[[measure(b[k]) - measure(a[k]) for k in ks[:n]]] for ks in per_task.values()])
            low, high = episode_interval(cube)
            decided = "lower" if high < 0 else "higher" if low > 0 else "undecided"
            parts.append(f"{name} {cube.mean():+.2f} [{low:+.2f}, {high:+.2f}] {decided}")
        print(" | ".join(parts))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"))
    parser.add_argument("--run", type=Path)
    parser.add_argument("--agent")
    parser.add_argument("--out", type=Path)
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tasks", default="all")
    parser.add_argument("--episodes", type=int, default=20, help="per task")
    parser.add_argument("--threshold", type=float, default=25.0)
    parser.add_argument("--config", action="append", default=[], metavar="KEY=VALUE",
                        help="an evaluation-only setting (a JSON value), over the tuned one")
    parser.add_argument("--snapshot", help="a snapshot step, or final (default: the one the records report)")
    parser.add_argument("--model", type=Path, help="the trained model, where the run holds several")
    args = parser.parse_args()
    if args.compare:
        compare(*args.compare)
    elif args.run and args.agent and args.out:
        evaluate(args)
    else:
        parser.error("give --compare A B, or --run, --agent and --out")


if __name__ == "__main__":
    main()
