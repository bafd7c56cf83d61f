"""Running an agent under a protocol: data, training (or loading the trained model), evaluation,
with every finished piece on disk so that a killed run resumes where it stopped.

Layout under the run folder (default `runs/<preset>`):
    models/<agent>-<hash>/<train split>-s<seed>/model      the trained agent (its fit checkpoints beside it)
    results/<protocol>/<agent>-<hash>.jsonl               one line per finished evaluation episode
    results/curves/<agent>-<model hash>.jsonl             with `select`: evaluations during training
    superseded/...                                         records of a model no longer there (below)
The hash covers the agent's class, config, dataset preset and training threshold: a changed config
never reuses a stale model or stale results. Records also name the model that played them
(`model_id`, a hash of its bytes): when a seed's model is missing and trained again (a run folder
resumed from its published records on another machine, where torch trains another model), that
seed's records of the old model are set aside before the new one plays, so no table mixes two models
in one seed. Records without `model_id` (older runs) count as the model found on disk. A seed whose
episodes are all finished is left as it is: one model played them.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from mtsafe_bench.common.parallel import default_workers, parallel_map, report_progress
from mtsafe_bench.datasets import GENERATOR_VERSION, build, load_experts, store
from mtsafe_bench.datasets.collection import SCENE_LENGTH
from mtsafe_bench.eval.agent import AgentError, TaskContext, TrainingData
from mtsafe_bench.eval.protocols import PROTOCOLS, Protocol, RunPreset, get_protocol, get_run_preset
from mtsafe_bench.eval.registry import AgentEntry, agent_identity, get_agent
from mtsafe_bench.eval.results import EPISODE_KEY, append_result, code_version, finished_episodes, model_id, set_aside
from mtsafe_bench.eval.tuning import GRID_VERSION
from mtsafe_bench.sim.tasks import DEFAULT_COST_THRESHOLD, get_task

DATASET_SEED = 0  # the datasets are fixed, as DSRL's; training seeds vary the agents


def task_contexts(tasks: Sequence[str], protocol: Protocol, dataset_preset: str,
                  threshold: float) -> dict[str, TaskContext]:
    """Each task's context: text embedding, expert prompts (only k on a few-shot task), threshold."""
    from mtsafe_bench.eval.text import task_embeddings

    embeddings = task_embeddings()
    contexts = {}
    for task in tasks:
        k = protocol.fewshot_k if protocol.is_fewshot(task) else None
        prompts = tuple(load_experts(task, dataset_preset, DATASET_SEED, k=k))
        contexts[task] = TaskContext(task, get_task(task).index, embeddings[task], prompts, threshold)
    return contexts


def standard_training_data(tasks: Sequence[str], dataset_preset: str, workers: int | None = None) -> TrainingData:
    """`tasks`' datasets and contexts as the standard protocol trains on them (threshold 25): for
    fitting an agent outside `run` (the benchmarks)."""
    contexts = task_contexts(tasks, PROTOCOLS["standard"], dataset_preset, DEFAULT_COST_THRESHOLD)
    return TrainingData(build(list(tasks), dataset_preset, seed=DATASET_SEED, workers=workers), contexts,
                        DEFAULT_COST_THRESHOLD)


