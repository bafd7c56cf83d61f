"""`mtsafe-bench reproduce`: the paper's experiments (Section VI) as jobs, run by a local process
pool or by Ray, each resumable because every piece it writes is resumable (`runner.run`).

An experiment is a protocol and a list of (agent, config) entries; a *job* is one trained model,
(agent, config, training seed), with every protocol that evaluates that model. So Tables I-II
(`standard`) and Table III (`thresholds`) share their models, and so do the ablation figure's
`cdcp` and the p_beta figure's p_beta = 0.8 (the default): each model is trained once, by one job,
and two jobs never write the same model. Model selection is on for every job: each seed's best
snapshot by the rule of `mtsafe_bench.eval.selection`, the same for every agent.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mtsafe_bench.eval.protocols import get_protocol, get_run_preset
from mtsafe_bench.repro.experiments import EXPERIMENTS, P_BETAS, TABLE_AGENTS, Experiment  # noqa: F401  (re-exported)

if TYPE_CHECKING:
    from mtsafe_bench.common.stats import Needed
    from mtsafe_bench.eval.runner import RunPlan

JOB_LOG = "jobs.jsonl"  # one line per finished job (label, seconds, when, code version), under the run folder
# one line per minute of every running job (label, when it started, now): a job killed before it
# finished is not in the job log, but its work still counts in the wall time
ACTIVITY_LOG = "activity.jsonl"
# the run's dataset cards (`datasets.cards.statistics`): the data's failure rates the competence
# section compares with, kept beside the results so that a rebuild from the raw records needs no data
DATA_CARDS = "dataset_cards.csv"
HEARTBEAT_SECONDS = 60.0
BEAT_GAP_SECONDS = 2.5 * HEARTBEAT_SECONDS  # a longer gap between a job's beats: it was not running
RAW_FOLDER = "raw"  # under a published leaderboard: the run's records its tables are built from

# reproduce preset -> run preset (mtsafe_bench.eval.protocols.RUN_PRESETS)
REPRODUCE_PRESETS = {"smoke": "smoke", "cpu": "cpu", "paper": "paper"}

# Fewer training seeds for some experiments at a preset: at `cpu` the p_beta figure takes 2 seeds;
# Tables I-IV and the ablations keep the protocols' 3 (the paper's design), to stay near 8 hours of 2
# cores (the dry run's estimate, docs/performance.md). The ablations had 2 until their nogradsync claim
# stayed undecided on 20 episodes per task with the power estimate asking ~31.
SEED_CAPS: dict[str, dict[str, int]] = {"cpu": {"p_beta": 2}}
# Evaluation episodes per task (and threshold) and seed of some experiments at a preset, in place of
# the run preset's: at `cpu` the paper's 10 everywhere. A planner's evaluation costs as much as its
# training (~7 ms per environment step, and its tuned models often stand until the 1000-step horizon),
# so the figures' claims, which the dry run's power says need 7 to 375 episodes per task, get 30 (the
# ablations, 3 seeds x 10) or 20 (p_beta, 2 x 10), not more.
EVALUATION_EPISODES: dict[str, dict[str, int]] = {"cpu": {"tables": 10, "thresholds": 10, "fewshot": 10,
                                                          "ablations": 10, "p_beta": 10}}


@dataclass(frozen=True)
class Job:
    """One model (agent, config, seed) and every (experiment, protocol) that evaluates it."""

    agent: str
    config: tuple[tuple[str, Any], ...]
    seed: int
    evaluations: tuple[tuple[str, str], ...] = field(default=())  # (experiment, protocol)
    train_split: str = "all"

    @property
    def label(self) -> str:
        extra = ",".join(f"{k}={v}" for k, v in self.config)
        split = "" if self.train_split == "all" else f" ({self.train_split} tasks)"
        return f"{self.agent}{'[' + extra + ']' if extra else ''} s{self.seed}{split}"


def plan_jobs(preset: str, experiments: Sequence[str] | None = None, agents: Sequence[str] | None = None,
              seeds: int | None = None) -> list[Job]:
    """The jobs of the chosen experiments (default: all), deduplicated by model, seed by seed: a run
    stopped part-way has every experiment's first seeds, not all seeds of the first experiments."""
    run_preset = get_run_preset(REPRODUCE_PRESETS[_check_preset(preset)])
    chosen = list(experiments or EXPERIMENTS)
    unknown = [e for e in chosen if e not in EXPERIMENTS]
    if unknown:
        raise ValueError(f"unknown experiments {unknown}; valid: {', '.join(EXPERIMENTS)}")
    known = list(dict.fromkeys(agent for name in chosen for agent, _ in EXPERIMENTS[name].entries))
    if agents and (absent := [a for a in agents if a not in known]):
        raise ValueError(f"agents {absent} are in none of the experiments {', '.join(chosen)}; "
                         f"valid: {', '.join(known)}")
    jobs: dict[tuple, list[tuple[str, str]]] = {}
    for name in chosen:
        experiment = EXPERIMENTS[name]
        protocol = get_protocol(experiment.protocol)
        n_seeds = seeds or experiment_seeds(name, preset)
        for agent, config in experiment.entries:
            if agents and agent not in agents:
                continue
            # standard and thresholds train the same model (same tasks and threshold); fewshot does not
            model_key = (agent, _canonical(agent, config, run_preset.agent), protocol.train_split)
            for seed in range(n_seeds):
                evaluations = jobs.setdefault((*model_key, seed), [])
                if (name, experiment.protocol) not in evaluations:
                    evaluations.append((name, experiment.protocol))
    planned = [Job(agent, config, seed, tuple(evaluations), split)
               for (agent, config, split, seed), evaluations in jobs.items()]
    return sorted(planned, key=lambda job: job.seed)  # stable: experiment order within a seed


