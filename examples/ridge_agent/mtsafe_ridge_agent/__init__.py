"""Multi-task behaviour cloning by ridge regression, in numpy: the smallest complete trained agent.

It shows every part of the contract (docs/agents.md): presets of typed settings, `fit` on the
multi-task data, `save`/`load` of one file, `reset` per batch and `act` on a batch.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mtsafe_bench.eval.agent import Agent, TaskContext, TrainingData


class RidgeBCAgent(Agent):
    """Ridge regression of the action on the observation and task one-hot (trajectories within the threshold)."""

    # Each preset's keys are the settings `--config key=value` accepts; values are typed by these defaults.
    PRESETS = {name: {"ridge": 1.0, "keep_costly": False} for name in ("tiny", "quick", "cpu", "paper")}

    def fit(self, data: TrainingData, checkpoint_dir: Path | None = None) -> None:
        self.tasks = list(data.tasks)  # the training tasks, in a fixed order: the one-hot's columns
        rows, targets = [], []
        for task, dataset in data.datasets.items():
            for trajectory in dataset.trajectories():
                if self.config["keep_costly"] or trajectory.cost_return <= data.cost_threshold:
                    rows.append(self._features(trajectory.observations, [task] * len(trajectory)))
                    targets.append(trajectory.actions)
        x, y = np.concatenate(rows), np.concatenate(targets)
        self.weights = np.linalg.solve(x.T @ x + self.config["ridge"] * np.eye(x.shape[1]), x.T @ y)

    def _features(self, observations: np.ndarray, tasks: list[str]) -> np.ndarray:
        one_hot = np.array([[t == known for known in self.tasks] for t in tasks], dtype=np.float64)
        return np.hstack([observations.astype(np.float64), one_hot, np.ones((len(tasks), 1))])

    def reset(self, contexts: list[TaskContext]) -> None:
        self.slot_tasks = [c.task for c in contexts]  # an unseen task gets no one-hot column: all zeros

    def act(self, observations: np.ndarray) -> np.ndarray:
        return np.clip(self._features(observations, self.slot_tasks) @ self.weights, -1.0, 1.0)

    def save(self, path: Path) -> None:
        with open(path, "wb") as handle:  # `path` is a file name that does not exist yet
            np.savez(handle, weights=self.weights, tasks=np.array(self.tasks), ridge=self.config["ridge"],
                     keep_costly=self.config["keep_costly"])

    @classmethod
    def load(cls, path: Path) -> RidgeBCAgent:
        with np.load(path, allow_pickle=False) as saved:
            agent = cls({"ridge": float(saved["ridge"]), "keep_costly": bool(saved["keep_costly"])})
            agent.weights, agent.tasks = saved["weights"], [str(t) for t in saved["tasks"]]
        return agent