@dataclass(frozen=True)
class RunPlan:
    """Where one (agent, protocol, preset) run keeps its models and results."""

    entry: AgentEntry
    protocol: Protocol
    preset: RunPreset
    config: dict[str, Any]
    root: Path
    select: bool = False  # evaluate the best snapshot of each seed (mtsafe_bench.eval.selection), not the last
    curve_episodes: int = 2  # with `select`: episodes per task at each snapshot
    curve_points: int = 6  # with `select`: snapshots evaluated at most
    tune: bool = False  # tune the evaluation-only settings per seed before reporting (mtsafe_bench.eval.tuning)
    tuning_episodes: int = 1  # with `tune`: episodes per task for each candidate setting
    overrides: tuple[tuple[str, Any], ...] = ()  # the config the user set beyond the preset (for the label)
    generator_version: int = GENERATOR_VERSION  # of the data; an older one names the hashes of older results
    seen_only_selection: bool = True  # few-shot selection on the seen tasks (False: old results' leaky rule)
    selection_rule: str | None = None  # `selection.RULE` (an older rule names the hashes of older results)
    class_identity: str | None = None  # names the agent's code in the hashes (default `registry.agent_identity`)
    tuning_version: int = GRID_VERSION  # of the tuning grid (`tuning.GRID_VERSION`; older: older results' hashes)

    @property
    def label(self) -> str:
        """The name results carry: the agent, with the settings that differ from its preset, so that
        two configurations of one agent (p_beta 0.2 and 0.8) are two rows of a table."""
        defaults = self.entry.cls.resolve_config(dict(self.entry.overrides), self.preset.agent)
        changed = [f"{k}={v}" for k, v in self.overrides if defaults.get(k) != v]
        return self.entry.name + (f"[{','.join(changed)}]" if changed else "")

    @property
    def model_hash(self) -> str:
        """What the trained model depends on: evaluation-only settings (`Agent.EVAL_KEYS`, e.g. the
        sampler) are left out, so changing them re-evaluates the same model without retraining. A new
        version of the data generator retrains it: the preset's name alone names other data then."""
        cls = self.entry.cls
        training = {k: v for k, v in self.keyed_config.items() if k not in cls.EVAL_KEYS}
        return store.config_hash({"class": self.class_identity or agent_identity(cls), "config": training,
                                  "dataset": self.preset.dataset, "generator_version": self.generator_version,
                                  "train_threshold": self.protocol.train_threshold,
                                  "train_tasks": self.protocol.train_tasks})

    @property
    def keyed_config(self) -> dict[str, Any]:
        """The config less the settings at their value from before they existed (`Agent.ABSENT_KEYS`):
        adding a setting changes no hash of the models and results that do not use it."""
        absent = self.entry.cls.ABSENT_KEYS
        return {k: v for k, v in self.config.items() if not (k in absent and v == absent[k])}

    @property
    def evaluation_config(self) -> dict[str, Any]:
        """The evaluation-only settings (`Agent.EVAL_KEYS`) of the config, as keyed."""
        return {k: v for k, v in self.keyed_config.items() if k in self.entry.cls.EVAL_KEYS}

    @property
    def name(self) -> str:
        """The agent's name as a file-name part (`module:Class` has a colon)."""
        return self.entry.name.replace(":", ".")

    @property
    def config_hash(self) -> str:
        """What the results depend on: the model and the evaluation-only settings."""
        evaluation = self.evaluation_config
        if self.select:  # a different model is reported; without selection the hash stays as it was
            from mtsafe_bench.eval.selection import RULE

            evaluation["select"] = {"rule": self.selection_rule or RULE, "curve_episodes": self.curve_episodes,
                                    "curve_points": self.curve_points}
            if self.protocol.fewshot_k is not None and self.seen_only_selection:
                evaluation["select"]["tasks"] = "seen"
        if self.tune and self.tuning_grid:  # the setting reported is the tuning's choice among these
            from mtsafe_bench.eval.tuning import RULE as TUNING_RULE

            evaluation["tune"] = {"rule": TUNING_RULE, "grid": self.tuning_grid, "episodes": self.tuning_episodes}
        return store.config_hash({"model": self.model_hash, "evaluation": evaluation})

    @property
    def tuning_grid(self) -> list[dict[str, Any]]:
        """The candidate evaluation-only settings of the tuning step (`Agent.tuning_grid`, of this
        plan's grid version; an agent is asked for an older one only to read its old results)."""
        if self.tuning_version == GRID_VERSION:
            return self.entry.cls.tuning_grid(self.config)
        return self.entry.cls.tuning_grid(self.config, version=self.tuning_version)

    @property
    def tuning_hash(self) -> str:
        """What tuning records depend on: the model, the evaluation settings, the selected snapshot's
        rule and the episodes per candidate (not the grid: each record names its setting, and a new
        grid re-reads the candidates it shares with the old). They carry it as their `config_hash`."""
        return store.config_hash({"model": self.model_hash, "evaluation": self.evaluation_config,
                                  "select": self.select and {"curve_episodes": self.curve_episodes,
                                                             "curve_points": self.curve_points},
                                  "episodes": self.tuning_episodes})

    @property
    def tuning_path(self) -> Path:
        """Outside `results/`: tuning episodes never reach a table."""
        return self.root / "tuning" / f"{self.name}-{self.tuning_hash}.jsonl"

    @property
    def tag(self) -> str:
        return f"{self.name}-{self.config_hash}"

    def model_dir(self, seed: int) -> Path:
        return self.root / "models" / f"{self.name}-{self.model_hash}" / f"{self.protocol.train_split}-s{seed}"

    @property
    def results_path(self) -> Path:
        return self.root / "results" / self.protocol.name / f"{self.tag}.jsonl"

    @property
    def curves_hash(self) -> str:
        """What training curves depend on: the model, the evaluation settings and the episodes per
        point, not the selection rule, so the protocols that share a model (standard, thresholds)
        share its curves and a new rule re-reads them. Curve records carry it as their `config_hash`."""
        return store.config_hash({"model": self.model_hash, "evaluation": self.evaluation_config,
                                  "episodes": self.curve_episodes})

    @property
    def curves_path(self) -> Path:
        return self.root / "results" / "curves" / f"{self.name}-{self.curves_hash}.jsonl"

    @property
    def seeds(self) -> int:
        return self.preset.seeds or self.protocol.seeds

    @property
    def episodes(self) -> int:
        return self.preset.episodes or self.protocol.episodes


