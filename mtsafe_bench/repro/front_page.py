"""The published reproduction: one leaderboard folder per experiment from the raw records, the raw
records copied beside them, and the front page (`README.md`) with the paper's claims beside ours,
the agents' competence, the selected models, how the results were made and the power of the design."""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mtsafe_bench.eval.protocols import get_run_preset
from mtsafe_bench.repro.estimates import (
    EPISODE_STEPS,
    EVAL_STEP_SECONDS,
    busy_seconds,
    episode_lengths,
    machine_factor,
    machines_line,
)
from mtsafe_bench.repro.experiments import EXPERIMENTS
from mtsafe_bench.repro.jobs import (
    ACTIVITY_LOG,
    DATA_CARDS,
    JOB_LOG,
    RAW_FOLDER,
    REPRODUCE_PRESETS,
    data_failures,
    experiment_episodes,
    experiment_seeds,
    job_plan,
    plan_jobs,
    utc_now,
    utc_time,
)
from mtsafe_bench.repro.records import ExperimentRecords, experiment_records, finished_jobs, match_experiment

if TYPE_CHECKING:
    from mtsafe_bench.common.stats import Needed


# the power lines call a claim out of reach past this many times its episodes per task: the estimate
# sits so near the boundary that no affordable run decides it
OUT_OF_REACH = 100


def build_reproduction(root: Path, out: Path, preset: str, experiments: Sequence[str] | None = None) -> list[Path]:
    """One leaderboard folder per experiment, from the raw results under `root` only: its protocol's
    records of its agents (and their training curves); then `README.md` with the paper's claims
    beside ours (`mtsafe_bench.repro.claims`) and how the results were made."""
    from mtsafe_bench.eval.results import read_results
    from mtsafe_bench.report.leaderboard import build_leaderboard

    records = read_results(Path(root) / "results")
    written: list[Path] = []
    for name in experiments or EXPERIMENTS:
        experiment = EXPERIMENTS[name]
        # the folder is generated whole: what an earlier build wrote from superseded results goes
        shutil.rmtree(Path(out) / name, ignore_errors=True)
        # curves are shared by the protocols of one model: show them under this experiment's protocol
        chosen = [{**r, "protocol": experiment.protocol} for r in experiment_records(records, name, preset)]
        if any("train_step" not in r for r in chosen):
            written += build_leaderboard(chosen, Path(out) / name)
    written += publish_raw_records(root, out)
    readme = Path(out) / "README.md"
    # every file of the folder, the dataset cards of `datasets describe` too (the raw records in one line)
    files = [p.relative_to(out) for p in Path(out).rglob("*")
             if p.is_file() and p != readme and p.relative_to(out).parts[0] != RAW_FOLDER]
    readme.write_text(reproduction_readme(root, preset, records, files))
    from mtsafe_bench.report.page import build_page

    page = build_page(Path(out), f"mtsafe-bench: reproduction of the paper ({preset} preset)")
    return [*written, readme, page]


def publish_raw_records(root: Path, out: Path) -> list[Path]:
    """Copy the run's raw records (its results and tuning files, job log and heartbeats; no models)
    to `<out>/raw`, replacing what an earlier build put there. Why: a run folder lives on one machine,
    the published folder in the repository. From the copy anyone rebuilds the tables
    (`reproduce --out <out>/raw --tables-only`), and a run on a fresh machine resumes from it (copy
    it into the run folder): every finished job and episode is kept, only a job stopped part-way
    trains again, its checkpoints being left behind."""
    from mtsafe_bench.common.files import atomic_write

    target = Path(out) / RAW_FOLDER
    if Path(root).resolve() == target.resolve():
        return []  # rebuilding from the published records themselves
    sources = [*sorted((Path(root) / "results").rglob("*.jsonl")), *sorted((Path(root) / "tuning").glob("*.jsonl")),
               Path(root) / JOB_LOG, Path(root) / ACTIVITY_LOG, Path(root) / DATA_CARDS]
    shutil.rmtree(target, ignore_errors=True)
    copied = []
    for source in (s for s in sources if s.exists()):
        destination = target / source.relative_to(root)
        atomic_write(destination, lambda handle, source=source: handle.write(source.read_bytes()))
        copied.append(destination)
    return copied


