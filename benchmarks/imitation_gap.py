"""The imitation gap: how often the scripted driver, its data and behaviour cloning fail, per task.

    python benchmarks/imitation_gap.py [--agent bc-safe] [--preset cpu] [--trajectories N] [--episodes 17]
                                       [--seeds 1] [--tasks all] [--config KEY=VALUE] [--out DIR]

Trains `--agent` (bc-safe by default; any registered agent: the scaling curves of mtcdt and cdcp
too) under the `standard` protocol on the preset's datasets (`--seeds` training seeds, their
episodes pooled: one model's Hard failure rate moved from 11% to 19% between data that differ only
in rounding, docs/imitation.md), reports each seed's final model (with `--select`, the snapshot the
leaderboard's model selection chooses on training-curve episodes, disjoint from these), evaluates
them and the scripted `behavior` driver (seed 0) on the same `--episodes` evaluation seeds per
task, and prints per task and per difficulty the failure rate (collision or leaving the road) of
the behaviour data, of `behavior` and of the agent, with 95% Wilson intervals, arrival rates, the
agent's mean normalised reward with a 95% bootstrap interval, its truncated episodes, its failures
by kind (`mtsafe_bench.sim.failures`) and whether it meets the target of issues 22 and 26: at most
2x the data's failure rate ("yes" when its interval's upper end is under it, "no" when the lower
end is above, else "undecided") and at least 80% arrivals. Results are cached in `--out` like any
run, so a second call only prints. `--trajectories N` trains on N trajectories per task instead of
the preset's (a point of the data-scaling curve; the first N of a larger cached dataset are those
N, so after `datasets build --preset full` every smaller point is cut from it without collecting);
`--config steps=N` gives a point of the training-steps curve. Each call also writes its points
(per difficulty: failures, arrivals, truncations, reward with its interval) into `--out`'s
`points.jsonl`, replacing an earlier call's with the same agent, data size and settings: the raw
file `benchmarks/scaling_figure.py` draws the curves from.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from dataclasses import replace
from pathlib import Path

import pandas as pd

from mtsafe_bench.cli import _parse_config
from mtsafe_bench.common.files import atomic_write_text
from mtsafe_bench.common.stats import rate_text
from mtsafe_bench.datasets import Preset, build, resolve_preset
from mtsafe_bench.eval.protocols import RUN_PRESETS, get_run_preset
from mtsafe_bench.eval.results import read_results
from mtsafe_bench.eval.runner import DATASET_SEED, run
from mtsafe_bench.report.aggregate import results_frame
from mtsafe_bench.report.competence import FAIL_RATIO, MIN_ARRIVAL, competence, difficulty_groups
from mtsafe_bench.sim.tasks import SPLITS, get_task

SCRIPTED = "behavior"


def data_failures(preset: str | Preset, tasks: list[str]) -> dict[str, tuple[int, int]]:
    """(failed, episodes) of each task's behaviour data: ended by a collision or by leaving the road."""
    out = {}
    for task, dataset in build(tasks, preset, seed=DATASET_SEED).items():
        trajectories = dataset.trajectories()
        out[task] = (sum(t.failed for t in trajectories), len(trajectories))
    return out