def plan_run(agent: str, protocol: str, preset: str = "quick", config: dict[str, Any] | None = None,
             root: Path | None = None, tasks: Sequence[str] | None = None, select: bool = False,
             tune: bool = False) -> RunPlan:
    entry, spec, proto = get_agent(agent), get_run_preset(preset), get_protocol(protocol)
    resolved = entry.cls.resolve_config({**entry.overrides, **(config or {})}, spec.agent)
    if tasks is not None:
        proto = proto.restricted(tasks)
    return RunPlan(entry, proto, spec, resolved, Path(root or Path("runs") / preset), select=select,
                   curve_episodes=spec.curve_episodes, curve_points=spec.curve_points, tune=tune,
                   tuning_episodes=spec.tuning_episodes,
                   overrides=tuple(sorted((config or {}).items())), generator_version=GENERATOR_VERSION)


def trained_agent(plan: RunPlan, seed: int, data: TrainingData) -> Path:
    """The path of the seed's trained agent, training it first unless it is already on disk."""
    directory = plan.model_dir(seed)
    path = directory / "model"
    if path.exists():
        return path
    agent = plan.entry.create(plan.config, preset=plan.preset.agent, seed=seed)
    directory.mkdir(parents=True, exist_ok=True)
    try:
        agent.fit(data, directory)
    except AgentError:
        raise
    except Exception as error:
        raise AgentError(f"agent {plan.entry.name!r} raised in fit(): {type(error).__name__}: {error}") from error
    agent.save(directory / "model.tmp")
    os.replace(directory / "model.tmp", path)
    return path


@dataclass(frozen=True)
class TaskSlots:
    """One task's pending episodes [(threshold, episode), ...] within an evaluation batch."""

    context: TaskContext
    slots: tuple[tuple[float, int], ...]
    normalization: dict[str, float]