def reproduction_readme(root: Path, preset: str, records: list[dict[str, Any]], files: Sequence[Path]) -> str:
    """The published reproduction's front page, every number from the results and the job log."""
    import os
    import platform

    from mtsafe_bench.datasets import GENERATOR_VERSION
    from mtsafe_bench.eval.results import read_results
    from mtsafe_bench.repro.claims import RULE_TEXT, Results, claims_markdown, experiment_frames

    jobs_log = read_results(Path(root) / JOB_LOG)
    activity = read_results(Path(root) / ACTIVITY_LOG)
    planned = plan_jobs(preset)
    done = finished_jobs(planned, preset, jobs_log, older=True)
    versions = sorted({r.get("code_version", "?") for r in records} | {j.get("code_version", "?") for j in jobs_log})
    matched = {name: match_experiment(records, name, preset) for name in EXPERIMENTS}
    # few-shot models selected on the unseen tasks: shown in their folder, never decide a claim
    leaky = {name for name, m in matched.items() if m.selected_on_unseen}
    by_experiment = {name: m.records for name, m in matched.items()}
    results = Results(experiment_frames({name: r for name, r in by_experiment.items() if name not in leaky}))
    complete = {name for name in EXPERIMENTS if {j.label for j in plan_jobs(preset, [name])} <= done}
    job_hours = sum(j.get("seconds", 0.0) for j in jobs_log) / 3600
    wall_hours = busy_seconds(jobs_log, activity) / 3600
    lines = [
        f"# Reproduction of the paper's experiments (`{preset}` preset)",
        "",
        "Generated by `mtsafe-bench reproduce` from the raw results only; nothing here is typed by hand.",
        "",
        f"- command: `mtsafe-bench reproduce --preset {preset} --leaderboard <this folder>`",
        f"- machine: {platform.machine()} {platform.system()}, {os.cpu_count()} CPU cores; the finished jobs ran on "
        + machines_line(jobs_log),
        f"- generated: {utc_now()}",
        f"- code versions of the results: {', '.join(versions) or 'none'}",
        f"- jobs finished: {len(done & {j.label for j in planned})} of {len(planned)}; "
        f"wall time {wall_hours:.1f} h (while any job ran, over every run that resumed it"
        + (f"; from {utc_time(min(a['beat_unix'] for a in activity))} on by the jobs' heartbeats, which count "
           "stopped jobs and leave pauses out" if activity else "")
        + f"); job time of the finished jobs {job_hours:.1f} h",
        "- evaluation design of the results (training seeds x episodes per seed, task"
        + " and threshold where there are several): " + "; ".join(
            f"{name} {design_text(m.records) or 'none yet'}" for name, m in matched.items())
        + "; of a run now: " + "; ".join(
            f"{name} {experiment_seeds(name, preset)} x {experiment_episodes(name, preset)}" for name in EXPERIMENTS),
        "- data generator of the results: " + "; ".join(
            f"{name} version {m.generator_version}" for name, m in matched.items() if m.records)
        + f" (the current generator is version {GENERATOR_VERSION}: these results are of older data)"
        * any(m.records and m.generator_version != GENERATOR_VERSION for m in matched.values()),
        *tuning_lines(matched, preset),
        "",
        "## The paper's claims and ours",
        "",
        RULE_TEXT,
        "Model selection (each seed's best snapshot) reads evaluations of the training tasks only, on episodes",
        "disjoint from the reported ones: the unseen tasks of Table IV never choose a model.",
        "",
        "Quantities are Mean rows (per seed and episode, the average over the tasks) or paired differences of",
        "them; the threshold is 25 unless a claim names others. \"(partial)\": decided on the results",
        "finished so far, before all of the experiment's jobs have.",
        "",
        claims_markdown(results, complete, void={name: LEAKY_SELECTION for name in leaky}),
        *competence_lines(root, preset, by_experiment["tables"], matched["tables"].generator_version),
        *selection_lines(by_experiment),
        "## Files",
        "",
        "One folder per experiment (its tables, per-task figures and training curves, from",
        "`mtsafe_bench.report.leaderboard`); `dataset_cards_*` and `figures/dataset_*` come from",
        "`mtsafe-bench datasets describe --preset {quick,cpu} --out leaderboard`.",
        "",
        *[f"- `{path}`" for path in sorted(files)],
        f"- `{RAW_FOLDER}/`: the raw results all of these are built from, {len(records)} records of "
        f"{len(list((Path(root) / 'results').rglob('*.jsonl')))} results files, with the job log and the heartbeats "
        f"(`mtsafe-bench reproduce --preset {preset} --out {RAW_FOLDER} --leaderboard <another folder> --tables-only` "
        "builds the same folder again; a run resumes from a copy of it, docs/protocols.md)",
        "",
    ]
    return "\n".join(lines)


