"""Collection that survives a kill: every finished episode is stored on its own the moment it
returns, and a rerun collects only the episodes missing.

An episode depends only on its job (`collection.EpisodeJob`: task, purpose, index, dataset seed,
step cap), so an episode read back is the episode a rerun would collect, and the dataset assembled
from stored and fresh episodes is byte-identical to an uninterrupted build. The episodes live in
`<data dir>/partial/<dataset file>-<config hash>/` until their dataset is stored, then go.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

from mtsafe_bench.common.files import atomic_write
from mtsafe_bench.datasets.collection import EpisodeJob, run_jobs


def episode_path(folder: Path, job: EpisodeJob) -> Path:
    return folder / f"{job.task}-p{job.purpose}-e{job.episode}.npz"


def _read(path: Path) -> dict[str, np.ndarray] | None:
    try:
        with np.load(path, allow_pickle=False) as archive:
            return {name: archive[name] for name in archive.files}
    except Exception:  # noqa: BLE001 - missing, torn or corrupt: collect the episode again
        return None


def collect(jobs: list[EpisodeJob], folders: list[Path], workers: int, desc: str) -> list[dict[str, np.ndarray]]:
    """The episodes of `jobs` (in job order): those stored in `folders[i]` (one per job) from an
    earlier, interrupted collection are read back, the others are rolled out and stored as they
    finish."""
    episodes: list[dict[str, np.ndarray] | None] = [_read(episode_path(f, j)) for j, f in zip(jobs, folders,
                                                                                               strict=True)]
    missing = [i for i, e in enumerate(episodes) if e is None]
    if len(missing) < len(jobs):
        from tqdm import tqdm

        tqdm.write(f"{desc}: resuming, {len(jobs) - len(missing)} of {len(jobs)} episodes already collected",
                   file=sys.stderr)

    def store(k: int, episode: dict[str, np.ndarray]) -> None:
        i = missing[k]
        atomic_write(episode_path(folders[i], jobs[i]), lambda handle: np.savez(handle, **episode))

    fresh = run_jobs([jobs[i] for i in missing], workers=workers, desc=desc, on_result=store)
    for i, episode in zip(missing, fresh, strict=True):
        episodes[i] = episode
    return episodes  # type: ignore[return-value]


def discard(folder: Path) -> None:
    """Remove a dataset's stored episodes once the dataset itself is stored."""
    shutil.rmtree(folder, ignore_errors=True)