@dataclass(frozen=True)
class EvalJob:
    """One batch of episodes of one seed's model, over one task or several, run in one process."""

    plan: RunPlan
    model: Path
    seed: int
    parts: tuple[TaskSlots, ...]
    threads: int
    snapshot: Path | None = None  # weights to evaluate instead of the final ones
    train_step: int | None = None  # set for evaluations during training (written to the curves file)
    snapshot_step: int | None = None  # with selection: the training step of the reported weights
    setting: tuple[tuple[str, Any], ...] = ()  # evaluation-only settings over the plan's (tuned or a candidate)
    tuning: bool = False  # the episodes of a tuning candidate (`setting`), written to the tuning records

    @property
    def episodes(self) -> int:
        return sum(len(part.slots) for part in self.parts)

    def destination(self) -> tuple[Path, str, dict[str, Any], tuple[str, ...]]:
        """Where the batch's records go, the `config_hash` they carry, the fields of its kind and
        the fields that name one episode in that file."""
        plan = self.plan
        if self.tuning:
            return (plan.tuning_path, plan.tuning_hash, {"setting": dict(self.setting),
                                                         "snapshot_step": self.snapshot_step},
                    (*EPISODE_KEY, "setting", "snapshot_step"))
        if self.train_step is not None:
            return plan.curves_path, plan.curves_hash, {"train_step": self.train_step}, (*EPISODE_KEY, "train_step")
        fields: dict[str, Any] = {} if self.snapshot_step is None else {"snapshot_step": self.snapshot_step}
        if plan.tune and plan.tuning_grid:
            fields["tuned"] = dict(self.setting)
        return plan.results_path, plan.config_hash, fields, EPISODE_KEY


def _evaluate_job(job: EvalJob) -> int:
    """Evaluate one batch (runs in a worker process, or in the main one with `workers` 1); each
    finished episode is written, then counted on the progress bar."""
    from mtsafe_bench.eval.evaluation import evaluate_batch

    if job.threads:
        try:
            from mtsafe_bench.common.threads import limit_threads

            limit_threads(job.threads)
        except ImportError:
            pass
    from mtsafe_bench.eval.selection import evaluated_agent

    agent = evaluated_agent(job.plan.entry.cls, job.plan.entry.name, job.model, job.snapshot, job.plan.config,
                            dict(job.setting))
    plan, version, identity = job.plan, code_version(), model_id(job.model)  # once per batch
    bases = {}
    path, config_hash, fields, key = job.destination()
    for part in job.parts:
        task, refs = part.context.task, part.normalization
        bases[task] = {"agent": plan.label, "config_hash": config_hash, "protocol": plan.protocol.name,
                       "preset": plan.preset.name, "task": task, "seed": job.seed,
                       "split": "unseen" if plan.protocol.is_fewshot(task) else "trained",
                       "reward_min": refs["reward_min"], "reward_max": refs["reward_max"], "code_version": version,
                       "model_id": identity, "generator_version": plan.generator_version, **fields}

    def write(summary: dict[str, Any]) -> None:
        append_result(path, {**bases[summary["task"]], **summary}, key)
        report_progress(1, summary["task"])

    slots = [(part.context, threshold, episode) for part in job.parts for threshold, episode in part.slots]
    evaluate_batch(agent, slots, job.seed, write, max_steps=plan.preset.max_steps)
    return job.episodes


def batched_jobs(plan: RunPlan, model: Path, seed: int, parts: Sequence[TaskSlots], workers: int,
                 snapshot: Path | None = None, train_step: int | None = None, snapshot_step: int | None = None,
                 setting: dict[str, Any] | None = None, tuning: bool = False) -> list[EvalJob]:
    """The tasks' pending episodes as one batch per worker: all in one with one worker (one `act`
    call per step instead of one per task; finished slots are dropped, docs/performance.md), else
    spread over the workers longest scene first, round robin."""
    n = max(1, min(workers, len(parts)))
    ordered = sorted(parts, key=lambda part: -SCENE_LENGTH[get_task(part.context.task).scenario])
    groups = [tuple(ordered[i::n]) for i in range(n)]
    threads = 1 if n > 1 else 0  # one torch thread per worker process
    items = tuple(sorted((setting or {}).items()))
    return [EvalJob(plan, model, seed, group, threads, snapshot, train_step, snapshot_step, setting=items,
                    tuning=tuning) for group in groups]