def experiment_seeds(name: str, preset: str) -> int:
    """Training seeds of an experiment at a preset: the run preset's or protocol's, capped by SEED_CAPS."""
    run_preset = get_run_preset(REPRODUCE_PRESETS[preset])
    seeds = run_preset.seeds or get_protocol(EXPERIMENTS[name].protocol).seeds
    return min(seeds, SEED_CAPS.get(preset, {}).get(name, seeds))


def experiment_episodes(name: str, preset: str) -> int:
    """Evaluation episodes per task (and threshold) and seed of an experiment at a preset: its
    EVALUATION_EPISODES, else the run preset's or protocol's."""
    run_preset = get_run_preset(REPRODUCE_PRESETS[preset])
    episodes = run_preset.episodes or get_protocol(EXPERIMENTS[name].protocol).episodes
    return EVALUATION_EPISODES.get(preset, {}).get(name, episodes)


def protocol_episodes(job: Job, preset: str) -> dict[str, int]:
    """Each of the job's protocols with its episodes per task: the most any experiment that reads
    that protocol's results asks for (CDCP's standard results serve Tables I-II and the figures)."""
    episodes: dict[str, int] = {}
    for name, protocol in job.evaluations:
        episodes[protocol] = max(episodes.get(protocol, 0), experiment_episodes(name, preset))
    return episodes


def _canonical(agent: str, config: tuple[tuple[str, Any], ...], preset: str) -> tuple[tuple[str, Any], ...]:
    """Config items without those equal to the agent's defaults at `preset` (so p_beta 0.8 is plain
    `cdcp`)."""
    from mtsafe_bench.eval.registry import get_agent

    entry = get_agent(agent)
    defaults = entry.cls.resolve_config(dict(entry.overrides), preset)
    return tuple((k, v) for k, v in config if defaults.get(k) != v)


def _check_preset(preset: str) -> str:
    if preset not in REPRODUCE_PRESETS:
        raise ValueError(f"unknown reproduce preset {preset!r}; valid: {', '.join(REPRODUCE_PRESETS)}")
    return preset


