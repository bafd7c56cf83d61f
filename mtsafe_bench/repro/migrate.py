"""One-off migrations of published raw records, each run once and kept so it can be checked.

`rename_class_identity` (2026-12-16): results hashes used to name an agent's code by its module path
(`agents.cdcp.CDCPAgent`); since the built-in agents ship as `mtsafe_agents` they name it by the
registered agent name (`registry.agent_identity`), which no move of a module changes. The published
records' `config_hash` fields, their file names and the job log's paths are rewritten from the old
hashes to the new ones; the records are otherwise untouched, so the tables they build are the same.

    python -m mtsafe_bench.repro.migrate leaderboard/raw
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from mtsafe_bench.common.files import atomic_write_text


def old_identity(cls: type) -> str:
    """The hash identity before the rename: the class's path under the `agents` package."""
    module = cls.__module__.replace("mtsafe_agents", "agents", 1)
    return f"{module}.{cls.__qualname__}"


def hash_renames(preset: str = "cpu") -> dict[str, str]:
    """Old hash -> new hash of every results and curves file the reproduction's plans can write,
    over every readable data generator and few-shot selection rule."""
    from mtsafe_bench.repro.experiments import EXPERIMENTS
    from mtsafe_bench.repro.jobs import job_plan
    from mtsafe_bench.repro.records import readable_variants

    renames: dict[str, str] = {}
    for experiment in EXPERIMENTS.values():
        for agent, config in experiment.entries:
            plan = job_plan(agent, dict(config), experiment.protocol, preset)
            for variant in readable_variants():
                new = replace(plan, **variant)
                old = replace(new, class_identity=old_identity(plan.entry.cls))
                renames[old.config_hash] = new.config_hash
                renames[old.curves_hash] = new.curves_hash
    return renames


def rename_class_identity(root: Path, preset: str = "cpu") -> int:
    """Rewrite the records under `root` (a run folder or a published `raw/`); returns how many files
    changed. Running it again changes nothing."""
    renames = hash_renames(preset)
    changed = 0
    for path in sorted(Path(root).glob("results/*/*.jsonl")):
        name, _, old = path.stem.rpartition("-")
        text = path.read_text()
        new_text = text  # a textual rewrite of the one field: every other byte stays as it was
        for old_hash in {h for h in renames if f'"config_hash": "{h}"' in text}:
            new_text = new_text.replace(f'"config_hash": "{old_hash}"', f'"config_hash": "{renames[old_hash]}"')
        target = path.with_name(f"{name}-{renames.get(old, old)}.jsonl")
        if new_text == text and target == path:
            continue
        atomic_write_text(target, new_text)
        if target != path:
            path.unlink()
        changed += 1
    log = Path(root) / "jobs.jsonl"
    if log.exists():
        text = log.read_text()
        new_text = text
        for old, new in renames.items():
            new_text = new_text.replace(f"-{old}.jsonl", f"-{new}.jsonl")
        if new_text != text:
            atomic_write_text(log, new_text)
            changed += 1
    return changed


if __name__ == "__main__":
    print(f"{rename_class_identity(Path(sys.argv[1]))} files rewritten")
