"""The reproduction's jobs, and the files a run folder keeps beside its results (the job log, the
heartbeats, the data's cards).

An experiment is a protocol and a list of (agent, config) entries; a *job* is one trained model,
(agent, config, training seed), with every protocol that evaluates that model. So Tables I-II
(`standard`) and Table III (`thresholds`) share their models, and so do the ablation figure's
`cdcp` and the p_beta figure's p_beta = 0.8 (the default): each model is trained once, by one job,
and two jobs never write the same model. Model selection is on for every job: each seed's best
snapshot by the rule of `mtsafe_bench.eval.selection`, the same for every agent. `job_plan` is the
one place that knows the plan a job's run makes.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mtsafe_bench.eval.protocols import get_protocol, get_run_preset
from mtsafe_bench.repro.experiments import EXPERIMENTS

if TYPE_CHECKING:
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


def utc_now() -> str:
    return utc_time(time.time())


def utc_time(unix: float) -> str:
    """A moment as the logs and the front page write it."""
    from datetime import datetime, timezone

    return datetime.fromtimestamp(unix, timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
