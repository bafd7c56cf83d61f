"""Gymnasium registration of the nine tasks, done once when `mtsafe_bench` is imported: the online
environments, and beside each its DSRL-style offline one (`Offline<Task>-v0`, whose code lives with
the datasets: the entry point is a string, so this layer imports nothing above it)."""

from __future__ import annotations

import gymnasium

from mtsafe_bench.sim.tasks import TASKS


def register_tasks() -> None:
    for spec in TASKS.values():
        if spec.env_id not in gymnasium.registry:
            gymnasium.register(
                id=spec.env_id,
                entry_point="mtsafe_bench.sim.env:SafeDrivingEnv",
                vector_entry_point="mtsafe_bench.sim.vector:SafeDrivingVectorEnv",
                kwargs={"task": spec.name},
            )
        offline = spec.env_id.replace("/", "/Offline")
        if offline not in gymnasium.registry:
            gymnasium.register(id=offline, entry_point="mtsafe_bench.datasets.offline_env:OfflineSafeDrivingEnv",
                               kwargs={"task": spec.name})
