"""Running independent jobs in worker processes: results in job order, each handed to the caller
the moment it is done, one progress bar counting what a person counts (episodes, not batches),
and workers that never outlive the process that started them."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, TypeVar

Job = TypeVar("Job")
Result = TypeVar("Result")

PARENT_POLL_SECONDS = 0.2  # how soon a worker notices that its parent is gone
_progress: Callable[[int, str], None] | None = None  # where `report_progress` goes in this process


def default_workers() -> int:
    """Two processes at most: the machines this benchmark targets have two cores."""
    return min(2, os.cpu_count() or 1)


def report_progress(count: int = 1, note: str = "") -> None:
    """Count `count` units of work done (episodes) on the bar of the `parallel_map` that runs this
    job, from a worker process or the main one; `note` (the current task) is shown beside it."""
    if _progress is not None:
        _progress(count, note)


def worker_pool(workers: int, progress: Any = None) -> ProcessPoolExecutor:
    """A process pool whose workers exit when this process dies; with `progress` (a queue this
    process drains), their `report_progress` calls go there, else nowhere."""
    import multiprocessing

    context = multiprocessing.get_context()
    return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_die_with_parent,
                               initargs=(os.getpid(), progress))


def _die_with_parent(parent: int, queue: Any) -> None:
    """Worker initializer: exit as soon as the parent process is gone (a SIGKILLed run would
    otherwise leave its workers evaluating and appending results), and send progress to `queue`.
    Polling `getppid` works on every platform and for any thread that started the worker, where
    Linux's PR_SET_PDEATHSIG fires when the *thread* that forked the worker ends."""
    global _progress

    def watch() -> None:
        while os.getppid() == parent:
            threading.Event().wait(PARENT_POLL_SECONDS)
        os._exit(1)

    if os.getppid() != parent:  # the parent died while this worker started
        os._exit(1)
    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()
    _progress = None if queue is None else lambda count, note: queue.put((count, note))


def parallel_map(
    fn: Callable[[Job], Result],
    jobs: Sequence[Job],
    workers: int = 1,
    desc: str = "running",
    unit: str = "job",
    start_order: Sequence[int] | None = None,
    on_result: Callable[[int, Result], None] | None = None,
    units: Callable[[Job], int] | None = None,
    note: Callable[[Job], str] | None = None,
) -> list[Result]:
    """`[fn(job) for job in jobs]`, in `workers` processes; results stay in job order, so they never
    depend on the number of workers, and `start_order` only changes which jobs start first.

    `on_result(i, result)` runs in this process as soon as job i is done (to store it: a killed
    run keeps what finished). The bar counts one unit per job, or, with `units(job)`, the units that
    the jobs report themselves with `report_progress` as they go; `note(job)` labels a finished job.
    A failing job cancels the ones not started and raises."""
    from tqdm import tqdm

    global _progress
    order = list(start_order) if start_order is not None else list(range(len(jobs)))
    total = sum(units(job) for job in jobs) if units else len(jobs)
    results: list = [None] * len(jobs)
    bar = tqdm(total=total, desc=desc, unit=unit)

    def advance(count: int, text: str) -> None:
        bar.update(count)
        if text:
            bar.set_postfix_str(text, refresh=False)

    def finish(i: int, result: Result) -> None:
        results[i] = result
        if on_result is not None:
            on_result(i, result)
        advance(0 if units else 1, note(jobs[i]) if note else "")

    try:
        if workers <= 1 or len(jobs) <= 1:
            outer, _progress = _progress, advance
            try:
                for i in order:
                    finish(i, fn(jobs[i]))
            finally:
                _progress = outer
            return results
        _pooled(fn, jobs, order, workers, finish, advance)
        return results
    finally:
        bar.close()


def _pooled(fn: Callable, jobs: Sequence, order: list[int], workers: int, finish: Callable[[int, Any], None],
            advance: Callable[[int, str], None]) -> None:
    import multiprocessing
    import queue as queues

    progress = multiprocessing.get_context().SimpleQueue()
    pool = worker_pool(min(workers, len(jobs)), progress)
    rank = {i: r for r, i in enumerate(order)}

    def drain() -> None:
        try:
            while not progress.empty():
                advance(*progress.get())
        except (OSError, EOFError, queues.Empty):
            pass

    try:
        pending = {pool.submit(fn, jobs[i]): i for i in order}
        while pending:
            done, _ = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            drain()
            for future in sorted(done, key=lambda f: rank[pending[f]]):
                finish(pending.pop(future), future.result())
        drain()
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        for process in list(getattr(pool, "_processes", {}).values()):  # running jobs stop now, not at their end
            process.terminate()
        raise
    pool.shutdown(wait=True)