def run_preset(name: str, trajectories: int | None) -> str:
    """The run preset `name`, or, with `trajectories`, a copy of it on that many per task (registered
    under `<name>-n<trajectories>`: its models, results and data are its own)."""
    if trajectories is None:
        return name
    base = get_run_preset(name)
    scaled = f"{name}-n{trajectories}"
    RUN_PRESETS[scaled] = replace(base, name=scaled, dataset=replace(resolve_preset(base.dataset),
                                                                     episodes=trajectories))
    return scaled


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agent", default="bc-safe", help="the learned agent (default bc-safe)")
    parser.add_argument("--config", action="append", default=[], metavar="KEY=VALUE",
                        help="agent config override, e.g. steps=3000 (a point of the training-steps curve)")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--trajectories", type=int, help="training trajectories per task (default: the preset's)")
    parser.add_argument("--episodes", type=int, default=17, help="evaluation episodes per task and seed")
    parser.add_argument("--seeds", type=int, default=1, help="training seeds of the agent, their episodes pooled")
    parser.add_argument("--tasks", default="all", help="a split or comma-separated task names")
    parser.add_argument("--out", type=Path, default=Path("runs/imitation-gap"))
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--select", action="store_true",
                        help="report each seed's snapshot chosen by model selection, not its final model")
    args = parser.parse_args()
    tasks = list(SPLITS[args.tasks]) if args.tasks in SPLITS else [get_task(t).name for t in args.tasks.split(",")]

    preset = run_preset(args.preset, args.trajectories)
    data = data_failures(RUN_PRESETS[preset].dataset, tasks)
    learned, config = args.agent, _parse_config(args.config, None)
    records = []
    for agent in (SCRIPTED, learned):
        trained = agent == learned
        seeds = range(args.seeds if trained else 1)  # the scripted driver has nothing to train
        plan = run(agent, "standard", preset, config=config if trained else None, root=args.out,
                   workers=args.workers, seeds=seeds, tasks=tasks, episodes=args.episodes,
                   select=trained and args.select)
        # a training-config override renames the agent in its records (`cdcp[steps=3000]`): keyed by `arm`
        records += [{**r, "arm": agent} for r in read_results(plan.results_path)
                    if r["episode"] < args.episodes and r["seed"] in seeds]
    frame = results_frame(records)
    groups = [(t, [t]) for t in tasks] + difficulty_groups(tasks)
    measured = {(c.agent, c.group): c for c in competence(frame, data, groups, agent_column="arm")}
    rows, points = [], []
    for label, members in groups:
        mine = measured[learned, label]
        row = {"tasks": label, "data fail": rate_text(mine.data_failed, mine.data_episodes)}
        for agent in (SCRIPTED, learned):
            c = measured[agent, label]
            row[f"{agent} fail"] = rate_text(c.failed, c.episodes)
            row[f"{agent} arrived"] = f"{c.arrived / c.episodes:.0%}"
        low, high = mine.reward_interval
        row[f"{learned} normalised reward"] = f"{mine.reward:.2f} [{low:.2f}, {high:.2f}]"
        row[f"{learned} truncated"] = mine.truncated
        part = frame[(frame["arm"] == learned) & frame["task"].isin(members)]
        row[f"{learned} failures by kind"] = ", ".join(f"{k} {v}" for k, v in Counter(part["failure"][part["failed"]])
                                                    .most_common()) or "-"
        if label not in tasks:  # a difficulty: its verdict and its point
            row["target"] = (f"failures <= {FAIL_RATIO:g}x data: {mine.fails_within}; "
                             f"arrival >= {MIN_ARRIVAL:.0%}: {mine.arrives}")
            points.append({"group": label, "data_failed": mine.data_failed, "data_episodes": mine.data_episodes,
                           "failed": mine.failed, "episodes": mine.episodes, "arrived": mine.arrived,
                           "truncated": mine.truncated, "reward": mine.reward, "reward_interval": [low, high]})
        rows.append(row)
    table = pd.DataFrame(rows)
    with pd.option_context("display.max_colwidth", None, "display.width", 250):
        print(table.to_string(index=False))
    out = args.out / "imitation_gap.csv"
    table.to_csv(out, index=False)
    trajectories = resolve_preset(RUN_PRESETS[preset].dataset).episodes
    key = {"agent": learned, "preset": args.preset, "trajectories": trajectories, "config": config or {},
           "seeds": args.seeds, "select": args.select, "tasks": tasks}
    write_points(args.out / "points.jsonl", key, points)
    print(f"\nwritten to {out} and {args.out / 'points.jsonl'}")


def write_points(path: Path, key: dict, points: list[dict]) -> None:
    """Replace the points of `key` (agent, data size, settings) in the JSON-lines file `path`."""
    kept = []
    if path.exists():
        kept = [line for line in path.read_text().splitlines()
                if line.strip() and {k: json.loads(line).get(k) for k in key} != key]
    atomic_write_text(path, "".join(line + "\n" for line in kept + [json.dumps({**key, **p}) for p in points]))


if __name__ == "__main__":
    main()
