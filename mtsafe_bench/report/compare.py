"""A new agent's results beside published ones, only where both are one experiment: the same
protocol, run preset, data generator and evaluation episodes (the same environment seeds, since an
episode's seed depends only on its training seed, task and number). Otherwise a table would rank
agents on different data or different traffic, and the comparison is refused with the reason."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from mtsafe_bench.eval.results import EPISODE_KEY, record_key

UNVERSIONED = "unknown (the records name none: they predate the field)"


def reported(records: Sequence[dict[str, Any]], protocol: str) -> list[dict[str, Any]]:
    """The records of `protocol` that a table reports (no training-curve or tuning records)."""
    return [r for r in records if r.get("protocol") == protocol and "train_step" not in r and "setting" not in r]


def check_design(published: Sequence[dict[str, Any]], protocol: str, preset: str, generator_version: int,
                 source: str) -> None:
    """Before any work: `source`'s records of `protocol` exist and come from the same run preset and
    data generator, or a one-line `ValueError` says what differs."""
    mine = reported(published, protocol)
    if not mine:
        raise ValueError(f"--compare {source}: no {protocol!r} results there")
    presets = sorted({str(r.get("preset")) for r in mine})
    if presets != [preset]:
        raise ValueError(f"--compare {source}: its {protocol} results are of preset {', '.join(presets)}, this run's "
                         f"of {preset!r}: one table compares one evaluation design")
    versions = sorted({r.get("generator_version") for r in mine}, key=str)
    if versions != [generator_version]:
        named = ", ".join(UNVERSIONED if v is None else str(v) for v in versions)
        raise ValueError(f"--compare {source}: data generator version {named}, this run's {generator_version}; "
                         "compare with results of the same data (`mtsafe-bench reproduce` makes new ones)")


def beside(new: Sequence[dict[str, Any]], published: Sequence[dict[str, Any]], protocol: str,
           source: str) -> list[dict[str, Any]]:
    """The published records to put beside `new`: those of every other agent on exactly the new run's
    episodes. Refuses an agent that lacks some of them (another number of seeds or episodes)."""
    episodes = {record_key(r, EPISODE_KEY) for r in reported(new, protocol)}
    labels = {r["agent"] for r in new}
    by_agent: dict[str, list[dict[str, Any]]] = {}
    for record in reported(published, protocol):
        if record["agent"] not in labels:  # the new run's own rows are the new ones
            by_agent.setdefault(record["agent"], []).append(record)
    chosen = []
    for agent, records in sorted(by_agent.items()):
        keys = {record_key(r, EPISODE_KEY) for r in records}
        if missing := episodes - keys:
            raise ValueError(f"--compare {source}: {agent} has no result for {len(missing)} of this run's "
                             f"{len(episodes)} episodes (e.g. {sorted(missing)[0]}); evaluate the same seeds and "
                             "episodes (--seeds, --episodes, --tasks) as the published run")
        chosen += [r for r in records if record_key(r, EPISODE_KEY) in episodes]
    return chosen