def job_plan(agent: str, config: dict[str, Any], protocol: str, preset: str, root: Path | None = None) -> RunPlan:
    """The plan `run_job`'s call of `runner.run` makes for one of a job's protocols (model selection
    on): the one place that knows it, so model paths and config hashes read here match the written ones."""
    from mtsafe_bench.eval.runner import plan_run

    return plan_run(agent, protocol, REPRODUCE_PRESETS[preset], config, root=root, select=True, tune=True)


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
# the power lines call a claim out of reach past this many times its episodes per task: the estimate
# sits so near the boundary that no affordable run decides it
OUT_OF_REACH = 100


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


def run_job(job: Job, preset: str, root: str) -> dict[str, Any]:
    """Train (or resume) the job's model and run all its evaluations; returns what it wrote."""
    from mtsafe_bench.common.threads import limit_threads
    from mtsafe_bench.eval.runner import run

    limit_threads(1)  # one job per core
    start = time.perf_counter()
    written = []
    with _Heartbeat(Path(root) / ACTIVITY_LOG, job.label):
        for protocol, episodes in protocol_episodes(job, preset).items():
            plan = run(job.agent, protocol, REPRODUCE_PRESETS[preset], dict(job.config), root=Path(root),
                       workers=1, seeds=[job.seed], episodes=episodes, select=True, tune=True)
            written.append(str(plan.results_path))
    return {"job": job.label, "results": written, "seconds": time.perf_counter() - start}


class _Heartbeat:
    """Appends (job, start, now) to the activity log when entered, every HEARTBEAT_SECONDS from a
    background thread, and when left: a killed job's work is then known to within a beat."""

    def __init__(self, path: Path, job: str, every: float = HEARTBEAT_SECONDS) -> None:
        import threading

        self.path, self.job, self.every = path, job, every
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self._beat_until_stopped, daemon=True)

    def _beat(self) -> None:
        from mtsafe_bench.eval.results import append_result

        append_result(self.path, {"job": self.job, "start_unix": self.start, "beat_unix": time.time()})

    def _beat_until_stopped(self) -> None:
        while not self.stopped.wait(self.every):
            self._beat()

    def __enter__(self) -> _Heartbeat:
        self.start = time.time()
        self._beat()
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stopped.set()
        self.thread.join()
        self._beat()


def reproduce(preset: str, root: Path, workers: int = 2, backend: str = "local", address: str | None = None,
              experiments: Sequence[str] | None = None, agents: Sequence[str] | None = None,
              seeds: int | None = None, on_done: Callable[[dict[str, Any]], None] | None = None,
              hours: float | None = None) -> list[dict]:
    """Run every job (skipping finished work), then build the leaderboard of `root`'s results. With
    `hours`, start only the jobs expected to finish within that many hours of now (`TimeBudget`):
    a machine lent for a while then loses no half-done job, and the rest runs next time."""
    from tqdm import tqdm

    from mtsafe_bench.eval.results import append_result, code_version, cpu_model, read_results

    jobs = plan_jobs(preset, experiments, agents, seeds)
    version = code_version()  # of the code the jobs start from
    collect_datasets(preset, root, workers)
    # each job's estimate where it starts from (a trained model costs no training), logged beside its
    # time: the dry run scales the rest by how this machine did against the estimates
    lengths = episode_lengths(Path(root))
    estimates = {job.label: sum(estimate_seconds(job, preset, Path(root), lengths).values()) for job in jobs}
    jobs_log = read_results(Path(root) / JOB_LOG)
    factors = {job.label: job_factor(jobs_log, job.label) for job in jobs}
    budget = TimeBudget.start(hours, estimates, finished_jobs(jobs, preset, jobs_log), factors)
    bar = tqdm(total=len(jobs), desc=f"reproduce {preset}", unit="job")
    done: list[dict] = []

    def finished(result: dict[str, Any]) -> None:
        done.append(result)
        append_result(Path(root) / JOB_LOG, {**result, "preset": preset, "finished_at": _now(),
                                             "finished_unix": time.time(), "code_version": version,
                                             "machine": cpu_model(), "estimate_s": estimates.get(result["job"])})
        bar.update(1)
        bar.set_postfix_str(f"last: {result['job']}; left {len(jobs) - len(done)}")
        if on_done:
            on_done(result)

    if backend == "local":
        _local(jobs, preset, root, workers, finished, budget.admits)
    elif backend == "ray":
        if hours is not None:
            raise ValueError("--hours applies to the local backend")
        _ray(jobs, preset, root, address, finished)
    else:
        raise ValueError(f"unknown backend {backend!r}; use local or ray")
    bar.close()
    if budget.skipped:
        print(f"{len(budget.skipped)} jobs not started: expected to end after the {hours:g} hours given "
              f"({', '.join(budget.skipped)}); run again to go on")
    return done