def _run_jobs(jobs: list[EvalJob], workers: int, desc: str) -> None:
    """The batches in `workers` processes, one bar counting their episodes across all of them."""
    parallel_map(_evaluate_job, jobs, workers=workers, desc=desc, unit="episode", units=lambda job: job.episodes)


def run(agent: str, protocol: str = "standard", preset: str = "quick", config: dict[str, Any] | None = None,
        root: Path | None = None, workers: int | None = None, seeds: Sequence[int] | None = None,
        tasks: Sequence[str] | None = None, episodes: int | None = None, select: bool = False,
        tune: bool = False, train_only: bool = False) -> RunPlan:
    """Train (or load) and evaluate `agent` under `protocol` (optionally on a subset of `tasks`,
    with `episodes` per task and threshold instead of the preset's); results go to
    `plan.results_path`, and only what is missing there is computed. With `select`, each seed's
    snapshots are evaluated first (the training curves) and the best one is reported. With `tune`,
    each seed's evaluation-only settings are then chosen among the agent's candidates
    (`mtsafe_bench.eval.tuning`), and the chosen ones are reported. With `train_only`, the seeds'
    models are trained (or found) and nothing is evaluated: a model for a design question on
    validation episodes (`benchmarks/validate.py`) that no reported episode has seen."""
    plan = plan_run(agent, protocol, preset, config, root, tasks, select, tune)
    if episodes is not None:
        plan = replace(plan, preset=replace(plan.preset, episodes=episodes))
    workers = workers or default_workers()
    proto = plan.protocol
    datasets = build(list(dict.fromkeys([*proto.train_tasks, *proto.eval_tasks])), plan.preset.dataset,
                     seed=DATASET_SEED, workers=workers)
    normalization = {t: datasets[t].normalization for t in proto.eval_tasks}
    train_datasets = {t: datasets[t] for t in proto.train_tasks}  # never an unseen task's training data
    del datasets
    contexts = task_contexts(proto.eval_tasks, proto, plan.preset.dataset, proto.train_threshold)
    data = TrainingData(train_datasets, {t: contexts[t] for t in proto.train_tasks}, proto.train_threshold)
    seed_list = list(seeds if seeds is not None else range(plan.seeds))
    for seed in seed_list:
        if train_only:
            trained_agent(plan, seed, data)
            continue
        wanted = {(task, float(t), seed, e) for task in proto.eval_tasks for t in proto.thresholds
                  for e in range(plan.episodes)}
        if wanted <= finished_episodes(plan.results_path):
            continue
        fresh = not (plan.model_dir(seed) / "model").exists()
        model = trained_agent(plan, seed, data)
        belongs = model_records(model, fresh)
        set_aside_other_models(plan, seed, belongs)
        done = finished_episodes(plan.results_path)
        done |= reuse_shared_episodes(plan, [seed], done, belongs)
        if not missing_slots(plan, seed, done, contexts, normalization):
            continue
        step, snapshot = (selected_snapshot(plan, seed, model, contexts, normalization, workers)
                          if plan.select else (None, None))
        setting = tuned_setting(plan, seed, model, (step, snapshot), contexts, normalization, workers)
        done |= reuse_previous_rule_episodes(plan, seed, done, belongs, step, setting)
        parts = missing_slots(plan, seed, done, contexts, normalization)
        if not parts:
            continue
        _run_jobs(batched_jobs(plan, model, seed, parts, workers, snapshot, snapshot_step=step, setting=setting),
                  workers, f"evaluating {plan.entry.name} s{seed}")
    return plan


def missing_slots(plan: RunPlan, seed: int, done: set[tuple], contexts: dict[str, TaskContext],
                  normalization: dict[str, dict[str, float]]) -> list[TaskSlots]:
    """The seed's episodes of every task and threshold that `done` lacks, per task."""
    proto = plan.protocol
    return [TaskSlots(contexts[task], slots, normalization[task]) for task in proto.eval_tasks
            if (slots := tuple((float(t), e) for t in proto.thresholds for e in range(plan.episodes)
                               if (task, float(t), seed, e) not in done))]