def competence_lines(root: Path, preset: str, records: list[dict[str, Any]], generator_version: int) -> list[str]:
    """Tables I-II's agents against their data, per difficulty (`mtsafe_bench.report.competence`);
    nothing for results without their data's cards (an older generator's)."""
    from mtsafe_bench.report.aggregate import results_frame
    from mtsafe_bench.report.competence import FAIL_RATIO, competence, competence_markdown, difficulty_groups
    from mtsafe_bench.report.order import agent_order
    from mtsafe_bench.sim.tasks import TASKS

    reported = [r for r in records if "train_step" not in r]
    data = data_failures(root, preset, generator_version) if reported else None
    if data is None:
        return []
    frame = results_frame(reported)
    frame = frame.set_index("agent").loc[agent_order(frame["agent"].unique())].reset_index()
    rows = competence(frame, data, difficulty_groups(list(TASKS)))
    return ["## Competence: Tables I-II's agents against their data", "",
            f"Per difficulty, at threshold 25: an agent should fail (collide or leave the road) at most {FAIL_RATIO:g}",
            "times as often as the behaviour data it learned from, arrive, not stand until the 1000-step horizon",
            "(truncated), and earn a mean normalised reward above 0 (DSRL's normalisation, 0 the data's worst",
            "episode, 1 its best). Each verdict is decided by its interval (Wilson's for rates, the bootstrap",
            "over seeds and episodes for the reward).", "", competence_markdown(rows)]


LEAKY_SELECTION = ("void: its models were selected on evaluations of the unseen tasks it reports (the rule "
                   "before 2026-12-16); its tables stay in its folder for the record")
# What was tuned of the untuned results' evaluation-only settings (`Agent.EVAL_KEYS`), before every
# agent had the tuning step's budget (results of generators before 7; docs/protocols.md, "Tuning").
UNTUNED = {
    "cdcp": "kappa, eta_R, eta_C: 10 settings on one model (seed 0), 18 episodes each (2 per task), episode "
            "numbers from 1000 (the selection's, disjoint from the reported ones)",
    "cmtdiff": "eta_R, eta_C taken from CDCP's tuning; its guidance w untuned (MTDiff's 1.2)",
    "cmtdd": "eta_R, eta_C taken from CDCP's tuning; its guidance w untuned (DD's 1.2)",
    "mtcdt": "none (target return: its default)",
    "mtcoptidice": "none", "mtcpq": "none",
}


