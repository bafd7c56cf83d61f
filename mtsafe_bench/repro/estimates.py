"""What a job will cost: the dry run's estimate from training steps and evaluation episodes, what
is already recorded under a run folder, and how this CPU's finished jobs did against their
estimates; and the wall time the jobs took (`busy_seconds`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mtsafe_bench.eval.protocols import get_protocol, get_run_preset
from mtsafe_bench.repro.jobs import BEAT_GAP_SECONDS, REPRODUCE_PRESETS, Job, job_plan, protocol_episodes


def episode_lengths(root: Path) -> dict[str, float]:
    """The mean length of the finished evaluation episodes under `root`, per results configuration
    (`hash:<config_hash>`), per agent label and per agent class (a model that stands until the
    horizon runs 1000 steps an episode, one that crashes a few; CDCP's ablations are CDCP's class):
    what the dry run assumes of the rest of a run, the job's own configuration's first (an
    evaluation-only change leaves the older configuration's episodes beside the new ones)."""
    from mtsafe_bench.eval.registry import get_agent
    from mtsafe_bench.eval.results import read_results

    lengths: dict[str, list[int]] = {}
    for record in read_results(Path(root) / "results"):
        if "length" in record:
            family = get_agent(record["agent"].split("[")[0]).cls.__name__
            keys = [record["agent"], family] + ([f"hash:{record['config_hash']}"] if "config_hash" in record else [])
            for key in keys:
                lengths.setdefault(key, []).append(record["length"])
    return {key: sum(values) / len(values) for key, values in lengths.items()}


def estimate_seconds(job: Job, preset: str, root: Path | None = None,
                     lengths: dict[str, float] | None = None) -> dict[str, float]:
    """A rough cost of a job: training steps x the agent's measured seconds per step (none when its
    model is already trained under `root`, the steps after its last snapshot when training stopped
    part-way), and the evaluation episodes not yet recorded under `root` (`recorded_episodes`) x
    steps per episode (the mean of its configuration's, else its label's, else its class's finished
    episodes in `lengths`, else EPISODE_STEPS) x the class's seconds per environment step
    (docs/performance.md)."""
    run_preset = get_run_preset(REPRODUCE_PRESETS[preset])
    plan = job_plan(job.agent, dict(job.config), job.evaluations[0][1], preset, None if root is None else Path(root))
    config = plan.config
    step_seconds = STEP_SECONDS.get(plan.entry.cls.__name__, {}).get(run_preset.agent, DEFAULT_STEP_SECONDS)
    training = float(config.get("steps", 0) or 0) * step_seconds
    if root is not None and (plan.model_dir(job.seed) / "model").exists():
        training = 0.0
    elif root is not None and (done := [int(p.stem) for p in (plan.model_dir(job.seed) / "snapshots").glob("*.pt")
                                        if p.stem.isdigit()]):
        training *= max(1.0 - max(done) / max(float(config.get("steps", 0) or 0), 1.0), 0.0)  # resumes there
    distinct: set[tuple] = set()  # a protocol's results are shared, and so are one model's equal episodes
    for protocol_name, per_task in protocol_episodes(job, preset).items():  # (runner.reuse_shared_episodes)
        protocol = get_protocol(protocol_name)
        distinct |= {(protocol_name if protocol.is_fewshot(task) else "", task, float(t), e)
                     for task in protocol.eval_tasks for t in protocol.thresholds for e in range(per_task)}
    recorded = (set(), 0, 0) if root is None else recorded_episodes(job, preset, Path(root))
    episodes = len(distinct - recorded[0])
    points = min(run_preset.curve_points, 1 + int(config.get("steps", 0) // max(config.get("checkpoint_every", 1), 1)))
    episodes += max(points * 9 * run_preset.curve_episodes - recorded[1], 0)
    seen = [t for t in plan.protocol.eval_tasks if not plan.protocol.is_fewshot(t)]
    episodes += max(len(plan.tuning_grid) * len(seen) * run_preset.tuning_episodes - recorded[2], 0)  # tuning
    lengths = lengths or {}
    measured = lengths.get(f"hash:{plan.config_hash}",
                           lengths.get(plan.label, lengths.get(plan.entry.cls.__name__, EPISODE_STEPS)))
    steps_per_episode = run_preset.max_steps or measured
    step_cost = EVAL_STEP_SECONDS.get(plan.entry.cls.__name__, DEFAULT_EVAL_STEP_SECONDS)
    evaluation = episodes * steps_per_episode * step_cost
    return {"train_s": training, "eval_s": evaluation}


def recorded_episodes(job: Job, preset: str, root: Path) -> tuple[set[tuple], int, int]:
    """What of the job's evaluation is already under `root`: its reported episodes, keyed as
    `estimate_seconds` counts them (a protocol's own file, or another's with the same model and
    settings: `runner.reuse_shared_episodes`), and how many training-curve and tuning episodes (of
    the current grid's candidates) its seed has. A resumed job costs only what is left."""
    from mtsafe_bench.eval.results import read_results
    from mtsafe_bench.eval.runner import tagged_records
    from mtsafe_bench.eval.tuning import setting_key

    reported: set[tuple] = set()
    curves = tuning = 0
    for protocol_name in protocol_episodes(job, preset):
        plan = job_plan(job.agent, dict(job.config), protocol_name, preset, root)
        for _, path, record in tagged_records(plan):
            if record.get("seed") != job.seed or record.get("preset") != plan.preset.name:
                continue
            fewshot = plan.protocol.is_fewshot(record["task"])
            if fewshot and path != plan.results_path:
                continue  # a few-shot context is its protocol's own
            reported.add((protocol_name if fewshot else "", record["task"], float(record["threshold"]),
                          record["episode"]))
        curves = max(curves, sum(r.get("seed") == job.seed for r in read_results(plan.curves_path)))
        grid = {setting_key(setting) for setting in plan.tuning_grid}  # a former grid's candidates stay on disk
        tuning = max(tuning, sum(r.get("seed") == job.seed and setting_key(r.get("setting", {})) in grid
                                 for r in read_results(plan.tuning_path)))
    return reported, curves, tuning


# Seconds per training step with one torch thread while a second job runs on the other core, from
# the `cpu` runs (docs/performance.md; CMTDiff scaled from CDCP by their benchmark ratio; CMTDD and
# MTCDT from the run of 2026-12-15 evening); an estimate for --dry-run, never a result.
STEP_SECONDS: dict[str, dict[str, float]] = {
    "CDCPAgent": {"cpu": 0.15, "tiny": 0.01, "paper": 1.0},
    "CMTDiffAgent": {"cpu": 0.11, "tiny": 0.01, "paper": 1.0},
    "CMTDDAgent": {"cpu": 0.125, "tiny": 0.01, "paper": 1.0},
    "MTCPQAgent": {"cpu": 0.085, "tiny": 0.01, "paper": 0.3},
    "MTCOptiDICEAgent": {"cpu": 0.02, "tiny": 0.005, "paper": 0.1},
    "MTCDTAgent": {"cpu": 0.14, "tiny": 0.01, "paper": 1.0},
}
DEFAULT_STEP_SECONDS = 0.05
# Seconds of one core per environment step of an evaluation, the agent's `act` included, measured in
# the `cpu` reproduction of 2026-12-17 (one thread per job beside another job; the finished jobs'
# evaluation time over their episodes' steps): CDCP 6.9 ms at 5 DDIM steps per action (3 guidance
# branches each, on batches of up to 270 episodes x 3 rows; the environments ~1 ms of it), MTCDT 2.4 ms,
# MTCOptiDICE 1.2 ms (an MLP: the environments' own cost). The planners now take 10 DDIM steps and
# embed their context once per action: 2.0x the denoising, less 15% (docs/performance.md), ~11.5 ms; and
# replan every second step (`replan_every` 2): half, ~5.8 ms. CMTDiff and CMTDD run CDCP's denoiser.
# CDCP's step token comes last: its plans take about half the time (benchmarks/plan_speed.py), ~3.4 ms.
EPISODE_STEPS = 400
EVAL_STEP_SECONDS: dict[str, float] = {"CDCPAgent": 0.0034, "CMTDiffAgent": 0.0058, "CMTDDAgent": 0.0058,
                                       "MTCDTAgent": 0.0025}
DEFAULT_EVAL_STEP_SECONDS = 0.0013
# A job that took less found its work done (a resumed run; logs before `recorded_episodes` estimated
# such a job in full): it says nothing about the machine's speed.
WORKED_SECONDS = 60.0
# Only the latest jobs scale an estimate: older ones ran older code (5 DDIM steps, other presets) and
# were estimated by older rules, and the cpu reproduction's first jobs took 3-5x their estimates where
# those of 2026-12-22 took 1.5x.
RECENT_JOBS = 4


def machine_factor(jobs_log: Sequence[dict[str, Any]], machine: str, family: str | None = None) -> tuple[float, int]:
    """How long the latest finished jobs (`RECENT_JOBS`, in the log's order) on this CPU model took
    against their estimates (their seconds over their estimated seconds, summed), and how many there
    were; (1.0, 0) when none logged both. With `family` (an agent class), its own jobs' where it has
    any: a planner's time is mostly torch's, a task-ID baseline's mostly the simulator's, and a CPU
    may be slower at one than the other. The step times the estimates use were measured on one
    machine (docs/performance.md)."""
    timed = [j for j in jobs_log if j.get("machine") == machine and (j.get("estimate_s") or 0) > 0
             and j.get("seconds", 0) >= WORKED_SECONDS]
    own = [j for j in timed if family is not None and job_family(j["job"]) == family]
    chosen = (own or timed)[-RECENT_JOBS:]
    if not chosen:
        return 1.0, 0
    return sum(j["seconds"] for j in chosen) / sum(j["estimate_s"] for j in chosen), len(chosen)


def job_factor(jobs_log: Sequence[dict[str, Any]], label: str) -> float:
    """`machine_factor` of this CPU for the job `label`'s agent class: what its estimate is scaled by."""
    from mtsafe_bench.eval.results import cpu_model

    return machine_factor(jobs_log, cpu_model(), job_family(label))[0]


def job_family(label: str) -> str:
    """The agent class of a job label (`cdcp-nocost[...] s1 (seen tasks)` -> CDCPAgent)."""
    from mtsafe_bench.eval.agent import AgentError
    from mtsafe_bench.eval.registry import get_agent

    try:
        return get_agent(label.split("[")[0].split(" ")[0]).cls.__name__
    except AgentError:  # an agent no longer registered: counted with every job
        return ""


def machines_line(jobs_log: Sequence[dict[str, Any]]) -> str:
    """The CPU models the logged jobs ran on, with their counts (models trained on different CPUs
    differ in their rounding; each is still one run of its seed). A job counts once, on the machine
    of its longest entry: a rerun logs again, in seconds, the jobs it finds done."""
    longest: dict[Any, dict[str, Any]] = {}
    for entry in jobs_log:
        kept = longest.get(entry.get("job"))
        if kept is None or entry.get("seconds", 0.0) > kept.get("seconds", 0.0):
            longest[entry.get("job")] = entry
    counts: dict[str, int] = {}
    for entry in longest.values():
        name = entry.get("machine", "an unrecorded CPU")
        counts[name] = counts.get(name, 0) + 1
    return ", ".join(f"{name} ({n} job{'s' if n != 1 else ''})" for name, n in sorted(counts.items())) or "-"


def busy_seconds(jobs_log: Sequence[dict[str, Any]], activity: Sequence[dict[str, Any]] = ()) -> float:
    """Wall time during which at least one job ran: the length of the union of the jobs' running
    intervals. A job with heartbeats ran between consecutive beats closer than BEAT_GAP_SECONDS, so
    a stopped job's work counts and a paused run's pause (or the gap between interrupted runs) does
    not; a finished job without beats (logged before they existed) ran its logged `seconds`."""
    beats: dict[tuple[str, float], list[float]] = {}
    for beat in activity:
        beats.setdefault((beat["job"], beat["start_unix"]), []).append(beat["beat_unix"])
    intervals = []
    for times in beats.values():
        times.sort()
        intervals += [(a, b) for a, b in zip(times, times[1:], strict=False) if b - a <= BEAT_GAP_SECONDS]
    for job in jobs_log:
        if "finished_unix" not in job or "seconds" not in job:
            continue
        start, stop = job["finished_unix"] - job["seconds"], job["finished_unix"]
        if not any(label == job.get("job") and start - 1.0 <= began <= stop for label, began in beats):
            intervals.append((start, stop))
    total, end = 0.0, float("-inf")
    for start, stop in sorted(intervals):
        if stop > end:
            total += stop - max(start, end)
            end = stop
    return total