@dataclass
class TimeBudget:
    """Which jobs may still start: those whose estimate (`estimate_seconds`, scaled by this CPU's
    `machine_factor`; 0 for a job already finished) ends before the deadline. A job that does not fit
    is passed over for good (later ones may still fit), and named in `skipped`."""

    deadline: float | None
    seconds: dict[str, float]
    skipped: list[str] = field(default_factory=list)

    @staticmethod
    def check(hours: float | None) -> None:
        """`hours` is none or positive (the CLI asks before any work)."""
        if hours is not None and not hours > 0:
            raise ValueError(f"--hours must be positive, got {hours}")

    @classmethod
    def start(cls, hours: float | None, estimates: dict[str, float], finished: set[str],
              factors: dict[str, float]) -> TimeBudget:
        cls.check(hours)
        seconds = {label: 0.0 if label in finished else cost * factors.get(label, 1.0)
                   for label, cost in estimates.items()}
        return cls(None if hours is None else time.time() + hours * 3600, seconds)

    def admits(self, job: Job) -> bool:
        if self.deadline is None or time.time() + self.seconds.get(job.label, 0.0) <= self.deadline:
            return True
        self.skipped.append(job.label)
        return False


def collect_datasets(preset: str, root: Path, workers: int) -> None:
    """Collect (or find in the cache) every task's data once, with all workers, before any job
    starts. Otherwise on a fresh machine each of the first jobs collects the same 360 `cpu`
    episodes by itself (the writes are atomic, so only time is lost: a core's worth per extra job).
    A Ray cluster without a shared data folder still collects once per node. It beats like a job:
    the wall time counts the collection."""
    from mtsafe_bench.datasets import build
    from mtsafe_bench.sim.tasks import TASKS

    with _Heartbeat(Path(root) / ACTIVITY_LOG, "datasets"):
        datasets = build(list(TASKS), get_run_preset(REPRODUCE_PRESETS[preset]).dataset, workers=max(workers, 1))
    write_data_cards(root, datasets)


def write_data_cards(root: Path, datasets: dict) -> Path:
    from mtsafe_bench.common.files import atomic_write_text
    from mtsafe_bench.datasets.cards import statistics

    return atomic_write_text(Path(root) / DATA_CARDS, statistics(datasets).to_csv(index=False))


def data_failures(root: Path, preset: str, generator_version: int) -> dict[str, tuple[int, int]] | None:
    """Each task's (failed, trajectories) in the run's data, from its dataset cards (written when the
    datasets were collected). For a run from before that, of the current data generator, from the
    datasets (cached, or collected); for results of an older generator, whose data are gone, None."""
    import pandas as pd

    from mtsafe_bench.datasets import GENERATOR_VERSION, build
    from mtsafe_bench.sim.tasks import TASKS

    path = Path(root) / DATA_CARDS
    cards = pd.read_csv(path) if path.exists() else None
    if cards is None or "failures" not in cards.columns:
        if generator_version != GENERATOR_VERSION:
            return None
        write_data_cards(root, build(list(TASKS), get_run_preset(REPRODUCE_PRESETS[preset]).dataset))
        cards = pd.read_csv(path)
    return {row.task: (int(row.failures), int(row.trajectories)) for row in cards.itertuples()}