def tuning_lines(matched: dict[str, ExperimentRecords], preset: str) -> list[str]:
    """What was tuned per agent: the tuning step's grids for tuned results (one line per grid
    version the experiments' results were tuned with), `UNTUNED` for the others."""
    from dataclasses import replace

    from mtsafe_bench.eval.tuning import BUDGETS, GRID_VERSION, TUNING_EPISODES_FROM

    lines = []
    tuned = {name: m.tuning_version or GRID_VERSION for name, m in matched.items() if m.records and m.tuned}
    if tuned or not any(m.records for m in matched.values()):
        run_preset = get_run_preset(REPRODUCE_PRESETS[preset])
        versions = sorted(set(tuned.values()) or {GRID_VERSION}, reverse=True)
        for version in versions:
            grids: dict[str, str] = {}
            for name, experiment in EXPERIMENTS.items():
                if tuned and tuned.get(name) != version:
                    continue
                for agent, config in experiment.entries:
                    plan = replace(job_plan(agent, dict(config), experiment.protocol, preset), tuning_version=version)
                    keys = sorted({k for setting in plan.tuning_grid for k in setting})
                    grids.setdefault(agent, ", ".join(keys) or "nothing evaluation-only")
            scope = f" of {', '.join(n for n, v in tuned.items() if v == version)}" if len(versions) > 1 else ""
            older = "" if version == GRID_VERSION else (f"; an older grid than today's {BUDGETS[GRID_VERSION]} "
                                                         "(docs/protocols.md, \"Tuning of evaluation-only settings\")")
            lines.append(f"- tuning of evaluation-only settings{scope}, one budget for every agent "
                         f"(`mtsafe_bench.eval.tuning`, grid version {version}): per seed, {BUDGETS[version]} "
                         f"candidate settings (the preset's own first{older}) on the reported model, "
                         f"{run_preset.tuning_episodes} episode(s) per training task each, episode numbers from "
                         f"{TUNING_EPISODES_FROM} (disjoint from the reported and the selection's); the best-rewarded "
                         "within the threshold, else the preset's own. Tuned per agent: "
                         + "; ".join(f"{agent}: {what}" for agent, what in grids.items()))
    untuned = [name for name, m in matched.items() if m.records and not m.tuned]
    if untuned:
        lines.append(f"- tuning of evaluation-only settings in {', '.join(untuned)} (results from before every agent "
                     "had the same budget; a comparison should weigh it): "
                     + "; ".join(f"{agent}: {what}" for agent, what in UNTUNED.items()))
    return lines


def power_lines(root: Path, preset: str) -> list[str]:
    """Per claim, from the raw records under `root` (the last run): its verdict, the episodes per task
    it rests on, and how many would decide an undecided one at the same estimates and spread, with
    the evaluation time that would take for one arm of the comparison."""
    from mtsafe_bench.eval.results import cpu_model, read_results
    from mtsafe_bench.repro.claims import Results, decisions, experiment_frames
    from mtsafe_bench.sim.tasks import TASKS

    records = read_results(Path(root) / "results") if (Path(root) / "results").exists() else []
    if not records:
        return [f"no results under {root} yet: the power of the design is printed once it has some"]
    matched = {name: match_experiment(records, name, preset) for name in EXPERIMENTS}
    results = Results(experiment_frames({n: m.records for n, m in matched.items() if not m.selected_on_unseen}))
    lines = [f"power, from the {len(records)} records under {root}:"]
    # every claim has a CDCP arm: its episodes' mean length, and its step time as this CPU runs it
    jobs_log = read_results(Path(root) / JOB_LOG) if (Path(root) / JOB_LOG).exists() else []
    episode_cost = (episode_lengths(root).get("CDCPAgent", EPISODE_STEPS) * EVAL_STEP_SECONDS["CDCPAgent"]
                    * machine_factor(jobs_log, cpu_model(), "CDCPAgent")[0])
    for claim, decision in decisions(results):
        if matched[claim.experiment].selected_on_unseen:
            lines.append(f"  {claim.experiment:10s} {claim.paper[:60]:60s} void: its models were selected on the "
                         "unseen tasks (old rule)")
            continue
        if isinstance(decision, LookupError):
            lines.append(f"  {claim.experiment:10s} {claim.paper[:60]:60s} no results")
            continue
        now = min(t.estimate.episodes for t in decision.tests)
        extra = power_text(decision.needed(), now, len(TASKS) * episode_cost)
        lines.append(f"  {claim.experiment:10s} {claim.paper[:60]:60s} {decision.verdict:9s} on {now} episodes per "
                     f"task{extra}")
    return lines


