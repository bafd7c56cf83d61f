"""The `mtsafe-bench` command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mtsafe_bench.common.files import atomic_write_text, writable_folder
from mtsafe_bench.common.parallel import default_workers
from mtsafe_bench.eval.agent import AgentError
from mtsafe_bench.sim.tasks import SPLITS, TASKS, UnknownTaskError, get_split, get_task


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

    from mtsafe_bench.sim.drivers import PRESETS, drive_episodes

    tasks = _resolve_tasks(args.tasks)
    writable_folder(args.out, "--out")
    drivers = list(PRESETS) if args.driver == "both" else [args.driver]
    jobs = [(t, d, args.seed + e) for t in tasks for d in drivers for e in range(args.episodes)]
    frame = pd.DataFrame(drive_episodes(jobs, workers=args.workers))
    summary = (frame.groupby(["task", "driver"], sort=False)[["reward", "cost", "length", "arrived", "crashed"]]
               .mean().round(2).reset_index())
    print(summary.to_string(index=False))
    path = atomic_write_text(Path(args.out) / "scripted_drivers.csv", frame.to_csv(index=False))
    print(f"\nper-episode results written to {path}")
    return 0


def _data_folder() -> Path:
    """The dataset cache, checked writable before any episode is collected."""
    from mtsafe_bench.datasets.store import data_dir

    return writable_folder(data_dir(), "data folder (MTSAFE_DATA_DIR)")


def _dataset_request(args: argparse.Namespace) -> list[str]:
    """The tasks of a `datasets` command, with its preset and the data folder checked first."""
    from mtsafe_bench.datasets import resolve_preset

    tasks = _resolve_tasks(args.tasks)
    resolve_preset(args.preset)
    _data_folder()
    return tasks


def _datasets_build(args: argparse.Namespace) -> int:
    from mtsafe_bench.datasets import build
    from mtsafe_bench.datasets.cards import statistics
    from mtsafe_bench.datasets.store import data_dir

    tasks = _dataset_request(args)
    datasets = build(tasks, args.preset, seed=args.seed, workers=args.workers, force=args.force)
    print(statistics(datasets).round(2).to_string(index=False))
    print(f"\ncached in {data_dir()}")
    return 0


def _datasets_describe(args: argparse.Namespace) -> int:
    from mtsafe_bench.datasets import build
    from mtsafe_bench.datasets.cards import radar_figure, scatter_figure, statistics

    tasks = _dataset_request(args)
    out, tag = writable_folder(args.out, "--out"), f"{args.preset}-s{args.seed}"
    datasets = build(tasks, args.preset, seed=args.seed, workers=args.workers)
    table = statistics(datasets)
    print(table.round(2).to_string(index=False))
    csv = atomic_write_text(out / f"dataset_cards_{tag}.csv", table.to_csv(index=False))
    print(f"\ntable written to {csv}")
    for path in (scatter_figure(datasets, out / "figures" / f"dataset_scatter_{tag}.png"),
                 radar_figure(table, out / "figures" / f"dataset_radar_{tag}.png")):
        print(f"figure written to {path}")
    return 0


def _datasets_export(args: argparse.Namespace) -> int:
    from mtsafe_bench.datasets import build
    from mtsafe_bench.datasets.minari_export import export_minari

    datasets = build(_dataset_request(args), args.preset, seed=args.seed, workers=args.workers)
    for task, dataset in datasets.items():
        print(f"{task}: exported as Minari dataset {export_minari(dataset, args.preset, args.seed)}")
    return 0


def _agents_command(args: argparse.Namespace) -> int:
    from mtsafe_bench.eval.registry import available_agents

    for name, entry in available_agents().items():
        variant = f" (= {entry.cls.name} with {entry.overrides})" if entry.overrides else ""
        print(f"{name:18s} {entry.summary}{variant}  [{entry.origin}]")
    return 0


def _protocols_command(args: argparse.Namespace) -> int:
    import pandas as pd

    from mtsafe_bench.eval.protocols import PROTOCOLS, RUN_PRESETS

    rows = [{"protocol": p.name, "paper": p.paper_table, "train": p.train_split, "evaluate": p.eval_split,
             "thresholds": ", ".join(f"{t:g}" for t in p.thresholds), "seeds x episodes": f"{p.seeds} x {p.episodes}",
             "few-shot k": p.fewshot_k or "", "description": p.description} for p in PROTOCOLS.values()]
    print(pd.DataFrame(rows).to_string(index=False))
    print("\nrun presets (scale):")
    rows = [{"preset": r.name, "datasets": r.dataset, "agent preset": r.agent,
             "seeds": r.seeds or "protocol's", "episodes": r.episodes or "protocol's",
             "max steps": r.max_steps or "horizon"} for r in RUN_PRESETS.values()]
    print(pd.DataFrame(rows).to_string(index=False))
    return 0


def _parse_config(items: list[str], path: str | None) -> dict:
    """`--config key=value` pairs (values parsed as JSON, else kept as text) over `--config-file`."""
    import json

    config: dict = {}
    if path:
        try:
            config = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as error:
            raise ValueError(f"cannot read config file {path}: {error}") from error
        if not isinstance(config, dict):
            raise ValueError(f"config file {path} must hold a JSON object")
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"malformed --config {item!r}; expected key=value")
        try:
            config[key] = json.loads(value)
        except json.JSONDecodeError:
            config[key] = value
    return config


def _run_command(args: argparse.Namespace) -> int:
    from mtsafe_bench.eval.protocols import get_protocol, get_run_preset
    from mtsafe_bench.eval.registry import get_agent

    get_protocol(args.protocol), get_run_preset(args.preset)  # the names first, before the heavy imports
    for agent in args.agent:
        get_agent(agent)
    from mtsafe_bench.eval.results import read_results
    from mtsafe_bench.eval.runner import plan_run, run
    from mtsafe_bench.report.aggregate import results_frame
    from mtsafe_bench.report.leaderboard import build_leaderboard, tables

    config = _parse_config(args.config, args.config_file)
    tasks = _resolve_tasks(args.tasks) if args.tasks else None
    for agent in args.agent:  # every name, key and value, before any work
        root = plan_run(agent, args.protocol, args.preset, config, Path(args.out) if args.out else None, tasks).root
    _positive(args, "seeds", "episodes", "workers")
    root = writable_folder(root, "--out")
    _data_folder()
    published = _published(args)
    seeds = range(args.seeds) if args.seeds else None
    plans = [run(agent, args.protocol, args.preset, config, root=root, workers=args.workers, tasks=tasks,
                 episodes=args.episodes, seeds=seeds, select=args.select, tune=args.tune, train_only=args.train_only)
             for agent in args.agent]
    if args.train_only:
        for plan in plans:
            for seed in seeds if seeds is not None else range(plan.seeds):
                print(f"trained {plan.label} seed {seed}: {plan.model_dir(seed) / 'model'}")
        return 0
    new = [r for plan in plans for r in read_results(plan.results_path)]
    if published:
        from mtsafe_bench.report.compare import beside

        compared = [r for source, records in published.items() for r in beside(new, records, args.protocol, source)]
        frame = results_frame(new + compared)
        for markdown, _, _ in tables(frame).values():
            print(markdown)
        board = root / "compared"
        written = build_leaderboard(new + compared, board)
        print(f"leaderboard ({len(written)} tables and figures: this run beside {', '.join(published)}): {board}")
        return 0
    frame = results_frame(new)
    for markdown, _, _ in tables(frame).values():
        print(markdown)
    board = plans[0].root / "leaderboard"
    written = build_leaderboard(plans[0].root / "results" / args.protocol, board)
    print(f"results: {', '.join(str(p.results_path) for p in plans)}")
    print(f"leaderboard ({len(written)} tables and figures of every agent run under this preset): {board}")
    return 0


def _published(args: argparse.Namespace) -> dict[str, list[dict]]:
    """The records of each `--compare` folder, checked against this run's design before any work."""
    from mtsafe_bench.datasets import GENERATOR_VERSION
    from mtsafe_bench.eval.results import read_results
    from mtsafe_bench.report.compare import check_design

    published = {}
    for source in args.compare:
        if not Path(source).exists():
            raise ValueError(f"--compare {source!r} does not exist (a results folder, e.g. leaderboard/raw)")
        records = read_results(Path(source))
        check_design(records, args.protocol, args.preset, GENERATOR_VERSION, source)
        published[source] = records
    return published


