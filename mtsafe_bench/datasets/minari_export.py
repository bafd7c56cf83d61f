"""Export to Minari (the Farama offline-RL format), cost kept in the step infos.

Optional: `pip install -e ".[minari]"`. Minari stores `observations` with one more entry than the
actions (the reset observation first) and `infos` likewise; the reset entry of `cost` is 0.
"""

from __future__ import annotations

import os

import numpy as np

from mtsafe_bench.datasets import TaskDataset
from mtsafe_bench.datasets.store import data_dir
from mtsafe_bench.sim.costs import COST_COMPONENTS
from mtsafe_bench.sim.tasks import get_task


def minari_dataset_id(task: str, preset: str, seed: int) -> str:
    return f"mtsafe_bench/{task}-{preset}-s{seed}-v0"


def export_minari(dataset: TaskDataset, preset: str, seed: int = 0) -> str:
    """Write one task's dataset as a local Minari dataset (under `<data dir>/minari` unless
    MINARI_DATASETS_PATH is set) and return its id; an older export of the same id is replaced."""
    try:
        import gymnasium as gym
        import minari
        from minari.data_collector import EpisodeBuffer
    except ImportError as error:
        raise RuntimeError('Minari export needs the optional extra: pip install -e ".[minari]"') from error
    os.environ.setdefault("MINARI_DATASETS_PATH", str(data_dir() / "minari"))
    spec = get_task(dataset.task)
    dataset_id = minari_dataset_id(spec.name, preset, seed)
    if dataset_id in minari.list_local_datasets():
        minari.delete_dataset(dataset_id)
    buffers = []
    for i, t in enumerate(dataset.trajectories()):
        start = np.flatnonzero(dataset["episode_index"] == i)[0]
        end = start + len(t)
        observations = np.concatenate([t.observations, dataset["next_observations"][end - 1:end]])
        zero = np.zeros(1, dtype=np.float32)
        infos = {"cost": np.concatenate([zero, t.costs])}
        for j, name in enumerate(COST_COMPONENTS):
            infos[f"cost_{name}"] = np.concatenate([zero, t.cost_components[:, j]])
        buffers.append(EpisodeBuffer(
            id=i, observations=observations, actions=t.actions, rewards=t.rewards.tolist(),
            terminations=t.terminals.tolist(), truncations=t.timeouts.tolist(), infos=infos,
        ))
    minari.create_dataset_from_buffers(
        dataset_id=dataset_id, buffer=buffers, env=gym.spec(spec.env_id),
        algorithm_name="mtsafe-bench rule-based behaviour sweep", author="mtsafe-bench",
        description=f"{spec.name}: {spec.description} Per-step cost in infos['cost'].",
        ref_min_score=dataset.normalization["reward_min"], ref_max_score=dataset.normalization["reward_max"],
        data_format="hdf5",
    )
    return dataset_id
