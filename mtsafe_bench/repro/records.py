"""Which raw records an experiment's tables are built from: those of its current configuration,
or of one older readable one (an older data generator, the old few-shot selection, an older tuning
grid), never mixed; and which jobs are finished by their logged results."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mtsafe_bench.eval.protocols import get_protocol
from mtsafe_bench.repro.experiments import EXPERIMENTS
from mtsafe_bench.repro.jobs import Job, experiment_episodes, experiment_seeds, job_plan, protocol_episodes

OLDEST_READ_VERSION = 5  # results of data generators from this one on are still read (and named as such)
TUNED_FROM_VERSION = 7  # results of this generator on may be tuned (`eval.tuning`)


@dataclass(frozen=True)
class ExperimentRecords:
    """The records an experiment is built from, and what made them: the data generator's version,
    whether its few-shot models were selected on the unseen tasks (the rule before 2026-12-16), and
    whether and on which grid its evaluation-only settings were tuned."""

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
