"""The `mtsafe-bench` command line."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from mtsafe_bench.tasks import SPLITS, TASKS, UnknownTaskError, get_split, get_task


def _tasks_command(args: argparse.Namespace) -> int:
    import pandas as pd

    rows = [
        {"task": t.name, "split": "unseen" if t.name in SPLITS["unseen"] else "seen", "scenario": t.scenario,
         "density": t.density, "threshold": t.cost_threshold, "horizon": t.horizon, "gym id": t.env_id}
        for t in TASKS.values()
    ]
    print(pd.DataFrame(rows).to_string(index=False))
    if args.descriptions:
        print()
        for t in TASKS.values():
            print(f"{t.name}: {t.description}")
    return 0


def _resolve_tasks(names: str) -> list[str]:
    if names in SPLITS:
        return [t.name for t in get_split(names)]
    return [get_task(n.strip()).name for n in names.split(",") if n.strip()]


def _drive_command(args: argparse.Namespace) -> int:
    import pandas as pd

    from mtsafe_bench.drivers import PRESETS, drive_episodes

    tasks = _resolve_tasks(args.tasks)
    drivers = list(PRESETS) if args.driver == "both" else [args.driver]
    jobs = [(t, d, args.seed + e) for t in tasks for d in drivers for e in range(args.episodes)]
    frame = pd.DataFrame(drive_episodes(jobs, workers=args.workers))
    summary = (frame.groupby(["task", "driver"], sort=False)[["reward", "cost", "length", "arrived", "crashed"]]
               .mean().round(2).reset_index())
    print(summary.to_string(index=False))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "scripted_drivers.csv"
    tmp = path.with_suffix(".csv.tmp")
    frame.to_csv(tmp, index=False)
    os.replace(tmp, path)
    print(f"\nper-episode results written to {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mtsafe-bench", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("tasks", help="list the nine tasks and their splits")
    p.add_argument("--descriptions", action="store_true", help="also print each task's text description")
    p.set_defaults(func=_tasks_command)
    p = sub.add_parser("drive", help="drive tasks with the scripted cautious/aggressive drivers")
    p.add_argument("--tasks", default="all", help="a split (all, seen, unseen) or comma-separated task names")
    p.add_argument("--driver", default="both", choices=["both", "cautious", "aggressive"])
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="parallel processes")
    p.add_argument("--out", default="results", help="folder for the per-episode CSV")
    p.set_defaults(func=_drive_command)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except UnknownTaskError as error:
        print(f"mtsafe-bench: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
