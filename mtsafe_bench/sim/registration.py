"""Gymnasium registration of the nine tasks, done once when `mtsafe_bench` is imported."""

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