def _local(jobs: list[Job], preset: str, root: Path, workers: int, finished: Callable[[dict], None],
           admits: Callable[[Job], bool] = lambda job: True) -> None:
    """Run the jobs in order on `workers` processes, each started when a worker is free and only if
    `admits` it then."""
    waiting = list(jobs)

    def next_job() -> Job | None:
        while waiting:
            job = waiting.pop(0)
            if admits(job):
                return job
        return None

    if workers <= 1:
        while (job := next_job()) is not None:
            finished(run_job(job, preset, str(root)))
        return
    from concurrent.futures import FIRST_COMPLETED, wait

    from mtsafe_bench.common.parallel import worker_pool

    with worker_pool(workers) as pool:  # its workers stop when this process is killed
        running = set()
        try:
            while True:
                while len(running) < workers and (job := next_job()) is not None:
                    running.add(pool.submit(run_job, job, preset, str(root)))
                if not running:
                    break
                ready, running = wait(running, return_when=FIRST_COMPLETED)
                for future in ready:
                    finished(future.result())
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _ray(jobs: list[Job], preset: str, root: Path, address: str | None, finished: Callable[[dict], None]) -> None:
    try:
        import ray
    except ImportError as error:
        raise ValueError("the ray backend needs the optional extra: pip install 'mtsafe-bench[ray]'") from error
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=1)(run_job)
    pending = [remote.remote(job, preset, str(Path(root).resolve())) for job in jobs]
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        finished(ray.get(ready[0]))


OLDEST_READ_VERSION = 5  # results of data generators from this one on are still read (and named as such)
TUNED_FROM_VERSION = 7  # results of this generator on may be tuned (`eval.tuning`)


@dataclass(frozen=True)
class ExperimentRecords:
    """The records an experiment is built from, and what made them: the data generator's version
    and whether its few-shot models were selected on the unseen tasks (the rule before 2026-12-16)."""

    records: list[dict[str, Any]]
    generator_version: int
    selected_on_unseen: bool = False
    tuned: bool = False  # evaluation-only settings tuned with one budget for every agent (`eval.tuning`)
    tuning_version: int | None = None  # of the tuning grid (`tuning.GRID_VERSION`), where tuned


def experiment_records(records: Sequence[dict[str, Any]], name: str, preset: str) -> list[dict[str, Any]]:
    """`match_experiment(...).records`."""
    return match_experiment(records, name, preset).records