def model_records(model: Path, fresh: bool) -> Callable[[dict[str, Any]], bool]:
    """Whether a record was played by `model`: it names it, or it names no model (an older run's)
    and the model was on disk before this run, not `fresh`ly trained by it."""
    identity = model_id(model)
    return lambda record: record.get("model_id", None if fresh else identity) == identity


def set_aside_other_models(plan: RunPlan, seed: int, belongs: Callable[[dict[str, Any]], bool]) -> int:
    """Move the seed's records that its model did not play (results, training curve, tuning) to
    `superseded/` under the run folder, as they were; returns how many moved."""
    moved = 0
    for path in (plan.results_path, plan.curves_path, plan.tuning_path):
        archive = plan.root / "superseded" / path.relative_to(plan.root)
        moved += set_aside(path, lambda r: r.get("seed") == seed and not belongs(r), archive)
    return moved


def reuse_shared_episodes(plan: RunPlan, seeds: Sequence[int], done: set[tuple],
                          belongs: Callable[[dict[str, Any]], bool]) -> set[tuple]:
    """Copy into `plan`'s results the episodes it lacks that another protocol already ran with the
    same model and evaluation settings (the same `tag`: same training tasks and threshold, same
    selection). Such an episode is the same episode: its environment seed and the agent's random
    stream depend only on (seed, task, episode), and its context on the threshold and the task's
    prompts, so Table III's threshold-25 episodes repeat Tables I-II's. Few-shot contexts are never
    shared, nor another model's (`belongs`). The copy names its source (`reused_from`); returns the keys
    copied."""
    from mtsafe_bench.eval.results import episode_key

    wanted = {(task, float(t), seed, e) for task in plan.protocol.eval_tasks if not plan.protocol.is_fewshot(task)
              for t in plan.protocol.thresholds for seed in seeds for e in range(plan.episodes)} - done
    copied: set[tuple] = set()
    for source, _, record in tagged_records(plan, own=False):
        if not wanted:
            break
        key = episode_key(record)
        if (key in wanted and record.get("preset") == plan.preset.name
                and "train_step" not in record and not source.is_fewshot(record["task"]) and belongs(record)):
            append_result(plan.results_path, {**record, "protocol": plan.protocol.name,
                                              "reused_from": source.name}, EPISODE_KEY)
            wanted.discard(key)
            copied.add(key)
    return copied


def reuse_previous_rule_episodes(plan: RunPlan, seed: int, done: set[tuple], belongs: Callable[[dict[str, Any]], bool],
                                 step: int | None, setting: dict[str, Any]) -> set[tuple]:
    """Copy into `plan`'s results the episodes it lacks that a previous selection rule's results
    (`selection.PREVIOUS_RULES`) hold for the same model, snapshot and tuned setting: the same
    episodes, since a rule only chooses the weights. The copy takes `plan`'s hash and names its
    source (`reused_from`); returns the keys copied."""
    from mtsafe_bench.eval.results import episode_key, read_results
    from mtsafe_bench.eval.selection import PREVIOUS_RULES

    if not plan.select or plan.selection_rule is not None:
        return set()
    copied: set[tuple] = set()
    for rule in PREVIOUS_RULES:
        for record in read_results(replace(plan, selection_rule=rule).results_path):
            key = episode_key(record)
            if (record["seed"] == seed and key not in done and key not in copied and belongs(record)
                    and record.get("snapshot_step") == step and (record.get("tuned") or {}) == setting):
                append_result(plan.results_path, {**record, "config_hash": plan.config_hash,
                                                  "reused_from": f"selection rule {rule}"}, EPISODE_KEY)
                copied.add(key)
    return copied


def tagged_records(plan: RunPlan, own: bool = True) -> Iterator[tuple[Protocol, Path, dict[str, Any]]]:
    """(protocol, file, record) of every protocol's results with `plan`'s tag (the same model and
    evaluation settings), `plan`'s own file too with `own`: the episodes protocols may share."""
    from mtsafe_bench.eval.results import read_results

    for path in sorted((plan.root / "results").glob(f"*/{plan.tag}.jsonl")):
        source = PROTOCOLS.get(path.parent.name)
        if source is not None and (own or path != plan.results_path):  # None: the curves folder
            for record in read_results(path):
                yield source, path, record


