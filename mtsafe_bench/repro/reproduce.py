"""`mtsafe-bench reproduce`: the paper's experiments (Section VI) as jobs (`repro.jobs`), run by a
local process pool or by Ray, each resumable because every piece it writes is resumable
(`runner.run`): the datasets collected once first, every job's minutes beating into the run
folder's activity log, each finished job logged with its time, machine and estimate.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mtsafe_bench.eval.protocols import get_run_preset
from mtsafe_bench.repro.estimates import episode_lengths, estimate_seconds, job_factor
from mtsafe_bench.repro.jobs import (
    ACTIVITY_LOG,
    HEARTBEAT_SECONDS,
    JOB_LOG,
    REPRODUCE_PRESETS,
    Job,
    plan_jobs,
    protocol_episodes,
    utc_now,
    write_data_cards,
)
from mtsafe_bench.repro.records import finished_jobs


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
        append_result(Path(root) / JOB_LOG, {**result, "preset": preset, "finished_at": utc_now(),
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
