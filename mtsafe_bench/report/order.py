"""The order of agents (the paper's) and of rows (the tasks, then the Mean rows) in every table
and figure."""

from __future__ import annotations

from collections.abc import Iterable

from mtsafe_bench.sim.tasks import TASKS

PAPER_ORDER = ["cdcp", "mtcpq", "mtcoptidice", "mtcdt", "cmtdd", "cmtdiff", "bc-safe", "behavior", "random"]


def agent_order(agents: Iterable[str]) -> list[str]:
    agents = list(dict.fromkeys(agents))
    return sorted(agents, key=lambda a: (PAPER_ORDER.index(a) if a in PAPER_ORDER else len(PAPER_ORDER), a))


def row_order(rows: Iterable[str]) -> list[str]:
    rows = list(dict.fromkeys(rows))
    tasks = [t for t in TASKS if t in rows]
    return tasks + [r for r in rows if r not in TASKS]