def _reproduce_command(args: argparse.Namespace) -> int:
    from mtsafe_bench.repro.estimates import estimate_seconds
    from mtsafe_bench.repro.experiments import EXPERIMENTS
    from mtsafe_bench.repro.front_page import build_reproduction
    from mtsafe_bench.repro.jobs import plan_jobs
    from mtsafe_bench.repro.reproduce import TimeBudget, reproduce

    experiments = args.only.split(",") if args.only else None
    agents = args.agents.split(",") if args.agents else None
    jobs = plan_jobs(args.preset, experiments, agents, args.seeds)
    _positive(args, "seeds", "workers")
    TimeBudget.check(args.hours)
    root = Path(args.out or Path("runs") / f"reproduce-{args.preset}")
    if not args.dry_run:
        root = writable_folder(root, "--out")
        writable_folder(args.leaderboard or root / "leaderboard", "--leaderboard")
        if not args.tables_only:
            _data_folder()
    if args.dry_run:
        from mtsafe_bench.eval.results import cpu_model, read_results
        from mtsafe_bench.repro.estimates import RECENT_JOBS, episode_lengths, job_factor, machine_factor
        from mtsafe_bench.repro.jobs import JOB_LOG
        from mtsafe_bench.repro.records import finished_jobs

        jobs_log = read_results(root / JOB_LOG)
        done = finished_jobs(jobs, args.preset, jobs_log)
        factor, timed = machine_factor(jobs_log, cpu_model())
        lengths = episode_lengths(root)
        total = {"train_s": 0.0, "eval_s": 0.0}
        for job in jobs:
            used = ", ".join(f"{e} ({p})" for e, p in job.evaluations)
            if job.label in done:
                print(f"{job.label:42s} finished{'':37s}for {used}")
                continue
            own = job_factor(jobs_log, job.label)
            cost = {k: v * own for k, v in estimate_seconds(job, args.preset, root, lengths).items()}
            total = {k: total[k] + cost[k] for k in total}
            print(f"{job.label:42s} train ~{cost['train_s'] / 60:6.1f} min  evaluate ~{cost['eval_s'] / 60:6.1f} min"
                  f"  for {used}")
        hours = (total["train_s"] + total["eval_s"]) / 3600
        scaled = (f"; scaled by how the latest finished jobs on this CPU ({cpu_model()}) did against their "
                  f"estimates: each agent class by its own latest {RECENT_JOBS} where it has some, else by the "
                  f"latest {timed} of all (x {factor:.2f})" if timed
                  else f"; no finished job on this CPU ({cpu_model()}) to scale them by yet")
        head = f"\n{len(jobs)} jobs of {len(experiments or EXPERIMENTS)} experiments"
        if len(done) == len(jobs):
            print(f"{head}, all finished: nothing left to run (`--tables-only` rebuilds the tables)")
        else:
            print(f"{head}, {len(done)} finished; the rest estimated {hours:.1f} h of one core "
                  f"(~{hours / max(args.workers, 1):.1f} h on {args.workers} workers{scaled}); trained models under "
                  f"{root} are not trained again, finished episodes are skipped")
        from mtsafe_bench.repro.front_page import power_lines

        print("\n" + "\n".join(power_lines(root, args.preset)))
        return 0
    if not args.tables_only:
        reproduce(args.preset, root, args.workers, args.backend, args.address, experiments, agents, args.seeds,
                  hours=args.hours)
    written = build_reproduction(root, Path(args.leaderboard or root / "leaderboard"), args.preset, experiments)
    print(f"{len(written)} tables and figures written under {args.leaderboard or root / 'leaderboard'}")
    return 0