def match_experiment(records: Sequence[dict[str, Any]], name: str, preset: str) -> ExperimentRecords:
    """The records experiment `name` is built from: the results of its agents under its protocol and
    their training curves, of its seeds, made with the configuration its jobs run now. A result of a
    superseded configuration (say, before an evaluation-only setting changed, so the same label) or
    of the same agent under another protocol's model (CDCP's few-shot curves) stays on disk but is
    left out: each record's `config_hash` must be its plan's (`curves_hash` for a curve record).

    Results of an older data generator (down to OLDEST_READ_VERSION), or few-shot results selected
    under the old rule, are the experiment's records only where no current ones exist, all of one
    kind, and the caller says which (the published tables stay readable, never mixed)."""
    from dataclasses import replace

    from mtsafe_bench.datasets import GENERATOR_VERSION

    experiment = EXPERIMENTS[name]
    plans = {agent_config: job_plan(agent_config[0], dict(agent_config[1]), experiment.protocol, preset)
             for agent_config in experiment.entries}
    n_seeds = experiment_seeds(name, preset)  # a figure with fewer seeds leaves the tables' third out
    n_episodes = experiment_episodes(name, preset)  # and one with fewer episodes the tables' others
    fewshot = get_protocol(experiment.protocol).fewshot_k is not None
    tuned_agents = {plan.label for plan in plans.values() if plan.tuning_grid}
    first_found = None
    for variant in readable_variants():
        if not (variant["seen_only_selection"] or fewshot):
            continue  # the same hashes as with seen_only
        current = {}
        for plan in plans.values():
            plan = replace(plan, **variant)
            current[plan.label] = {"results": plan.config_hash, "curves": plan.curves_hash}

        def is_current(record: dict[str, Any], current=current) -> bool:
            hashes = current.get(record["agent"], {})
            return record.get("config_hash") == hashes.get("curves" if "train_step" in record else "results")

        found = [r for r in records if is_current(r) and r["seed"] < n_seeds
                 and ("train_step" in r or (r["protocol"] == experiment.protocol and r["episode"] < n_episodes))]
        reported = {r["agent"] for r in found if "train_step" not in r}
        if not reported:
            continue
        matched = ExperimentRecords(found, variant["generator_version"],
                                    selected_on_unseen=not variant["seen_only_selection"], tuned=variant["tune"],
                                    tuning_version=variant["tuning_version"] if variant["tune"] else None)
        # an agent without a tuning grid has the same hashes under every grid version: its results
        # alone do not make a grid version the experiment's (an older grid's tuned agents would vanish)
        if not (variant["tune"] and tuned_agents) or reported & tuned_agents:
            return matched
        first_found = first_found or matched
    return first_found or ExperimentRecords([], GENERATOR_VERSION, tuned=True)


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
        f"- generated: {_now()}",
        f"- code versions of the results: {', '.join(versions) or 'none'}",
        f"- jobs finished: {len(done & {j.label for j in planned})} of {len(planned)}; "
        f"wall time {wall_hours:.1f} h (while any job ran, over every run that resumed it"
        + (f"; from {_when(min(a['beat_unix'] for a in activity))} on by the jobs' heartbeats, which count "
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


def finished_jobs(jobs: Sequence[Job], preset: str, jobs_log: Sequence[dict[str, Any]],
                  older: bool = False) -> set[str]:
    """Labels of the `jobs` whose logged results include the results files of their current
    configuration: a job logged before an evaluation-only setting changed is not finished any more.
    With `older`, a job counts as finished with the files of an older readable configuration too
    (`match_experiment`: an older data generator, the old few-shot selection), for a front page
    built from older results."""
    from dataclasses import replace

    written: dict[str, set[tuple[str, ...]]] = {}
    for entry in jobs_log:
        written.setdefault(entry["job"], set()).update(Path(p).parts[-2:] for p in entry.get("results", []))
    done = set()
    for job in jobs:
        plans = [job_plan(job.agent, dict(job.config), protocol, preset) for protocol in protocol_episodes(job, preset)]
        for variant in readable_variants() if older else [{}]:
            current = {replace(plan, **variant).results_path.parts[-2:] for plan in plans}
            if current <= written.get(job.label, set()):
                done.add(job.label)
    return done


def readable_variants() -> list[dict[str, Any]]:
    """The plan fields (`RunPlan`: data generator version, few-shot selection on the seen tasks only,
    tuning and its grid's version) of the results a front page reads, the current first, then older
    ones. Tuning came with generator 7 (TUNED_FROM_VERSION): older results were never tuned."""
    from mtsafe_bench.datasets import GENERATOR_VERSION
    from mtsafe_bench.eval.tuning import GRID_VERSION

    return [{"generator_version": version, "seen_only_selection": seen_only, "tune": tune, "tuning_version": grid}
            for version in range(GENERATOR_VERSION, OLDEST_READ_VERSION - 1, -1)
            for tune in ((True, False) if version >= TUNED_FROM_VERSION else (False,))
            for grid in (range(GRID_VERSION, 0, -1) if tune else (GRID_VERSION,))
            for seen_only in (True, False)]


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


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _now() -> str:
    return _when(time.time())


def _when(unix: float) -> str:
    from datetime import datetime, timezone

    return datetime.fromtimestamp(unix, timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
