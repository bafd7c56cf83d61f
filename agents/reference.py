"""Reference agents that need no training: the scripted expert driver (an upper reference) and a
uniformly random policy (a lower one)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mtsafe_bench.common.files import atomic_write
from mtsafe_bench.eval.agent import Agent, AgentError, TaskContext
from mtsafe_bench.eval.registry import register_agent


class UntrainedAgent(Agent):
    """An agent whose whole state is its config: save/load write and read it as JSON."""

    def save(self, path: Path) -> None:
        payload = {"agent": self.name, "config": self.config, "preset": self.preset, "seed": self.seed}
        atomic_write(Path(path), lambda handle: handle.write(json.dumps(payload).encode()))

    @classmethod
    def load(cls, path: Path) -> Agent:
        try:
            payload = json.loads(Path(path).read_text())
        except (OSError, ValueError) as error:
            raise AgentError(f"cannot load agent file {path}: {error}") from error
        agent = cls(payload["config"], preset=payload["preset"], seed=payload["seed"])
        agent.name = payload["agent"]
        return agent


@register_agent("random")
class RandomAgent(UntrainedAgent):
    """Uniform random actions in [-1, 1], from each episode's own seed."""

    def reset(self, contexts: Sequence[TaskContext]) -> None:
        self._rngs = [np.random.default_rng(c.seed) for c in contexts]

    def act(self, observations: np.ndarray) -> np.ndarray:
        return np.stack([rng.uniform(-1.0, 1.0, size=2) for rng in self._rngs])


@register_agent("behavior")
class BehaviorAgent(UntrainedAgent):
    """The scripted expert driver of the expert pools (privileged: it reads the simulator)."""

    privileged = True
    PRESETS: dict[str, dict[str, Any]] = {p: {} for p in ("tiny", "quick", "cpu", "paper")}

    def attach(self, envs: Sequence[Any]) -> None:
        self._envs = list(envs)

    def reset(self, contexts: Sequence[TaskContext]) -> None:
        from mtsafe_bench.datasets.collection import EXPERT_POLICY
        from mtsafe_bench.sim.drivers import RuleBasedDriver

        if len(getattr(self, "_envs", ())) != len(contexts):
            raise AgentError("behavior: attach() must hand over one environment per context before reset()")
        self._drivers = [RuleBasedDriver(EXPERT_POLICY, seed=c.seed) for c in contexts]

    def act(self, observations: np.ndarray) -> np.ndarray:
        return np.stack([np.zeros(2) if getattr(env, "ended", False) else driver.act(env)
                         for env, driver in zip(self._envs, self._drivers, strict=True)])