def power_text(needed: Needed | None, now: int, seconds_per_episode_per_task: float) -> str:
    """What deciding a claim would take: nothing for a decided one, the episodes per task and the
    time of one arm's extra episodes, or the training seeds where more episodes would not do, or
    "out of reach" where no affordable run decides it."""
    if needed is None:
        return ""
    if needed.episodes is None or needed.episodes > OUT_OF_REACH * now:
        why = ("the training seeds disagree" if needed.episodes is None
               else f"~{needed.episodes:.2g} episodes: the estimate sits near the boundary")
        if needed.seeds > OUT_OF_REACH:
            return f"; out of reach ({why})"
        return f"; more episodes would not do ({why}); ~{needed.seeds} training seeds would decide it"
    minutes = (needed.episodes - now) * seconds_per_episode_per_task / 60
    return f"; ~{needed.episodes} would decide it (~{minutes:.0f} min of one core per arm)"


def selection_lines(by_experiment: dict[str, list[dict[str, Any]]]) -> list[str]:
    """A table of the training step each seed's reported model was selected at (`snapshot_step`,
    mtsafe_bench.eval.selection), against the last step of its curve: the reader sees which numbers come
    from an earlier snapshot than the finished model."""
    picks: dict[tuple[str, str], dict[int, str]] = {}
    for records in by_experiment.values():  # one model per agent and seed within an experiment
        last: dict[tuple[str, int], int] = {}
        for r in records:
            if "train_step" in r:
                last[r["agent"], r["seed"]] = max(last.get((r["agent"], r["seed"]), 0), int(r["train_step"]))
        for r in records:
            if "snapshot_step" in r and "train_step" not in r:
                model = "seen tasks" if r["protocol"] == "fewshot" else "all tasks"
                final = last.get((r["agent"], r["seed"]))
                picks.setdefault((r["agent"], model), {})[r["seed"]] = (
                    f"{r['snapshot_step']}" + (f" of {final}" if final else ""))
    if not picks:
        return []
    seeds = sorted({seed for per_seed in picks.values() for seed in per_seed})
    lines = ["## Selected models", "",
             "The training step of each seed's reported model, of its last curve point (the finished model):",
             "the finished model unless a snapshot is decided better on the curve's episodes by 95%",
             "intervals (every result here names this rule in its configuration hash). Until 2026-12-18",
             "the rule compared point estimates of 9 episodes; why it changed, after seed 0's validation",
             "episodes had been seen, and what the old rule gave: docs/protocols.md, \"Model selection\".", "",
             "| agent | trained on | " + " | ".join(f"seed {s}" for s in seeds) + " |",
             "|---|---|" + "---|" * len(seeds)]
    for (agent, model), per_seed in sorted(picks.items()):
        lines.append(f"| {agent} | {model} | " + " | ".join(per_seed.get(s, "") for s in seeds) + " |")
    return [*lines, ""]


def design_text(records: Sequence[dict[str, Any]]) -> str:
    """'seeds x episodes' of an experiment's evaluation records (not its curves), per agent where
    they differ (the figures' CDCP shares the tables' episodes)."""
    designs: dict[str, str] = {}
    from mtsafe_bench.report.order import agent_order

    for agent in agent_order(r["agent"] for r in records if "train_step" not in r):
        mine = [r for r in records if r["agent"] == agent and "train_step" not in r]
        per_cell: dict[tuple, int] = {}
        for r in mine:
            key = (r["seed"], r["task"], r.get("threshold"))
            per_cell[key] = per_cell.get(key, 0) + 1
        designs[agent] = f"{len({r['seed'] for r in mine})} x {max(per_cell.values())}"
    if len(set(designs.values())) <= 1:
        return next(iter(designs.values()), "")
    return ", ".join(f"{a} {d}" for a, d in designs.items())
