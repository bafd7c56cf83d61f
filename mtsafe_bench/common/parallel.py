"""Running independent jobs in worker processes with a progress bar; results in job order."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

Job = TypeVar("Job")
Result = TypeVar("Result")


def default_workers() -> int:
    """Two processes at most: the machines this benchmark targets have two cores."""
    return min(2, os.cpu_count() or 1)


def parallel_map(
    fn: Callable[[Job], Result],
    jobs: Sequence[Job],
    workers: int = 1,
    desc: str = "running",
    unit: str = "job",
    start_order: Sequence[int] | None = None,
) -> list[Result]:
    """`[fn(job) for job in jobs]`, in `workers` processes; `start_order` only changes which jobs
    start first (results stay in job order, so they never depend on the number of workers)."""
    from tqdm import tqdm

    if workers <= 1 or len(jobs) <= 1:
        return [fn(job) for job in tqdm(jobs, desc=desc, unit=unit)]
    order = list(start_order) if start_order is not None else list(range(len(jobs)))
    results: list = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        done = pool.map(fn, [jobs[i] for i in order], chunksize=1)
        for i, result in zip(order, tqdm(done, total=len(jobs), desc=desc, unit=unit), strict=True):
            results[i] = result
    return results