def _leaderboard_command(args: argparse.Namespace) -> int:
    from mtsafe_bench.report.leaderboard import build_leaderboard

    if not Path(args.results).exists():
        raise ValueError(f"--results {args.results!r} does not exist (a results folder or .jsonl file)")
    writable_folder(args.out, "--out")
    from mtsafe_bench.report.page import build_page

    for path in [*build_leaderboard(Path(args.results), Path(args.out), figures=not args.no_figures),
                 build_page(Path(args.out))]:
        print(f"written {path}")
    return 0


def _positive(args: argparse.Namespace, *names: str) -> None:
    """Counts given on the command line are at least 1."""
    for name in names:
        value = getattr(args, name, None)
        if value is not None and value < 1:
            raise ValueError(f"--{name} must be at least 1, got {value}")


def _add_dataset_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tasks", default="all", help="a split (all, seen, unseen) or comma-separated task names")
    p.add_argument("--preset", default="quick", help="dataset preset: tiny, quick, cpu, full")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=default_workers(), help="parallel processes")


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
    p.add_argument("--workers", type=int, default=default_workers(), help="parallel processes")
    p.add_argument("--out", default="results", help="folder for the per-episode CSV")
    p.set_defaults(func=_drive_command)

    p = sub.add_parser("datasets", help="build, describe or export the offline datasets")
    dsub = p.add_subparsers(dest="datasets_command", required=True)
    q = dsub.add_parser("build", help="collect (or load from the cache) the datasets and expert pools")
    _add_dataset_arguments(q)
    q.add_argument("--force", action="store_true", help="rebuild even if a valid cache exists")
    q.set_defaults(func=_datasets_build)
    q = dsub.add_parser("describe", help="dataset cards: statistics per task and figures")
    _add_dataset_arguments(q)
    q.add_argument("--out", default="leaderboard", help="folder for the table (figures go to its figures/)")
    q.set_defaults(func=_datasets_describe)
    q = dsub.add_parser("export", help="export the datasets (Minari, with cost in the step infos)")
    _add_dataset_arguments(q)
    q.add_argument("--format", default="minari", choices=["minari"])
    q.set_defaults(func=_datasets_export)
    p = sub.add_parser("agents", help="list the registered agents (built-in and from installed packages)")
    p.set_defaults(func=_agents_command)
    p = sub.add_parser("protocols", help="list the evaluation protocols and run presets")
    p.set_defaults(func=_protocols_command)
    p = sub.add_parser("run", help="train and evaluate agents under a protocol, then print the leaderboard")
    p.add_argument("--agent", nargs="+", required=True, help="registered names or module:Class")
    p.add_argument("--protocol", default="standard")
    p.add_argument("--preset", default="quick", help="run preset: tiny, quick, cpu, paper")
    p.add_argument("--config", action="append", default=[], metavar="KEY=VALUE", help="agent config override")
    p.add_argument("--config-file", help="JSON object of agent config overrides")
    p.add_argument("--tasks", help="train and evaluate on a subset (its models kept apart from the full "
                                   "protocol's): a split or comma-separated task names")
    p.add_argument("--seeds", type=int, help="training seeds (default: the preset's)")
    p.add_argument("--episodes", type=int, help="evaluation episodes per task and threshold (default: the preset's)")
    p.add_argument("--out", help="run folder (default runs/<preset>)")
    p.add_argument("--workers", type=int, default=default_workers(), help="parallel processes")
    p.add_argument("--select", action="store_true",
                   help="evaluate every training snapshot (the training curves) and report each seed's best")
    p.add_argument("--tune", action="store_true",
                   help="choose each seed's evaluation-only settings among the agent's candidates on validation "
                        "episodes of its training tasks (the same budget for every agent), and report those")
    p.add_argument("--train-only", action="store_true",
                   help="train the seeds' models and evaluate nothing (for benchmarks/validate.py's design questions)")
    p.add_argument("--compare", action="append", default=[], metavar="RESULTS",
                   help="put this run's rows beside the results in RESULTS (e.g. leaderboard/raw) of the same "
                        "protocol, preset, data and episodes, without retraining those agents")
    p.set_defaults(func=_run_command)
    p = sub.add_parser("reproduce", help="run the paper's experiments (Tables I-IV, ablations, p_beta) as jobs")
    p.add_argument("--preset", default="smoke", help="smoke (toy size, minutes), cpu (2 cores, hours), paper (GPU)")
    p.add_argument("--only", help="comma-separated experiments: tables, thresholds, fewshot, ablations, p_beta")
    p.add_argument("--agents", help="comma-separated agents to keep (default: every agent of the experiments)")
    p.add_argument("--seeds", type=int, help="training seeds (default: the preset's)")
    p.add_argument("--dry-run", action="store_true", help="list the jobs and their estimated cost, run nothing")
    p.add_argument("--tables-only", action="store_true",
                   help="build the leaderboard from the results finished so far, run nothing")
    p.add_argument("--backend", default="local", choices=["local", "ray"])
    p.add_argument("--address", help="ray: the address of an existing cluster (default: a local Ray instance)")
    p.add_argument("--workers", type=int, default=default_workers(), help="local: parallel jobs")
    p.add_argument("--out", help="run folder (default runs/reproduce-<preset>)")
    p.add_argument("--leaderboard", help="where the tables go (default <out>/leaderboard)")
    p.add_argument("--hours", type=float, help="local: start only the jobs expected to finish within this many hours "
                                               "(estimates scaled by this CPU's finished jobs); run again to go on")
    p.set_defaults(func=_reproduce_command)
    p = sub.add_parser("leaderboard", help="build the tables and figures from results files")
    p.add_argument("--results", default="runs/quick/results", help="a results folder or .jsonl file")
    p.add_argument("--out", default="leaderboard")
    p.add_argument("--no-figures", action="store_true")
    p.set_defaults(func=_leaderboard_command)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (UnknownTaskError, AgentError, ValueError, OSError) as error:
        print(f"mtsafe-bench: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