def selected_snapshot(plan: RunPlan, seed: int, model: Path, contexts: dict[str, TaskContext],
                      normalization: dict[str, dict[str, float]], workers: int) -> tuple[int, Path | None]:
    """Evaluate the seed's missing training-curve points, then pick its best snapshot: (its training
    step, its weights; None for the finished model); see `mtsafe_bench.eval.selection`."""
    from mtsafe_bench.eval.results import read_results
    from mtsafe_bench.eval.selection import CURVE_EPISODES_FROM, curve_key, select_step, snapshots

    threshold = plan.protocol.train_threshold
    # never the unseen tasks: the few-shot table reports them, and test data must not choose the model
    tasks = [t for t in plan.protocol.eval_tasks if not plan.protocol.is_fewshot(t)]
    points = snapshots(model.parent, int(plan.config.get("steps", 0) or 0), plan.curve_points)
    done = {curve_key(r) for r in read_results(plan.curves_path)}
    episodes = range(CURVE_EPISODES_FROM, CURVE_EPISODES_FROM + plan.curve_episodes)
    jobs = []
    for step, weights in points:
        parts = []
        for task in tasks:
            slots = tuple((threshold, e) for e in episodes if (task, seed, e, step) not in done)
            if slots:
                parts.append(TaskSlots(contexts[task], slots, normalization[task]))
        if parts:
            jobs += batched_jobs(plan, model, seed, parts, workers, weights, step)
    if jobs:
        _run_jobs(jobs, workers, f"training curve {plan.entry.name} s{seed}")
    steps = {step for step, _ in points}
    records = [r for r in read_results(plan.curves_path)
               if r["seed"] == seed and r["train_step"] in steps and r["task"] in tasks]
    best = select_step(records, threshold)
    return best, dict(points)[best]



def tuned_setting(plan: RunPlan, seed: int, model: Path, reported: tuple[int | None, Path | None],
                  contexts: dict[str, TaskContext], normalization: dict[str, dict[str, float]],
                  workers: int) -> dict[str, Any]:
    """With `plan.tune`, the seed's evaluation-only settings: each candidate's missing tuning episodes
    are run on the reported weights (`reported`: their training step and file, as selection gave
    them), then the rule of `mtsafe_bench.eval.tuning` picks one. Without tuning, or with nothing to
    tune, no setting (the config's)."""
    from mtsafe_bench.eval.results import read_results
    from mtsafe_bench.eval.tuning import TUNING_EPISODES_FROM, choose_setting, setting_key

    grid = plan.tuning_grid
    if not (plan.tune and grid):
        return {}
    step, weights = reported
    threshold = plan.protocol.train_threshold
    tasks = [t for t in plan.protocol.eval_tasks if not plan.protocol.is_fewshot(t)]  # never the unseen ones

    def mine() -> list[dict[str, Any]]:
        return [r for r in read_results(plan.tuning_path)
                if r["seed"] == seed and r["task"] in tasks and r.get("snapshot_step") == step]

    done = {(r["task"], r["episode"], setting_key(r["setting"])) for r in mine()}
    episodes = range(TUNING_EPISODES_FROM, TUNING_EPISODES_FROM + plan.tuning_episodes)
    jobs = []
    for setting in grid:
        parts = [TaskSlots(contexts[task], slots, normalization[task]) for task in tasks
                 if (slots := tuple((threshold, e) for e in episodes
                                    if (task, e, setting_key(setting)) not in done))]
        if parts:
            jobs += batched_jobs(plan, model, seed, parts, workers, weights, snapshot_step=step, setting=setting,
                                 tuning=True)
    if jobs:
        _run_jobs(jobs, workers, f"tuning {plan.entry.name} s{seed}")
    return choose_setting(mine(), grid, threshold)
